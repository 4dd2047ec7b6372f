"""reproduce_arm: spec 04 §13 -- the seed's ch. 5 simulation study on the 6-DOF arm, in process.

    reproduce_arm [--seeds 10] [--scenarios S0,S0-U] [--name estimation_arm] [--plots DIR]

* Data (§13.1): flexjoint_sim.fanuc.FlexibleArm (flexible joints, LuGre friction, gravity, the
  Table A.2 IMU noise, 10000-count encoders) tracking the ch. 5 square (cartesian.ch5_square) in
  closed loop with the project's baseline controller (flexjoint_control.baseline: exact F1/F2 +
  P-PI, the scalar gains of bench_fanuc, rigid-body RNEA feedforward as in the seed's simulator,
  §11.3). One run per seed; the IMU noise is the only random part. S0-U (§13.1 item 4) runs the
  same records with the estimator's nominal K_J x0.9, D_J x1.2, M_m x1.1, friction x0.8.
* Settings (§13.2): KKF-Offline (EM from the §8.6 initial values + RTS), KKF-OnlineFix (Q, R from
  EM over an independent noise realisation of the same task, on the online signals), KKF-Online
  (from the same values, adapted with N_Q = N_R = 500), Motor (V0, the simulated motor states /
  N); extra rows: KKF-Online started from the literal §8.6 values, V2 (gyro), V3 (a 1 kHz TCP
  position sensor, here the CompuGauge model at 1 ms without latency or bias), V4 (full IMU).
* Metrics (§13.3): M1 joint errors (RMS, max) 2-5 s; M2 bias after the stop (J2, J3, J5); M3 TCP
  errors in the Table 5.1 windows around the last stop; M4 the paths (Figs. 5.3, 5.7) and the
  residual vibration frequency; M5 EM log-likelihoods, iterations, final Q, R, online SPD.
Writes docs/results/<name>.json/.md (flexjoint_sim.results) and the Figs. 5.3-5.8 analogues.
"""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

from flexjoint_estimation.arm.estimator import ArmRecord, ArmSettings, estimate, fit_covariances, motor_baseline
from flexjoint_estimation.arm.model import SCALE_S0U, ArmKinematics, StageANominal, load_config

from .cli import reproduce_arm_parser

SEED_TABLE_51 = {"KKF-Offline": (0.262, 34.638, 1641.400), "KKF-Online": (0.440, 37.832, 2729.828),
                 "KKF-OnlineFix": (0.476, 34.517, 2729.347), "Motor": (0.758, 67.652, 4843.979)}
MAIN = ("KKF-Offline", "KKF-Online", "KKF-OnlineFix", "Motor")
EXTRA = ("KKF-Online (§8.6 init)", "V2 gyro (Offline)", "V3 position", "V4 IMU (Offline)")
GAINS = dict(kp=25.0, kv=0.15, ki=0.5)        # bench_fanuc's scalar set, stable on all six joints
MOVING = (0, 1, 2, 4, 5)                        # joint 4 does not move in the commanded square
GRAVITY_JOINTS = (1, 2, 4)                      # J2, J3, J5
T_EVAL = 2.0                                    # the seed's plots start at 2 s
# the CompuGauge model as a 1 kHz TCP position sensor for V3 (no latency, calibrated bias)
V3_SENSOR = {"sensors": {"compugauge": {"period": 0.001, "latency": 0.0, "bias": [0.0, 0.0, 0.0]}}}


# --------------------------------------------------------------------------------------------
# data (§13.1)
# --------------------------------------------------------------------------------------------

def make_plan(cfg):
    from flexjoint_sim import cartesian
    path = cartesian.ch5_square()
    return cartesian.arm_plan(path, cfg, feedforward="rnea")


def stop_times(plan) -> tuple:
    """(end of the -Z edge, end of the final +Y edge) in s, from the path's move segments."""
    moves = [s for s in plan.path.segments if s[0] == "move"]
    return moves[2][2] * plan.Ts, moves[-1][2] * plan.Ts


