"""Issue 22, opt-in ``deflection_model:=gauss_markov``: the pseudo-measurement's error
delta = theta_m/N - theta_l as a first-order Gauss-Markov state of the KKF-AG (kkf.py docstring)
instead of a white-equivalent R11. Model algebra, range checks, the known-AR(1) benefit, and the
same result from the node's core, ``replay offline`` (exact engine; the fast one declines) and
``reproduce``'s batch path."""
import math

import numpy as np
import pytest

from flexjoint_estimation.kalman import observability_rank
from flexjoint_estimation.kkf import (KKF, KKFConfig, deflection_phi, kkf_alpha, kkf_continuous_model,
                                      kkf_discrete_model)
from flexjoint_estimation.pipeline import EstimatorSettings

TS, N_GEAR = 1e-3, 80.0
R11_ENC, R22 = 8.2247e-9, 2.5251e-5          # Table 3.1: encoder quantisation, gyro noise


def test_augmented_model_adds_one_mean_reverting_state_and_stays_observable():
    a = kkf_alpha(1.0)
    A, Bu, Bw, C = kkf_continuous_model(a, True, 0.2)
    assert A.shape == (6, 6) and Bw.shape == (6, 4) and C.shape == (2, 6)
    assert A[5, 5] == -5.0 and A[0, 5] == a and C[0, 5] == 0.0    # delta enters through the pre-filter
    assert observability_rank(A, C) == 6                           # finite tau_c separates delta and b_v
    assert observability_rank(*kkf_continuous_model(a, False, 0.2)[::3]) == 5
    Ad, Bdu, Bdw, Cd = kkf_discrete_model(a, TS, True, 0.2)
    assert Ad[5, 5] == pytest.approx(math.exp(-TS / 0.2), rel=1e-12)
    np.testing.assert_array_equal(Bdw[:, -1], np.eye(6)[5])        # the AR(1) innovation enters delta only
    np.testing.assert_allclose(Ad[:5, :5], kkf_discrete_model(a, TS, True)[0], rtol=0, atol=1e-15)


def test_deflection_state_has_the_ar1_noise_and_stationary_variance():
    s2, tau = (3e-4) ** 2, 0.15
    f = KKF(KKFConfig(deflection_state=True, deflection_sigma2=s2, deflection_tau_s=tau))
    phi = deflection_phi(TS, tau)
    assert f.state_names[-1] == "delta" and f.kf.n == 6 and f.Q.shape == (4, 4)
    assert f.Q[-1, -1] == pytest.approx(s2 * (1 - phi * phi), rel=1e-12)
    assert f._M0[-1, -1] == s2                                     # starts at the stationary variance
    f.reset(0.0)
    for _ in range(3000):                                          # 20 tau_c without a measurement
        f.coast(None, 0.0)
    assert f.kf.M[-1, -1] == pytest.approx(s2, rel=1e-9)           # sigma^2 (1-phi^2) / (1-phi^2)
    f.set_deflection(4 * s2, 2 * tau)                              # re-measured: A_d and Q follow
    phi2 = deflection_phi(TS, 2 * tau)
    assert f.kf.Ad[5, 5] == pytest.approx(phi2, rel=1e-12) and f.Q[-1, -1] == pytest.approx(4 * s2 * (1 - phi2 ** 2))
    f.reset(0.0)                                                   # a reset keeps the measured parameters
    assert f.deflection_params == (4 * s2, 2 * tau) and f.Q[-1, -1] == pytest.approx(4 * s2 * (1 - phi2 ** 2))
    assert f.pseudo_error_power() == pytest.approx(R11_ENC + 4 * s2 * (1 + phi2) / (1 - phi2))


