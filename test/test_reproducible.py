"""A reproduction command run twice at the same commit writes identical result files (issue 10).

The cheap chapter (seed ch. 2 model figures) end to end; the ch. 8 command's determinism rests on
the same writer and on bit-deterministic campaigns (test_ilc_schemes, test_graph_campaign)."""
from flexjoint_sim import reproduce_models


def test_second_run_writes_identical_files(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert reproduce_models.main(["--results", str(a)]) == 0
    assert reproduce_models.main(["--results", str(b)]) == 0
    for name in ("ch2_models.json", "ch2_models.md"):
        assert (a / name).read_bytes().replace(str(a).encode(), b"") == \
            (b / name).read_bytes().replace(str(b).encode(), b""), name