def simulate(cfg, plan, seed: int) -> dict:
    """One closed-loop run of the square; per sample k what a robot driver reports at t_k (encoder
    angle and velocity, the torque applied over the last interval, the tool IMU, the TCP position
    sensor) and the simulator truth."""
    from .arm_loop import fanuc_loop
    ctrl, arm, m = fanuc_loop(cfg, plan, seed, GAINS)
    Ns, n = plan.n_samples, cfg.n
    out = {k: np.empty((Ns, n)) for k in ("q_m", "dq_m", "tau_m", "q_l", "dq_l", "ddq_l", "q_m_true", "dq_m_true")}
    out.update({k: np.empty((Ns, 3)) for k in ("f_a", "omega_g", "p_e")})
    out["ddq_md"] = np.zeros((Ns, n))          # desired motor acceleration (backward difference of the plan's rate)
    out["ddq_md"][1:] = np.diff(ctrl.tables.dq_md, axis=0) / plan.Ts
    for k in range(Ns):
        tr = m.truth
        out["q_m"][k], out["dq_m"][k], out["tau_m"][k] = m.q_m, m.dq_m, m.tau_m
        out["f_a"][k], out["omega_g"][k], out["p_e"][k] = m.imu_accel, m.imu_gyro, m.cg_position
        out["q_l"][k], out["dq_l"][k], out["ddq_l"][k] = tr.q_l, tr.dq_l, tr.ddq_l
        out["q_m_true"][k], out["dq_m_true"][k] = tr.q_m, tr.dq_m
        m = arm.step(ctrl.step(k, m.q_m, m.dq_m).u)
    if arm.tripped:
        raise RuntimeError(f"seed {seed}: the arm tripped (over-speed) during the square")
    return out


def record(d) -> ArmRecord:
    return ArmRecord(d["q_m"], d["dq_m"], d["tau_m"], None, d["f_a"], d["omega_g"], d["p_e"])


# --------------------------------------------------------------------------------------------
# estimators (§13.2)
# --------------------------------------------------------------------------------------------

def run_settings(d, d_tune, nom, kin, extras: bool = True) -> dict:
    rec, rec_t = record(d), record(d_tune)
    out = {}
    t = time.perf_counter()
    out["KKF-Offline"] = estimate(rec, ArmSettings(mode="offline"), nom, kin)
    s_fix = ArmSettings(mode="online_fix")
    covs = fit_covariances(rec_t, s_fix, nom, kin)
    out["KKF-OnlineFix"] = estimate(rec, s_fix.replace(covariances=covs), nom, kin)
    out["KKF-Online"] = estimate(rec, ArmSettings(mode="online", covariances=covs), nom, kin)
    N = nom.N
    out["Motor"] = motor_baseline(d["q_m_true"], d["dq_m_true"], N, 1e-3)
    if extras:
        out["KKF-Online (§8.6 init)"] = estimate(rec, ArmSettings(mode="online"), nom, kin)
        out["V2 gyro (Offline)"] = estimate(rec, ArmSettings(mode="offline", sensor_config="gyro"), nom, kin)
        out["V3 position"] = estimate(rec, ArmSettings(mode="online_fix", sensor_config="position"), nom, kin)
        out["V4 IMU (Offline)"] = estimate(rec, ArmSettings(mode="offline", sensor_config="imu"), nom, kin)
    out["_seconds"] = time.perf_counter() - t
    return out


# --------------------------------------------------------------------------------------------
# metrics (§13.3)
# --------------------------------------------------------------------------------------------

def _rms(x, axis=0):
    x = np.asarray(x, float)
    if not np.isfinite(x).any():
        return np.full(x.shape[1:] if axis == 0 else (), np.nan)
    return np.sqrt(np.nanmean(x ** 2, axis=axis))


