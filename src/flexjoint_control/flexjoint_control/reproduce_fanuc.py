"""FANUC M-16iB/20 figures that docs/fanuc.md and the README quote (spec 01 §5-§7, spec 05 B.10).

    python -m flexjoint_control.reproduce_fanuc [--results DIR]      (make reproduce-fanuc)

In-process (plant core + the controller node's core, same seeds as test/graph/test_fanuc_graph.py,
which proves the graph equal to this loop sample by sample). Writes docs/results/fanuc.json/.md.
Rounding-level errors (IK, FK, model equivalence) are reported as the bound they meet.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from flexjoint_sim import cartesian as C
from flexjoint_sim import fanuc
from flexjoint_sim.results import fmt, md_table, write_result

from .baseline import BaselineController, PIDGains
from .nominal import nominal_for_robot

SCALAR = PIDGains(kp=25.0, kv=0.15, ki=0.5)          # the scalar set of docs/fanuc.md
P_B = [-0.343, 1.602, -0.763, 0.0, -0.840, 2.799]    # TCP-1 via point B
GRAPH_SEED = 7                                       # test_fanuc_graph's plant seed


def closed_loop(cfg, plan, gains, seed=3):
    """TCP positions and load angles of the in-process loop (the controller node's order)."""
    rn = nominal_for_robot("fanuc_m16ib")
    ctrl = BaselineController(rn.nominal, gains, rn.Ts, rn.torque_limit, "exact")
    ctrl.load_plan(plan.positions, plan.effort)
    ctrl.reset()
    arm = fanuc.FlexibleArm(cfg, seed=seed)
    m = arm.reset(q_l=plan.q[0], seed=seed)
    ql, p = np.zeros((plan.n_samples, 6)), np.zeros((plan.n_samples, 3))
    for k in range(plan.n_samples):
        ql[k], p[k] = m.truth.q_l, m.truth.tcp_position
        m = arm.step(ctrl.step(k, m.q_m, m.dq_m).u)
    return ql, p, arm.tripped


def tcp_error(cfg, path, gains, feedforward="gravity", seed=3):
    pl = C.arm_plan(path, cfg, feedforward=feedforward)
    _, p, tripped = closed_loop(cfg, pl, gains, seed)
    e = np.linalg.norm(p - path.p, axis=1)
    return {"rms_mm": float(np.sqrt(np.mean(e ** 2)) * 1e3), "max_mm": float(e.max() * 1e3), "tripped": tripped}


def hold(cfg, robot, q, gains, T=2.0):
    p, R = robot.fk(q, "tcp")[0], robot.fk(q, "flange")[1]
    path = C.TcpPathBuilder(1e-3, p, R0=R).rest(T).build()
    pl = C.arm_plan(path, cfg, robot, q_seed=q, feedforward="gravity", deflection_compensation=True)
    ql, _, _ = closed_loop(cfg, pl, gains)
    return float(np.abs(ql - q).max())


def energy_drift() -> dict:
    cfg = fanuc.load_config(overrides={"friction": {"enabled": False}, "drive": {"joint_damping": [0] * 6},
                                       "limits": {"overspeed_trip": False}})
    arm = fanuc.FlexibleArm(cfg, sensors=False)
    rng = np.random.default_rng(0)
    q0 = cfg.q_home + np.array([0.1, -0.2, 0.3, 0.2, 0.3, 0.1])
    arm.reset(q_l=q0, dq_l=rng.normal(0, 0.3, 6))
    s = arm.state
    s.dq_m = s.dq_m + rng.normal(0, 5, 6)
    arm.set_state(s)
    tau = arm.gravity_hold_torque(q0)
    e0 = arm.energy()
    H0 = e0["total"] - tau @ arm.state.q_m
    drift = 0.0
    for _ in range(2000):
        arm.step(tau)
        drift = max(drift, abs(arm.energy()["total"] - tau @ arm.state.q_m - H0))
    return {"max_abs_J": float(drift), "total_J": float(e0["total"]),
            "exchanged_J": float(e0["kinetic_load"] + e0["kinetic_motor"] + e0["spring"])}


def ik_bounds(cfg, robot) -> dict:
    """IK along every named path: worst TCP position / flange orientation error, smallest sigma_min(J)."""
    worst_p = worst_r = 0.0
    smin = {}
    for name, make in C.PATHS.items():
        path = make()
        pl = C.arm_plan(path, cfg, robot)
        for k in range(0, pl.n_samples, 5):
            worst_p = max(worst_p, float(np.linalg.norm(robot.fk(pl.q[k], "tcp")[0] - path.p[k])))
            dR = path.R[k].T @ robot.fk(pl.q[k], "flange")[1]
            # sin of the rotation angle from the skew part (arccos of the trace loses half the digits)
            w = 0.5 * np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]])
            worst_r = max(worst_r, float(np.linalg.norm(w)))
        smin[name] = float(pl.info["sigma_min"])
    return {"position_m": worst_p, "orientation_rad": worst_r, "sigma_min": smin}


