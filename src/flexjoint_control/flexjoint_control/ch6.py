"""Seed ch. 6 study in process: SJ-1 trajectory, repeated executions, Table 6.1 indices (spec 05 A.9, A.10, C.2).

The runner wires the same core objects as the graph (SingleJointPlant of plant_node, the
BaselineController + friction compensator of controller_node, the LoadAngleObserver KKF-AG the
controller node runs on the load IMU topics) in one Python loop, in the node's order of
operations and with the node's unit conversions (motor angle sent in load-side scale and scaled
back), so a lockstep graph run gives the same numbers (test/graph/test_friction_graph.py).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .baseline import BaselineController, PIDGains
from .friction import LABELS, FrictionConfig
from .load_observer import LoadAngleObserver
from .nominal import nominal_for_robot

# ----------------------------------------------------------------------------- trajectories (A.9)
SJ_LIMITS = dict(v=0.15, a=0.4, j=4.0, s=80.0)     # load side, rad/s^k (project choice, A.9)


def _rho(t: np.ndarray, n: int) -> np.ndarray:
    """rho_n(t) = max(t, 0)^n / n!, rho_0 = unit step."""
    if n == 0:
        return (t >= 0.0).astype(float)
    return np.maximum(t, 0.0) ** n / math.factorial(n)


def box_stroke(t: np.ndarray, D: float, v: float, a: float, j: float, s: float) -> np.ndarray:
    """One rest-to-rest stroke as the velocity pulse convolved with unit boxes (A.9 closed form).

    Returns an array (5, len(t)): position, velocity, acceleration, jerk, snap."""
    Wv, Wa, Wj, Ws = abs(D) / v, v / a, a / j, j / s
    sg = math.copysign(1.0, D) * s
    out = np.zeros((5, np.size(t)))
    for ea in (0, 1):
        for ej in (0, 1):
            for es in (0, 1):
                tau = ea * Wa + ej * Wj + es * Ws
                sign = -1.0 if (ea + ej + es) % 2 else 1.0
                for n in range(5):        # x^(4-n) uses rho_n
                    out[4 - n] += sign * sg * (_rho(t - tau, n) - _rho(t - tau - Wv, n))
    return out


def stroke_duration(D: float, v: float, a: float, j: float, s: float) -> float:
    return abs(D) / v + v / a + a / j + j / s


def sj_trajectory(name: str = "sj1", Ts: float = 1e-3, executions: int = 1) -> tuple[np.ndarray, int]:
    """(derivatives (5, n) of the repeated load trajectory, samples per execution).

    sj1: six alternating +-0.1 rad strokes from 0.35 + 1.44 j s in a 9.0 s execution (A.9);
    sj0: +0.1 rad at 1.0 s, -0.1 rad at 5.0 s, 9.0 s."""
    if name == "sj1":
        strokes = [(0.35 + 1.44 * k, 0.1 if k % 2 == 0 else -0.1) for k in range(6)]
    elif name == "sj0":
        strokes = [(1.0, 0.1), (5.0, -0.1)]
    else:
        raise ValueError(f"trajectory must be sj1 or sj0, got {name!r}")
    n_ex = int(round(9.0 / Ts))
    t = np.arange(n_ex) * Ts
    x = np.zeros((5, n_ex))
    L = SJ_LIMITS
    for t0, D in strokes:
        x += box_stroke(t - t0, D, L["v"], L["a"], L["j"], L["s"])
    return np.tile(x, (1, executions)), n_ex


# --------------------------------------------------------------------------------- runner (C.2)
@dataclass
class Ch6Setup:
    friction: FrictionConfig = field(default_factory=FrictionConfig)
    executions: int = 10
    trajectory: str = "sj1"
    sim_overrides: dict = field(default_factory=dict)     # load_single_joint_config(overrides=...)
    seed: int = 0
    load_angle_source: str = "kkf"                          # kkf (KKF-AG in the controller) | truth
    feedforward: str = "ch6"                                 # Eqs. (6.7)-(6.8)
    gains: PIDGains = field(default_factory=PIDGains)
    kkf_beta: float = 1.0
    torque_limit: float = 0.0                                # 0: the model YAML's limit
    q_ld: np.ndarray | None = None                           # a custom plan (overrides trajectory/executions)
    execution_length_s: float = 9.0                          # with q_ld: length of one execution


LOG_FIELDS = ("e_m", "e_l", "e_l_hat", "u", "F_hat", "f_l_hat", "k0", "k1", "k2", "z0", "z1", "r_l",
              "state", "q_md", "F_true")


class Ch6Runner:
    def __init__(self, setup: Ch6Setup):
        from flexjoint_sim.params import load_single_joint_config
        from flexjoint_sim.single_joint import SingleJointPlant
        self.s = setup
        if setup.load_angle_source not in ("kkf", "truth"):
            raise ValueError("load_angle_source must be kkf or truth in process")
        self.sim = load_single_joint_config(overrides=setup.sim_overrides or None)
        self.plant = SingleJointPlant(self.sim, seed=setup.seed)
        rn = nominal_for_robot("single_joint")                       # as controller_node does
        tl = setup.torque_limit if setup.torque_limit > 0 else rn.torque_limit
        if setup.q_ld is not None:
            self.q_ld = np.asarray(setup.q_ld, dtype=float).ravel()
            self.n_ex = int(round(setup.execution_length_s / self.sim.Ts))
        else:
            x, self.n_ex = sj_trajectory(setup.trajectory, self.sim.Ts, setup.executions)
            self.q_ld = x[0]
        fc = setup.friction.with_(execution_length_s=self.n_ex * self.sim.Ts)
        self.ctrl = BaselineController(rn.nominal, setup.gains, self.sim.Ts, tl, setup.feedforward, fc)
        self.obs = LoadAngleObserver(self.sim.plant.N, self.sim.sensors.R_a, self.sim.Ts, setup.kkf_beta)

    def run(self, progress=None) -> dict:
        s, sim = self.s, self.sim
        q_ld, n_ex = self.q_ld, self.n_ex
        n = q_ld.size
        n_exec = n // n_ex
        ctrl, plant, obs = self.ctrl, self.plant, self.obs
        plant.reset(seed=s.seed)
        ctrl.load_plan(q_ld)
        ctrl.reset()
        obs.reset()
        Np, Nc = sim.plant.N, float(ctrl.nominal.N[0])
        c = ctrl.fr[0] if ctrl.fr is not None else None
        log = {k: np.zeros(n) for k in LOG_FIELDS}
        e_m, e_l, e_lh, u_l, F_l, fl_l = (log[k] for k in ("e_m", "e_l", "e_l_hat", "u", "F_hat", "f_l_hat"))
        k0, k1, k2, z0, z1, rl, st, qmd, Ft = (log[k] for k in ("k0", "k1", "k2", "z0", "z1", "r_l", "state",
                                                                "q_md", "F_true"))
        truth = s.load_angle_source == "truth"
        th_arr, dth_arr = np.zeros(1), np.zeros(1)
        t0 = time.perf_counter()
        for j in range(n):
            smp = plant.sense()
            if c is not None:
                st[j] = c.state                  # supervisor state this sample runs in
            # plant_node publishes the motor encoder in load-side scale; the controller scales back
            th_arr[0] = (smp.th_m_enc / Np) * Nc
            dth_arr[0] = (smp.dth_m_enc / Np) * Nc
            out = ctrl.step(j, th_arr, dth_arr)
            plant.step(float(out.u[0]))
            if c is not None:       # what controller/friction_estimate carries for sample j
                m = c.motor
                F_l[j], fl_l[j] = c.F, c.f_l
                k0[j], k1[j], k2[j] = m.K
                z0[j], z1[j], rl[j] = m.z0, m.z1, c.load.r
                # after the command: the load-side estimate of this sample and the r_l law (node order)
                if c.hybrid:
                    th_hat = smp.th_l if truth else obs.sample((smp.th_m_enc / Np) * Np, smp.a1, smp.a2, smp.gyro)
                    ctrl.load_update(j, th_hat)
                    e_lh[j] = th_hat - q_ld[j]
            e_m[j] = th_arr[0] - out.q_md[0]
            e_l[j] = smp.th_l_enc - q_ld[j]
            u_l[j] = out.u[0]
            qmd[j] = out.q_md[0]
            Ft[j] = smp.F
            if progress is not None and (j + 1) % n_ex == 0:
                progress((j + 1) // n_ex, n_exec)
        wall = time.perf_counter() - t0
        per_ex = execution_metrics(e_m, e_l, n_ex)
        hist = [] if c is None or not c.hybrid else [vars(h) for h in c.sup.history]
        states = [int(st[k * n_ex]) for k in range(n_exec)]           # state of each execution
        return {"label": LABELS[s.friction.compensation], "log": log, "n_ex": n_ex, "per_execution": per_ex,
                "states": states, "supervisor": hist, "wall_s": wall, "samples": n,
                "final": final_index(per_ex, states, s.friction.compensation == "hybrid"),
                "load_angle_source": s.load_angle_source, "q_ld": q_ld, "N": Nc,
                "rl_true_over_N": sim.plant.r_l / sim.plant.N, "beta0": s.friction.beta0}


def execution_metrics(e_m: np.ndarray, e_l: np.ndarray, n_ex: int) -> list[dict]:
    """||Theta_l||_2, ||Theta_l||_inf, ||Theta_m||_2, ||Theta_m||_inf per execution (Eq. 6.25, A.10)."""
    out = []
    for k in range(e_m.size // n_ex):
        sl = slice(k * n_ex, (k + 1) * n_ex)
        em, el = e_m[sl], e_l[sl]
        out.append({"l2": float(np.linalg.norm(el)), "linf": float(np.max(np.abs(el))),
                    "m2": float(np.linalg.norm(em)), "minf": float(np.max(np.abs(em)))})
    return out


def final_index(per_ex: list[dict], states: list[int], hybrid: bool) -> int:
    """Last execution; for the hybrid the last execution spent in q1 (C.2)."""
    if hybrid:
        q1 = [k for k, s in enumerate(states) if s == 1]
        if q1:
            return q1[-1]
    return len(per_ex) - 1


INDICES = ("l2", "linf", "m2", "minf")
INDEX_NAMES = {"l2": "‖Θℓ‖₂", "linf": "‖Θℓ‖∞", "m2": "‖Θm‖₂", "minf": "‖Θm‖∞"}
# Table 6.1 of the seed (improvement vs No-Comp, %), spec 05 A.10
TABLE_6_1 = {"FF-C": {"l2": 18.30, "linf": 12.69, "m2": 45.66, "minf": 41.74},
             "FB-A": {"l2": 35.26, "linf": 32.81, "m2": 74.41, "minf": 68.30},
             "FF-A": {"l2": 37.61, "linf": 35.23, "m2": 78.53, "minf": 73.31},
             "Hybrid": {"l2": 66.05, "linf": 65.77, "m2": 75.74, "minf": 74.78}}


def improvements(results: dict[str, dict]) -> dict[str, dict]:
    """100 (1 - ||.||/||.||_No-Comp) per variant and index, on each variant's final execution."""
    base = results["No-Comp"]
    b = base["per_execution"][base["final"]]
    out = {}
    for name, r in results.items():
        if name == "No-Comp":
            continue
        m = r["per_execution"][r["final"]]
        out[name] = {k: 100.0 * (1.0 - m[k] / b[k]) for k in INDICES}
    return out


