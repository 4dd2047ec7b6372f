"""Figures of the ch. 4 end-effector study (repro_ch4): Figs. 4.3, 4.5, 4.6, 4.9 analogues."""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from flexjoint_sim.results import save_figure

from .repro_ch4 import MAIN

# --------------------------------------------------------------------------------------------
# figures (Figs. 4.3, 4.5, 4.6, 4.9 analogues; error bands over seeds)
# --------------------------------------------------------------------------------------------

COLORS = {"truth": "k", MAIN: "tab:blue", "B1 sensor position": "tab:orange", "B2 sensor velocity": "tab:orange",
          "B3 open-loop IMU": "tab:red", "B4 history replay": "tab:green"}


def _rpy(R):
    import pinocchio as pin
    return np.unwrap(np.array([pin.rpy.matrixToRpy(x) if np.isfinite(x).all() else np.full(3, np.nan) for x in R]),
                     axis=0)


def plots(st: dict, out: Path, mode: str = "R") -> list:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    out.mkdir(parents=True, exist_ok=True)
    files = []
    first = st["modes"][mode]["first"]
    seed = st["seeds"][0]
    figs = {"S1": ("4_3", "S1 P2P + delayed vision"), "S2a": ("4_5", "S2a square + PSD"),
            "S2b": ("4_6", "S2b circle + PSD"), "S3": ("4_9", "S3 curve + 2-marker PSD")}
    for s, (no, title) in figs.items():
        if s not in first:
            continue
        rec, ser = first[s]
        t = np.arange(rec.T) * rec.Ts
        axes = list(rec.axes)
        fig, axs = plt.subplots(3, len(axes), figsize=(4 * len(axes), 8), sharex=True)
        tr = rec.truth
        for c, a in enumerate(axes):
            ax = axs[0, c]
            ax.plot(t, tr.p_tcp[:, a], "k", lw=1.2, label="truth")
            ax.plot(t, ser["B1 sensor position"].p_tcp[:, a], color="tab:orange", lw=0.7, label="sensor (held)")
            ax.plot(t, ser[MAIN].p_tcp[:, a], color="tab:blue", lw=0.8, label="MD-KKF")
            ax.set_title(f"position {'XYZ'[a]} (m)", fontsize=8)
            ax = axs[1, c]
            ax.plot(t, ser["B2 sensor velocity"].v_tcp[:, a], color="tab:orange", lw=0.4, label="sensor-differentiated")
            ax.plot(t, tr.v_tcp[:, a], "k", lw=1.2, label="truth")
            ax.plot(t, ser[MAIN].v_tcp[:, a], color="tab:blue", lw=0.8, label="MD-KKF")
            lim = 1.5 * np.abs(tr.v_tcp[:, a]).max() + 0.02
            ax.set_ylim(-lim, lim)
            ax.set_title(f"TCP velocity {'XYZ'[a]} (m/s)", fontsize=8)
        rt, re = _rpy(tr.R), _rpy(ser[MAIN].R)
        for c in range(min(3, len(axes))):
            ax = axs[2, c]
            i = c if len(axes) == 3 else (1, 2)[c]          # PSD scenarios: pitch (S3 turns about y), yaw
            ax.plot(t, (re[:, i] - rt[:, i]) * 1e3, color="tab:blue", lw=0.8, label="MD-KKF")
            ax.plot(t, (_rpy(ser["B3 open-loop IMU"].R)[:, i] - rt[:, i]) * 1e3, color="tab:red", lw=0.6,
                    label="open-loop IMU")
            ax.set_title(f"{('roll', 'pitch', 'yaw')[i]} error (mrad)", fontsize=8)
            ax.set_xlabel("t (s)")
        axs[0, 0].legend(fontsize=7)
        axs[1, 0].legend(fontsize=7)
        axs[2, 0].legend(fontsize=7)
        fig.suptitle(f"Fig. {no.replace('_', '.')} analogue: {title} (Mode {mode}, seed {seed})", fontsize=9)
        files.append(save_figure(fig, out / f"fig{no}_{s}_{mode}.png"))
    # error norms over time, median and min-max over the seeds, per scenario (E1, E2, E4, E6, E8)
    ps = st["modes"][mode]["per_seed"]
    scen = [s for s in ps[0] if not s.startswith("_") and "_err" in ps[0][s]]
    fig, axs = plt.subplots(len(scen), 3, figsize=(13, 2.3 * len(scen)), squeeze=False)
    for row, s in enumerate(scen):
        t = np.arange(len(ps[0][s]["_err"]["vel"])) * 1e-3
        for col, (keys, unit) in enumerate(((("pos", "pos_B1"), "position error (mm)"),
                                            (("vel", "vel_B2", "vel_B3"), "velocity error (mm/s)"),
                                            (("rot",), "orientation error (mrad)"))):
            ax = axs[row, col]
            for key, col_, lab in (("pos", "tab:blue", "MD-KKF"), ("pos_B1", "tab:orange", "B1 sensor"),
                                   ("vel", "tab:blue", "MD-KKF"), ("vel_B2", "tab:orange", "B2 differentiated"),
                                   ("vel_B3", "tab:red", "B3 open loop"), ("rot", "tab:blue", "MD-KKF")):
                if key not in keys:
                    continue
                E = np.array([r[s]["_err"][key] for r in ps]) * 1e3
                if key in ("vel_B2", "pos_B1"):
                    E = _smooth(E, 10)
                with warnings.catch_warnings():         # steps before the filter starts are NaN
                    warnings.simplefilter("ignore", RuntimeWarning)
                    lo, mid, hi = np.nanmin(E, 0), np.nanmedian(E, 0), np.nanmax(E, 0)
                ax.fill_between(t, lo, hi, color=col_, alpha=0.2, lw=0)
                ax.plot(t, mid, color=col_, lw=0.7, label=lab)
            ax.set_yscale("log")
            ax.set_title(f"{s}: {unit}", fontsize=8)
            if row == 0:
                ax.legend(fontsize=6)
    for ax in axs[-1]:
        ax.set_xlabel("t (s)")
    fig.suptitle(f"Mode {mode}: error norms, median and min–max over {len(ps)} seeds (B1/B2: 10 ms means)", fontsize=9)
    files.append(save_figure(fig, out / f"errors_{mode}.png"))
    # MD-KKF vs B4 over the delays (median and min-max over seeds)
    if "S1" in ps[0] and ps[0]["S1"]["_delays"]:
        fig, axs = plt.subplots(1, 2, figsize=(9, 3.5))
        Ds = list(ps[0]["S1"]["_delays"])
        for est, col in (("MD-KKF online gains", "tab:blue"), ("B4 history replay", "tab:green"),
                         ("MD-KKF off-line", "tab:purple"), ("B1 sensor position", "tab:orange")):
            for ax, key in zip(axs, ("pos_rms", "vel_rms")):
                if est == "B1 sensor position" and key == "vel_rms":
                    continue
                v = np.array([[r["S1"]["_delays"][D][est][key] for D in Ds] for r in ps]) * 1e3
                ax.errorbar(Ds, np.median(v, 0), yerr=[np.median(v, 0) - v.min(0), v.max(0) - np.median(v, 0)],
                            marker="o", color=col, label=est, capsize=3)
        axs[0].set_ylabel("position RMS (mm)")
        axs[1].set_ylabel("velocity RMS (mm/s)")
        for ax in axs:
            ax.set_xlabel("vision delay (ms)")
            ax.set_yscale("log")
            ax.legend(fontsize=6)
        fig.suptitle(f"S1, Mode {mode}: MD-KKF vs history replay (B4), median and min–max over {len(ps)} seeds",
                     fontsize=9)
        files.append(save_figure(fig, out / f"b4_delays_{mode}.png"))
    return files


def _smooth(E, n):
    k = np.ones(n) / n
    return np.array([np.convolve(e, k, "same") for e in E])
