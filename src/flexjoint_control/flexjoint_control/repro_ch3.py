"""reproduce: spec 02 §8 scenarios S1-S3 (seed Exp. A-C) on the plant core, in process.

    reproduce [--seeds 5] [--plants L,NL] [--scenarios S1,S2,S3] [--r-cap envelope|safe|none]
              [-p N_R:=200 ...] [--out estimation_repro]

* Plants (spec §8.1): L = the linear joint (Eq. 2.13, viscous d_m, no TE) and NL = LuGre friction
  + transmission error, both flexjoint_sim.single_joint.SingleJointPlant built from the one YAML
  with the spec 02 §8 values passed as overrides (R_a = 0.25 m, b_v = 8e-3 rad/s, b_a = 0.03 rad/s^2,
  r_l = 0, 10 RK4 sub-steps, per-accelerometer noise 2 R_a^2 x 3.2841e-3).
* S1/S2: the §8.3.1 quadratic chirp, 0.2 N m, 0.5 -> 50 Hz over 50 s, open loop; one record per
  seed shared by S1 and S2 (as the seed did). S3: the §8.3.2 trajectory tracked by F1/F2 + P-PI
  (flexjoint_control.baseline, gains 30 / 0.3 / 1.0, 'ch6' feedforward), u_s = the command.
* Estimators: §8.4 table, built by ``pipeline.build_filter`` from the same EstimatorSettings the
  node takes (``scenario_settings``), run with the core's batch ``run``.
Writes results.json, results.md (the RMS table beside the seed's §7.1 numbers and checks A1-A11)
and PNG plots (errors, adapted R, bias estimates, S3 tracking error) to --out.
"""
from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from flexjoint_estimation.pipeline import (EstimatorSettings, ModelInfo, build_filter, deflection_noise,
                                           model_from_settings)

from .cli import reproduce_parser

# seed §7.1 (RMS, 1e-3 rad) and the spec §8.8 cross-check, for the side-by-side table
SEED_71 = {"S1": dict(Torsion=0.327, **{"DKF-AG": 0.116, "DKF-A": 0.116, "KKF-AG": 0.105, "KKF-A": 0.181}),
           "S2": dict(Torsion=0.327, **{"DKF-AG": 0.199, "KKF-AG": 0.099}),
           "S3": dict(Torsion=0.384, **{"DKF-AG": 0.215, "KKF-AG": 0.166})}
CROSS_88 = {("S1", "L"): {"Torsion": 0.415, "DKF-AG": 0.012, "DKF-A": 0.012, "KKF-AG": 0.187, "KKF-A": 0.211},
            ("S1", "NL"): {"Torsion": 0.272, "DKF-AG": 0.144, "DKF-A": 0.144, "KKF-AG": 0.196, "KKF-A": 0.210},
            ("S2", "L"): {"Torsion": 0.415, "DKF-AG": 0.195, "KKF-AG": 0.157},
            ("S2", "NL"): {"Torsion": 0.272, "DKF-AG": 2.76, "KKF-AG": 0.193},
            ("S3", "NL"): {"Torsion": 0.396, "DKF-AG": 0.16, "KKF-AG": 0.42},
            ("S3-cal", "NL"): {"Torsion": 0.396, "KKF-AG": 0.172}}
B_V, B_A, R_A = 8.0e-3, 0.030, 0.25          # spec §8.2 / §2.5 (proposed)
VAR_ACC = 3.2841e-3

# "KKF-AG default" is the estimator node's default configuration (EstimatorSettings(), only the
# plant's R_a from the model): no per-scenario setting at all, R11 measured from the data
# (R11_mode deflection, issue 22). The other rows are the literal spec §8.4 configurations.
DEFAULT = "KKF-AG default"
FILTER_OF = {"DKF-AG": "dkf_ag", "DKF-A": "dkf_a", "KKF-AG": "kkf_ag", "KKF-A": "kkf_a", DEFAULT: "kkf_ag"}
SCENARIO_FILTERS = {"S1": ("DKF-AG", "DKF-A", "KKF-AG", "KKF-A", DEFAULT), "S2": ("DKF-AG", "KKF-AG", DEFAULT),
                    "S3": ("DKF-AG", "KKF-AG", DEFAULT), "S3-cal": ("KKF-AG",)}