def dominant_frequency(x, dt: float, fmin: float = 2.0, fmax: float = 60.0) -> float:
    """Peak of the Hann-windowed, zero-padded spectrum of x (detrended), parabolic interpolation."""
    x = np.asarray(x, float)
    t = np.arange(len(x))
    x = x - np.polyval(np.polyfit(t, x, 1), t)
    nfft = 1 << 15
    X = np.abs(np.fft.rfft(x * np.hanning(len(x)), nfft))
    f = np.fft.rfftfreq(nfft, dt)
    band = (f >= fmin) & (f <= fmax)
    i = np.flatnonzero(band)[np.argmax(X[band])]
    a, b, c = X[i - 1], X[i], X[i + 1]
    p = 0.5 * (a - c) / (a - 2 * b + c) if (a - 2 * b + c) != 0 else 0.0
    return float(f[i] + p * (f[1] - f[0]))


def metrics(d, ests: dict, kin, t_stops, dt: float = 1e-3) -> dict:
    T = d["q_l"].shape[0]
    t = np.arange(T) * dt
    ev = t >= T_EVAL
    tz, ts = t_stops
    wp = (t >= ts - 0.05) & (t <= ts + 0.35)              # Table 5.1 windows (spec §12.2 [Impl])
    wv = (t >= ts - 0.35) & (t <= ts + 0.35)
    after = t >= ts                                        # M2: static period after the stop
    vib = (t >= ts + 0.02) & (t <= ts + 0.8)               # M4: residual vibration
    P, V, A = kin.tcp_series(d["q_l"], d["dq_l"], d["ddq_l"])
    # vibration axis: the truth's principal direction of TCP motion after the stop
    dev = P[vib] - P[vib].mean(0)
    axis = np.linalg.svd(dev, full_matrices=False)[2][0]
    f_true = dominant_frequency(P[vib] @ axis, dt)
    out = {"truth": {"vibration_hz": f_true, "vibration_rms_mm": float(_rms(dev @ axis) * 1e3)}}
    for name, e in ests.items():
        if name.startswith("_"):
            continue
        r = {}
        eq, edq, eddq = e.q - d["q_l"], e.dq - d["dq_l"], e.ddq - d["ddq_l"]
        r["pos_rms"], r["vel_rms"], r["acc_rms"] = (_rms(x[ev]) for x in (eq, edq, eddq))
        r["pos_max"] = np.nanmax(np.abs(eq[ev]), axis=0)
        r["bias"] = np.nanmean(eq[after], axis=0)
        if np.isfinite(e.dq).all():
            ddq = np.where(np.isfinite(e.ddq), e.ddq, 0.0)
            Pe, Ve, Ae = kin.tcp_series(e.q, e.dq, ddq)
            r["tcp_pos_mm"] = float(_rms(np.linalg.norm(Pe - P, axis=1)[wp]) * 1e3)
            r["tcp_vel_mm_s"] = float(_rms(np.linalg.norm(Ve - V, axis=1)[wv]) * 1e3)
            r["tcp_acc_mm_s2"] = (float(_rms(np.linalg.norm(Ae - A, axis=1)[wv]) * 1e3)
                                  if np.isfinite(e.ddq).all() else math.nan)
            de = Pe[vib] - Pe[vib].mean(0)
            r["vibration_hz"] = dominant_frequency(Pe[vib] @ axis, dt)
            r["vibration_rms_mm"] = float(_rms(de @ axis) * 1e3)
            r["tcp"] = (Pe, Ve, Ae)
        else:
            Pe = np.array([kin.tcp(q, np.zeros_like(q), np.zeros_like(q))[0] for q in e.q])
            r["tcp_pos_mm"] = float(_rms(np.linalg.norm(Pe - P, axis=1)[wp]) * 1e3)
            r["tcp_vel_mm_s"] = r["tcp_acc_mm_s2"] = math.nan
            r["tcp"] = (Pe, None, None)
        if "em" in e.info:
            r["em"] = e.info["em"]
        if "Q_trace" in e.info:
            Q = e.info["Q_trace"]
            r["online_min_eig_Q"] = float(np.linalg.eigvalsh(Q).min())
            r["online_min_R"] = float(e.info["R_trace"].min())
            r["online_Q_symmetric"] = bool(np.array_equal(Q, np.swapaxes(Q, 2, 3)))
            r["R_final"] = e.info["R_trace"][-1]
        r["covs"] = [{"Q": c.Q, "R": c.R} for c in e.covs]
        out[name] = r
    out["_tcp_truth"] = (P, V, A)
    return out


