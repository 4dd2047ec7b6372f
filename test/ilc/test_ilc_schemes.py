"""Seed ch. 8 ILC schemes on the in-process twin (the graph reproduces the twin exactly, see
test/graph/test_graph_campaign.py): convergence numbers of Figure 8.5 and the §12.2 orderings."""
import math

import numpy as np
import pytest

from flexjoint_control.baseline import PIDGains
from flexjoint_control.nominal import nominal_for_robot
from flexjoint_ilc.campaign import CampaignConfig, run_campaign
from flexjoint_ilc.convergence import compute
from flexjoint_ilc.laws import QFilterConfig, ch8_gains, ch9_gains, plant_tf, simulate_tf, torque_stage_settled
from flexjoint_ilc.trainer import HYBRID, TrainerConfig

UNIFORM = ("Jm", "Jl", "kj", "dj", "dm")


@pytest.mark.parametrize("factor, beta", [(1.15, 0.12), (0.85, 0.12), (1.5, 0.40), (0.5, 0.40)])
def test_beta_uniform_scaling_matches_spec_cross_check(factor, beta):
    b = compute(",".join(f"{k}={factor}" for k in UNIFORM))
    for v in b["peaks"].values():
        assert v == pytest.approx(beta, abs=0.01)


def test_beta_sj_b2_case():
    """Spec 06 §6 table: J_l x1.15, k_j x0.85 -> beta_r(L) ~1.15 at ~65 rad/s, beta_u(L) ~0.07,
    motor side ~1.84 at ~58 rad/s, and beta_r == beta_u for the motor-side model."""
    b = compute("Jl=1.15,kj=0.85")
    p, w = b["peaks"], b["peak_w"]
    assert p["beta_r_L"] == pytest.approx(1.15, abs=0.02) and w["beta_r_L"] == pytest.approx(65, rel=0.05)
    assert p["beta_u_L"] == pytest.approx(0.07, abs=0.01)
    assert p["beta_r_M"] == pytest.approx(1.84, abs=0.02) and w["beta_r_M"] == pytest.approx(58, rel=0.05)
    assert np.allclose(b["beta_r_M"], b["beta_u_M"], rtol=1e-9)
    assert max(compute("")["peaks"].values()) < 1e-9        # accurate model: beta* ~ 0


def test_gain_schedules():
    assert ch8_gains(1.0, None) == (1.0, 0.5)
    assert ch8_gains(0.1, 1.0) == pytest.approx((0.4, 0.8))
    assert ch9_gains(1.0, None, None, 1.0, None) == (1.0, pytest.approx(0.2))    # (9.12) at k = 0
    g_u, g_r = ch9_gains(1.0, 1.0, 1.0, 0.1, 1.0)                                # stagnating, small error
    assert g_u == 0.2 and g_r == pytest.approx((1 - 0.16) * 0.2)


def test_torque_stage_latch():
    """(9.12a) with the stagnation latch: ||e_p|| falling keeps the seed's rho; the first rise of more
    than 25 % over the best so far latches rho = 1 (gamma_u at its floor) for good."""
    assert not torque_stage_settled(0.5, None, False)                  # first update: nothing to compare
    assert not torque_stage_settled(0.5, 0.9, False)                   # still falling
    assert not torque_stage_settled(1.2 * 0.4, 0.4, False)             # within the margin
    assert torque_stage_settled(1.3 * 0.4, 0.4, False)                 # rose above it: latched
    assert torque_stage_settled(0.01, 0.4, True)                       # and stays latched
    g_u, g_r = ch9_gains(2.0, 1.0, 1.0, 0.5, 1.0, settled=True)        # rho read as 1
    assert g_u == 0.2 and g_r == pytest.approx((1 - 0.16) * 1.0)
    assert ch9_gains(2.0, 1.0, 1.0, 0.5, 1.0)[0] == 1.0                # the seed's reading: |rho - 1| = 1


@pytest.fixture(scope="module")
def rounding_probes():
    """The demo's setting (hybrid, accurate, disturbances) from the unperturbed plan and from the
    plan x (1 + n eps), with the latch and with the seed-literal (9.12a)."""
    out = {}
    for latch in (True, False):
        for n in (0, 1, -1):
            cfg = CampaignConfig(name="probe", iterations=10, disturbances=True, plan_perturbation_ulps=n,
                                 trainer=TrainerConfig(setting=HYBRID, ep_settled_latch=latch,
                                                       gain_law="ch9_eq912", reject_growth_factor=math.inf))
            out[(latch, n)] = run_campaign(cfg, "twin", verbose=False, write=False)["iterations"]
    return out


