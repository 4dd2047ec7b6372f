"""The ee_estimator core (ee/stream.py) on real driver stamps, not the sim's exact k Ts (spec 03
§9.3): jittered IMU stamps on a clock a little off its nominal rate stay on the tracked grid;
vision from a tracker whose clock is not phase-locked to the IMU is fused at the nearest IMU step
(its phase reported); vision stamped ahead of the IMU counts as fused when the IMU gets there; an
off-line lag beyond the horizon is refused; Est behaves as a Python object."""
import copy

import numpy as np
import pytest
from _ee_synth import vision_record
from test_ee_stream import cfg_of

from flexjoint_estimation.ee.kinematic import from_tcp_path
from flexjoint_estimation.ee.stream import EEStream, StreamSettings
from flexjoint_sim import cartesian

T0 = 5 * 10**9


def play(rec, cfg, imu_t, vis_t=None, vis_z=None, arrival=None):
    """IMU sample k stamped imu_t[k]; vision i stamped vis_t[i] (value vis_z[i]) delivered after the
    IMU sample arrival[i]. Returns the stream, its outputs {k: Output} and the events' kinds."""
    st = EEStream(cfg, lambda t: rec.R0)
    vis_t = np.round(T0 + rec.pos_stamp * (imu_t[1] - imu_t[0])).astype(np.int64) if vis_t is None else vis_t
    vis_z = rec.pos if vis_z is None else vis_z
    arrival = rec.pos_arrival if arrival is None else arrival
    by_arrival: dict = {}
    for i, a in enumerate(arrival):
        by_arrival.setdefault(int(a), []).append(i)
    out = {}
    for k in range(rec.T):
        for o in st.imu(int(imu_t[k]), rec.gyro[k], rec.accel[k]):
            out[o.k] = o
        for i in by_arrival.get(k, ()):
            st.vision(int(vis_t[i]), vis_z[i])
    return st, out, [e[0] for e in st.events]


def jittered(T, hz, sigma_ns, seed):
    rng = np.random.default_rng(seed)
    Ts = 1e9 / hz
    return np.round(T0 + np.arange(T) * Ts + sigma_ns * rng.standard_normal(T)).astype(np.int64), Ts


@pytest.fixture(scope="module")
def rec(p2p_traj, settings):
    return vision_record(p2p_traj, settings, seed=11)


def test_jittered_off_rate_imu_stays_on_the_grid(rec, settings):
    """20 us Gaussian stamp jitter on a 999.5 Hz clock (the reviewer's case: 1527 refusals of 5000
    and 2 restarts with the untracked grid): not one IMU sample refused, no restart, one output per
    step carrying the IMU sample's own stamp."""
    imu_t, Ts = jittered(rec.T, 999.5, 20e3, seed=1)
    vis_t = np.round(T0 + rec.pos_stamp * Ts).astype(np.int64)
    st, out, kinds = play(rec, cfg_of(settings), imu_t, vis_t)
    bad = [k for k in kinds if k.startswith("imu_") and k != "imu_rate"]
    assert not bad, bad[:5]
    assert kinds.count("imu_rate") == 1
    ks = sorted(out)
    assert ks == list(range(ks[0], rec.T))
    assert all(out[k].t_ns == imu_t[k] for k in ks)
    assert all(o.offline_t_ns == imu_t[o.offline.k] for o in out.values() if o.offline is not None)
    assert abs(float(st.values()["imu_rate_hz"]) - 999.5) < 0.05


def test_imu_duplicates_backwards_and_gaps_still_refused(rec, settings):
    imu_t, _ = jittered(rec.T, 1000.0, 20e3, seed=2)
    st = EEStream(cfg_of(settings), lambda t: rec.R0)
    for k in range(300):
        st.imu(int(imu_t[k]), rec.gyro[k], rec.accel[k])
    st.events.clear()
    st.imu(int(imu_t[299]), rec.gyro[299], rec.accel[299])                      # the same stamp again
    st.imu(int(imu_t[297]), rec.gyro[297], rec.accel[297])                      # backwards
    st.imu(int(imu_t[300] + 500_000), rec.gyro[300], rec.accel[300])            # half a period off
    st.imu(int(imu_t[330]), rec.gyro[330], rec.accel[330])                      # 30 ms gap
    assert [e[0] for e in st.events] == ["imu_duplicate", "imu_out_of_order", "imu_off_grid", "imu_gap_restart"]


def test_vision_off_phase_is_fused_and_its_phase_reported(rec, settings):
    """A tracker 0.4 ms off the 1 kHz grid (before: every sample refused, the filter never started)."""
    imu_t = T0 + np.arange(rec.T, dtype=np.int64) * 1_000_000
    vis_t = T0 + rec.pos_stamp.astype(np.int64) * 1_000_000 + 400_000
    st, out, kinds = play(rec, cfg_of(settings), imu_t, vis_t)
    n = int((rec.pos_arrival >= 49).sum())                    # delivered once the rate is known
    assert st.started and st.f.counts["fused"] == n
    assert float(st.values()["vision_phase_ms"]) == pytest.approx(0.4, abs=1e-6)
    assert "vision_lost" not in kinds


