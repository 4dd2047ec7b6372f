"""Seed ch. 2 / App. B figures of the single-joint model that the README quotes (spec 01 §9 V1-V11).

    python -m flexjoint_sim.reproduce_models [--results DIR]      (make reproduce-ch2)

Writes docs/results/ch2_models.json/.md. Rounding-level quantities (a state-space vs transfer-
function mismatch of ~1e-15) are reported as the bound they meet, not as digits that change with
the CPU.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from .linear_model import characteristic_frequencies, freq_response, ss_freq_response, transfer_functions
from .params import load_single_joint_config
from .results import fmt, md_table, write_result

# spec 01 §2.11 / §9 reference values (the seed / spec column, not measured here)
SPEC_F_AR_HZ, SPEC_F_R_HZ = 10.746, 18.611
SPEC_STATIC = {1.0: 0.108173, 30.0: 0.133820}     # N·m, V11


def energy_drift(substeps: int = 2, seconds: float = 2.0) -> float:
    """Relative energy change with friction, damping and TE off (RK4 at Ts/substeps)."""
    from .single_joint import SingleJointPlant
    cfg = load_single_joint_config(overrides={"plant": {"friction_model": "viscous", "dm": 0.0, "dl": 0.0, "dj": 0.0,
                                                        "Ate": 0.0}, "substeps": substeps})
    pl = SingleJointPlant(cfg)
    pl.reset(x0=(0.08, 10.0, 0.0, 0.0))              # 1 mrad twist + rigid motion (test_single_joint)
    E0 = pl.energy()
    for _ in range(int(round(seconds / cfg.Ts))):
        pl.step(0.0)
    return abs(pl.energy() - E0) / E0


def compute() -> dict:
    from . import lugre
    p = load_single_joint_config().plant
    w_ar, w_r = characteristic_frequencies(p)
    tf = transfer_functions(p)
    f = np.array([0.01, 0.3, 1.0, 5.0, 10.746, 18.611, 50.0, 300.0])
    ss = ss_freq_response(p, f)
    ss_tf = max(float(np.max(np.abs(ss[k] - freq_response(tf[k], f)) / np.abs(freq_response(tf[k], f))))
                for k in ("Pmu", "Plu", "Pmdl", "Pldl"))
    static = {v: float(lugre.static_friction(v, p.friction)) for v in SPEC_STATIC}
    return {"f_ar_hz": w_ar / (2 * np.pi), "f_r_hz": w_r / (2 * np.pi), "ss_vs_tf_rel": ss_tf,
            "static_friction": static, "energy_drift_2s": energy_drift()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="reproduce_models", description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", default=None)
    a = ap.parse_args(argv)
    d = compute()
    st = d["static_friction"]
    dev = max(abs(st[v] - SPEC_STATIC[v]) for v in SPEC_STATIC)
    rows = [["testbed anti-resonance / resonance (V1–V3)", f"{SPEC_F_AR_HZ} Hz / {SPEC_F_R_HZ} Hz",
             f"{d['f_ar_hz']:.3f} / {d['f_r_hz']:.3f} Hz", "`test/sim/test_linear_model.py`"],
            ["state space ≡ transfer functions (V5)", "1e-9",
             "< 1e-9" if d["ss_vs_tf_rel"] < 1e-9 else f"**{fmt(d['ss_vs_tf_rel'])}**", "same"],
            ["static friction F(1), F(30) (V11)", f"{SPEC_STATIC[1.0]:.6f}, {SPEC_STATIC[30.0]:.6f} N·m",
             f"{st[1.0]:.6f}, {st[30.0]:.6f} N·m ("
             + ("equal to 1e-5" if dev < 1e-5 else f"**off by {fmt(dev)}**") + ")",
             "`test/sim/test_lugre.py`"],
            ["energy, friction/damping/TE off, 2 s", "conserved",
             f"relative drift {fmt(d['energy_drift_2s'])} (RK4, 0.5 ms)", "`test/sim/test_single_joint.py`"]]
    table = md_table(["quantity", "seed / spec", "measured here", "where"], rows)
    path = write_result("ch2_models", d, {"readme": table},
                        command="python -m flexjoint_sim.reproduce_models" + ("" if not argv else " " + " ".join(argv)),
                        root=a.results)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
