"""Offline replay's fast engine (columnar bag reading + compiled whole-record Kalman pass) against
the per-sample core it must reproduce, and its refusals: every anomaly sends the replay to the
exact engine, with the reason, and the two engines' outputs agree."""
import math

import numpy as np
import pytest

from _est_synth import chirp, simulate_linear_joint
from _foreign_bag import write_foreign_bag
from flexjoint_estimation import batch, columnar
from flexjoint_estimation.bagreplay import read_columns, read_estimates_bag, replay_offline, typestore
from flexjoint_estimation.pipeline import EstimatorSettings, ModelInfo

# numba is an optional extra: without it the fast engine declines ("numba is not installed", tested in
# test_optional_extras.py) and these tests of the fast engine itself have nothing to run
needs_numba = pytest.mark.skipif(not batch.HAVE_NUMBA, reason="numba (optional extra) is not installed")

R_A = 0.2
MODEL = ModelInfo(N=80.0, R_a=R_A, Ts=1e-3,
                  nominal=dict(J_m=5.313e-4, J_l=6.8, k_j=31000.0, d_j=47.0, d_m=1.114e-3, d_l=0.0, N=80.0))
T0 = 5 * 10**9
TOPICS = {"/joint_states": "sensor_msgs/msg/JointState", "/load/imu_1": "sensor_msgs/msg/Imu",
          "/load/imu_2": "sensor_msgs/msg/Imu", "/effort_command": "sensor_msgs/msg/JointState",
          "/load/joint_states": "sensor_msgs/msg/JointState"}


@pytest.fixture(scope="module")
def lin():
    _, u = chirp(T_s=1.5)
    return simulate_linear_joint(u, seed=11)


def cut(d, n):
    return {k: (v[:n].copy() if isinstance(v, np.ndarray) else v) for k, v in d.items()}


