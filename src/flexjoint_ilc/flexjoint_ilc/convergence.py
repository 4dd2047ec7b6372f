"""Convergence check of the two ILC stages (seed §8.4.3, Figure 8.5; spec 06 §6).

    beta [--nominal-scale Jl=1.15,kj=0.85] [--q-cutoff-hz 30] [--out beta.png]

prints the peaks of |beta_r| (Eq. 8.13) and |beta_u| (Eq. 8.19) for the load-side (L) and
motor-side (M) models, nominal model vs the YAML ("true") plant, and writes a Bode-style plot.
A peak below 1 (0 dB) means monotone convergence of that stage on its own.
"""
from __future__ import annotations

import argparse

import numpy as np

from flexjoint_control.baseline import PIDGains
from flexjoint_sim.model.nominal import parse_scale, robot_model

from .laws import QFilterConfig, beta_curves


def compute(nominal_scale: str = "", q: QFilterConfig | None = None, gains: PIDGains | None = None,
            Ts: float = 1e-3) -> dict:
    true = robot_model("single_joint").nominal
    nom = robot_model("single_joint", None, parse_scale(nominal_scale)).nominal
    return beta_curves(true, nom, gains or PIDGains(), q or QFilterConfig(), Ts)


def plot(b: dict, path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 2, figsize=(9, 6), sharex=True)
    panels = [("beta_r_M", "Reference side ILC – motor side model"), ("beta_u_M", "Torque side ILC – motor side model"),
              ("beta_r_L", "Reference side ILC – load side model"), ("beta_u_L", "Torque side ILC – load side model")]
    for ax, (key, name) in zip(axes.ravel(), panels):
        ax.semilogx(b["w"], 20 * np.log10(np.maximum(b[key], 1e-300)))
        ax.axhline(0.0, color="r", lw=0.8, ls="--")
        ax.set_title(f"{name}\npeak {b['peaks'][key]:.3f} at {b['peak_w'][key]:.0f} rad/s", fontsize=9)
        ax.set_ylim(bottom=max(-200, ax.get_ylim()[0]))
        ax.grid(True, which="both", alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("ω [rad/s]")
    for ax in axes[:, 0]:
        ax.set_ylabel("|β| [dB]")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="beta", description=__doc__.split("\n\n")[0])
    ap.add_argument("--nominal-scale", default="", help="e.g. Jl=1.15,kj=0.85 (nominal = YAML x factors)")
    ap.add_argument("--q-cutoff-hz", type=float, default=30.0)
    ap.add_argument("--q-order", type=int, default=2)
    ap.add_argument("--out", default="beta.png")
    a = ap.parse_args(argv)
    b = compute(a.nominal_scale, QFilterConfig(a.q_cutoff_hz, a.q_order))
    print(f"nominal scale '{a.nominal_scale or 'accurate'}', Q1 Butterworth order {a.q_order} at {a.q_cutoff_hz} Hz")
    for k, v in b["peaks"].items():
        flag = "ok" if v < 1.0 else "NOT CONVERGENT (>= 1)"
        print(f"  {k:9s} peak {v:10.4f} at {b['peak_w'][k]:8.1f} rad/s  {flag}")
    plot(b, a.out, f"β over frequency, nominal scale '{a.nominal_scale or 'accurate'}'")
    print(f"plot: {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
