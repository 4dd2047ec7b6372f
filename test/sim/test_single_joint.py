"""Truth plant of spec01 §3.4 with the sensors of §2.10 / §6.6.1: V9, V10, V14, V15 and
integrator, determinism, saturation and disturbance checks."""
import math

import numpy as np
import pytest
from scipy import signal
from scipy.integrate import solve_ivp

from flexjoint_sim.linear_model import state_space
from flexjoint_sim.params import ideal_sensors, linear_only, load_single_joint_config
from flexjoint_sim.single_joint import SensorSample, SingleJointPlant, quantize

TWO_PI = 2 * math.pi


def cfg_with(**sections):
    return load_single_joint_config(overrides=sections)


def conservative_cfg(substeps=2):
    return cfg_with(plant={"friction_model": "viscous", "dm": 0.0, "dl": 0.0, "dj": 0.0, "Ate": 0.0},
                    substeps=substeps)


# ---------------------------------------------------------------------------- basic behaviour

def test_rest_stays_at_rest():
    pl = SingleJointPlant(load_single_joint_config(), seed=1)
    for _ in range(1000):
        pl.sense()
        assert pl.step(0.0) == 0.0
    assert np.all(pl.x == 0.0) and pl.z == 0.0
    assert pl.t == pytest.approx(1.0, abs=1e-12)
    assert pl.energy() == 0.0


def test_sample_fields_and_first_velocity_zero():
    pl = SingleJointPlant(load_single_joint_config(), seed=0)
    pl.reset(x0=(0.5, 10.0, 0.006, 0.12))
    s = pl.sense()
    assert isinstance(s, SensorSample)
    assert s.t == 0.0 and s.dth_m_enc == 0.0
    assert s.th_m == 0.5 and s.dth_m == 10.0 and s.th_l == 0.006 and s.dth_l == 0.12
    assert pl.sense() is s  # repeated call in the same period: same sample, no new draws
    pl.step(0.1)
    s2 = pl.sense()
    assert s2.t == pytest.approx(1e-3)
    assert s2.dth_m_enc == pytest.approx((s2.th_m_enc - s.th_m_enc) / 1e-3, rel=1e-12)
    assert s2.u_prev == 0.1


def test_x0_validation():
    pl = SingleJointPlant(load_single_joint_config())
    with pytest.raises(ValueError):
        pl.reset(x0=(0.0, 1.0, 2.0))
    with pytest.raises(ValueError):
        pl.reset(x0=(0.0, float("nan"), 0.0, 0.0))


def test_saturation():
    cfg = load_single_joint_config()
    a, b = SingleJointPlant(cfg), SingleJointPlant(cfg)
    assert a.step(100.0) == 5.0
    assert b.step(5.0) == 5.0
    np.testing.assert_array_equal(a.x, b.x)
    assert a.step(-7.0) == -5.0
    assert a.step(1.25) == 1.25
    assert a.sense().u_prev == 1.25
    with pytest.raises(ValueError):
        a.step(float("nan"))
    c = SingleJointPlant(cfg_with(plant={"torque_limit": 0.5}))
    assert c.step(3.0) == 0.5


# ---------------------------------------------------------------------------- integrator

def test_energy_conservation_without_dissipation():
    """Friction, damping and TE off: RK4 at h = 0.5 ms loses 1.75e-6 of the energy in 2 s
    (theory: (w h)^6/72 per step at the 18.6 Hz mode).  Bound 3e-6."""
    pl = SingleJointPlant(conservative_cfg())
    pl.reset(x0=(0.08, 10.0, 0.0, 0.0))  # 1 mrad twist + rigid motion
    E0 = pl.energy()
    for _ in range(2000):
        pl.step(0.0)
    drift = abs(pl.energy() - E0) / E0
    assert drift < 3e-6
    assert drift > 1e-8  # the measurement is real, not trivially zero
    # one sub-step (h = 1 ms) is ~2^5 worse: the sub-steps are really used
    pl1 = SingleJointPlant(conservative_cfg(substeps=1))
    pl1.reset(x0=(0.08, 10.0, 0.0, 0.0))
    for _ in range(2000):
        pl1.step(0.0)
    assert abs(pl1.energy() - E0) / E0 > 10 * drift


def test_damping_dissipates():
    pl = SingleJointPlant(cfg_with(plant={"friction_model": "viscous", "Ate": 0.0}))
    pl.reset(x0=(0.08, 0.0, 0.0, 0.0))
    E = [pl.energy()]
    for _ in range(500):
        pl.step(0.0)
        E.append(pl.energy())
    dE = np.diff(E)
    assert np.all(dE <= 1e-15)
    assert E[-1] < 0.01 * E[0]  # joint damping kills the 18.6 Hz mode (zeta 0.095)