def test_vision_ahead_of_the_imu_counts_as_fused(rec, settings):
    """Vision delivered 2 IMU steps before the IMU sample of its stamp (a fast tracker, a slow IMU
    driver): fused when the IMU gets there, and counted so (delay stats, no vision_lost / coasting)."""
    imu_t = T0 + np.arange(rec.T, dtype=np.int64) * 1_000_000
    arrival = rec.pos_stamp - 2
    st, out, kinds = play(rec, cfg_of(settings), imu_t, arrival=arrival)
    n = int((arrival >= 49).sum())
    assert st.f.counts["fused"] == n and "vision_lost" not in kinds and not st.coasting
    assert kinds.count("vision_ahead") >= n - 2
    # every fused sample is in the delay stats: the newest ones were ahead by 2 steps
    assert len(st.delays) == min(n, st.delays.maxlen) and np.median(st.delays) == pytest.approx(-0.002, abs=1e-12)


@pytest.mark.parametrize("lag, horizon", [(0.2, 0.2), (0.25, 0.2), (-0.01, 0.2)])
def test_offline_lag_must_be_inside_the_horizon(lag, horizon, settings):
    with pytest.raises(ValueError, match="offline_lag_s"):
        StreamSettings(offline_lag_s=lag, horizon_s=horizon)


def test_est_unknown_attribute_is_an_attribute_error(rec, settings):
    imu_t = T0 + np.arange(400, dtype=np.int64) * 1_000_000
    st = EEStream(cfg_of(settings), lambda t: rec.R0)
    out = []
    for k in range(400):
        out += st.imu(int(imu_t[k]), rec.gyro[k], rec.accel[k])
        if k in (150, 160):
            st.vision(int(imu_t[k - 10]), rec.truth.p_tcp[k - 10])
    e = out[-1].rt
    assert not hasattr(e, "no_such_field") and hasattr(e, "p_tcp")
    with pytest.raises(AttributeError):
        e.no_such_field
    c = copy.deepcopy(e)
    assert c.k == e.k and np.array_equal(c.vec, e.vec) and c.vec is not e.vec


@pytest.mark.slow
def test_realistic_driver_stamps_30_s(settings):
    """30 s (S1's move, then rest) on driver-like stamps: IMU at 999.7 Hz with 20 us Gaussian stamp
    jitter, vision at 100 Hz captured 0.4 ms after an IMU sample (its value is the truth *then*,
    interpolated, plus the sensor noise). No IMU refusal, every vision sample fused, no
    vision_lost. Bound on the position RMS against truth: the clean-stamp run's RMS (+5 %, the
    filter's own noise on a different sample set is not involved: same noise draws) plus the RMS of
    the timing error the rounding to the nearest IMU step leaves in each measurement, 0.4 ms x
    |v_TCP| (a measurement bias the filter passes with a gain of at most about one)."""
    rec = vision_record(from_tcp_path(cartesian.ch4_p2p(t_end=30.0)), settings, seed=5)
    assert rec.T >= 30_000
    cfg = cfg_of(settings)
    clean_t = T0 + np.arange(rec.T, dtype=np.int64) * 1_000_000
    st0, out0, kinds0 = play(rec, cfg, clean_t)
    imu_t, Ts = jittered(rec.T, 999.7, 20e3, seed=3)
    j = rec.pos_stamp.astype(int)
    ok = j + 1 < rec.T
    frac = 0.4e6 / Ts
    P = rec.truth.p_tcp
    z = rec.pos.copy()
    z[ok] += frac * (P[j[ok] + 1] - P[j[ok]])                  # the truth 0.4 ms after step j
    vis_t = np.round(T0 + (j + frac) * Ts).astype(np.int64)
    st, out, kinds = play(rec, cfg, imu_t, vis_t, z)
    n = int((rec.pos_arrival >= cfg.rate_samples - 1).sum())
    assert not [k for k in kinds if k.startswith("imu_") and k != "imu_rate"]
    assert st.f.counts["fused"] == n == st0.f.counts["fused"]
    assert "vision_lost" not in kinds and "vision_lost" not in kinds0
    ks = sorted(out)
    assert ks == sorted(out0)
    ks = np.array(ks)
    e = np.linalg.norm(np.array([out[k].rt.p_tcp for k in ks]) - P[ks], axis=1)
    e0 = np.linalg.norm(np.array([out0[k].rt.p_tcp for k in ks]) - P[ks], axis=1)
    rms, rms0 = np.sqrt(np.mean(e ** 2)), np.sqrt(np.mean(e0 ** 2))
    bias = 0.4e-3 * np.sqrt(np.mean(np.sum(rec.truth.v_tcp[ks] ** 2, axis=1)))
    print(f"\n30 s driver stamps: RMS {rms * 1e3:.4f} mm, clean stamps {rms0 * 1e3:.4f} mm, timing-bias RMS "
          f"{bias * 1e3:.4f} mm, phase {st.values()['vision_phase_ms']} ms, rate {st.values()['imu_rate_hz']} Hz")
    assert rms <= 1.05 * rms0 + bias
