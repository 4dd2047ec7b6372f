"""Figures come from commands: every result block in README/docs equals its result file."""
import json
import math

import pytest

from flexjoint_sim import results


def test_documents_equal_their_result_files():
    repo = results.repo_root()
    assert repo is not None
    bad = results.check(repo)
    assert not bad, "\n".join(bad)


def test_every_result_file_records_its_provenance():
    for path in sorted((results.repo_root() / "docs" / "results").glob("*.json")):
        doc = json.loads(path.read_text())
        p = doc["provenance"]
        for key in ("command", "commit", "cpu", "blas", "seeds"):
            assert key in p, f"{path.name}: provenance lacks {key}"
        assert doc["tables"], f"{path.name}: no tables"


def test_round_trip_and_drift_detection(tmp_path):
    res = tmp_path / "docs" / "results"
    results.write_result("demo_x", {"rms": [1.5e-4, 2e-5]},
                         {"main": results.md_table(["k", "RMS"], [[0, 1.5e-4], [9, 2e-5]])},
                         command="test", seeds=[0, 1], root=res)
    (tmp_path / "README.md").write_text("a\n<!-- result: demo_x/main -->\nold\n<!-- /result -->\nb\n")
    (tmp_path / "src").mkdir()
    assert any("differs" in b for b in results.check(tmp_path))
    text, problems = results.sync_text((tmp_path / "README.md").read_text(), res)
    assert not problems and "| 9 | 2.00e-05 |" in text and text.startswith("a\n") and text.endswith("b\n")
    (tmp_path / "README.md").write_text(text)
    assert results.check(tmp_path) == []
    # a hand-edited number is caught
    (tmp_path / "README.md").write_text(text.replace("2.00e-05", "1.00e-05"))
    assert results.check(tmp_path)
    # a block naming a missing table is reported, not silently kept
    (tmp_path / "README.md").write_text("<!-- result: demo_x/nope -->\n<!-- /result -->\n")
    assert "no table" in results.check(tmp_path)[0]


def test_reproduction_files_are_deterministic(tmp_path):
    kw = dict(command="x", seeds=[3], root=tmp_path)
    a = results.write_result("r", {"v": 1.0}, {"t": "| a |\n|---|\n| 1 |\n"}, **kw).read_bytes()
    b = results.write_result("r", {"v": 1.0}, {"t": "| a |\n|---|\n| 1 |\n"}, **kw).read_bytes()
    assert a == b


@pytest.mark.parametrize("x,s", [(1.2345e-4, "1.23e-04"), (0.0123456, "0.0123"), (42, "42"),
                                 (float("nan"), "nan"), (None, "–"), (3.0e6, "3.00e+06")])
def test_number_format(x, s):
    assert results.fmt(x) == s


def test_same_compares_figures_not_the_run(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    table = {"t": results.md_table(["k", "RMS"], [[9, 2e-5]])}
    for root in (a, b):
        results.write_result("r", {"rms": [1.5e-4, 2e-5]}, table, command="x", seeds=[0], root=root)
        results.write_result("bench_x", {"us": 1.0}, table, command="b", volatile=True, root=root)
    # another commit wrote b: its figures are the same, so the runs are the same
    doc = json.loads((b / "r.json").read_text())
    doc["provenance"]["commit"] = "0123456789ab"
    (b / "r.json").write_text(json.dumps(doc))
    doc["provenance"]["versions"]["numpy"] = "0.0"
    (b / "r.json").write_text(json.dumps(doc))
    diffs, skipped, env = results.same(a, b)
    assert diffs == [] and skipped == ["bench_x.json: a benchmark (it measures time)"]
    assert env and env[0].startswith("r.json: provenance.versions.numpy")
    assert results.main(["same", str(a), str(b)]) == 0
    # one figure one ulp off is a difference, named by its path
    doc["data"]["rms"][1] = math.nextafter(2e-5, 1.0)
    (b / "r.json").write_text(json.dumps(doc))
    diffs, _, _ = results.same(a / "r.json", b / "r.json")
    assert diffs == ["r.json: data.rms[1]: 2e-05 vs " + repr(doc["data"]["rms"][1])]
    # so is a changed seed list, and a file only one run wrote
    doc["data"]["rms"][1] = 2e-5
    doc["provenance"]["seeds"] = [0, 1]
    (b / "r.json").write_text(json.dumps(doc))
    (a / "extra.json").write_text((a / "r.json").read_text())
    diffs, _, _ = results.same(a, b)
    assert sorted(diffs) == ["extra.json: missing in " + str(b), "r.json: provenance.seeds: 1 vs 2 entries"]
    capsys.readouterr()
    assert results.main(["same", str(a), str(b)]) == 1
    assert "2 file(s) differ" in capsys.readouterr().out
