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


def test_batched_projection_equals_the_per_sample_one():
    """recover_series' stacked projection = model.project_so3 matrix by matrix, including
    far-from-orthogonal and reflected (det < 0) inputs that take the SVD branch."""
    from flexjoint_estimation.ee.mdkkf import _project_so3_batch
    rng = np.random.default_rng(4)
    A = np.array([_rand_rot(rng) + e * rng.normal(size=(3, 3)) for e in (1e-9, 1e-6, 1e-3, 0.3) for _ in range(25)])
    A[::17] = A[::17] @ np.diag([1.0, 1.0, -1.0])
    got = _project_so3_batch(A)
    for a, g in zip(A, got):
        np.testing.assert_allclose(g, M.project_so3(a), atol=1e-13)
        assert np.linalg.det(g) > 0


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
