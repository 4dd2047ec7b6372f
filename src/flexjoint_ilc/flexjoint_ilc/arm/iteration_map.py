"""Measured iteration map of the arm's decoupled ILC: why the load-side reference stage grows
(docs/ilc_arm.md, "Why the load-side reference stage grows"; issue 17).

    reproduce_ch9 --iteration-map [--path ch5_square] [--plan initial|trq3]
    python -m flexjoint_ilc.arm.iteration_map (the same)

The per-joint beta check (arm.convergence, spec 06 §6, §9.2) predicts convergence from decoupled
two-mass joint models. The plant is the coupled arm. This module measures, on the twin, how one
iteration responds to a small change of the plan, and builds from that the learning map itself:

    x_k = (rho_k, tau_nl,k) per joint;  x_{k+1} = T x_k + const    (laws (9.10)-(9.11), fixed gains)

    T(f) = [[Q + Gamma_r R_rho,  Gamma_r R_tau],
            [Gamma_u U_rho,      Q + Gamma_u U_tau]]            (12 x 12 per frequency f)

with R = d(Q e)/dx (e = q_ld - q_l, the reference stage's correction) and U = d(Q L_u e_p)/dx (the
torque stage's, e_p from P_lu s^2 as in the trainer), estimated column by column: one run per input
(joint i's plan position or plan torque perturbed by band-limited noise, + and - to cancel even-order
nonlinearity), cross-spectra of the input against the corrections the trainer's own functions
compute from the perturbed and the base record (H1 estimate, scipy.signal.csd). The learning signal
is the simulator's truth (the RB-B signal): this isolates the plant and the laws from the estimator.

A spectral radius of T above 1 at a frequency means the learning diverges there geometrically,
whatever the decoupled beta says. The map is only as good as the linearisation: each input's
nonlinearity |d(+x) + d(-x)| / |d(+x) - d(-x)| is reported beside it. The command measures the arm
as configured, with the spec's passive load-friction option and without friction, and runs each
load-side setting's campaign (truth signal) on each as the check (docs/ilc_arm.md reads the outcome).
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# gains of each setting in the map: (gamma_r, gamma_u); the hybrid at its latched (9.12) values
# (gamma_u floor 0.2 -> gamma_r = 1 - 0.8 * 0.2, spec 06 §5.4) and at its first update (0.2, 1)
MAP_SETTINGS = {"RefILC(L)": (1.0, 0.0), "TrqILC(L)": (0.0, 1.0),
                "RefILC(L)+TrqILC(L), latched (0.84, 0.2)": (0.84, 0.2),
                "RefILC(L)+TrqILC(L), first update (0.2, 1)": (0.2, 1.0)}


@dataclass(frozen=True)
class MapConfig:
    path: str = "ch5_square"
    # rad, plan position perturbation: ~70 load-side encoder counts on J1, the size of the ILC's own
    # updates; at 1e-4 the resting J4's stiction dominates the response
    rho_rms: float = 3e-4
    tau_rms_fraction: float = 2e-3  # plan torque perturbation, fraction of each joint's torque limit
    f_max_hz: float = 40.0         # excitation band cap
    excite_over_cutoff: float = 2.0  # excitation band of joint i's inputs: this x its Q cut-off
    nperseg: int = 1024            # Welch segment (~1 Hz resolution at 1 kHz)
    seed: int = 0                  # excitation noise and plant noise seed
    band_hz: tuple = (0.5, 18.0)   # frequencies reported: every input excited (2 x the lowest cut-off, 9 Hz)


def excitation(Ns: int, Ts: float, f_max: float, rms: float, rng) -> np.ndarray:
    """Band-limited noise, zero at both ends of the record (Tukey window), scaled to `rms`."""
    from scipy import signal
    b, a = signal.butter(4, f_max, fs=1.0 / Ts)
    x = signal.filtfilt(b, a, rng.standard_normal(Ns)) * signal.windows.tukey(Ns, 0.2)
    return x * (rms / np.sqrt(np.mean(x ** 2)))


def corrections(rec, nom, qs, Ts: float) -> tuple:
    """(Q e, Q L_u e_p) of a record with the truth signal, per joint: the trainer's two corrections."""
    from ..laws import model_following_error, q_filter_joints, torque_correction
    e = rec.desired - rec.truth["q_l"]
    mu = rec.command - rec.plan_effort
    e_p = model_following_error(nom, "Plu_s2", mu, rec.truth["ddq_l"], Ts)
    return q_filter_joints(e, qs, Ts), torque_correction(nom, "Plu_s2", e_p, qs, Ts)


