"""What the trainer may learn from, and the checks it runs on it before learning (ROS-free).

Two guards (issue 10 item 6, issue 11 item 3):

* `TrainingRecord` is the trainer's input type. It holds only the streams a real robot's bag has
  (`LEARNING_TOPICS`: never simulator ground truth) and refuses any other at construction, so
  no code path of the trainer can read ground truth, also not by a one-word change of a topic.
* `check_learning_data` refuses data the update cannot use correctly, loudly (BadLearningData,
  a BagError), on every iteration including the first: non-finite values in any signal learned
  from, angles farther from the desired trajectory than any tracking run gets (a spike, a
  wrong unit), angle jumps between two samples faster than the load can move, commands beyond
  the actuator's torque limit. The bounds are wide (DataLimits), so rounding cannot flip a refusal.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import numpy as np

from flexjoint_sim import interfaces as ifc

from .bagio import BagError, IterationFields

# every stream a trainer setting reads (TRAINER_TOPICS + the load IMUs of the smoother signal)
LEARNING_TOPICS = frozenset(ifc.TRAINER_TOPICS) | {ifc.LOAD_IMU_1, ifc.LOAD_IMU_2}
assert ifc.GROUND_TRUTH not in LEARNING_TOPICS and ifc.GROUND_TRUTH_TCP not in LEARNING_TOPICS


class BadLearningData(BagError):
    """The bag holds values the update must not learn from (non-finite, outliers, beyond limits)."""


@dataclass(frozen=True)
class TrainingRecord(IterationFields):
    """One iteration as the trainer sees it: the bag's learnable content, read-only."""

    path: Path
    meta: dict
    summary: dict
    desired: np.ndarray
    plan: np.ndarray
    plan_effort: np.ndarray
    streams: MappingProxyType = field(default_factory=lambda: MappingProxyType({}))

    def __post_init__(self):
        bad = sorted(t for t in self.streams if t not in LEARNING_TOPICS)
        if bad:
            raise TypeError(f"a TrainingRecord cannot carry {bad}: the trainer learns only from what a robot's "
                            f"bag holds ({sorted(LEARNING_TOPICS)})")

    @classmethod
    def of(cls, rec) -> "TrainingRecord":
        """The learnable part of an IterationRecord (a TrainingRecord is returned as is)."""
        if isinstance(rec, cls):
            return rec
        streams = {t: MappingProxyType({f: _ro(a) for f, a in v.items()})
                   for t, v in rec.streams.items() if t in LEARNING_TOPICS}
        return cls(Path(rec.path), dict(rec.meta), dict(rec.summary or {}), _ro(rec.desired), _ro(rec.plan),
                   _ro(rec.plan_effort), MappingProxyType(streams))


def _ro(a) -> np.ndarray:
    a = np.array(a, dtype=float)            # a copy: later edits of the source cannot reach the trainer
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class DataLimits:
    """Bounds of plausible learning data, at least 20x above what the seed's single-joint runs
    show (iteration 0, accurate and 15 % models, all disturbances; held by
    test_faults_trainer.py::test_data_limits_sit_far_above_clean_runs)."""

    max_error_rad: float = 0.1          # |angle - desired|
    max_error_rate: float = 2.0         # rad/s: change of (angle - desired) between two samples / Ts
    torque_rel_margin: float = 1e-6     # a command may exceed the actuator's torque limit by rounding only


def learned_signals(cfg) -> list[tuple[str, str, str]]:
    """(topic, field, kind) of every signal the configured update reads; kind: angle | torque | finite."""
    ref_side, trq_model = cfg.stages
    sig = []
    if cfg.learning_signal == "load_encoder":
        sig.append((ifc.LOAD_ENCODER, "position", "angle"))
    elif cfg.learning_signal == "estimate":
        sig.append((ifc.LOAD_ESTIMATE, "position", "angle"))
    else:                                                     # smoother: motor encoder + load IMUs
        sig += [(ifc.JOINT_STATES, "position", "angle"), (ifc.LOAD_IMU_1, "gyro_z", "gyro"),
                (ifc.LOAD_IMU_1, "acc_x", "finite"), (ifc.LOAD_IMU_2, "acc_x", "finite")]
    if trq_model in ("Plu", "Pmu"):
        sig.append((ifc.COMMAND, "effort", "torque"))
    if trq_model == "Pmu" or ref_side == "M":
        sig.append((ifc.JOINT_STATES, "position", "angle"))
    return list(dict.fromkeys(sig))


