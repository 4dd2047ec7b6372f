"""Live estimator vs offline replay vs graph replay of the same bag (issue 4 acceptance).

Live: lockstep plant + estimator (DKF-AG, so the torque effort_command is used) + a test-side
commander that answers every joint_states with an open-loop torque and records every stream raw;
the recording is written with `rosbags` alone. Then: offline replay of that bag == the live
estimates (within noise; here exactly), graph replay into the running estimator == offline to
1e-9, and a bag written by another tool (sqlite3, absolute topic names, shuffled log times)
replays over the graph like offline.
"""
import math
import struct
import sys
from pathlib import Path

import numpy as np
import pytest
from sensor_msgs.msg import Imu, JointState
from std_srvs.srv import SetBool, Trigger

from flexjoint_estimation.bagreplay import replay_offline
from flexjoint_estimation.pipeline import EstimatorSettings
from flexjoint_estimation.replay import replay_graph
from flexjoint_ilc.launch import Graph, NodeSpec
from flexjoint_sim import interfaces as ifc
from flexjoint_sim.rosutil import stamp_from_ns

from probe import Probe

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "estimation"))
from _est_synth import chirp, simulate_linear_joint  # noqa: E402
from _foreign_bag import write_foreign_bag  # noqa: E402

pytestmark = pytest.mark.graph
N_LIVE = 1200
# reset_keeps_priors false: each replay after estimator/reset starts fresh, as the offline replay
PARAMS = {"filter": "dkf_ag", "debug_every": 1, "adapt_R": True, "N_R": 500.0, "reset_keeps_priors": False}
REC = {ifc.JOINT_STATES: JointState, ifc.LOAD_IMU_1: Imu, ifc.LOAD_IMU_2: Imu, ifc.COMMAND: JointState,
       ifc.LOAD_ENCODER: JointState, ifc.LOAD_ESTIMATE: JointState, ifc.ESTIMATOR_DEBUG: JointState}


def write_raw_bag(path, raw):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {t: w.add_connection("/" + t, ts.types[c.__module__.split(".")[0] + "/msg/" + c.__name__].__msgtype__,
                                     typestore=ts) for t, c in REC.items()}
        rows = sorted((lt, t, r) for t, lst in raw.items() for lt, r in lst)
        for lt, t, r in rows:
            w.write(conns[t], lt, r)
    return path


def stamp(raw):
    s, n = struct.unpack_from("<iI", raw, 4)
    return s * 10**9 + n


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("est_replay")
    probe = Probe("est_live_probe")
    raw = {t: [] for t in REC}
    # a generous lockstep timeout: under CPU load the probe answers late, and a step taken on the
    # timeout (zero torque) is not what the recorded command says
    nodes = [NodeSpec("flexjoint_sim", "plant_node", {"run_steps": N_LIVE, "lockstep_timeout_s": 30.0}),
             NodeSpec("flexjoint_estimation", "estimator_node", dict(PARAMS, use_sim_time=True))]
    g = Graph(nodes, tmp / "logs").start()
    try:
        cmd = probe.publisher(ifc.COMMAND, JointState)
        seq = [0]
        live_phase = [True]

        def on_js(r):
            if not live_phase[0]:
                return                  # replays later in this module are not answered
            raw[ifc.JOINT_STATES].append((seq[0], bytes(r)))
            seq[0] += 1
            t = stamp(r)
            ts = t * 1e-9
            m = JointState(name=["joint1"], effort=[0.15 * math.sin(2 * math.pi * 2.0 * ts)
                                                    + 0.05 * math.sin(2 * math.pi * 17.0 * ts)])
            m.header.stamp = stamp_from_ns(t)
            cmd.publish(m)

        from flexjoint_sim.rosutil import qos_stream
        for t, cls in REC.items():
            if t == ifc.JOINT_STATES:
                probe.node.create_subscription(cls, t, on_js, qos_stream(), raw=True)
            else:
                def cb(r, t=t):
                    if not live_phase[0]:
                        return
                    raw[t].append((seq[0], bytes(r)))
                    seq[0] += 1
                probe.node.create_subscription(cls, t, cb, qos_stream(), raw=True)
        probe.wait(lambda: "/plant" in probe.diag and "/estimator" in probe.diag
                   and cmd.get_subscription_count() >= 2, timeout=Probe.LIVENESS_S, what="plant and estimator")
        assert probe.call(probe.client(SetBool, ifc.PLANT_RUN), SetBool.Request(data=True)).success
        probe.wait(lambda: len(raw[ifc.LOAD_ESTIMATE]) >= N_LIVE and len(raw[ifc.ESTIMATOR_DEBUG]) >= N_LIVE,
                   timeout=Probe.LIVENESS_S, what="live estimates")
        probe.spin_for(0.3)
        live_phase[0] = False
        g.check_alive()
        # every step was taken on the probe's command, not on the timeout
        assert probe.count("/plant", "lockstep_timeout") == 0, probe.diag.get("/plant")
        bag = write_raw_bag(tmp / "live", raw)
        yield tmp, bag, g, probe
    finally:
        g.stop()
        probe.close()


