"""V1-V7 of spec01 §9: linear two-mass model, Eqs. (2.8)-(2.14), reference numbers of §2.11."""
import numpy as np
import pytest
from scipy import signal

from flexjoint_sim.linear_model import (characteristic_frequencies, delta_coeffs, discretize,
                                        freq_response, ss_freq_response, state_space,
                                        transfer_functions)
from flexjoint_sim.params import load_single_joint_config, scaled

REL = 1e-4


@pytest.fixture(scope="module")
def p():
    return load_single_joint_config().plant


def rel(a, b):
    return np.max(np.abs(np.asarray(a) - np.asarray(b)) / np.abs(np.asarray(b)))


def test_state_matrix_rows(p):
    Ac, Buc, Bdc, Cm, Cl = state_space(p)
    assert Buc[1, 0] == pytest.approx(1882.176, rel=REL)
    assert Bdc[3, 1] == pytest.approx(0.1470588, rel=REL)
    assert Bdc[1, 0] == Buc[1, 0] and Bdc[3, 0] == 0 and Bdc[1, 1] == 0
    assert rel(Ac[1], [-9116.789, -15.91897, 729343.1, 1105.778]) < REL
    assert rel(Ac[3], [56.98529, 0.08639706, -4558.824, -6.911765]) < REL
    np.testing.assert_array_equal(Ac[0], [0, 1, 0, 0])
    np.testing.assert_array_equal(Ac[2], [0, 0, 0, 1])
    np.testing.assert_array_equal(Cm, [[1, 0, 0, 0]])
    np.testing.assert_array_equal(Cl, [[0, 0, 1, 0]])


def test_delta_coeffs(p):
    c = delta_coeffs(p)
    assert rel(c[:4], [3.61284e-3, 0.0824838, 49.46016, 34.534]) < REL
    assert c[4] == 0.0


def test_poles_V2_V4(p):
    Ac = state_space(p)[0]
    ev = np.linalg.eigvals(Ac)
    ev = ev[np.argsort(np.abs(ev))]
    assert abs(ev[0]) < 1e-9
    assert ev[1].real == pytest.approx(-0.69901, rel=REL) and abs(ev[1].imag) < 1e-9
    cp = ev[2] if ev[2].imag > 0 else ev[3]
    assert cp.real == pytest.approx(-11.0659, rel=REL)
    assert cp.imag == pytest.approx(116.4138, rel=REL)
    assert abs(cp) / (2 * np.pi) == pytest.approx(18.611, abs=0.05)  # V2
    assert abs(cp) / (2 * np.pi) == pytest.approx(18.611, rel=REL)
    assert -cp.real / abs(cp) == pytest.approx(0.0946, abs=5e-5)
    # the TF denominator has the same roots
    r = np.roots(delta_coeffs(p))
    assert np.allclose(np.sort_complex(r), np.sort_complex(ev), rtol=1e-7, atol=1e-9)


def test_zeros_V1_V4(p):
    tf = transfer_functions(p)
    zm = np.roots(tf["Pmu"][0])
    zp = zm[np.argmax(zm.imag)]
    assert zp.real == pytest.approx(-3.45588, rel=REL)
    assert zp.imag == pytest.approx(67.43056, rel=REL)
    assert abs(zp) / (2 * np.pi) == pytest.approx(10.746, abs=0.05)  # V1
    assert abs(zp) / (2 * np.pi) == pytest.approx(10.746, rel=REL)
    assert -zp.real / abs(zp) == pytest.approx(0.0512, abs=5e-5)
    zl = np.roots(tf["Plu"][0])
    assert zl[0] == pytest.approx(-659.57, rel=REL)


def test_characteristic_frequencies_V3(p):
    w_ar, w_r = characteristic_frequencies(p)
    assert w_ar == pytest.approx(67.519, rel=REL)
    assert w_r == pytest.approx(116.943, rel=REL)
    assert w_ar / (2 * np.pi) == pytest.approx(10.746, rel=REL)
    assert w_r / (2 * np.pi) == pytest.approx(18.612, rel=REL)


