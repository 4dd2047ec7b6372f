"""Campaign sweeps as tasks (issue 21): `experiments --twin --workers 2` and `sweep --workers 2` give
what the serial runs give; bad arguments are refused with a message."""
import json

import pytest

from flexjoint_ilc import experiments, sweep
from flexjoint_ilc.trainer import HYBRID


def test_experiments_on_two_workers_equal_the_serial_run(tmp_path):
    kw = dict(iterations=1, runner="twin", settings=(HYBRID, "RefILC(L)"), cases={"accurate": ""}, verbose=False)
    serial = experiments.run(tmp_path / "s", **kw)
    pooled = experiments.run(tmp_path / "p", workers=2, **kw)
    assert list(pooled) == list(serial)
    for key in serial:
        keys = pooled[key]["iterations"][0].keys()
        assert [{k: m[k] for k in keys} for m in serial[key]["iterations"]] == pooled[key]["iterations"], key
    assert pooled[("accurate", HYBRID)]["iterations"] != pooled[("accurate", "RefILC(L)")]["iterations"]


def test_sweep_command_writes_the_table(tmp_path, capsys):
    assert sweep.main(["--seeds", "0,2", "--iterations", "1", "--workers", "2", "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "sweep.json").read_text())
    assert [r["seed"] for r in doc["runs"]] == [0, 2] and doc["backend"] == "local pool, 2 worker(s)"
    ref = sweep.run_sweep(sweep.sweep_jobs([0, 2], iterations=1), workers=1, verbose=False)
    assert json.loads(json.dumps(ref)) == doc["runs"]
    md = (tmp_path / "sweep.md").read_text()
    assert "| accurate | RefILC(L)+TrqILC(L) | 2 |" in md
    capsys.readouterr()


@pytest.mark.parametrize("argv, msg", [(["--seeds", "x"], "invalid literal"), (["--settings", "NoSuch(L)"], "unknown"),
                                       (["--iterations", "0"], ">= 1")])
def test_sweep_refuses_bad_arguments(argv, msg, capsys, tmp_path):
    assert sweep.main(argv + ["--out", str(tmp_path)]) == 1
    assert msg in capsys.readouterr().err
    assert experiments.main(["--workers", "2"]) == 1 and "--twin" in capsys.readouterr().err


@pytest.mark.parametrize("main", [sweep.main, experiments.main])
def test_help_prints(main, capsys):
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0 and "--ray" in capsys.readouterr().out


def test_parse_seeds():
    assert sweep.parse_seeds("0-3") == [0, 1, 2, 3] and sweep.parse_seeds("1, 5,7-8") == [1, 5, 7, 8]
