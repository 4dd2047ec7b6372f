"""Spec 01 §8.1's posture rule searched on the braked arm model (ident/posture.py)."""
import numpy as np
import pytest

from flexjoint_sim.ident import procedure as P
from flexjoint_sim.ident.excitation import FANUC_ID_POSTURES
from flexjoint_sim.ident.posture import C_MAX, RIGID_MAX_HZ, BrakedArm, search_posture

# a small budget: the test checks the rule, not how far a long search gets
BUDGET = dict(samples=256, starts=3, maxfev=300)


@pytest.fixture(scope="module")
def arm():
    return BrakedArm()


@pytest.fixture(scope="module")
def j5(arm):
    return search_posture("joint5", arm=arm, **BUDGET)


def test_coupling_modes_are_the_braked_arm_modes(arm):
    """The score's dominant pair is one of braked_arm_modes' zeros and poles (two computations of
    one model), and at F26 the wrist joints are coupled: why identify refuses them there."""
    for joint in ("joint1", "joint4", "joint5"):
        q = FANUC_ID_POSTURES[joint]
        s = arm.coupling(joint, q)
        zeros, poles = P.braked_arm_modes(None, joint, q)
        assert np.min(np.abs(zeros - s.f_ar)) <= 1e-6 * s.f_ar
        assert np.min(np.abs(poles - s.f_r)) <= 1e-6 * s.f_r
        i = arm.names.index(joint)
        assert s.Jl == pytest.approx(arm.rob.M_l(np.asarray(q))[i, i], rel=1e-12)
    assert arm.coupling("joint1", FANUC_ID_POSTURES["joint1"]).c < 0.05
    for joint in ("joint3", "joint4", "joint5", "joint6"):
        assert arm.coupling(joint, FANUC_ID_POSTURES[joint]).c > 0.3


def test_search_is_deterministic_within_limits_and_decoupled(arm, j5):
    again = search_posture("joint5", arm=BrakedArm(), **BUDGET)
    assert np.array_equal(j5.posture, again.posture) and j5.c_span == again.c_span
    lo, hi = arm.q_limits[:, 0], arm.q_limits[:, 1]
    i = arm.names.index("joint5")
    assert np.all(j5.posture >= lo) and np.all(j5.posture <= hi)
    # the whole drift (the plan's travel) stays inside the limits
    assert lo[i] + j5.span / 2 <= j5.posture[i] <= hi[i] - j5.span / 2
    assert j5.posture[0] == FANUC_ID_POSTURES["joint5"][0]      # J1 does not enter M_l or G
    # the reported score is the model's, recomputed along the drift
    c_span, f_rigid = arm.worst_over_span("joint5", j5.posture, j5.span)
    assert (c_span, f_rigid) == (j5.c_span, j5.f_rigid_span)
    assert j5.accepted and j5.c_span <= C_MAX and j5.f_rigid_span <= RIGID_MAX_HZ
    # the inertia is not given away for it: at least F26's [M_l]_55
    assert j5.coupling.Jl >= 0.99 * arm.coupling("joint5", FANUC_ID_POSTURES["joint5"]).Jl


def test_decoupled_posture_makes_the_arm_a_two_inertia_joint(arm, j5):
    """Where the score is small, the arm's own damped FRF (notch and peak read as a measured one)
    is the two-inertia (2.11) response with J_l = [M_l(q)]_ii: within 1 %, against 17-64 % at F26."""
    from flexjoint_ilc.reproduce_ident import arm_reference
    ref = arm_reference("joint5", j5.posture)
    assert ref["f_ar_true"] == pytest.approx(ref["f_ar_211"], rel=0.01)
    assert ref["f_r_true"] == pytest.approx(ref["f_r_211"], rel=0.01)
    f26 = arm_reference("joint5")
    assert abs(f26["f_r_true"] / f26["f_r_211"] - 1) > 0.1


def test_posture_rule_argument():
    with pytest.raises(ValueError, match="posture must be one of"):
        P.robot_setup("fanuc_m16ib", posture="best")
    with pytest.raises(ValueError, match="only the FANUC arm"):
        P.robot_setup("single_joint", posture="search")
    rs = P.robot_setup("fanuc_m16ib")
    assert rs.posture_rule == "f26" and rs.travel is None and not rs.posture_search
    assert np.array_equal(rs.frf_posture("joint4"), rs.postures["joint4"])


