"""The committed ch. 9 reproduction (docs/results/ch9_arm.json, `make reproduce-ch9`) against the
spec 06 §12.2 RB-A / RB-B orderings: the orderings are re-derived here from the stored
per-iteration numbers (not from the stored flags), and each one the run supports is asserted.
Orderings that the run does not support are asserted to fail as stored, so a change of outcome
is seen either way (docs/ilc_arm.md reports the numbers)."""
import numpy as np
import pytest

from flexjoint_ilc.arm.experiments import ARM_HYBRID, M_LITERAL, RB_A, RB_B, orderings
from flexjoint_sim.results import load_result


def _load(name, target):
    try:
        return load_result(name)
    except FileNotFoundError:
        pytest.skip(f"docs/results/{name}.json not written yet (make {target})")


@pytest.fixture(scope="module")
def res():
    return _load("ch9_arm", "reproduce-ch9")


# the generic checks hold on both plants: the seed's load friction (ch9_arm) and the passive option
_TARGET = {"ch9_arm": "reproduce-ch9", "ch9_arm_load_friction": "reproduce-ch9-load-friction",
           "ch9_arm_lugre": "reproduce-ch9-lugre", "ch9_arm_load_friction_lugre": "reproduce-ch9-lugre"}


@pytest.fixture(scope="module", params=sorted(_TARGET))
def any_res(request):
    return _load(request.param, _TARGET[request.param])


def _series(runs, key):
    return {n: np.array([[m[key] for m in runs[n][s]["iterations"]] for s in sorted(runs[n], key=int)])
            for n in runs}


def test_stored_orderings_are_what_the_stored_numbers_give(any_res):
    d = any_res["data"]
    runs = d["runs"]
    assert set(RB_A) | {RB_B, M_LITERAL} <= set(runs)
    assert len(d["seeds"]) >= 3 and all(len(runs[n]) == len(d["seeds"]) for n in runs)
    tcp, imu = _series(runs, "tcp_rms"), _series(runs, "imu_rms")
    again = orderings({n: tcp[n] for n in RB_A + (RB_B,)}, {n: imu[n] for n in RB_A + (RB_B,)})
    for k, o in again.items():
        assert o["holds"] == d["orderings"][k]["holds"], k


def test_initial_run_identical_for_every_setting(any_res):
    runs = any_res["data"]["runs"]
    for s in any_res["data"]["seeds"]:
        k0 = {n: runs[n][str(s)]["iterations"][0]["tcp_rms"] for n in runs}
        assert len(set(k0.values())) == 1, k0


def test_learning_signal_is_labelled(any_res):
    runs = any_res["data"]["runs"]
    for n in runs:
        sig = {r["learning_signal"] for r in runs[n].values()}
        assert sig == ({"truth"} if n == RB_B else {"estimate"}), n


def test_what_stands_of_rb_a_and_rb_b(res):
    """The orderings the run supports (docs/ilc_arm.md lists those it does not, with numbers)."""
    o = res["data"]["orderings"]
    for k in ("initial_identical", "refilc_late_rise", "motor_side_no_substantial_gain", "rbb_no_worse"):
        assert o[k]["holds"], k
    tcp = _series(res["data"]["runs"], "tcp_rms")
    # both reference-stage settings first improve on the initial run on every seed, then rise
    for s in ("RefILC(L)", ARM_HYBRID):
        assert np.all(tcp[s].min(axis=1) < tcp[s][:, 0]), s
        assert np.all(tcp[s][:, -1] > tcp[s].min(axis=1)), s
    # the literal motor-side target q_md unlearns the gravity deflection: worse than the qbar_md0 target
    assert np.all(tcp[M_LITERAL][:, -1] > tcp["RefILC(M)+TrqILC(M)"][:, -1])


def test_passive_friction_plant_rb_b_converges_and_rb_a_does_not():
    """docs/ilc_arm.md, "Why the load-side reference stage grows": with the passive load friction the
    hybrid learning from the true load states ends well below the initial run and lowest of the
    rows; learning from the ch. 5 estimate it ends above its initial run on every seed."""
    d = _load("ch9_arm_load_friction", "reproduce-ch9-load-friction")["data"]
    assert d["plant_overrides"] == {"drive": {"load_friction_velocity": "load"}}
    tcp = _series(d["runs"], "tcp_rms")
    assert np.all(tcp[RB_B][:, -1] < 0.8 * tcp[RB_B][:, 0])
    assert all(np.median(tcp[RB_B][:, -1]) < np.median(tcp[n][:, -1]) for n in tcp if n != RB_B)
    assert np.all(tcp[ARM_HYBRID][:, -1] > tcp[ARM_HYBRID][:, 0])


