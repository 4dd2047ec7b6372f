"""Issue 10: the demo on the graph equals the twin under load, also with two demos at once.

`python -m flexjoint_ilc.load_check` (make reproduce-ch8-load) runs them; these tests hold its
committed result file to what it claims and to the ch. 8 reproduction's twin."""
import pytest

from flexjoint_ilc import load_check
from flexjoint_sim.results import load_result


@pytest.mark.parametrize("argv", [["--iterations", "0"], ["--concurrent", "0"], ["--hogs", "-1"]])
def test_bad_arguments_refused(argv, capsys):
    with pytest.raises(SystemExit) as e:
        load_check.main(argv)
    assert e.value.code == 2 and "must be" in capsys.readouterr().err


def test_committed_result_every_graph_run_equals_the_twin():
    doc = load_result("ch8_graph_load")
    d, prov = doc["data"], doc["provenance"]
    assert d["ok"] is True and not prov["src_dirty"]
    assert "--hogs 2" in prov["command"] and "--concurrent 2" in prov["command"]
    assert len(d["graph"]) == 2 and len(d["twin"]) == 10
    for run in d["graph"]:
        assert "error" not in run and run["rms"] == d["twin"]          # to the bit, every iteration
    # the same twin as the ch. 8 reproduction's demo on the graph (another run, another day)
    ch8 = load_result("ch8_ilc")["data"]["graph"]["iterations"]
    assert [m["rms_truth"] for m in ch8] == d["twin"]