STAGE_A_VARIANTS = (("desired qdd_m, no tau_J filter (spec §3.2 default)", "desired", 0.0, True),
                    ("encoder qdd_m, no tau_J filter", "encoder", 0.0, True),
                    ("encoder qdd_m, tau_J 50 Hz zero-phase (offline default)", "encoder", 50.0, True),
                    ("encoder qdd_m, tau_J 50 Hz causal (online default)", "encoder", 50.0, False))


def stage_a_variants(d, nom, dt: float = 1e-3) -> dict:
    """RMS error (2-5 s) of the rough estimate q^o for the motor-acceleration / tau_J-filter
    choices of stage A (the reason for the defaults), beside Motor (q_m / N)."""
    from flexjoint_estimation.arm.stages import rough_estimate
    ev = np.arange(d["q_l"].shape[0]) * dt >= T_EVAL
    out = {}
    for name, src, fc, zp in STAGE_A_VARIANTS:
        q_o, _ = rough_estimate(d["q_m"], d["dq_m"], d["tau_m"], nom, dt, d["ddq_md"] if src == "desired" else None,
                                fc, zp)
        out[name] = _rms((q_o - d["q_l"])[ev])
    out["Motor (q_m / N, simulated)"] = _rms((d["q_m_true"] / nom.N - d["q_l"])[ev])
    return out


def checks(m: dict) -> dict:
    """The §13.4 orderings 1-4 on one seed's metrics: {name: (measured, passed)}."""
    mot = m["Motor"]
    kkf = ("KKF-Offline", "KKF-Online", "KKF-OnlineFix")
    c = {}
    ratio = max(float(np.max(m[s]["pos_rms"][list(MOVING)] / mot["pos_rms"][list(MOVING)])) for s in kkf)
    c["1a: every KKF pos RMS < Motor on J1,J2,J3,J5,J6 (max ratio)"] = (ratio, ratio < 1.0)
    br = max(float(np.max(np.abs(m[s]["bias"][list(GRAVITY_JOINTS)]) / np.abs(mot["bias"][list(GRAVITY_JOINTS)])))
             for s in kkf)
    c["1b: abs. bias J2,J3,J5 <= 0.2 x Motor (max ratio)"] = (br, br <= 0.2)
    off, on, fix = (m[s]["pos_rms"][list(MOVING)] for s in kkf)
    r1 = float(np.max(off / np.minimum(on, fix)))
    c["1c: Offline <= Online, OnlineFix pos RMS (max ratio)"] = (r1, r1 <= 1.0)
    r2 = float(np.max(np.abs(on / fix - 1.0)))
    c["1d: Online within 25 % of OnlineFix pos RMS (max abs(ratio - 1))"] = (r2, r2 <= 0.25)
    vo = float(np.max([m["KKF-Offline"][k] / np.minimum(m["KKF-Online"][k], m["KKF-OnlineFix"][k])
                       for k in ("vel_rms", "acc_rms")]))
    c["2: Offline vel/acc RMS <= online settings, every joint (max ratio)"] = (vo, vo <= 1.0)
    tr = {s: [m[s][k] / mot[k] for k in ("tcp_pos_mm", "tcp_vel_mm_s", "tcp_acc_mm_s2")] for s in kkf}
    worst = max(max(v) for v in tr.values())
    c["3a: every KKF TCP ratio to Motor < 0.8 (max)"] = (worst, worst < 0.8)
    c["3b: Offline TCP ratios <= 0.6 (max)"] = (max(tr["KKF-Offline"]), max(tr["KKF-Offline"]) <= 0.6)
    ft = m["truth"]["vibration_hz"]
    fr = max(abs(m[s]["vibration_hz"] / ft - 1.0) for s in kkf)
    c["4a: KKF residual vibration frequency within 10 % of truth (max rel. dev.)"] = (fr, fr <= 0.10)
    amp = mot["vibration_rms_mm"] / m["truth"]["vibration_rms_mm"]
    c["4b: Motor TCP vibration amplitude / truth (Motor almost static)"] = (amp, None)
    return c


