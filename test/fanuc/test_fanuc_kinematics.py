"""Kinematics and rigid-body terms: V21/V22 FK, payload mounting §6.3, F4 Mn, V24 M_22, G vs PE."""
import math

import numpy as np
import pytest

from flexjoint_sim import fanuc

HALF = math.pi / 2


def test_home_fk_V21(cfg, robot):
    p, R = robot.fk(cfg.q_home, "flange")
    print("\nV21 home flange", p, "\n", R.round(12))
    np.testing.assert_allclose(p, [0.89, 0, 1.42], atol=1e-9)
    np.testing.assert_allclose(R, np.diag([-1.0, 1.0, -1.0]), atol=1e-9)
    np.testing.assert_allclose(robot.fk(cfg.q_home, "link_4")[0], [0.89, 0, 1.52], atol=1e-9)


def test_reference_fk_V22(cfg, robot):
    q = cfg.q_reference
    pts = {"link_1": (0.15, 0, 0.65), "link_2": (0.15, 0, 1.42), "link_3": (0.15, 0, 1.52),
           "link_4": (0.89, 0, 1.52), "link_5": (0.89, 0, 1.52), "flange": (0.99, 0, 1.52)}
    for name, want in pts.items():
        np.testing.assert_allclose(robot.fk(q, name)[0], want, atol=1e-9, err_msg=name)
    R = robot.fk(q, "flange")[1]
    np.testing.assert_allclose(R, [[0, 0, 1], [0, -1, 0], [1, 0, 0]], atol=1e-9)  # x6=z0, y6=-y0, z6=x0
    # Pinocchio agrees with the plain DH product everywhere
    rng = np.random.default_rng(1)
    for _ in range(5):
        qq = rng.uniform(cfg.limits.q_min, cfg.limits.q_max)
        T = fanuc.fk_dh(cfg, qq)[-1]
        p, R = robot.fk(qq, "flange")
        np.testing.assert_allclose(p, T[:3, 3], atol=1e-12)
        np.testing.assert_allclose(R, T[:3, :3], atol=1e-12)


