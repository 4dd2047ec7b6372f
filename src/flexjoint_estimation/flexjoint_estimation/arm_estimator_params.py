"""Parameters of `estimator_node` with robot:=fanuc_m16ib (ROS-free, no compiled kernels): each with
its default, range and check (flexjoint_sim.paramspec.Spec). The defaults are ArmSettings' and
ArmStreamSettings' (arm/estimator.py, arm/stream.py); arm_estimator_node.py declares them."""
from __future__ import annotations

from flexjoint_sim.paramspec import Spec

from .arm.estimator import ArmSettings
from .arm.stages import STAGE_A_FRICTION
from .arm.stream import ArmStreamSettings

_A = ArmSettings()
_S = ArmStreamSettings()

ROBOTS = ("single_joint", "fanuc_m16ib")


def _frame(v) -> str:
    return "" if v.strip() and v.strip() == v else "must be a non-empty frame name"


SPECS = {s.name: s for s in (
    Spec("config_file", "", "arm model YAML: drive parameters of (5.3), kinematics of the IMU and the TCP "
         "(empty: the packaged fanuc_m16ib.yaml)", read_only=True),
    Spec("joint_names", [""], "the model's joints in joint_states (default: the model YAML's)", read_only=True),
    Spec("mode", "online", "online: KF with the §8.4 adaptation of Q, R (KKF-Online); online_fix: fixed, "
         "pre-tuned Q, R from covariances_file (KKF-OnlineFix)", choices=("online", "online_fix"), read_only=True),
    Spec("sensor_config", _A.sensor_config, "accel: encoders + tool accelerometer (V1, the seed's); imu: + the "
         "gyroscope for the velocity (V4)", choices=("accel", "imu"), read_only=True),
    Spec("covariances_file", "", "JSON of per-joint Q, R written by `replay offline --robot fanuc_m16ib` (its "
         "Offline EM); needed by mode online_fix, the start values of mode online (empty: spec 04 §8.6's)",
         read_only=True),
    Spec("stage_a_friction", _A.stage_a_friction, "(5.3)'s motor friction term: coulomb (seed) or lugre "
         "(bristle state; runs the numpy engine)", choices=STAGE_A_FRICTION, read_only=True),
    Spec("stage_a_lpf_hz", _A.stage_a_lpf_hz, "low-pass of stage A's tau_J (Hz)", lo=1.0, hi=450.0, read_only=True),
    Spec("lpf_online_hz", _A.lpf_online_hz, "causal low-pass of qd^o, f_a, omega_g (Hz, spec §6.3)", lo=1.0,
         hi=450.0, read_only=True),
    Spec("N_Q", _A.N_Q, "§8.4 averaging length of Q (samples)", lo=1.0, hi=1e7, read_only=True),
    Spec("N_R", _A.N_R, "§8.4 averaging length of R (samples)", lo=1.0, hi=1e7, read_only=True),
    Spec("rate_samples", _S.rate_samples, "joint_states periods the sample time is measured over", lo=3,
         hi=100000, read_only=True),
    Spec("stamp_tolerance", _S.stamp_tolerance, "how far (periods) a stamp may sit off the sample grid", lo=0.0,
         hi=0.5, hi_open=True, read_only=True),
    Spec("max_coast_samples", _S.max_coast, "lost samples predicted across; a longer gap re-initialises", lo=0,
         hi=100000, read_only=True),
    Spec("max_wait_samples", _S.max_wait, "samples joint_states may run ahead of a missing ee/imu part before "
         "the previous IMU sample is held", lo=1, hi=100000, read_only=True),
    Spec("imu_offset_ms", 0.0, "added to the ee/imu stamps before pairing them with joint_states (an IMU "
         "whose stamps lag the encoders; spec 04 §5.5)", lo=-1000.0, hi=1000.0, read_only=True),
    Spec("imu_frame", "ee_imu", "frame_id the ee/imu samples must carry ('' : any)", read_only=True),
    Spec("child_frame_id", "tcp_est", "child_frame_id of load_estimate/tcp: the estimated TCP (not the URDF's "
         "tcp link, so a TF relay cannot fight robot_state_publisher)", check=_frame, read_only=True),
    Spec("output_qos", "reliable", "QoS of the outputs: reliable (transient-local, depth 5000: every reader) or "
         "sensor_data (best effort, depth 100)", choices=("reliable", "sensor_data"), read_only=True),
)}