LITERAL = {sc: tuple(n for n in v if n != DEFAULT) for sc, v in SCENARIO_FILTERS.items()}


def plant_overrides(plant: str, substeps: int = 10) -> dict:
    """Overrides of the packaged single_joint.yaml that give the spec 02 §8.1/§8.2 plants."""
    if plant not in ("L", "NL"):
        raise ValueError(f"plant must be L or NL, got {plant!r}")
    ov = {"substeps": int(substeps),
          "plant": {"r_l": 0.0, "te_phase": 0.0},
          "sensors": {"R_a": R_A, "gyro_bias": B_V, "accel_bias": B_A, "gyro_noise_var": 2.5251e-5,
                      "accel_noise_var": 2.0 * R_A ** 2 * VAR_ACC, "gyro_bias_rw_var": 0.0,
                      "accel_bias_rw_var": 0.0, "noise": True},
          "disturbances": {"dfm_amplitude": 0.0, "spring_enabled": False}}
    if plant == "L":
        ov["plant"].update(friction_model="viscous", Ate=0.0)
    return ov


def plant_config(plant: str, substeps: int = 10):
    from flexjoint_sim.params import load_single_joint_config
    return load_single_joint_config(None, plant_overrides(plant, substeps))


def scenario_settings(scenario: str, name: str, **extra) -> EstimatorSettings:
    """Spec §8.4 row as estimator-node parameters (usable with ros2 run ... --params-file)."""
    kind = FILTER_OF[name]
    s = dict(filter=kind, config_overrides=json.dumps({"sensors": {"R_a": R_A}}))
    if name == DEFAULT:
        s.update(extra)
        return EstimatorSettings.from_mapping(s)
    s["R11_mode"] = "fixed"                       # §8.4: R as the table gives it
    if scenario == "S1":
        s["beta"] = 1.0
    elif scenario in ("S2", "S3"):
        s.update(adapt_R=True, N_R=1000.0 if scenario == "S2" else 5000.0, adapt_mode="full",
                 R_cap_profile="envelope")
        if kind.startswith("dkf"):
            s.update(Q="1e-4,1e-4,0.1", nominal_scale="Jl=1.2,kj=1.2")
        else:
            s.update(Q="3.2841e-3,1e-4,0.1", beta=0.5)
    elif scenario == "S3-cal":
        s.update(Q="3.2841e-3,1e-2,1e-5", R="1e-4,2.5251e-5", beta=0.5)
    else:
        raise ValueError(f"unknown scenario {scenario!r}")
    s.update(extra)
    return EstimatorSettings.from_mapping(s)


# ---------------------------------------------------------------------------------------- data
def chirp_torque(duration_s: float = 50.0, Ts: float = 1e-3, amp=0.2, f0=0.5, f1=50.0):
    """§8.3.1: u = 0.2 sin(2 pi [f0 t + (f1 - f0) t^3 / (3 T^2)])."""
    t = np.arange(int(round(duration_s / Ts))) * Ts
    return t, amp * np.sin(2 * np.pi * (f0 * t + (f1 - f0) * t ** 3 / (3 * duration_s ** 2)))


_FIELDS = ("th_m_enc", "dth_m_enc", "th_l_enc", "gyro", "a1", "a2", "th_l", "dth_l",
           "gyro_bias", "accel_bias")


def _record(plant, n, torque):
    out = {f: np.empty(n) for f in _FIELDS}
    u_rec = np.empty(n)
    cols = [out[f] for f in _FIELDS]
    for k in range(n):
        s = plant.sense()
        for c, f in zip(cols, _FIELDS):
            c[k] = getattr(s, f)
        u_rec[k] = plant.step(torque(k, s))
    out["u"] = u_rec
    return out


def simulate_chirp(plant: str, seed: int, duration_s: float = 50.0, substeps: int = 10) -> dict:
    from flexjoint_sim.single_joint import SingleJointPlant
    cfg = plant_config(plant, substeps)
    t, u = chirp_torque(duration_s, cfg.Ts)
    p = SingleJointPlant(cfg, seed=seed)
    d = _record(p, len(t), lambda k, s: u[k])
    d["t"] = t
    d["R_a"] = cfg.sensors.R_a
    d["N"] = cfg.plant.N
    return d