def arrays(est):
    return (np.array([e.t_ns for e in est]), np.array([e.theta_l for e in est]),
            np.array([e.dtheta_l for e in est]), np.array([e.debug_values() for e in est]))


def test_live_run_equals_offline_replay(live):
    tmp, bag, _, _ = live
    off = replay_offline(bag, EstimatorSettings.from_mapping(PARAMS), out_bag=tmp / "off", out_csv=tmp / "off.csv")
    assert len(off.estimates) == N_LIVE and not off.counts
    t, th, _, _ = arrays(off.estimates)
    rec = off.bag_input.evaluation["recorded_estimate"]          # the live node's load_estimate
    assert np.array_equal(rec[0], t)
    assert np.max(np.abs(rec[1] - th)) < 1e-6                    # "within noise"; in fact exact
    enc = off.bag_input.evaluation["load_encoder"][1]
    assert np.sqrt(np.mean((th - enc) ** 2)) < np.sqrt(np.mean((enc - enc.mean()) ** 2))   # tracks the load


def lossless_replay(probe, bag, s, rate, attempts=3, **kw):
    """replay_graph into the reset estimator until one run reaches it without an input lost in
    transport. The estimator's best-effort inputs (a driver's sensor-data QoS) may drop or delay a
    sample on a starved machine; the estimator counts every such sample and replay_graph reports
    it (`input_losses`, exit 1 from the CLI), so the comparison below is made on a run the tool
    itself calls the bag's answer. A lossy run whose estimates still equal offline would be fine;
    one that differs and reports no loss fails the test."""
    lossy = []
    for _ in range(attempts):
        assert probe.call(probe.client(Trigger, ifc.ESTIMATOR_RESET), Trigger.Request()).success
        out = replay_graph(bag, s, rate=rate, wait_s=Probe.LIVENESS_S, timeout_s=Probe.LIVENESS_S, verbose=False,
                           **kw)
        assert out["input_losses"] is not None, "the estimator published no diagnostics"
        if not out["input_losses"]:
            return out
        lossy.append(out["input_losses"])
        print(f"\nreplay lost inputs in transport: {out['input_losses']}; replaying again")
    pytest.fail(f"every replay lost inputs in transport: {lossy}")


def test_graph_replay_equals_offline_to_1e9(live):
    tmp, bag, _, probe = live
    s = EstimatorSettings.from_mapping(PARAMS)
    off = replay_offline(bag, s)
    out = lossless_replay(probe, bag, s, 2.0)
    assert len(out["estimates"]) == N_LIVE
    a, b = arrays(off.estimates), arrays(out["estimates"])
    assert np.array_equal(a[0], b[0])
    for x, y in zip(a[1:], b[1:]):
        assert np.nanmax(np.abs(x - y)) < 1e-9
    assert {e.mode for e in out["estimates"]} == {"dkf_ag"}


