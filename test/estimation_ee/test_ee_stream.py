"""The ee_estimator node's ROS-free core (ee/stream.py): stamped messages in arrival order give the
offline whole-record pass's numbers; the published covariances match the spread of the errors they
describe (Monte Carlo through the exact recovery); bad IMU / vision samples are refused by kind."""
import numpy as np
import pytest
from _ee_synth import vision_record

from flexjoint_estimation.ee.mdkkf import recover_series
from flexjoint_estimation.ee.model import EESettings, recover
from flexjoint_estimation.ee.record import EERecord, run_mdkkf
from flexjoint_estimation.ee.stream import EEStream, StreamSettings, outputs

T0 = 5 * 10**9          # stamp of step 0 (ns)
DT = 1_000_000


@pytest.fixture(scope="module")
def rec(p2p_traj, settings):
    return vision_record(p2p_traj, settings, seed=11)


def feed(rec, cfg, imu_ok=None, vision=None):
    """Messages in arrival order (per step the IMU, then the vision samples delivered then), as the
    plant publishes them; returns the stream and its outputs {k: Output}."""
    st = EEStream(cfg, lambda t: rec.R0)
    vision = vision if vision is not None else list(zip(rec.pos_stamp, rec.pos_arrival, rec.pos))
    by_arrival: dict = {}
    for j, a, z in vision:
        by_arrival.setdefault(int(a), []).append((int(j), z))
    out = {}
    for k in range(rec.T):
        w, f = rec.gyro[k], rec.accel[k]
        if imu_ok is not None and not imu_ok(k):
            w = np.array([np.nan, 0.0, 0.0])
        for o in st.imu(T0 + k * DT, w, f):
            out[o.k] = o
        for j, z in by_arrival.get(k, ()):
            st.vision(T0 + j * DT, z)
    return st, out


def cfg_of(s: EESettings, **kw):
    filt = dict(lever_arm=s.lever_arm, gravity=s.gravity, gyro_cov=s.gyro_cov, accel_cov=s.accel_cov,
                position_cov=s.position_cov, P0_diag=s.P0_diag)
    return StreamSettings(filter=filt, **kw)


def test_stream_equals_the_offline_pass(rec, settings):
    """Real-time outputs bit for bit equal to run_mdkkf's compiled pass from the first output on,
    the off-line output (50 ms back) equal to its recomputed log."""
    cfg = cfg_of(settings)
    st, out = feed(rec, cfg)
    # vision delivered while the IMU period is still measured (the first rate_samples steps) is
    # dropped: the offline reference gets the samples from there on. A sample received after IMU
    # step k's output enters the output of step k + 1: that is its arrival step for the offline pass
    use = rec.pos_arrival >= cfg.rate_samples - 1
    assert st.Ts_ns == DT and st.f.k_start == int(rec.pos_stamp[use].min())
    assert [e[0] for e in st.events].count("vision_before_rate") == int((~use).sum())
    ref = run_mdkkf(EERecord(rec.Ts, rec.gyro, rec.accel, rec.pos_stamp[use], rec.pos_arrival[use] + 1, rec.pos[use],
                             rec.R0, rec.truth), settings)
    ks = sorted(out)
    assert ks[0] == int(rec.pos_arrival[use].min()) + 1 and ks[-1] == rec.T - 1
    p = np.array([out[k].rt.p_tcp for k in ks])
    v = np.array([out[k].rt.v_tcp for k in ks])
    np.testing.assert_array_equal(p, ref["rt"].p_tcp[ks])
    # the filter state is bit-equal (p above, the covariance below); v_TCP = v_wr + R (w x r) is
    # summed per sample here and vectorised (einsum) there: a few roundings of |v| <= 1 m/s
    np.testing.assert_allclose(v, ref["rt"].v_tcp[ks], rtol=0, atol=1e-14)
    np.testing.assert_array_equal(np.array([out[k].rt.P_diag for k in ks]), ref["rt"].P_diag[ks])
    off = [k for k in ks if out[k].offline is not None]
    assert off and all(out[k].offline.k == k - 50 for k in off)
    po = np.array([out[k].offline.p_tcp for k in off])
    np.testing.assert_allclose(po, ref["off"].p_tcp[np.array(off) - 50], rtol=0, atol=1e-12)
    assert st.f.counts["fused"] == int(use.sum()) and not [e for e in st.events if e[1] != "ok"]
    assert abs(np.median(st.delays) - 0.010) < 1e-12