def simulate_tracking(plant: str, seed: int, duration_s: float = 30.0, substeps: int = 10) -> dict:
    from .baseline import BaselineController, NominalJoints, PIDGains
    from flexjoint_sim.single_joint import SingleJointPlant
    from flexjoint_sim.trajectory import kkf_tracking_trajectory
    cfg = plant_config(plant, substeps)
    tr = kkf_tracking_trajectory(cfg.Ts)
    n = min(len(tr), int(round(duration_s / cfg.Ts)))
    ctrl = BaselineController(NominalJoints.from_params(cfg.plant), PIDGains(30.0, 0.3, 1.0), cfg.Ts,
                              cfg.plant.torque_limit, "ch6")
    ctrl.load_plan(tr.p[:, None])
    ctrl.reset()
    p = SingleJointPlant(cfg, seed=seed)
    buf_m, buf_d = np.zeros(1), np.zeros(1)

    def torque(k, s):
        buf_m[0], buf_d[0] = s.th_m_enc, s.dth_m_enc
        return float(ctrl.step(k, buf_m, buf_d).u[0])

    d = _record(p, n, torque)
    d["t"] = tr.t[:n]
    d["theta_ld"] = tr.p[:n]
    d["R_a"] = cfg.sensors.R_a
    d["N"] = cfg.plant.N
    return d


# ---------------------------------------------------------------------------------------- runs
def run_filter(settings: EstimatorSettings, d: dict, model: ModelInfo | None = None) -> dict:
    model = model or model_from_settings(settings)
    f = build_filter(settings.filter, settings, model)
    acc = (d["a1"] + d["a2"]) / (2.0 * d["R_a"])                  # Eq. (2.37)
    adapt = settings.adapt_R or settings.adapt_Q
    if settings.filter.startswith("kkf"):
        dn = deflection_noise(settings, model)       # the node's measured R11 (R11_mode deflection)
        r11 = None if dn is None else dn.schedule(d["th_m_enc"] / model.N, d["gyro"],
                                                  int(round(settings.t_switch_s / model.Ts)))
        if f.deflection:             # deflection state: its (sigma^2, tau_c) per sample, R11 the encoder's
            r = f.run(d["th_m_enc"], acc, d["gyro"], record_R=True, deflection=dn.deflection_schedule)
        else:
            r = f.run(d["th_m_enc"], acc, d["gyro"] if f.use_gyro else None,
                      record_R=adapt or dn is not None, R11=r11)
    else:
        r = f.run(d["th_m_enc"], d["u"], d["gyro"] if f.use_gyro else None, acc, record_R=adapt)
    return r


def rms(e) -> float:
    e = np.asarray(e, float)
    return float(np.sqrt(np.mean(e * e)))


def _band_time(est, true, t, tol=0.10):
    """Time after which |est - true| <= tol |true| holds to the end (nan if never)."""
    bad = np.abs(est - true) > tol * abs(true)
    if not bad.any():
        return float(t[0])
    last = np.nonzero(bad)[0][-1]
    return float(t[last + 1]) if last + 1 < len(t) else math.nan


def metrics(theta_hat, d, r: dict | None = None, name: str = "") -> dict:
    e = theta_hat - d["th_l_enc"]
    t = d["t"]
    m = {"rms": rms(e), "max": float(np.max(np.abs(e))), "rms_true": rms(theta_hat - d["th_l"])}
    if r is not None:
        last = t >= t[-1] - 5.0 + 1e-9
        for b, key in (("b_a", "accel_bias"), ("b_v", "gyro_bias")):
            if np.all(np.isnan(r[b])):
                continue
            true = float(d[key][-1])
            m[f"{b}_final_err"] = float(np.mean(r[b][last]) - true)
            m[f"{b}_final_rel"] = m[f"{b}_final_err"] / true
            m[f"{b}_t_band"] = _band_time(r[b], true, t)
        if "R_diag" in r:
            R = r["R_diag"]
            j = np.argmax(R, axis=0)
            m["R_peak"] = [float(R[j[i], i]) for i in range(R.shape[1])]
            m["R_peak_t"] = [float(t[j[i]]) for i in range(R.shape[1])]
    if "theta_ld" in d:
        act = d["th_l_enc"] - d["theta_ld"]
        m["track_rms_actual"] = rms(act)
        m["track_est_err_rms"] = rms((theta_hat - d["theta_ld"]) - act)
        m["track_corr"] = float(np.corrcoef(theta_hat - d["theta_ld"], act)[0, 1])
    return m


