"""Sensors (spec01 §6.4, §6.6.2 F18-F25): V25 encoder, IMU model + V26 noise, CompuGauge, PSD."""
import math

import numpy as np
import pytest

from flexjoint_sim import fanuc

EXC_A = np.array([1.5, 2.0, 1.0, 0.3, 0.3, 0.2])
EXC_F = np.array([1.1, 0.9, 1.3, 2.0, 1.7, 2.3])


def test_encoder_V25(cfg):
    assert cfg.sensors.encoder.resolution == pytest.approx(6.2832e-4, abs=1e-8)
    d = 2 * math.pi / 10000
    arm = fanuc.FlexibleArm(cfg)
    rng = np.random.default_rng(4)
    for _ in range(20):
        qm = rng.uniform(-300, 300, 6)
        m = arm.reset(q_l=qm / cfg.drive.N, q_m=qm)
        cnt = m.q_m / d
        np.testing.assert_allclose(cnt, np.round(cnt), atol=1e-6)          # integer counts
        assert np.abs(m.q_m - qm).max() <= d / 2 + 1e-12
        np.testing.assert_allclose(m.q_m_load, m.q_m / cfg.drive.N)
    # quantisation-error variance Delta^2/12 (spec §6.4: 3.2899e-8 rad^2)
    q = rng.uniform(-50, 50, 200000)
    err = np.round(q / d) * d - q
    assert err.var() == pytest.approx(3.2899e-8, rel=0.02)


