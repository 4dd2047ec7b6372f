"""A closed-loop record from a trajectory and a disturbance no other test or the reproduction
uses: a sum of three sines (0.35 rad at 0.37 Hz, 0.12 rad at 1.3 Hz, 0.04 rad at 3.1 Hz) faded in
after 1 s of rest, tracked by the F1/F2 + P-PI baseline on the packaged plant (LuGre friction, TE,
sensor noise, biases), with the one-sided load spring and a 2.3 Hz motor-side torque disturbance.
Returns (d, N): per-sample theta_m_s (motor side), gyro_s, acc_s (Eq. 2.37), theta_l_s, u."""
import numpy as np

T_S = 14.0


def simulate(T_s: float = T_S, seed: int = 2026):
    from flexjoint_control.baseline import BaselineController, NominalJoints, PIDGains
    from flexjoint_sim.params import load_single_joint_config
    from flexjoint_sim.single_joint import SingleJointPlant
    cfg = load_single_joint_config(None, {"disturbances": {"dfm_amplitude": 0.05, "dfm_freq_hz": 2.3,
                                                           "dfm_onset_s": 4.0, "spring_enabled": True,
                                                           "spring_theta_c": 0.25}})
    Ts = cfg.Ts
    n = int(round(T_s / Ts))
    t = np.arange(n) * Ts
    fade = np.clip((t - 1.0) / 2.0, 0.0, 1.0)
    fade = fade * fade * (3 - 2 * fade)                      # smooth start from rest
    ref = fade * (0.35 * np.sin(2 * np.pi * 0.37 * (t - 1)) + 0.12 * np.sin(2 * np.pi * 1.3 * (t - 1))
                  + 0.04 * np.sin(2 * np.pi * 3.1 * (t - 1)))
    ctrl = BaselineController(NominalJoints.from_params(cfg.plant), PIDGains(30.0, 0.3, 1.0), Ts,
                              cfg.plant.torque_limit, "ch6")
    ctrl.load_plan(ref[:, None])
    ctrl.reset()
    plant = SingleJointPlant(cfg, seed=seed)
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
    return d, float(cfg.plant.N)
