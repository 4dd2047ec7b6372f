"""Reference values of spec 02 §1.3, §3.3, §4.2, §4.5 to the printed digits; ranks."""
from decimal import Decimal

import numpy as np
import pytest

from flexjoint_estimation.dkf import DKFConfig, dkf_continuous_model, dkf_discrete_model
from flexjoint_estimation.kalman import (controllability_rank, observability_rank,
                                         zoh_discretize)
from flexjoint_estimation.kkf import (kkf_alpha, kkf_continuous_model, kkf_discrete_model,
                                      prefilter_coefficients)


def assert_printed(value, printed: str):
    """value rounds to the printed decimal string (half a unit of its last digit)."""
    d = Decimal(printed)
    half_ulp = 0.5 * 10.0 ** d.as_tuple().exponent
    assert abs(float(value) - float(d)) <= half_ulp * (1 + 1e-9), (value, printed)


def assert_all_printed(values, printed):
    for v, p in zip(np.ravel(values), printed):
        assert_printed(v, p)


AC_REF = ["0", "1", "0", "0",
          "-9116.789", "-15.91897", "729343.1", "1105.778",
          "0", "0", "0", "1",
          "56.98529", "0.08639706", "-4558.824", "-6.911765"]
AD_REF = ["0.9954813", "9.905971e-4", "0.3615000", "6.688646e-4",
          "-8.992950", "0.9797697", "719.4360", "1.452258",
          "2.826463e-5", "5.225996e-8", "0.9977388", "9.958164e-4",
          "5.627045e-2", "1.134683e-4", "-4.501636", "0.9909138"]
BDU_REF = ["9.354133e-4", "1.864478", "3.137667e-8", "9.836244e-5"]


def test_dkf_continuous_model_table_2_1():
    A, Bu, Bw, C = dkf_continuous_model(DKFConfig())
    assert_all_printed(A[:4, :4], AC_REF)
    assert_printed(Bu[1, 0], "1882.176")
    assert np.all(A[4:, :] == 0) and np.all(A[:, 4:] == 0)
    # C_m rows (spec §3.1): encoder, gyro (+b_v), acc = A_c4 x + b_a
    assert C.tolist()[0] == [1, 0, 0, 0, 0, 0]
    assert C.tolist()[1] == [0, 0, 0, 1, 0, 1]
    np.testing.assert_array_equal(C[2, :4], A[3, :4])
    assert C[2, 4] == 1 and C[2, 5] == 0
    # w = [-n_u, n_ba, n_bv]: B_mw = [[B_uc, 0], [0, I2]]
    np.testing.assert_array_equal(Bw[:, 0], Bu[:, 0])
    np.testing.assert_array_equal(Bw[4:, 1:], np.eye(2))
    ev = np.sort_complex(np.linalg.eigvals(A[:4, :4]))
    for e, im in ((ev[0], "-116.4"), (ev[1], "116.4")):
        assert_printed(e.real, "-11.07")
        assert_printed(e.imag, im)
    assert_printed(ev[2].real, "-0.699")
    assert abs(ev[3]) < 1e-9


def test_dkf_zoh_reference_values():
    Ad, Bdu, Bdw, Cd = dkf_discrete_model(DKFConfig())
    assert_all_printed(Ad[:4, :4], AD_REF)
    assert_all_printed(Bdu[:4, 0], BDU_REF)
    np.testing.assert_array_equal(Ad[4:, 4:], np.eye(2))      # bias rows/cols identity
    assert np.all(Ad[:4, 4:] == 0) and np.all(Ad[4:, :4] == 0)
    assert np.all(Bdu[4:] == 0)
    np.testing.assert_allclose(Bdw[:, 0], Bdu[:, 0], rtol=1e-13)
    np.testing.assert_allclose(Bdw[:, 1], 1e-3 * np.eye(6)[4], atol=1e-18)
    np.testing.assert_allclose(Bdw[:, 2], 1e-3 * np.eye(6)[5], atol=1e-18)
    np.testing.assert_array_equal(Cd, dkf_continuous_model(DKFConfig())[3])


def test_dkf_variants_dimensions():
    Ad, Bdu, Bdw, Cd = dkf_discrete_model(DKFConfig(use_gyro=False))
    assert Ad.shape == (5, 5) and Bdw.shape == (5, 2) and Cd.shape == (2, 5)
    assert Cd[1, 4] == 1.0                                      # acc row sees b_a
    assert_all_printed(Ad[:4, :4], AD_REF)


