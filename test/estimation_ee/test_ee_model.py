"""MD-KKF model layer (spec 03 §4-§5): the closed-form ZOH discretisation against scipy's
matrix exponential, the SO(3) projection against the SVD, the open loop against the exact
rotation exponential, recovery as the inverse of the error definition (4.8)."""
import numpy as np
import pytest
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from flexjoint_estimation.ee import model as M


def _rand_rot(rng):
    return Rotation.random(random_state=rng).as_matrix()


@pytest.mark.parametrize("seed", range(4))
def test_phi_gamma_equal_scipy_expm(seed):
    """Eq. (4.13): Phi = e^{F Ts}, Gamma = int e^{F tau} G dtau (Van Loan block exponential)."""
    rng = np.random.default_rng(seed)
    R, Ro = _rand_rot(rng), _rand_rot(rng)
    w, f, r = rng.normal(size=3) * 2, rng.normal(size=3) * 10, rng.normal(size=3) * 0.2
    Ts = 1e-3 * (1 + seed)
    F, G = M.F_G(R, Ro, w, f, r)
    blk = np.zeros((15, 15))
    blk[:9, :9], blk[:9, 9:] = F, G
    E = expm(blk * Ts)
    F13, F23 = M.error_blocks(R, w, f, r)
    Phi, Gam = M.phi_gamma(F13, F23, Ro, r, Ts)
    np.testing.assert_allclose(Phi, E[:9, :9], rtol=0, atol=1e-13)
    np.testing.assert_allclose(Gam, E[:9, 9:], rtol=0, atol=1e-13)
    # F^3 = 0 (why the closed form ends)
    assert np.abs(F @ F @ F).max() == 0.0


def test_error_blocks_are_the_derivation_of_4_10():
    """F13 psi = d(p-dot)/d psi and F23 psi = d(v-dot)/d psi of (4.6) with R^o = (I - [psi x]) R."""
    rng = np.random.default_rng(7)
    R = _rand_rot(rng)
    w, f, r = rng.normal(size=3), rng.normal(size=3) * 9, rng.normal(size=3) * 0.2
    psi = 1e-7 * rng.normal(size=3)
    Ro = (np.eye(3) - M.skew(psi)) @ R
    F13, F23 = M.error_blocks(R, w, f, r)
    dpdot = -Ro @ M.skew(r) @ w - (-R @ M.skew(r) @ w)           # (4.6a) - (4.1a), noise-free
    dvdot = Ro @ f - R @ f
    np.testing.assert_allclose(dpdot, F13 @ psi, atol=1e-12)
    np.testing.assert_allclose(dvdot, F23 @ psi, atol=1e-12)


@pytest.mark.parametrize("eps", [1e-9, 1e-4, 0.3])
def test_project_so3_equals_svd_polar_factor(eps):
    rng = np.random.default_rng(3)
    for _ in range(20):
        A = _rand_rot(rng) + eps * rng.normal(size=(3, 3))
        U, _, Vt = np.linalg.svd(A)
        want = U @ Vt
        if np.linalg.det(want) < 0:
            U[:, -1] *= -1
            want = U @ Vt
        got = M.project_so3(A)
        np.testing.assert_allclose(got, want, atol=1e-13)
        np.testing.assert_allclose(got @ got.T, np.eye(3), atol=1e-14)


def test_recover_series_equals_the_per_sample_recovery():
    """recover_series = model.recover sample by sample (bit for bit: the same compiled code),
    with R NaN where psi or R^o is not finite and p, v still the plain differences."""
    from flexjoint_estimation.ee.mdkkf import recover_series
    rng = np.random.default_rng(4)
    n = 60
    Ro = np.array([_rand_rot(rng) for _ in range(n)])
    po, vo = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    dx = rng.normal(size=(n, 9)) * np.repeat([1e-3, 1e-2, 3e-3], 3)
    dx[7, 7], Ro[11, 0, 0] = np.nan, np.inf
    p, v, R = recover_series(po, vo, Ro, dx)
    for k in range(n):
        np.testing.assert_array_equal(p[k], po[k] - dx[k, :3])
        np.testing.assert_array_equal(v[k], vo[k] - dx[k, 3:6])
        if k in (7, 11):
            assert np.isnan(R[k]).all()
            continue
        np.testing.assert_array_equal(R[k], M.recover(po[k], vo[k], Ro[k], dx[k])[2])
        np.testing.assert_allclose(R[k], M.project_so3(np.linalg.solve(np.eye(3) - M.skew(dx[k, 6:]), Ro[k])),
                                   atol=1e-15)


