"""ArmStream (arm/stream.py), the ROS-free path of `estimator_node robot:=fanuc_m16ib` (issue 15 item 6):
on complete data it is ArmEstimator.step sample for sample; lost samples are predicted across
(ArmEstimator.coast, both engines); bad input is refused with an event and never crashes or gives a
silent wrong answer; stage D's TCP pose equals the plant's FK of the estimate."""
import numpy as np
import pytest

from flexjoint_estimation.arm import estimator as AE
from flexjoint_estimation.arm.model import ArmKinematics, StageANominal, load_config
from flexjoint_estimation.arm.stream import ArmStream, ArmStreamSettings
from flexjoint_sim.fanuc import FlexibleArm

pytest.importorskip("numba")

DT = 1_000_000
T0 = 5_000_000_000
RATE = 50
AMP = 0.1                          # of each joint's torque limit: a few mrad of motion


@pytest.fixture(scope="module")
def setup():
    cfg = load_config()
    arm = FlexibleArm(cfg, seed=11)
    m = arm.reset()
    tau0 = arm.gravity_hold_torque()
    rows, truth = [], []
    for k in range(1500):                # gravity hold + a multi-joint 2 Hz excitation, sensor noise on
        rows.append((m.q_m_load, m.dq_m_load, m.tau_m, m.imu_gyro, m.imu_accel))
        truth.append(m.truth.q_l)
        t = k * arm.dt
        m = arm.step(tau0 + min(1.0, t / 0.1) * AMP * np.sin(2 * np.pi * 2.0 * t + np.arange(cfg.n))
                     * np.array(cfg.limits.tau_max))
    cols = [np.array(c) for c in zip(*rows)]
    return cols, np.array(truth), StageANominal.from_config(cfg), ArmKinematics(cfg), cfg


def _settings(engine="auto", mode="online", **kw):
    return ArmStreamSettings(AE.ArmSettings(mode=mode, sensor_config="accel"), rate_samples=RATE, engine=engine, **kw)


def _play(stream, cols, names, skip=(), imu_skip=(), imu_first=False, js_nan=()):
    pos, vel, eff, gyr, acc = cols
    out = []
    for k in range(len(pos)):
        t = T0 + k * DT
        p = pos[k].copy()
        if k in js_nan:
            p[2] = np.nan
        js = (t, names, p, vel[k], eff[k])
        if k in skip:
            continue
        if imu_first and k not in imu_skip:
            out += stream.imu(t, gyr[k], acc[k])
        out += stream.joint_state(*js)
        if not imu_first and k not in imu_skip:
            out += stream.imu(t, gyr[k], acc[k])
    return out


