"""Per-iteration metrics (evaluation only: these may read ground truth, the trainer never does)."""
from __future__ import annotations

import numpy as np

from flexjoint_sim import interfaces as ifc

from .bagio import IterationRecord

EVAL_STREAMS = (ifc.GROUND_TRUTH, ifc.LOAD_ENCODER, ifc.LOAD_ESTIMATE, ifc.JOINT_STATES)


def rms(x) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def iteration_metrics(rec: IterationRecord) -> dict:
    """Load-side tracking errors on truth and on the load encoder; the estimator's error on truth
    beside the motor encoder's (theta_m/N, what the estimator must beat), same samples."""
    out = {"k": rec.k}
    truth = rec.streams.get(ifc.GROUND_TRUTH, {}).get("position")
    enc = rec.streams.get(ifc.LOAD_ENCODER, {}).get("position")
    est = rec.streams.get(ifc.LOAD_ESTIMATE, {}).get("position")
    if truth is not None:
        e = rec.desired - truth
        out.update(rms_truth=rms(e), max_truth=float(np.max(np.abs(e))))
    if enc is not None:
        e = rec.desired - enc
        out.update(rms_encoder=rms(e), max_encoder=float(np.max(np.abs(e))))
    if est is not None and truth is not None:
        out.update(rms_estimator=rms(est - truth))
        motor = rec.streams.get(ifc.JOINT_STATES, {}).get("position")
        if motor is not None and len(motor) == len(truth):
            out.update(rms_motor=rms(motor - truth))
    return out