@pytest.mark.parametrize("seed", range(4))
def test_fast_linearisation_and_propagation_equal_the_dense_forms(seed):
    """phi_qd_into = phi_gamma + Gamma W Gamma^T; congruence_into = Phi Z Phi^T + Qd and
    phi_mv_into = Phi x (dense numpy); open_loop_step and rotate_back = their matrix forms."""
    rng = np.random.default_rng(10 + seed)
    R, Ro = _rand_rot(rng), _rand_rot(rng)
    w, f, r = rng.normal(size=3) * 2, rng.normal(size=3) * 10, rng.normal(size=3) * 0.2
    Ts = 1e-3 * (1 + seed)
    A, B = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
    W = np.zeros((6, 6))
    W[:3, :3], W[3:, 3:] = A @ A.T * 1e-5, B @ B.T * 1e-3
    Phi, Gam = M.phi_gamma(*M.error_blocks(R, w, f, r), R, r, Ts)
    Qd = Gam @ W @ Gam.T
    P2, Q2 = np.full((9, 9), np.nan), np.full((9, 9), np.nan)
    M.phi_qd_into(R, w, f, r, Ts, W, P2, Q2)
    np.testing.assert_allclose(P2, Phi, rtol=0, atol=1e-16)
    np.testing.assert_allclose(Q2, Qd, rtol=0, atol=1e-14 * np.abs(Qd).max())
    X = rng.normal(size=(9, 9))
    Z = X @ X.T
    out = np.full((9, 9), np.nan)
    M.congruence_into(Phi, Z, Qd, out)
    want = Phi @ Z @ Phi.T + Qd
    np.testing.assert_allclose(out, want, rtol=0, atol=1e-14 * np.abs(want).max())
    assert np.array_equal(out, out.T)
    x, y = rng.normal(size=9), np.full(9, np.nan)
    M.phi_mv_into(Phi, x, y)
    np.testing.assert_allclose(y, Phi @ x, rtol=0, atol=1e-15)
    po, vo, g = rng.normal(size=3), rng.normal(size=3), np.array([0.0, 0.0, -9.81])
    p1, v1, R1 = M.open_loop_step(po, vo, Ro, w, f, r, g, Ts)
    Wx = M.skew(w)
    R1w = M.project_so3(Ro @ (np.eye(3) + Ts * Wx + 0.5 * Ts * Ts * Wx @ Wx))
    a = R1w @ f + g
    np.testing.assert_allclose(R1, R1w, rtol=0, atol=1e-15)
    np.testing.assert_allclose(p1, po + Ts * vo - Ts * R1w @ np.cross(r, w) + 0.5 * Ts * Ts * a, rtol=0, atol=1e-15)
    np.testing.assert_allclose(v1, vo + Ts * a, rtol=0, atol=1e-15)
    psi = rng.normal(size=3) * 1e-3
    np.testing.assert_allclose(M.rotate_back(psi, Ro), M.project_so3(np.linalg.solve(np.eye(3) - M.skew(psi), Ro)),
                               rtol=0, atol=1e-15)
    # inputs Newton leaves to the SVD: reflected (det < 0) and overflowing (det = inf; a NaN step
    # must not count as converged), through the in-place projections too
    z3 = np.zeros(3)
    for bad in (np.diag([1.0, 1.0, -1.0]) @ Ro, 1e200 * Ro):
        U, _, Vt = np.linalg.svd(bad)
        want = U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt
        np.testing.assert_allclose(M.project_so3(bad), want, atol=1e-15)
        np.testing.assert_allclose(M.open_loop_step(z3, z3, bad, z3, z3, z3, z3, Ts)[2], want, atol=1e-15)
        np.testing.assert_allclose(M.rotate_back(z3, bad), want, atol=1e-15)


def test_open_loop_constant_rate_matches_exponential():
    """(4.7a) is the exponential to O(Ts^3) per step: constant rate for 1 s, 1 kHz -> the angle
    error is bounded by ~ n Ts^3 |w|^3 / 6."""
    w = np.array([0.3, -1.2, 0.8])
    Ts, n = 1e-3, 1000
    R = np.eye(3)
    p, v = np.zeros(3), np.zeros(3)
    g = np.array([0.0, 0.0, -9.81])
    for _ in range(n):
        p, v, R = M.open_loop_step(p, v, R, w, np.zeros(3), np.zeros(3), g, Ts)
    want = Rotation.from_rotvec(w * Ts * n).as_matrix()
    err = np.linalg.norm(Rotation.from_matrix(R @ want.T).as_rotvec())
    assert err < n * Ts ** 3 * np.linalg.norm(w) ** 3 / 6 * 1.5
    # free fall with zero specific force: exact for constant acceleration (Taylor is exact)
    np.testing.assert_allclose(v, g * n * Ts, atol=1e-12)
    np.testing.assert_allclose(p, 0.5 * g * (n * Ts) ** 2, atol=1e-12)


def test_recover_inverts_error_definition():
    """(4.17) inverts (4.8): with dx = (p^o - p, v^o - v, psi) and R^o = (I - [psi x]) R."""
    rng = np.random.default_rng(1)
    R = _rand_rot(rng)
    p, v = rng.normal(size=3), rng.normal(size=3)
    dx = np.r_[1e-3 * rng.normal(size=3), 1e-3 * rng.normal(size=3), 1e-3 * rng.normal(size=3)]
    Ro = (np.eye(3) - M.skew(dx[6:])) @ R
    ph, vh, Rh = M.recover(p + dx[:3], v + dx[3:6], Ro, dx)
    np.testing.assert_allclose(ph, p, atol=1e-15)
    np.testing.assert_allclose(vh, v, atol=1e-15)
    # (I - Psi) is a rotation only to first order: R^ = R up to O(|psi|^2) after the projection
    assert np.linalg.norm(Rotation.from_matrix(Rh @ R.T).as_rotvec()) < 2 * np.linalg.norm(dx[6:]) ** 2


def test_settings_validation():
    with pytest.raises(ValueError, match="positive definite"):
        M.EESettings(position_cov=np.diag([1e-8, 0.0, 1e-8]))
    with pytest.raises(ValueError, match="variant"):
        M.EESettings(variant="C")
    with pytest.raises(ValueError, match="gain_mode"):
        M.EESettings(gain_mode="magic")
    with pytest.raises(ValueError, match="lever_arm"):
        M.EESettings(lever_arm=[0.1, 0.0])
    s = M.EESettings(gyro_cov=[1e-4, 2e-4, 3e-4])
    np.testing.assert_array_equal(s.W[:3, :3], np.diag([1e-4, 2e-4, 3e-4]))