def plateau_execution(per_ex: list[dict], tol: float = 0.05, key: str = "m2") -> int:
    """First execution (1-based) from which ||Theta_m||_2 stays within tol of its final value."""
    final = per_ex[-1][key]
    k = len(per_ex)
    while k > 1 and abs(per_ex[k - 2][key] - final) <= tol * final:
        k -= 1
    return k


# ------------------------------------------------------------------- required orderings (C.2)
def check_orderings(results: dict[str, dict], hybrid: str = "Hybrid") -> list[tuple[str, str, bool]]:
    """Spec 05 C.2 required outcome ordering 1-6 on measured results; (id, statement, holds)."""
    imp = improvements({k: v for k, v in results.items()})
    motor_only = [v for v in ("FF-C", "FB-A", "FF-A") if v in imp]
    out = []
    allpos = all(imp[v][k] > 0 for v in imp for k in INDICES)
    out.append(("1", "every compensator improves all four indices on No-Comp", allpos))
    if "FF-C" in imp:
        beats = all(imp[v][k] > imp["FF-C"][k] for v in ("FB-A", "FF-A", hybrid) if v in imp for k in ("m2", "minf"))
        out.append(("2", "FB-A, FF-A, Hybrid beat FF-C on both motor indices", beats))
    if hybrid in imp and motor_only:
        margin = min(imp[hybrid][k] - max(imp[v][k] for v in motor_only) for k in ("l2", "linf"))
        out.append(("3", f"Hybrid beats every motor-side-only variant on both load indices by >= 10 points "
                         f"(margin {margin:.1f})", margin >= 10.0))
    if all(v in imp for v in ("FF-C", "FB-A", "FF-A")):
        ok = (imp["FB-A"]["l2"] > imp["FF-C"]["l2"] and imp["FF-A"]["l2"] > imp["FF-C"]["l2"]
              and imp["FF-A"]["l2"] >= imp["FB-A"]["l2"] - 3.0)
        out.append(("4", "load 2-norm: FB-A, FF-A beat FF-C; FF-A within 3 points of FB-A", ok))
    if hybrid in imp and "FF-A" in imp:
        ok = all(imp[hybrid][k] >= imp["FF-A"][k] - 10.0 for k in ("m2", "minf"))
        out.append(("5", "Hybrid motor indices not more than 10 points below FF-A", ok))
    conv = convergence(results, hybrid)
    if conv:
        ok = (conv.get("fba_plateau", 99) <= 3 and conv.get("first_q1_within_10pct", False)
              and conv.get("rl_decreases_towards_true", False) and conv.get("k1_towards_beta0", False))
        out.append(("6", f"convergence: FB-A plateau at execution {conv.get('fba_plateau')}, first q1 execution "
                         f"load 2-norm within 10 % of final ({conv.get('first_q1_ratio', float('nan')):.3f}), "
                         f"r_l/N {conv.get('rl_over_N_final', float('nan')):.3f}, "
                         f"k1 FB-A {conv.get('k1_fba_final', float('nan')):.1f}", ok))
    return out


