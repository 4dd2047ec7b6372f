"""ee_estimator_node over DDS (issue 16, "Bad input, on the graph"): the installed node in its own
process, fed by a test publisher with Mode K records (spec 03 §8.1, fixed seeds) on ee/imu and
vision/tcp exactly as the arm plant publishes them (IMU stamp k, vision stamped at capture and sent
D steps later). One node for the module, reset between tests (ee_estimator/reset).

Cases: vision 30 ms late; 5 s of vision lost, then back; duplicate and out-of-order vision stamps;
NaN in the IMU; and the node's estimates against the same ROS-free core run in this process.
Every time in an assertion is a stamp (sim time); the waits are liveness bounds only.
"""
import math

import numpy as np
import pytest
from geometry_msgs.msg import AccelWithCovarianceStamped, PointStamped
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from sensor_msgs.msg import Imu
from std_srvs.srv import Trigger

from flexjoint_estimation.ee.kinematic import from_tcp_path, kinematic_record
from flexjoint_estimation.ee.model import EESettings
from flexjoint_estimation.ee.stream import EEStream, StreamSettings
from flexjoint_ilc.launch import Graph, NodeSpec
from flexjoint_sim import cartesian
from flexjoint_sim import interfaces as ifc
from flexjoint_sim.rosutil import ns_from_stamp, stamp_from_ns

from probe import Probe

pytestmark = pytest.mark.graph

NODE = "/ee_estimator"
DT = 1_000_000
S = EESettings()                     # the records' geometry and noise (spec §8.4), given to the node too
LAG = 50                             # offline_lag_ms at 1 kHz


def record(t_end, seed):
    """S1's move (Mode K), shortened: rest, A -> B, back, rest until t_end."""
    if t_end < 7.0:
        path = cartesian.ch4_p2p(t_go=0.4, t_back=1.8, t_end=t_end)
    else:
        path = cartesian.ch4_p2p(t_end=t_end)
    return kinematic_record(from_tcp_path(path), S, {"kind": "vision", "Nv": 10, "D": 10, "sigma": 1.5e-4}, seed)


REC_SHORT = record(3.2, seed=21)
REC_LONG = record(7.5, seed=22)


def params(rec):
    return {"lever_arm": S.lever_arm.tolist(), "gravity": S.gravity.tolist(), "orientation_source": "parameter",
            "initial_orientation": rec.R0.ravel().tolist(), "offline_lag_ms": float(LAG)}


def stream_cfg():
    return StreamSettings(filter=dict(lever_arm=S.lever_arm, gravity=S.gravity), offline_lag_s=LAG * 1e-3)


@pytest.fixture(scope="module")
def node(tmp_path_factory):
    probe = Probe("ee_graph_probe")
    # R0 is the same for both records (start at rest in A's orientation)
    assert np.array_equal(REC_SHORT.R0, REC_LONG.R0)
    spec = NodeSpec("flexjoint_estimation", "ee_estimator_node", params(REC_SHORT))
    try:
        with Graph([spec], tmp_path_factory.mktemp("ee_graph")) as g:
            probe.listen(ifc.EE_ODOM, Odometry)
            probe.listen(ifc.EE_ODOM_OFFLINE, Odometry)
            probe.listen(ifc.EE_ACCEL, AccelWithCovarianceStamped)
            pi, pv = probe.publisher(ifc.EE_IMU, Imu), probe.publisher(ifc.VISION, PointStamped)
            reset = probe.client(Trigger, ifc.EE_ESTIMATOR_RESET)
            probe.wait(lambda: NODE in probe.diag and pi.get_subscription_count() > 0
                       and pv.get_subscription_count() > 0, what="ee_estimator up")
            yield g, probe, pi, pv, reset
            g.check_alive()
    finally:
        probe.close()


