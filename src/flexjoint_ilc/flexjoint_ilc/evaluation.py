"""Per-iteration metrics (evaluation only: these may read ground truth, the trainer never does)."""
from __future__ import annotations

import numpy as np

from flexjoint_sim import interfaces as ifc

from .bagio import IterationRecord

EVAL_STREAMS = (ifc.GROUND_TRUTH, ifc.LOAD_ENCODER, ifc.LOAD_ESTIMATE)


def rms(x) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def iteration_metrics(rec: IterationRecord) -> dict:
    """Load-side tracking errors on truth and on the load encoder, estimator error on truth."""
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
    return out
