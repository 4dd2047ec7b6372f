"""Cartesian TCP paths -> joint plans (flexjoint_sim.cartesian): IK accuracy, limits, smoothness,
profile timings of the seed's trajectories, feedforward and the JointTrajectory builder."""
import math

import numpy as np
import pinocchio as pin
import pytest

from flexjoint_sim import cartesian as C

TS = 1e-3
IK_TOL = 1e-9          # m and rad: stated tolerance of the IK along every path


@pytest.fixture(scope="module")
def plans(cfg, robot):
    return {name: C.arm_plan(f(), cfg, robot) for name, f in C.PATHS.items()}


@pytest.mark.parametrize("name", list(C.PATHS))
def test_ik_reproduces_the_cartesian_path(name, plans, cfg, robot):
    pl = plans[name]
    path = pl.path
    m, d = robot.model, robot.model.createData()
    ft, ff = robot.fid["tcp"], robot.fid["flange"]
    ep = eo = ev = ea = 0.0
    for k in range(0, pl.n_samples, 3):
        q, dq, ddq = pl.q[k], pl.dq[k], pl.ddq[k]
        pin.forwardKinematics(m, d, q, dq, ddq)
        pin.updateFramePlacements(m, d)
        ep = max(ep, np.linalg.norm(d.oMf[ft].translation - path.p[k]))
        eo = max(eo, np.linalg.norm(pin.log3(path.R[k].T @ d.oMf[ff].rotation)))
        v = pin.getFrameVelocity(m, d, ft, pin.LOCAL_WORLD_ALIGNED)
        ev = max(ev, np.linalg.norm(np.r_[v.linear - path.v[k], v.angular - path.w[k]]))
        a = pin.getFrameClassicalAcceleration(m, d, ft, pin.LOCAL_WORLD_ALIGNED)
        ea = max(ea, np.linalg.norm(np.r_[a.linear - path.a[k], a.angular - path.dw[k]]))
    print(f"\n{name}: {pl.n_samples} samples, max errors: position {ep:.1e} m, orientation {eo:.1e} rad, "
          f"twist {ev:.1e}, acceleration {ea:.1e}; s_min(J) {pl.info['sigma_min']:.3f}")
    assert ep < IK_TOL and eo < IK_TOL
    assert ev < 1e-8 and ea < 1e-7
    # F14 joint limits, with margin
    assert not C.check_joint_limits(pl.q, cfg.limits.q_min, cfg.limits.q_max, margin=math.radians(5))
    # smooth: finite differences agree with the analytic rates (errors O(Ts^2) x higher derivative)
    dq_fd = np.gradient(pl.q, TS, axis=0)[1:-1]
    ddq_fd = np.gradient(pl.dq, TS, axis=0)[1:-1]
    assert np.abs(dq_fd - pl.dq[1:-1]).max() < 1e-3 * max(1.0, np.abs(pl.dq).max())
    assert np.abs(ddq_fd - pl.ddq[1:-1]).max() < 5e-3 * max(1.0, np.abs(pl.ddq).max())
    # starts and ends at rest; no sample-to-sample jump beyond the velocity bound
    for arr in (pl.dq, pl.ddq):
        assert np.abs(arr[0]).max() < 1e-12 and np.abs(arr[-1]).max() < 1e-12
    assert np.abs(np.diff(pl.q, axis=0)).max() <= np.abs(pl.dq).max() * TS * 1.01
    assert np.all(np.isfinite(pl.dddq))


def test_ch7_via_points_match_spec05(plans):
    """Spec 05 B.10 prints the IK of P_A and P_B (3 decimals)."""
    q = plans["ch7_tcp1"].q
    np.testing.assert_allclose(q[0], [0.062, 1.695, -0.277, 0.0, -1.418, 3.204], atol=1e-3)
    np.testing.assert_allclose(q[3500], [-0.343, 1.602, -0.763, 0.0, -0.840, 2.799], atol=1e-3)
    np.testing.assert_allclose(q[-1], q[0], atol=1e-9)