def run_case(scenario: str, plant: str, seed: int, data: dict, sst: float = 0.0,
             keep: bool = False, r_cap: str | None = None, overrides: dict | None = None,
             default_overrides: dict | None = None) -> dict:
    """All filters of one scenario on one record. Returns {name: metrics} (+ series if keep).
    r_cap: the S2/S3 R cap profile instead of the §8.4 'envelope'; overrides: further estimator
    parameters for the S2/S3 filters (spec §8.6 sensitivity runs: nominal_scale, N_R, adapt_mode;
    nominal_scale reaches the DKF only, as the KKF has no plant model); default_overrides: parameters
    of the "KKF-AG default" row over the node's defaults (an opt-in mode, e.g. deflection_model)."""
    out = {}
    tors = data["th_m_enc"] / data["N"]
    out["Torsion"] = metrics(tors, data)
    series = {"t": data["t"], "Torsion": tors - data["th_l_enc"]}
    for name in SCENARIO_FILTERS[scenario]:
        extra = {"steady_state_tol": sst} if sst and scenario in ("S1", "S3-cal") else {}
        if name == DEFAULT:
            extra = dict(default_overrides or {})  # the node's defaults, whatever the study
        elif scenario in ("S2", "S3"):
            if r_cap:
                extra["R_cap_profile"] = r_cap
            for k, v in (overrides or {}).items():
                if k != "nominal_scale" or FILTER_OF[name].startswith("dkf"):
                    extra[k] = v
        s = scenario_settings(scenario, name, **extra)
        r = run_filter(s, data)
        out[name] = metrics(r["theta_l"], data, r, name)
        out[name]["ratio_motor"] = out[name]["rms"] / out["Torsion"]["rms"]
        if keep:
            series[name] = r["theta_l"] - data["th_l_enc"]
            series[name + ":b_a"], series[name + ":b_v"] = r["b_a"], r["b_v"]
            if "R_diag" in r:
                series[name + ":R"] = r["R_diag"]
            if "theta_ld" in data:
                series[name + ":track"] = r["theta_l"] - data["theta_ld"]
    if keep:
        series["b_true"] = (float(data["accel_bias"][-1]), float(data["gyro_bias"][-1]))
        if "theta_ld" in data:
            series["track_actual"] = data["th_l_enc"] - data["theta_ld"]
            series["track_motor"] = tors - data["theta_ld"]
        out["_series"] = series
    return out


def run_all(plants=("L", "NL"), scenarios=("S1", "S2", "S3"), seeds=(0, 1, 2, 3, 4),
            chirp_s: float = 50.0, track_s: float = 30.0, sst: float = 0.0, substeps: int = 10,
            verbose: bool = True, r_cap: str | None = None, overrides: dict | None = None,
            default_overrides: dict | None = None) -> dict:
    """{(scenario, plant): {"runs": [per-seed metrics], "series": seed-0 series}}."""
    res = {}
    for plant in plants:
        for seed in seeds:
            t0 = time.perf_counter()
            if "S1" in scenarios or "S2" in scenarios:
                d = simulate_chirp(plant, seed, chirp_s, substeps)
                for sc in ("S1", "S2"):
                    if sc in scenarios:
                        r = run_case(sc, plant, seed, d, sst, keep=seed == seeds[0], r_cap=r_cap,
                                     overrides=overrides, default_overrides=default_overrides)
                        _store(res, sc, plant, r)
            if "S3" in scenarios or "S3-cal" in scenarios:
                d = simulate_tracking(plant, seed, track_s, substeps)
                for sc in ("S3", "S3-cal") if "S3" in scenarios else ("S3-cal",):
                    r = run_case(sc, plant, seed, d, sst, keep=seed == seeds[0], r_cap=r_cap,
                                 overrides=overrides, default_overrides=default_overrides)
                    _store(res, sc, plant, r)
            if verbose:
                print(f"  plant {plant}, seed {seed}: {time.perf_counter() - t0:.1f} s", flush=True)
    return res


