"""Seed ch. 9 on the arm: per-joint laws, beta check, (9.4)-(9.5), trainer, a short twin campaign.

The campaign tests run the 2 s compressed square (ch5_square_2s) for a few iterations (a few
seconds per iteration); the full 10-iteration, 5 s reproduction is `make reproduce-ch9`.
"""
import math
from dataclasses import replace

import numpy as np
import pytest

from flexjoint_control.nominal import nominal_for_robot
from flexjoint_ilc.arm.campaign import ArmCampaignConfig, check_convergence, run_arm_campaign, task
from flexjoint_ilc.arm.convergence import refusals
from flexjoint_ilc.arm.trainer import (ARM_HYBRID, ArmDataError, ArmTrainerConfig, default_cutoffs, initial_offset,
                                       train_arm)
from flexjoint_ilc.arm.twin import ArmTwin
from flexjoint_ilc.bagio import BagError
from flexjoint_ilc.laws import QFilterConfig, ch9_gains, ch9_gains_joints, q_filter, q_filter_joints
from flexjoint_ilc.trainer import UpdateRejected

Ts = 1e-3
PATH = "ch5_square_2s"


# -- per-joint laws --------------------------------------------------------------------------------
def test_per_joint_gains_are_the_single_joint_law_per_column():
    rng = np.random.default_rng(1)
    ep2, prev, g_prev = rng.uniform(0.1, 2, 6), rng.uniform(0.1, 2, 6), rng.uniform(0.2, 1, 6)
    e_inf, e0 = rng.uniform(1e-4, 1e-3, 6), rng.uniform(1e-4, 1e-3, 6)
    settled = [False, True, False, False, True, False]
    g_u, g_r = ch9_gains_joints(ep2, prev, g_prev, e_inf, e0, settled)
    for i in range(6):
        assert (g_u[i], g_r[i]) == ch9_gains(ep2[i], prev[i], g_prev[i], e_inf[i], e0[i], settled=settled[i])
    assert g_u[1] == 0.2 and g_u[4] == 0.2                     # settled: rho = 1 -> floor
    # initial run (no previous state): gamma_u,0 = 1, gamma_r,0 = (1 - 0.8) * 1 = 0.2 on every joint
    g_u, g_r = ch9_gains_joints(ep2, None, None, e_inf, None)
    assert np.all(g_u == 1.0) and np.allclose(g_r, 0.2)


def test_q_filter_per_joint_uses_each_joints_cutoff_and_is_zero_phase():
    t = np.arange(0, 2, Ts)
    x = np.column_stack([np.sin(2 * np.pi * 12 * t), np.sin(2 * np.pi * 12 * t)])
    qs = [QFilterConfig(6.0), QFilterConfig(40.0)]
    y = q_filter_joints(x, qs, Ts)
    for i in range(2):
        assert np.array_equal(y[:, i], q_filter(x[:, i], qs[i], Ts))
        sel = slice(500, 1500)
        gain = np.dot(y[sel, i], x[sel, i]) / np.dot(x[sel, i], x[sel, i])
        quad = np.dot(y[sel, i], np.cos(2 * np.pi * 12 * t[sel])) / np.dot(x[sel, i], x[sel, i])
        assert gain == pytest.approx(qs[i].magnitude(np.array([2 * np.pi * 12]), Ts)[0], rel=1e-3)
        assert abs(quad) < 1e-3
    with pytest.raises(ValueError, match="3 Q filters for 2 joints"):
        q_filter_joints(x, qs + qs[:1], Ts)


def test_default_cutoffs_are_the_first_anti_resonances():
    nom = nominal_for_robot("fanuc_m16ib").nominal
    f = np.array(default_cutoffs(nom))
    assert f == pytest.approx([9, 10, 12, 15, 15, 20], rel=2e-3)       # F5 (K_J rounded in the YAML)


