"""The end-effector estimator node's parameters (ROS-free, no compiled kernels): every parameter
with its default, range and check (flexjoint_sim.paramspec.Spec), and the node's usage text, so
that `ee_estimator_node --help` is answered without importing the node (issue 19).

ee_estimator_node.py declares these on the node; the defaults are EESettings' (ee/settings.py).
"""
from __future__ import annotations

import numpy as np

from flexjoint_sim.cliutil import module_doc
from flexjoint_sim.paramspec import Spec

from .ee.settings import EESettings

_D = EESettings()


def _rotation_check(v) -> str:
    R = np.asarray(v, float).reshape(3, 3)
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) <= 0:
        return "must be a rotation matrix (9 row-major values)"
    return ""


def _cov_check(v) -> str:
    try:
        EESettings(gyro_cov=np.asarray(v, float))
    except ValueError as e:
        return str(e).replace("gyro_cov", "covariance")
    return ""


SPECS = {s.name: s for s in (
    Spec("config_file", "", "arm model YAML for the lever arm, gravity and the encoder kinematics "
         "(empty: the packaged fanuc_m16ib.yaml)", read_only=True),
    Spec("lever_arm", [0.0, 0.0, 0.0], "r^b_TCP/wr, TCP from the IMU point in IMU axes (m; default: the model YAML)",
         length=3, lo=-5.0, hi=5.0, read_only=True),
    Spec("gravity", [0.0, 0.0, -9.81], "g^s, world (m/s^2; default: the model YAML)", length=3, lo=-20.0, hi=20.0,
         read_only=True),
    Spec("gyro_cov", _D.gyro_cov.ravel().tolist(), "Sigma_w per sample (rad/s)^2, 9 row-major",
         length=9, check=_cov_check, read_only=True),
    Spec("accel_cov", _D.accel_cov.ravel().tolist(), "Sigma_f per sample (m/s^2)^2, 9 row-major",
         length=9, check=_cov_check, read_only=True),
    Spec("position_cov", _D.position_cov.ravel().tolist(), "V of the vision sample (m^2), 9 row-major",
         length=9, check=_cov_check, read_only=True),
    Spec("P0_diag", _D.P0_diag.tolist(), "M(0) diagonal [dp, dv, psi] (spec §5.8)", length=9, lo=0.0, lo_open=True,
         hi=1e6, read_only=True),
    Spec("variant", "A", "A: open loop never reset (seed); B: reset after each correction (§5.11)",
         choices=("A", "B"), read_only=True),
    Spec("horizon_ms", 200.0, "oldest vision sample (stamp age) still fused", lo=1.0, hi=5000.0, read_only=True),
    Spec("offline_lag_ms", 50.0, "ee/mdkkf/odom_offline: the recomputed estimate this far back (0: off; "
         "< horizon_ms)", lo=0.0, hi=5000.0, read_only=True),
    Spec("alpha_window_ms", 50.0, "ee/mdkkf/accel: angular acceleration from the gyro difference over this span "
         "(noise falls, lag N/2 grows; < horizon_ms)", lo=0.001, hi=1000.0, read_only=True),
    Spec("rate_samples", 50, "IMU stamps the period is measured from", lo=3, hi=100000, read_only=True),
    Spec("stamp_tolerance", 0.25, "how far (IMU periods) a stamp may sit off the IMU grid", lo=0.0, hi=0.5,
         hi_open=True, read_only=True),
    Spec("max_imu_gap_ms", 20.0, "IMU gaps up to this long are filled with the previous sample; longer: restart",
         lo=0.0, hi=10000.0, read_only=True),
    Spec("vision_timeout_ms", 100.0, "no vision stamped within this long: 'vision_lost' (coasting)", lo=1.0,
         hi=1e6, read_only=True),
    Spec("vision_delay_warn_ms", 20.0, "a vision sample later than this is reported 'vision_late' (still fused)",
         lo=0.0, hi=1e6, read_only=True),
    Spec("orientation_source", "joint_states", "initial orientation: encoder FK at rest, or initial_orientation",
         choices=("joint_states", "parameter"), read_only=True),
    Spec("initial_orientation", [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], "R0, IMU axes -> world, 9 row-major "
         "(orientation_source: parameter)", length=9, check=_rotation_check, read_only=True),
    Spec("rest_gyro_max", 0.05, "start only at rest: |mean gyro| below this (rad/s)", lo=0.0, lo_open=True, hi=10.0,
         read_only=True),
    Spec("rest_accel_tol", 0.3, "start only at rest: | |mean f| - |g| | below this (m/s^2)", lo=0.0, lo_open=True,
         hi=20.0, read_only=True),
    Spec("imu_frame", "ee_imu", "frame_id the IMU samples must carry ('' : any)", read_only=True),
    Spec("vision_frame", "world", "frame_id the vision samples must carry ('' : any)", read_only=True),
    # spec 03 §9.2: the estimate is its own frame, so a relay of the odometry to TF cannot fight
    # robot_state_publisher's world -> ... -> tcp (the URDF link)
    Spec("child_frame_id", "tcp_est", "child_frame_id of the odometry: the estimated TCP", read_only=True,
         check=lambda v: "" if v.strip() and v.strip() == v else "must be a non-empty frame name"),
    # spec 03 §9.4 asks sensor-data QoS for the 1 kHz outputs; a reliable writer serves best-effort
    # readers too (DDS request/offered rule), and a recorder subscribing reliable gets every sample
    Spec("output_qos", "reliable", "QoS of the outputs: reliable (transient-local, depth 5000: every reader, "
         "recorders get every sample) or sensor_data (best effort, depth 100: best-effort readers only)",
         choices=("reliable", "sensor_data"), read_only=True),
)}


def usage() -> str:
    rows = [f"  {s.name} (default {s.default!r}{', ' + s.doc_range() if s.doc_range() else ''}): {s.description}"
            for s in SPECS.values()]
    return (module_doc("flexjoint_estimation.ee_estimator_node")
            + "\nusage: ros2 run flexjoint_estimation ee_estimator_node [--ros-args -p name:=value ...]\n\n"
            "parameters (all read at start-up):\n" + "\n".join(rows) + "\n")


def help_requested(args=None) -> bool:
    """`-h` / `--help` among the node's own arguments (args as rclpy.init takes them: args[0] is the
    program; nothing after `--ros-args` is ours): print the usage and return True."""
    import sys
    argv = list(sys.argv if args is None else args)[1:]
    own = argv[:argv.index("--ros-args")] if "--ros-args" in argv else argv
    if "-h" in own or "--help" in own:
        print(usage())
        return True
    return False