# --------------------------------------------------------------------------------------------
# the study
# --------------------------------------------------------------------------------------------

def study(seeds, scenarios=("S0", "S0-U"), extras=True, progress=print) -> dict:
    cfg = load_config(overrides=V3_SENSOR)
    kin = ArmKinematics(cfg)
    plan = make_plan(cfg)
    t_stops = stop_times(plan)
    noms = {"S0": StageANominal.from_config(cfg), "S0-U": StageANominal.from_config(cfg, SCALE_S0U)}
    res = {sc: [] for sc in scenarios}
    first = {}
    for j, seed in enumerate(seeds):
        t0 = time.perf_counter()
        d = simulate(cfg, plan, seed)
        d_tune = simulate(cfg, plan, seed + 1000)          # independent noise realisation (§13.2 E3)
        for sc in scenarios:
            ests = run_settings(d, d_tune, noms[sc], kin, extras and sc == "S0")
            m = metrics(d, ests, kin, t_stops)
            m["_checks"] = checks(m)
            m["_stage_a"] = stage_a_variants(d, noms[sc])
            if j == 0:
                first[sc] = (d, ests, m)
            res[sc].append(m)
        progress(f"[{'#' * (j + 1)}{'.' * (len(seeds) - j - 1)}] seed {seed}: {time.perf_counter() - t0:.1f} s")
    return {"results": res, "first": first, "t_stops": t_stops, "plan": plan, "kin": kin, "seeds": list(seeds)}


def _stat(vals):
    v = np.asarray(vals, float)
    return float(np.median(v)), float(np.min(v)), float(np.max(v))


def _mmm(vals, digits=3):
    from flexjoint_sim.results import fmt
    med, lo, hi = _stat(vals)
    return f"{fmt(med, digits)} [{fmt(lo, digits)}–{fmt(hi, digits)}]"


