"""The measured iteration map of the arm ILC (flexjoint_ilc.arm.iteration_map, docs/ilc_arm.md
"Why the load-side reference stage grows")."""
import numpy as np
import pytest

from flexjoint_ilc.arm import iteration_map as M
from flexjoint_ilc.laws import QFilterConfig


def _synthetic(G, cut=(10.0, 12.0), Ts=1e-3):
    """A map whose reference correction is R = Q(-G) (G: (n, n, f) closed-loop plan -> q_l) and no torque path."""
    n, _, nf = G.shape
    f = np.linspace(0.5, 30.0, nf)
    Q = np.array([QFilterConfig(c).magnitude(2 * np.pi * f, Ts) for c in cut])
    R = np.zeros((n, 2 * n, nf), complex)
    R[:, :n, :] = -Q[:, None, :] * G
    return {"f": f, "R": R, "U": np.zeros_like(R), "Q": Q, "n": n, "cutoffs_hz": list(cut),
            "nonlinearity": np.zeros((2, 2 * n)), "du_max_over_limit": np.zeros(2 * n)}


def test_decoupled_map_gives_the_single_joint_rate():
    """Diagonal G: the spectral radius of RefILC(L)'s map is max_i |Q_i (1 - G_ii)| (the beta_r of (8.13))."""
    nf = 60
    f = np.linspace(0.5, 30.0, nf)
    g = np.stack([1.0 / (1.0 + 1j * f / 8.0), 1.0 / (1.0 + 1j * f / 20.0)])      # two first-order lags
    G = np.zeros((2, 2, nf), complex)
    G[0, 0], G[1, 1] = g
    m = _synthetic(G)
    r = M.spectral(M.iteration_matrix(m, 1.0, 0.0))
    expect = np.maximum(np.max(np.abs(m["Q"] * (1.0 - g)), axis=0), np.max(m["Q"], axis=0))
    np.testing.assert_allclose(r, expect, rtol=1e-10)
    # the learning block alone (the held torque stage only passes its Q): the single-joint beta_r
    ra = M.spectral(M.active(M.iteration_matrix(m, 1.0, 0.0), 1.0, 0.0))
    np.testing.assert_allclose(ra, np.max(np.abs(m["Q"] * (1.0 - g)), axis=0), rtol=1e-10)
    assert M.analyse(m)["settings"]["RefILC(L)"]["max_radius"] == pytest.approx(ra.max(), rel=1e-12)


def test_coupling_alone_can_make_the_map_diverge():
    """Exact diagonals (G_ii = 1: beta_r = 0 on every joint alone) and a strong cross term: the
    decoupled check sees 0, the map's radius is the coupling's (|Q| sqrt(c12 c21))."""
    nf = 40
    G = np.zeros((2, 2, nf), complex)
    G[0, 0] = G[1, 1] = 1.0
    G[0, 1], G[1, 0] = 3.0, 2.0
    m = _synthetic(G)
    a = M.analyse(m)
    assert all(j["ref_decoupled_max"] < 1e-12 for j in a["joints"])
    Qmin = m["Q"].min(axis=0)
    r = M.spectral(M.iteration_matrix(m, 1.0, 0.0))
    assert np.all(r >= Qmin * np.sqrt(6.0) * 0.99)
    assert a["settings"]["RefILC(L)"]["max_radius"] > 1.0
    assert a["settings"]["RefILC(L)"]["band_above_1_hz"]


def test_excitation_is_band_limited_and_at_rest_at_both_ends():
    from scipy import signal
    x = M.excitation(5000, 1e-3, 40.0, 1e-4, np.random.default_rng(0))
    assert np.sqrt(np.mean(x ** 2)) == pytest.approx(1e-4, rel=1e-9)
    assert abs(x[0]) < 1e-9 and abs(x[-1]) < 1e-9
    f, p = signal.welch(x, fs=1000.0, nperseg=1024)
    assert p[f > 80.0].sum() < 1e-4 * p.sum()


def test_friction_is_what_makes_the_learning_map_nonlinear():
    """Real twin runs (2 s square), J2's plan position perturbed by +x and -x: without friction the
    response is odd in x (linear: the map describes the learning); with the arm's LuGre friction the
    even part is a large share of it (docs/ilc_arm.md, "Why the load-side reference stage grows")."""
    from flexjoint_ilc.arm.twin import ArmTwinSetup
    cfg = M.MapConfig(path="ch5_square_2s", nperseg=512)
    ms = {p: M.measure(cfg, columns=[1], verbose=False, twin_setup=ArmTwinSetup(config_overrides=o))
          for p, o in M.PLANTS.items()}
    assert ms["no friction"]["nonlinearity"][0, 1] < 0.05
    assert ms["default"]["nonlinearity"][0, 1] > 0.2
    m = ms["no friction"]
    f = m["f"]
    low = (f > 0.5) & (f < 3.0)
    # a slow plan offset reaches the load (G_22 -> 1), so the reference stage removes it: |Q + R_22| << 1
    assert np.all(np.abs(m["Q"][1] + m["R"][1, 1])[low] < 0.3)


