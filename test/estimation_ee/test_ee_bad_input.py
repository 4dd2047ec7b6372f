"""Bad vision and IMU data in whole records (issue 16, "bad input"): vision 30 ms late, 5 s of vision
lost then back, duplicate and out-of-order stamps, samples older than the horizon, NaN in the IMU,
a sample delivered before its own stamp. Each is handled (the same answer as clean data, or a
coast whose covariance says so and a re-convergence within 1 s) or refused with a message."""
import numpy as np
import pytest
from _ee_synth import vision_record

from flexjoint_estimation.ee.kinematic import from_tcp_path
from flexjoint_estimation.ee.record import EERecord, run_history_replay, run_mdkkf
from flexjoint_sim import cartesian


@pytest.fixture(scope="module")
def rec(p2p_traj, settings):
    return vision_record(p2p_traj, settings, seed=5)


@pytest.fixture(scope="module")
def rec_long(settings):
    """S1's full 7 s move (Mode K): long enough for a 5 s dropout and 1 s after it."""
    return vision_record(from_tcp_path(cartesian.ch4_p2p()), settings, seed=6)


def _with(rec, stamps, arrivals, pos):
    return EERecord(rec.Ts, rec.gyro, rec.accel, np.asarray(stamps), np.asarray(arrivals), np.asarray(pos),
                    rec.R0, rec.truth)


def _err(series, rec):
    return (np.linalg.norm(series.p_tcp - rec.truth.p_tcp, axis=1),
            np.linalg.norm(series.v_tcp - rec.truth.v_tcp, axis=1))


def _rms(x):
    return float(np.sqrt(np.mean(x ** 2)))


def test_vision_30_ms_late_is_fused_at_its_stamp(rec, settings):
    """30 ms instead of 10 ms: every sample fused (none stale), the off-line output is the same
    filter (Eq. 4.16 re-runs from the stamp), the real-time error stays near the 10 ms one."""
    late = _with(rec, rec.pos_stamp, rec.pos_stamp + 30, rec.pos)
    out, ref = run_mdkkf(late, settings), run_mdkkf(rec, settings)
    n_fused = int(((rec.pos_stamp + 30) < rec.T).sum())
    assert out["rt"].counts["fused"] == n_fused and out["rt"].counts["stale"] == 0
    k = slice(int(0.1 / rec.Ts), int(rec.pos_stamp[-1]) - 40)        # steps every sample of both has reached
    np.testing.assert_allclose(out["off"].p_tcp[k], ref["off"].p_tcp[k], atol=1e-9)
    ep, ev = _err(out["rt"], rec)
    ep0, ev0 = _err(ref["rt"], rec)
    assert _rms(ep[k]) < 2.0 * _rms(ep0[k]) and _rms(ev[k]) < 1.5 * _rms(ev0[k])
    b4 = run_history_replay(late, settings)                            # B4 on the same data: same answer
    np.testing.assert_allclose(_rms(_err(b4, rec)[0][k]), _rms(ep[k]), rtol=0.1)


def test_five_seconds_without_vision_coast_then_reconverge(rec_long, settings):
    r = rec_long
    t = r.pos_stamp * r.Ts
    keep = ~((t >= 1.0) & (t < 6.0))
    gap = _with(r, r.pos_stamp[keep], r.pos_arrival[keep], r.pos[keep])
    out, ref = run_mdkkf(gap, settings)["rt"], run_mdkkf(r, settings)["rt"]
    k0, k1 = int(1.02 / r.Ts), int(6.0 / r.Ts)
    var_p = out.P_diag[k0:k1, 0:3].sum(axis=1)
    assert (np.diff(var_p) > 0).all()                                  # the covariance says it coasts
    assert var_p[-1] > 1e3 * ref.P_diag[k1 - 1, 0:3].sum()
    ep, ev = _err(out, r)
    ep0, ev0 = _err(ref, r)
    assert ep[k1 - 1] > 20 * _rms(ep0[k0:k1])                         # it did coast on the IMU alone
    after = slice(int(7.0 / r.Ts), None)                               # 1 s after vision is back
    assert _rms(ep[after]) < 1.5 * _rms(ep0[after])
    assert _rms(ev[after]) < 1.5 * _rms(ev0[after])
    assert np.isfinite(out.P_diag[k0:]).all()