def test_energy_balance_with_input():
    """Conservative plant: energy gain = work of the input, u * (theta_m change)."""
    pl = SingleJointPlant(conservative_cfg())
    W = 0.0
    for k in range(1000):
        u = 0.2 * math.sin(TWO_PI * 3 * k * 1e-3)
        th0 = pl.x[0]
        pl.step(u)
        W += u * (pl.x[0] - th0)
    assert pl.energy() == pytest.approx(W, rel=1e-6)


def test_linear_plant_matches_zoh_model():
    cfg = linear_only(load_single_joint_config())
    pl = SingleJointPlant(cfg)
    Ac, Buc, *_ = state_space(cfg.plant)
    Ad, Bd, *_ = signal.cont2discrete((Ac, Buc, np.eye(4), np.zeros((4, 1))), cfg.Ts)
    x = np.zeros(4)
    err = 0.0
    scale = 0.0
    rng = np.random.default_rng(3)
    for k in range(1000):
        u = 0.2 * math.sin(TWO_PI * 2 * k * 1e-3) + 0.05 * rng.standard_normal()
        pl.step(u)
        x = Ad @ x + Bd[:, 0] * u
        err = max(err, np.max(np.abs(pl.x - x) / np.array([1, 50, 1 / 80, 50 / 80])))
        scale = max(scale, np.max(np.abs(x) / np.array([1, 50, 1 / 80, 50 / 80])))
    assert err < 1e-6 * scale


@pytest.mark.parametrize("extras", [False, True])
def test_lugre_plant_matches_stiff_reference(extras):
    """The sub-stepped RK4 + exact-z scheme against Radau on the continuous 5-state ODE of
    spec01 §3.4 (extras: TE, d_fm sinusoid from 0.1 s and a one-sided load spring at 0 rad)."""
    over = {"sensors": {"noise": False}}
    if extras:
        over["disturbances"] = {"dfm_amplitude": 0.1, "dfm_freq_hz": 7.0, "dfm_onset_s": 0.1,
                                "spring_enabled": True, "spring_theta_c": 0.0}
    else:
        over["plant"] = {"Ate": 0.0}
    cfg = cfg_with(**over)
    p, fp, d = cfg.plant, cfg.plant.friction, cfg.disturbances
    n = 400
    u = 0.3 * np.sin(TWO_PI * 2.0 * np.arange(n) * 1e-3)
    pl = SingleJointPlant(cfg)
    X = [list(pl.x) + [pl.z]]
    for k in range(n):
        pl.step(u[k])
        X.append(list(pl.x) + [pl.z])
    X = np.array(X)

    def rhs(t, y, uk):
        thm, wm, thl, wl, z = y
        gv = fp.Fc + (fp.Fs - fp.Fc) * math.exp(-(wm / fp.vs) ** 2)
        zd = wm - fp.sigma0 * abs(wm) * z / gv  # (2.17a)
        F = fp.sigma0 * z + fp.sigma1 * zd + fp.sigma2 * wm  # (2.17c)
        te = p.Ate * math.sin(2 * thm)  # §4
        ted = 2 * p.Ate * wm * math.cos(2 * thm)
        tau = p.kj * (thm / p.N - thl - te) + p.dj * (wm / p.N - wl - ted)
        dfm = d.dfm_amplitude * math.sin(TWO_PI * d.dfm_freq_hz * (t - d.dfm_onset_s)) \
            if (extras and t >= d.dfm_onset_s) else 0.0
        dfl = -d.spring_keq * max(0.0, thl - d.spring_theta_c) if extras else 0.0
        return [wm, (uk + dfm - (1 - p.r_l / p.N) * F - tau / p.N) / p.Jm, wl,
                (dfl - p.r_l * F + tau) / p.Jl, zd]

    y = np.zeros(5)
    Y = [y]
    for k in range(n):
        y = solve_ivp(rhs, (k * 1e-3, (k + 1) * 1e-3), y, method="Radau", rtol=1e-9, atol=1e-12,
                      args=(u[k],)).y[:, -1]
        Y.append(y)
    Y = np.array(Y)
    relerr = np.max(np.abs(X - Y), axis=0) / np.max(np.abs(Y), axis=0)
    # measured (plain / extras): th_m 4.5e-6 / 1.4e-5, dth_m 5.0e-5 / 1.4e-4,
    # th_l 4.3e-6 / 1.2e-5, dth_l 2.2e-5 / 4.4e-5; z differs by up to ~8% inside reversals
    assert relerr[0] < 5e-5 and relerr[2] < 5e-5, relerr
    assert relerr[1] < 5e-4 and relerr[3] < 5e-4, relerr
    assert relerr[4] < 0.2, relerr


