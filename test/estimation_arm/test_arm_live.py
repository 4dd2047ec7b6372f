"""The compiled live step (arm.live, ArmEstimator engine 'compiled') against the numpy reference
classes (engine 'python': RoughEstimator, LowPass, StageB, the stacked DiscreteKalmanFilter with the
§8.4 hook). Both compute the same filter; the kernels run per joint where the reference multiplies
12 x 12 block-diagonal matrices, so they round differently: equal to 1e-12 of each quantity's scale."""
import numpy as np
import pytest

from flexjoint_estimation.arm import estimator as AE
from flexjoint_estimation.arm.model import ArmKinematics, StageANominal, load_config
from flexjoint_sim.fanuc import FlexibleArm

pytest.importorskip("numba")


@pytest.fixture(scope="module")
def setup():
    cfg = load_config()
    arm = FlexibleArm(cfg, seed=5)
    m = arm.reset()
    tau0 = arm.gravity_hold_torque()
    rows = []
    for k in range(600):                 # gravity hold + a multi-joint excitation, sensor noise on
        rows.append((m.q_m, m.dq_m, m.tau_m, m.imu_accel, m.imu_gyro))
        t = k * arm.dt
        m = arm.step(tau0 + min(1.0, t / 0.1) * 0.3 * np.sin(2 * np.pi * 2.0 * t + np.arange(cfg.n))
                     * np.array(cfg.limits.tau_max) / 20)
    cols = [np.array(c) for c in zip(*rows)]
    return cols, StageANominal.from_config(cfg), ArmKinematics(cfg)


def _run(est, cols, ddq=None):
    q_m, dq_m, tau_m, f_a, w_g = cols
    out, Q, R = [], [], []
    for k in range(len(q_m)):
        out.append(np.stack(est.step(q_m[k], dq_m[k], tau_m[k], None if ddq is None else ddq[k], f_a[k], w_g[k])))
        q, r = est.covariances()
        Q.append(q)
        R.append(r)
    return np.array(out), np.array(Q), np.array(R)


def _close(a, b, what):
    assert np.array_equal(np.isnan(a), np.isnan(b)), what
    if np.isnan(a).all():                # ddq of the gyro variant
        return
    scale = np.nanmax(np.abs(a))
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-12 * scale, err_msg=what)


@pytest.mark.parametrize("mode", ["online_fix", "online"])
@pytest.mark.parametrize("sensor", ["accel", "imu", "gyro"])
def test_compiled_live_step_equals_the_reference(setup, mode, sensor):
    cols, nom, kin = setup
    s = AE.ArmSettings(mode=mode, sensor_config=sensor)
    ref = _run(AE.ArmEstimator(s, nom, kin, engine="python"), cols)
    new = _run(AE.ArmEstimator(s, nom, kin, engine="compiled"), cols)
    for i, what in enumerate(("q", "dq", "ddq")):
        _close(ref[0][:, i], new[0][:, i], f"{mode} {sensor} {what}")
    _close(ref[1], new[1], f"{mode} {sensor} Q")
    _close(ref[2], new[2], f"{mode} {sensor} R")
    if mode == "online":                 # the adaptation moved Q and R, and they stay SPD
        assert not np.allclose(new[1][-1], new[1][0], rtol=0.1, atol=0)
        assert not np.allclose(new[2][-1], new[2][0], rtol=1e-3, atol=0)
        assert (new[2] > 0).all() and (np.linalg.eigvalsh(new[1].reshape(-1, *new[1].shape[2:])) > 0).all()


def test_compiled_live_step_desired_acceleration_and_reset(setup):
    """qdd_m_source 'desired' (record.ddq_m in Eq. 5.3) and reset() to the start state."""
    cols, nom, kin = setup
    ddq = np.gradient(cols[1], 1e-3, axis=0) + 0.01
    s = AE.ArmSettings(mode="online", qdd_m_source="desired", stage_a_lpf_hz=0.0)
    ref = _run(AE.ArmEstimator(s, nom, kin, engine="python"), cols, ddq)
    est = AE.ArmEstimator(s, nom, kin, engine="compiled")
    _run(est, [c[:50] for c in cols], ddq[:50])
    est.reset()
    new = _run(est, cols, ddq)
    for i, what in enumerate(("q", "dq", "ddq")):
        _close(ref[0][:, i], new[0][:, i], what)
    with pytest.raises(ValueError, match="needed input is missing"):
        est.step(cols[0][0], cols[1][0], cols[2][0], None, cols[3][0], cols[4][0])