def test_replay_graph_reports_an_input_lost_in_transport(live, monkeypatch):
    """What lossless_replay relies on: an input the bag holds but the estimator never got (here one
    IMU message withheld by the publisher, as a lost best-effort sample) is reported, and the CLI
    exits 1; a bag's own gap (offline sees it too) is not a transport loss."""
    from flexjoint_estimation import replay as rp
    tmp, bag, _, probe = live
    s = EstimatorSettings.from_mapping(PARAMS)
    play = rp.GraphReplayer.play

    def drop_one_imu(self, items, rate, **kw):
        i = next(i for i, it in enumerate(items) if it[2] == "imu1" and i > len(items) // 2)
        return play(self, items[:i] + items[i + 1:], rate, **kw)
    monkeypatch.setattr(rp.GraphReplayer, "play", drop_one_imu)
    # best effort under load may lose another sample of its own (what lossless_replay retries on):
    # the withheld one is never missed; a run with exactly it reported shows the count is exact
    for _ in range(3):
        assert probe.call(probe.client(Trigger, ifc.ESTIMATOR_RESET), Trigger.Request()).success
        out = replay_graph(bag, s, rate=3.0, wait_s=Probe.LIVENESS_S, timeout_s=Probe.LIVENESS_S, verbose=False)
        assert out["input_losses"].get("missing_sample", 0) >= 1, out["input_losses"]
        if out["input_losses"] == {"missing_sample": 1}:
            break
        print(f"more inputs lost than the withheld one (transport, retried): {out['input_losses']}")
    assert out["input_losses"] == {"missing_sample": 1}
    monkeypatch.setattr(rp, "replay_graph", lambda *a, **k: out)
    assert rp.main(["graph", str(bag)]) == 1


def test_bag_from_another_tool_replays_over_the_graph(live):
    tmp, _, _, probe = live
    _, u = chirp(T_s=1.0)
    d = simulate_linear_joint(u, seed=5)
    bag = write_foreign_bag(tmp / "foreign", d, storage="sqlite3")
    s = EstimatorSettings.from_mapping(PARAMS)
    off = replay_offline(bag, s)
    assert len(off.estimates) == len(u) and not off.counts
    out = lossless_replay(probe, bag, s, 3.0)
    a, b = arrays(off.estimates), arrays(out["estimates"])
    assert np.array_equal(a[0], b[0])
    assert np.max(np.abs(a[1] - b[1])) < 1e-9 and np.nanmax(np.abs(a[3] - b[3])) < 1e-9
    assert np.sqrt(np.mean((a[1] - d["theta_l"]) ** 2)) < 1e-4


def test_run_time_debug_every_applies_and_graph_record_writes_only_published_rows(live):
    """Issue 12: a run-time parameter change is applied (not successful-and-ignored), and
    `replay graph --record` writes the debug rows the node published, not one per estimate."""
    from rcl_interfaces.msg import Parameter as P, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from rosbags.highlevel import AnyReader
    tmp, _, _, probe = live
    _, u = chirp(T_s=0.6)
    d = simulate_linear_joint(u, seed=9)
    bag = write_foreign_bag(tmp / "foreign_dbg", d, storage="mcap", t0_ns=50 * 10**9)   # stamps no other replay used
    req = SetParameters.Request(parameters=[P(name="debug_every", value=ParameterValue(
        type=ParameterType.PARAMETER_INTEGER, integer_value=10))])
    res = probe.call(probe.client(SetParameters, "/estimator/set_parameters"), req)
    assert res.results[0].successful
    assert probe.call(probe.client(Trigger, ifc.ESTIMATOR_RESET), Trigger.Request()).success
    s = EstimatorSettings.from_mapping({**PARAMS, "debug_every": 10})
    out = replay_graph(bag, s, rate=3.0, wait_s=Probe.LIVENESS_S, timeout_s=Probe.LIVENESS_S, verbose=False,
                       record_bag=tmp / "rec_dbg")
    n = len(out["estimates"])
    assert n == len(u)
    with AnyReader([tmp / "rec_dbg"]) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
    n_dbg = next(v for k, v in counts.items() if k.endswith("load_estimate/debug"))
    assert abs(n_dbg - n // 10) <= 2                 # before: n rows, 9 of 10 of them invented