def test_stiction_holds_below_breakaway():
    pl = SingleJointPlant(cfg_with(sensors={"noise": False}))
    for _ in range(3000):
        pl.step(0.05)  # below Fs = 0.1075 N m
    s = pl.sense()
    assert abs(s.dth_m) < 1e-4 and abs(s.dth_l) < 1e-5
    assert s.F == pytest.approx(0.05, rel=1e-4)  # static: F = u, Eq. (2.16)
    assert s.z == pytest.approx(0.05 / 40.0, rel=1e-4)
    pl2 = SingleJointPlant(cfg_with(sensors={"noise": False}))
    for _ in range(500):
        pl2.step(0.3)  # above breakaway: slides
    assert pl2.sense().dth_m > 10.0


# ---------------------------------------------------------------------------- V14, V15

@pytest.mark.parametrize("mode", ["motor", "load"])
def test_reflected_friction_identity_V14(mode):
    """Eq. (2.16) with TE = 0: Jm ddth_m + Jl ddth_l / N = u - F."""
    cfg = cfg_with(plant={"Ate": 0.0, "load_friction_velocity": mode}, sensors={"noise": False})
    p = cfg.plant
    pl = SingleJointPlant(cfg)
    n = 2000
    u = 0.3 * np.sin(TWO_PI * 1.0 * np.arange(n) * 1e-3)
    mom, imp, S = [], [], []
    for k in range(n):
        S.append(pl.sense())
        mom.append(p.Jm * pl.x[1] + p.Jl * pl.x[3] / p.N)
        pl.step(u[k])
        imp.append(pl.friction_impulse)
    mom.append(p.Jm * pl.x[1] + p.Jl * pl.x[3] / p.N)
    mom, imp = np.array(mom), np.array(imp)
    # (a) continuous form at every sample, from the truth accelerations and F
    res = [p.Jm * s.ddth_m + p.Jl * s.ddth_l / p.N - (s.u_prev - s.F) for s in S]
    assert np.max(np.abs(res)) < 1e-12
    # (b) discrete form over every period, as integrated
    assert np.max(np.abs(np.diff(mom) - (1e-3 * u - imp))) < 1e-15
    # (c) from sampled F (trapezoid): integration tolerance, dominated by the velocity reversals
    F = np.array([s.F for s in S])
    cum = np.cumsum(np.diff(mom[:n]) - 1e-3 * (u[:-1] - 0.5 * (F[:-1] + F[1:])))
    assert np.max(np.abs(cum)) < 2e-3 * np.sum(np.abs(F)) * 1e-3
    assert np.max(np.abs(F)) > 0.1  # sliding happened
    if mode == "load":
        assert pl.z_l != 0.0


def test_transmission_error_V15():
    """TE = Ate sin(2 th_m): amplitude 1.5e-4 rad, frequency 2 dth_m (12.7 Hz at 0.5 rad/s
    load speed), load torque amplitude kj Ate = 4.65 N m."""
    cfg = cfg_with(plant={"friction_model": "viscous", "dm": 0.0, "dl": 0.0},
                   sensors={"noise": False})
    pl = SingleJointPlant(cfg)
    pl.reset(x0=(0.0, 40.0, 0.0, 0.5))  # load speed 0.5 rad/s
    n = 4096
    r = pl.run(np.zeros(n))
    te = r["te"]
    assert np.max(np.abs(te)) == pytest.approx(1.5e-4, rel=1e-3)
    np.testing.assert_allclose(te, 1.5e-4 * np.sin(2 * r["th_m"]), rtol=0, atol=1e-18)
    spec = np.abs(np.fft.rfft(te * np.hanning(n)))
    f = np.fft.rfftfreq(n, 1e-3)
    f_peak = f[np.argmax(spec)]
    f_expect = 2 * np.mean(r["dth_m"]) / TWO_PI
    assert f_peak == pytest.approx(f_expect, abs=2 * (f[1] - f[0]))
    assert f_expect == pytest.approx(12.73, abs=0.3)
    assert cfg.plant.kj * np.max(np.abs(te)) == pytest.approx(4.65, abs=0.01)
    # TE off gives no TE
    pl0 = SingleJointPlant(cfg_with(plant={"Ate": 0.0}))
    pl0.reset(x0=(0.0, 40.0, 0.0, 0.5))
    assert np.all(pl0.run(np.zeros(10))["te"] == 0.0)


