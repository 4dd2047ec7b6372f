"""Closed-loop transfer functions of seed ch. 7 §7.3.6 (flexjoint_control.ch7_analysis; spec 05 B.5,
B.8, C.4) with python-control, on the FANUC M-16iB/20 joints."""
import numpy as np
import pytest

from flexjoint_control import ch7_analysis as A
from flexjoint_control.nominal import nominal_for_robot


@pytest.fixture(scope="module")
def arm():
    rn = nominal_for_robot("fanuc_m16ib")
    return rn.nominal, rn.gains


@pytest.fixture(scope="module")
def loops(arm):
    nom, g = arm
    return [A.JointLoop.from_gains(nom, g, i) for i in range(nom.n)]


def test_b5_gains_are_the_spec_values(arm):
    """B.5 rule on the proposed M-16iB parameters."""
    _, g = arm
    np.testing.assert_allclose(g.kp, [18.8, 20.9, 25.2, 31.4, 31.4, 41.9], rtol=3e-3)
    np.testing.assert_allclose(g.kv, [0.287, 0.524, 0.249, 0.0623, 0.0687, 0.0490], rtol=3e-3)
    np.testing.assert_allclose(g.ki, [0.648, 1.318, 0.751, 0.235, 0.259, 0.247], rtol=3e-3)


@pytest.mark.parametrize("setting", A.SETTINGS)
def test_equivalent_controllers_give_the_closed_forms_on_the_nominal_plant(loops, setting):
    """-P_n/(1 + H P_n) with H built from the laws equals Eqs. (7.33), (7.36), (7.40)."""
    w = np.logspace(-3, 3, 200)
    for j in loops:
        m = A.loop_maps(A.controller(j, setting), A.rigid_plant(j))
        a, b = A._mag(m["e_d"], w), A._mag(A.closed_form_e_over_d(j, setting), w)
        np.testing.assert_allclose(a, b, rtol=1e-8)


def test_low_frequency_slopes_and_matched_asymptotes(loops):
    """C.4: |e/d| rises with +20 dB/dec (PID) and +60 dB/dec (DOB, ARC) at low frequency; with the
    matched tuning of B.7 the DOB and ARC asymptotes coincide (-3 tau_s^2 s^3/K_2 = -J_n s^3/(Gamma K_2))."""
    w = np.array([1e-4, 1e-3])
    for j in loops:
        mags = {st: A._mag(A.closed_form_e_over_d(j, st), w) for st in A.SETTINGS}
        slope = {st: 20 * np.log10(m[1] / m[0]) for st, m in mags.items()}
        assert slope["PID"] == pytest.approx(20.0, abs=0.01)
        assert slope["PID+DOB"] == pytest.approx(60.0, abs=0.01)
        assert slope["PID+ARC"] == pytest.approx(60.0, abs=0.01)
        assert mags["PID+DOB"][0] / mags["PID+ARC"][0] == pytest.approx(1.0, rel=1e-3)
        assert mags["PID+DOB"][0] == pytest.approx(3 * j.tau_s ** 2 * w[0] ** 3 / j.K2, rel=1e-3)


def test_stability_and_smallest_damping_on_the_two_mass_joints(arm):
    """B.5: PID, PID+DOB, PID+ARC all stable on each joint's two-mass model, smallest closed-loop
    damping ratios 0.15 / 0.17 / 0.13."""
    nom, g = arm
    res = A.analyse(nom, g)
    zeta = {st: min(res[i][st]["min_damping_two_mass"] for i in range(nom.n)) for st in A.SETTINGS}
    print("\nsmallest damping:", {k: round(v, 3) for k, v in zeta.items()})
    assert all(res[i][st]["stable_all"] for i in range(nom.n) for st in A.SETTINGS)
    assert zeta["PID"] == pytest.approx(0.15, abs=0.005)
    assert zeta["PID+DOB"] == pytest.approx(0.17, abs=0.005)
    assert zeta["PID+ARC"] == pytest.approx(0.13, abs=0.005)


def test_dob_and_arc_reject_low_frequencies_more_than_the_pid(arm):
    """Two-mass plant: |e/d| at 0.5 Hz is at least 5x smaller with DOB / ARC than with the PID."""
    nom, g = arm
    res = A.analyse(nom, g, freqs_hz=(0.5,))
    for i in range(nom.n):
        pid = res[i]["PID"]["e_d_at"][0]
        assert res[i]["PID+DOB"]["e_d_at"][0] < pid / 5
        assert res[i]["PID+ARC"]["e_d_at"][0] < pid / 5
