"""Figures of the ch. 3 load-side estimation study (repro_ch3): errors, R, bias and tracking per case."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from flexjoint_sim.results import save_figure

from .repro_ch3 import SCENARIO_FILTERS, rms


def plots(res, out: Path) -> list:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    files = []
    for (sc, pl), e in res.items():
        s = e["series"]
        if s is None:
            continue
        names = ["Torsion"] + list(SCENARIO_FILTERS[sc])
        fig, axs = plt.subplots(len(names), 1, figsize=(8, 1.7 * len(names)), sharex=True)
        axs = np.atleast_1d(axs)
        for ax, n in zip(axs, names):
            ax.plot(s["t"], s[n] * 1e3, lw=0.5)
            ax.set_ylabel(f"{n}\n1e-3 rad", fontsize=8)
            ax.set_ylim(-2, 2)
            ax.grid(alpha=0.3)
            ax.set_title(f"{n}: RMS {rms(s[n]) * 1e3:.3f}e-3 rad", fontsize=8)
        axs[-1].set_xlabel("t (s)")
        fig.suptitle(f"{sc}-{pl}: load-position estimation error (estimate - load encoder), seed 0")
        files.append(save_figure(fig, out / f"{sc}_{pl}_errors.png", dpi=90))
        rk = [n for n in SCENARIO_FILTERS[sc] if n + ":R" in s]
        if rk:
            nr = sum(s[n + ":R"].shape[1] for n in rk)
            fig, axs = plt.subplots(nr, 1, figsize=(8, 1.6 * nr), sharex=True)
            i = 0
            for n in rk:
                for j in range(s[n + ":R"].shape[1]):
                    axs[i].plot(s["t"], s[n + ":R"][:, j], lw=0.7)
                    axs[i].set_ylabel(f"{n}\nR({j + 1},{j + 1})", fontsize=8)
                    axs[i].grid(alpha=0.3)
                    i += 1
            axs[-1].set_xlabel("t (s)")
            fig.suptitle(f"{sc}-{pl}: adapted measurement-noise covariance (cf. seed Fig. 3.7)")
            files.append(save_figure(fig, out / f"{sc}_{pl}_R.png", dpi=90))
            fig, axs = plt.subplots(2, 1, figsize=(8, 4), sharex=True)
            ba, bv = s["b_true"]
            for n in SCENARIO_FILTERS[sc]:
                axs[0].plot(s["t"], s[n + ":b_v"], lw=0.8, label=n)
                axs[1].plot(s["t"], s[n + ":b_a"], lw=0.8, label=n)
            axs[0].axhline(bv, color="k", ls="--", lw=0.8, label="true bias")
            axs[1].axhline(ba, color="k", ls="--", lw=0.8, label="true bias")
            axs[0].set_ylabel("gyro bias (rad/s)")
            axs[1].set_ylabel("acc bias (rad/s²)")
            axs[0].set_ylim(0, 0.015)
            axs[1].set_ylim(0, 0.06)
            axs[0].legend(fontsize=7)
            axs[1].set_xlabel("t (s)")
            fig.suptitle(f"{sc}-{pl}: bias estimates (cf. seed Fig. 3.8)")
            files.append(save_figure(fig, out / f"{sc}_{pl}_bias.png", dpi=90))
        if "track_actual" in s and sc == "S3-cal":
            fig, ax = plt.subplots(figsize=(8, 3))
            ax.plot(s["t"], s["track_motor"] * 1e3, lw=0.6, label="using theta_m,s / N")
            ax.plot(s["t"], s["track_actual"] * 1e3, lw=0.6, label="actual (load encoder)")
            ax.plot(s["t"], s["KKF-AG:track"] * 1e3, lw=0.6, label="KKF-AG estimate")
            ax.set_ylim(-0.8, 0.8)
            ax.set_ylabel("tracking error (1e-3 rad)")
            ax.set_xlabel("t (s)")
            ax.legend(fontsize=7)
            ax.grid(alpha=0.3)
            fig.suptitle(f"{sc}-{pl}: load tracking error, actual vs estimated (cf. seed Fig. 3.11)")
            files.append(save_figure(fig, out / f"{sc}_{pl}_tracking.png", dpi=90))
    return files