def test_te_phase():
    pl = SingleJointPlant(cfg_with(plant={"te_phase": 0.5}))
    assert pl.sense().te == pytest.approx(1.5e-4 * math.sin(0.5), rel=1e-14)


# ---------------------------------------------------------------------------- sensors

def test_encoder_quantisation_V9():
    pl = SingleJointPlant(conservative_cfg())
    pl.reset(x0=(0.0, 0.0731, 0.0, 0.0731 / 80))  # slow rigid motion: 0.23 counts per sample
    r = pl.run(np.zeros(20000))
    dm, dl = TWO_PI / 20000, TWO_PI / 144000
    for enc, truth, d in ((r["th_m_enc"], r["th_m"], dm), (r["th_l_enc"], r["th_l"], dl)):
        cnt = enc / d
        assert np.max(np.abs(cnt - np.round(cnt))) < 1e-6
        steps = np.round(np.diff(cnt))
        assert set(np.unique(steps)) == {0.0, 1.0}
        assert np.abs(np.diff(enc)[steps == 1] - d).max() < 1e-12  # one count = 2 pi / counts
        assert np.max(np.abs(enc - truth)) <= d / 2 * (1 + 1e-9)
    e = r["th_m_enc"] - r["th_m"]
    assert np.var(e) == pytest.approx(8.2247e-9, rel=0.05)
    assert dm ** 2 / 12 == pytest.approx(8.2247e-9, rel=1e-4)
    el = r["th_l_enc"] - r["th_l"]
    assert np.var(el) == pytest.approx(1.5865e-10, rel=0.05)
    assert quantize(0.4 * dm, 20000) == 0.0 and quantize(0.6 * dm, 20000) == pytest.approx(dm)
    # velocity: backward difference of the quantised encoder (S14)
    np.testing.assert_allclose(r["dth_m_enc"][1:], np.diff(r["th_m_enc"]) / 1e-3, rtol=1e-12)


@pytest.mark.parametrize("th_l0", [0.0, 0.7, -1.3, 2.5, math.pi])
def test_two_accelerometer_identity_V10(th_l0):
    cfg = ideal_sensors(load_single_joint_config())
    pl = SingleJointPlant(cfg)
    pl.reset(x0=(80 * th_l0 + 0.02, 3.0, th_l0, 0.03))
    for k in range(200):
        s = pl.sense()
        Ra, g = cfg.sensors.R_a, cfg.sensors.g
        assert (s.a1 + s.a2) / (2 * Ra) == pytest.approx(s.ddth_l, rel=1e-12, abs=1e-12)
        assert (s.a1 - s.a2) / 2 == pytest.approx(g * math.cos(s.th_l), abs=1e-12)
        assert s.gyro == s.dth_l
        pl.step(0.4 * math.sin(0.05 * k))


def test_accel_uses_previous_torque():
    pl = SingleJointPlant(ideal_sensors(load_single_joint_config()))
    pl.step(0.5)
    am, al = pl.accelerations(0.5)
    s = pl.sense()
    assert s.ddth_l == al and s.ddth_m == am
    assert pl.accelerations(0.0)[0] != am


def test_biases_and_noise_levels():
    cfg = load_single_joint_config()
    quiet = SingleJointPlant(cfg_with(sensors={"noise": False}))
    s = quiet.sense()
    Ra = cfg.sensors.R_a
    assert s.gyro - s.dth_l == pytest.approx(1e-3, rel=1e-12)
    assert (s.a1 + s.a2) / (2 * Ra) - s.ddth_l == pytest.approx(0.01, rel=1e-9)
    assert s.gyro_bias == 1e-3 and s.accel_bias == 0.01
    pl = SingleJointPlant(cfg, seed=11)
    r = pl.run(np.zeros(20000))
    assert np.all(r["th_l"] == 0.0)
    assert np.var(r["gyro"]) == pytest.approx(2.5251e-5, rel=0.05)
    assert np.mean(r["gyro"]) == pytest.approx(1e-3, abs=2e-4)
    comb = (r["a1"] + r["a2"]) / (2 * Ra)
    assert np.var(comb) == pytest.approx(3.2841e-3, rel=0.05)  # Table 3.1 via S2
    assert np.var(r["a1"]) == pytest.approx(2.63e-4, rel=0.05)
    assert np.mean(comb) == pytest.approx(0.01, abs=2e-3)
    assert abs(np.corrcoef(r["a1"], r["a2"])[0, 1]) < 0.05


