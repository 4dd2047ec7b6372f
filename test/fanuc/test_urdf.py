"""URDF generated from the model YAML (flexjoint_sim.urdf): committed file current, Pinocchio built
from it equal to the DH-built FanucRobot (FK of every frame, M(q), g(q), C(q,dq)dq) to 1e-9, limits
from the YAML, and every frame_id the nodes publish present in a URDF tree (issue 18 item 4)."""
import ast
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from flexjoint_sim import fanuc, urdf

ROOT = Path(__file__).resolve().parents[2]
URDF_DIR = ROOT / "src" / "flexjoint_sim" / "urdf"
# DH-model frame -> URDF link holding the same pose
FRAME_MAP = {"link_0": "base_link", "flange": "flange", "payload": "payload", "imu": "ee_imu", "tcp": "tcp"}


@pytest.fixture(scope="module")
def urdf_model(cfg):
    m = pin.buildModelFromXML(urdf.fanuc_urdf(cfg))
    m.gravity = pin.Motion(np.r_[cfg.gravity, 0.0, 0.0, 0.0])     # URDF carries no gravity
    return m


def configurations(cfg, n=8, seed=18):
    rng = np.random.default_rng(seed)
    lo, hi = cfg.limits.q_min, cfg.limits.q_max
    return [np.asarray(cfg.q_home, float), np.asarray(cfg.q_reference, float)] + \
        [rng.uniform(lo, hi) for _ in range(n)]


@pytest.mark.parametrize("robot_name", sorted(urdf.ROBOTS))
def test_committed_urdf_is_the_generated_one(robot_name):
    committed = (URDF_DIR / f"{robot_name}.urdf").read_text()
    assert urdf.urdf_difference(committed, urdf.ROBOTS[robot_name]()) is None, \
        "run `python -m flexjoint_sim.urdf` and commit src/flexjoint_sim/urdf/"
    assert urdf.main(["--check", "--out", str(URDF_DIR), robot_name]) == 0


def test_drift_is_detected():
    """The comparison sees a changed model value and a changed frame name."""
    committed = (URDF_DIR / "fanuc_m16ib.urdf").read_text()
    heavier = urdf.fanuc_urdf(fanuc.load_config(overrides={"payload": {"mass": 18.38}}))
    assert "mass" in (urdf.urdf_difference(committed, heavier) or "")
    assert urdf.urdf_difference(committed, committed.replace('"tcp"', '"tool0"')) is not None
    assert urdf.urdf_difference(committed, committed) is None


def test_urdf_model_equals_dh_model(cfg, robot, urdf_model):
    m, d = urdf_model, urdf_model.createData()
    dm, dd = robot.model, robot.data
    assert [m.names[i] for i in range(1, m.njoints)] == list(cfg.joint_names)
    assert m.nq == dm.nq == 6
    assert abs(sum(I.mass for I in m.inertias) - robot.total_mass) < 1e-12
    rng = np.random.default_rng(5)
    worst = {"placement": 0.0, "M": 0.0, "g": 0.0, "nle": 0.0}
    for q in configurations(cfg):
        pin.forwardKinematics(m, d, q)
        pin.updateFramePlacements(m, d)
        pin.forwardKinematics(dm, dd, q)
        pin.updateFramePlacements(dm, dd)
        for j in range(1, m.njoints):                 # joint frames = DH frames 0..5 turned by q
            jd = dm.getJointId(m.names[j])
            worst["placement"] = max(worst["placement"], np.abs((d.oMi[j].homogeneous - dd.oMi[jd].homogeneous)).max())
        for f_dh, f_urdf in FRAME_MAP.items():
            T = d.oMf[m.getFrameId(f_urdf)].homogeneous
            worst["placement"] = max(worst["placement"], np.abs(T - dd.oMf[robot.fid[f_dh]].homogeneous).max())
        M = pin.crba(m, d, q)
        M = np.triu(M) + np.triu(M, 1).T
        M_dh = robot.M_l(q)
        worst["M"] = max(worst["M"], np.abs(M - M_dh).max() / np.abs(M_dh).max())
        g, g_dh = pin.computeGeneralizedGravity(m, d, q), robot.G(q)
        worst["g"] = max(worst["g"], np.abs(g - g_dh).max() / np.abs(g_dh).max())
        dq = rng.uniform(-1.0, 1.0, 6)
        h, h_dh = pin.nonLinearEffects(m, d, q, dq), robot.nle(q, dq)
        worst["nle"] = max(worst["nle"], np.abs(h - h_dh).max() / np.abs(h_dh).max())
    print("\nURDF vs DH model, worst over 10 configurations (placements in m / 1, M, g, nle relative):",
          {k: f"{v:.2e}" for k, v in worst.items()})
    assert max(worst.values()) <= 1e-9, worst


def test_dh_frames_against_plain_dh_product(cfg, urdf_model):
    """Joint i+1 of the URDF sits at DH frame i of the numpy DH product (fk_dh, no Pinocchio)."""
    m, d = urdf_model, urdf_model.createData()
    for q in configurations(cfg, n=3, seed=3):
        pin.forwardKinematics(m, d, q)
        Ts = fanuc.fk_dh(cfg, q)
        for i in range(6):
            assert np.abs(d.oMi[i + 1].homogeneous[:3, 3] - Ts[i][:3, 3]).max() < 1e-9
        pin.updateFramePlacements(m, d)
        assert np.abs(d.oMf[m.getFrameId("flange")].homogeneous - Ts[6]).max() < 1e-9