def test_duplicate_stamps_are_counted_and_ignored(rec, settings):
    i = np.arange(0, len(rec.pos_stamp), 7)                            # every 7th sample again, 3 steps later
    st = np.r_[rec.pos_stamp, rec.pos_stamp[i]]
    ar = np.r_[rec.pos_arrival, rec.pos_arrival[i] + 3]
    pos = np.r_[rec.pos, rec.pos[i] + 0.01]                            # a different value: must not be fused
    ok = ar < rec.T
    dup = _with(rec, st[ok], ar[ok], pos[ok])
    for live in (False, True):
        out, ref = run_mdkkf(dup, settings, live=live)["rt"], run_mdkkf(rec, settings, live=live)["rt"]
        assert out.counts["duplicate"] == int(ok[len(rec.pos_stamp):].sum())
        np.testing.assert_array_equal(out.p_tcp, ref.p_tcp)
        np.testing.assert_array_equal(out.v_tcp, ref.v_tcp)
    b4 = run_history_replay(dup, settings)
    assert b4.counts["duplicate"] == int(ok[len(rec.pos_stamp):].sum())
    np.testing.assert_array_equal(b4.p_tcp, run_history_replay(rec, settings).p_tcp)


def test_out_of_order_delivery_gives_the_in_order_offline_answer(rec, settings):
    """Pairs of samples delivered swapped (the newer first): the off-line output equals the one of
    in-order delivery at the same latest arrival, sample by sample and in the compiled pass."""
    st, ar = rec.pos_stamp.copy(), rec.pos_arrival.copy()
    swap = ar.copy()
    swap[0:-1:2], swap[1::2] = ar[1::2][: len(swap[0:-1:2])], ar[0:-1:2][: len(swap[1::2])]
    late = np.maximum(ar, swap)                                         # in order, both at the later arrival
    a = run_mdkkf(_with(rec, st, swap, rec.pos), settings)
    b = run_mdkkf(_with(rec, st, late, rec.pos), settings)
    assert a["rt"].counts["fused"] == b["rt"].counts["fused"] == len(st) - int((late >= rec.T).sum())
    k = slice(int(st[0]), int(st[-3]))
    np.testing.assert_allclose(a["off"].p_tcp[k], b["off"].p_tcp[k], atol=1e-9)


def test_samples_older_than_the_horizon_are_counted_stale(rec, settings):
    s = settings.replace(horizon_steps=50)
    D = np.where(np.arange(len(rec.pos_stamp)) % 5 == 0, 80, 10)      # every 5th 80 ms late (> 50 steps)
    out = run_mdkkf(_with(rec, rec.pos_stamp, rec.pos_stamp + D, rec.pos), s)["rt"]
    arrived = rec.pos_stamp + D < rec.T
    assert out.counts["stale"] == int((arrived & (D == 80)).sum()) > 0
    assert out.counts["fused"] == int((arrived & (D == 10)).sum())
    assert np.isfinite(out.p_tcp[int(rec.pos_stamp[0]):]).all()


def test_records_we_cannot_use_are_refused(rec, settings):
    g = rec.gyro.copy()
    g[500, 1] = np.nan
    bad = EERecord(rec.Ts, g, rec.accel, rec.pos_stamp, rec.pos_arrival, rec.pos, rec.R0, rec.truth)
    with pytest.raises(ValueError, match="non-finite IMU"):
        run_mdkkf(bad, settings)
    with pytest.raises(ValueError, match="non-finite IMU"):
        run_history_replay(bad, settings)
    ar = rec.pos_arrival.copy()
    ar[3] = rec.pos_stamp[3] - 1
    with pytest.raises(ValueError, match="delivered before its stamp"):
        run_mdkkf(_with(rec, rec.pos_stamp, ar, rec.pos), settings)
    with pytest.raises(ValueError, match="no position samples"):
        run_mdkkf(_with(rec, np.zeros(0, int), np.zeros(0, int), np.zeros((0, 3))), settings)
    p = rec.pos.copy()
    p[4] = np.nan                                                     # one bad vision sample: counted, not fused
    out = run_mdkkf(_with(rec, rec.pos_stamp, rec.pos_arrival, p), settings)["rt"]
    assert out.counts["nonfinite"] == 1
    assert np.isfinite(out.p_tcp[int(rec.pos_stamp[0]):]).all()