def messages(d, edit=None, t0=T0):
    """(topic, stamp_ns, msg) of a single-joint record; edit(topic, k, fields) may change the
    fields of one message or return None to drop it."""
    T = typestore().types
    JS, Imu, H, Time = (T["sensor_msgs/msg/JointState"], T["sensor_msgs/msg/Imu"], T["std_msgs/msg/Header"],
                        T["builtin_interfaces/msg/Time"])
    Q, V = T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Vector3"]
    z9 = np.zeros(9)
    out = []
    for k in range(len(d["u"])):
        a = d["acc_s"][k]
        base = {
            "/joint_states": dict(name=["joint1"], position=[d["theta_m_s"][k] / 80.0], velocity=[0.0], effort=[0.0]),
            "/load/imu_1": dict(gyro=d["gyro_s"][k], acc=a * R_A + 9.81, gcov=0.0),
            "/load/imu_2": dict(gyro=0.0, acc=a * R_A - 9.81, gcov=0.0),
            "/effort_command": dict(name=["joint1"], position=[], velocity=[], effort=[d["u"][k]]),
            "/load/joint_states": dict(name=["joint1"], position=[d["theta_l_s"][k]], velocity=[], effort=[]),
        }
        for topic, f in base.items():
            f["t"], f["frame"] = t0 + k * 1_000_000, ""
            if edit is not None:
                f = edit(topic, k, f)
                if f is None:
                    continue
            h = H(stamp=Time(sec=f["t"] // 10**9, nanosec=f["t"] % 10**9), frame_id=f["frame"])
            if TOPICS[topic].endswith("Imu"):
                gc = z9.copy()
                gc[0] = f["gcov"]
                m = Imu(header=h, orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=z9,
                        angular_velocity=V(x=0.0, y=0.0, z=f["gyro"]), angular_velocity_covariance=gc,
                        linear_acceleration=V(x=f["acc"], y=0.0, z=0.0), linear_acceleration_covariance=z9)
            else:
                m = JS(header=h, name=f["name"], position=np.array(f["position"], float),
                       velocity=np.array(f["velocity"], float), effort=np.array(f["effort"], float))
            out.append((topic, f["t"], m))
    return out


def write(path, msgs, storage="mcap"):
    from rosbags.rosbag2 import StoragePlugin, Writer
    ts = typestore()
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9 if storage == "mcap" else 8, storage_plugin=plugin) as w:
        c = {n: w.add_connection(n, t, typestore=ts) for n, t in TOPICS.items()}
        for topic, t, m in msgs:
            w.write(c[topic], t, ts.serialize_cdr(m, m.__msgtype__))
    return path


def both(bag, **kw):
    """The default replay and the reference: per-sample core over rosbags' reader."""
    s = EstimatorSettings(**kw)
    return replay_offline(bag, s, model=MODEL), replay_offline(bag, s, model=MODEL, engine="exact", reader="rosbags")


def assert_same(fast, exact, tol=1e-12):
    a, b = fast.table, exact.table
    assert np.array_equal(a["t_ns"], b["t_ns"])
    for k in ("theta_l", "dtheta_l", "b_a", "b_v", "var_theta_l", "var_dtheta_l"):
        assert np.allclose(a[k], b[k], rtol=0, atol=tol, equal_nan=True), k
    assert np.allclose(a["debug"], b["debug"], rtol=0, atol=tol, equal_nan=True)
    assert list(a["mode"]) == list(b["mode"])


# ------------------------------------------------------------------ columnar reader
@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_columnar_decoding_equals_rosbags(tmp_path, lin, storage):
    bag = write_foreign_bag(tmp_path / "b", cut(lin, 300), storage=storage)
    raw = columnar.read_raw_topics(bag, set(TOPICS))
    ts = typestore()
    from rosbags.highlevel import AnyReader
    with AnyReader([bag], default_typestore=ts) as r:
        for c in r.connections:
            if c.topic not in TOPICS:
                continue
            ref = [(t, ts.deserialize_cdr(x, c.msgtype)) for _, t, x in r.messages(connections=[c])]
            col = columnar.decode(raw[c.topic])
            assert np.array_equal(col["log_ns"], [t for t, _ in ref])
            assert np.array_equal(col["stamp_ns"], [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
                                                    for _, m in ref])
            if c.msgtype.endswith("JointState"):
                assert col["names"] == ("joint1",)
                for f in ("position", "velocity", "effort"):
                    assert np.array_equal(col[f], np.array([getattr(m, f) for _, m in ref]).reshape(col[f].shape))
            else:
                for f in ("angular_velocity", "linear_acceleration"):
                    assert np.array_equal(col[f], [[getattr(m, f).x, getattr(m, f).y, getattr(m, f).z]
                                                   for _, m in ref])
                assert np.array_equal(col["angular_velocity_covariance"],
                                      [m.angular_velocity_covariance for _, m in ref])


def rewrite_mcap(f, **writer_kw):
    """Rewrite an MCAP file's messages with the mcap library's writer (other chunking,
    compression or indexes, as `ros2 bag record` presets produce)."""
    from mcap.reader import make_reader
    from mcap.writer import Writer
    with open(f, "rb") as fh:
        msgs = [(s, c, m) for s, c, m in make_reader(fh).iter_messages(log_time_order=False)]
    with open(f, "wb") as fh:
        w = Writer(fh, **writer_kw)
        w.start("ros2", "rosbags")
        sids, cids = {}, {}
        for s, c, m in msgs:
            if s.id not in sids:
                sids[s.id] = w.register_schema(s.name, s.encoding, s.data)
            if c.id not in cids:
                cids[c.id] = w.register_channel(c.topic, c.message_encoding, sids[s.id])
            w.add_message(cids[c.id], m.log_time, m.data, m.publish_time, m.sequence)
        w.finish()


@needs_numba
def test_zstd_chunks_are_read_and_corrupt_chunks_refused(tmp_path, lin):
    """Rewrite a rosbags MCAP with zstd-compressed chunks; then flip one byte inside a chunk."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType
    bag = write_foreign_bag(tmp_path / "b", cut(lin, 400), storage="mcap", shuffle=False)
    f = next(bag.glob("*.mcap"))
    plain = columnar.decode(columnar.read_raw_topics(bag, {"/load/imu_1"})["/load/imu_1"])
    rewrite_mcap(f, compression=CompressionType.ZSTD, chunk_size=64 * 1024)
    z = columnar.decode(columnar.read_raw_topics(bag, {"/load/imu_1"})["/load/imu_1"])
    for k in ("stamp_ns", "angular_velocity", "linear_acceleration"):
        assert np.array_equal(z[k], plain[k])
    res = replay_offline(bag, EstimatorSettings(filter="kkf_ag"), model=MODEL)
    assert res.engine == "fast" and len(res.table["t_ns"]) == 400
    # one flipped byte in the first chunk's compressed payload: CRC or zstd must catch it
    with open(f, "rb") as fh:
        ci = make_reader(fh).get_summary().chunk_indexes[0]
    b = bytearray(f.read_bytes())
    b[ci.chunk_start_offset + 9 + 28 + 4 + len("zstd") + 8 + ci.compressed_size // 2] ^= 0xFF
    f.write_bytes(bytes(b))
    with pytest.raises(ValueError, match="cannot read bag"):
        replay_offline(bag, EstimatorSettings(filter="kkf_ag"), model=MODEL)


@needs_numba
def test_mcap_chunks_without_message_indexes(tmp_path, lin):
    """rosbags returns no messages from such a file; the columnar reader walks the chunks, and
    the exact engine refuses the bag instead of replaying nothing."""
    from mcap.writer import IndexType
    bag = write_foreign_bag(tmp_path / "b", cut(lin, 300), storage="mcap")
    ref = replay_offline(bag, EstimatorSettings(filter="dkf_ag"), model=MODEL, engine="exact")
    rewrite_mcap(next(bag.glob("*.mcap")), index_types=IndexType.CHUNK)
    res = replay_offline(bag, EstimatorSettings(filter="dkf_ag"), model=MODEL)
    assert res.engine == "fast" and len(res.table["t_ns"]) == 300
    assert_same(res, ref)
    with pytest.raises(ValueError, match="300 messages metadata.yaml lists"):
        replay_offline(bag, EstimatorSettings(filter="dkf_ag"), model=MODEL, engine="exact", reader="rosbags")
    ex = replay_offline(bag, EstimatorSettings(filter="dkf_ag"), model=MODEL, engine="exact")
    assert ex.reader == "columnar" and np.array_equal(ex.table["theta_l"], ref.table["theta_l"])


@pytest.mark.parametrize("kw,why", [(dict(use_chunking=False), "chunk indexes"),
                                    (dict(use_statistics=False), "statistics")])
def test_mcap_without_indexes_falls_back_to_rosbags(tmp_path, lin, kw, why):
    bag = write_foreign_bag(tmp_path / "b", cut(lin, 300), storage="mcap")
    rewrite_mcap(next(bag.glob("*.mcap")), **kw)
    with pytest.raises(columnar.NotColumnar, match=why):
        read_columns(bag, EstimatorSettings())
    fast, exact = both(bag, filter="kkf_ag")
    assert fast.engine == "exact" and why in fast.fast_reason
    assert len(fast.table["t_ns"]) == 300
    assert_same(fast, exact, 0.0)


def test_variable_layout_is_declined_not_guessed(tmp_path, lin):
    d = cut(lin, 200)

    def frame(topic, k, f):
        if topic == "/load/imu_1" and k == 50:
            f["frame"] = "imu_link"                     # one message longer than the rest
        return f
    bag = write(tmp_path / "b", messages(d, frame))
    with pytest.raises(columnar.NotColumnar, match="length|layout"):
        read_columns(bag, EstimatorSettings())
    fast, exact = both(bag, filter="kkf_ag")
    assert fast.engine == "exact" and "columnar" in fast.fast_reason
    assert_same(fast, exact, 0.0)


# ------------------------------------------------------------------ engines agree
@needs_numba
@pytest.mark.parametrize("kw", [dict(filter="kkf_ag"), dict(filter="kkf_a"), dict(filter="dkf_ag"),
                                dict(filter="dkf_a"), dict(filter="torsion"),
                                dict(filter="kkf_ag", steady_state_tol=1e-6),
                                dict(filter="dkf_ag", joseph=True), dict(filter="kkf_ag", prefilter="tustin")])
@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_fast_engine_equals_the_per_sample_core(tmp_path, lin, kw, storage):
    bag = write_foreign_bag(tmp_path / "b", lin, storage=storage)      # receive-order jitter
    fast, exact = both(bag, **kw)
    assert fast.engine == "fast", fast.fast_reason
    assert exact.engine == "exact" and not exact.counts
    assert len(fast.table["t_ns"]) == len(lin["u"])
    assert_same(fast, exact)
    e = fast.estimates[-1]
    assert e.mode == kw["filter"] and not e.coasted and e.R_diag == exact.estimates[-1].R_diag


@needs_numba
def test_outputs_of_both_engines_read_back_equal(tmp_path, lin):
    bag = write_foreign_bag(tmp_path / "b", lin, storage="mcap")
    s = EstimatorSettings(filter="dkf_ag")
    out = {}
    for eng in ("fast", "exact"):
        r = replay_offline(bag, s, model=MODEL, engine=eng, out_bag=tmp_path / eng, out_csv=tmp_path / f"{eng}.csv")
        back = read_estimates_bag(tmp_path / eng)
        assert np.array_equal(back["t_ns"], r.table["t_ns"]) and np.array_equal(back["theta_l"], r.table["theta_l"])
        lines = (tmp_path / f"{eng}.csv").read_text().splitlines()
        out[eng] = [ln.split(",") for ln in lines]
    head = out["fast"][0]
    assert head == out["exact"][0] and len(out["fast"]) == len(lin["u"]) + 1
    i_enc, i_tor = head.index("load_encoder"), head.index("torsion")
    for a, b in zip(out["fast"][1:], out["exact"][1:]):
        assert a[:2] == b[:2] and a[i_enc] == b[i_enc] and a[i_tor] == b[i_tor]
        assert abs(float(a[2]) - float(b[2])) < 1e-12
    assert float(out["fast"][-1][i_enc]) == pytest.approx(lin["theta_l_s"][-1])
    # load_estimate/debug is written as the node publishes it: every debug_every-th sample
    from rosbags.highlevel import AnyReader
    with AnyReader([tmp_path / "fast"], default_typestore=typestore()) as r:
        n = {c.topic: c.msgcount for c in r.connections}
    assert n == {"load_estimate": len(lin["u"]), "load_estimate/bias": len(lin["u"]),
                 "load_estimate/debug": len(lin["u"]) // s.debug_every}


# ------------------------------------------------------------------ anomalies -> exact engine
def _drop_imu2(topic, k, f):
    return None if topic == "/load/imu_2" and k == 333 else f


def _nan_acc(topic, k, f):
    if topic == "/load/imu_1" and k == 400:
        f["acc"] = math.nan
    return f


def _gyro_flagged(topic, k, f):
    if topic == "/load/imu_1" and 100 <= k < 400:
        f["gcov"] = -1.0
    return f


def _wrong_joint(topic, k, f):
    if topic == "/joint_states":
        f["name"] = ["elbow"]
    return f


def _restart(topic, k, f):
    if k >= 900:
        f["t"] -= 800 * 1_000_000                       # stamps jump back 0.8 s (restarted plant)
    return f


@needs_numba
@pytest.mark.parametrize("edit,kw,reason,event", [
    (_drop_imu2, {}, "stamps", "missing_sample"),
    (_nan_acc, {}, "non-finite", "nonfinite_sample"),
    (_gyro_flagged, {}, "gyro", "stream_missing"),
    (_wrong_joint, {}, "names", "bad_joint_names"),
    # offline replay orders by stamp: the restarted run's stamps repeat earlier ones
    (_restart, {}, "strictly increasing", "late_sample"),
    (None, dict(adapt_R=True), "adaptation", None),
])
def test_anomalies_send_the_replay_to_the_exact_engine(tmp_path, lin, edit, kw, reason, event):
    d = cut(lin, 1200)
    bag = write(tmp_path / "b", messages(d, edit))
    fast, exact = both(bag, filter="dkf_ag", **kw)
    assert fast.engine == "exact" and reason in fast.fast_reason, fast.fast_reason
    assert_same(fast, exact, 0.0)
    if event:
        assert event in fast.counts
    with pytest.raises(ValueError, match="fast replay engine does not apply"):
        replay_offline(bag, EstimatorSettings(filter="dkf_ag", **kw), model=MODEL, engine="fast")


@pytest.mark.parametrize("edit", [None, _drop_imu2, _nan_acc, _gyro_flagged, _wrong_joint, _restart])
def test_exact_engine_items_from_columns_equal_rosbags_items(tmp_path, lin, edit):
    """When the fast engine declines, the exact engine still reads columnar: its input items must
    be exactly those rosbags' per-message reader gives (the reference), anomalies included."""
    from flexjoint_estimation.bagreplay import items_from_columns, read_bag
    bag = write(tmp_path / "b", messages(cut(lin, 600), edit))
    s = EstimatorSettings(filter="dkf_ag")
    a = items_from_columns(read_columns(bag, s))
    b = read_bag(bag, s).items
    assert len(a) == len(b) and repr(a) == repr(b)
    ex = replay_offline(bag, s, model=MODEL, engine="exact")
    assert ex.reader == "columnar"


@needs_numba
def test_plant_reset_inside_a_clean_record_is_left_to_the_core(tmp_path, lin):
    """A jump of the motor encoder (plant reset while time runs on) passes every grid check, so
    the compiled pass itself must notice the re-initialisation test firing."""
    d = cut(lin, 1000)
    d["theta_m_s"][600:] += 80.0 * 0.3
    bag = write(tmp_path / "b", messages(d))
    fast, exact = both(bag, filter="kkf_ag")
    assert fast.engine == "exact" and "re-initialisation" in fast.fast_reason
    assert "state_jump" in exact.counts
    assert_same(fast, exact, 0.0)


def test_unknown_engine_and_missing_bag(tmp_path):
    with pytest.raises(ValueError, match="engine"):
        replay_offline(tmp_path, engine="turbo")
    with pytest.raises(ValueError, match="does not exist"):
        replay_offline(tmp_path / "nope")


@pytest.mark.parametrize("reader", ["auto", "rosbags"])
def test_epoch_stamps_survive_both_readers(tmp_path, lin, reader):
    """ros2 bag record stamps are epoch ns (~1.7e18), beyond float64's exact integers."""
    t0 = 1_700_000_000_123_456_789
    bag = write(tmp_path / "b", messages(cut(lin, 300), t0=t0))
    r = replay_offline(bag, EstimatorSettings(filter="kkf_ag"), model=MODEL, engine="exact", reader=reader,
                       out_bag=tmp_path / "o", out_csv=tmp_path / "o.csv")
    want = t0 + 1_000_000 * np.arange(300)
    assert np.array_equal(r.table["t_ns"], want)
    assert np.array_equal(read_estimates_bag(tmp_path / "o")["t_ns"], want)
    rows = [ln.split(",") for ln in (tmp_path / "o.csv").read_text().splitlines()]
    i = rows[0].index("load_encoder")
    enc = np.array([float(x[i]) for x in rows[1:]])
    assert np.isfinite(enc).all() and enc[-1] == pytest.approx(lin["theta_l_s"][299])


def test_both_readers_write_the_same_csv_for_repeated_stamps(tmp_path, lin):
    bag = write(tmp_path / "b", messages(cut(lin, 1200), _restart))
    s = EstimatorSettings(filter="dkf_ag")
    for rd in ("auto", "rosbags"):
        replay_offline(bag, s, model=MODEL, engine="exact", reader=rd, out_csv=tmp_path / f"{rd}.csv")
    assert (tmp_path / "auto.csv").read_text() == (tmp_path / "rosbags.csv").read_text()


@needs_numba
def test_an_unused_odd_topic_does_not_decline_the_fast_engine(tmp_path, lin):
    def odd_cmd(topic, k, f):
        if topic == "/effort_command" and k % 7 == 0:
            f["frame"] = "x" * (k % 5)                  # variable layout on a topic the KKF ignores
        return f
    bag = write(tmp_path / "b", messages(cut(lin, 400), odd_cmd))
    fast, exact = both(bag, filter="kkf_ag")
    assert fast.engine == "fast", fast.fast_reason
    assert_same(fast, exact)
    dk, _ = both(bag, filter="dkf_ag")                 # the DKF needs it: declined, with the reason
    assert dk.engine == "exact" and ("layout" in dk.fast_reason or "length" in dk.fast_reason), dk.fast_reason


@needs_numba
def test_cli_offline_summary_files_and_plot(tmp_path, lin, capsys):
    from flexjoint_estimation.replay import main
    bag = write_foreign_bag(tmp_path / "b", cut(lin, 500), storage="mcap")
    rc = main(["offline", str(bag), "--out", str(tmp_path / "est"), "--plot", str(tmp_path / "est.png"),
               "-p", "filter:=dkf_ag", "-p", "config_overrides:={sensors: {R_a: 0.2}}"])
    out = capsys.readouterr().out
    assert rc == 0 and "500 estimates" in out and "engine fast, columnar reader" in out
    assert (tmp_path / "est.png").stat().st_size > 10_000
    assert len((tmp_path / "est.csv").read_text().splitlines()) == 501
    assert read_estimates_bag(tmp_path / "est")["t_ns"].size == 500
    rc = main(["offline", str(bag), "--out", str(tmp_path / "est2"), "--no-csv", "-p", "adapt_R:=true"])
    out = capsys.readouterr().out
    assert rc == 0 and "engine exact, columnar reader (fast path declined: covariance adaptation" in out
    assert not (tmp_path / "est2.csv").exists()
    assert main(["offline", str(tmp_path / "missing")]) == 1
    assert "does not exist" in capsys.readouterr().err
    assert main(["offline", str(bag), "--out", str(tmp_path / "est")]) == 1          # refuses to overwrite
    assert "exists" in capsys.readouterr().err
