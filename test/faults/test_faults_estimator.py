"""Fault catalogue, estimator rows (issue 11 item 7, issue 12 rows; docs/faults.md "Estimator").

ROS-free rows drive the node's own per-sample core (pipeline.EstimatorCore, what the node and the
replays run); the parameter rows start the installed node (start-up) or build it in process
(run-time changes), each in its own ROS domain. Bounded: about 10 s together.
"""
import math
import os
import subprocess
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "estimation"))
from _est_synth import kinematic_motion  # noqa: E402

from flexjoint_estimation.pipeline import EstimatorCore, EstimatorSettings, ModelInfo  # noqa: E402

MODEL = ModelInfo(N=80.0, R_a=0.2, Ts=1e-3,
                  nominal=dict(J_m=5.313e-4, J_l=6.8, k_j=31000.0, d_j=47.0, d_m=1.114e-3, d_l=0.0, N=80.0),
                  gyro_range=2.6179938779914944, accel_range=29.43)
T0 = 5 * 10**9
G = 9.81


@pytest.fixture(scope="module")
def kin():
    return kinematic_motion(T_s=2.5, seed=5)


def feed(core, kin, gyro=None, enc=None, js_t=None):
    """Push every sample; gyro/enc/js_t: {k: replacement} for the gyro, the encoder position
    (load side) and the joint_states stamp of sample k."""
    out = []
    for k in range(len(kin["t"])):
        t = T0 + k * 1_000_000
        th = (enc or {}).get(k, kin["theta_m_s"][k] / 80.0)
        out += core.push("js", (js_t or {}).get(k, t), (("joint1",), [th], [0.0]))
        a = kin["acc_s"][k]
        out += core.push("imu1", t, ((gyro or {}).get(k, kin["gyro_s"][k]), True, a * 0.2 + G))
        out += core.push("imu2", t, a * 0.2 - G)
    return out + core.flush()


@pytest.mark.parametrize("what", ["gyro", "enc"])
def test_input_outside_sensor_range_is_rejected_and_counted(kin, what):
    core = EstimatorCore(EstimatorSettings(), MODEL)
    est = feed(core, kin, **{what: {1200: 1e300}})
    th = np.array([e.theta_l for e in est])
    assert core.counts["out_of_range"] == 1 and len(est) == len(kin["t"])
    assert np.all(np.isfinite(th)) and np.max(np.abs(th)) < 1.0      # today: 3.7e296 published
    assert est[1200].coasted


def test_estimate_is_range_checked_before_publishing(kin):
    core = EstimatorCore(EstimatorSettings(estimate_range_rad=1e-4), MODEL)   # the torsion exceeds it
    est = feed(core, kin)
    assert core.counts["estimate_out_of_range"] >= 1 and len(est) < len(kin["t"])
    assert all(abs(e.theta_l - kin["theta_m_s"][(e.t_ns - T0) // 1_000_000] / 80) <= 1e-4 for e in est)


def test_single_far_future_stamp_is_discarded_not_adopted(kin):
    core = EstimatorCore(EstimatorSettings(), MODEL)
    est = feed(core, kin, js_t={1000: T0 + 1000 * 10**9})               # one stamp 1000 s ahead
    assert core.counts["future_stamp"] == 1 and "time_forward" not in core.counts
    assert {e.mode for e in est} == {"kkf_ag"}                          # today: torsion until reset
    assert len(est) == len(kin["t"]) - 1


def test_a_real_jump_forward_is_adopted_after_three_samples(kin):
    core = EstimatorCore(EstimatorSettings(), MODEL)
    n = len(kin["t"])
    est = feed(core, kin, js_t={k: T0 + 10**12 + k * 1_000_000 for k in range(1500, n)})
    assert core.counts.get("time_forward") == 1
    assert est[-1].t_ns == T0 + 10**12 + (n - 1) * 1_000_000


@pytest.mark.parametrize("bad", [dict(beta=-1.0), dict(R="-1,-1"), dict(R11_prior=math.nan),
                                 dict(filter="dkf_ag", Q="1,2"), dict(N_R=0.5)])
def test_bad_parameters_are_refused_by_the_core(bad):
    with pytest.raises(ValueError) as e:
        EstimatorCore(EstimatorSettings(**bad), MODEL)
    assert next(iter(bad)) in str(e.value) or "refused" in str(e.value)


@pytest.fixture(scope="module")
def ros_env():
    from flexjoint_ilc.launch import find_install, sourced_env
    try:
        inst = find_install()
    except FileNotFoundError as e:
        pytest.skip(str(e))
    env = sourced_env(inst)
    # the session's private domain (test/faults/conftest.py)
    env.update(ROS_DOMAIN_ID=os.environ["ROS_DOMAIN_ID"], ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    return inst, env


@pytest.mark.parametrize("param", ["beta:=-1.0", "R:=-1,-1"])
def test_node_refuses_bad_parameters_at_start_up(ros_env, param):
    inst, env = ros_env
    exe = inst / "flexjoint_estimation" / "lib" / "flexjoint_estimation" / "estimator_node"
    p = subprocess.run([str(exe), "--ros-args", "-p", param], env=env, capture_output=True, text=True,
                       timeout=60)
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode == 2, p.stderr
    assert len(lines) == 1 and "configuration error" in lines[0] and param.split(":=")[0] in lines[0]
    assert "Traceback" not in p.stderr


def test_node_applies_or_refuses_run_time_changes(ros_env):
    import rclpy
    from rclpy.parameter import Parameter
    from std_msgs.msg import Header

    from flexjoint_estimation.estimator_node import EstimatorNode
    _, env = ros_env
    rclpy.init(domain_id=int(env["ROS_DOMAIN_ID"]))
    try:
        node = EstimatorNode()
        r = node.set_parameters([Parameter("beta", value=-1.0)])[0]
        assert not r.successful and "beta" in r.reason and node.settings.beta == 1.0
        r = node.set_parameters([Parameter("gyro_topic", value="load/gyro")])[0]
        assert not r.successful and "read-only" in r.reason
        r = node.set_parameters([Parameter("filter", value="dkf_ag")])[0]
        assert r.successful and node.settings.filter == "kkf_ag"    # not yet: between samples
        h = Header()
        h.stamp.sec = 5
        node._push("js", type("M", (), {"header": h})(), (("joint1",), [0.0], [0.0]))
        assert node.settings.filter == "dkf_ag" and node.core.primary == "dkf_ag"
        node.destroy_node()
    finally:
        rclpy.shutdown()
