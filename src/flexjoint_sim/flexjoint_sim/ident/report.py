"""The identification report: FRF measured against the fitted model (magnitude, phase, coherence),
the friction map with its data, and the parameter table with 95 % intervals (Markdown + PNG)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .models import gm_response, static_friction

__all__ = ["plot_frf", "plot_friction", "write_report"]


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_frf(path, frf, fit, joint: str, true_model=None) -> None:
    """Bode plot of the measured G (torque -> motor velocity) and the (B.2) fit, coherence below."""
    plt = _plt()
    f = frf.f
    fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True, gridspec_kw={"height_ratios": [3, 2, 1]})
    ff = np.geomspace(f[0], f[-1], 600)
    curves = [("fit (B.2)", fit.model, "C1", "-")]
    if true_model is not None:
        curves.append(("simulated plant", true_model, "k", ":"))
    ax[0].semilogx(f, 20 * np.log10(np.abs(frf.G)), ".", ms=3, color="C0", label="measured S_ry/S_ur")
    ax[1].semilogx(f, np.degrees(np.angle(frf.G)), ".", ms=3, color="C0")
    for label, m, c, ls in curves:
        G = gm_response(m, ff)
        ax[0].semilogx(ff, 20 * np.log10(np.abs(G)), ls, color=c, label=label)
        ax[1].semilogx(ff, np.degrees(np.angle(G)), ls, color=c)
    ax[2].semilogx(f, frf.coherence, color="C2")
    ax[2].axhline(0.5, color="r", lw=0.8, ls="--")
    ax[0].set_ylabel("|G_m| [dB rad/s/(N m)]")
    ax[1].set_ylabel("phase [deg]")
    ax[2].set_ylabel("coherence")
    ax[2].set_ylim(0, 1.05)
    ax[2].set_xlabel("frequency [Hz]")
    r = fit.roots
    ax[0].set_title(f"{joint}: torque -> motor velocity; f_ar {r['w_ar'] / 2 / np.pi:.3f} Hz, "
                    f"f_r {r['w_r'] / 2 / np.pi:.3f} Hz (fit)", fontsize=10)
    ax[0].legend(fontsize=8)
    for a in ax:
        a.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_friction(path, pts, fit, joint: str, N: float = 1.0) -> None:
    """Static map (B.5) with the measured leg averages (error bars: 2 standard errors)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    v = np.asarray(pts.v)
    vv = np.linspace(-np.abs(v).max(), np.abs(v).max(), 801)
    ax.errorbar(v, pts.F, yerr=2 * np.asarray(pts.F_std), fmt="o", ms=4, label="leg averages (+-2 s.e.)")
    ax.plot(vv, static_friction(vv, fit.Fc, fit.Fs, fit.vs, fit.sigma2), "C1-",
            label=f"(B.5): F_c {fit.Fc:.4g}, F_s {fit.Fs:.4g}, v_s {fit.vs:.3g}, sigma_2 {fit.sigma2:.3g}")
    ax.set_xlabel("motor velocity [rad/s]" + (f" (load scale x{N:g})" if N != 1 else ""))
    ax.set_ylabel("friction torque F [N m, motor side]")
    ax.set_title(f"{joint}: static friction map (spec 01 §8.4)", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _ci(v, ci):
    return f"{v:.5g} [{ci[0]:.4g}, {ci[1]:.4g}]"


def write_report(folder: Path, result: dict, joints: dict, rs, true_models: dict | None = None) -> Path:
    """report.md + frf_<joint>.png + friction_<joint>.png in ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    lines = [f"# Identification report ({result['robot']})", "",
             "Spec 01 §8 (seed Appendix B). Intervals are 95 % from the fit Jacobian (Welch bins are not independent:",
             "they are optimistic). Values not identified keep the base YAML's.", ""]
    for name, j in joints.items():
        lines += [f"## {name}", ""]
        if "frf" in j:
            fit, frf = j["frf"]["fit"], j["frf"]["frf"]
            png = f"frf_{name}.png"
            plot_frf(folder / png, frf, fit, name, (true_models or {}).get(name))
            m = fit.model
            lines += [f"FRF from `{j['frf']['bag']}`: {frf.f.size} bins {frf.band_hz[0]:g}-{frf.band_hz[1]:g} Hz, "
                      f"{frf.n_averages} Welch averages, median coherence {np.median(frf.coherence):.3f}; "
                      f"residual {fit.residual}; fixed {', '.join(fit.fixed) or 'none'}.", "",
                      "| parameter | identified [95 % CI] | initial (B.1) |", "|---|---|---|"]
            for k in ("Jm", "Jl", "kj", "dj", "dm", "dl"):
                lines.append(f"| {k} | {_ci(getattr(m, k), fit.ci95[k])} | {getattr(fit.initial, k):.5g} |")
            r = fit.roots
            lines += ["", f"Anti-resonance {r['w_ar'] / 2 / np.pi:.4f} Hz (zeta {r['zeta_ar']:.3f}), resonance "
                      f"{r['w_r'] / 2 / np.pi:.4f} Hz (zeta {r['zeta_r']:.3f}); read off |G|: "
                      f"{fit.picks['f_ar_hz']:.3f} / {fit.picks['f_r_hz']:.3f} Hz.", ""]
            ml = result["joints"].get(name, {}).get("Ml_ii_at_posture")
            if ml is not None:
                lines += [f"[M_l(q)]_ii at the identification posture (link model): {ml:.4g} kg m^2 against "
                          f"J_l = {m.Jl:.4g}.", ""]
            lines += [f"![FRF {name}]({png})", ""]
        if "friction_sweep" in j:
            fit, pts = j["friction_sweep"]["fit"], j["friction_sweep"]["points"]
            png = f"friction_{name}.png"
            plot_friction(folder / png, pts, fit, name)
            lines += [f"Static friction from `{j['friction_sweep']['bag']}` ({fit.n_points} legs, RMS residual "
                      f"{fit.rms_residual:.2e} N m):", "", "| parameter | identified [95 % CI] |", "|---|---|"]
            for k in ("Fc", "Fs", "vs", "sigma2"):
                lines.append(f"| {k} | {_ci(getattr(fit, k), fit.ci95[k])} |")
            lines += ["", "| v [rad/s] | F [N m] | s.e. |", "|---|---|---|"]
            lines += [f"| {v:.4g} | {F:.5g} | {s:.2g} |" for v, F, s in zip(pts.v, pts.F, pts.F_std)]
            lines += ["", f"![friction {name}]({png})", ""]
        if "sigma0" in j:
            s = j["sigma0"]["sigma0"]
            lines += [f"sigma_0 from `{j['sigma0']['bag']}`: ramp {s.ramp:.4g} "
                      f"(closed form B.13: {s.ramp_closed:.4g}), "
                      f"step {s.step:.4g}, value (mean) {s.value:.4g} N m/rad; displacements ramp "
                      f"{s.ramp_displacement:.3g} rad, step {s.step_displacement:.3g} rad.", ""]
    if result.get("changes"):
        lines += ["## Written to the YAML", "", f"`{result.get('yaml', '')}`:", ""]
        lines += [f"* `{k}` = {v:.6g}" for k, v, _ in result["changes"]]
        lines.append("")
    path = folder / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path