# -- beta check per joint --------------------------------------------------------------------------
def test_beta_check_passes_at_the_default_cutoffs_and_refuses_beta_ge_1():
    cfg = ArmCampaignConfig(path=PATH)
    beta = check_convergence(cfg)
    for s in ("RefILC(L)", "TrqILC(L)", ARM_HYBRID, "RefILC(M)+TrqILC(M)"):
        assert refusals(beta, s, "path") == []
    # the path's inertia variation is small; the workspace's is large and fails on J1 (reported)
    assert max(r["beta_r_L"] for r in beta["path"]) < 1.0
    assert beta["workspace"][0]["beta_r_L"] > 1.0
    # 3x the anti-resonance: the motor-side stages of J4 are not convergent any more -> refused
    hi = replace(cfg, trainer=ArmTrainerConfig(setting="RefILC(M)+TrqILC(M)",
                                               q_cutoff_hz=tuple(3 * f for f in (9, 10, 12, 15, 15, 20))))
    bad = refusals(check_convergence(hi), "RefILC(M)+TrqILC(M)", "path")
    assert any(b.startswith("joint 4 beta_r_M") for b in bad)
    with pytest.raises(ValueError, match="convergence check failed"):
        run_arm_campaign(replace(hi, iterations=1), verbose=False)


# -- initialisation (9.4)-(9.5) ---------------------------------------------------------------------
def test_initial_plan_carries_the_full_nominal_feedforward():
    """(9.4b): tau_ln,0 + tau_nl,0 = tau_ff,0 = tau_md,0 + N^-1 tau_ld exactly, with tau_ln,0 from
    the controller's own tables of plan 0."""
    from flexjoint_control.baseline import plan_tables
    ap, plan0, _, _, robot, cfg = task(PATH)
    nom = nominal_for_robot("fanuc_m16ib").nominal
    rho0, tau_ld, F = initial_offset(ap.q, ap.dq, ap.ddq, nom, cfg, robot)
    assert np.allclose(rho0, ap.positions - ap.q, rtol=0, atol=1e-12)      # = arm_plan's deflection compensation
    qs = ArmTrainerConfig().q_filters(nom)
    assert np.array_equal(plan0.positions, ap.q + q_filter_joints(rho0, qs, Ts))
    tab = plan_tables(nom, plan0.positions, Ts, "exact")
    assert np.all(np.abs(tab.tau_ln) < nominal_for_robot("fanuc_m16ib").torque_limit)   # no F2 impulses
    n = ap.q.shape[0]
    ddq_md = np.gradient(tab.dq_md[:n], Ts, axis=0)
    r_l, N = np.asarray(cfg.drive.r_l), nom.N
    tau_ff = nom.Jm * ddq_md + nom.dm * tab.dq_md[:n] + (1 - r_l / N) * F + tau_ld / N
    assert np.allclose(tab.tau_ln[:n] + plan0.effort, tau_ff, rtol=0, atol=1e-12)
    # at rest the feedforward holds gravity: G / N on the motor side
    assert np.allclose(plan0.effort[0], robot.G(ap.q[0]) / N, rtol=0, atol=1e-3)      # 1e-4 of the limits


# -- trainer on a twin record -----------------------------------------------------------------------
@pytest.fixture(scope="module")
def record0():
    ap, plan0, _, _, _, _ = task(PATH)
    return ArmTwin().run_iteration(0, 0, ap.q, plan0, {"setting_id": ARM_HYBRID})


def test_trainer_first_update_per_joint_gains_and_state(record0):
    plan = train_arm(record0, ArmTrainerConfig(setting=ARM_HYBRID))
    info = plan.info
    assert info["gamma_u"] == [1.0] * 6 and np.allclose(info["gamma_r"], 0.2)     # (9.12) at k = 0
    ls = info["learner_state"]
    assert len(ls["e0_inf"]) == 6 and len(ls["ep2_prev"]) == 6 and ls["k"] == 1
    assert info["signal"] == "ch5 KKF-Offline estimate"
    assert plan.positions.shape == record0.plan.shape and np.all(np.isfinite(plan.effort))
    # the plan is a pure function of the record
    again = train_arm(record0, ArmTrainerConfig(setting=ARM_HYBRID))
    assert np.array_equal(again.positions, plan.positions) and np.array_equal(again.effort, plan.effort)


def test_single_stage_settings_hold_the_other_stage_filtered(record0):
    ref = train_arm(record0, ArmTrainerConfig(setting="RefILC(L)"))
    trq = train_arm(record0, ArmTrainerConfig(setting="TrqILC(L)"))
    assert ref.info["gamma_u"] == [0.0] * 6 and ref.info["gamma_r"] == [1.0] * 6
    assert trq.info["gamma_r"] == [0.0] * 6 and trq.info["gamma_u"] == [1.0] * 6
    qs = ArmTrainerConfig().q_filters(nominal_for_robot("fanuc_m16ib").nominal)
    assert np.array_equal(ref.effort, q_filter_joints(record0.plan_effort, qs, Ts))       # literal Q tau_nl
    held = train_arm(record0, ArmTrainerConfig(setting="RefILC(L)", hold_unfiltered_when_gamma_zero=True))
    assert np.array_equal(held.effort, record0.plan_effort)