def test_lugre_stage_a_what_docs_say():
    """docs/ilc_arm.md, "The estimate's error is stage A's friction": with the LuGre reading of
    (5.3) the RB-A settings that learn the reference stage from the estimate end lower on the
    passive plant on every seed (the estimator's cost against RB-B at least halves; RefILC(L) now
    ends below its initial run), and on the seed's default plant, where learning on the true
    states diverges too, it does not help: the hybrid ends higher than with the Coulomb term."""
    runs = {(pl, fr): _load(n, _TARGET[n])["data"] for (pl, fr), n in {
        ("default", "coulomb"): "ch9_arm", ("passive", "coulomb"): "ch9_arm_load_friction",
        ("default", "lugre"): "ch9_arm_lugre", ("passive", "lugre"): "ch9_arm_load_friction_lugre"}.items()}
    for (pl, fr), d in runs.items():
        assert d.get("stage_a_friction", "coulomb") == fr
        assert ("plant_overrides" in d) == (pl == "passive")
    tcp = {k: _series(d["runs"], "tcp_rms") for k, d in runs.items()}
    for n in ("RefILC(L)", ARM_HYBRID):
        assert np.all(tcp["passive", "lugre"][n][:, -1] < tcp["passive", "coulomb"][n][:, -1]), n
    cost = {k: runs[k]["orderings"]["rbb_no_worse"]["estimator_cost_mm"] for k in runs}
    assert cost["passive", "lugre"] < 0.5 * cost["passive", "coulomb"], cost
    r = tcp["passive", "lugre"]["RefILC(L)"]
    assert np.all(r[:, -1] < r[:, 0])
    for n in (RB_B, "RefILC(M)+TrqILC(M)", M_LITERAL):     # they never read stage A: the same numbers
        for pl in ("default", "passive"):
            assert np.array_equal(tcp[pl, "lugre"][n], tcp[pl, "coulomb"][n]), (pl, n)
    hy = {fr: np.median(tcp["default", fr][ARM_HYBRID][:, -1]) for fr in ("coulomb", "lugre")}
    assert hy["lugre"] > hy["coulomb"], hy


@pytest.mark.parametrize("friction,name", [("coulomb", "ch9_arm_load_friction"),
                                           ("lugre", "ch9_arm_load_friction_lugre")])
def test_iteration_map_estimate_table_is_the_committed_rb_a_campaign(friction, name):
    """The map's estimate table (ch9_iteration_map) reruns RB-A's hybrid on the passive plant at seed
    0; written by another command at another commit, it must follow the committed ch. 9 run to the
    bit. The arm loop is chaotic at the last bit, so once either file is regenerated after a change
    of the estimate's arithmetic (a reordered sum in stage A was one) the two part and this fails.
    The live guard, without regenerating anything, is test_arm_iteration_map's
    test_estimate_table_follows_the_rb_a_campaign_to_the_bit."""
    m = _load("ch9_iteration_map", "reproduce-ch9-map")["data"]["estimate_errors"]
    e = m[f"load friction at load velocity | {friction}"]
    runs = _load(name, _TARGET[name])["data"]["runs"][ARM_HYBRID]["0"]["iterations"]
    assert e["tcp_rms"] == [it["tcp_rms"] for it in runs]


# -- rounding probes (docs/results/ch9_rounding.json, `make reproduce-ch9-rounding`) ----------------------
@pytest.fixture(scope="module", params=["ch9_rounding", "ch9_rounding_load_friction"])
def rounding(request):
    return _load(request.param, "reproduce-ch9-rounding" if request.param == "ch9_rounding"
                 else "reproduce-ch9-load-friction")


def test_passive_plant_rounding_what_docs_say():
    """docs/ilc_arm.md: on the passive plant the reference-stage settings learning from the estimate
    still spread materially; torque-only and motor-side do not."""
    d = _load("ch9_rounding_load_friction", "reproduce-ch9-load-friction")["data"]
    assert d["plant_overrides"] == {"drive": {"load_friction_velocity": "load"}}
    m = {s: v["material"] for s, v in d["summary"].items()}
    assert m == {"RefILC(L)": True, ARM_HYBRID: True, "TrqILC(L)": False, "RefILC(M)+TrqILC(M)": False}


def test_rounding_summary_is_what_the_stored_runs_give(rounding):
    """Spread, first differences and the per-probe ordering re-derived from the stored iterations."""
    from flexjoint_ilc.arm.rounding import PROBES, orderings_per_probe, summarise
    d = rounding["data"]
    runs = {s: {int(n): its for n, its in p.items()} for s, p in d["runs"].items()}
    assert all(sorted(p) == sorted(PROBES) and all(len(v) == d["iterations"] for v in p.values())
               for p in runs.values())
    again = summarise(runs)
    for s, a in again.items():
        st = d["summary"][s]
        assert a["median"] == st["median"] and a["spread"] == st["spread"] and a["material"] == st["material"], s
        assert {str(n): v for n, v in a["first_difference"].items()} == st["first_difference"], s
    assert orderings_per_probe(again)["flips"] == d["orderings"]["flips"]


def test_rounding_probes_start_from_the_same_initial_run(rounding):
    """A last-bit change of plan 0 leaves the initial TCP RMS equal to the fourth digit (the loop is
    chaotic at the encoder resolution, not the tracking): what spreads later is learning."""
    for s, p in rounding["data"]["runs"].items():
        k0 = np.array([its[0]["tcp_rms"] for its in p.values()])
        assert np.all(np.abs(k0 / k0[0] - 1) < 1e-3), (s, k0)
