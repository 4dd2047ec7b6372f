"""excite --graph: an identification plan through the real nodes, identified from the recorder's bag."""
import numpy as np
import pytest

from flexjoint_ilc.ident_runs import main as excite
from flexjoint_ilc.identify import main as identify_main

pytestmark = pytest.mark.graph


def test_chirp_through_the_graph_identifies_the_joint(tmp_path, ros_isolation, capsys):
    import json

    from flexjoint_sim.ident.models import TwoMass
    from flexjoint_sim.params import load_single_joint_config
    out = tmp_path / "bags"
    assert excite(["--graph", "--kinds", "frf", "--duration", "8", "--out", str(out),
                   "--domain-id", str(ros_isolation)]) == 0
    bag = out / "frf_joint1"
    assert (bag / "metadata.yaml").exists() and (bag / "logs").is_dir()
    rep = tmp_path / "report"
    assert identify_main([str(bag), "--report", str(rep)]) == 0
    tm = json.loads((rep / "identification.json").read_text())["joints"]["joint1"]["two_mass"]
    p = load_single_joint_config().plant
    w_ar, w_r = TwoMass(N=p.N, Jm=p.Jm, Jl=p.Jl, kj=p.kj, dj=p.dj, dm=p.dm, dl=p.dl).frequencies_undamped()
    # an 8 s chirp (the seed's is 50 s): the acceptance figures are docs/ident.md's
    assert tm["w_ar_211"] == pytest.approx(w_ar, rel=0.03)
    assert tm["w_r_211"] == pytest.approx(w_r, rel=0.03)
    assert np.isfinite(tm["params"]["kj"])


def test_open_loop_plan_refused_on_the_graph(tmp_path, capsys):
    assert excite(["--graph", "--kinds", "sigma0", "--fs", "joint1=0.1", "--out", str(tmp_path)]) == 1
    assert "open loop" in capsys.readouterr().err