def _store(res, sc, plant, r):
    e = res.setdefault((sc, plant), {"runs": [], "series": None})
    if "_series" in r:
        e["series"] = r.pop("_series")
    e["runs"].append(r)


def aggregate(res) -> dict:
    """Monte-Carlo mean / std of every scalar metric, and (median, min, max) of the RMS and of the
    ratio to motor-only under the keys 'rms_mmm' / 'ratio_motor_mmm'."""
    agg = {}
    for key, e in res.items():
        a = {}
        for name in e["runs"][0]:
            vals = {}
            for run in e["runs"]:
                for mk, mv in run[name].items():
                    vals.setdefault(mk, []).append(mv)
            a[name] = {mk: (np.mean(v, axis=0).tolist(), np.std(v, axis=0).tolist())
                       for mk, v in vals.items()}
            for mk in ("rms", "ratio_motor"):
                if mk in vals:
                    a[name][mk + "_mmm"] = (float(np.median(vals[mk])), float(np.min(vals[mk])),
                                            float(np.max(vals[mk])))
        agg[key] = a
    return agg


def _m(agg, sc, plant, name, metric="rms"):
    try:
        return agg[(sc, plant)][name][metric][0]
    except KeyError:
        return None


def checks(agg, r_cap: str | None = None) -> list:
    """Spec §8.7(b) A1-A11 on the Monte-Carlo means: (id, case, passed, robust, detail).
    The S2/S3 checks are defined for the §8.4 configuration (cap 'envelope', no overrides): under
    another cap or with overrides (r_cap 'sensitivity') they are report-only."""
    out = []

    def add(cid, case, ok, robust, detail):
        if ok is not None:
            out.append((cid, case, bool(ok), robust, detail))

    for pl in ("L", "NL"):
        g = lambda sc, n, m="rms": _m(agg, sc, pl, n, m)  # noqa: E731
        if g("S1", "Torsion") is not None:
            worst = max(g("S1", n) for n in LITERAL["S1"])
            add("A1", f"S1-{pl}", worst < g("S1", "Torsion"), True,
                f"max filter {worst * 1e3:.4f} < Torsion {g('S1', 'Torsion') * 1e3:.4f} mrad")
            add("A2", f"S1-{pl}", g("S1", "KKF-AG") < g("S1", "KKF-A"), True,
                f"KKF-AG {g('S1', 'KKF-AG') * 1e3:.4f} < KKF-A {g('S1', 'KKF-A') * 1e3:.4f}")
            dd = abs(g("S1", "DKF-AG") - g("S1", "DKF-A"))
            add("A3", f"S1-{pl}", dd <= 0.1 * g("S1", "DKF-A"), True,
                f"|DKF-AG - DKF-A| {dd * 1e3:.4f} <= 0.1 DKF-A {0.1 * g('S1', 'DKF-A') * 1e3:.4f}")
            add("A11", f"S1-{pl}", g("S1", "KKF-AG") < g("S1", "DKF-AG") and
                g("S1", "KKF-AG") < g("S1", "Torsion") / 3, False,
                f"KKF-AG {g('S1', 'KKF-AG') * 1e3:.4f}, DKF-AG {g('S1', 'DKF-AG') * 1e3:.4f}, "
                f"Torsion/3 {g('S1', 'Torsion') / 3 * 1e3:.4f}")
        if g("S2", "Torsion") is not None and g("S1", "Torsion") is not None:
            add("A4", f"S2-{pl}", g("S2", "DKF-AG") > g("S1", "DKF-AG"), True,
                f"DKF-AG S2 {g('S2', 'DKF-AG') * 1e3:.4f} > S1 {g('S1', 'DKF-AG') * 1e3:.4f}")
            add("A5", f"S2-{pl}", g("S2", "KKF-AG") <= 1.25 * g("S1", "KKF-AG"), True,
                f"KKF-AG S2 {g('S2', 'KKF-AG') * 1e3:.4f} <= 1.25 x S1 {g('S1', 'KKF-AG') * 1e3:.4f}")
        if g("S2", "Torsion") is not None:
            add("A6", f"S2-{pl}", g("S2", "KKF-AG") < g("S2", "DKF-AG"), pl == "L",
                f"KKF-AG {g('S2', 'KKF-AG') * 1e3:.4f} < DKF-AG {g('S2', 'DKF-AG') * 1e3:.4f}")
            for n in ("DKF-AG", "KKF-AG"):
                ra, rv = g("S2", n, "b_a_final_rel"), g("S2", n, "b_v_final_rel")
                add("A7", f"S2-{pl} {n}", abs(ra) <= 0.1 and abs(rv) <= 0.1,
                    not (pl == "NL" and n == "DKF-AG"),
                    f"b_a {ra * 100:+.1f} %, b_v {rv * 100:+.1f} % of the true bias (last 5 s)")
            td = g("S2", "DKF-AG", "R_peak_t")
            tk = g("S2", "KKF-AG", "R_peak_t")
            add("A8", f"S2-{pl}", 25 <= td[2] <= 35 and 25 <= tk[0] <= 35, pl == "L",
                f"DKF R(3,3) peak at {td[2]:.1f} s, KKF R(1,1) peak at {tk[0]:.1f} s")
        if g("S3-cal", "Torsion") is not None:
            add("A9", f"S3-cal-{pl}", g("S3-cal", "KKF-AG") < 0.6 * g("S3-cal", "Torsion"), True,
                f"KKF-AG {g('S3-cal', 'KKF-AG') * 1e3:.4f} < 0.6 Torsion "
                f"{0.6 * g('S3-cal', 'Torsion') * 1e3:.4f}")
        if g("S3", "Torsion") is not None:
            add("A10", f"S3-{pl}", g("S3", "KKF-AG") < g("S3", "DKF-AG") < g("S3", "Torsion"), False,
                f"KKF-AG {g('S3', 'KKF-AG') * 1e3:.4f}, DKF-AG {g('S3', 'DKF-AG') * 1e3:.4f}, "
                f"Torsion {g('S3', 'Torsion') * 1e3:.4f}")
        # issue 22: the node's default configuration, on every seed (worst seed, not the mean)
        if g("S3", "Torsion") is not None and g("S3", DEFAULT) is not None:
            med, lo, hi = agg[("S3", pl)][DEFAULT]["ratio_motor_mmm"]
            add("D1", f"S3-{pl}", hi <= 0.6, True,
                f"{DEFAULT} / motor-only: median {med:.3f}, worst seed {hi:.3f} <= 0.6")
        for sc in ("S1", "S2"):
            if g(sc, "Torsion") is not None and g(sc, DEFAULT) is not None:
                d_, k_ = agg[(sc, pl)][DEFAULT]["rms_mmm"][0], agg[(sc, pl)]["KKF-AG"]["rms_mmm"][0]
                add("D2", f"{sc}-{pl}", d_ <= k_, True,
                    f"{DEFAULT} median {d_ * 1e3:.4f} <= literal §8.4 KKF-AG {k_ * 1e3:.4f} mrad")
    if r_cap not in (None, "envelope"):     # a §8.6 sensitivity run: S2/S3 checks are report-only
        out = [(c, case, ok, robust and not (case.startswith("S2") or case.startswith("S3-L")
                                             or case.startswith("S3-NL")), d)
               for c, case, ok, robust, d in out]
    return out