def test_ch5_square_as_spec04(plans):
    pl = plans["ch5_square"]
    p, t = pl.path.p, pl.path.t
    assert len(p) == 5001
    np.testing.assert_allclose(p[:, 0], C.HOME_TCP_X, atol=1e-12)                  # Y-Z plane
    np.testing.assert_allclose([p[:, 1].min(), p[:, 1].max()], [-0.0865, 0.0135], atol=1e-12)
    np.testing.assert_allclose([p[:, 2].min(), p[:, 2].max()], [1.098, 1.198], atol=1e-12)
    np.testing.assert_allclose(p[0], [C.HOME_TCP_X, 0.0135, 1.098])                # bottom-right start
    np.testing.assert_allclose(p[-1], p[0], atol=1e-12)                           # closed
    sp = pl.path.speed
    assert abs(sp.max() - 1.0) < 1e-3 and np.linalg.norm(pl.path.a, axis=1).max() <= 12.5 * (1 + 1e-9)
    moving = sp > 0
    assert not moving[t < 1.5].any()
    ends = t[1:][moving[:-1] & ~moving[1:]]
    np.testing.assert_allclose(ends[2:], [3.05, 3.85], atol=2e-3)                  # -Z and +Y edges stop
    # order: up (+Z), left (-Y), down (-Z), right (+Y)
    starts = [s[1] for s in pl.path.segments if s[0] == "move"]
    dirs = [np.sign(pl.path.v[k + 50]) for k in starts]
    assert [tuple(d) for d in dirs] == [(0, 0, 1), (0, -1, 0), (0, 0, -1), (0, 1, 0)]
    assert np.abs(pl.q[:, 3]).max() < 1e-9                                        # joint 4 stays put
    assert np.all(np.ptp(pl.q[:, [0, 1, 2, 4, 5]], axis=0) > 5e-3)                # all others move


@pytest.mark.parametrize("name,duration,vmax,amax", [
    ("ch4_square", 0.7033, 0.30, 3.0), ("ch4_circle", 2.650, 0.20, 3.0),
    ("ch4_p2p", 1.2417, 0.50, 3.0), ("ch7_tcp1", 1.054, 0.80, 3.0)])
def test_profile_timings_and_limits(plans, name, duration, vmax, amax):
    path = plans[name].path
    moves = [s for s in path.segments if s[0] == "move"]
    for _, k0, k1, info in moves:
        assert abs(info["duration"] - duration) <= 2.5e-3, (name, info)   # rounded up to whole samples
    acc_t = np.einsum("ij,ij->i", path.a, path.v) / np.maximum(path.speed, 1e-12)   # along the path
    assert path.speed.max() <= vmax * (1 + 1e-9) and path.speed.max() > 0.99 * vmax
    assert np.abs(acc_t).max() <= amax * (1 + 1e-6)


def test_cartesian_derivatives_are_consistent(plans):
    for name in ("ch4_circle", "ch4_p2p", "ch4_curve"):
        path = plans[name].path
        for hi, lo in ((path.v, path.p), (path.a, path.v), (path.j, path.a), (path.dw, path.w)):
            fd = np.gradient(lo, TS, axis=0)[1:-1]
            assert np.abs(fd - hi[1:-1]).max() < 2e-2 * max(1.0, np.abs(hi).max()), name
        # angular velocity = d/dt of the orientation (world frame)
        k = np.arange(1, len(path) - 1)
        w_fd = np.array([pin.log3(path.R[i + 1] @ path.R[i - 1].T) / (2 * TS) for i in k])
        assert np.abs(w_fd - path.w[k]).max() < 1e-4
    circ = plans["ch4_circle"].path
    r = np.linalg.norm(circ.p - np.array([1.005, 0.0, 0.635]), axis=1)
    np.testing.assert_allclose(r, 0.08, atol=1e-12)
    # S1: the orientation reaches the target RPY
    p2p = plans["ch4_p2p"].path
    np.testing.assert_allclose(pin.rpy.matrixToRpy(p2p.R[4000]), [math.pi + 0.25 - 2 * math.pi, 0.30, math.pi - 0.30],
                               atol=1e-9)
    # S3 (spec 03 §8.4): x 1.05 -> 0.80 -> 1.05, z = 0.70 + 0.05 sin(pi u), rotation about y only,
    # RPY pitch = -0.3 sin(pi u) (tool-down home), peak rate ~1.6 rad/s
    cur = plans["ch4_curve"].path
    u = (1.05 - cur.p[:, 0]) / 0.25
    np.testing.assert_allclose(cur.p[:, 2], 0.70 + 0.05 * np.sin(np.pi * u), atol=1e-12)
    assert cur.p[:, 0].min() == pytest.approx(0.80) and cur.p[-1, 0] == pytest.approx(1.05)
    np.testing.assert_array_equal(cur.w[:, [0, 2]], 0.0)
    rpy = np.array([pin.rpy.matrixToRpy(R) for R in cur.R[::50]])
    np.testing.assert_allclose(rpy[:, 1], -0.3 * np.sin(np.pi * u[::50]), atol=1e-9)
    assert 1.2 < np.abs(cur.w[:, 1]).max() < 2.0


