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
    assert {j for j, ok in f26.items() if ok} == {"joint1", "joint2", "joint4"}
    # issue 20's FANUC item: every joint within 3 % at its searched §8.1 posture, on every seed
    assert srch == {f"joint{i}": True for i in range(1, 7)}
    assert len(arm["arm_search"]) == 6 * len(arm["seeds_planned"]) and arm["complete"]
    refused_f26 = {r["joint"] for r in arm["arm"] if "err_f_ar" not in r}
    assert refused_f26 == {"joint3", "joint5", "joint6"}
    missed = {j for j, s in arm["search"].items() if not s["accepted"]}
    assert missed == {"joint3", "joint6"}
    assert all((s["c_span"] <= s["c_max"]) == s["accepted"] for s in arm["search"].values())


def test_the_tables_ran_at_the_drift_rule_and_it_took_j1_out_of_the_stribeck_region(arm):
    """docs/ident.md "Drift rule": procedure.drift_speeds as committed before the run; J1 (the
    cyclic joint) rode on 3 v_s and its motor stayed above v_s in every analysis window, as measured
    from its encoder (stribeck_share)."""
    import numpy as np

    from flexjoint_sim.fanuc import load_config
    from flexjoint_sim.ident import procedure as P
    cfg = load_config()
    assert arm["drift_rule"] == "stribeck" and arm["cyclic_joints"] == ["joint1"]
    assert arm["drift_rule_constants"] == {"k_stribeck": 3.0, "load_speed": 0.04, "margin_rad": 0.05}
    N = np.asarray(cfg.drive.N, float)
    expect = P.drift_speeds(N, cfg.friction.vs, [True] + [False] * 5) * N
    assert np.allclose(arm["drift_motor_speed"], expect, rtol=1e-12, atol=0)
    for r in arm["arm"] + arm["arm_search"]:
        i = int(r["joint"][-1]) - 1
        assert r["drift_motor_speed"] == arm["drift_motor_speed"][i]
        if r["joint"] == "joint1":
            assert r["stribeck_share"] == 0.0, r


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