@pytest.mark.parametrize("beta,alpha,row1,bdu1,bdw12", [
    (1.0, "103.6726", ["0.9015204", "0.09847955", "5.009043e-5", "1.684005e-8", "0"],
     "1.684005e-8", "4.231648e-12"),
    (0.5, "51.83628", ["0.9494843", "0.0505157", "2.547605e-5", "8.528572e-9", "0"],
     "8.528572e-9", "2.137645e-12"),
])
def test_kkf_zoh_reference_values(beta, alpha, row1, bdu1, bdw12):
    a = kkf_alpha(beta)
    assert_printed(a, alpha)
    Ad, Bdu, Bdw, Cd = kkf_discrete_model(a, 1e-3)
    assert_all_printed(Ad[0], row1)
    T = 1e-3
    np.testing.assert_allclose(Ad[1:], [[0, 1, T, T * T / 2, 0], [0, 0, 1, T, 0],
                                        [0, 0, 0, 1, 0], [0, 0, 0, 0, 1]], rtol=1e-12, atol=1e-18)
    assert_printed(Bdu[0, 0], bdu1)
    np.testing.assert_allclose(Bdu[1:, 0], [5e-7, 1e-3, 0, 0], rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(Bdw[:, 0], Bdu[:, 0], rtol=1e-12)
    assert_printed(Bdw[0, 1], bdw12)
    if beta == 1.0:
        assert_all_printed(Bdw[:, 1], ["4.231648e-12", "1.666667e-10", "5e-7", "1e-3", "0"])
    np.testing.assert_allclose(Bdw[:, 2], [0, 0, 0, 0, 1e-3], atol=1e-18)
    np.testing.assert_array_equal(Cd, [[1, 0, 0, 0, 0], [0, 0, 1, 0, 1]])


def test_kkf_continuous_structure():
    A, Bu, Bw, C = kkf_continuous_model(2.0)
    np.testing.assert_array_equal(A, [[-2, 2, 0, 0, 0], [0, 0, 1, 0, 0], [0, 0, 0, 1, 0],
                                      [0, 0, 0, 0, 0], [0, 0, 0, 0, 0]])
    np.testing.assert_array_equal(Bu[:, 0], [0, 0, 1, 0, 0])
    np.testing.assert_array_equal(Bw, np.vstack([np.zeros((2, 3)), np.eye(3)]))
    A4, Bu4, Bw4, C4 = kkf_continuous_model(2.0, use_gyro=False)       # spec §4.4
    np.testing.assert_array_equal(A4, A[:4, :4])
    np.testing.assert_array_equal(Bw4, [[0, 0], [0, 0], [1, 0], [0, 1]])
    np.testing.assert_array_equal(C4, [[1, 0, 0, 0]])


def test_alpha_conventions():
    assert kkf_alpha(1.0, 16.5, "two_pi_beta_fb") == pytest.approx(2 * np.pi * 16.5)
    assert kkf_alpha(0.5, 16.5, "beta_fb_rad_s") == pytest.approx(8.25)
    with pytest.raises(ValueError):
        kkf_alpha(1.0, 16.5, "hz")
    with pytest.raises(ValueError):
        kkf_alpha(0.0)


@pytest.mark.parametrize("beta,ref", [(1.0, ("0.9015204", "0.05009043", "0.04838913")),
                                      (0.5, ("0.9494843", "0.02547605", "0.02503965"))])
def test_foh_prefilter_coefficients(beta, ref):
    alpha = kkf_alpha(beta)
    a, b0, b1 = prefilter_coefficients(alpha, 1e-3, "foh")
    for v, p in zip((a, b0, b1), ref):
        assert_printed(v, p)
    assert a + b0 + b1 == pytest.approx(1.0, abs=1e-15)             # unit DC gain
    Ad = kkf_discrete_model(alpha, 1e-3)[0]
    assert b0 == pytest.approx(Ad[0, 2] / 1e-3, rel=1e-12)          # spec §4.5 note


def test_prefilter_options_unit_dc_gain():
    for kind in ("foh", "tustin", "zoh"):
        a, b0, b1 = prefilter_coefficients(100.0, 1e-3, kind)
        assert a + b0 + b1 == pytest.approx(1.0, abs=1e-14)
    with pytest.raises(ValueError):
        prefilter_coefficients(100.0, 1e-3, "cubic")


def test_observability_and_controllability_ranks():
    for cfg, r in [(DKFConfig(), 6), (DKFConfig(use_gyro=False), 5)]:
        Ad, Bdu, Bdw, Cd = dkf_discrete_model(cfg)
        assert observability_rank(Ad, Cd) == r
        assert controllability_rank(Ad, Bdw) == r
    a = kkf_alpha(1.0)
    for g, r in [(True, 5), (False, 4)]:
        Ad, Bdu, Bdw, Cd = kkf_discrete_model(a, 1e-3, use_gyro=g)
        assert observability_rank(Ad, Cd) == r
        assert controllability_rank(Ad, Bdw) == r
    # The rank test can fail: gyro only (no pseudo-position) cannot see theta_l, theta_lf.
    Ad, _, _, Cd = kkf_discrete_model(a, 1e-3)
    assert observability_rank(Ad, Cd[1:]) < 5


def test_zoh_discretize_matches_series():
    A = np.array([[0.0, 1.0], [-4.0, -0.4]])
    B = np.array([[0.0], [1.0]])
    Ts = 1e-3
    Ad, Bd, Bw = zoh_discretize(A, B, B, Ts)
    # truncated series sum_k A^k Ts^(k+1)/(k+1)!
    S, term = np.zeros((2, 2)), np.eye(2) * Ts
    for k in range(1, 20):
        S += term
        term = term @ A * Ts / (k + 1)
    np.testing.assert_allclose(Bd, S @ B, rtol=1e-12)
    np.testing.assert_allclose(Bw, Bd, rtol=1e-14)
    np.testing.assert_allclose(Ad, np.eye(2) + A @ S, rtol=1e-12)
