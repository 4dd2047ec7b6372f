"""FANUC M-16iB/20 six-joint flexible-joint robot model (ROS-free core).

Seed chapters: Section 2.2.3 (n-joint flexible model, Eqs. 2.24-2.35), Section 2.3.2
(Table 2.2 DH, Eq. 2.38 home), Appendix A (payload Table A.1, IMU Table A.2, CompuGauge A.4.4,
simulator A.5) and Appendix B (friction Table B.1). Spec: 01-plant-models.md §3.4-3.6, §5-§7, §9.

Modules (this package re-exports their public names)
  config     load_config(): YAML (config/fanuc_m16ib.yaml) -> frozen, validated FanucConfig.
  robot      FanucRobot: Pinocchio model from standard DH + payload fused into link 6, frames
             flange/payload/imu/tcp; M_l (CRBA), nle / G (RNEA), FK, TCP Jacobian; dh_transform, fk_dh.
  plant      FlexibleArm truth plant: "flexible" (2.24) with per-joint LuGre (flexjoint_sim.lugre,
             §3.4/§5.1), "rigid" (2.25) or "decoupled_linear" (2.33, d = 0); RK4 sub-steps + exact
             LuGre update (§3.6).
  sensors    motor encoders, IMU, CompuGauge, PSD, ground truth (Measurement, GroundTruth).
  decoupled  decoupled_model(): nominal decoupled form (2.26)-(2.35): Mn at q_h, per-joint A/B,
             transfer functions, resonances and the fictitious disturbances (2.27).

Conventions: joint vectors in the seed DH convention (§6.2); motor quantities motor-side;
world = DH frame 0, z up; f_ext is the wrench [force; moment] (world axes, at the TCP) that the
robot EXERTS ON the environment, entering (2.24a) as +J^T f_ext on the left-hand side.
"""
from .config import DEFAULT_CONFIG, FanucConfig, config_from_dict, load_config
from .decoupled import DecoupledModel, JointTF, decoupled_model
from .plant import FlexibleArm, FlexState
from .robot import FanucRobot, dh_transform, fk_dh
from .sensors import GroundTruth, Measurement

__all__ = [
    "DEFAULT_CONFIG", "load_config", "config_from_dict", "FanucConfig", "FanucRobot",
    "FlexibleArm", "FlexState", "Measurement", "GroundTruth", "DecoupledModel", "JointTF",
    "decoupled_model", "dh_transform", "fk_dh",
]
