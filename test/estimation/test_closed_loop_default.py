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
from flexjoint_estimation.bagreplay import replay_offline
from flexjoint_estimation.pipeline import EstimatorSettings

T_S = 14.0


@pytest.fixture(scope="module")
def closed_loop(tmp_path_factory):
    from flexjoint_control.baseline import BaselineController, NominalJoints, PIDGains
    from flexjoint_sim.params import load_single_joint_config
    from flexjoint_sim.single_joint import SingleJointPlant
    cfg = load_single_joint_config(None, {"disturbances": {"dfm_amplitude": 0.05, "dfm_freq_hz": 2.3,
                                                           "dfm_onset_s": 4.0, "spring_enabled": True,
                                                           "spring_theta_c": 0.25}})
    Ts = cfg.Ts
    n = int(round(T_S / Ts))
    t = np.arange(n) * Ts
    fade = np.clip((t - 1.0) / 2.0, 0.0, 1.0)
    fade = fade * fade * (3 - 2 * fade)                      # smooth start from rest
    ref = fade * (0.35 * np.sin(2 * np.pi * 0.37 * (t - 1)) + 0.12 * np.sin(2 * np.pi * 1.3 * (t - 1))
                  + 0.04 * np.sin(2 * np.pi * 3.1 * (t - 1)))
    ctrl = BaselineController(NominalJoints.from_params(cfg.plant), PIDGains(30.0, 0.3, 1.0), Ts,
                              cfg.plant.torque_limit, "ch6")
    ctrl.load_plan(ref[:, None])
    ctrl.reset()
    plant = SingleJointPlant(cfg, seed=2026)
    m, dm = np.zeros(1), np.zeros(1)
    d = {k: np.empty(n) for k in ("theta_m_s", "gyro_s", "acc_s", "theta_l_s", "u")}
    R_a = cfg.sensors.R_a
    for k in range(n):
        s = plant.sense()
        m[0], dm[0] = s.th_m_enc, s.dth_m_enc
        u = float(ctrl.step(k, m, dm).u[0])
        d["theta_m_s"][k], d["gyro_s"][k], d["theta_l_s"][k] = s.th_m_enc, s.gyro, s.th_l_enc
        d["acc_s"][k] = (s.a1 + s.a2) / (2 * R_a)
        d["u"][k] = plant.step(u)
    assert abs(R_a - 0.2) < 1e-12                            # the bag writer's accelerometer radius
    bag = write_foreign_bag(tmp_path_factory.mktemp("cl") / "foreign_closed_loop", d, storage="mcap")
    motor = d["theta_m_s"] / cfg.plant.N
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
    for engine in ("fast", "exact"):
        res = replay_offline(bag, pinned, engine=engine)
        assert _rms(res, d) / motor_rms > 0.9                # it follows theta_m/N ...
        assert res.health.follows_motor, res.health.text()   # ... and says so
        assert "follows theta_m/N" in res.health.text()
    assert res.counts.get("follows_motor", 0) >= 1           # the exact engine's event (diagnostics)
    ok = replay_offline(bag, engine="exact")
    assert "follows_motor" not in ok.counts and not ok.health.follows_motor
    # both engines report the same health numbers
    fast = replay_offline(bag)
    assert fast.engine == "fast" and fast.health.r11_ratio == pytest.approx(ok.health.r11_ratio, rel=1e-9)
    assert fast.health.nis == pytest.approx(ok.health.nis, rel=1e-9)
    assert all(math.isfinite(v) for v in fast.health.white)