def test_truth_signal_is_an_explicit_option_and_refused_without_truth(record0):
    p = train_arm(record0, ArmTrainerConfig(learning_signal="truth"))
    assert "ground truth" in p.info["signal"]
    bare = replace(record0, truth={})
    with pytest.raises(BagError, match="a robot never does"):
        train_arm(bare, ArmTrainerConfig(learning_signal="truth"))
    assert ArmTrainerConfig().learning_signal == "estimate"


def test_stage_a_friction_option_reaches_the_learning_estimate(record0):
    """stage_a_friction 'lugre' (the nominal LuGre in (5.3), docs/ilc_arm.md): the estimate the
    trainer learns from moves, and on the resting wrist J4, where friction holds torque, it is
    closer to the true load angle; the default stays the seed's Coulomb term."""
    from flexjoint_ilc.arm.trainer import load_side_signal
    assert ArmTrainerConfig().stage_a_friction == "coulomb"
    err = {}
    for fr in ("coulomb", "lugre"):
        q_hat, _, info = load_side_signal(record0, ArmTrainerConfig(stage_a_friction=fr))
        err[fr] = np.sqrt(np.mean((q_hat - record0.truth["q_l"]) ** 2, axis=0))
        assert info["stage_a"].shape == q_hat.shape
    assert err["lugre"][3] < 0.6 * err["coulomb"][3], err
    p = train_arm(record0, ArmTrainerConfig(stage_a_friction="lugre"))
    assert p.info["trainer"]["stage_a_friction"] == "lugre" and "stage_a" not in p.info
    with pytest.raises(ValueError, match="stage_a_friction"):
        ArmTrainerConfig(stage_a_friction="stribeck")


def test_trainer_refuses_bad_records_and_rejects_growth(record0):
    bad = replace(record0, command=record0.command.copy())
    bad.command[100, 2] = np.nan
    with pytest.raises(ArmDataError, match="command is not finite at 1 samples"):
        train_arm(bad, ArmTrainerConfig())
    big = replace(record0, command=record0.command.copy())
    big.command[5, 0] = 1e3
    with pytest.raises(ArmDataError, match="beyond 1.5 x its torque limit"):
        train_arm(big, ArmTrainerConfig())
    short = replace(record0, plan=record0.plan[:-1])
    with pytest.raises(ArmDataError, match="plan has shape"):
        train_arm(short, ArmTrainerConfig())
    grown = replace(record0, meta=dict(record0.meta, learner_state={"best_e_rms": 1e-5}))
    with pytest.raises(UpdateRejected, match="grew more than 2.0x"):
        train_arm(grown, ArmTrainerConfig())
    with pytest.raises(ValueError, match="learning_signal"):
        ArmTrainerConfig(learning_signal="load_encoder")


# -- short campaigns -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def short_runs():
    out = {}
    for s in (ARM_HYBRID, "TrqILC(L)"):
        out[s] = run_arm_campaign(ArmCampaignConfig(path=PATH, iterations=3, trainer=ArmTrainerConfig(
            setting=s, reject_growth_factor=math.inf)), verbose=False)
    return out


def test_initial_run_is_identical_for_every_setting(short_runs):
    a, b = (short_runs[s]["iterations"][0] for s in short_runs)
    assert a["tcp_rms"] == b["tcp_rms"] and a["imu_rms"] == b["imu_rms"]


def test_hybrid_learning_from_the_estimate_reduces_tcp_and_imu_error(short_runs):
    it = short_runs[ARM_HYBRID]["iterations"]
    # measured 0.767 -> 0.508 mm (x0.66) and 2.80 -> 2.46 m/s^2 (x0.88) in two updates
    assert it[-1]["tcp_rms"] < 0.8 * it[0]["tcp_rms"]
    assert it[-1]["imu_rms"] < 0.95 * it[0]["imu_rms"]
    assert all(m["train_time_s"] > 0 for m in it)