def convergence(results: dict[str, dict], hybrid: str = "Hybrid") -> dict:
    out = {}
    if "FB-A" in results:
        r = results["FB-A"]
        out["fba_plateau"] = plateau_execution(r["per_execution"])
        k1 = r["log"]["k1"]
        out["k1_fba_final"] = float(k1[-1])
        b0, k10 = r["beta0"], r["log"]["k1"][0]
        out["k1_towards_beta0"] = bool(abs(k1[-1] - b0) < 0.5 * abs(k10 - b0))
    if hybrid in results:
        r = results[hybrid]
        st = r["states"]
        q1 = [k for k, s in enumerate(st) if s == 1]
        if q1:
            pe = r["per_execution"]
            ratio = pe[q1[0]]["l2"] / pe[r["final"]]["l2"]
            out["first_q1"] = q1[0]
            out["first_q1_ratio"] = ratio
            out["first_q1_within_10pct"] = abs(ratio - 1.0) <= 0.10
            rl, tr = r["log"]["r_l"] / r["N"], r["rl_true_over_N"]
            out["rl_over_N_final"] = float(rl[-1])
            out["rl_decreases_towards_true"] = bool(rl[-1] < rl[0] and abs(rl[-1] - tr) < 0.5 * abs(rl[0] - tr))
        else:
            out["first_q1_within_10pct"] = False
            out["rl_decreases_towards_true"] = False
    return out
