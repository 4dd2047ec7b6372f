"""V11-V13 of spec01 §9: LuGre model (2.17)-(2.19) and the exact bristle update of §3.6."""
import numpy as np
import pytest
from dataclasses import replace
from scipy.integrate import solve_ivp

from flexjoint_sim import lugre
from flexjoint_sim.params import load_single_joint_config


@pytest.fixture(scope="module")
def fp():
    return load_single_joint_config().plant.friction


def test_static_friction_values_V11(fp):
    v = np.array([1.0, 3.951, 10.0, 30.0])
    ref = np.array([0.108173, 0.107413, 0.111552, 0.133820])
    F = lugre.static_friction(v, fp)
    assert np.max(np.abs(F - ref)) < 1e-5
    assert np.max(np.abs(lugre.static_friction(-v, fp) + ref)) < 1e-5  # odd
    assert lugre.static_friction(0.0, fp) == 0.0
    assert isinstance(lugre.static_friction(1.0, fp), float)


def test_stribeck_curve(fp):
    assert lugre.g(0.0, fp) == pytest.approx(fp.Fs, rel=1e-15)
    assert lugre.g(1e3, fp) == pytest.approx(fp.Fc, rel=1e-12)
    assert lugre.g(fp.vs, fp) == pytest.approx(fp.Fc + (fp.Fs - fp.Fc) / np.e, rel=1e-14)


@pytest.mark.parametrize("v", [-30.0, -3.951, -0.2, 0.05, 1.0, 10.0, 30.0])
@pytest.mark.parametrize("z0", [-3e-3, 0.0, 2e-3])
def test_steady_state_after_transient_V12(fp, v, z0):
    h = 5e-4
    z = z0
    for _ in range(int(2.0 / h)):
        z = lugre.z_exact_step(z, v, h, fp)
    zss = lugre.g(v, fp) * np.sign(v) / fp.sigma0
    assert z == pytest.approx(zss, rel=1e-9, abs=1e-15)
    assert lugre.z_ss(v, fp) == pytest.approx(zss, rel=1e-15)
    assert lugre.z_dot(z, v, fp) == pytest.approx(0.0, abs=1e-9)
    F = lugre.friction_force(z, z, v, h, fp)
    assert F == pytest.approx(lugre.static_friction(v, fp), rel=1e-9)
    assert lugre.force_continuous(z, v, fp) == pytest.approx(lugre.static_friction(v, fp), rel=1e-9)


def test_exact_step_zero_velocity_and_semigroup(fp):
    assert lugre.z_exact_step(1.7e-3, 0.0, 1e-3, fp) == 1.7e-3
    z = np.array([-2e-3, 0.0, 1e-3])
    v = np.array([-5.0, 0.0, 20.0])
    one = lugre.z_exact_step(z, v, 1e-3, fp)
    two = lugre.z_exact_step(lugre.z_exact_step(z, v, 4e-4, fp), v, 6e-4, fp)
    np.testing.assert_allclose(one, two, rtol=1e-13, atol=1e-17)
    assert one.shape == (3,) and one[1] == 0.0


@pytest.mark.parametrize("v", [-12.0, 0.3, 30.0])
def test_exact_step_matches_ode(fp, v):
    z0, h = 1e-3, 1e-3
    sol = solve_ivp(lambda t, z: [lugre.z_dot(z[0], v, fp)], (0, h), [z0], method="Radau",
                    rtol=1e-12, atol=1e-16)
    assert lugre.z_exact_step(z0, v, h, fp) == pytest.approx(sol.y[0, -1], rel=1e-8, abs=1e-14)


def test_sigma0_override(fp):
    z1 = lugre.z_exact_step(0.0, 50.0, 1.0, fp, sigma0=80.0)
    assert z1 == pytest.approx(lugre.g(50.0, fp) / 80.0, rel=1e-12)


@pytest.mark.parametrize("sigma1", [0.0, 0.01])
def test_linear_in_parameters_form_V13(fp, sigma1):
    q = replace(fp, sigma1=sigma1)
    t = np.arange(0, 2.0, 1e-3)
    v = 20.0 * np.sin(2 * np.pi * 1.3 * t) + 0.5
    z = np.empty_like(t)
    zc = 0.0
    for k, vk in enumerate(v):
        z[k] = zc
        zc = lugre.z_exact_step(zc, vk, 1e-3, q)
    Phi = lugre.regressor(z, v, q)
    assert Phi.shape == (len(t), 3)
    F1 = Phi @ lugre.K_vector(q)
    F2 = lugre.force_continuous(z, v, q)
    assert np.max(np.abs(F1 - F2)) < 1e-12
    assert np.max(np.abs(F2)) > 0.1  # non-trivial trajectory


def test_friction_force_discrete(fp):
    q = replace(fp, sigma1=0.02)
    F = lugre.friction_force(1e-3, 2e-3, 3.0, 1e-3, q)
    assert F == pytest.approx(q.sigma0 * 2e-3 + 0.02 * 1.0 + q.sigma2 * 3.0, rel=1e-14)