def tables(st: dict) -> tuple[dict, dict]:
    from flexjoint_sim.results import fmt, md_table
    res = st["results"]
    data, tab = {"t_stops_s": st["t_stops"], "seeds": st["seeds"]}, {}
    for sc, ms in res.items():
        names = [k for k in ms[0] if not k.startswith("_") and k != "truth"]
        # Table 5.1 analogue
        rows, d51 = [], {}
        for s in names:
            vals = [[m[s][k] for m in ms] for k in ("tcp_pos_mm", "tcp_vel_mm_s", "tcp_acc_mm_s2")]
            ratios = [[m[s][k] / m["Motor"][k] for m in ms] for k in ("tcp_pos_mm", "tcp_vel_mm_s", "tcp_acc_mm_s2")]
            seed = SEED_TABLE_51.get(s)
            sr = [seed[i] / SEED_TABLE_51["Motor"][i] for i in range(3)] if seed else None
            rows.append([s] + [_mmm(v) if np.isfinite(v).all() else "–" for v in vals]
                        + [_mmm(r) if np.isfinite(r).all() else "–" for r in ratios]
                        + ([fmt(x) for x in seed] + [fmt(x) for x in sr] if seed else ["–"] * 6))
            d51[s] = {"values": vals, "ratios_to_motor": ratios}
        tab[f"table51_{sc}"] = md_table(["setting", "pos (mm)", "vel (mm/s)", "acc (mm/s²)", "pos / Motor",
                                         "vel / Motor", "acc / Motor", "seed pos", "seed vel", "seed acc",
                                         "seed pos / Motor", "seed vel / Motor", "seed acc / Motor"], rows)
        # M1 joint RMS
        for key, unit, scale in (("pos_rms", "mrad", 1e3), ("vel_rms", "rad/s", 1.0), ("acc_rms", "rad/s²", 1.0)):
            rows = []
            for s in names:
                arr = np.array([m[s][key] for m in ms]) * scale
                if not np.isfinite(arr).all():
                    continue
                rows.append([s] + [_mmm(arr[:, i]) for i in range(arr.shape[1])])
            tab[f"joints_{key}_{sc}"] = md_table(["setting"] + [f"J{i + 1} ({unit})" for i in range(6)], rows)
        rows = []
        for s in names:
            arr = np.array([m[s]["bias"] for m in ms]) * 1e3
            rows.append([s] + [_mmm(arr[:, i]) for i in GRAVITY_JOINTS])
        tab[f"bias_{sc}"] = md_table(["setting", "J2 bias (mrad)", "J3 bias (mrad)", "J5 bias (mrad)"], rows)
        # vibration
        rows = [["truth", _mmm([m["truth"]["vibration_hz"] for m in ms]),
                 _mmm([m["truth"]["vibration_rms_mm"] for m in ms])]]
        for s in names:
            if "vibration_hz" in ms[0][s]:
                rows.append([s, _mmm([m[s]["vibration_hz"] for m in ms]), _mmm([m[s]["vibration_rms_mm"] for m in ms])])
        tab[f"vibration_{sc}"] = md_table(["setting", "dominant frequency after the stop (Hz)",
                                           "TCP amplitude RMS (mm)"], rows)
        rows = []
        for v in ms[0]["_stage_a"]:
            arr = np.array([m["_stage_a"][v] for m in ms]) * 1e3
            rows.append([v] + [_mmm(arr[:, i]) for i in range(arr.shape[1])])
        tab[f"stage_a_{sc}"] = md_table(["rough estimate q° (stage A)"] + [f"J{i + 1} (mrad)" for i in range(6)], rows)
        # acceptance checks, every seed
        rows, dchk = [], {}
        for name in ms[0]["_checks"]:
            vals = [m["_checks"][name][0] for m in ms]
            ok = [m["_checks"][name][1] for m in ms]
            verdict = "report only" if ok[0] is None else (
                "holds for every seed" if all(ok) else f"fails for {len(ok) - sum(ok)} of {len(ok)} seeds")
            rows.append([name, _mmm(vals), verdict])
            dchk[name] = {"values": vals, "passed": ok}
        tab[f"checks_{sc}"] = md_table(["§13.4 item", "measured, median [min–max] over seeds", "verdict"], rows)
        # M5 EM diagnostics (first seed) and online SPD
        m0 = ms[0]
        rows = []
        for s in names:
            if "em" in m0[s]:
                it = [h["iterations"] for h in m0[s]["em"]]
                mono = min(min(np.diff(h["ll"]) / np.abs(h["ll"][1:])) for h in m0[s]["em"])
                rows.append([s, " / ".join(str(i) for i in it), fmt(mono),
                             " / ".join(fmt(c["R"]) for c in m0[s]["covs"]),
                             " / ".join(fmt(c["Q"][-1][-1]) for c in m0[s]["covs"])])
        tab[f"em_{sc}"] = md_table(["setting (first seed)", "EM iterations J1..J6", "min relative log-likelihood step",
                                    "R J1..J6 (rad²)", "Q[-1,-1] J1..J6"], rows)
        rows = []
        for s in names:
            if "online_min_eig_Q" in ms[0][s]:
                rows.append([s, fmt(min(m[s]["online_min_eig_Q"] for m in ms)),
                             fmt(min(m[s]["online_min_R"] for m in ms)),
                             all(m[s]["online_Q_symmetric"] for m in ms),
                             " / ".join(fmt(float(np.median([m[s]["R_final"][i] for m in ms]))) for i in range(6))])
        tab[f"online_{sc}"] = md_table(["setting", "min eigenvalue of Q_k (all k, joints, seeds)", "min R_k",
                                        "Q_k symmetric", "final R J1..J6 (median)"], rows)
        data[sc] = {"table51": d51, "checks": dchk,
                    "per_seed": [{s: {k: m[s][k] for k in ("pos_rms", "vel_rms", "acc_rms", "pos_max", "bias",
                                                           "tcp_pos_mm", "tcp_vel_mm_s", "tcp_acc_mm_s2",
                                                           "vibration_hz", "covs") if k in m[s]}
                                  | ({"em": [{"iterations": h["iterations"], "converged": h["converged"],
                                              "ll_first": h["ll"][0], "ll_last": h["ll"][-1],
                                              "min_rel_step": float(min(np.diff(h["ll"]) / np.abs(h["ll"][1:])))
                                              if len(h["ll"]) > 1 else None} for h in m[s]["em"]]}
                                     if "em" in m[s] else {})
                                  for s in names} | {"truth": m["truth"], "stage_a": m["_stage_a"]} for m in ms]}
    return data, tab