def test_in_memory_campaign_follows_the_bag_campaign_to_the_bit(short_runs, tmp_path):
    """The twin learning from its records in memory (reproduce_ch9) and from its bags (campaign
    --twin, which the graph equals): the same plans and figures in every iteration. Before
    as_recorded() the plans parted at k = 1 (one motor encoder count flipped by a 1e-11 N m plan
    difference) and the (9.12) schedule then picked other gains."""
    bags = run_arm_campaign(ArmCampaignConfig(path=PATH, iterations=3, trainer=ArmTrainerConfig(
        setting=ARM_HYBRID, reject_growth_factor=math.inf), bags_dir=tmp_path, write_bags=True), verbose=False)
    for a, b in zip(short_runs[ARM_HYBRID]["iterations"], bags["iterations"], strict=True):
        assert a["plan_digest"] == b["plan_digest"] and a["record_hash"] == b["record_hash"], a["k"]
        assert a["tcp_rms"] == b["tcp_rms"] and a["gamma_r"] == b["gamma_r"], a["k"]


# -- iteration bags ------------------------------------------------------------------------------------
def test_arm_bag_round_trip_gives_the_same_update(record0, tmp_path):
    """Record -> MCAP iteration bag -> record: the trainer computes the same plan from the bag
    alone (joint_states in load-side scale: motor angles to rounding)."""
    from rosbags.highlevel import AnyReader

    from flexjoint_ilc.arm.bagio import as_recorded, read_arm_iteration, write_arm_bag
    bag = write_arm_bag(record0, tmp_path / "iter_000")
    with AnyReader([bag]) as r:                                 # an independent reader sees the streams
        counts = {c.topic: c.msgcount for c in r.connections}
    assert counts["/joint_states"] == counts["/ee/imu"] == counts["/effort_command"] == record0.N_s
    back = read_arm_iteration(bag)
    assert back.truth == {}
    assert np.array_equal(back.desired, record0.desired) and np.array_equal(back.plan_effort, record0.plan_effort)
    assert np.array_equal(back.sensors.f_a, record0.sensors.f_a) and np.array_equal(back.command, record0.command)
    assert np.allclose(back.sensors.q_m, record0.sensors.q_m, rtol=1e-15, atol=1e-12)
    # the in-memory campaign learns from as_recorded(): bit-equal to the bag read back, so learning
    # from memory and from bags follow one path (the loop is chaotic at the encoder resolution)
    mem = as_recorded(record0)
    for f in ("q_m", "dq_m", "tau_m", "f_a", "omega_g"):
        assert np.array_equal(getattr(mem.sensors, f), getattr(back.sensors, f)), f
    assert not np.array_equal(mem.sensors.q_m, record0.sensors.q_m)     # else this test shows nothing
    a, b = train_arm(mem, ArmTrainerConfig()), train_arm(back, ArmTrainerConfig())
    assert a.digest() == b.digest()
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.effort, b.effort)
    with pytest.raises(BagError, match="a robot never does"):
        train_arm(back, ArmTrainerConfig(learning_signal="truth"))


def test_arm_bag_missing_imu_samples_is_refused(record0, tmp_path):
    from flexjoint_ilc.arm.bagio import read_arm_iteration, write_arm_bag
    short = replace(record0, sensors=replace(record0.sensors))
    f = short.sensors.f_a.copy()
    f[700] = np.nan                                            # a NaN sample is serialised; the reader refuses it
    short.sensors.f_a = f
    bag = write_arm_bag(short, tmp_path / "iter_bad")
    with pytest.raises(BagError, match="ee/imu: 1999 of 2000 samples .first missing j=700"):
        read_arm_iteration(bag)


# -- the graph campaign's refusals (no graph needed) -------------------------------------------------
def test_arm_record_with_a_lockstep_timeout_is_refused(record0):
    """The arm graph runner's check: joint_states.effort at j+1 must be the recorded command of j
    (or its saturated value); a safe 0 the plant applied after a late command is caught."""
    from flexjoint_ilc.campaign import applied_torque_problems
    assert applied_torque_problems(record0.sensors.tau_m, record0.command) == ""
    tau = record0.sensors.tau_m.copy()
    tau[501] = 0.0                                     # period 500: the plant stepped on with the safe torque
    msg = applied_torque_problems(tau, record0.command)
    assert "at 1 samples (first j=500" in msg and "not learned from" in msg


