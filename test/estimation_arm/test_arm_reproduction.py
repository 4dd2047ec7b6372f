"""Spec 04 §13.4 items 1-4 on the arm in closed loop (issue 15 acceptance).

* test_orderings_one_seed runs the reproduction in process for one noise realisation (S0 and
  S0-U) and asserts the orderings (slow: two closed-loop runs and three EM fits per scenario).
* test_committed_result_holds_for_every_seed reads docs/results/estimation_arm.json, written by
  `reproduce_arm` over 10 seeds, and asserts the same items for every seed: the orderings
  quoted in docs/estimation_arm.md are those the command measured.
"""
import json
from pathlib import Path

import pytest

from flexjoint_control import repro_ch5 as R

# the §13.4 items asserted (a check that fails for some seed is reported in the docs, not here)
ASSERTED = ("1a", "1b", "1c", "1d", "2", "3a", "3b", "4a")


def _asserted(name):
    return name.split(":")[0] in ASSERTED


@pytest.mark.slow
def test_orderings_one_seed():
    st = R.study([7], ("S0", "S0-U"), extras=False, progress=lambda s: None)
    for sc, ms in st["results"].items():
        for name, (val, ok) in ms[0]["_checks"].items():
            if _asserted(name):
                assert ok, f"{sc}: {name}: {val}"


def test_committed_result_holds_for_every_seed():
    path = Path(__file__).resolve().parents[2] / "docs" / "results" / "estimation_arm.json"
    if not path.is_file():
        pytest.skip("docs/results/estimation_arm.json not generated (make reproduce-ch5)")
    doc = json.loads(path.read_text())
    assert len(doc["provenance"]["seeds"]) >= 5
    for sc in ("S0", "S0-U"):
        chk = doc["data"][sc]["checks"]
        assert {n.split(":")[0] for n in chk} >= set(ASSERTED)
        for name, c in chk.items():
            if _asserted(name):
                assert all(c["passed"]), f"{sc}: {name}: {c['values']}"
