"""`replay graph` never exits 0 on a partial answer: fewer estimates than samples published
(a starved estimator), or inputs the estimator did not get in time (lost on the way), is exit 1
with the counts, not a warning."""
from flexjoint_estimation import replay


def _fake(n_est, n_pub, losses=None):
    def replay_graph(*a, **kw):
        return {"estimates": [object()] * n_est, "published": n_pub, "wall_s": 1.0, "data": None,
                "input_losses": {} if losses is None else losses}
    return replay_graph


def test_partial_answer_is_exit_1(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(replay, "replay_graph", _fake(470, 600))
    assert replay.main(["graph", str(tmp_path), "--timeout", "15"]) == 1
    assert "470 estimates for 600 samples" in capsys.readouterr().err


def test_complete_answer_is_exit_0(monkeypatch, tmp_path):
    monkeypatch.setattr(replay, "replay_graph", _fake(600, 600))
    assert replay.main(["graph", str(tmp_path)]) == 0


def test_inputs_lost_in_transport_is_exit_1(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(replay, "replay_graph", _fake(600, 600, {"missing_sample": 2, "late_sample": 1}))
    assert replay.main(["graph", str(tmp_path)]) == 1
    assert "2 missing_sample" in capsys.readouterr().err


def test_unknown_losses_warn_but_do_not_fail(monkeypatch, capsys, tmp_path):
    fake = _fake(600, 600)
    monkeypatch.setattr(replay, "replay_graph", lambda *a, **k: {**fake(), "input_losses": None})
    assert replay.main(["graph", str(tmp_path)]) == 0
    assert "cannot be ruled out" in capsys.readouterr().err
