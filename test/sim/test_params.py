"""Single-joint parameter YAML and loader (Table 2.1 / B.2, spec01 §6.6.1, spec06 §8.1)."""
import math

import pytest
import yaml

from flexjoint_sim.params import (SingleJointConfig, config_from_dict, config_to_dict,
                                  default_config_path, ideal_sensors, linear_only,
                                  load_single_joint_config, scaled)


def test_table_values_verbatim():
    cfg = load_single_joint_config()
    assert isinstance(cfg, SingleJointConfig)
    p = cfg.plant
    assert (p.N, p.Jm, p.Jl, p.kj, p.dj, p.dm, p.dl) == (80, 5.313e-4, 6.8, 31000, 47, 1.114e-3, 0)
    f = p.friction
    assert (f.Fc, f.Fs, f.vs, f.sigma0, f.sigma1, f.sigma2) == (0.1004, 0.1075, 3.951, 40, 0, 0.001114)
    assert p.Ate == 1.5e-4 and p.te_phase == 0.0 and p.torque_limit == 5.0
    assert p.r_l == 24.0 == 0.3 * p.N and p.load_friction_velocity == "motor"
    assert p.friction_model == "lugre"
    s = cfg.sensors
    assert (s.motor_counts_per_rev, s.load_counts_per_rev) == (20000, 144000)
    assert s.R_a == 0.20 and s.g == 9.81
    assert s.accel_noise_var == pytest.approx(2 * s.R_a ** 2 * 3.2841e-3, rel=2e-3)  # S2
    assert s.gyro_noise_var == 2.5251e-5 and s.gyro_bias == 1e-3 and s.accel_bias == 0.01
    assert s.gyro_bias_rw_var == 0.0 and s.accel_bias_rw_var == 0.0
    assert s.gyro_range == pytest.approx(math.radians(150)) and s.accel_range == pytest.approx(3 * 9.81)
    assert s.noise is True
    d = cfg.disturbances
    assert d.dfm_amplitude == 0.0 and d.dfm_freq_hz == 1.0 and d.dfm_onset_s == 3.0
    assert d.spring_enabled is False and d.spring_keq == 81.9
    assert d.spring_theta_c == pytest.approx(0.8 - math.radians(14), abs=1e-4)
    assert 20.0 / math.radians(14) == pytest.approx(d.spring_keq, abs=0.05)
    assert cfg.Ts == 0.001 and cfg.substeps == 2


def test_every_yaml_value_is_commented():
    for line in default_config_path().read_text().splitlines():
        body = line.split("#")[0]
        if ":" in body and body.split(":", 1)[1].strip():
            assert "#" in line, f"uncommented value: {line!r}"


def test_overrides_merge():
    cfg = load_single_joint_config(overrides={"plant": {"Jl": 7.0, "friction": {"sigma0": 45.0}},
                                              "substeps": 4})
    assert cfg.plant.Jl == 7.0 and cfg.plant.friction.sigma0 == 45.0 and cfg.substeps == 4
    assert cfg.plant.kj == 31000.0 and cfg.plant.friction.Fc == 0.1004


@pytest.mark.parametrize("over, key", [
    ({"plant": {"Jll": 7.0}}, "plant.Jll"),
    ({"plant": {"friction": {"sigma3": 1.0}}}, "plant.friction.sigma3"),
    ({"sensor": {"R_a": 0.3}}, "sensor"),
    ({"plant": {"Jm": -1e-4}}, "plant.Jm"),
    ({"plant": {"Jl": 0.0}}, "plant.Jl"),
    ({"plant": {"kj": -5.0}}, "plant.kj"),
    ({"plant": {"dj": -1.0}}, "plant.dj"),
    ({"plant": {"r_l": 100.0}}, "plant.r_l"),
    ({"plant": {"load_friction_velocity": "both"}}, "plant.load_friction_velocity"),
    ({"plant": {"Jm": "heavy"}}, "plant.Jm"),
    ({"sensors": {"noise": "yes"}}, "sensors.noise"),
    ({"sensors": {"motor_counts_per_rev": 20000.5}}, "sensors.motor_counts_per_rev"),
    ({"Ts": 0.0}, "Ts"),
    ({"substeps": 0}, "substeps"),
])
def test_bad_overrides_raise_naming_the_key(over, key):
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        load_single_joint_config(overrides=over)


def test_bad_yaml_files(tmp_path):
    good = yaml.safe_load(default_config_path().read_text())
    bad = dict(good)
    bad["plant"] = dict(good["plant"], Jmm=1.0)
    f = tmp_path / "bad_key.yaml"
    f.write_text(yaml.safe_dump(bad))
    with pytest.raises(ValueError, match=r"plant\.Jmm"):
        load_single_joint_config(f)
    neg = dict(good)
    neg["plant"] = dict(good["plant"], Jl=-6.8)
    f2 = tmp_path / "neg.yaml"
    f2.write_text(yaml.safe_dump(neg))
    with pytest.raises(ValueError, match=r"plant\.Jl"):
        load_single_joint_config(f2)
    missing = dict(good)
    missing["plant"] = {k: v for k, v in good["plant"].items() if k != "kj"}
    f3 = tmp_path / "missing.yaml"
    f3.write_text(yaml.safe_dump(missing))
    with pytest.raises(ValueError, match=r"missing.*plant\.kj"):
        load_single_joint_config(f3)
    f4 = tmp_path / "syntax.yaml"
    f4.write_text("plant: {N: 80\n  Jm: [")
    with pytest.raises(ValueError, match="malformed YAML"):
        load_single_joint_config(f4)
    with pytest.raises(ValueError, match="cannot read"):
        load_single_joint_config(tmp_path / "nope.yaml")
    f5 = tmp_path / "list.yaml"
    f5.write_text("- 1\n- 2\n")
    with pytest.raises(ValueError, match="mapping"):
        load_single_joint_config(f5)


def test_roundtrip_dict():
    cfg = load_single_joint_config()
    assert config_from_dict(config_to_dict(cfg)) == cfg


def test_scaled():
    p = load_single_joint_config().plant
    q = scaled(p, Jl=1.15, kj=0.85, Fc=2.0)
    assert q.Jl == pytest.approx(6.8 * 1.15) and q.kj == pytest.approx(31000 * 0.85)
    assert q.friction.Fc == pytest.approx(0.2008) and q.friction.Fs == p.friction.Fs
    assert p.Jl == 6.8 and q.Jm == p.Jm  # original untouched
    with pytest.raises(ValueError, match="Jx"):
        scaled(p, Jx=2.0)
    with pytest.raises(ValueError):
        scaled(p, load_friction_velocity=2.0)


def test_linear_only_and_ideal_sensors():
    cfg = load_single_joint_config(overrides={"disturbances": {"dfm_amplitude": 0.2,
                                                               "spring_enabled": True}})
    lin = linear_only(cfg)
    assert lin.plant.friction_model == "viscous" and lin.plant.Ate == 0.0
    assert lin.plant.dm == 1.114e-3  # viscous d_m kept
    assert lin.disturbances.dfm_amplitude == 0.0 and not lin.disturbances.spring_enabled
    assert lin.sensors.noise is False
    assert cfg.plant.friction_model == "lugre"  # input untouched
    ide = ideal_sensors(cfg)
    assert ide.sensors.gyro_bias == 0.0 and ide.sensors.accel_bias == 0.0 and not ide.sensors.noise