def _ar1_record(tau, sig=4e-4, gyro_var=R22, seed=1, T=20000):
    """A known trajectory; theta_m/N = theta_l + delta (an AR(1) of sigma, tau) + encoder noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) * TS
    w1, w2 = 2 * np.pi * 0.5, 2 * np.pi * 2.1
    th = 0.3 * np.sin(w1 * t) + 0.05 * np.sin(w2 * t)
    dth = 0.3 * w1 * np.cos(w1 * t) + 0.05 * w2 * np.cos(w2 * t)
    ddth = -0.3 * w1 ** 2 * np.sin(w1 * t) - 0.05 * w2 ** 2 * np.sin(w2 * t)
    phi = math.exp(-TS / tau)
    w = rng.normal(0.0, sig * math.sqrt(1 - phi * phi), T)
    d = np.empty(T)
    d[0] = rng.normal(0.0, sig)
    for k in range(1, T):
        d[k] = phi * d[k - 1] + w[k]
    thm = N_GEAR * (th + d + rng.normal(0.0, math.sqrt(R11_ENC), T))
    gy = dth + 8e-3 + rng.normal(0.0, math.sqrt(gyro_var), T)
    acc = ddth + 0.03 + rng.normal(0.0, math.sqrt(3.2841e-3), T)
    return thm, gy, acc, th, d


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


@pytest.mark.parametrize("tau, bound", [(1.0, 0.6), (0.2, 1.0), (0.05, 1.0)])
def test_known_ar1_error_is_estimated_better_than_by_the_white_equivalent(tau, bound):
    """The same known sigma^2, tau_c given to both: the white-equivalent R11 (the long-run variance
    sigma^2 (1+phi)/(1-phi)) and the deflection state. With a slow deflection (tau_c = 1 s) the
    white filter leans on the drifting gyro and is worse than theta_m/N itself (measured 0.74 vs
    0.39 mrad); the state model is not (0.37). At tau_c 0.05-0.2 s both are near the gyro's angle
    random walk and the state is still not worse (measured 0.98x)."""
    sig = 4e-4
    thm, gy, acc, th, d = _ar1_record(tau, sig)
    phi = math.exp(-TS / tau)
    white = KKF(KKFConfig(R=(sig ** 2 * (1 + phi) / (1 - phi), R22)))
    gm = KKF(KKFConfig(deflection_state=True, deflection_sigma2=sig ** 2, deflection_tau_s=tau))
    err = {}
    for name, f in (("white", white), ("gm", gm)):
        f.reset(thm[0])
        r = f.run(thm, acc, gy)
        err[name] = _rms((r["theta_l"] - th)[2000:])
        Z = f.kf.Z
        assert np.array_equal(Z, Z.T) and np.linalg.eigvalsh(Z).min() > 0
    assert gm.kf.n == 6 and white.kf.n == 5
    motor = _rms(d[2000:])
    assert err["gm"] <= bound * err["white"], err
    assert err["gm"] < motor, (err, motor)


def test_out_of_range_deflection_parameters_are_refused():
    for kw in (dict(deflection_sigma2=0.0), dict(deflection_sigma2=math.nan), dict(deflection_tau_s=0.0),
               dict(deflection_tau_s=-1.0), dict(deflection_tau_s=math.inf)):
        with pytest.raises(ValueError, match="deflection"):
            KKF(KKFConfig(deflection_state=True, **kw))
    from flexjoint_estimation.adaptation import AdaptationConfig
    with pytest.raises(ValueError, match="adapt_Q"):
        KKF(KKFConfig(deflection_state=True, adaptation=AdaptationConfig(adapt_Q=True)))
    f = KKF(KKFConfig(deflection_state=True))
    before = (f.kf.Ad.copy(), f.Q.copy())
    for bad in ((0.0, 0.1), (1e-7, 0.0), (math.nan, 0.1), (1e-7, math.nan)):
        with pytest.raises(ValueError):
            f.set_deflection(*bad)
    assert np.array_equal(f.kf.Ad, before[0]) and np.array_equal(f.Q, before[1])   # unchanged
    with pytest.raises(ValueError, match="no deflection state"):
        KKF().set_deflection(1e-7, 0.1)
    with pytest.raises(ValueError, match="deflection_model must be one of"):
        EstimatorSettings(deflection_model="pink").validate()
    for kw, why in ((dict(R11_mode="fixed"), "R11_mode deflection"), (dict(filter="dkf_ag"), "kkf_ag"),
                    (dict(filter="kkf_a"), "kkf_ag"), (dict(adapt_Q=True), "adapt_Q")):
        with pytest.raises(ValueError, match=why):
            EstimatorSettings.from_mapping(dict(deflection_model="gauss_markov", **kw))
    assert EstimatorSettings().deflection_model == "white"               # opt-in: the default is unchanged


def test_node_core_replay_and_reproduce_agree_and_the_fast_engine_declines(closed_loop_data, tmp_path):
    """One closed-loop record (the one test_closed_loop_default.py uses): replay offline (auto ->
    exact engine, with the reason), the core's per-sample path and reproduce's batch path
    (DeflectionNoise.schedule + KKF.run) give the same estimate; the health check does not call a
    filter with a deflection state 'follows theta_m/N' (its modelled error power counts)."""
    from _foreign_bag import write_foreign_bag
    from flexjoint_estimation import batch
    from flexjoint_estimation.bagreplay import replay_offline
    from flexjoint_estimation.pipeline import build_filter, deflection_noise, model_from_settings
    d, N = closed_loop_data
    s = EstimatorSettings.from_mapping(dict(deflection_model="gauss_markov"))
    bag = write_foreign_bag(tmp_path / "cl", d, storage="mcap")
    res = replay_offline(bag, s)
    assert res.engine == "exact"
    if batch.HAVE_NUMBA:
        assert "gauss_markov" in res.fast_reason
        with pytest.raises(ValueError, match="fast replay engine does not apply"):
            replay_offline(bag, s, engine="fast")
    assert not res.health.follows_motor and res.health.r11_ratio < 10, res.health.text()
    # reproduce's path on the same samples
    model = model_from_settings(s)
    f = build_filter("kkf_ag", s, model)
    dn = deflection_noise(s, model)
    dn.schedule(d["theta_m_s"] / N, d["gyro_s"], int(round(s.t_switch_s / model.Ts)))
    r = f.run(d["theta_m_s"], d["acc_s"], d["gyro_s"], deflection=dn.deflection_schedule)
    np.testing.assert_allclose(res.table["theta_l"], r["theta_l"], rtol=0, atol=1e-9)
    motor = _rms(d["theta_m_s"] / N - d["theta_l_s"])
    white = replay_offline(bag, engine="exact")
    print(f"closed loop: gauss_markov {_rms(res.table['theta_l'] - d['theta_l_s']) / motor:.3f}, "
          f"white {_rms(white.table['theta_l'] - d['theta_l_s']) / motor:.3f} x motor-only")