def test_nan_imu_refused_and_filled(rec, settings):
    """A NaN sample is refused (counted), the step filled from the previous sample, nothing NaN."""
    bad = {1500, 1501, 2200}
    st, out = feed(rec, cfg_of(settings), imu_ok=lambda k: k not in bad)
    kinds = [e[0] for e in st.events]
    assert kinds.count("imu_nonfinite") == 3 and kinds.count("imu_gap") == 2
    assert all(np.isfinite(o.rt.vec).all() for o in out.values())
    assert sorted(out) == list(range(min(out), rec.T))
    _, clean = feed(rec, cfg_of(settings))
    ks = sorted(out)
    assert ks == sorted(clean)
    err = lambda o: np.linalg.norm(np.array([o[k].rt.p_tcp for k in ks]) - rec.truth.p_tcp[ks], axis=1)  # noqa: E731
    e_nan, e_clean = err(out), err(clean)
    d = np.array([np.abs(out[k].rt.p_tcp - clean[k].rt.p_tcp).max() for k in ks])
    print(f"\nNaN run vs clean: max |dp| {d.max() * 1e3:.4f} mm; RMS error {np.sqrt(np.mean(e_nan ** 2)) * 1e3:.4f} "
          f"vs {np.sqrt(np.mean(e_clean ** 2)) * 1e3:.4f} mm")
    assert (d[np.array(ks) < 1500] == 0).all()                   # untouched before the first NaN
    assert np.sqrt(np.mean(e_nan ** 2)) < 1.05 * np.sqrt(np.mean(e_clean ** 2))


def test_stale_duplicate_out_of_order_and_late_are_reported(rec, settings):
    cfg = cfg_of(settings)
    n = int((rec.pos_arrival >= cfg.rate_samples - 1).sum())         # delivered once the rate is known
    vis = {i: (j, a, z) for i, (j, a, z) in enumerate(zip(rec.pos_stamp, rec.pos_arrival, rec.pos))}
    extra = [(rec.pos_stamp[100], rec.pos_arrival[100] + 2, rec.pos[100] + 0.01)]      # duplicate, other value
    vis[120] = (rec.pos_stamp[120], rec.pos_stamp[120] + 400, rec.pos[120])            # older than the horizon
    vis[150] = (rec.pos_stamp[150], rec.pos_arrival[151] + 1, rec.pos[150])            # after the next one
    vis[200] = (rec.pos_stamp[200], rec.pos_stamp[200] + 35, rec.pos[200])             # 35 ms late
    st, _ = feed(rec, cfg, vision=list(vis.values()) + extra)
    kinds = [e[0] for e in st.events]
    # the 35 ms late sample also arrives after two newer ones (out of order as well); the one
    # delivered after the next is 21 ms late (late as well)
    for k, n_k in (("vision_duplicate", 1), ("vision_stale", 1), ("vision_out_of_order", 2), ("vision_late", 2)):
        assert kinds.count(k) == n_k, (k, kinds)
    assert st.f.counts["fused"] == n - 1 and st.f.counts["duplicate"] == 1 and st.f.counts["stale"] == 1


def test_vision_lost_reported_and_back(rec, settings):
    t = rec.pos_stamp * rec.Ts
    keep = ~((t >= 1.0) & (t < 2.0))
    st, out = feed(rec, cfg_of(settings), vision=list(zip(rec.pos_stamp[keep], rec.pos_arrival[keep], rec.pos[keep])))
    kinds = [e[0] for e in st.events]
    assert kinds.count("vision_lost") == 1 and kinds.count("vision_back") == 1
    var = np.array([out[k].rt.var_p for k in range(1100, 2000)])
    assert (np.diff(var) > 0).all()


def test_not_at_rest_waits(rec, settings):
    cfg = cfg_of(settings, rest_gyro_max=1e-6)
    st, out = feed(rec, cfg)
    assert not out and "not_at_rest" in [e[0] for e in st.events]