def compute() -> dict:
    cfg = fanuc.load_config()
    robot = fanuc.FanucRobot(cfg)
    dm = fanuc.decoupled_model(cfg)
    r = dm.resonances()
    out = {"f_ar_hz": r["f_ar"].tolist(), "f_r_hz": r["f_r"].tolist(), "energy": energy_drift()}
    out["hold_home_rad"] = hold(cfg, robot, cfg.q_home, SCALAR)
    out["hold_P_B_rad"] = hold(cfg, robot, np.array(P_B), SCALAR)
    sq2 = C.ch5_square(starts=(0.2, 0.65, 1.1, 1.55), t_end=1.999)       # test_fanuc_graph's 2 s square
    out["ch5_square_2s_graph_seed"] = tcp_error(cfg, sq2, SCALAR, seed=GRAPH_SEED)
    sq = C.ch5_square()
    out["ch5_square"] = {"gravity_scalar": tcp_error(cfg, sq, SCALAR),
                         "gravity_b5": tcp_error(cfg, sq, nominal_for_robot("fanuc_m16ib").gains),
                         "rnea_scalar": tcp_error(cfg, sq, SCALAR, "rnea")}
    t1 = C.ch7_tcp1()
    out["tcp1"] = {"gravity": tcp_error(cfg, t1, SCALAR), "rnea": tcp_error(cfg, t1, SCALAR, "rnea")}
    out["ik"] = ik_bounds(cfg, robot)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="reproduce_fanuc", description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", default=None)
    a = ap.parse_args(argv)
    d = compute()
    sq, t1 = d["ch5_square"], d["tcp1"]
    g2 = d["ch5_square_2s_graph_seed"]
    e = d["energy"]
    rows = [["per-joint anti-resonance f_ar [Hz] (F5: 9, 10, 12, 15, 15, 20)",
             " / ".join(f"{x:.2f}" for x in d["f_ar_hz"])],
            ["per-joint resonance f_r [Hz]", " / ".join(f"{x:.2f}" for x in d["f_r_hz"])],
            ["energy, friction and damping off, 2 s: max |H − H₀|",
             f"{fmt(e['max_abs_J'])} J ({e['total_J']:.0f} J total, {e['exchanged_J']:.2f} J exchanged)"],
            ["hold 2 s, PID (25, 0.15, 0.5) + gravity feedforward: max |q_ℓ − q| at q_h / at TCP-1's P_B "
             "(acceptance 1e-3 rad)", f"{fmt(d['hold_home_rad'])} / {fmt(d['hold_P_B_rad'])} rad"],
            ["ch5 square, 2 s compressed (the graph test's run, seed 7), TCP error RMS / max",
             f"{g2['rms_mm']:.2f} / {g2['max_mm']:.2f} mm"],
            ["ch5 square, 5 s, gravity feedforward: scalar gains / spec 05 B.5 gains, TCP error RMS / max",
             f"{sq['gravity_scalar']['rms_mm']:.2f} / {sq['gravity_scalar']['max_mm']:.2f} mm; "
             f"{sq['gravity_b5']['rms_mm']:.2f} / {sq['gravity_b5']['max_mm']:.2f} mm"],
            ["ch5 square, 5 s, RNEA feedforward (scalar gains), TCP error RMS / max",
             f"{sq['rnea_scalar']['rms_mm']:.2f} / {sq['rnea_scalar']['max_mm']:.2f} mm"],
            ["IK along every named path: TCP position / flange orientation error (test tolerance 1e-9)",
             ("< 1e-9 m / < 1e-9 rad" if max(d["ik"]["position_m"], d["ik"]["orientation_rad"]) < 1e-9 else
              f"**{fmt(d['ik']['position_m'])} m / {fmt(d['ik']['orientation_rad'])} rad**")
             + f"; smallest Jacobian singular value {min(d['ik']['sigma_min'].values()):.2f}–"
               f"{max(d['ik']['sigma_min'].values()):.2f}"],
            ["TCP-1 (spec 05 B.10), gravity / RNEA feedforward, TCP error RMS / max",
             f"{t1['gravity']['rms_mm']:.2f} / {t1['gravity']['max_mm']:.2f} mm; "
             f"{t1['rnea']['rms_mm']:.2f} / {t1['rnea']['max_mm']:.2f} mm"]]
    tables = {"main": md_table(["measure (in-process; the graph equals it bit for bit, test_fanuc_graph)", "value"],
                               rows),
              "readme": md_table(["quantity", "seed / spec", "measured here", "where"], [
                  ["FANUC per-joint anti-resonance (F5)", "9, 10, 12, 15, 15, 20 Hz",
                   f"{min(d['f_ar_hz']):.2f} … {max(d['f_ar_hz']):.2f} Hz; resonances {min(d['f_r_hz']):.1f} … "
                   f"{max(d['f_r_hz']):.1f} Hz", "`test/fanuc/`"],
                  ["FANUC ch5 square, 2 s, baseline PID + gravity FF (graph ≡ in-process)", "–",
                   f"TCP RMS {g2['rms_mm']:.2f} mm, max {g2['max_mm']:.2f} mm", "`docs/fanuc.md`"]])}
    path = write_result("fanuc", d, tables, command="python -m flexjoint_control.reproduce_fanuc"
                        + ("" if not argv else " " + " ".join(argv)), seeds=[3, GRAPH_SEED], root=a.results)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
