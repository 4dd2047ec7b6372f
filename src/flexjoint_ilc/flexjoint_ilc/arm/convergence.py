"""Per-joint convergence check of the two ILC stages on the arm (seed §9.4.2; spec 06 §6, §9.2).

For every joint i, |beta_r| (8.13) and |beta_u| (8.19) of the decoupled joint model (Eqs. 2.31-2.32)
with the nominal M_n,i against "true" joint models whose load inertia is M_l,ii(q) over a set of
postures: the postures the task visits ('path') and random postures inside the joint limits
('workspace'). Each set is represented by its distinct extreme and quantile inertias. A stage
whose worst peak is >= 1 is not monotonically convergent on that joint, and the campaign refuses
to run it (as the single joint does, spec 06 §6).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from flexjoint_control.baseline import PIDGains
from flexjoint_sim.model.nominal import NominalJoints

from ..laws import QFilterConfig, beta_curves, joint_gains

# the stage each setting runs, per side: (reference stage key, torque stage key) of beta_curves
STAGE_KEYS = {"RefILC(L)": ("beta_r_L",), "TrqILC(L)": ("beta_u_L",),
              "RefILC(L)+TrqILC(L)": ("beta_r_L", "beta_u_L"), "RefILC(M)+TrqILC(M)": ("beta_r_M", "beta_u_M")}
QUANTILES = (0.0, 0.1, 0.25, 0.5, 0.75, 0.9, 1.0)


def inertia_sets(robot, q_path: np.ndarray, q_min, q_max, n_random: int = 200, seed: int = 0) -> dict:
    """{'path': diag M_l(q) along q_path (every 10th sample), 'workspace': at random postures}."""
    rng = np.random.default_rng(seed)
    qs = rng.uniform(np.asarray(q_min, float), np.asarray(q_max, float), size=(n_random, len(q_min)))
    return {"path": np.array([np.diag(robot.M_l(q)) for q in q_path[::10]]),
            "workspace": np.array([np.diag(robot.M_l(q)) for q in qs])}


def arm_beta(nominal: NominalJoints, gains: PIDGains, qs, Ts: float, sets: dict, w=None,
             true: NominalJoints | None = None) -> dict:
    """{set: [per joint {beta key: worst peak over the set's inertias}, plus the inertia range]}.
    `true`: the plant's joint models (default: the nominal ones), whose M_l,ii is replaced by each
    posture's value; the learner's nominal model and the controller gains are fixed."""
    n = nominal.n
    true = nominal if true is None else true
    qs = [qs] * n if isinstance(qs, QFilterConfig) else list(qs)
    out = {}
    for name, Ml in sets.items():
        per = []
        for i in range(n):
            worst: dict = {}
            values = np.unique(np.quantile(Ml[:, i], QUANTILES))
            for Jl in values:
                tr = replace(true, Jl=np.where(np.arange(n) == i, Jl, true.Jl))
                b = beta_curves(tr, nominal, joint_gains(gains, i), qs[i], Ts, w, i)
                for k, v in b["peaks"].items():
                    worst[k] = max(worst.get(k, 0.0), v)
            worst["Ml_min"], worst["Ml_max"] = float(values.min()), float(values.max())
            worst["Mn"] = float(nominal.Jl[i])
            per.append(worst)
        out[name] = per
    return out


def refusals(beta: dict, setting: str, set_name: str = "path") -> list[str]:
    """The (joint, stage, peak) entries >= 1 for the stages `setting` runs."""
    bad = []
    for i, row in enumerate(beta[set_name]):
        for key in STAGE_KEYS[setting]:
            if row[key] >= 1.0:
                bad.append(f"joint {i + 1} {key} = {row[key]:.3f}")
    return bad
