"""Controller-side robot nominal: the model layer's nominal model plus the default P-PI gains.

The model itself (parameters, scaling, the ``nominal_scale`` parser) is flexjoint_sim.model.nominal;
this module adds the gains a controller starts from: the seed's testbed gains for the single joint,
the spec 05 B.5 rule for the FANUC M-16iB/20.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexjoint_sim.model.nominal import NominalJoints, robot_model
from flexjoint_sim.model.twomass import rigid_equivalent

from .baseline import PIDGains


@dataclass(frozen=True)
class RobotNominal:
    nominal: NominalJoints
    joint_names: tuple
    Ts: float
    torque_limit: np.ndarray
    gains: PIDGains = PIDGains()


def b5_gains(nom: NominalJoints) -> PIDGains:
    """Spec 05 B.5 default rule per joint (project choice; the seed gives no M-16iB gains):
    w_v = 2 w_ar, K_v = J_n w_v, K_p = w_v / 6, K_i = K_v w_v / 50, J_n = M_m + M_n / N^2."""
    w_v = 2.0 * np.sqrt(nom.kj / nom.Jl)
    Jn, _ = rigid_equivalent(nom)
    kv = Jn * w_v
    return PIDGains(kp=w_v / 6.0, kv=kv, ki=kv * w_v / 50.0)


def nominal_for_robot(robot: str = "single_joint", config_file: str | None = None,
                      scale: dict | None = None) -> RobotNominal:
    m = robot_model(robot, config_file, scale)
    gains = b5_gains(m.nominal) if robot == "fanuc_m16ib" else PIDGains()
    return RobotNominal(m.nominal, m.joint_names, m.Ts, m.torque_limit, gains)