def test_searched_rule_moves_only_the_chirp(monkeypatch):
    """posture="search": the chirp runs at the searched posture, drift reversing every SPAN; the
    friction sweep stays at F26 (gravity-free for J5 as §8.1 asks of the friction tests)."""
    from flexjoint_sim.ident import posture as PS
    real = PS.search_posture
    monkeypatch.setattr(PS, "search_posture", lambda j, **kw: real(j, **kw, **BUDGET))
    rs = P.robot_setup("fanuc_m16ib", posture="search", joints=["joint5"])
    s = rs.posture_search["joint5"]
    assert list(rs.posture_search) == ["joint5"] and rs.travel == PS.SPAN
    frf = P.frf_plan(rs, "joint5", duration=2.0)
    assert np.allclose(frf.positions[0], s.posture)
    i = rs.index("joint5")
    assert np.all(np.abs(frf.positions[:, i] - s.posture[i]) <= PS.SPAN / 2 + 1e-9)
    sweep = P.sweep_plan(rs, "joint5", count=2)
    assert np.allclose(np.delete(sweep.positions[0], i), np.delete(FANUC_ID_POSTURES["joint5"], i))
    assert np.array_equal(rs.frf_posture("joint4"), rs.postures["joint4"])


@pytest.mark.slow
def test_searched_posture_identifies_joint5_within_3_percent(arm, j5):
    """J5's 20 s chirp at the searched posture (drift reversing every posture.SPAN), others braked:
    identify's anti-resonance and resonance within the issue's 3 % of the arm's own at that
    posture. The same chirp at F26 is refused (more than one mode)."""
    from flexjoint_ilc.reproduce_ident import arm_joint
    from flexjoint_sim.ident.posture import SPAN
    rs = P.robot_setup("fanuc_m16ib")
    searched = P.with_overrides(rs, frf_postures={"joint5": j5.posture}, travel=SPAN)
    r = arm_joint("joint5", 0, 20.0, searched)
    assert "refused" not in r, r.get("refused")
    assert abs(r["err_f_ar"]) <= 0.03 and abs(r["err_f_r"]) <= 0.03, (r["err_f_ar"], r["err_f_r"])
    assert r["posture"] == pytest.approx(list(j5.posture))
    assert "refused" in arm_joint("joint5", 0, 20.0, rs)


def test_excite_refuses_a_posture_rule_for_the_single_joint(capsys):
    from flexjoint_ilc.ident_runs import main
    assert main(["--robot", "single_joint", "--posture", "search", "--out", "unused"]) == 1
    assert "only the FANUC arm" in capsys.readouterr().err


@pytest.mark.parametrize("amp", [["0.1", "0.2"], ["-0.1"]])
def test_reproduce_refuses_a_bad_amplitude_before_any_run(amp, capsys):
    from flexjoint_ilc.reproduce_ident import main
    with pytest.raises(SystemExit):
        main(["--arm", "--arm-amplitude", *amp])
    assert "--arm-amplitude takes one positive fraction or 6" in capsys.readouterr().err


def test_searched_table_names_the_posture_and_an_unmet_bound():
    from flexjoint_ilc.reproduce_ident import tables
    row = {"joint": "joint3", "seed": 0, "Jl_posture": 23.0, "f_ar_211": 11.0, "f_r_211": 19.0, "f_ar_true": 11.0,
           "f_r_true": 19.5, "f_ar": 11.1, "f_r": 19.4, "err_f_ar": 0.1 / 11, "err_f_r": -0.1 / 19.5}
    search = {"joint3": {"posture_deg": [0.0, -5.9, -105.8, -90.3, 0.4, -89.7], "c_span": 0.0667, "c_max": 0.02,
                         "accepted": False}}
    t = tables({"arm": [row], "arm_search": [row], "search": search})
    assert "not met" in t["arm_search"] and "-5.9 / -105.8 / -90.3 / 0.4 / -89.7" in t["arm_search"]
    assert "searched posture" not in t["arm"] and t["arm"].count("| yes |") == 1
