"""Issue 12 item 3: the estimator takes the sample period and the gaps from the data.

Bags written by `rosbags` alone from the closed-loop record of _closed_loop.py (used by no other
test): at 500 Hz, with 2 % of the driver cycles lost, and with the IMU stamped 0.3 ms after the
encoder. Each is replayed with the estimator's defaults and compared with the clean 1 kHz bag.
"""
import numpy as np
import pytest

from _foreign_bag import write_foreign_bag
from flexjoint_estimation import replay
from flexjoint_estimation.bagreplay import replay_offline


@pytest.fixture(scope="module")
def bags(tmp_path_factory, closed_loop_data):
    d, N = closed_loop_data
    n = len(d["u"])
    root = tmp_path_factory.mktemp("rate")
    rng = np.random.default_rng(12)
    lost = np.sort(rng.choice(np.arange(1, n - 1), size=int(0.02 * n), replace=False))
    keep98 = np.setdiff1d(np.arange(n), lost)
    out = dict(full=write_foreign_bag(root / "full", d, storage="mcap"),
               half=write_foreign_bag(root / "half", d, storage="mcap", keep=range(0, n, 2)),
               lossy=write_foreign_bag(root / "lossy", d, storage="mcap", keep=keep98),
               shifted=write_foreign_bag(root / "shifted", d, storage="mcap", imu_offset_ns=300_000))
    return out, d, len(lost)


def _rms(res, d):
    k = ((res.table["t_ns"] - res.table["t_ns"][0]) // 1_000_000).astype(int)
    e = res.table["theta_l"] - d["theta_l_s"][k]
    return float(np.sqrt(np.mean(e * e)))


def _against_clean(bags, name):
    """(replay of bag `name`, its RMS over the clean 1 kHz bag's), printed for the report."""
    b, d, _ = bags
    res = replay_offline(b[name])
    ratio = _rms(res, d) / _rms(replay_offline(b["full"]), d)
    print(f"{name} / clean 1 kHz RMS = {ratio:.3f}")
    return res, ratio


def test_500_hz_bag_runs_at_its_own_rate(bags):
    b = bags[0]
    half, ratio = _against_clean(bags, "half")
    assert ratio < 1.5
    q = half.quality
    assert q["period_s"] == pytest.approx(2e-3) and q["model_Ts_s"] == pytest.approx(1e-3)
    assert q["gaps"] == 0 and q["coverage"] == 1.0
    exact = replay_offline(b["half"], engine="exact")         # both engines run at the data's rate
    assert np.max(np.abs(exact.table["theta_l"] - half.table["theta_l"])) < 1e-9


def test_lost_cycles_are_predicted_across(bags):
    n_lost = bags[2]
    lossy, ratio = _against_clean(bags, "lossy")
    assert ratio < 1.5
    assert lossy.engine == "exact" and "gap" in lossy.fast_reason     # batch.py refuses gaps
    assert lossy.counts["lost_samples"] > 0 and lossy.quality["lost_samples"] == n_lost


def test_parts_are_paired_within_half_a_period(bags):
    b, d, _ = bags
    res = replay_offline(b["shifted"])
    assert res.quality["coasted"] == 0 and res.quality["coverage"] == 1.0
    assert _rms(res, d) / _rms(replay_offline(b["full"]), d) < 1.05
    tight = replay_offline(b["shifted"], replay.settings_from_args(["pair_tolerance_s:=1e-4"], None))
    q = tight.quality                     # the old behaviour (exact stamps), by parameter: fallback
    assert q["coasted"] + q["fallback_samples"] > 0.9 * len(d["u"]) and q["fallback_samples"] > 0


def test_foreign_joint_name_estimates_nothing_and_exits_non_zero(tmp_path, closed_loop_data, capsys):
    d, _ = closed_loop_data
    short = {k: v[:300] for k, v in d.items()}
    bag = write_foreign_bag(tmp_path / "elbow", short, storage="mcap", joint="elbow")
    rc = replay.main(["offline", str(bag), "--out", str(tmp_path / "o"), "--no-csv"])
    err = capsys.readouterr().err
    assert rc != 0 and "nothing was estimated" in err and "elbow" in err
    assert (tmp_path / "o.summary.json").exists()