def measure(cfg: MapConfig, plan=None, columns=None, verbose: bool = True, twin_setup=None) -> dict:
    """R and U (outputs x inputs x frequencies, complex) around `plan` (default plan 0). Inputs are
    numbered rho_1..rho_n, tau_1..tau_n; `columns` measures a subset (the others stay 0)."""
    from scipy import signal

    from ..trainer import Plan
    from .campaign import task
    from .trainer import ArmTrainerConfig, arm_nominal
    from .twin import ArmTwin
    ap, plan0, _, _, _, _ = task(cfg.path)
    plan = plan0 if plan is None else plan
    nom, tau_lim = arm_nominal({})
    qs = ArmTrainerConfig().q_filters(nom)
    twin = ArmTwin(twin_setup)                      # twin_setup: e.g. plant YAML overrides (ArmTwinSetup)
    Ts, (Ns, n) = ap.Ts, ap.q.shape
    base = twin.run_iteration(0, cfg.seed, ap.q, plan)
    cr0, cu0 = corrections(base, nom, qs, Ts)
    f = None
    R = U = None
    nonlin, du_max = np.zeros((2, 2 * n)), np.zeros(2 * n)
    t0 = time.monotonic()
    for col in (range(2 * n) if columns is None else columns):
        kind, i = ("rho", col) if col < n else ("tau", col - n)
        rms = cfg.rho_rms if kind == "rho" else cfg.tau_rms_fraction * tau_lim[i]
        # band: twice joint i's Q cut-off (Q <= 0.06 beyond), at most f_max; wider, the controller's
        # F2 F1 (four derivatives of a plan position) saturates the torque
        f_top = min(cfg.f_max_hz, cfg.excite_over_cutoff * qs[i].cutoff_hz)
        x = excitation(Ns, Ts, f_top, rms, np.random.default_rng([cfg.seed, col]))   # per column
        resp = []
        for sign in (1.0, -1.0):
            pos, eff = plan.positions.copy(), plan.effort.copy()
            (pos if kind == "rho" else eff)[:, i] += sign * x
            rec = twin.run_iteration(0, cfg.seed, ap.q, Plan(pos, eff, plan.joint_names, Ts, {}))
            cr, cu = corrections(rec, nom, qs, Ts)
            resp.append((np.hstack([cr - cr0, cu - cu0]), rec.command - base.command))
        (dp, up), (dm, um) = resp
        d = 0.5 * (dp - dm)                         # odd part: the linear response to +x
        for b, blk in enumerate((slice(0, n), slice(n, 2 * n))):      # reference / torque corrections
            nonlin[b, col] = np.linalg.norm((dp + dm)[:, blk]) / max(np.linalg.norm((dp - dm)[:, blk]), 1e-300)
        du_max[col] = float(np.max(np.abs(0.5 * (up - um)) / tau_lim))
        f, pxx = signal.welch(x, fs=1.0 / Ts, nperseg=cfg.nperseg)
        if f[0] == 0.0:
            pxx[0] = np.inf                         # DC: the tapered noise has none; keep H finite (0)
        _, pxy = signal.csd(x[:, None], d, fs=1.0 / Ts, nperseg=cfg.nperseg, axis=0)
        H = pxy / pxx[:, None]                      # (freq, 2n outputs)
        if R is None:
            R = np.zeros((n, 2 * n, f.size), complex)
            U = np.zeros((n, 2 * n, f.size), complex)
        R[:, col, :], U[:, col, :] = H[:, :n].T, H[:, n:].T
        if verbose:
            print(f"  input {kind}_{i + 1}: nonlinearity (reference / torque correction) {nonlin[0, col]:.3f} / "
                  f"{nonlin[1, col]:.3f}, max |du|/limit {du_max[col]:.3g} "
                  f"({time.monotonic() - t0:.0f} s)", flush=True)
    Qf = np.array([q.magnitude(2 * np.pi * f, Ts) for q in qs])         # (n, freq), zero-phase: real
    return {"f": f, "R": R, "U": U, "Q": Qf, "nonlinearity": nonlin, "du_max_over_limit": du_max,
            "cutoffs_hz": [q.cutoff_hz for q in qs], "n": n}