def test_published_covariances_match_monte_carlo(settings):
    """Sample the error state e ~ N(0, P) and the gyro / accelerometer noise, recover (4.17)
    exactly, and compare the spread of the published quantities with the published covariances
    (first order: with these small errors the MC agrees to its own scatter, ~1 % at N = 20000;
    the bound 5 % of sqrt(C_ii C_jj)). The quaternion is checked against scipy."""
    from scipy.spatial.transform import Rotation
    rng = np.random.default_rng(3)
    s = settings
    A = rng.standard_normal((9, 9)) * np.r_[np.full(3, 1e-4), np.full(3, 3e-3), np.full(3, 2e-3)][:, None]
    P = A @ A.T
    R = Rotation.from_rotvec([0.3, -2.0, 0.5]).as_matrix()
    po, vo = np.array([1.0, 0.1, 0.8]), np.array([0.3, -0.2, 0.4])
    w, f = np.array([0.5, -0.3, 0.8]), np.array([1.0, 0.5, 9.0])
    r = s.lever_arm
    w_old, dtN = w - np.array([0.02, -0.01, 0.015]), 0.01         # the gyro 10 steps back
    # truth = the recovery with dx^ = dx (here 0); the estimate errs by e
    est = outputs(po, vo, R, np.zeros(9), P, w, f, s, w_old=w_old, dtN=dtN)
    p0, v0, R0 = recover(po, vo, R, np.zeros(9))
    np.testing.assert_allclose(est.p_tcp, p0, rtol=0, atol=1e-15)
    q = Rotation.from_matrix(R0).as_quat()
    assert min(np.abs(est.quat - q).max(), np.abs(est.quat + q).max()) < 1e-12
    N = 20000
    E = rng.multivariate_normal(np.zeros(9), P, N)
    nw = rng.multivariate_normal(np.zeros(3), s.gyro_cov, N)
    nf = rng.multivariate_normal(np.zeros(3), s.accel_cov, N)
    p, v, Rh = recover_series(np.tile(po, (N, 1)), np.tile(vo, (N, 1)), np.tile(R, (N, 1, 1)), E)
    wm, fm = w + nw, f + nf
    ep = p - p0
    erot = Rotation.from_matrix(Rh @ R0.T).as_rotvec()
    RhT = np.swapaxes(Rh, 1, 2)
    evb = np.einsum("kij,kj->ki", RhT, v + np.einsum("kij,kj->ki", Rh, np.cross(wm, r))) - est.v_body
    ea = np.einsum("kij,kj->ki", Rh, fm) + s.gravity - est.a_wr
    # TCP acceleration: a_wr + R^ (alpha x r + w x (w x r)), alpha from the gyro dtN back (own noise)
    al = (wm - (w_old + rng.multivariate_normal(np.zeros(3), s.gyro_cov, N))) / dtN
    u = fm + np.cross(al, r) + np.cross(wm, np.cross(wm, r))
    e6 = np.c_[np.einsum("kij,kj->ki", Rh, u) + s.gravity - est.a_tcp, np.einsum("kij,kj->ki", Rh, al) - est.alpha]
    al0 = (w - w_old) / dtN
    np.testing.assert_allclose(est.alpha, R0 @ al0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(est.a_tcp, R0 @ (f + np.cross(al0, r) + np.cross(w, np.cross(w, r))) + s.gravity,
                               rtol=0, atol=1e-12)
    pose = est.pose_cov
    for name, C_mc, C in (("pose", np.cov(np.c_[ep, erot].T), pose), ("twist", np.cov(np.c_[evb, nw].T), est.twist_cov),
                          ("accel", np.cov(ea.T), est.accel_cov), ("accel6", np.cov(e6.T), est.accel6_cov)):
        scale = np.sqrt(np.outer(np.diag(C), np.diag(C)))
        err = np.abs(C_mc - C) / scale
        assert err.max() < 0.05, (name, err.max())
    # the sign of the position-rotation cross block matters: flipping it must fail
    flipped = pose.copy()
    flipped[:3, 3:] *= -1
    flipped[3:, :3] *= -1
    scale = np.sqrt(np.outer(np.diag(pose), np.diag(pose)))
    assert (np.abs(np.cov(np.c_[ep, erot].T) - flipped) / scale).max() > 0.1


def test_tcp_acceleration_error_is_what_its_covariance_says(rec, settings):
    """ee/mdkkf/accel on a noisy record: the TCP's linear acceleration (IMU point + alpha x r +
    w x (w x r)) against the truth's (the derivative of the true TCP velocity) errs by what the
    published covariance says, RMS within 15 %, for a short and the default gyro-difference window
    (the short one is dominated by the differentiated gyro noise through the lever arm); before
    the window has filled, alpha is 0 with a huge variance."""
    a_true = np.gradient(rec.truth.v_tcp, rec.Ts, axis=0)
    for win in (0.01, StreamSettings().alpha_window_s):
        st, out = feed(rec, cfg_of(settings, alpha_window_s=win))
        ks = np.array(sorted(out))
        N = int(round(win / rec.Ts))
        k0 = st.f.k_start
        early = [k for k in ks if k - N < k0]            # outputs start ~11 steps after k0
        assert early or N <= 11
        assert all(np.array_equal(out[k].rt.alpha, np.zeros(3)) and out[k].rt.accel6_cov[3, 3] > 0.99e6 for k in early)
        use = ks[(ks - N >= k0) & (ks < rec.T - 1)]
        e = np.array([out[k].rt.a_tcp for k in use]) - a_true[use]
        pred = np.mean([np.trace(out[k].rt.accel6_cov[:3, :3]) for k in use])
        ratio = np.sqrt(np.mean(np.sum(e ** 2, axis=1)) / pred)
        print(f"window {win * 1e3:g} ms: RMS |a_TCP error| {np.sqrt(np.mean(np.sum(e ** 2, axis=1))):.3f} m/s^2, "
              f"predicted {np.sqrt(pred):.3f} (ratio {ratio:.3f})")
        assert 0.85 < ratio < 1.15


def test_tcp_acceleration_covariance_keeps_the_gyro_correlation(settings):
    """The gyro sample w enters alpha = (w - w_old) / dtN and w x (w x r): the two share its noise,
    Cov(n_alpha, n_w) = Sigma_w / dtN. At a fast rotation and a long lever arm that term moves the
    TCP acceleration's covariance by more than the Monte Carlo bound: the published covariance
    matches the correlated Monte Carlo and not one with the current gyro noise drawn twice."""
    rng = np.random.default_rng(5)
    s = settings.replace(lever_arm=np.array([0.4, -0.2, 0.3]))
    R = np.eye(3)
    w, w_old, f, dtN = np.array([6.0, -4.0, 8.0]), np.array([5.9, -4.1, 8.2]), np.array([1.0, 0.5, 9.0]), 0.02
    est = outputs(np.zeros(3), np.zeros(3), R, np.zeros(9), np.zeros((9, 9)), w, f, s, w_old=w_old, dtN=dtN)
    N, r = 40000, s.lever_arm
    g = lambda: rng.multivariate_normal(np.zeros(3), s.gyro_cov, N)   # noqa: E731
    nw, nw_old, nw_twin = g(), g(), g()
    fm = f + rng.multivariate_normal(np.zeros(3), s.accel_cov, N)

    def spread(n_in_alpha):
        al = (w + n_in_alpha - (w_old + nw_old)) / dtN
        wm = w + nw
        return np.cov(np.c_[fm + np.cross(al, r) + np.cross(wm, np.cross(wm, r)), al].T)
    C = est.accel6_cov
    scale = np.sqrt(np.outer(np.diag(C), np.diag(C)))
    same, twice = ((np.abs(spread(n) - C) / scale).max() for n in (nw, nw_twin))
    print(f"\nmax |MC - C| / sqrt(Cii Cjj): correlated {same:.3f}, current gyro noise drawn twice {twice:.3f}")
    assert same < 0.05 and twice > 0.1


def test_alpha_window_within_the_horizon(rec, settings):
    """alpha_window_s must lie below the horizon (the gyro sample it reaches back to is in the
    ring): horizon 100 ms, lag 80 ms, window 90 ms runs, alpha from the gyro 90 steps back. The
    off-line output carries no acceleration (ee/mdkkf/odom_offline has none), so none is computed."""
    from scipy.spatial.transform import Rotation
    with pytest.raises(ValueError, match="alpha_window_s"):
        cfg_of(settings, alpha_window_s=0.1, horizon_s=0.1)
    st, out = feed(rec, cfg_of(settings, horizon_s=0.1, offline_lag_s=0.08, alpha_window_s=0.09))
    G, k0 = rec.gyro, st.f.k_start
    checked = 0
    for k, o in out.items():
        if o.offline is not None:
            assert np.isnan(o.offline.a_tcp).all() and np.isnan(o.offline.accel6_cov).all()
            assert np.isfinite(o.offline.p_tcp).all()
        e = o.rt
        if e.k - 90 < k0:
            continue
        Rh = Rotation.from_quat(e.quat).as_matrix()
        np.testing.assert_allclose(Rh.T @ e.alpha, (G[e.k] - G[e.k - 90]) / (90 * rec.Ts), rtol=0, atol=1e-9)
        checked += 1
    assert checked > rec.T - k0 - 200
