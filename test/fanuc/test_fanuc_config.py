"""Config loading and validation; V23 payload numbers (Table A.1), Table B.1, proposed F-items."""
import math

import numpy as np
import pytest
import yaml

from flexjoint_sim import fanuc


def test_defaults_loaded(cfg):
    assert cfg.n == 6 and cfg.joint_names[0] == "joint1"
    np.testing.assert_allclose(cfg.q_home, [0, math.pi / 2, 0, 0, -math.pi / 2, math.pi])
    np.testing.assert_allclose(cfg.drive.N, [150, 150, 140, 70, 70, 50])                 # F1
    np.testing.assert_allclose(cfg.drive.r_l, 0.3 * cfg.drive.N)                         # F9
    np.testing.assert_allclose(cfg.gravity, [0, 0, -9.8])                                 # F12
    assert cfg.friction_set == "with_payload"            # "auto" follows payload.enabled
    np.testing.assert_allclose(cfg.drive.Dm, cfg.friction.sigma2)                         # F7
    np.testing.assert_allclose(cfg.friction.sigma0[1:3], [128.0, 47.0])                  # F10
    assert cfg.sensors.encoder.counts_per_rev == 10000
    with pytest.raises((AttributeError, TypeError)):
        cfg.n_joints = 3   # frozen
    with pytest.raises(ValueError):
        cfg.drive.N[0] = 1.0   # read-only arrays


def test_payload_numbers_V23(cfg):
    pl = cfg.payload
    assert pl.mass == 18.37 and pl.volume == 2.333e-3
    assert pl.mass / pl.volume == pytest.approx(7874, abs=0.5)
    np.testing.assert_allclose(pl.com * 1e3, [68.135, -0.009, -97.564], rtol=0, atol=1e-12)
    np.testing.assert_allclose(pl.inertia, [[6.111e-2, -2.667e-6, -1.486e-2],
                                            [-2.667e-6, 8.727e-2, 8.192e-6],
                                            [-1.486e-2, 8.192e-6, 6.625e-2]], rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.linalg.eigvalsh(pl.inertia), [0.04860, 0.07876, 0.08727], atol=2e-5)
    assert pl.mount == "reference"


def test_friction_sets_selectable():
    c = fanuc.load_config(overrides={"friction": {"set": "without_payload"}})
    assert c.friction_set == "without_payload"
    np.testing.assert_allclose(c.friction.Fc[0], 0.6692)
    c2 = fanuc.load_config(overrides={"payload": {"enabled": False}})
    assert c2.friction_set == "without_payload"


def _write(tmp_path, raw):
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(raw))
    return p


@pytest.fixture()
def raw():
    with open(fanuc.DEFAULT_CONFIG) as fh:
        return yaml.safe_load(fh)


def test_missing_dh_row(tmp_path, raw):
    raw["kinematics"]["dh"] = raw["kinematics"]["dh"][:5]
    with pytest.raises(ValueError, match=r"kinematics\.dh.*6 rows"):
        fanuc.load_config(_write(tmp_path, raw))


def test_dh_row_missing_key(tmp_path, raw):
    del raw["kinematics"]["dh"][3]["d"]
    with pytest.raises(ValueError, match=r"dh\[3\].*'d'"):
        fanuc.load_config(_write(tmp_path, raw))


def test_negative_link_mass(tmp_path, raw):
    raw["links"][2]["mass"] = -30.0
    with pytest.raises(ValueError, match=r"links\[2\]\.mass.*> 0"):
        fanuc.load_config(_write(tmp_path, raw))


def test_negative_payload_mass(tmp_path, raw):
    raw["payload"]["mass"] = -1.0
    with pytest.raises(ValueError, match=r"payload\.mass"):
        fanuc.load_config(_write(tmp_path, raw))


@pytest.mark.parametrize("patch, pattern", [
    ({"drive": {"gear_ratio": [150, 150, 140, 70, 70]}}, r"drive\.gear_ratio.*6 values"),
    ({"drive": {"joint_stiffness": [1, 1, 1, 1, 1, 0]}}, r"joint_stiffness.*> 0"),
    ({"drive": {"load_friction_ratio": [200, 0, 0, 0, 0, 0]}}, r"load_friction_ratio"),
    ({"links": [{"mass": 1, "com": [0, 0, 0], "inertia": [1, 1, 3]}] * 6}, r"triangle"),
    ({"sensors": {"imu": {"gyro_cov": [[1, 2, 0], [2, 1, 0], [0, 0, 1]]}}}, r"positive definite"),
    ({"payload": {"mount": "sideways"}}, r"payload\.mount"),
    ({"simulation": {"substeps": 1}}, r"substeps"),
    ({"friction": {"with_payload": {"vs": [1, 1, 1, 1, 1, "fast"]}}}, r"vs"),
])
def test_malformed_values(patch, pattern):
    with pytest.raises(ValueError, match=pattern):
        fanuc.load_config(overrides=patch)
