"""Spec 02 §8.7(b) acceptance checks that need no plant simulator: S1-L and S2-L.

Plant L (the linear joint, Eq. 2.13 with Table 2.1) is simulated inside the test by its
exact ZOH discretisation (_est_synth), driven by the §8.3.1 quadratic chirp for the full
50 s, sensors per §8.2 (quantised encoders, gyro/acc noise and constant biases). One noise
seed (the spec's 5-seed Monte-Carlo means are the job of the reproduction scripts).
Checks A1-A8 on the linear plant; the *-NL halves and A9-A11 need the nonlinear plant /
closed loop of flexjoint_sim and are not covered here.
"""
import numpy as np
import pytest

from _est_synth import TABLE_2_1, chirp, rms, simulate_linear_joint
from flexjoint_estimation.adaptation import AdaptationConfig
from flexjoint_estimation.baselines import torsion_baseline
from flexjoint_estimation.dkf import DKF, DKFConfig
from flexjoint_estimation.kkf import KKF, KKFConfig

pytestmark = pytest.mark.slow

FAST = 1e-8       # steady-state freeze for fixed covariances; effect << the 1e-5 rad metrics


@pytest.fixture(scope="module")
def runs():
    t, u = chirp()
    d = simulate_linear_joint(u, seed=2026)
    th, gy, acc = d["theta_m_s"], d["gyro_s"], d["acc_s"]
    truth = d["theta_l_s"]                                   # load encoder (§8.5)
    out = {"Torsion": dict(theta_l=torsion_baseline(th, 80.0))}
    # S1 (= Exp. A): Table 3.1 covariances, nominal parameters, beta = 1 (§8.4)
    out["S1", "DKF-AG"] = DKF(DKFConfig(steady_state_tol=FAST)).run(th, u, gy, acc)
    out["S1", "DKF-A"] = DKF(DKFConfig(use_gyro=False, steady_state_tol=FAST)).run(
        th, u, None, acc)
    out["S1", "KKF-AG"] = KKF(KKFConfig(beta=1.0, steady_state_tol=FAST)).run(th, acc, gy)
    out["S1", "KKF-A"] = KKF(KKFConfig(beta=1.0, use_gyro=False,
                                       steady_state_tol=FAST)).run(th, acc)
    # S2 (= Exp. B): bias variances reset, +20 % J_l and k_j in the DKF, R adaptation
    # N_R = 1000, full matrix, 'envelope' cap, beta = 0.5 (§8.4)
    ad = AdaptationConfig(adapt_R=True, N_R=1000, mode="full", R_cap_profile="envelope")
    p = dict(TABLE_2_1, J_l=1.2 * TABLE_2_1["J_l"], k_j=1.2 * TABLE_2_1["k_j"])
    out["S2", "DKF-AG"] = DKF(DKFConfig(**p, Q=(1e-4, 1e-4, 0.1), adaptation=ad)).run(
        th, u, gy, acc, record_R=True)
    out["S2", "KKF-AG"] = KKF(KKFConfig(beta=0.5, Q=(3.2841e-3, 1e-4, 0.1), adaptation=ad)).run(
        th, acc, gy, record_R=True)
    r = {k: rms(v["theta_l"] - truth) for k, v in out.items()}
    return d, out, r


def test_A1_every_filter_beats_torsion(runs):
    _, _, r = runs
    for name in ("DKF-AG", "DKF-A", "KKF-AG", "KKF-A"):
        assert r["S1", name] < r["Torsion"], name
    # magnitudes of the spec §8.8 cross-check (S1-L: 0.415 / 0.012 / 0.187 / 0.211 mrad)
    assert r["Torsion"] == pytest.approx(0.415e-3, rel=0.05)
    assert r["S1", "KKF-AG"] == pytest.approx(0.187e-3, rel=0.15)


def test_A2_gyro_helps_the_kkf(runs):
    _, _, r = runs
    assert r["S1", "KKF-AG"] < r["S1", "KKF-A"]


def test_A3_gyro_does_not_help_the_dkf(runs):
    _, _, r = runs
    assert abs(r["S1", "DKF-AG"] - r["S1", "DKF-A"]) <= 0.1 * r["S1", "DKF-A"]


def test_A4_dkf_degrades_under_parameter_error(runs):
    _, _, r = runs
    assert r["S2", "DKF-AG"] > r["S1", "DKF-AG"]


def test_A5_kkf_insensitive_to_plant_parameters(runs):
    _, _, r = runs
    assert r["S2", "KKF-AG"] <= 1.25 * r["S1", "KKF-AG"]


def test_A6_kkf_beats_dkf_in_S2(runs):
    _, _, r = runs
    assert r["S2", "KKF-AG"] < r["S2", "DKF-AG"]


@pytest.mark.parametrize("flt", ["DKF-AG", "KKF-AG"])
def test_A7_biases_recovered_in_S2(runs, flt):
    d, out, _ = runs
    o = out["S2", flt]
    last = slice(-5000, None)
    for key in ("b_a", "b_v"):
        assert abs(np.mean(o[key][last]) - d[key]) <= 0.10 * d[key], key


def test_A8_adapted_R_peaks_near_resonance(runs):
    _, out, _ = runs
    t_dkf = np.argmax(out["S2", "DKF-AG"]["R_diag"][:, 2]) * 1e-3     # DKF R(3,3)
    t_kkf = np.argmax(out["S2", "KKF-AG"]["R_diag"][:, 0]) * 1e-3     # KKF R(1,1)
    assert 25.0 <= t_dkf <= 35.0
    assert 25.0 <= t_kkf <= 35.0


def test_adapted_R_stays_in_envelope(runs):
    _, out, _ = runs
    assert np.all(out["S2", "DKF-AG"]["R_diag"].max(axis=0) <= [5e-3, 1.5e-3, 15.0])
    assert np.all(out["S2", "KKF-AG"]["R_diag"].max(axis=0) <= [3e-7, 2e-3])