COLS = ("Torsion", "DKF-AG", "DKF-A", "KKF-AG", "KKF-A", DEFAULT)


def table_md(agg, n_seeds: int) -> str:
    lines = [f"RMS of theta_l_hat - theta_l,s (load encoder), 1e-3 rad, median (min–max) over {n_seeds} "
             "seed(s); [seed §7.1 figure annotation] and (spec §8.8 cross-check, one seed). Torsion is "
             f"motor-only, theta_m,s / N. {DEFAULT}: the node's defaults.", "",
             "| case | " + " | ".join(COLS) + " |", "|---|" + "---|" * len(COLS)]
    for sc in ("S1", "S2", "S3", "S3-cal"):
        for pl in ("L", "NL"):
            if (sc, pl) not in agg:
                continue
            cells = []
            for c in COLS:
                v = agg[(sc, pl)].get(c)
                if v is None:
                    cells.append("–")
                    continue
                md, lo, hi = v["rms_mmm"]
                cell = f"{md * 1e3:.3f} ({lo * 1e3:.3f}–{hi * 1e3:.3f})"
                ref = SEED_71.get(sc, {}).get(c)
                if ref is not None:
                    cell += f" [{ref:.3f}]"
                cc = CROSS_88.get((sc, pl), {}).get(c)
                if cc is not None:
                    cell += f" ({cc:g})"
                cells.append(cell)
            lines.append(f"| {sc}-{pl} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def detail_md(agg) -> str:
    lines = ["| case | filter | max abs err (1e-3 rad) | RMS vs true (1e-3 rad) | b_a final err | "
             "b_v final err | b_a / b_v in ±10 % after (s) | R peaks (value @ s) |",
             "|---|---|---|---|---|---|---|---|"]
    for (sc, pl), a in agg.items():
        for name, m in a.items():
            if name == "Torsion":
                continue
            f = lambda k, s=1.0, fmt="{:.3f}": (fmt.format(m[k][0] * s) if k in m else "–")  # noqa: E731
            rp = ""
            if "R_peak" in m:
                rp = ", ".join(f"{v:.3g} @ {t:.1f}" for v, t in zip(m["R_peak"][0], m["R_peak_t"][0]))
            ba = f"{m['b_a_final_rel'][0] * 100:+.1f} %" if "b_a_final_rel" in m else "–"
            bv = f"{m['b_v_final_rel'][0] * 100:+.1f} %" if "b_v_final_rel" in m else "–"
            lines.append(f"| {sc}-{pl} | {name} | {f('max', 1e3)} | {f('rms_true', 1e3)} | {ba} | {bv} | "
                         f"{f('b_a_t_band', 1, '{:.1f}')} / {f('b_v_t_band', 1, '{:.1f}')} | {rp} |")
    for (sc, pl), a in agg.items():
        if sc == "S3" or sc == "S3-cal":
            for name, m in a.items():
                if "track_rms_actual" in m:
                    lines.append(f"\n{sc}-{pl} {name}: actual tracking error RMS "
                                 f"{m['track_rms_actual'][0] * 1e3:.3f} mrad, tracking-error estimation "
                                 f"error RMS {m['track_est_err_rms'][0] * 1e3:.3f} mrad, correlation "
                                 f"{m['track_corr'][0]:.3f}")
    return "\n".join(lines)


def default_md(agg, n_seeds: int) -> str:
    """The node's default KKF-AG against motor-only and the literal §8.4 KKF-AG, per case."""
    lines = [f"RMS in 1e-3 rad and ratio to motor-only (theta_m,s / N), median (min–max) over {n_seeds} "
             "seed(s)", "",
             "| case | motor-only θm/N | literal §8.4 KKF-AG | default KKF-AG | default / motor-only |",
             "|---|---|---|---|---|"]
    for sc in ("S1", "S2", "S3"):
        for pl in ("L", "NL"):
            a = agg.get((sc, pl), {})
            if DEFAULT not in a:
                continue
            c = lambda n, k="rms_mmm", f=1e3, d=3: "{:.{d}f} ({:.{d}f}–{:.{d}f})".format(  # noqa: E731
                *(x * f for x in a[n][k]), d=d)
            lines.append(f"| {sc}-{pl} | {c('Torsion')} | {c('KKF-AG')} | {c(DEFAULT)} | "
                         f"{c(DEFAULT, 'ratio_motor_mmm', 1.0)} |")
    return "\n".join(lines)


def ordering_md(agg) -> str:
    """The seed's orderings (spec §8.7 a), stated from the medians of this run, per plant."""
    out = []
    for sc, exp in (("S1", "Exp. A"), ("S2", "Exp. B"), ("S3", "Exp. C")):
        names = ("KKF-AG", "DKF-AG", "Torsion")
        for pl in ("L", "NL"):
            a = agg.get((sc, pl))
            if not a or any(n not in a for n in names):
                continue
            v = [a[n]["rms_mmm"][0] for n in names]
            holds = v[0] < v[1] < v[2]
            order = " < ".join(n for _, n in sorted(zip(v, names)))
            out.append(f"* {exp} ({sc}-{pl}): the seed's KKF-AG < DKF-AG < Torsion "
                       f"{'holds' if holds else 'does **not** hold'}; measured {order} "
                       f"({', '.join(f'{n} {x * 1e3:.3f}' for n, x in zip(names, v))} mrad, medians; "
                       "literal §8.4 settings).")
    return "\n".join(out)


def checks_md(cks) -> str:
    lines = ["| check | case | result | class | measured |", "|---|---|---|---|---|"]
    for cid, case, ok, robust, detail in cks:
        lines.append(f"| {cid} | {case} | {'pass' if ok else 'FAIL'} | "
                     f"{'robust' if robust else 'report-only'} | {detail} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    from .repro_ch3_plots import plots
    ap = reproduce_parser()
    a = ap.parse_args(argv)
    plants = tuple(p.strip() for p in a.plants.split(",") if p.strip())
    scen = tuple(s.strip() for s in a.scenarios.split(",") if s.strip())
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    print(f"spec 02 §8 reproduction: plants {plants}, scenarios {scen}, {a.seeds} seed(s)", flush=True)

    def _pairs(items):
        out = {}
        for item in items:
            sep = ":=" if ":=" in item else "="
            if sep not in item:
                ap.error(f"parameter {item!r} is not name:=value")
            k, v = item.split(sep, 1)
            out[k.strip()] = v.strip()
        return out
    overrides, default_overrides = _pairs(a.param), _pairs(a.default_param)
    try:                                                        # unknown names / bad values fail here
        if overrides:
            scenario_settings("S2", "DKF-AG", **overrides)
        if default_overrides:
            scenario_settings("S1", DEFAULT, **default_overrides)
    except ValueError as e:
        ap.error(str(e))
    res = run_all(plants, scen, tuple(range(a.seeds)), a.chirp_s, sst=a.steady_state_tol, r_cap=a.r_cap,
                  overrides=overrides, default_overrides=default_overrides)
    agg = aggregate(res)
    cks = checks(agg, a.r_cap if not overrides else "sensitivity")
    tables = dict(main=table_md(agg, a.seeds), default=default_md(agg, a.seeds), orderings=ordering_md(agg),
                  detail=detail_md(agg), checks=checks_md(cks))
    md = "\n\n".join(tables.values())
    print()
    print(md)
    (out / "results.md").write_text(md + "\n")
    if a.result:
        from flexjoint_sim.results import write_result
        cmd = "reproduce " + " ".join(argv if argv is not None else sys.argv[1:])
        js0 = {f"{sc}-{pl}": v for (sc, pl), v in agg.items()}
        paths = write_result(a.result, {"metrics": js0, "chirp_s": a.chirp_s,
                                        "checks": [dict(id=c[0], case=c[1], passed=c[2], robust=c[3],
                                                        measured=c[4]) for c in cks]},
                             tables, command=cmd.strip(), seeds=list(range(a.seeds)))
        print(f"result file: {paths}")
    js = {f"{sc}-{pl}": v for (sc, pl), v in agg.items()}
    (out / "results.json").write_text(json.dumps(
        {"seeds": a.seeds, "chirp_s": a.chirp_s, "metrics": js, "seed_7_1": SEED_71,
         "checks": [dict(id=c[0], case=c[1], passed=c[2], robust=c[3], measured=c[4]) for c in cks],
         "wall_s": time.perf_counter() - t0}, indent=1))
    if not a.no_plots:
        files = plots(res, out)
        print(f"\nplots: {', '.join(str(f) for f in files)}")
    print(f"wrote {out / 'results.md'} and {out / 'results.json'} in {time.perf_counter() - t0:.1f} s")
    failed = [c for c in cks if c[3] and not c[2]]
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