def iteration_matrix(m: dict, g_r: float, g_u: float) -> np.ndarray:
    """T(f), shape (freq, 2n, 2n), for gains gamma_r, gamma_u on every joint."""
    n, nf = m["n"], m["f"].size
    T = np.zeros((nf, 2 * n, 2 * n), complex)
    for j in range(nf):
        Qd = np.diag(m["Q"][:, j])
        T[j, :n, :] = g_r * m["R"][:, :, j]
        T[j, n:, :] = g_u * m["U"][:, :, j]
        T[j, :n, :n] += Qd
        T[j, n:, n:] += Qd
    return T


def active(T: np.ndarray, g_r: float, g_u: float) -> np.ndarray:
    """The block of the stage(s) that learn: with one gain 0 the map is block-triangular and the held
    stage only contributes its Q_i (X_{k+1} = Q X_k, eigenvalues Q_i(f) -> 1 at low f: held, not grown)."""
    n = T.shape[-1] // 2
    if g_u == 0.0:
        return T[..., :n, :n]
    if g_r == 0.0:
        return T[..., n:, n:]
    return T


def spectral(T: np.ndarray) -> np.ndarray:
    return np.max(np.abs(np.linalg.eigvals(T)), axis=1)


def analyse(m: dict, band=MapConfig.band_hz) -> dict:
    """Per setting: max spectral radius of T in the band and where; per joint: the decoupled part
    |Q_i + R_ii| (the measured analogue of beta_r on joint i alone)."""
    f = m["f"]
    sel = (f >= band[0]) & (f <= band[1])
    out = {"settings": {}, "joints": []}
    for name, (g_r, g_u) in MAP_SETTINGS.items():
        T = active(iteration_matrix(m, g_r, g_u)[sel], g_r, g_u)
        r = spectral(T)
        k = int(np.argmax(r))
        w, V = np.linalg.eig(T[k])
        v = np.abs(V[:, int(np.argmax(np.abs(w)))])
        if T.shape[-1] < 2 * m["n"]:                  # one stage: pad the mode to rho_1..n, tau_1..n
            v = np.concatenate([v, np.zeros(m["n"])] if g_u == 0.0 else [np.zeros(m["n"]), v])
        out["settings"][name] = {"gamma_r": g_r, "gamma_u": g_u, "max_radius": float(r[k]),
                                 "f_at_max_hz": float(f[sel][k]),
                                 "band_above_1_hz": _above(f[sel], r),
                                 "mode": (v / v.max()).tolist()}       # |eigenvector| over rho_1..n, tau_1..n
    n = m["n"]
    for i in range(n):
        diag = np.abs(m["Q"][i] + m["R"][i, i])[sel]
        k = int(np.argmax(diag))
        out["joints"].append({"joint": i + 1, "q_cutoff_hz": m["cutoffs_hz"][i], "ref_decoupled_max": float(diag[k]),
                              "f_at_max_hz": float(f[sel][k]),
                              "nonlinearity_rho": float(m["nonlinearity"][0, i]),     # Q e of a rho input
                              "nonlinearity_tau": float(m["nonlinearity"][1, n + i])})  # Q L_u e_p of a tau input
    return out


def _above(f, r) -> list:
    """[f_lo, f_hi] of the frequencies whose radius exceeds 1 (empty if none)."""
    hit = f[r > 1.0]
    return [] if hit.size == 0 else [float(hit.min()), float(hit.max())]


# the plants compared: the arm's YAML as it is (load friction r_l F at the motor velocity, seed (2.21),
# spec 01 §3.4 default), the spec's passive option (a second LuGre at the load velocity), no friction
PLANTS = {"default": {},
          "load friction at load velocity": {"drive": {"load_friction_velocity": "load"}},
          "no friction": {"friction": {"enabled": False}}}
CAMPAIGN_SETTINGS = ("RefILC(L)", "TrqILC(L)", "RefILC(L)+TrqILC(L)")


def campaign(path: str, setting: str, iterations: int, seed: int, overrides: dict | None = None) -> dict:
    """One setting's twin campaign with the truth signal and no update rejected (the check beside
    the map): per iteration TCP RMS and each joint's learning error RMS. It is run_arm_campaign's own
    loop (beta check, learning from the record as its bag carries it back), so the figures are those
    of `campaign --twin` with the same options."""
    import math

    from .campaign import ArmCampaignConfig, run_arm_campaign
    from .trainer import ArmTrainerConfig
    cfg = ArmCampaignConfig(name="iteration_map", path=path, iterations=iterations, base_seed=seed,
                            trainer=ArmTrainerConfig(setting=setting, learning_signal="truth",
                                                     reject_growth_factor=math.inf),
                            plant_overrides=dict(overrides or {}))
    its = run_arm_campaign(cfg, verbose=False)["iterations"]
    tcp = [m["tcp_rms"] for m in its]
    lo = min(4, iterations - 2)
    return {"tcp_rms": tcp, "e_rms_joint": [m["e_rms_joint"] for m in its], "growth_from_k": lo,
            "growth_per_iteration": float((tcp[-1] / tcp[lo]) ** (1.0 / (iterations - 1 - lo)))}