def test_feedforward_and_deflection_compensation(cfg, robot):
    path = C.ch7_tcp1()
    g = C.arm_plan(path, cfg, robot, feedforward="gravity")
    r = C.arm_plan(path, cfg, robot, feedforward="rnea")
    n0 = C.arm_plan(path, cfg, robot, feedforward="none", deflection_compensation=False)
    N, K = np.asarray(cfg.drive.N), np.asarray(cfg.drive.KJ)
    Mn = np.diag(robot.M_l(cfg.q_home))
    for k in (0, 2500, 3000, 4400):
        np.testing.assert_allclose(g.effort[k], robot.G(g.q[k]) / N, atol=1e-12)
        np.testing.assert_allclose(r.tau_load[k] + Mn * r.ddq[k], robot.rnea(r.q[k], r.dq[k], r.ddq[k]), atol=1e-9)
    rest = np.arange(0, 2000)
    np.testing.assert_allclose(r.effort[rest], g.effort[rest], atol=1e-12)      # rnea = gravity at rest
    np.testing.assert_allclose(g.positions, g.q + g.tau_load / K, atol=1e-15)
    assert np.abs(n0.effort).max() == 0 and np.array_equal(n0.positions, n0.q)
    assert np.abs(r.effort - g.effort).max() > 0.1                             # dynamics matter at 3 m/s^2
    f = C.arm_plan(path, cfg, robot, friction=True)
    moving = np.abs(f.dq[:, 0]) > 0.05
    assert np.all(np.sign(f.effort[moving, 0] - g.effort[moving, 0]) == np.sign(f.dq[moving, 0]))
    assert np.abs(f.effort - g.effort).max() <= np.max(cfg.friction.Fs) + 1e-12


def test_unreachable_or_out_of_limits_paths_raise(cfg, robot):
    far = C.TcpPathBuilder(TS, (1.09, 0.0, 1.27)).line_to((3.0, 0.0, 1.27), C.MoveLimits(1, 10, 100, 1000)).build()
    with pytest.raises(C.IKError):
        C.arm_plan(far, cfg, robot)
    tight = cfg.limits
    import dataclasses
    cfg2 = dataclasses.replace(cfg, limits=dataclasses.replace(tight, q_max=np.r_[tight.q_max[:2], [-0.5], tight.q_max[3:]]))
    with pytest.raises(C.IKError, match="joint limits"):
        C.arm_plan(C.ch7_tcp1(), cfg2, robot)


def test_builder_validation():
    b = C.TcpPathBuilder(TS, (1.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="not on a circle"):
        b.arc((1.0, 0.1, 0.9), (1, 0, 0), (0, 0, 1), math.pi, C.CH4_CIRCLE_LIMITS)   # start off the arc plane
    with pytest.raises(ValueError, match="orthonormal"):
        b.arc((1.0, 0.0, 0.9), (1, 0, 0), (1, 0, 1), math.pi, C.CH4_CIRCLE_LIMITS)
    with pytest.raises(ValueError):
        b.rest(1.0).rest_until(0.5)
    with pytest.raises(ValueError):
        C.TcpPathBuilder(TS, (1, 0, 1)).line_to((1, 0, 0.9), C.CH7_LIMITS, rpy1=(0, 0, 0))  # no start RPY
    lim = C.MoveLimits.f27(0.8, 3.0)
    assert (lim.jmax, lim.smax) == (15.0, 75.0)


def test_joint_trajectory_msg_round_trip(cfg, robot):
    """The plan message is what the controller node parses (one point per 1 ms, effort = feedforward)."""
    from flexjoint_control.controller_node import plan_arrays
    pl = C.arm_plan(C.ch5_square(starts=(0.01, 0.3, 0.6, 0.9), t_end=1.2), cfg, robot)
    names = [f"joint{i + 1}" for i in range(6)]
    msg = C.joint_trajectory_msg(pl.positions, names, TS, 5_000_000_123, pl.dq, pl.ddq, pl.effort)
    assert msg.header.stamp.sec == 5 and msg.header.stamp.nanosec == 123
    assert msg.points[1001].time_from_start.sec == 1 and msg.points[1001].time_from_start.nanosec == 1_000_000
    pos, eff = plan_arrays(msg, names, TS)
    np.testing.assert_array_equal(pos, pl.positions)
    np.testing.assert_array_equal(eff, pl.effort)
    np.testing.assert_array_equal(np.array([p.velocities for p in msg.points]), pl.dq)
