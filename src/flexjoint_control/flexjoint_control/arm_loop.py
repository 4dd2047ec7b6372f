"""The FANUC M-16iB/20 in closed loop with the baseline controller, as the ch. 4 and ch. 5 studies
run it: exact F1/F2 feedforward of the plan, scalar P-PI gains on every joint, truth plant."""
from __future__ import annotations

from flexjoint_sim.fanuc import FlexibleArm

from .baseline import BaselineController, PIDGains
from .nominal import nominal_for_robot


def fanuc_loop(cfg, plan, seed: int, gains: dict):
    """(controller, arm, first measurement) for ``plan`` (an ArmPlan) on the arm of ``cfg``,
    both reset to the plan's first sample; step with ``arm.step(ctrl.step(k, m.q_m, m.dq_m).u)``."""
    rn = nominal_for_robot("fanuc_m16ib")
    ctrl = BaselineController(rn.nominal, PIDGains(**gains), rn.Ts, rn.torque_limit, "exact")
    ctrl.load_plan(plan.positions, plan.effort)
    ctrl.reset()
    arm = FlexibleArm(cfg, seed=seed)
    m = arm.reset(q_l=plan.q[0], seed=seed)
    return ctrl, arm, m
