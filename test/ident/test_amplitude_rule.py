"""The FANUC chirp amplitude rule (procedure.chirp_amplitudes, docs/ident.md "Excitation amplitude
rule"): from F_s and the torque limits only, the former 10 % reachable as rule "fixed"."""
import numpy as np
import pytest

from flexjoint_sim.fanuc import load_config
from flexjoint_sim.ident import procedure as P


def test_friction_rule_bounds_the_friction_share_within_floor_and_cap():
    cfg = load_config()
    Fs, lim = np.asarray(cfg.friction.Fs, float), np.asarray(cfg.limits.tau_max, float)
    A = P.chirp_amplitudes(Fs, lim, "friction")
    assert np.all(A >= P.AMPLITUDE_FLOOR * lim - 1e-12) and np.all(A <= P.AMPLITUDE_CAP * lim + 1e-12)
    share = 4 * Fs / (np.pi * A)                 # the friction's first harmonic over the chirp amplitude
    uncapped = A < P.AMPLITUDE_CAP * lim
    assert np.all(share[uncapped] <= P.AMPLITUDE_EPS + 1e-12)
    # where the floor does not bind, the rule is the bound itself, not more
    free = uncapped & (A > P.AMPLITUDE_FLOOR * lim)
    assert free.any() and np.allclose(share[free], P.AMPLITUDE_EPS)
    # a joint with a larger F_s gets a larger chirp (monotone), never past the cap
    assert np.all(P.chirp_amplitudes(10 * Fs, lim) == P.AMPLITUDE_CAP * lim)


def test_fixed_rule_is_the_former_plan_and_default_is_friction():
    cfg = load_config()
    lim = np.asarray(cfg.limits.tau_max, float)
    assert np.array_equal(P.robot_setup("fanuc_m16ib", amplitude_rule="fixed").chirp_amplitude, 0.1 * lim)
    rs = P.robot_setup("fanuc_m16ib")
    assert np.array_equal(rs.chirp_amplitude, P.chirp_amplitudes(cfg.friction.Fs, lim, "friction"))
    assert P.robot_setup("single_joint").chirp_amplitude.tolist() == [0.2]      # the seed's, spec 01 §8.6
    with pytest.raises(ValueError, match="amplitude rule must be one of"):
        P.robot_setup("fanuc_m16ib", amplitude_rule="large")
    frf = P.frf_plan(rs, "joint4", duration=2.0)
    assert frf.meta()["amplitude"] == rs.chirp_amplitude[3]