def _first_bad(mask) -> tuple[int, int]:
    j, i = np.argwhere(mask)[0]
    return int(j), int(i)


def check_angle(name: str, y: np.ndarray, desired: np.ndarray, Ts: float, lim: DataLimits) -> None:
    if not np.all(np.isfinite(y)):
        j, i = _first_bad(~np.isfinite(y))
        raise BadLearningData(f"{name} is not finite at sample {j} (joint {i}): {y[j, i]!r}")
    e = y - desired
    if np.any(np.abs(e) > lim.max_error_rad):
        j, i = _first_bad(np.abs(e) > lim.max_error_rad)
        raise BadLearningData(f"{name} is {e[j, i]:+.4g} rad off the desired trajectory at sample {j} (joint {i}); "
                              f"no tracking run gets beyond {lim.max_error_rad} rad: an outlier, not learning data")
    jump = np.abs(np.diff(e, axis=0))
    bound = lim.max_error_rate * Ts
    if np.any(jump > bound):
        j, i = _first_bad(jump > bound)
        raise BadLearningData(f"{name} jumps {jump[j, i]:.4g} rad between samples {j} and {j + 1} (joint {i}), "
                              f"faster than {lim.max_error_rate} rad/s off the desired motion: "
                              "a spike, not learning data")


def check_learning_data(rec: TrainingRecord, cfg, torque_limit=None, limits: DataLimits | None = None) -> None:
    """Refuse (BadLearningData) a record the configured update must not learn from."""
    lim = limits or DataLimits()
    for name, a in (("desired trajectory", rec.desired), ("plan", rec.plan),
                    ("plan torque feedforward", rec.plan_effort)):
        if not np.all(np.isfinite(a)):
            j, i = _first_bad(~np.isfinite(a))
            raise BadLearningData(f"{rec.path}: {name} is not finite at sample {j} (joint {i})")
    for topic, f, kind in learned_signals(cfg):
        a = rec.streams.get(topic, {}).get(f)
        if a is None:
            continue                                  # absent: the update refuses it with its own reason
        name = f"{rec.path}: {topic}.{f}"
        if kind == "angle":
            check_angle(name, a, rec.desired, rec.Ts, lim)
        elif kind == "gyro":
            valid = rec.streams[topic].get("gyro_valid")
            use = np.ones_like(a, bool) if valid is None else valid != 0
            if not np.all(np.isfinite(a[use])):
                raise BadLearningData(f"{name} is not finite where the gyro is flagged valid")
        elif kind == "finite":
            if not np.all(np.isfinite(a)):
                j, i = _first_bad(~np.isfinite(a))
                raise BadLearningData(f"{name} is not finite at sample {j}: {a[j, i]!r}")
        elif kind == "torque":
            if not np.all(np.isfinite(a)):
                j, i = _first_bad(~np.isfinite(a))
                raise BadLearningData(f"{name} is not finite at sample {j} (joint {i}): {a[j, i]!r}")
            if torque_limit is not None:
                tl = np.broadcast_to(np.asarray(torque_limit, float), a.shape[1:])
                over = np.abs(a) > tl * (1 + lim.torque_rel_margin)
                if np.any(over):
                    j, i = _first_bad(over)
                    raise BadLearningData(f"{name} is {a[j, i]:.4g} N·m at sample {j} (joint {i}), beyond the "
                                          f"actuator's limit {tl[i]:g} N·m: not a command the plant can have applied")