# --------------------------------------------------------------------------------------------
# figures (Figs. 5.3-5.8 analogues)
# --------------------------------------------------------------------------------------------

COLORS = {"KKF-Offline": "tab:blue", "KKF-Online": "tab:orange", "KKF-OnlineFix": "tab:green", "Motor": "tab:red",
          "truth": "k"}


def plots(st: dict, out: Path, scenario: str = "S0") -> list:
    from flexjoint_sim.results import save_figure
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    out.mkdir(parents=True, exist_ok=True)
    d, ests, m0 = st["first"][scenario]
    ms = st["results"][scenario]
    tz, ts = st["t_stops"]
    dt = 1e-3
    T = d["q_l"].shape[0]
    t = np.arange(T) * dt
    P, V, A = m0["_tcp_truth"]
    files = []
    # Fig 5.3: Y-Z TCP path
    fig, ax = plt.subplots(figsize=(5.5, 5))
    ax.plot(P[:, 1], P[:, 2], color="k", lw=1.5, label="truth")
    for s in MAIN:
        ax.plot(m0[s]["tcp"][0][:, 1], m0[s]["tcp"][0][:, 2], color=COLORS[s], lw=0.8, label=s)
    ax.set_xlabel("Y (m)"), ax.set_ylabel("Z (m)"), ax.set_aspect("equal"), ax.legend(fontsize=7)
    ax.set_title(f"Fig. 5.3 analogue: TCP path ({scenario}, seed {st['seeds'][0]})", fontsize=9)
    files.append(save_figure(fig, out / f"fig5_3_path_{scenario}.png"))
    # Figs 5.4-5.6: joint absolute errors, median and min-max over seeds
    ev = t >= T_EVAL
    for fig_no, key, unit in ((4, "q", "rad"), (5, "dq", "rad/s"), (6, "ddq", "rad/s²")):
        fig, axs = plt.subplots(3, 2, figsize=(10, 8), sharex=True)
        truth = {"q": d["q_l"], "dq": d["dq_l"], "ddq": d["ddq_l"]}[key]
        for s in MAIN:
            e = np.abs(getattr(ests[s], key) - truth)
            for i, ax in enumerate(axs.flat):
                ax.plot(t[ev], e[ev, i], color=COLORS[s], lw=0.6, label=s if i == 0 else None)
                ax.set_title(f"joint {i + 1}", fontsize=8)
        axs[0, 0].legend(fontsize=7)
        for ax in axs[-1]:
            ax.set_xlabel("t (s)")
        fig.suptitle(f"Fig. 5.{fig_no} analogue: joint {'position velocity acceleration'.split()[fig_no - 4]} "
                     f"absolute error ({unit}), {scenario}, seed {st['seeds'][0]}", fontsize=9)
        files.append(save_figure(fig, out / f"fig5_{fig_no}_joint_{key}_{scenario}.png"))
    # Fig 5.7: Y / Z near the stops
    fig, axs = plt.subplots(3, 2, figsize=(10, 8))
    for col, (ax_i, t0, t1) in enumerate(((1, ts - 0.05, ts + 0.25), (2, tz - 0.05, tz + 0.35))):
        w = (t >= t0) & (t <= t1)
        for row, (tru, idx) in enumerate(((P, 0), (V, 1), (A, 2))):
            ax = axs[row, col]
            ax.plot(t[w], tru[w, ax_i], color="k", lw=1.2, label="truth")
            for s in MAIN:
                Y = m0[s]["tcp"][idx]
                ax.plot(t[w], Y[w, ax_i], color=COLORS[s], lw=0.8, label=s)
            ax.set_ylabel(["position (m)", "velocity (m/s)", "acceleration (m/s²)"][row], fontsize=8)
        axs[0, col].set_title(f"{'YZ'[col]} axis, stop at {(ts, tz)[col]:.2f} s", fontsize=9)
    axs[0, 0].legend(fontsize=7)
    fig.suptitle(f"Fig. 5.7 analogue: TCP coming to a stop ({scenario}, seed {st['seeds'][0]})", fontsize=9)
    files.append(save_figure(fig, out / f"fig5_7_stop_{scenario}.png"))
    # Fig 5.8: Cartesian error near the stop, median and min-max over seeds (needs every seed's TCP)
    fig, axs = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    w = (t >= ts - 0.35) & (t <= ts + 0.35)
    for row, lab in enumerate(("position error (mm)", "velocity error (mm/s)", "acceleration error (mm/s²)")):
        ax = axs[row]
        for s in MAIN:
            E = np.array([np.linalg.norm(m[s]["tcp"][row][w] - m["_tcp_truth"][row][w], axis=1) for m in ms]) * 1e3
            ax.plot(t[w], np.median(E, axis=0), color=COLORS[s], lw=0.8, label=s)
            ax.fill_between(t[w], E.min(0), E.max(0), color=COLORS[s], alpha=0.2, lw=0)
        ax.set_ylabel(lab, fontsize=8)
    axs[0].legend(fontsize=7)
    axs[-1].set_xlabel("t (s)")
    fig.suptitle(f"Fig. 5.8 analogue: TCP error at the stop ({scenario}), median and min–max over {len(ms)} seeds",
                 fontsize=9)
    files.append(save_figure(fig, out / f"fig5_8_tcp_error_{scenario}.png"))
    return files