class Run:
    """One record played to the node; its outputs by step."""

    def __init__(self, node, rec, vision, t0_ns, nan_steps=()):
        g, self.probe, pi, pv, reset = node
        probe = self.probe
        assert probe.call(reset, Trigger.Request()).success
        for t in (ifc.EE_ODOM, ifc.EE_ODOM_OFFLINE, ifc.EE_ACCEL):
            probe.inbox[t].clear()
        self.counts0 = dict(probe.diag.get(NODE, {}))
        self.rec, self.t0 = rec, t0_ns
        by_arrival = {}
        for j, a, z in vision:
            by_arrival.setdefault(int(a), []).append((int(j), np.asarray(z, float)))
        odom = probe.inbox[ifc.EE_ODOM]
        imu = Imu()
        imu.header.frame_id = "ee_imu"
        vis = PointStamped()
        vis.header.frame_id = "world"
        for k in range(rec.T):
            imu.header.stamp = stamp_from_ns(t0_ns + k * DT)
            w, f = rec.gyro[k], rec.accel[k]
            if k in nan_steps:
                w = (math.nan, 0.0, 0.0)
            imu.angular_velocity.x, imu.angular_velocity.y, imu.angular_velocity.z = map(float, w)
            imu.linear_acceleration.x, imu.linear_acceleration.y, imu.linear_acceleration.z = map(float, f)
            pi.publish(imu)
            for j, z in by_arrival.get(k, ()):
                vis.header.stamp = stamp_from_ns(t0_ns + j * DT)
                vis.point.x, vis.point.y, vis.point.z = map(float, z)
                pv.publish(vis)
            if k % 25 == 0:
                # bounded lead over the node (its queue never overflows); before its first output
                # (rate measured, first vision) nothing to wait for
                probe.ex.spin_once(timeout_sec=0.0)
                if k > 300:
                    probe.wait(lambda: odom and ns_from_stamp(odom[-1].header.stamp) >= t0_ns + (k - 200) * DT,
                               what=f"ee_estimator output up to step {k - 200}")
        end = t0_ns + (rec.T - 1) * DT
        off = probe.inbox[ifc.EE_ODOM_OFFLINE]
        probe.wait(lambda: odom and ns_from_stamp(odom[-1].header.stamp) >= end, what="the last output")
        probe.wait(lambda: off and ns_from_stamp(off[-1].header.stamp) >= end - LAG * DT,
                   what="the last off-line output")
        acc = probe.inbox[ifc.EE_ACCEL]
        probe.wait(lambda: acc and ns_from_stamp(acc[-1].header.stamp) >= end, what="the last acceleration")
        # the node's diagnostics (1 s tick) once they account for every output received
        probe.wait(lambda: int(probe.diag.get(NODE, {}).get("outputs", -1)) == len(odom),
                   what="ee_estimator diagnostics of the whole run")
        g.check_alive()
        self.rt = self._table(odom)
        self.off = self._table(probe.inbox[ifc.EE_ODOM_OFFLINE])
        self.acc = {(ns_from_stamp(m.header.stamp) - self.t0) // DT: m for m in acc}

    def _table(self, msgs):
        k = np.array([(ns_from_stamp(m.header.stamp) - self.t0) // DT for m in msgs])
        p = np.array([[m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z] for m in msgs])
        var_p = np.array([m.pose.covariance[0] + m.pose.covariance[7] + m.pose.covariance[14] for m in msgs])
        return {"k": k, "p": p, "var_p": var_p}

    def count(self, kind):
        """Diagnostic count of this run (the counts are cumulative over the module's runs)."""
        key = f"count.{kind}"
        return int(self.probe.diag[NODE].get(key, 0)) - int(self.counts0.get(key, 0))

    def err(self):
        return np.linalg.norm(self.rt["p"] - self.rec.truth.p_tcp[self.rt["k"]], axis=1)


def clean(rec, first=100):
    """The record's vision samples from the one stamped at step `first` (every run and its
    reference start there: the node measures the IMU period over its first 50 samples first)."""
    return [(j, a, z) for j, a, z in zip(rec.pos_stamp, rec.pos_arrival, rec.pos) if j >= first]


def in_process(rec, vision, nan_steps=()):
    """The ROS-free core fed the same messages in the publisher's order: {k: Output}."""
    st = EEStream(stream_cfg(), lambda t: rec.R0)
    by_arrival = {}
    for j, a, z in vision:
        by_arrival.setdefault(int(a), []).append((int(j), z))
    out = {}
    for k in range(rec.T):
        w = (math.nan, 0.0, 0.0) if k in nan_steps else rec.gyro[k]
        for o in st.imu(k * DT, w, rec.accel[k]):
            out[o.k] = o
        for j, z in by_arrival.get(k, ()):
            st.vision(j * DT, z)
    return out


def rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def one_per_step(table, rec):
    k = table["k"]
    assert (np.diff(k) == 1).all() and k[-1] == rec.T - 1, "one output per IMU step, none missing"
    assert np.isfinite(table["p"]).all() and np.isfinite(table["var_p"]).all()


def test_live_estimates_equal_the_offline_core(node):
    """Clean data against the core run here on the same messages (same kernels, float64 carried
    exactly by the ROS doubles; 1e-12 m is a few ulps of the ~1 m positions).
    * odom_offline, which does not depend on when within the 50 ms lag a sample arrived (the
      recomputed estimate of k - 50 holds every sample captured by then): equal to 1e-12, always.
    * odom (real time) depends on the cross-topic order in which the node took IMU and vision
      messages (DDS and the executor do not order two topics). The node's diagnostics say it: the
      steps between a sample's stamp and the IMU sample it was fused after (min, max). When both
      are the publisher's 10, the order was the reference's: equal to 1e-12. Otherwise each
      sample fused at another step than in the reference shifts the output by at most its own
      correction, |L nu| <= |nu| (the position gain is at most one: Z <= M), and |nu| <= 6 sigma_nu
      with sigma_nu^2 = tr(P_pp) + tr(V); at most ceil(spread / N_v) + 1 samples (N_v = 10 steps
      apart) are in that state at any step: that bound, from the reference's largest P_pp."""
    rec = REC_SHORT
    r = Run(node, rec, clean(rec), 10**9)
    ref = in_process(rec, clean(rec))
    one_per_step(r.rt, rec)
    ks = r.rt["k"]
    assert ks[0] == min(ref)
    p_ref = np.array([ref[k].rt.p_tcp for k in ks])
    d = np.linalg.norm(r.rt["p"] - p_ref, axis=1)
    dg = r.probe.diag[NODE]
    lo, hi = int(dg["vision_delay_steps_min"]), int(dg["vision_delay_steps_max"])
    if lo == hi == 10:
        bound = 1e-12
    else:
        sig = np.sqrt(max(ref[k].rt.var_p for k in ks) + np.trace(S.position_cov))
        bound = (math.ceil((hi - lo) / 10) + 1) * 6 * sig
    print(f"\nreal time: fused {lo}..{hi} steps after the stamp; {int((d == 0).sum())}/{len(d)} steps "
          f"bit-equal, max |dp| {d.max():.3g} m (bound {bound:.3g} m)")
    assert d.max() <= bound
    ko = r.off["k"]
    po_ref = np.array([ref[k + LAG].offline.p_tcp for k in ko])
    print(f"off-line: steps {ko[0]}..{ko[-1]} ({len(ko)}), expected {ks[0] - 11}..{rec.T - LAG - 1}")
    assert len(ko) == rec.T - LAG - ks[0] + 11 and (ko == np.arange(ks[0] - 11, rec.T - LAG)).all()
    assert np.abs(r.off["p"] - po_ref).max() <= 1e-12              # order-independent: always bit-equal
    assert r.count("vision_stale") == r.count("vision_duplicate") == r.count("imu_nonfinite") == 0
    # the delay is measured from the stamps at the node: the publisher's 10 ms when taken in its order
    assert lo <= float(dg["vision_delay_ms_median"]) <= hi and (lo != hi or lo == 10)
    assert float(r.probe.diag[NODE]["imu_rate_hz"]) == pytest.approx(1000.0, abs=1e-6)
    # spec 03 §9.2: the estimate's own frame, not the URDF's tcp
    assert {m.child_frame_id for m in r.probe.inbox[ifc.EE_ODOM]} == {"tcp_est"}
    # ee/mdkkf/accel, one per output, world axes. The angular acceleration in the IMU axes is the
    # gyro's alone (order-independent): R^T alpha, with R^ from the same step's odometry, equal at
    # every step. The TCP's linear acceleration and the covariance depend on R^ too: equal where
    # the real-time state is
    from scipy.spatial.transform import Rotation
    assert sorted(r.acc) == list(ks)
    vec = lambda v: np.array([v.x, v.y, v.z])                         # noqa: E731
    quat = {(ns_from_stamp(m.header.stamp) - r.t0) // DT: m.pose.pose.orientation for m in r.probe.inbox[ifc.EE_ODOM]}
    for k, dk in zip(ks, d):
        m, e = r.acc[k], ref[k].rt
        assert m.header.frame_id == "world"
        q = quat[k]
        Rn = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
        Rr = Rotation.from_quat(e.quat).as_matrix()
        a_b = Rr.T @ e.alpha
        np.testing.assert_allclose(Rn.T @ vec(m.accel.accel.angular), a_b, rtol=0, atol=1e-12 * (1 + np.abs(a_b).max()))
        if dk == 0:
            np.testing.assert_allclose(vec(m.accel.accel.angular), e.alpha, rtol=0, atol=0)
            np.testing.assert_allclose(vec(m.accel.accel.linear), e.a_tcp, rtol=0, atol=1e-12)
            np.testing.assert_allclose(np.asarray(m.accel.covariance).reshape(6, 6), e.accel6_cov, rtol=1e-12, atol=0)


def test_output_qos_parameter(node, tmp_path):
    """output_qos: the default writer is reliable + transient-local (recorders get every sample);
    sensor_data gives §9.4's best-effort writer. Read from the graph (DDS endpoint info)."""
    probe = node[1]
    extra = NodeSpec("flexjoint_estimation", "ee_estimator_node",
                     {**params(REC_SHORT), "output_qos": "sensor_data", "child_frame_id": "tool_est"},
                     name="ee_estimator_be")

    def writers():
        return {i.node_name: i.qos_profile for i in probe.node.get_publishers_info_by_topic(ifc.EE_ODOM)}

    with Graph([extra], tmp_path) as g:
        probe.wait(lambda: {"ee_estimator", "ee_estimator_be"} <= set(writers()), what="both odometry writers")
        w = writers()
        g.check_alive()
    assert w["ee_estimator"].reliability == ReliabilityPolicy.RELIABLE
    assert w["ee_estimator"].durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert w["ee_estimator_be"].reliability == ReliabilityPolicy.BEST_EFFORT
    assert w["ee_estimator_be"].durability == DurabilityPolicy.VOLATILE


def test_vision_30_ms_late(node):
    """All samples 30 ms after their stamp: measured (diagnostics), reported late, every one fused
    at its stamp; the real-time covariance is larger than with 10 ms (it coasts 30 ms) and the
    error stays within 2x the 10 ms one; the off-line output is the 10 ms one's."""
    rec = REC_SHORT
    vis = [(j, j + 30, z) for j, _, z in clean(rec) if j + 30 < rec.T]
    r = Run(node, rec, vis, 20 * 10**9)
    one_per_step(r.rt, rec)
    d = r.probe.diag[NODE]
    assert r.count("vision_late") >= 1 and r.count("vision_stale") == 0
    # 30 ms, measured from the stamps (1 ms more or less per IMU message taken out of the
    # publisher's order: the node reports the range it saw)
    lo, hi = int(d["vision_delay_steps_min"]), int(d["vision_delay_steps_max"])
    assert lo <= float(d["vision_delay_ms_median"]) <= hi
    if lo == hi:
        assert lo == 30 and float(d["vision_delay_ms_median"]) == pytest.approx(30.0, abs=1e-6)
    ref = in_process(rec, clean(rec))                                # 10 ms
    ks = r.rt["k"][r.rt["k"] >= 200]
    i = np.searchsorted(r.rt["k"], ks)
    var10 = np.array([ref[k].rt.var_p for k in ks])
    assert np.mean(r.rt["var_p"][i]) > 1.2 * np.mean(var10)
    e10 = np.linalg.norm(np.array([ref[k].rt.p_tcp for k in ks]) - rec.truth.p_tcp[ks], axis=1)
    assert rms(r.err()[i]) < 2.0 * rms(e10)
    ko = r.off["k"][r.off["k"] >= 200]
    j = np.searchsorted(r.off["k"], ko)
    np.testing.assert_allclose(r.off["p"][j], np.array([ref[k + LAG].offline.p_tcp for k in ko]), rtol=0, atol=1e-9)


def test_five_seconds_without_vision_then_back(node):
    """No vision stamped in [1, 6) s: diagnostics say lost and back; the real-time position
    variance grows at every step of the coast; 1 s (of stamps) after vision returns the error is
    back at the clean run's level."""
    rec = REC_LONG
    vis = [(j, a, z) for j, a, z in clean(rec) if not 1000 <= j < 6000]
    r = Run(node, rec, vis, 40 * 10**9)
    one_per_step(r.rt, rec)
    assert r.count("vision_lost") == 1 and r.count("vision_back") == 1
    k, var = r.rt["k"], r.rt["var_p"]
    # the last sample before the gap (stamped 0.99 s) arrives at 1.0 s and enters the output of the
    # next IMU step; the first after it (6.0 s) arrives at 6.01 s. The node took them after the IMU
    # sample lo..hi steps after their stamps (its diagnostics: the cross-topic order it saw)
    dg = r.probe.diag[NODE]
    lo, hi = int(dg["vision_delay_steps_min"]), int(dg["vision_delay_steps_max"])
    coast = (k >= 991 + max(hi, 10)) & (k <= 6000 + min(lo, 10))
    assert (np.diff(var[coast]) > 0).all()
    assert var[coast][-1] > 1e3 * var[(k >= 500) & (k < 1000)].mean()
    ref = in_process(rec, clean(rec))
    e = r.err()
    e_clean = np.linalg.norm(np.array([ref[x].rt.p_tcp for x in k]) - rec.truth.p_tcp[k], axis=1)
    assert e[k == 6000][0] > 20 * rms(e_clean[coast])     # it did coast on the IMU alone
    back = k >= 7011                                      # 1 s after vision is back
    print(f"\ncoast end error {e[k == 6000][0] * 1e3:.3f} mm; 1 s after vision: RMS {rms(e[back]) * 1e3:.4f} mm "
          f"(clean {rms(e_clean[back]) * 1e3:.4f} mm)")
    assert rms(e[back]) < 1.5 * rms(e_clean[back])


def test_duplicate_and_out_of_order_vision(node):
    """Every 7th sample again 3 ms later with another value (counted, never fused), every 13th
    delivered after the next one (fused at its stamp): the off-line output equals the clean one;
    the real-time error stays at the clean level."""
    rec = REC_SHORT
    base = clean(rec)
    vis = list(base)
    # (a copy that arrives before its original is the one fused: first come wins, so the copies are
    # of samples that are not delayed)
    dups = [(j, a + 3, np.asarray(z) + 0.01) for i, (j, a, z) in enumerate(base)
            if i % 7 == 3 and i % 13 != 0 and a + 3 < rec.T]
    assert dups[0][0] > base[0][0]                        # never the start sample
    swapped = 0
    for i in range(13, len(vis) - 1, 13):
        (j0, _, z0), (_, a1, _) = vis[i], vis[i + 1]
        vis[i] = (j0, a1 + 1, z0) if a1 + 1 < rec.T else vis[i]
        swapped += int(a1 + 1 < rec.T)
    r = Run(node, rec, vis + dups, 60 * 10**9)
    one_per_step(r.rt, rec)
    n_dup = len(dups)
    assert r.count("vision_duplicate") == n_dup and n_dup > 20
    assert r.count("vision_out_of_order") == swapped and swapped > 10
    ref = in_process(rec, base)
    ko = r.off["k"]
    np.testing.assert_allclose(r.off["p"], np.array([ref[k + LAG].offline.p_tcp for k in ko]), rtol=0, atol=1e-9)
    ks = r.rt["k"]
    e_clean = np.linalg.norm(np.array([ref[k].rt.p_tcp for k in ks]) - rec.truth.p_tcp[ks], axis=1)
    assert rms(r.err()) < 1.2 * rms(e_clean)


def test_nan_in_the_imu(node):
    """Isolated NaN samples and a burst of 5: each refused and counted, the step filled from the
    previous sample, the filter state never NaN, one output per step, the error at the clean level
    (and, after the burst, within 1 s)."""
    rec = REC_SHORT
    nan_steps = {700, 1300, 1301, 2500} | set(range(1900, 1905))
    r = Run(node, rec, clean(rec), 80 * 10**9, nan_steps=nan_steps)
    one_per_step(r.rt, rec)
    assert r.count("imu_nonfinite") == len(nan_steps)
    assert r.count("imu_gap") >= 1 and r.count("imu_gap_restart") == 0
    ref = in_process(rec, clean(rec))
    ks = r.rt["k"]
    e_clean = np.linalg.norm(np.array([ref[k].rt.p_tcp for k in ks]) - rec.truth.p_tcp[ks], axis=1)
    e = r.err()
    assert rms(e) < 1.05 * rms(e_clean)
    after = ks >= 1905 + 1000
    assert rms(e[after]) < 1.05 * rms(e_clean[after])
    before = ks < 700
    np.testing.assert_array_equal(r.rt["p"][before], np.array([ref[k].rt.p_tcp for k in ks[before]]))
