"""docs/faults.md stays true: every test it names exists (its bench table is held equal to its
result file by test/test_result_tables.py)."""
import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
DOC = REPO / "docs" / "faults.md"


def test_every_named_test_exists():
    names = re.findall(r"`(test/[\w/]+\.py)::(\w+)`", DOC.read_text())
    assert names
    for path, fn in names:
        src = (REPO / path).read_text()
        assert re.search(rf"^def {fn}\(", src, re.M), f"{path}::{fn} named in docs/faults.md does not exist"