def test_encoder_backward_difference(cfg):
    arm = fanuc.FlexibleArm(cfg)
    tau0 = arm.gravity_hold_torque()
    prev = arm.sense()
    assert np.all(prev.dq_m == 0)
    steps = []
    for k in range(200):
        m = arm.step(tau0 + EXC_A * np.sin(2 * np.pi * EXC_F * k * 1e-3))
        np.testing.assert_allclose(m.dq_m, (m.q_m - prev.q_m) / 1e-3, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(m.dq_m_load, m.dq_m / cfg.drive.N)
        steps.append(np.round((m.q_m - prev.q_m) / cfg.sensors.encoder.resolution))
        prev = m
    assert np.abs(np.array(steps)).max() >= 1     # the encoder did move by whole counts


def test_imu_stationary_reads_gravity(cfg):
    arm = fanuc.FlexibleArm(cfg)
    tau = arm.gravity_hold_torque()
    acc, gyr = [], []
    for _ in range(3000):
        m = arm.step(tau)
        acc.append(m.imu_accel)
        gyr.append(m.imu_gyro)
    R = m.truth.imu_rotation
    f_true = R.T @ np.array([0, 0, 9.8])                    # f^b = R^T (0 - g_s)
    np.testing.assert_allclose(f_true, [-9.8, 0, 0], atol=1e-9)   # reference mount: IMU x down at home
    se_a = np.sqrt(np.diag(cfg.sensors.imu.accel_cov) / len(acc))
    se_g = np.sqrt(np.diag(cfg.sensors.imu.gyro_cov) / len(gyr))
    assert np.all(np.abs(np.mean(acc, 0) - f_true) < 4.5 * se_a)
    assert np.all(np.abs(np.mean(gyr, 0)) < 4.5 * se_g)


def test_imu_matches_kinematics_of_ground_truth():
    """Noise off: accelerometer = R^T (d2p/dt2 - g) of the ground-truth IMU point and gyro =
    vee(R^T dR/dt), with p, R from the truth stream (central differences, dt = 0.2 ms)."""
    dt = 2e-4
    cfg = fanuc.load_config(overrides={"sensors": {"imu": {"noise": False}}, "friction": {"enabled": False},
                                       "simulation": {"dt": dt}})
    arm = fanuc.FlexibleArm(cfg)
    tau0 = arm.gravity_hold_torque()
    P, R, A, W = [], [], [], []
    for k in range(3000):
        m = arm.step(tau0 + 0.3 * EXC_A * np.sin(2 * np.pi * EXC_F * k * dt))
        P.append(m.truth.imu_position); R.append(m.truth.imu_rotation)
        A.append(m.imu_accel); W.append(m.imu_gyro)
    assert not arm.tripped
    P, R, A, W = map(np.array, (P, R, A, W))
    a_fd = (P[2:] - 2 * P[1:-1] + P[:-2]) / dt ** 2
    f_fd = np.einsum("kji,kj->ki", R[1:-1], a_fd - cfg.gravity)
    Om = np.einsum("kji,kjl->kil", R[1:-1], (R[2:] - R[:-2]) / (2 * dt))
    w_fd = np.stack([Om[:, 2, 1], Om[:, 0, 2], Om[:, 1, 0]], 1)
    ea, ew = np.abs(f_fd - A[1:-1]).max(), np.abs(w_fd - W[1:-1]).max()
    a_dyn = np.abs(a_fd).max()
    print(f"\nIMU vs finite differences: accel err {ea:.2e} m/s^2 (|a| up to {a_dyn:.1f}), "
          f"gyro err {ew:.2e} rad/s (|w| up to {np.abs(W).max():.2f})")
    assert a_dyn > 1.0 and ea < 1e-4 * max(a_dyn, 9.8)      # measured 4.7e-6 m/s^2
    assert ew < 2e-5 * max(1.0, np.abs(W).max())            # measured 1.6e-6 rad/s
    # TCP velocity of the truth stream is the derivative of the TCP position as well
    arm2 = fanuc.FlexibleArm(cfg)
    T = []
    for k in range(400):
        T.append(arm2.step(tau0 + 0.3 * EXC_A * np.sin(2 * np.pi * EXC_F * k * dt)).truth)
    p = np.array([t.tcp_position for t in T])
    v = np.array([t.tcp_velocity for t in T])
    np.testing.assert_allclose((p[2:] - p[:-2]) / (2 * dt), v[1:-1], atol=1e-5)


def test_imu_noise_covariance_V26(cfg):
    """The IMU stream is truth + L xi with xi from the IMU child generator (fixed draw order);
    the sample covariance of 1e5 such samples is Table A.2 within +-10 % (off-diagonals: 10 %
    of sqrt(S_ii S_jj), since e.g. gyro xy is only 1.6 % correlated)."""
    seed = 123
    arm = fanuc.FlexibleArm(cfg, seed=seed)
    tau = arm.gravity_hold_torque()
    si = cfg.sensors.imu
    L = np.zeros((6, 6))
    L[:3, :3], L[3:, 3:] = np.linalg.cholesky(si.gyro_cov), np.linalg.cholesky(si.accel_cov)
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(3)[0])
    rng.standard_normal(6)                           # sample at reset
    for _ in range(500):
        m = arm.step(tau)
        xi = rng.standard_normal(6)
        R = m.truth.imu_rotation
        f_true = m.imu_accel - (L @ xi)[3:]
        np.testing.assert_allclose(f_true, R.T @ np.array([0, 0, 9.8]), atol=1e-6)
        np.testing.assert_allclose(m.imu_gyro, (L @ xi)[:3], atol=1e-9)
    X = (L @ rng.standard_normal((6, 100000))).T
    S = np.cov(X, rowvar=False)
    Sig = np.zeros((6, 6))
    Sig[:3, :3], Sig[3:, 3:] = si.gyro_cov, si.accel_cov
    scale = np.sqrt(np.outer(np.diag(Sig), np.diag(Sig)))
    print("\nV26 max |S - Sigma| / sqrt(Sii Sjj):", (np.abs(S - Sig) / scale).max().round(4))
    assert np.all(np.abs(S - Sig) <= 0.10 * scale)
    assert np.all(np.abs(np.diag(S) / np.diag(Sig) - 1) < 0.10)


def test_imu_bias_option():
    cfg = fanuc.load_config(overrides={"sensors": {"imu": {"noise": False, "gyro_bias": [1e-3] * 3,
                                                           "accel_bias": [0.02] * 3}}})
    arm = fanuc.FlexibleArm(cfg)
    m = arm.step(arm.gravity_hold_torque())
    np.testing.assert_allclose(m.imu_gyro, 1e-3, atol=1e-9)
    np.testing.assert_allclose(m.imu_accel, np.array([-9.8, 0, 0]) + 0.02, atol=1e-6)


