"""Data the identification cannot use is refused with the reason named (issue 20 "Bad data").

Each case takes the good 12 s chirp record (or a short run) and breaks one thing; the good record
itself must fit, so a refusal is the check's doing and not a broken fixture.
"""
import copy

import numpy as np
import pytest

from flexjoint_ilc.ident_runs import run_single_joint
from flexjoint_ilc.identify import analyse_record, identify
from flexjoint_sim import interfaces as ifc
from flexjoint_sim.ident import procedure as P
from flexjoint_sim.ident.checks import IdentRefused
from flexjoint_sim.ident.excitation import chirp_plan


def _true_freqs():
    from flexjoint_sim.ident.models import TwoMass
    from flexjoint_sim.params import load_single_joint_config
    p = load_single_joint_config().plant
    w_ar, w_r = TwoMass(N=p.N, Jm=p.Jm, Jl=p.Jl, kj=p.kj, dj=p.dj, dm=p.dm, dl=p.dl).frequencies_undamped()
    return w_ar / 2 / np.pi, w_r / 2 / np.pi


def test_good_record_fits(chirp_rec, rs):
    res = analyse_record(chirp_rec, rs)
    fit = res["fit"].to_dict()
    f_ar, f_r = _true_freqs()
    # a 12 s chirp, a quarter of the seed's: the acceptance figures (50 s, 3 seeds) are in docs/ident.md
    assert fit["w_ar_211"] / 2 / np.pi == pytest.approx(f_ar, rel=0.03)
    assert fit["w_r_211"] / 2 / np.pi == pytest.approx(f_r, rel=0.03)
    assert np.median(res["frf"].coherence) > 0.9


def _broken(rec, **changes):
    r = copy.deepcopy(rec)
    for k, fn in changes.items():
        fn(r)
    return r


def test_no_excitation_refused(chirp_rec, rs):
    def zero_r(r):
        r.plan_effort[:] = 0.0
    with pytest.raises(IdentRefused, match="no excitation"):
        analyse_record(_broken(chirp_rec, r=zero_r), rs)


def test_clipped_torque_refused_at_known_limit(chirp_rec, rs):
    peak = float(np.max(np.abs(chirp_rec.streams[ifc.COMMAND]["effort"])))

    def low_limit(r):
        r.meta["torque_limit"] = [0.6 * peak]
        u = r.streams[ifc.COMMAND]["effort"]
        u[:] = np.clip(u, -0.6 * peak, 0.6 * peak)
    with pytest.raises(IdentRefused, match=r"clipped torques: \d+ of \d+ commands of joint1 at the \+-"):
        analyse_record(_broken(chirp_rec, u=low_limit), rs)


def test_clipped_torque_refused_as_plateau_without_limit(chirp_rec, rs):
    peak = float(np.max(np.abs(chirp_rec.streams[ifc.COMMAND]["effort"])))

    def clip(r):
        r.meta.pop("torque_limit", None)
        u = r.streams[ifc.COMMAND]["effort"]
        u[:] = np.clip(u, -0.7 * peak, 0.7 * peak)
    with pytest.raises(IdentRefused, match="saturation plateau"):
        analyse_record(_broken(chirp_rec, u=clip), rs)


def test_unrelated_excitation_refused_for_coherence(chirp_rec, rs):
    """The recorded r does not drive the motion (wrong column, another run's plan): coherence ~ 0."""
    def shuffle(r):
        rng = np.random.default_rng(0)
        r.plan_effort[:, 0] = 0.2 * rng.standard_normal(r.plan_effort.shape[0])
    with pytest.raises(IdentRefused, match=r"coherence 0\.\d+ < 0.5 over the band"):
        analyse_record(_broken(chirp_rec, r=shuffle), rs)


def test_band_not_excited_refused(rs):
    """The recipe claims 0.5-50 Hz but the chirp stopped at 8 Hz: the upper band has no coherence."""
    plan = chirp_plan("joint1", rs.joint_names, rs.postures["joint1"], float(rs.N[0]), rs.Ts,
                      f0=0.5, f1=8.0, duration=12.0)
    plan.info["band_hz"] = [0.5, 50.0]
    rec = run_single_joint(plan, seed=4)
    with pytest.raises(IdentRefused, match=r"coherence .* < 0.5 over the band 0.5-50 Hz"):
        analyse_record(rec, rs)