def test_rounding_moves_neither_the_schedule_nor_the_outcome(rounding_probes):
    """Issue 10: a last-bit change of the plan (another CPU's rounding) reorders encoder-count flips
    and makes ||e_p|| noise; with the latch the gain schedule is the same in every probe and the
    final RMS agrees to the loop's own sensitivity. Measured (docs/results/ch8_ilc.json, `rounding`):
    latched gamma_u identical in every probe, final RMS spread < 2 %; bound 5 %. The seed-literal
    reading gives a different gamma_u sequence between these probes (the flip this fixes)."""
    seq = {k: [round(m["gamma_u"], 9) for m in v] for k, v in rounding_probes.items()}
    fin = {k: v[-1]["rms_truth"] for k, v in rounding_probes.items()}
    assert seq[(True, 0)] == seq[(True, 1)] == seq[(True, -1)], seq
    lat = [fin[(True, n)] for n in (0, 1, -1)]
    assert max(lat) / min(lat) - 1.0 < 0.05, lat
    assert not (seq[(False, 0)] == seq[(False, 1)] == seq[(False, -1)]), seq    # the sensitivity is real
    assert max(lat) < min(fin[(False, n)] for n in (0, 1, -1))                  # and the latch learns faster


def test_nominal_models_consistent():
    nom = nominal_for_robot().nominal
    t = np.arange(0, 0.5, 1e-3)
    u = np.where(t > 0.01, 0.05, 0.0)
    q_l = simulate_tf(*plant_tf(nom, 0, "Plu"), u, 1e-3)
    a_l = simulate_tf(*plant_tf(nom, 0, "Plu_s2"), u, 1e-3)
    d2 = np.gradient(np.gradient(q_l, 1e-3), 1e-3)
    assert np.max(np.abs(d2[20:-5] - a_l[20:-5])) < 0.02 * np.max(np.abs(a_l))


def test_bad_configuration_refused_unless_forced(tmp_path):
    cfg = CampaignConfig(name="bad", iterations=1, bags_dir=str(tmp_path), nominal_scale="Jl=1.15,kj=0.85",
                         trainer=TrainerConfig(setting="RefILC(L)"))
    with pytest.raises(ValueError, match=r"convergence check failed .*beta_r_L = 1\.15"):
        run_campaign(cfg, "twin", verbose=False, write=False)


@pytest.fixture(scope="module")
def sj_b2():
    res = {}
    for setting in ("RefILC(L)", "RefILC(L)+TrqILC(M)", HYBRID):
        cfg = CampaignConfig(name="b2", iterations=10, nominal_scale="Jl=1.15,kj=0.85", disturbances=True,
                             force=True, trainer=TrainerConfig(setting=setting, reject_growth_factor=math.inf))
        res[setting] = [m["rms_truth"] for m in run_campaign(cfg, "twin", verbose=False, write=False)["iterations"]]
    return res


def test_sj_b2_orderings(sj_b2):
    """15 % model error (spec 06 §12.2 SJ-B2), as it stands (docs/results/ch8_ilc.json: every ordering
    below holds in all five rounding probes). (iii) hybrid lowest at the end (3.6e-5 against 7.3e-5
    and 1.5e-4 rad) with no increase above 10 %; (ii) RefILC(L) non-monotonic. (iv) does NOT
    reproduce: the motor-side pairing ends neither worst nor worse than its initial run (7.3e-5
    against RefILC(L)'s 1.5e-4 and its own initial 4.4e-4 rad), because with the (9.12a) latch its
    torque stage is at the floor from its first e_p rise (k = 2) and the throttled reference stage
    does the learning; with the seed-literal schedule (iv) depended on the CPU's rounding."""
    h, r, m = sj_b2[HYBRID], sj_b2["RefILC(L)"], sj_b2["RefILC(L)+TrqILC(M)"]
    assert h[-1] < r[-1] and h[-1] < m[-1], (h[-1], r[-1], m[-1])
    assert sum(b > 1.10 * a for a, b in zip(h, h[1:])) == 0, h
    assert any(b > a for a, b in zip(r, r[1:])), r
    # (iv) as it now stands, with the margins the probes leave (min-max 7.24e-5..7.28e-5, RefILC(L) 1.49e-4)
    assert m[-1] < 0.75 * r[-1], (m[-1], r[-1])
    assert m[-1] < 0.25 * m[0], (m[-1], m[0])


