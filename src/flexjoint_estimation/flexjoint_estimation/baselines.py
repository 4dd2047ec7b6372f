"""Non-filter baselines (seed §3.3.2; spec 02 §6.2)."""
from __future__ import annotations

import numpy as np

__all__ = ["torsion_baseline"]


def torsion_baseline(theta_m_s, N: float):
    """'Torsion' baseline: load angle = motor encoder / N (spec §6.2).

    Its error against the load encoder is the measured torsion theta_m_s/N - theta_l_s.
    Accepts scalars or arrays (motor-side rad); returns load-side rad.
    """
    if not N > 0:
        raise ValueError("gear ratio N must be > 0")
    if np.ndim(theta_m_s) == 0:
        return float(theta_m_s) / N
    return np.asarray(theta_m_s, float) / N