LOW_BAND_HZ = 2.0      # below: the estimate's own low band (the IMU informs accelerations only)


def estimate_errors(path: str, iterations: int, seed: int, overrides: dict | None = None,
                    stage_a_friction: str = "coulomb") -> dict:
    """The hybrid learning from the ch. 5 estimate (RB-A): per iteration each joint's true learning
    error q_ld - q_l and the estimate's error q_hat - q_l (RMS), the signal the reference stage reads,
    and below LOW_BAND_HZ the estimate's error beside stage A's (q_l^o - q_l). Its own loop, since
    run_arm_campaign does not keep the estimate; like it, it learns from the record as the bag
    carries it back (as_recorded), so it follows the RB-A campaign to the bit."""
    import math

    from flexjoint_estimation.arm.stages import lowpass

    from .bagio import as_recorded
    from .campaign import task
    from .record import iteration_metrics
    from .trainer import ARM_HYBRID, ArmTrainerConfig, load_side_signal, train_arm
    from .twin import ArmTwin, ArmTwinSetup
    ap, plan, ref, kin, _, _ = task(path)
    twin = ArmTwin(ArmTwinSetup(config_overrides=dict(overrides or {})))
    tr = ArmTrainerConfig(setting=ARM_HYBRID, reject_growth_factor=math.inf, stage_a_friction=stage_a_friction)
    rms = lambda x: np.sqrt(np.mean(x ** 2, axis=0)).tolist()     # noqa: E731
    out = {"stage_a_friction": stage_a_friction, "low_band_hz": LOW_BAND_HZ, "tcp_rms": [], "e_true": [],
           "e_estimate": [], "e_estimate_low": [], "e_stage_a_low": []}
    for k in range(iterations):
        rec = twin.run_iteration(k, seed + k, ap.q, plan)
        out["tcp_rms"].append(iteration_metrics(rec, ref, kin)["tcp_rms"])
        q_l = rec.truth["q_l"]
        rec = as_recorded(rec)
        q_hat, _, sig = load_side_signal(rec, tr)
        low = lambda x: lowpass(x - q_l, LOW_BAND_HZ, rec.Ts, True)     # noqa: E731  zero phase
        out["e_true"].append(rms(ap.q - q_l))
        out["e_estimate"].append(rms(q_hat - q_l))
        out["e_estimate_low"].append(rms(low(q_hat)))
        out["e_stage_a_low"].append(rms(low(sig["stage_a"])))
        plan = train_arm(rec, tr)
    return out