def test_truth_reader_refuses_a_bag_without_ground_truth(record0, tmp_path):
    """read_arm_truth (evaluation of a graph iteration) on a robot-like bag: no truth, a clear BagError."""
    from flexjoint_ilc.arm.bagio import read_arm_iteration, read_arm_truth, write_arm_bag
    bag = write_arm_bag(record0, tmp_path / "iter_000")
    with pytest.raises(BagError, match="ground_truth"):
        read_arm_truth(bag, read_arm_iteration(bag).meta)


def test_refused_iteration_reruns_the_same_plan_and_is_never_learned_from(tmp_path):
    """campaign.run_refusing (shared by the single-joint and the arm graph campaigns): a refused
    record is kept beside as iter_k.refusedN, the same plan runs again; refused every time -> a
    RuntimeError that names the last reason."""
    from flexjoint_ilc.campaign import IterationRefused, run_refusing

    class Runner:
        def __init__(self, refuse):
            self.refuse, self.plans = refuse, []

        def run_iteration(self, k, desired, plan, meta):
            self.plans.append(plan)
            bag = tmp_path / f"iter_{k:03d}"
            bag.mkdir()
            return bag

        def read(self, bag, streams):
            if len(self.plans) <= self.refuse:
                raise IterationRefused(f"{bag}: joint_states: 1999 of 2000 samples")
            return "record"

    refused: list = []
    run = Runner(refuse=1)
    assert run_refusing(run, 0, None, "plan0", {}, (), 2, refused) == "record"
    assert run.plans == ["plan0", "plan0"] and len(refused) == 1
    assert refused[0]["attempt"] == 1 and (tmp_path / "iter_000.refused1").is_dir()
    with pytest.raises(RuntimeError, match="iteration 1 refused 3 times, last: .*1999 of 2000"):
        run_refusing(Runner(refuse=9), 1, None, "plan0", {}, (), 2, [])


# -- rounding probes (flexjoint_ilc.arm.rounding) ------------------------------------------------------
def test_rounding_probe_scales_plan_0_by_n_ulps_and_0_is_the_plain_campaign():
    from flexjoint_ilc.trainer import Plan
    _, plan0, _, _, _, _ = task(PATH)
    runs = {n: run_arm_campaign(ArmCampaignConfig(path=PATH, iterations=1, plan_perturbation_ulps=n,
                                                  trainer=ArmTrainerConfig(reject_growth_factor=math.inf)),
                                verbose=False)["iterations"][0] for n in (0, 3)}
    plain = run_arm_campaign(ArmCampaignConfig(path=PATH, iterations=1, trainer=ArmTrainerConfig(
        reject_growth_factor=math.inf)), verbose=False)["iterations"][0]
    assert runs[0]["plan_digest"] == plain["plan_digest"] == plan0.digest()
    assert runs[0]["q_m_digest"] == plain["q_m_digest"]
    f = 1 + 3 * np.finfo(float).eps
    assert runs[3]["plan_digest"] == Plan(plan0.positions * f, plan0.effort * f, [], Ts).digest() != plan0.digest()
    assert np.isclose(runs[3]["tcp_rms"], runs[0]["tcp_rms"], rtol=1e-3)        # last bits, same run


def test_rounding_first_difference_names_the_joint_gain_and_branch():
    from flexjoint_ilc.arm.rounding import branch_u, first_difference
    base = [{"k": 0, "q_m_digest": "a", "gamma_u": [1.0, 1.0], "gamma_r": [0.2, 0.2], "ep_settled": [False, False]},
            {"k": 1, "q_m_digest": "b", "gamma_u": [0.2, 0.5], "gamma_r": [0.84, 0.6], "ep_settled": [True, False]}]
    same = [dict(m) for m in base]
    assert first_difference(base, same) == {"record_k": None, "gain_k": None}
    other = [dict(base[0], q_m_digest="a2"), dict(base[1], gamma_u=[0.2, 1.0], gamma_r=[0.84, 0.2])]
    fd = first_difference(base, other)
    assert fd["record_k"] == 0 and fd["gain_k"] == 1 and fd["joint"] == 2 and fd["gain"] == "gamma_u"
    assert (fd["branch_ref"], fd["branch_probe"], fd["joints_differing"]) == ("ratio", "cap", [2])
    assert branch_u(0.2, True) == "latch" and branch_u(0.2, False) == "floor" and branch_u(0.7, False) == "ratio"