def test_campaign_plant_overrides_reach_the_twin_and_the_graph_refuses_them():
    import math

    from flexjoint_ilc.arm.campaign import ArmCampaignConfig, run_arm_campaign
    from flexjoint_ilc.arm.experiments import FRICTION_PLANTS
    from flexjoint_ilc.arm.trainer import ArmTrainerConfig
    tr = ArmTrainerConfig(setting="RefILC(L)", learning_signal="truth", reject_growth_factor=math.inf)
    cfgs = {p: ArmCampaignConfig(name=f"t_{p}", path="ch5_square_2s", iterations=1, trainer=tr, plant_overrides=o)
            for p, o in FRICTION_PLANTS.items()}
    from dataclasses import replace
    with pytest.raises(ValueError, match="plant_overrides"):     # before any node starts
        run_arm_campaign(replace(cfgs["load"], trainer=ArmTrainerConfig(setting="RefILC(L)")), verbose=False,
                         runner="graph")
    tcp = {p: run_arm_campaign(c, verbose=False)["iterations"][0]["tcp_rms"] for p, c in cfgs.items()}
    assert tcp["motor"] != tcp["load"]
    assert all(math.isfinite(v) and 0 < v < 0.01 for v in tcp.values())


@pytest.mark.parametrize("friction", ["coulomb", "lugre"])
def test_estimate_table_follows_the_rb_a_campaign_to_the_bit(friction):
    """estimate_errors keeps its own loop (it needs the estimate), so it must learn from what the
    campaign learns from (the record as its bag carries it back): same TCP RMS in every iteration,
    to the bit, on the passive plant its table is measured on. Learning from the in-memory record
    instead parts after the first update (the chaotic loop, docs/ilc.md "Rounding")."""
    import math

    from flexjoint_ilc.arm.campaign import ArmCampaignConfig, run_arm_campaign
    from flexjoint_ilc.arm.trainer import ARM_HYBRID, ArmTrainerConfig
    over = M.PLANTS["load friction at load velocity"]
    est = M.estimate_errors("ch5_square_2s", 3, 0, over, friction)
    cfg = ArmCampaignConfig(name="t_est", path="ch5_square_2s", iterations=3, plant_overrides=over,
                            trainer=ArmTrainerConfig(setting=ARM_HYBRID, reject_growth_factor=math.inf,
                                                     stage_a_friction=friction))
    ref = [m["tcp_rms"] for m in run_arm_campaign(cfg, verbose=False)["iterations"]]
    assert est["tcp_rms"] == ref
    assert len(est["e_estimate"]) == 3 and all(len(e) == 6 for e in est["e_estimate"])
    assert all(0 < v < 0.05 for e in est["e_estimate"] for v in e), est["e_estimate"]


def test_what_docs_read_from_the_committed_iteration_map():
    """docs/ilc_arm.md, "Why the load-side reference stage grows", from docs/results/ch9_iteration_map.json."""
    from flexjoint_sim.results import load_result
    try:
        d = load_result("ch9_iteration_map")["data"]
    except FileNotFoundError:
        pytest.skip("docs/results/ch9_iteration_map.json not written yet (make reproduce-ch9-map)")
    c = d["campaigns"]
    for s in ("RefILC(L)", "RefILC(L)+TrqILC(L)"):
        assert c[f"default | {s}"]["tcp_rms"][-1] > 1.5 * c[f"default | {s}"]["tcp_rms"][0], s
        for plant in ("load friction at load velocity", "no friction"):
            t = c[f"{plant} | {s}"]["tcp_rms"]
            assert t[-1] < 0.5 * t[0], (plant, s)
    for plant in M.PLANTS:
        t = c[f"{plant} | TrqILC(L)"]["tcp_rms"]
        assert t[-1] > t[0], plant                                  # rises on every plant
    for plant in ("load friction at load velocity", "no friction"):  # the hybrid does not beat RefILC(L)
        assert c[f"{plant} | RefILC(L)+TrqILC(L)"]["tcp_rms"][-1] >= c[f"{plant} | RefILC(L)"]["tcp_rms"][-1]
    lin = {p: max(v["own_nonlinearity"]) for p, v in d["maps"].items()}
    assert lin["no friction"] < 0.2 and lin["default"] > 1.0 and lin["load friction at load velocity"] > 1.0
    assert d["maps"]["no friction"]["settings"]["RefILC(L)"]["max_radius"] < 1.0
    assert d["maps"]["default"]["settings"]["RefILC(L)"]["max_radius"] < 1.0      # diverges all the same
    e = d["estimate_errors"]["load friction at load velocity | coulomb"]
    assert e["e_estimate"][0][0] > e["e_true"][0][0]               # J1: the estimate's error > the error to learn
    assert e["e_estimate"][0][3] > 0.9 * e["e_true"][0][3]         # J4: as large
    assert e["e_estimate"][-1][0] > 2 * e["e_estimate"][0][0]      # J1's grows as the plan changes
    g = d["estimate_errors"]["load friction at load velocity | lugre"]
    for x in (e, g):                                                # below 2 Hz the estimate is stage A's
        for k in range(len(x["tcp_rms"])):
            for j in (0, 3):
                assert abs(x["e_estimate_low"][k][j] / x["e_stage_a_low"][k][j] - 1) < 0.05, (k, j)
    assert g["tcp_rms"][0] == e["tcp_rms"][0]                       # the same initial run
    assert g["e_estimate"][0][3] < 0.3 * e["e_estimate"][0][3]      # J4: about three quarters removed
    assert g["e_estimate"][0][0] < 0.6 * e["e_estimate"][0][0]      # J1: about half
    for j in (2, 4):                                                # J3, J5: hardly moved
        assert abs(g["e_estimate_low"][0][j] / e["e_estimate_low"][0][j] - 1) < 0.1, j
    assert g["tcp_rms"][-1] < 0.6 * e["tcp_rms"][-1]                # and RB-A's hybrid learns better from it