def tables(maps: dict, camps: dict, beta_path: list | None, cfg: MapConfig, est: dict | None = None) -> dict:
    from flexjoint_sim.results import md_table
    lo, hi = cfg.band_hz
    n = len(beta_path) if beta_path else 6
    kind = [f"ρ{i + 1}" for i in range(n)] + [f"τ{i + 1}" for i in range(n)]
    lin_rows = []
    for plant, a in maps.items():
        nl = np.asarray(a["nonlinearity"])
        own = [nl[0, c] if c < n else nl[1, c] for c in range(2 * n)]        # the input's own stage
        lin_rows.append([plant, f"**{max(own):.3f}**", f"{np.median(own):.3f}"]
                        + [f"{v:.2f}" for v in own])
    linear = md_table(["plant", "max", "median"] + kind, lin_rows)
    srows = []
    for plant, a in maps.items():
        nl = max(a["own_nonlinearity"])
        for name, s in a["settings"].items():
            srows.append([plant, f"{nl:.2f}", name, f"**{s['max_radius']:.3f}**", f"{s['f_at_max_hz']:.1f}",
                          _band(s["band_above_1_hz"]), _mode(s["mode"])])
    settings = md_table(["plant", "max nonlinearity (linear map valid if ≪ 1)", "setting (γ_r, γ_u)",
                         f"max spectral radius of T, {lo:g}–{hi:g} Hz", "at (Hz)", "radius > 1 over (Hz)",
                         "dominant mode there (abs(v) ≥ 0.3, largest first)"], srows)
    jrows = []
    for i in range(n):
        row = [f"J{i + 1}", "–" if beta_path is None else f"{beta_path[i]['beta_r_L']:.3f}"]
        for plant, a in maps.items():
            j = a["joints"][i]
            row.append(f"{j['ref_decoupled_max']:.3f} at {j['f_at_max_hz']:.1f} Hz")
        jrows.append(row)
    joints = md_table(["joint", "β_r,L predicted (decoupled model, path)"]
                      + [f"measured max abs(Q_i + R_ii), {p}" for p in maps], jrows)
    crows = []
    for (plant, name), c in camps.items():
        e0, e9 = np.asarray(c["e_rms_joint"][0]), np.asarray(c["e_rms_joint"][-1])
        kb = int(np.argmin(c["tcp_rms"]))
        crows.append([plant, name, f"{c['tcp_rms'][0] * 1e3:.3f}", f"{c['tcp_rms'][kb] * 1e3:.3f} (k = {kb})",
                      f"{c['tcp_rms'][-1] * 1e3:.3f}", f"{c['growth_per_iteration']:.3f}"]
                     + [f"{x * 1e6:.0f} → {y * 1e6:.0f}" for x, y in zip(e0, e9)])
    c0 = next(iter(camps.values()))
    kl, kg = len(c0["tcp_rms"]) - 1, c0["growth_from_k"]
    camp_t = md_table(["plant", "setting (truth signal)", "TCP RMS k = 0 (mm)", "lowest (mm)", f"k = {kl} (mm)",
                       f"growth per iteration, k = {kg} → {kl}"]
                      + [f"J{i + 1} e RMS k = 0 → {kl} (µrad)" for i in range(n)], crows)
    out = {"linearity": linear, "spectral_radius": settings, "joints": joints, "campaigns": camp_t}
    if est:
        erows, lrows = [], []
        for label, e in est.items():
            plant, fr = label.split(" | ")
            for k in range(len(e["tcp_rms"])):
                erows.append([plant, fr, k, f"{e['tcp_rms'][k] * 1e3:.3f}"]
                             + [f"{a * 1e6:.0f} / {b * 1e6:.0f}" for a, b in zip(e["e_true"][k], e["e_estimate"][k])])
                lrows.append([plant, fr, k] + [f"{a * 1e6:.0f} / {b * 1e6:.0f}"
                                               for a, b in zip(e["e_estimate_low"][k], e["e_stage_a_low"][k])])
        out["estimate"] = md_table(["plant", "stage A friction", "k", "TCP RMS (mm)"]
                                   + [f"J{i + 1}: e / estimate error RMS (µrad)" for i in range(n)], erows)
        lo_hz = next(iter(est.values()))["low_band_hz"]
        out["estimate_low_band"] = md_table(
            ["plant", "stage A friction", "k"]
            + [f"J{i + 1}: estimate / stage A error below {lo_hz:g} Hz (µrad)" for i in range(n)], lrows)
    return out


def _band(b) -> str:
    return "–" if not b else f"{b[0]:.1f}–{b[1]:.1f}"


def _mode(v) -> str:
    n = len(v) // 2
    names = [f"ρ{i + 1}" for i in range(n)] + [f"τ{i + 1}" for i in range(n)]
    order = [i for i in np.argsort(v)[::-1] if v[i] >= 0.3]
    return ", ".join(f"{names[i]} {v[i]:.2f}" for i in order)