def test_too_short_run_refused(rs):
    rec = run_single_joint(P.frf_plan(rs, "joint1", duration=2.0), seed=5)
    with pytest.raises(IdentRefused, match=r"run too short: .* needs \d+\.\d+ s"):
        analyse_record(rec, rs)


def test_non_finite_samples_refused(chirp_rec, rs):
    def nan(r):
        q = r.streams[ifc.JOINT_STATES]["position"]
        q[q.shape[0] // 2] = np.nan
    with pytest.raises(IdentRefused, match="non-finite samples"):
        analyse_record(_broken(chirp_rec, q=nan), rs)


def test_missing_stream_refused(chirp_rec, rs):
    def drop(r):
        del r.streams[ifc.COMMAND]
    with pytest.raises(IdentRefused, match="missing: joint_states.position and effort_command.effort are needed"):
        analyse_record(_broken(chirp_rec, c=drop), rs)


def test_ordinary_iteration_refused(chirp_rec, rs):
    def strip(r):
        r.meta.pop("identification")
    with pytest.raises(IdentRefused, match="not an identification bag"):
        analyse_record(_broken(chirp_rec, m=strip), rs)


def test_window_outside_record_refused(chirp_rec, rs):
    def cut(r):
        r.meta["identification"] = dict(r.meta["identification"], window=[0, 10 ** 7])
    with pytest.raises(IdentRefused, match="outside the record"):
        analyse_record(_broken(chirp_rec, m=cut), rs)


def test_wrong_joint_names_refused(chirp_rec):
    def rename(r):
        r.meta["joint_names"] = ["elbow"]
    with pytest.raises(IdentRefused, match=r"joints \['elbow'\] != the robot's \['joint1'\]"):
        identify([], records=[_broken(chirp_rec, m=rename)], verbose=False)


def test_friction_too_few_speeds_and_stuck_legs(rs):
    from flexjoint_sim.ident.friction_fit import fit_static, static_points
    plan = P.sweep_plan(rs, "joint1", speeds=[5.0, 20.0])
    rec = run_single_joint(plan, seed=6)
    res_u, q = rec.streams[ifc.COMMAND]["effort"][:, 0], rec.streams[ifc.JOINT_STATES]["position"][:, 0] * rs.N[0]
    pts = static_points(res_u, q, plan.info["segments"], rs.Ts)
    with pytest.raises(IdentRefused, match="at least 5 speeds, got 4"):
        fit_static(pts)
    with pytest.raises(IdentRefused, match="did not move in the planned direction"):
        static_points(res_u, np.zeros_like(q), plan.info["segments"], rs.Ts)


def test_cli_refusal_exit_2_names_reason(tmp_path, capsys):
    from flexjoint_ilc.identify import main
    (tmp_path / "notabag").mkdir()
    assert main([str(tmp_path / "notabag"), "--out", str(tmp_path / "x.yaml")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("identify refused: ") and "no metadata.yaml" in err
    assert not (tmp_path / "x.yaml").exists()


def test_two_mass_fit_that_misses_the_frf_refused():
    """A fitted resonance away from the FRF's peak (several comparable modes) or outside the band."""
    from flexjoint_sim.ident.checks import require_two_mass
    require_two_mass(10.7, 18.6, 10.75, 18.61, (0.5, 50.0), "joint1")          # consistent: passes
    with pytest.raises(IdentRefused, match=r"fitted resonance 13.69 Hz vs 15.72 Hz .* \(-12.9 %"):
        require_two_mass(8.0, 13.69, 7.8, 15.72, (0.5, 50.0), "joint3")
    with pytest.raises(IdentRefused, match="fitted resonance 74.77 Hz lies outside the band 0.5-50 Hz"):
        require_two_mass(12.5, 74.77, 12.6, 15.9, (0.5, 50.0), "joint4")
