"""Issue 22: the default KKF-AG beats the motor encoder on closed-loop data it has never seen, and
the health check says when a filter merely follows theta_m/N.

The bag is made here, from a trajectory and a disturbance no other test or the reproduction uses:
a sum of three sines (0.35 rad at 0.37 Hz, 0.12 rad at 1.3 Hz, 0.04 rad at 3.1 Hz) faded in after
1 s of rest, tracked by the F1/F2 + P-PI baseline on the packaged plant (LuGre friction, TE,
sensor noise, biases), with the one-sided load spring and a 2.3 Hz motor-side torque disturbance
switched on. It is written by `rosbags` alone (absolute names, jittered log times) and replayed
with the estimator's defaults only.
"""
import math

import numpy as np
import pytest

from _foreign_bag import write_foreign_bag
from flexjoint_estimation import batch
from flexjoint_estimation.bagreplay import replay_offline
from flexjoint_estimation.pipeline import EstimatorSettings


@pytest.fixture(scope="module")
def closed_loop(tmp_path_factory, closed_loop_data):
    d, N = closed_loop_data
    bag = write_foreign_bag(tmp_path_factory.mktemp("cl") / "foreign_closed_loop", d, storage="mcap")
    motor = d["theta_m_s"] / N
    return bag, d, float(np.sqrt(np.mean((motor - d["theta_l_s"]) ** 2)))


def _rms(res, d):
    e = res.table["theta_l"] - d["theta_l_s"]
    return float(np.sqrt(np.mean(e * e)))


def test_default_beats_the_motor_encoder_on_a_foreign_closed_loop_bag(closed_loop):
    bag, d, motor_rms = closed_loop
    res = replay_offline(bag)                                # defaults only
    assert len(res.table["t_ns"]) == len(d["u"]) and res.quality["coverage"] == 1.0
    ratio = _rms(res, d) / motor_rms
    print(f"default KKF-AG / motor-only = {ratio:.3f} (motor-only {motor_rms:.3e} rad)")
    assert ratio <= 0.6
    h = res.health
    assert h.samples == len(d["u"]) and not h.follows_motor and h.r11_ratio < 10


def test_health_warning_fires_when_R11_is_pinned_at_its_floor(closed_loop):
    bag, d, motor_rms = closed_loop
    pinned = EstimatorSettings(R11_mode="fixed")             # Table 3.1: R11 = encoder quantisation
    # without numba (Jazzy apt deps) the fast engine declines; the exact one must still warn
    for engine in (("fast", "exact") if batch.HAVE_NUMBA else ("exact",)):
        res = replay_offline(bag, pinned, engine=engine)
        assert _rms(res, d) / motor_rms > 0.9                # it follows theta_m/N ...
        assert res.health.follows_motor, res.health.text()   # ... and says so
        assert "follows theta_m/N" in res.health.text()
    assert res.counts.get("follows_motor", 0) >= 1           # the exact engine's event (diagnostics)
    ok = replay_offline(bag, engine="exact")
    assert "follows_motor" not in ok.counts and not ok.health.follows_motor
    # both engines report the same health numbers (auto is the fast one when numba is there)
    fast = replay_offline(bag)
    assert fast.engine == ("fast" if batch.HAVE_NUMBA else "exact") and fast.health.r11_ratio == pytest.approx(ok.health.r11_ratio, rel=1e-9)
    assert fast.health.nis == pytest.approx(ok.health.nis, rel=1e-9)
    assert all(math.isfinite(v) for v in fast.health.white)