def test_compugauge_timing_noise_quantisation(cfg):
    arm = fanuc.FlexibleArm(cfg)
    tau0 = arm.gravity_hold_torque()
    truth, got = {0: arm.sense().truth.tcp_position}, []
    for k in range(1, 200):
        m = arm.step(tau0 + EXC_A * np.sin(2 * np.pi * EXC_F * k * 1e-3))
        truth[k] = m.truth.tcp_position
        if m.cg_new:
            got.append((k, m.cg_stamp, m.cg_position))
        elif k < 10:
            assert np.all(np.isnan(m.cg_position))
    cg = cfg.sensors.compugauge
    assert [g[0] for g in got] == list(range(10, 200, 10))                 # 10 ms period, first at 10 ms
    for k, stamp, p in got:
        assert stamp == pytest.approx((k - 10) * 1e-3)                     # 10 ms latency
        np.testing.assert_allclose(p / cg.resolution, np.round(p / cg.resolution), atol=1e-6)
        err = p - truth[k - 10]
        assert np.all(np.abs(err) <= cg.bias_max + 5 * cg.noise_std + cg.resolution)
    errs = np.array([p - truth[k - 10] for k, _, p in got])
    assert np.abs(errs.mean(0) - arm._cg_bias).max() < 3 * cg.noise_std  # constant bias + white noise


def test_determinism_and_stream_independence(cfg):
    def run(c, seed):
        arm = fanuc.FlexibleArm(c, seed=seed)
        tau0 = arm.gravity_hold_torque()
        out = [arm.step(tau0 + EXC_A * np.sin(2 * np.pi * EXC_F * k * 1e-3)) for k in range(60)]
        return np.array([np.r_[m.imu_gyro, m.imu_accel, m.cg_position] for m in out])
    a, b, c = run(cfg, 5), run(cfg, 5), run(cfg, 6)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a[:, :6], c[:, :6])
    cfg_psd = fanuc.load_config(overrides={"sensors": {"psd": {"enabled": True}}})
    d = run(cfg_psd, 5)
    np.testing.assert_array_equal(a, d)            # enabling the PSD does not shift other streams


def test_psd_markers(cfg):
    c = fanuc.load_config(overrides={"sensors": {"psd": {"enabled": True, "variance": 0.0}}})
    arm = fanuc.FlexibleArm(c)
    m = arm.step(arm.gravity_hold_torque())
    R, p = m.truth.imu_rotation, m.truth.tcp_position
    want = (p + c.sensors.psd.markers_tcp_offset @ R.T)[:, [0, 2]]
    np.testing.assert_allclose(m.psd_xz, want, atol=1e-12)
    assert np.linalg.norm(np.diff(c.sensors.psd.markers_tcp_offset, axis=0)) == pytest.approx(0.12)


def test_psd_variance_per_axis():
    """sensors.psd.variance: one value or [var_a, var_b] (spec 03 Table 4.2 lists X and Z apart)."""
    var = [1.2914e-9, 2.1795e-9]
    c0 = fanuc.load_config(overrides={"sensors": {"psd": {"enabled": True, "variance": 0.0,
                                                          "markers_tcp_offset": [[0.0, 0.0, 0.0]]}}})
    c = fanuc.load_config(overrides={"sensors": {"psd": {"enabled": True, "variance": var,
                                                         "markers_tcp_offset": [[0.0, 0.0, 0.0]]}}})
    a0, a = fanuc.FlexibleArm(c0, seed=1), fanuc.FlexibleArm(c, seed=1)
    tau = a.gravity_hold_torque()
    e = np.array([a.step(tau).psd_xz[0] - a0.step(tau).psd_xz[0] for _ in range(3000)])
    np.testing.assert_allclose(e.var(axis=0), var, rtol=0.08)        # 3000 samples: ~2.6 % std
    for bad in ([1e-9], [1e-9, -1e-9], [1e-9, float("nan")]):
        with pytest.raises(ValueError, match="psd.variance"):
            fanuc.load_config(overrides={"sensors": {"psd": {"variance": bad}}})
