"""The MD-KKF (spec 03 §5) on Mode K records: the correction in its familiar Kalman form, the
delay procedure of Eq. (4.16) / Remark 4.2, out-of-order samples, the compiled whole-record pass
against the per-sample calls, the pre-computed gain schedule, Variant B, the history-replay
baseline B4, dropouts and bad input."""
import numpy as np
import pytest
from _ee_synth import vision_record

from flexjoint_estimation.ee.baselines import HistoryReplayFilter, differentiated_velocity, held_position
from flexjoint_estimation.ee.mdkkf import MDKKF, Reference
from flexjoint_estimation.ee.record import EERecord, metrics, run_history_replay, run_mdkkf
from flexjoint_estimation.ee.sensors import triangulate_two_markers


@pytest.fixture(scope="module")
def rec10(p2p_traj, settings):
    return vision_record(p2p_traj, settings, seed=3)


def _redelivered(rec, D):
    return EERecord(rec.Ts, rec.gyro, rec.accel, rec.pos_stamp, rec.pos_stamp + D, rec.pos, rec.R0, rec.truth)


def test_correction_is_the_familiar_kalman_form(settings):
    """§5.4 sanity form: p^ = p^- + K (z - p^-), K = M_pp (M_pp + V)^-1, p^- = p^o - dp^o."""
    f = MDKKF(settings)
    R0 = np.diag([-1.0, 1.0, -1.0])
    f.start(0, R0, np.array([1.0, 0.0, 1.2]))
    rng = np.random.default_rng(0)
    for k in range(1, 40):
        f.imu(k, 0.01 * rng.normal(size=3), -R0.T @ settings.gravity + 0.1 * rng.normal(size=3))
    f.position(39, np.array([1.0, 0.0, 1.2]))            # one correction -> dx != 0
    for k in range(40, 60):
        f.imu(k, 0.01 * rng.normal(size=3), -R0.T @ settings.gravity + 0.1 * rng.normal(size=3))
    before = f.estimate()
    M = f.covariance()
    z = before.p_tcp + np.array([2e-4, -1e-4, 3e-4])
    assert f.position(59, z) == "fused"
    K = M[:3, :3] @ np.linalg.inv(M[:3, :3] + settings.position_cov)
    np.testing.assert_allclose(f.estimate().p_tcp, before.p_tcp + K @ (z - before.p_tcp), atol=1e-15)


def test_delayed_offline_output_equals_undelayed_filter(rec10, settings):
    """Eq. (4.16) + the four-step procedure: with a delay of D steps, the off-line (recomputed)
    output equals, step by step, the output of the same filter fed without delay; the real-time
    output lags it (measurements up to k - D only, Remark 4.2)."""
    d10 = run_mdkkf(rec10, settings)
    d0 = run_mdkkf(_redelivered(rec10, 0), settings)
    np.testing.assert_allclose(d10["off"].p_tcp, d0["rt"].p_tcp, rtol=0, atol=1e-11)
    np.testing.assert_allclose(d10["off"].v_tcp, d0["rt"].v_tcp, rtol=0, atol=1e-10)
    np.testing.assert_allclose(d10["off"].R, d0["rt"].R, rtol=0, atol=1e-12)
    np.testing.assert_allclose(d10["off"].P_diag, d0["rt"].P_diag, rtol=1e-10, atol=0)
    assert d10["reruns"] == 10 * len(rec10.pos_stamp)          # D mat-vecs per correction (§5.12)
    m_rt, m_off = metrics(rec10, d10["rt"]), metrics(rec10, d10["off"])
    assert m_off["pos_rms"] < m_rt["pos_rms"]
    # a delay of 50 steps (> N_v: corrections overlap) still recomputes to the same off-line result
    # (the last samples would arrive after the record ends: compare up to there)
    d50 = run_mdkkf(_redelivered(rec10, 50), settings)
    np.testing.assert_allclose(d50["off"].p_tcp[:-60], d0["rt"].p_tcp[:-60], rtol=0, atol=1e-11)


def test_out_of_order_samples_fused_in_stamp_order(rec10, settings):
    """Samples delivered out of order (within the horizon) end in the same state as in order."""
    arr = rec10.pos_arrival.copy()
    arr[1::2] += 7                      # every second sample arrives after its successor
    swapped = EERecord(rec10.Ts, rec10.gyro, rec10.accel, rec10.pos_stamp, arr, rec10.pos, rec10.R0, rec10.truth)
    a, b = run_mdkkf(rec10, settings), run_mdkkf(swapped, settings)
    np.testing.assert_allclose(b["off"].p_tcp[:-30], a["off"].p_tcp[:-30], rtol=0, atol=1e-11)
    # real time: equal wherever both have received the same samples (late one in, next not yet)
    ks = rec10.pos_stamp[1::2] + 18
    ks = ks[ks < rec10.T]
    np.testing.assert_allclose(b["rt"].p_tcp[ks], a["rt"].p_tcp[ks], rtol=0, atol=1e-11)
    assert b["rt"].counts["fused"] == a["rt"].counts["fused"] - 1      # the last late one never arrives


