"""In-process twin of the arm's learning graph (DESIGN principle 4): FlexibleArm + the controller
node's core in one loop, in the controller node's order (sense, command, step), the motor angles
passed in the JointState's load-side scale and scaled back as plant_node -> controller_node do.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flexjoint_control.baseline import BaselineController, PIDGains
from flexjoint_control.nominal import nominal_for_robot
from flexjoint_estimation.arm.estimator import ArmRecord
from flexjoint_sim import fanuc

from ..trainer import Plan
from .record import ArmIterationRecord

SCHEMA_VERSION = 1


@dataclass
class ArmTwinSetup:
    config_overrides: dict = field(default_factory=dict)     # plant YAML overrides (true robot)
    nominal_scale: dict = field(default_factory=dict)        # controller / learner nominal model factors
    nominal_scale_text: str = ""
    gains: PIDGains | None = None                            # None: the arm's default (spec 05 B.5 rule)
    feedforward: str = "exact"


class ArmTwin:
    def __init__(self, setup: ArmTwinSetup | None = None):
        self.s = setup or ArmTwinSetup()
        self.cfg = fanuc.load_config(overrides=self.s.config_overrides or None)
        rn = nominal_for_robot("fanuc_m16ib", None, self.s.nominal_scale)     # as controller_node does
        self.gains = self.s.gains or rn.gains
        self.ctrl = BaselineController(rn.nominal, self.gains, rn.Ts, rn.torque_limit, self.s.feedforward)
        self.arm = fanuc.FlexibleArm(self.cfg, seed=0)
        self.N_plant = np.asarray(self.cfg.drive.N, float)
        self.N_ctrl = np.asarray(rn.nominal.N, float)
        self.joint_names = list(self.cfg.joint_names)
        self.Ts = rn.Ts

    def run_iteration(self, k: int, seed: int, desired: np.ndarray, plan: Plan,
                      meta_extra: dict | None = None) -> ArmIterationRecord:
        Ns, n = desired.shape
        self.ctrl.load_plan(plan.positions, plan.effort)
        self.ctrl.reset()
        m = self.arm.reset(q_l=desired[0], seed=seed)
        cols = {c: np.empty((Ns, n)) for c in ("q_m", "dq_m", "tau_m", "u", "q_l", "dq_l", "ddq_l")}
        f_a, w_g, tcp = np.empty((Ns, 3)), np.empty((Ns, 3)), np.empty((Ns, 3))
        for j in range(Ns):
            tr = m.truth
            cols["q_m"][j], cols["dq_m"][j], cols["tau_m"][j] = m.q_m, m.dq_m, m.tau_m
            f_a[j], w_g[j], tcp[j] = m.imu_accel, m.imu_gyro, tr.tcp_position
            cols["q_l"][j], cols["dq_l"][j], cols["ddq_l"][j] = tr.q_l, tr.dq_l, tr.ddq_l
            # joint_states carry q_m / N; the controller node multiplies by its nominal N
            u = self.ctrl.step(j, m.q_m_load * self.N_ctrl, m.dq_m_load * self.N_ctrl).u
            cols["u"][j] = u
            m = self.arm.step(u)
        if self.arm.tripped:
            raise RuntimeError(f"iteration {k} (seed {seed}): the arm tripped (over-speed); plan not safe")
        meta = {"schema_version": SCHEMA_VERSION, "iteration_k": k, "Ts": self.Ts, "N_s": Ns, "n_joints": n,
                "joint_names": self.joint_names, "robot": "fanuc_m16ib", "source": "twin",
                "nominal_scale": self.s.nominal_scale_text, "plant_seed": seed,
                "learner_state": plan.learner_state, "plan_digest": plan.digest(), **(meta_extra or {})}
        sensors = ArmRecord(cols["q_m"], cols["dq_m"], cols["tau_m"], None, f_a, w_g)
        truth = {"q_l": cols["q_l"], "dq_l": cols["dq_l"], "ddq_l": cols["ddq_l"], "tcp": tcp}
        return ArmIterationRecord(meta, desired, plan.positions, plan.effort, cols["u"], sensors, truth,
                                  f"twin/iter_{k:03d}")