def test_update_rejected_and_bounds(tmp_path):
    from flexjoint_ilc.trainer import UpdateRejected, train
    from flexjoint_ilc.twin import Twin, TwinSetup
    from flexjoint_sim.params import load_single_joint_config
    from flexjoint_ilc.campaign import desired_trajectory
    sim = load_single_joint_config()
    twin = Twin(TwinSetup(sim, {}, PIDGains()))
    d = desired_trajectory(sim.Ts, 1500)
    rec = twin.run_iteration(3, 3, d, d + 2e-3, None, 0, {"learner_state": {"best_e_rms": 1e-6}})
    with pytest.raises(UpdateRejected, match="grew"):
        train(rec, TrainerConfig(setting=HYBRID))
    p = train(rec, TrainerConfig(setting=HYBRID, reject_growth_factor=math.inf, rho_limit=1e-4, tau_nl_limit=1e-3))
    assert np.max(np.abs(p.positions - d)) <= 1e-4 + 1e-15 and np.max(np.abs(p.effort)) <= 1e-3 + 1e-15
    assert p.info["clipped_samples"]["rho"] > 0


@pytest.fixture(scope="module")
def by_signal():
    """Hybrid, accurate model, 8 iterations, learning from each of the three signals."""
    out = {}
    for sig in ("load_encoder", "smoother", "estimate"):
        cfg = CampaignConfig(name=sig, iterations=8, trainer=TrainerConfig(learning_signal=sig))
        out[sig] = [m["rms_truth"] for m in run_campaign(cfg, "twin", verbose=False, write=False)["iterations"]]
    return out


def test_smoother_learning_signal_learns_without_a_load_encoder(by_signal):
    """The offline KKF + RTS smoother over the motor encoder and load IMUs (no load encoder) is a
    usable learning signal; the causal KKF estimate (its lag and bias learned in) is not."""
    s, e, enc = by_signal["smoother"], by_signal["estimate"], by_signal["load_encoder"]
    print({k: [f"{x:.3e}" for x in v] for k, v in by_signal.items()})
    assert s[-1] < 0.6 * s[0]
    assert e[-1] > s[-1] and enc[-1] < s[-1]


def test_smoother_signal_needs_the_imus():
    from flexjoint_ilc.bagio import BagError
    from flexjoint_ilc.campaign import desired_trajectory
    from flexjoint_ilc.trainer import train
    from flexjoint_ilc.twin import Twin, TwinSetup
    from flexjoint_sim import interfaces as ifc
    from flexjoint_sim.params import load_single_joint_config
    sim = load_single_joint_config()
    d = desired_trajectory(sim.Ts, 800)
    rec = Twin(TwinSetup(sim, {}, PIDGains())).run_iteration(0, 0, d, d, None, 0, {})
    from flexjoint_ilc.trainer import smoothed_load_angle
    clean = smoothed_load_angle(rec)[:, 0]
    imu1 = rec.streams[ifc.LOAD_IMU_1]
    imu1["gyro_z"][300:310] = 1e3                        # garbage, but flagged "no gyro"
    imu1["gyro_valid"][300:310] = 0.0
    flagged = smoothed_load_angle(rec)[:, 0]
    assert np.max(np.abs(flagged - clean)) < 2e-5        # coasted over, not integrated
    imu1["gyro_valid"][300:310] = 1.0
    assert np.max(np.abs(smoothed_load_angle(rec)[:, 0] - clean)) > 1e-3   # (unflagged it would be used)
    del rec.streams[ifc.LOAD_IMU_2]
    with pytest.raises(BagError, match="load/imu_2"):
        train(rec, TrainerConfig(learning_signal="smoother"))
    with pytest.raises(ValueError, match="smoother_R11"):
        TrainerConfig(learning_signal="smoother", smoother_R11=0.0)