@pytest.mark.parametrize("variant", ["A", "B"])
def test_compiled_record_pass_equals_per_sample_calls(rec10, settings, variant):
    s = settings.replace(variant=variant)
    a, b = run_mdkkf(rec10, s), run_mdkkf(rec10, s, live=True)
    for k in ("rt", "off"):
        np.testing.assert_array_equal(a[k].p_tcp, b[k].p_tcp)
        np.testing.assert_array_equal(a[k].R, b[k].R)
    c, d = run_history_replay(rec10, s), run_history_replay(rec10, s, live=True)
    np.testing.assert_array_equal(c.p_tcp, d.p_tcp)


def test_precomputed_schedule_equals_live_covariance(rec10, settings, p2p_traj):
    """offline_reference: the seed's pre-computed gains (Reference.schedule) give the same
    estimates as the run-time covariance recursion on the same reference linearisation."""
    wb, fb, _ = p2p_traj.imu_truth(settings.lever_arm, settings.gravity)
    s = settings.replace(gain_mode="offline_reference")
    live = run_mdkkf(rec10, s, Reference(p2p_traj.R, wb, fb, settings))
    pre = run_mdkkf(rec10, s, Reference(p2p_traj.R, wb, fb, settings).schedule(10, 0))
    np.testing.assert_allclose(pre["rt"].p_tcp, live["rt"].p_tcp, rtol=0, atol=1e-11)
    np.testing.assert_allclose(pre["off"].v_tcp, live["off"].v_tcp, rtol=0, atol=1e-10)
    assert pre["reruns"] == live["reruns"]
    # a sample off the schedule is refused (the pre-computed gains do not know it)
    f = MDKKF(s, Reference(p2p_traj.R, wb, fb, settings).schedule(10, 0))
    f.start(0, p2p_traj.R[0], p2p_traj.p[0])
    for k in range(1, 20):
        f.imu(k, wb[k], fb[k])
    assert f.position(15, p2p_traj.p[15]) == "off_schedule"
    assert f.position(10, p2p_traj.p[10]) == "fused"


def test_variant_b_matches_variant_a_to_first_order(rec10, settings):
    a = metrics(rec10, run_mdkkf(rec10, settings)["rt"])
    b = metrics(rec10, run_mdkkf(rec10, settings.replace(variant="B"))["rt"])
    for k in ("pos_rms", "vel_rms", "rot_rms"):
        assert b[k] == pytest.approx(a[k], rel=0.03), k


def test_history_replay_equals_variant_b_without_delay(rec10, settings):
    """Without delay nothing is replayed and B4 is the closed-loop error-state filter, i.e. the
    MD-KKF's Variant B with online gains: the same numbers to rounding. With a delay, B4
    re-integrates the navigation solution where the MD-KKF re-runs only dx: close, not equal."""
    r0 = _redelivered(rec10, 0)
    b4 = run_history_replay(r0, settings)
    mb = run_mdkkf(r0, settings.replace(variant="B"))["rt"]
    np.testing.assert_allclose(b4.p_tcp, mb.p_tcp, rtol=0, atol=1e-10)
    np.testing.assert_allclose(b4.R, mb.R, rtol=0, atol=1e-10)
    assert b4.counts["replayed_steps"] == 0
    b4d = run_history_replay(rec10, settings)
    assert b4d.counts["replayed_steps"] == 11 * (len(rec10.pos_stamp) - 1) + 10
    ma, m4 = metrics(rec10, run_mdkkf(rec10, settings)["rt"]), metrics(rec10, b4d)
    for k in ("pos_rms", "vel_rms", "rot_rms"):
        assert m4[k] == pytest.approx(ma[k], rel=0.05), k


def test_dropout_coasts_with_growing_covariance(rec10, settings):
    """1 s without vision: the position variance grows monotonically, the estimate coasts on the
    IMU, and after the samples return the error is back to its nominal level within 1 s."""
    t = rec10.pos_stamp * rec10.Ts
    keep = ~((t >= 1.0) & (t < 2.0))
    gap = EERecord(rec10.Ts, rec10.gyro, rec10.accel, rec10.pos_stamp[keep], rec10.pos_arrival[keep],
                   rec10.pos[keep], rec10.R0, rec10.truth)
    out = run_mdkkf(gap, settings)["rt"]
    ref = run_mdkkf(rec10, settings)["rt"]
    k0, k1 = int(1.01 / rec10.Ts), int(2.0 / rec10.Ts)
    Pp = out.P_diag[k0:k1, 0:3].sum(axis=1)
    assert (np.diff(Pp) > 0).all()
    assert Pp[-1] > 30 * ref.P_diag[k1 - 1, 0:3].sum()
    e = np.linalg.norm(out.p_tcp - rec10.truth.p_tcp, axis=1)
    e_ref = np.linalg.norm(ref.p_tcp - rec10.truth.p_tcp, axis=1)
    assert e[k1 - 1] > 5 * np.sqrt(np.mean(e_ref[k0:k1] ** 2))      # it did coast
    after = slice(int(3.0 / rec10.Ts), None)                         # 1 s after the samples return
    assert np.sqrt(np.mean(e[after] ** 2)) < 1.5 * np.sqrt(np.mean(e_ref[after] ** 2))