def test_axis_directions_reference(cfg, robot):
    """J2, J3 about -y0 at the reference posture: increasing q2 tilts the arm backwards (-x0)."""
    J = robot.jacobian(cfg.q_reference, "flange")
    np.testing.assert_allclose(J[3:, 1], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(J[3:, 2], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(J[3:, 3], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(J[3:, 4], [0, -1, 0], atol=1e-12)
    assert J[0, 1] < 0


def test_payload_mount_transforms(cfg):
    """Spec §6.3: c_6 and I_6 of the payload for both mounting readings."""
    for mount, c6, I6 in [
        ("reference", [-97.564, 0.009, 68.135],
         [[6.625e-2, -8.192e-6, -1.486e-2], [-8.192e-6, 8.727e-2, 2.667e-6], [-1.486e-2, 2.667e-6, 6.111e-2]]),
        ("home", [-68.135, -0.009, 97.564],
         [[6.111e-2, 2.667e-6, -1.486e-2], [2.667e-6, 8.727e-2, -8.192e-6], [-1.486e-2, -8.192e-6, 6.625e-2]]),
    ]:
        c = fanuc.load_config(overrides={"payload": {"mount": mount}})
        Rm = fanuc.FanucRobot(c).R_mount
        np.testing.assert_allclose(Rm.T @ c.payload.com * 1e3, c6, atol=1e-9)
        np.testing.assert_allclose(Rm.T @ c.payload.inertia @ Rm, I6, atol=1e-12)


def test_total_mass_and_frames(cfg, robot):
    assert robot.total_mass == pytest.approx(110.0 + 18.37)
    p_imu = robot.fk(cfg.q_reference, "imu")[0]
    p_tcp = robot.fk(cfg.q_reference, "tcp")[0]
    # reference mount: payload axes = world axes at q_ref, origin = flange centre (0.99, 0, 1.52)
    np.testing.assert_allclose(p_imu, [0.99 + 0.10, 0, 1.52 - 0.10], atol=1e-12)
    np.testing.assert_allclose(p_tcp, [0.99 + 0.15, 0, 1.52 - 0.20], atol=1e-12)
    np.testing.assert_allclose(robot.fk(cfg.q_reference, "imu")[1], np.eye(3), atol=1e-12)


def test_nominal_inertia_F4(cfg, robot):
    Mn = np.diag(robot.M_l(cfg.q_home))
    print("\nF4 Mn (reference mount)", Mn.round(4))
    np.testing.assert_allclose(Mn, [30.02, 66.89, 20.54, 0.640, 0.806, 0.237], rtol=2e-3)
    c = fanuc.load_config(overrides={"payload": {"mount": "home"}})
    Mh = np.diag(fanuc.FanucRobot(c).M_l(cfg.q_home))
    np.testing.assert_allclose(Mh, [28.98, 65.25, 19.74, 0.832, 0.914, 0.153], rtol=2e-3)


def test_M22_range_V24(cfg, robot):
    rng = np.random.default_rng(7)
    Q = rng.uniform(cfg.limits.q_min, cfg.limits.q_max, size=(3000, 6))
    m22 = np.array([robot.M_l(q)[1, 1] for q in Q])
    print(f"\nV24 M_22 over 3000 samples: {m22.min():.1f} .. {m22.max():.1f} kg m^2")
    assert 20.0 < m22.min() < 35.0 and 85.0 < m22.max() < 115.0


def test_mass_matrix_and_rnea(cfg, robot):
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, dq, ddq = rng.uniform(-2, 2, 6), rng.normal(size=6), rng.normal(size=6)
        M = robot.M_l(q)
        np.testing.assert_allclose(M, M.T, atol=0)
        assert np.all(np.linalg.eigvalsh(M) > 0)
        np.testing.assert_allclose(robot.rnea(q, dq, ddq), M @ ddq + robot.nle(q, dq), rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(robot.coriolis_dq(q, dq), robot.C(q, dq) @ dq, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(robot.aba(q, dq, robot.rnea(q, dq, ddq)), ddq, rtol=1e-9, atol=1e-9)


def test_gravity_vs_potential_energy(cfg, robot):
    """Gravity-only static check: G(q) by RNEA equals dV/dq by central differences."""
    rng = np.random.default_rng(11)
    h = 1e-6
    for q in [cfg.q_home, cfg.q_reference] + list(rng.uniform(-2, 2, (4, 6))):
        q = np.asarray(q)
        G = robot.G(q)
        dV = np.array([(robot.potential_energy(q + h * e) - robot.potential_energy(q - h * e)) / (2 * h)
                       for e in np.eye(6)])
        np.testing.assert_allclose(G, dV, rtol=0, atol=1e-6 * max(1.0, np.abs(G).max()))
    # J1 and J6 axes vertical at home: no gravity torque there; J4 (horizontal) sees only the
    # payload's -0.009 mm COM offset: 18.37 * 9.8 * 9e-6 = 1.62e-3 N m
    G = robot.G(cfg.q_home)
    assert np.abs(G[[0, 5]]).max() < 1e-9
    assert G[3] == pytest.approx(18.37 * 9.8 * 9e-6, rel=1e-6)


def test_tcp_jacobian_fd(cfg, robot):
    rng = np.random.default_rng(5)
    q, dq = rng.uniform(-1.5, 1.5, 6), rng.normal(size=6)
    J = robot.jacobian(q, "tcp")
    h = 1e-6
    p1, R1 = robot.fk(q + h * dq, "tcp")
    p0, R0 = robot.fk(q - h * dq, "tcp")
    np.testing.assert_allclose(J[:3] @ dq, (p1 - p0) / (2 * h), atol=1e-7)
    W = (R1 - R0) / (2 * h) @ robot.fk(q, "tcp")[1].T
    np.testing.assert_allclose(J[3:] @ dq, [W[2, 1], W[0, 2], W[1, 0]], atol=1e-7)