@pytest.mark.parametrize("f, Pmu, Plu, Pldl", [
    (1.0, -15.60988 - 1.72730j, -0.196830 - 0.021763j, -2.44935e-3 - 2.7453e-4j),
    (5.0, -0.536714 - 0.015149j, -8.55904e-3 - 1.29213e-4j, -9.5449e-5 - 2.763e-6j),
])
def test_frequency_response_vectors_V6(p, f, Pmu, Plu, Pldl):
    tf = transfer_functions(p)
    for key, ref in (("Pmu", Pmu), ("Plu", Plu), ("Pldl", Pldl)):
        val = complex(freq_response(tf[key], f))
        assert abs(val - ref) / abs(ref) < REL, (key, val, ref)
    if f == 1.0:
        assert 20 * np.log10(abs(freq_response(tf["Pmu"], f))) == pytest.approx(23.92, abs=0.005)


def test_state_space_equals_transfer_functions_V5(p):
    tf = transfer_functions(p)
    f = np.array([0.01, 0.3, 1.0, 5.0, 10.746, 18.611, 50.0, 300.0])
    ss = ss_freq_response(p, f)
    for key in ("Pmu", "Plu", "Pmdl", "Pldl"):
        assert rel(ss[key], freq_response(tf[key], f)) < 1e-9, key
    # reciprocity P_md_l = P_lu, and dbar_m enters like u
    assert rel(ss["Pmdl"], ss["Plu"]) < 1e-9
    Ac, Buc, Bdc, Cm, Cl = state_space(p)
    np.testing.assert_array_equal(Bdc[:, 0:1], Buc)
    # velocity / acceleration TFs (2.10)
    s = 2j * np.pi * f
    assert rel(freq_response(tf["Gm"], f), s * ss["Pmu"]) < 1e-9
    assert rel(freq_response(tf["Gl"], f), s ** 2 * ss["Plu"]) < 1e-9


def test_scipy_ss2tf_agrees(p):
    Ac, Buc, Bdc, Cm, Cl = state_space(p)
    num, den = signal.ss2tf(Ac, Buc, Cm, np.zeros((1, 1)))
    ref_num, ref_den = transfer_functions(p)["Pmu"]
    k = den[0] / ref_den[0]
    assert rel(den[:4] / k, ref_den[:4]) < 1e-8
    assert rel(num[0][-3:] / k, ref_num) < 1e-8


def test_low_frequency_limits(p):
    tf = transfer_functions(p)
    f = 1e-5
    s = 2j * np.pi * f
    assert abs(freq_response(tf["Pmu"], f) * s * (p.dm + p.dl / p.N ** 2) - 1) < 1e-3
    assert abs(freq_response(tf["Pldl"], f) * s * (p.N ** 2 * p.dm + p.dl) - 1) < 1e-3


def test_motor_to_load_bandwidth_V7(p):
    tf = transfer_functions(p)
    f = np.linspace(5, 25, 20001)
    g = 20 * np.log10(np.abs(p.N * freq_response(tf["Plu"], f) / freq_response(tf["Pmu"], f)))
    assert g.max() == pytest.approx(19.85, abs=0.02)
    assert f[np.argmax(g)] == pytest.approx(10.72, abs=0.02)
    f3 = f[np.argmax((g < -3.0) & (f > 11))]
    assert f3 == pytest.approx(16.73, abs=0.02)


def test_scaled_model_moves_the_frequencies(p):
    q = scaled(p, Jl=1.15, kj=0.85)
    w_ar, _ = characteristic_frequencies(q)
    assert w_ar == pytest.approx(np.sqrt(0.85 * p.kj / (1.15 * p.Jl)), rel=1e-12)
    assert characteristic_frequencies(p)[0] == pytest.approx(67.519, rel=REL)


def test_discretize_shapes(p):
    Ad, Bd = discretize(p, 1e-3)
    assert Ad.shape == (4, 4) and Bd.shape == (4, 3)
    assert np.max(np.abs(np.linalg.eigvals(Ad))) <= 1 + 1e-12