def test_bias_random_walk():
    pl = SingleJointPlant(cfg_with(sensors={"gyro_bias_rw_var": 1e-5, "accel_bias_rw_var": 1e-2}), seed=5)
    r = pl.run(np.zeros(4000))
    db = np.diff(r["gyro_bias"])
    assert np.var(db) == pytest.approx(1e-5, rel=0.1)
    assert np.var(np.diff(r["accel_bias"])) == pytest.approx(1e-2, rel=0.1)
    pl.reset(seed=5)
    assert pl.sense().gyro_bias == 1e-3  # reset restores the constant bias


def test_sensor_ranges():
    pl = SingleJointPlant(cfg_with(sensors={"noise": False}))
    pl.reset(x0=(400.0, 400.0, 5.0, 5.0))
    s = pl.sense()
    assert s.gyro == pytest.approx(150 * math.pi / 180)
    pl.reset(x0=(0.0, 0.0, 0.0, 0.0))
    pl.step(5.0)
    pl.step(5.0)
    s = pl.sense()
    assert max(abs(s.a1), abs(s.a2)) <= 3 * 9.81 + 1e-12


# ---------------------------------------------------------------------------- determinism

def _stream(plant, n=300):
    out = []
    for k in range(n):
        s = plant.sense()
        out.append((s.th_m_enc, s.dth_m_enc, s.gyro, s.a1, s.a2, s.th_l))
        plant.step(0.2 * math.sin(0.01 * k))
    return np.array(out)


def test_determinism():
    cfg = cfg_with(sensors={"gyro_bias_rw_var": 1e-5})
    a = _stream(SingleJointPlant(cfg, seed=42))
    b = _stream(SingleJointPlant(cfg, seed=42))
    np.testing.assert_array_equal(a, b)
    c = _stream(SingleJointPlant(cfg, seed=43))
    assert not np.array_equal(a[:, 2], c[:, 2]) and not np.array_equal(a[:, 3], c[:, 3])
    np.testing.assert_array_equal(a[:, 5], c[:, 5])  # the plant itself is not random
    pl = SingleJointPlant(cfg, seed=1)
    _stream(pl, 50)
    pl.reset(seed=42)
    np.testing.assert_array_equal(_stream(pl), a)


# ---------------------------------------------------------------------------- disturbances

def test_motor_disturbance_sinusoid():
    pl = SingleJointPlant(cfg_with(disturbances={"dfm_amplitude": 0.2}))
    r = pl.run(np.zeros(4000))
    t = r["t"]
    assert np.all(r["dfm"][t < 3.0] == 0.0)
    late = t >= 3.0
    np.testing.assert_allclose(r["dfm"][late], 0.2 * np.sin(TWO_PI * (t[late] - 3.0)), atol=1e-12)
    assert np.all(r["th_m"][t <= 3.0] == 0.0)
    assert np.max(np.abs(r["th_m"])) > 0.0


def test_one_sided_load_spring():
    cfg = cfg_with(disturbances={"spring_enabled": True}, plant={"Ate": 0.0})
    pl = SingleJointPlant(cfg)
    th = 0.6
    pl.reset(x0=(80 * th, 0.0, th, 0.0))
    s = pl.sense()
    assert s.dfl == pytest.approx(-81.9 * (th - 0.5557), rel=1e-12)
    pl.reset(x0=(80 * 0.5, 0.0, 0.5, 0.0))
    assert pl.sense().dfl == 0.0
    # conservative check: spring + no dissipation keeps the energy (contact potential included)
    c2 = cfg_with(disturbances={"spring_enabled": True},
                  plant={"friction_model": "viscous", "dm": 0.0, "dl": 0.0, "dj": 0.0, "Ate": 0.0})
    pl = SingleJointPlant(c2)
    pl.reset(x0=(80 * 0.5, 16.0, 0.5, 0.2))  # runs into the spring and bounces back
    E0 = pl.energy()
    r = pl.run(np.zeros(1500))
    assert np.max(r["th_l"]) > 0.5557 and r["dth_l"][-1] < 0
    assert pl.energy() == pytest.approx(E0, rel=1e-4)  # kink at contact limits RK4 order


def test_accelerations_method_matches_samples():
    pl = SingleJointPlant(load_single_joint_config())
    pl.reset(x0=(1.0, 5.0, 0.0125, 0.06))
    am, al = pl.accelerations(0.0)
    s = pl.sense()
    assert (am, al) == (s.ddth_m, s.ddth_l)