def plot(ms: dict, camps: dict, path: Path, band=MapConfig.band_hz) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4))
    for ls, (plant, m) in zip(("-", "--", ":"), ms.items()):
        f = m["f"]
        sel = (f >= band[0]) & (f <= band[1])
        for c, (name, (g_r, g_u)) in zip("C0 C1 C2 C3".split(), MAP_SETTINGS.items()):
            r = spectral(active(iteration_matrix(m, g_r, g_u), g_r, g_u))[sel]
            ax.plot(f[sel], r, ls, color=c, label=f"{name} [{plant}]")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("spectral radius of the iteration map T(f)")
    ax.legend(fontsize=6)
    ax.grid(alpha=0.3)
    for ls, plant in zip(("-", "--", ":"), ms):
        for c, name in zip("C0 C1 C2".split(), CAMPAIGN_SETTINGS):
            if (plant, name) in camps:
                v = np.asarray(camps[(plant, name)]["tcp_rms"]) * 1e3
                bx.plot(np.arange(v.size), v, ls, color=c, marker="o", ms=3, label=f"{name} [{plant}]")
    bx.set_xlabel("iteration k")
    bx.set_ylabel("TCP RMS (mm), truth signal")
    bx.legend(fontsize=6)
    bx.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    from flexjoint_sim.results import results_dir, write_result

    from .campaign import ArmCampaignConfig, check_convergence
    from .twin import ArmTwinSetup
    p = argparse.ArgumentParser(prog="reproduce_ch9 --iteration-map", description=__doc__.split("\n\n")[0])
    p.add_argument("--path", default=MapConfig.path)
    p.add_argument("--seed", type=int, default=MapConfig.seed)
    p.add_argument("--rho-rms", type=float, default=MapConfig.rho_rms, help="plan position perturbation, rad RMS")
    p.add_argument("--tau-rms-fraction", type=float, default=MapConfig.tau_rms_fraction,
                   help="plan torque perturbation, RMS as a fraction of each joint's torque limit")
    p.add_argument("--iterations", type=int, default=10, help="iterations of the check campaigns")
    p.add_argument("--name", default="ch9_iteration_map")
    p.add_argument("--results", default=None, help="result folder (default docs/results)")
    p.add_argument("--no-plots", action="store_true")
    argv = sys.argv[1:] if argv is None else list(argv)
    a = p.parse_args(argv)
    if not (a.rho_rms > 0 and a.tau_rms_fraction > 0):
        p.error("--rho-rms and --tau-rms-fraction must be > 0")
    if a.iterations < 3:
        p.error("--iterations must be >= 3")
    cfg = MapConfig(path=a.path, seed=a.seed, rho_rms=a.rho_rms, tau_rms_fraction=a.tau_rms_fraction)
    root = Path(a.results) if a.results else results_dir()
    t = time.monotonic()
    ms, maps, camps = {}, {}, {}
    for plant, over in PLANTS.items():
        setup = ArmTwinSetup(config_overrides=over)
        print(f"[{plant}] measuring the iteration map around plan 0 of {cfg.path} (24 perturbed runs) ...",
              flush=True)
        ms[plant] = measure(cfg, twin_setup=setup)
        res = analyse(ms[plant], cfg.band_hz)
        nl = ms[plant]["nonlinearity"]
        n = ms[plant]["n"]
        res["nonlinearity"] = nl.tolist()
        res["own_nonlinearity"] = [float(nl[0, c] if c < n else nl[1, c]) for c in range(2 * n)]
        res["du_max_over_limit"] = ms[plant]["du_max_over_limit"].tolist()
        maps[plant] = res
        for name in CAMPAIGN_SETTINGS:
            print(f"[{plant}] {name} campaign, truth signal, {a.iterations} iterations ...", flush=True)
            camps[(plant, name)] = campaign(cfg.path, name, a.iterations, cfg.seed, over)
            c = camps[(plant, name)]
            print(f"    TCP RMS {c['tcp_rms'][0] * 1e3:.3f} -> {c['tcp_rms'][-1] * 1e3:.3f} mm", flush=True)
    est = {}
    plant = "load friction at load velocity"                # where RB-B converges and RB-A does not
    for fr in ("coulomb", "lugre"):                          # (5.3)'s friction term, and the LuGre reading
        print(f"[{plant}] the hybrid learning from the ch. 5 estimate (RB-A, stage A friction {fr}): its error "
              "per iteration ...", flush=True)
        est[f"{plant} | {fr}"] = estimate_errors(cfg.path, a.iterations, cfg.seed, PLANTS[plant], fr)
    beta_path = check_convergence(ArmCampaignConfig(path=cfg.path))["path"]     # the decoupled prediction
    data = {"config": {k: getattr(cfg, k) for k in cfg.__dataclass_fields__}, "plants": PLANTS, "maps": maps,
            "campaigns": {f"{pl} | {nm}": c for (pl, nm), c in camps.items()}, "estimate_errors": est}
    path = write_result(a.name, data, tables(maps, camps, beta_path, cfg, est),
                        command="reproduce_ch9 --iteration-map" + ("" if not argv else " " + " ".join(argv)),
                        seeds=[cfg.seed], root=root)
    print(f"wrote {path} ({time.monotonic() - t:.0f} s)")
    if not a.no_plots:
        print(f"  {plot(ms, camps, root / a.name / 'iteration_map.png', cfg.band_hz)}")
    for plant, res in maps.items():
        for nm, s in res["settings"].items():
            print(f"  [{plant}] {nm}: max radius {s['max_radius']:.3f} at {s['f_at_max_hz']:.1f} Hz "
                  f"(max nonlinearity {max(res['own_nonlinearity']):.3f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