def test_limits_from_the_yaml(cfg, urdf_model):
    lim, N = cfg.limits, np.asarray(cfg.drive.N)
    np.testing.assert_allclose(urdf_model.lowerPositionLimit, lim.q_min, rtol=1e-14)
    np.testing.assert_allclose(urdf_model.upperPositionLimit, lim.q_max, rtol=1e-14)
    np.testing.assert_allclose(urdf_model.effortLimit, lim.tau_max * N, rtol=1e-14)
    np.testing.assert_allclose(urdf_model.velocityLimit, lim.motor_speed_max / N, rtol=1e-14)


def _literal_frame_ids(path: Path) -> set:
    """String constants assigned to `<...>.frame_id` / `.child_frame_id` or passed as frame_id=...
    in one module."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Assign):
            for tgt in node.targets:
                pairs = zip(tgt.elts, node.value.elts) if isinstance(tgt, ast.Tuple) and \
                    isinstance(node.value, ast.Tuple) else [(tgt, node.value)]
                for t, v in pairs:
                    if isinstance(t, ast.Attribute) and t.attr in ("frame_id", "child_frame_id") and \
                            isinstance(v, ast.Constant):
                        out.add(v.value)
        elif isinstance(node, ast.keyword) and node.arg == "frame_id" and isinstance(node.value, ast.Constant):
            out.add(node.value.value)
    return out - {""}


def test_every_published_frame_is_in_a_urdf_tree():
    published = set()
    for path in sorted((ROOT / "src").glob("*/*/*.py")):
        published |= _literal_frame_ids(path)
    print("\nframe_ids in the nodes:", sorted(published))
    assert published, "the frame_id grep found nothing: it is broken"
    listed = set().union(*urdf.PUBLISHED_FRAMES.values())
    assert published == listed, "update urdf.PUBLISHED_FRAMES to the frames the nodes publish"
    for robot_name, frames in urdf.PUBLISHED_FRAMES.items():
        links = urdf.frame_ids(urdf.ROBOTS[robot_name]())
        assert set(frames) <= links, (robot_name, set(frames) - links)


def test_single_joint_accelerometer_frames():
    """load_accel_1/2 at +-R_a with x tangential (Eq. 2.36): at theta_l = 0 the +x end's sensing
    axis points up (reads +g), the -x end's down (reads -g); z is the joint axis for the gyro."""
    from flexjoint_sim.params import load_single_joint_config
    Ra = load_single_joint_config().sensors.R_a
    m = pin.buildModelFromXML(urdf.single_joint_urdf())
    d = m.createData()
    for th in (0.0, 0.3):
        pin.framesForwardKinematics(m, d, np.array([np.cos(th), np.sin(th)]))   # continuous joint
        for name, sign in (("load_accel_1", 1.0), ("load_accel_2", -1.0)):
            T = d.oMf[m.getFrameId(name)]
            np.testing.assert_allclose(T.translation, sign * Ra * np.array([np.cos(th), 0.0, np.sin(th)]), atol=1e-12)
            # specific force at rest = +g up; reading along x = sign * g cos(theta) (Eq. 2.36 a/b)
            reading = T.rotation[:, 0] @ np.array([0.0, 0.0, 9.81])
            assert abs(reading - sign * 9.81 * np.cos(th)) < 1e-9
            np.testing.assert_allclose(T.rotation[:, 2], [0.0, -1.0, 0.0], atol=1e-12)


def test_installed_with_the_package():
    share = ROOT / "ros2_ws" / "install" / "flexjoint_sim" / "share" / "flexjoint_sim" / "urdf"
    if not (ROOT / "ros2_ws" / "install" / "flexjoint_sim").is_dir():
        pytest.skip("workspace not built (make build)")
    for robot_name in urdf.ROBOTS:
        assert (share / f"{robot_name}.urdf").is_file(), "setup.py data_files must install urdf/*.urdf"


# frame_ids a node computes at run time instead of a literal: not TF frames, each with its reason
COMPUTED_FRAME_IDS = {
    "estimator_node.py": "load_estimate/debug carries the running filter's name (kkf_ag, ...) in "
                         "header.frame_id: a joint-space debug stream that no TF consumer resolves",
}


def test_computed_frame_ids_are_the_known_exceptions():
    """The literal grep above cannot see a frame_id taken from a variable; every node module that
    assigns one is listed here with its reason, so a new one cannot slip past the TF check."""
    found = set()
    for path in sorted((ROOT / "src").glob("*/*/*_node.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Assign):
                for t in node.targets:
                    if isinstance(t, ast.Attribute) and t.attr == "frame_id" and not isinstance(node.value, ast.Constant):
                        found.add(path.name)
            elif isinstance(node, ast.keyword) and node.arg == "frame_id" and not isinstance(node.value, ast.Constant):
                found.add(path.name)
    assert found == set(COMPUTED_FRAME_IDS), found
