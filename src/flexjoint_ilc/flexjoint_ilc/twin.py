"""In-process twin of the learning graph (DESIGN principle 4): the same core objects as the nodes,
wired in one Python loop without DDS. Same seeds, same order of operations, same conversions as
plant_node -> controller_node (motor angle sent in load-side scale and scaled back), so the graph
and the twin agree to rounding; a test checks it.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flexjoint_control.baseline import BaselineController, PIDGains
from flexjoint_control.nominal import nominal_for_robot
from flexjoint_estimation.pipeline import EstimatorCore, EstimatorSettings
from flexjoint_sim import interfaces as ifc
from flexjoint_sim.params import SingleJointConfig
from flexjoint_sim.single_joint import SingleJointPlant

from .bagio import SCHEMA_VERSION, IterationRecord


@dataclass
class TwinSetup:
    sim: SingleJointConfig
    nominal_scale: dict
    gains: PIDGains
    feedforward: str = "exact"
    nominal_scale_text: str = ""
    kkf_beta: float = 1.0
    joint_names: tuple = ("joint1",)
    estimator_params: dict = field(default_factory=dict)    # over the node's defaults (campaign)


class Twin:
    def __init__(self, setup: TwinSetup):
        self.s = setup
        cfg = setup.sim
        self.plant = SingleJointPlant(cfg, seed=0)
        rn = nominal_for_robot("single_joint", None, setup.nominal_scale)   # as controller_node does
        self.ctrl = BaselineController(rn.nominal, setup.gains, cfg.Ts, rn.torque_limit, setup.feedforward)
        self.N_ctrl = self.ctrl.nominal.N
        self.N_plant = cfg.plant.N
        # the estimator node's core with the node's defaults (campaign starts estimator_node without
        # parameters): the twin's load estimate is the one the graph publishes, not a literal KKF
        self.est = EstimatorCore(EstimatorSettings.from_mapping(dict(
            dict(beta=setup.kkf_beta, joint_names=list(setup.joint_names)), **setup.estimator_params)))

    def run_iteration(self, k: int, seed: int, desired: np.ndarray, plan: np.ndarray,
                      plan_effort: np.ndarray | None = None, t0_ns: int = 0,
                      meta_extra: dict | None = None) -> IterationRecord:
        cfg = self.s.sim
        Ns = desired.shape[0]
        self.plant.reset(seed=seed)
        self.ctrl.load_plan(plan, plan_effort)
        self.ctrl.reset()
        cols = {t: {} for t in (ifc.LOAD_ENCODER, ifc.GROUND_TRUTH, ifc.LOAD_ESTIMATE, ifc.COMMAND, ifc.JOINT_STATES)}
        enc_l, th_l, dth_l, est, u_log, thm, gy, a1, a2 = (np.zeros(Ns) for _ in range(9))
        Np = self.N_plant
        self.est.reset_all()
        est_push, dt_ns, names = self.est.push, int(round(cfg.Ts * 1e9)), tuple(self.s.joint_names)
        est[:] = np.nan
        for j in range(Ns):
            s = self.plant.sense()
            # plant_node publishes motor angles in load-side scale; the controller scales back
            th = np.array([s.th_m_enc / Np]) * self.N_ctrl
            dth = np.array([s.dth_m_enc / Np]) * self.N_ctrl
            out = self.ctrl.step(j, th, dth)
            t_ns = t0_ns + j * dt_ns                 # the campaign resets the node every iteration
            for key, data in (("js", (names, [s.th_m_enc / Np], [s.dth_m_enc / Np])),
                              ("imu1", (float(s.gyro), True, float(s.a1))), ("imu2", float(s.a2))):
                for e in est_push(key, t_ns, data):
                    est[(e.t_ns - t0_ns) // dt_ns] = e.theta_l
            self.plant.step(float(out.u[0]))
            enc_l[j], th_l[j], dth_l[j] = s.th_l_enc, s.th_l, s.dth_l
            u_log[j], thm[j] = out.u[0], s.th_m_enc / Np
            gy[j], a1[j], a2[j] = s.gyro, s.a1, s.a2
        for e in self.est.flush():
            est[(e.t_ns - t0_ns) // dt_ns] = e.theta_l
        self.est.events.clear()
        cols[ifc.LOAD_ENCODER]["position"] = enc_l[:, None]
        cols[ifc.GROUND_TRUTH]["position"] = th_l[:, None]
        cols[ifc.GROUND_TRUTH]["velocity"] = dth_l[:, None]
        cols[ifc.LOAD_ESTIMATE]["position"] = est[:, None]
        cols[ifc.COMMAND]["effort"] = u_log[:, None]
        cols[ifc.JOINT_STATES]["position"] = thm[:, None]
        # the load IMUs as the recorder stores them (plant_node: imu_2 has no gyro, z = 0)
        cols[ifc.LOAD_IMU_1] = {"gyro_z": gy[:, None], "acc_x": a1[:, None], "gyro_valid": np.ones((Ns, 1))}
        cols[ifc.LOAD_IMU_2] = {"gyro_z": np.zeros((Ns, 1)), "acc_x": a2[:, None], "gyro_valid": np.zeros((Ns, 1))}
        meta = {"schema_version": SCHEMA_VERSION, "iteration_k": k, "t0_ns": t0_ns, "Ts": cfg.Ts, "N_s": Ns,
                "joint_names": list(self.s.joint_names), "source": "twin", "robot": "single_joint",
                "nominal_scale": self.s.nominal_scale_text, **(meta_extra or {})}
        eff = np.zeros_like(plan) if plan_effort is None else plan_effort
        return IterationRecord(Path(f"twin/iter_{k:03d}"), meta, {"complete": True}, desired, plan, eff, cols)
