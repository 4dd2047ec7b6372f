"""Spec 02 §8.7(b) checks on the NONLINEAR plant (S1-NL, S2-NL, S3-cal) and the reproduction path.

The linear-plant halves are in test_spec_section8.py. Here the plant is flexjoint_sim's
SingleJointPlant (LuGre friction + transmission error, spec §8.1) with the §8.2 sensors, driven
by the full 50 s chirp (S1/S2 share the record, as in the seed) and, for S3-cal, the §8.3.2
trajectory tracked by the F1/F2 + P-PI controller; estimators configured by
``reproduce.scenario_settings`` (the node's parameters). One noise seed (the reproduction command
runs the spec's 5-seed Monte Carlo). Fixed-covariance filters use the steady-state gain freeze
(1e-8) to stay fast; adaptive ones run the exact form.
"""
import numpy as np
import pytest

from flexjoint_control import repro_ch3 as rp

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def agg():
    res = rp.run_all(plants=("NL",), scenarios=("S1", "S2", "S3-cal"), seeds=(11,), sst=1e-8,
                     verbose=False)
    return rp.aggregate(res), res


def r(agg, sc, name, metric="rms"):
    return rp._m(agg[0], sc, "NL", name, metric)


def test_A1_every_filter_beats_torsion_S1_NL(agg):
    for name in ("DKF-AG", "DKF-A", "KKF-AG", "KKF-A"):
        assert r(agg, "S1", name) < r(agg, "S1", "Torsion"), name
    # magnitude of the spec §8.8 cross-check (S1-NL Torsion 0.272 mrad)
    assert r(agg, "S1", "Torsion") == pytest.approx(0.272e-3, rel=0.1)


def test_A2_gyro_helps_the_kkf_S1_NL(agg):
    assert r(agg, "S1", "KKF-AG") < r(agg, "S1", "KKF-A")


def test_A3_gyro_does_not_help_the_dkf_S1_NL(agg):
    assert abs(r(agg, "S1", "DKF-AG") - r(agg, "S1", "DKF-A")) <= 0.1 * r(agg, "S1", "DKF-A")


def test_A4_dkf_degrades_under_parameter_error_S2_NL(agg):
    assert r(agg, "S2", "DKF-AG") > r(agg, "S1", "DKF-AG")


def test_A5_kkf_insensitive_to_plant_parameters_S2_NL(agg):
    assert r(agg, "S2", "KKF-AG") <= 1.25 * r(agg, "S1", "KKF-AG")


def test_A7_kkf_biases_recovered_S2_NL(agg):
    for b in ("b_a", "b_v"):
        assert abs(r(agg, "S2", "KKF-AG", f"{b}_final_rel")) <= 0.10, b


def test_A9_calibrated_kkf_in_closed_loop_S3cal_NL(agg):
    assert r(agg, "S3-cal", "KKF-AG") < 0.6 * r(agg, "S3-cal", "Torsion")


def test_adapted_R_respects_the_envelope_cap_S2_NL(agg):
    s = agg[1][("S2", "NL")]["series"]
    assert np.all(s["DKF-AG:R"].max(axis=0) <= np.array([5e-3, 1.5e-3, 15.0]) * (1 + 1e-12))
    assert np.all(s["KKF-AG:R"].max(axis=0) <= np.array([3e-7, 2e-3]) * (1 + 1e-12))


def test_checks_table_marks_report_only_items(agg):
    cks = {(c[0], c[1]): c for c in rp.checks(agg[0])}
    assert cks[("A11", "S1-NL")][3] is False and cks[("A6", "S2-NL")][3] is False
    assert cks[("A9", "S3-cal-NL")][2] is True
    md = rp.table_md(agg[0], 1)
    assert "[0.327]" in md and "S3-cal-NL" in md


def test_r_cap_sensitivity_changes_only_the_dkf():
    """Spec §8.6: `--r-cap safe` reaches the S2 filters (the DKF's adapted R sits at the envelope
    cap, the KKF's never reaches a cap) and turns A6 report-only."""
    d = rp.simulate_chirp("NL", 3, 12.0)
    env = rp.run_case("S2", "NL", 3, d)
    safe = rp.run_case("S2", "NL", 3, d, r_cap="safe")
    assert safe["DKF-AG"]["rms"] < 0.5 * env["DKF-AG"]["rms"]
    assert safe["KKF-AG"]["rms"] == pytest.approx(env["KKF-AG"]["rms"], rel=1e-12)
    agg = rp.aggregate({("S2", "L"): {"runs": [safe]}})
    a6 = {cap: [c for c in rp.checks(agg, cap) if c[0] == "A6"] for cap in ("envelope", "safe")}
    assert a6["envelope"][0][3] and not a6["safe"][0][3]       # robust only under the spec's cap
