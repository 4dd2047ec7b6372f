"""The FANUC reference the identified joints are checked against, and the arm plans' own refusals."""
import numpy as np
import pytest

from flexjoint_sim.ident import procedure as P


@pytest.mark.parametrize("joint", ["joint1", "joint2", "joint5"])
def test_braked_modes_are_the_zeros_and_poles_of_the_response(joint):
    """The modes (scipy's generalized eigenproblem) and the response (a linear solve per frequency)
    are two computations of one model: undamped, |G| vanishes at every anti-resonance and blows up at
    every resonance (a collocated input: zeros and poles interlace)."""
    zeros, poles = P.braked_arm_modes(None, joint)
    assert 2 <= zeros.size == poles.size <= 6          # interlaced; modes the joint does not move are left out
    assert np.all(np.sort(zeros) < np.sort(poles))
    f_ref = np.array([1.0, 3.0, 45.0])
    g_ref = np.abs(P.braked_arm_response(None, joint, f_ref, damped=False))
    with np.errstate(all="ignore"):
        g_zero = np.abs(P.braked_arm_response(None, joint, zeros, damped=False))
        g_pole = np.abs(P.braked_arm_response(None, joint, poles * (1 + 1e-9), damped=False))
    assert np.all(g_zero < 1e-6 * g_ref.min())
    assert np.all(g_pole > 1e5 * g_ref.max())


def test_arm_reference_is_the_dominant_pair():
    from flexjoint_ilc.reproduce_ident import arm_reference
    ref = arm_reference("joint1")
    zeros, poles = P.braked_arm_modes(None, "joint1")
    assert ref["f_ar_true"] in zeros and ref["f_r_true"] in poles
    assert ref["f_ar_true"] == pytest.approx(ref["notch_damped"], rel=0.01)
    assert ref["f_r_true"] == pytest.approx(ref["peak_damped"], rel=0.01)
    assert ref["f_r_true"] > ref["f_ar_true"]


def test_sigma0_refused_on_gravity_joints():
    rs = P.robot_setup("fanuc_m16ib")
    with pytest.raises(ValueError, match="gravity forbids"):
        P.small_motion_plan(rs, "joint2", 0.5)


@pytest.mark.slow
def test_arm_joint_identified_into_a_yaml_the_arm_loads(tmp_path):
    """One joint's short chirp (others braked) -> identify -> YAML: the arm plant's loader and
    the controller's nominal model take the identified drive values; the others keep the base's."""
    from flexjoint_control.nominal import nominal_for_robot
    from flexjoint_ilc.ident_runs import run_arm
    from flexjoint_ilc.identify import identify
    from flexjoint_sim.fanuc import FlexibleArm, load_config
    # the former fixed 10 % amplitude on a short chirp: this test is about the YAML the fit writes; the
    # accuracy of the default plan (the two rules, 50 s) is test_ident_arm_results' from the stored run
    rs = P.robot_setup("fanuc_m16ib", amplitude_rule="fixed")
    rec = run_arm(P.frf_plan(rs, "joint1", duration=8.0), seed=2)
    assert rec.meta["brakes"] == ["joint2", "joint3", "joint4", "joint5", "joint6"]
    y = tmp_path / "arm_id.yaml"
    res = identify([], robot="fanuc_m16ib", records=[rec], out=y, verbose=False)
    tm = res["yaml_values"]["joint1"]["two_mass"]
    cfg, base = load_config(str(y)), load_config()
    assert cfg.drive.KJ[0] == tm["kj"] and cfg.drive.Mm[0] == tm["Jm"] and cfg.drive.DJ[0] == tm["dj"]
    assert cfg.drive.KJ[0] != base.drive.KJ[0]
    assert np.array_equal(np.delete(cfg.drive.KJ, 0), np.delete(base.drive.KJ, 0))
    assert np.array_equal(cfg.drive.N, base.drive.N)
    nom = nominal_for_robot("fanuc_m16ib", str(y)).nominal
    assert float(nom.kj[0]) == tm["kj"]
    arm = FlexibleArm(cfg, seed=0)
    m = arm.reset(q_l=rs.postures["joint1"], seed=0)
    for _ in range(20):
        m = arm.step(np.zeros(6))
    assert np.all(np.isfinite(m.q_m))