def main(argv=None) -> int:
    from flexjoint_sim.results import run_study
    ap = reproduce_arm_parser()
    a = ap.parse_args(argv)
    scen = tuple(s.strip() for s in a.scenarios.split(",") if s.strip())
    bad = set(scen) - {"S0", "S0-U"}
    if bad or a.seeds < 1:
        ap.error(f"scenarios must be S0 and/or S0-U (got {sorted(bad)}); --seeds >= 1")
    seeds = list(range(a.first_seed, a.first_seed + a.seeds))
    print(f"reproduce_arm: spec 04 §13, scenarios {', '.join(scen)}, {len(seeds)} seeds "
          "(closed loop + 2 records per seed)", flush=True)
    t0 = time.perf_counter()
    st = study(seeds, scen, not a.no_extras, progress=lambda s: print(s, flush=True))
    data, tab = tables(st)
    run_study(a.name, "reproduce_arm", argv, data, tab, seeds=seeds, plot_dir=a.plots, t0=t0,
              plots=lambda figdir: [f for sc in scen for f in plots(st, figdir, sc)],
              summary=[(f"{sc}: Table 5.1 analogue (RMS at the stop, median [min–max] over seeds)",
                        (f"table51_{sc}", f"checks_{sc}")) for sc in scen])
    return 0


if __name__ == "__main__":
    sys.exit(main())