def test_bad_input_leaves_the_filter_untouched(settings):
    f = MDKKF(settings)
    R0 = np.diag([-1.0, 1.0, -1.0])
    with pytest.raises(RuntimeError):
        f.imu(1, np.zeros(3), np.zeros(3))
    assert f.position(0, np.zeros(3)) == "too_early"
    f.start(100, R0, np.array([1.0, 0.0, 1.0]))
    fb = -R0.T @ settings.gravity
    for k in range(101, 120):
        f.imu(k, np.zeros(3), fb)
    snap = f.state_now()
    with pytest.raises(ValueError, match="non-finite"):
        f.imu(120, np.array([np.nan, 0.0, 0.0]), fb)
    with pytest.raises(ValueError, match="step 125 after 119"):
        f.imu(125, np.zeros(3), fb)
    for a, b in zip(snap, f.state_now()):
        np.testing.assert_array_equal(a, b)
    assert f.position(110, np.array([np.nan, 0, 1])) == "nonfinite"
    assert f.position(99, np.array([1.0, 0, 1])) == "before_start"
    assert f.position(110, np.array([1.0, 0, 1])) == "fused"
    assert f.position(110, np.array([1.0, 0, 1])) == "duplicate"
    for a, b in zip(snap[:3], f.state_now()[:3]):                    # the open loop is not corrected
        np.testing.assert_array_equal(a, b)
    assert f.position(122, np.array([1.0, 0, 1])) == "pending"      # captured after the newest IMU
    for k in range(120, 123):
        f.imu(k, np.zeros(3), fb)
    assert f.counts["fused"] == 2 and f.last_fused == 122
    for k in range(123, 123 + settings.horizon_steps + 5):
        f.imu(k, np.zeros(3), fb)
    assert f.position(125, np.array([1.0, 0, 1])) == "stale"        # older than the horizon
    with pytest.raises(ValueError, match="Reference"):
        MDKKF(settings.replace(gain_mode="offline_reference"))


def test_history_replay_bad_input(settings):
    f = HistoryReplayFilter(settings)
    R0 = np.diag([-1.0, 1.0, -1.0])
    f.start(0, R0, np.array([1.0, 0.0, 1.0]))
    fb = -R0.T @ settings.gravity
    for k in range(1, 30):
        f.imu(k, np.zeros(3), fb)
    with pytest.raises(ValueError):
        f.imu(30, np.array([0.0, np.inf, 0.0]), fb)
    assert f.position(10, np.array([1.0, 0.0, 1.0])) == "fused"
    assert f.position(10, np.array([1.0, 0.0, 1.0])) == "duplicate"
    assert f.position(5, np.array([np.nan, 0.0, 1.0])) == "nonfinite"
    assert f.replayed_steps == 20


def test_baselines_held_and_differentiated():
    st = np.array([0, 10, 20, 30])
    z = np.array([[0.0, 0, 0], [1.0, 0, 0], [3.0, 0, 0], [6.0, 0, 0]])
    b1 = held_position(45, st, st + 10, z)
    assert np.isnan(b1[9]).all() and (b1[10:20, 0] == 0).all() and (b1[40:, 0] == 6).all()
    b2 = differentiated_velocity(45, st, st + 10, z, 1e-3)
    assert np.isnan(b2[19]).all() and b2[20, 0] == pytest.approx(100.0) and b2[44, 0] == pytest.approx(300.0)


def test_two_marker_triangulation_exact_without_noise():
    """§3.7.3: rotation about y only; the TCP and beta are recovered exactly."""
    R0 = np.diag([-1.0, 1.0, -1.0])
    d1, d2 = np.array([-0.06, 0.0, -0.05]), np.array([0.06, 0.0, -0.05])
    rng = np.random.default_rng(0)
    for beta in rng.uniform(-0.6, 0.6, 10):
        c, s = np.cos(beta), np.sin(beta)
        R = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]) @ R0
        p = np.array([0.9, 0.0, 0.7]) + rng.normal(size=3) * 0.05
        m1, m2 = (p + R @ d1)[[0, 2]], (p + R @ d2)[[0, 2]]
        tcp, b = triangulate_two_markers(m1, m2, d1, d2, R0, fictitious=0.0)
        np.testing.assert_allclose(tcp[[0, 2]], p[[0, 2]], atol=1e-14)
        assert tcp[1] == 0.0 and b == pytest.approx(beta, abs=1e-14)
