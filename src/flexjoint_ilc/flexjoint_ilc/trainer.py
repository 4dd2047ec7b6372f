"""ILC trainer: iteration bag k -> plan k+1 (seed ch. 8, spec 06 §5.7 and §12.4 "trainer algorithm").

Learning is a pure function of the bag and the trainer configuration: it reads only what the
bag holds (desired trajectory, applied plan, the learning signal named by the configuration) and
never simulator ground truth. A bag that is missing, truncated or foreign raises BagError; the
caller keeps its previous plan.

CLI (what `ros2 run flexjoint_ilc trainer` runs):
    trainer BAG --out PLAN.npz [--q-cutoff-hz 30] [--signal load_encoder|estimate] [--gamma 1]
"""
from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from flexjoint_sim import interfaces as ifc

from .bagio import BagError, IterationRecord, read_iteration
from .laws import QFilterConfig, reference_update

SIGNALS = {"load_encoder": ifc.LOAD_ENCODER, "estimate": ifc.LOAD_ESTIMATE}


@dataclass(frozen=True)
class TrainerConfig:
    scheme: str = "reference"          # RefILC(L), spec 06 §3 (the walking skeleton's law)
    learning_signal: str = "load_encoder"
    gamma: float = 1.0
    q: QFilterConfig = field(default_factory=QFilterConfig)

    def __post_init__(self):
        if self.scheme != "reference":
            raise ValueError(f"unknown ILC scheme {self.scheme!r} (available: reference)")
        if self.learning_signal not in SIGNALS:
            raise ValueError(f"learning_signal must be one of {sorted(SIGNALS)}")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class Plan:
    """A load-side plan: one row per control period, plus per-sample torque feedforward."""
    positions: np.ndarray
    effort: np.ndarray
    joint_names: list
    Ts: float
    info: dict = field(default_factory=dict)

    def digest(self) -> str:
        return hashlib.sha256(self.positions.tobytes() + self.effort.tobytes()).hexdigest()[:16]

    def save(self, path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, positions=self.positions, effort=self.effort, Ts=self.Ts,
                 joint_names=np.array(self.joint_names), info=json.dumps(self.info))
        return path

    @classmethod
    def load(cls, path) -> "Plan":
        with np.load(path, allow_pickle=False) as z:
            return cls(z["positions"], z["effort"], [str(s) for s in z["joint_names"]], float(z["Ts"]),
                       json.loads(str(z["info"])))


def learning_signal(rec: IterationRecord, cfg: TrainerConfig) -> np.ndarray:
    topic = SIGNALS[cfg.learning_signal]
    if topic not in rec.streams:
        raise BagError(f"{rec.path}: learning signal {cfg.learning_signal} ({topic}) is not in the bag")
    return rec.streams[topic]["position"]


def train(rec: IterationRecord, cfg: TrainerConfig) -> Plan:
    """One reference-update step, Eq. (8.11) in plan coordinates (see laws.py)."""
    t_start = time.perf_counter()
    y = learning_signal(rec, cfg)
    e = rec.desired - y                       # e_k = q_ld - q_l (spec 06 §3, RefILC(L))
    rho = rec.plan - rec.desired              # applied plan offset rho_k
    rho_next = reference_update(rho, e, cfg.q, rec.Ts, cfg.gamma)
    positions = rec.desired + rho_next
    info = {"parent_bag": str(rec.path), "parent_k": rec.k, "bag_hash": rec.content_hash(),
            "trainer": cfg.to_dict(), "e_rms": float(np.sqrt(np.mean(e ** 2))),
            "e_max": float(np.max(np.abs(e))), "train_time_s": time.perf_counter() - t_start}
    return Plan(positions, rec.plan_effort.copy(), list(rec.meta["joint_names"]), rec.Ts, info)


def train_from_bag(path, cfg: TrainerConfig | None = None) -> Plan:
    cfg = cfg or TrainerConfig()
    rec = read_iteration(path, streams=(SIGNALS[cfg.learning_signal],))
    return train(rec, cfg)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="trainer", description="Compute ILC plan k+1 from iteration bag k.")
    ap.add_argument("bag", help="iteration bag folder (rosbag2, MCAP)")
    ap.add_argument("--out", required=True, help="output plan (.npz)")
    ap.add_argument("--q-cutoff-hz", type=float, default=30.0)
    ap.add_argument("--q-order", type=int, default=2)
    ap.add_argument("--signal", default="load_encoder", choices=sorted(SIGNALS))
    ap.add_argument("--gamma", type=float, default=1.0)
    a = ap.parse_args(argv)
    cfg = TrainerConfig(learning_signal=a.signal, gamma=a.gamma, q=QFilterConfig(a.q_cutoff_hz, a.q_order))
    try:
        plan = train_from_bag(a.bag, cfg)
    except BagError as e:
        print(f"trainer: refused: {e}", file=sys.stderr)
        return 2
    plan.save(a.out)
    print(f"trainer: plan {plan.digest()} from {a.bag} (e_rms {plan.info['e_rms']:.3e} rad) -> {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
