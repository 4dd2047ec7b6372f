"""What docs/ident.md reads from the committed FANUC identification (docs/results/ident_arm.json,
`reproduce_ident --arm`): re-derived from the stored per-seed rows, not from the rendered table."""
import pytest

from flexjoint_sim.results import load_result


@pytest.fixture(scope="module")
def arm():
    try:
        return load_result("ident_arm")["data"]
    except FileNotFoundError:
        pytest.skip("docs/results/ident_arm.json not written yet (make reproduce-ident)")


def _within(rows, bound):
    """joint -> True when every seed identified both frequencies within `bound` (refused: absent)."""
    out = {}
    for r in rows:
        ok = "err_f_ar" in r and abs(r["err_f_ar"]) <= bound and abs(r["err_f_r"]) <= bound
        out[r["joint"]] = out.get(r["joint"], True) and ok
    return out


def test_f26_and_searched_postures_what_docs_say(arm):
    assert arm["posture_rules"] == ["f26", "search"] and not arm["quick"]
    b = arm["bound"]
    f26, srch = _within(arm["arm"], b), _within(arm["arm_search"], b)
    assert {j for j, ok in f26.items() if ok} == {"joint2", "joint4"}
    assert {j for j, ok in srch.items() if ok} == {"joint2", "joint3", "joint4", "joint5", "joint6"}
    refused = {r["joint"] for r in arm["arm_search"] if "err_f_ar" not in r}
    assert refused == {"joint1"}
    refused_f26 = {r["joint"] for r in arm["arm"] if "err_f_ar" not in r}
    assert refused_f26 == {"joint3", "joint5", "joint6"}
    j1 = [r for r in arm["arm"] if r["joint"] == "joint1"]      # identified at F26, resonance off by > 3 %
    assert j1 and all(abs(r["err_f_r"]) > b for r in j1)
    missed = {j for j, s in arm["search"].items() if not s["accepted"]}
    assert missed == {"joint3", "joint6"}
    assert all((s["c_span"] <= s["c_max"]) == s["accepted"] for s in arm["search"].values())


def test_the_tables_ran_at_the_friction_amplitude_rule(arm):
    """docs/ident.md: both tables use procedure.chirp_amplitudes' friction rule, its constants as
    committed before the run."""
    import numpy as np

    from flexjoint_sim.fanuc import load_config
    from flexjoint_sim.ident import procedure as P
    cfg = load_config()
    assert arm["chirp_amplitude_rule"] == "friction"
    assert arm["chirp_amplitude_rule_constants"] == {"eps": 0.2, "floor": 0.1, "cap": 0.5}
    expect = P.chirp_amplitudes(cfg.friction.Fs, cfg.limits.tau_max, "friction")
    assert np.allclose(arm["chirp_amplitude_Nm"], expect, rtol=1e-12, atol=0)