def _table(outs):
    return {"k": np.array([(o.t_ns - T0) // DT for o in outs]), "q": np.array([o.q for o in outs]),
            "dq": np.array([o.dq for o in outs]), "var_q": np.array([o.var_q for o in outs])}


@pytest.mark.parametrize("imu_first", [False, True])
def test_complete_data_is_the_live_step(setup, imu_first):
    """Either arrival order; the estimates start after the rate is measured (RATE periods) and are
    ArmEstimator.step from that sample on, bit for bit; the variances are the filter's."""
    cols, _, nom, kin, cfg = setup
    s = ArmStream(_settings(), nom, kin)
    outs = _play(s, cols, cfg.joint_names, imu_first=imu_first)
    tab = _table(outs)
    assert tab["k"][0] == RATE and np.array_equal(tab["k"], np.arange(RATE, len(cols[0])))
    est = AE.ArmEstimator(AE.ArmSettings(mode="online", sensor_config="accel"), nom, kin)
    N = nom.N
    for i, k in enumerate(range(RATE, len(cols[0]))):
        q, dq, _ = est.step(cols[0][k] * N, cols[1][k] * N, cols[2][k], None, cols[4][k], cols[3][k])
        assert np.array_equal(q, tab["q"][i]) and np.array_equal(dq, tab["dq"][i]), k
    assert np.array_equal(est.variances()[0], tab["var_q"][-1])
    assert (tab["var_q"] > 0).all() and s.counts["lost"] == 0 and s.counts["refused"] == 0
    assert not [e for e in s.events if e[1] != "ok"]


def test_tcp_is_the_forward_kinematics_of_the_estimate(setup):
    cols, _, nom, kin, cfg = setup
    s = ArmStream(_settings(), nom, kin)
    o = _play(s, cols, cfg.joint_names)[-1]
    J = kin.tcp_jacobian(o.q)
    p, v, a = kin.tcp(o.q, o.dq, o.ddq)
    np.testing.assert_allclose(o.p, p, rtol=0, atol=1e-12)
    np.testing.assert_allclose(o.twist[:3], v, rtol=0, atol=1e-12)
    np.testing.assert_allclose(o.twist, J @ o.dq, rtol=0, atol=1e-12)
    np.testing.assert_allclose(o.accel[:3], a, rtol=0, atol=1e-10)
    np.testing.assert_allclose(o.pose_cov, J @ np.diag(o.var_q) @ J.T, rtol=1e-12, atol=0)
    assert np.allclose(o.R @ o.R.T, np.eye(3), atol=1e-12)
    # covariances symmetric positive semi-definite, TCP position std of the order of reach x joint std
    for C in (o.pose_cov, o.twist_cov, o.accel_cov):
        assert np.allclose(C, C.T, rtol=0, atol=1e-12 * np.abs(C).max())
        assert np.linalg.eigvalsh(C).min() > -1e-12 * np.abs(C).max()
    assert (o.var_ddq > 0).all()


def _after_gap(setup, engine, gap):
    """(stream, table of the run with `gap` lost, |q - q of the complete run| max after the gap per
    joint, moving joints, their motion), both runs OnlineFix."""
    cols, truth, nom, kin, cfg = setup
    full = _table(_play(ArmStream(_settings(engine, "online_fix"), nom, kin), cols, cfg.joint_names))
    s = ArmStream(_settings(engine, "online_fix"), nom, kin)
    tab = _table(_play(s, cols, cfg.joint_names, skip=gap))
    after, i_full = np.searchsorted(tab["k"], gap[-1] + 1), np.searchsorted(full["k"], gap[-1] + 1)
    motion = np.ptp(truth[RATE:], axis=0)
    d = np.abs(tab["q"][after:] - full["q"][i_full:]).max(axis=0)
    return s, tab, full, after, i_full, d, motion > 1e-3, motion


@pytest.mark.parametrize("engine", ["compiled", "python"])
def test_lost_samples_are_predicted_across(setup, engine):
    """Ten samples lost mid-motion: counted, predicted across (one estimate per received sample,
    none for the lost ones), and the estimate after the gap stays within 1 % of each moving joint's
    motion of the complete run's; the variance grows across the gap and returns to the complete
    run's (fixed Q, R: the Riccati recursion forgets the gap; the online adaptation would carry it
    on for ~N_Q samples)."""
    gap = range(1000, 1010)
    s, tab, full, after, i_full, d, moving, motion = _after_gap(setup, engine, gap)
    assert s.counts["lost"] == 10 and s.counts["reinit"] == 0
    assert not set(gap) & set(tab["k"].tolist()) and len(tab["k"]) == len(full["k"]) - 10
    assert any(e[0] == "lost_samples" for e in s.events)
    assert (d[moving] < 0.01 * motion[moving]).all(), d / motion
    assert tab["var_q"][after, 0] > full["var_q"][i_full, 0]
    assert abs(tab["var_q"][-1, 0] - full["var_q"][-1, 0]) < 0.01 * full["var_q"][-1, 0]


def test_without_the_prediction_across_a_gap_the_bound_fails(setup, monkeypatch):
    """The counterfactual of the test above: with ArmEstimator.coast a no-op (the lost samples
    simply skipped) the same gap leaves a moving joint's estimate more than 1 % of its motion off
    the complete run's, so the 1 % bound above measures the prediction, not a lenient margin."""
    monkeypatch.setattr(AE.ArmEstimator, "coast", lambda self, m: None)
    _, _, _, _, _, d, moving, motion = _after_gap(setup, "compiled", range(1000, 1010))
    assert (d[moving] >= 0.01 * motion[moving]).any(), d / motion


def test_coast_is_the_same_on_both_engines(setup):
    cols, _, nom, kin, cfg = setup
    a = _table(_play(ArmStream(_settings("compiled"), nom, kin), cols, cfg.joint_names, skip=range(700, 705)))
    b = _table(_play(ArmStream(_settings("python"), nom, kin), cols, cfg.joint_names, skip=range(700, 705)))
    assert np.array_equal(a["k"], b["k"])
    for f in ("q", "dq", "var_q"):
        np.testing.assert_allclose(a[f], b[f], rtol=0, atol=1e-11 * np.abs(b[f]).max(), err_msg=f)


def test_bad_input_is_refused_loudly(setup):
    """Unknown joints, NaN, off-grid and late stamps, a time jump back, IMU parts missing or lost:
    each refused or handled with its event; nothing raises."""
    cols, _, nom, kin, cfg = setup
    names = list(cfg.joint_names)
    s = ArmStream(_settings(), nom, kin)
    pos, vel, eff, gyr, acc = cols
    outs = _play(s, [c[:200] for c in cols], names, js_nan={120}, imu_skip={150, 151})
    kinds = {e[0] for e in s.events}
    assert {"nonfinite_sample", "imu_missing", "lost_samples"} <= kinds
    assert s.counts["imu_held"] == 2 and s.counts["lost"] == 1
    held = [o for o in outs if o.imu_held]
    assert [(o.t_ns - T0) // DT for o in held] == [150, 151]
    # extra and reordered joints are fine; a missing one is refused
    t = T0 + 200 * DT
    perm = names[::-1] + ["gripper"]
    s.imu(t, gyr[200], acc[200])
    o = s.joint_state(t, perm, np.r_[pos[200][::-1], 0.0], np.r_[vel[200][::-1], 0.0], np.r_[eff[200][::-1], 0.0])
    assert len(o) == 1
    assert s.joint_state(t + DT, names[:5], pos[201][:5], vel[201][:5], eff[201][:5]) == []
    assert s.events[-1][0] == "bad_joint_names"
    # a NaN IMU sample is refused (its joint_states sample then runs on the held one)
    assert s.imu(t + DT, np.array([np.nan, 0, 0]), acc[201]) == []
    assert s.events[-1][0] == "bad_imu"
    # duplicate / late stamp
    assert s.joint_state(t, names, pos[200], vel[200], eff[200]) == [] and s.events[-1][0] == "late_sample"
    # off the grid by half a period
    assert s.joint_state(t + DT + DT // 2, names, pos[201], vel[201], eff[201]) == []
    s.imu(t + DT + DT // 2, gyr[201], acc[201])
    assert any(e[0] == "off_grid" for e in s.events)
    # the IMU stops: joint_states waits max_wait samples for it, then the previous IMU sample is
    # held up to max_coast samples after the last real one, then no estimate
    s.events.clear()
    got = []
    for k in range(202, 202 + s.s.max_wait + 40):
        got += s.joint_state(T0 + k * DT, names, pos[k], vel[k], eff[k])
    assert any(e[0] == "imu_lost" for e in s.events)
    assert 0 < len(got) <= s.s.max_coast + 1 and all(o.imu_held for o in got)
    # the plant restarted: stamps from 0 again -> measuring the rate, then estimating again
    s2 = ArmStream(_settings(), nom, kin)
    _play(s2, [c[:100] for c in cols], names)
    assert s2.started
    s2.joint_state(T0 - 10 * 10**9, names, pos[0], vel[0], eff[0])
    assert s2.counts["reinit"] == 1 and not s2.started
