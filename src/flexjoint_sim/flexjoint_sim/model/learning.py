"""What one ILC update needs from the model layer, built in one call (issue 13, spec 06 §5.7).

The trainer reads the bag, calls `learning_model` once, and hands the result to the laws: plain
arrays in frozen dataclasses, so applying the laws never calls back into the model layer (no
second nominal model, no transfer function rebuilt per joint inside a law). Per joint i:

P_u_zoh  (b_z, a_z) of the nominal torque model P_u_hat (P_lu or P_mu, Eq. 2.8), ZOH at the bag's
         Ts: the causal simulation of e_p = P_u_hat mu - q (8.16), spec 06 §2.4.
L_u      (num, den) of L_u = P_u_hat^-1 (8.18), continuous, improper: applied offline after Q.
F1       (num, den) of F1 = P_mu P_lu^-1 (8.3a), and F1_inv, for RefILC(M).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .nominal import NominalJoints, parse_scale, robot_model
from .twomass import feedforward_filters, plant_tf


@dataclass(frozen=True)
class LearningModel:
    """The nominal model of one iteration's robot and the filters its ILC laws apply."""

    nominal: NominalJoints
    n: int
    torque_limit: np.ndarray
    P_u_zoh: tuple = ()          # per joint (b_z, a_z); empty without a model-based torque stage
    L_u: tuple = ()              # per joint (num, den) of P_u_hat^-1
    F1: tuple = ()               # per joint (num, den); empty unless the reference stage is motor-side
    F1_inv: tuple = ()


def plant_zoh(num, den, Ts: float):
    """(b_z, a_z) of a strictly proper continuous model, ZOH (spec 06 §2.4: q_p = P_u mu).
    Cached on the coefficients: the arm trainer asks for the same six joints every update."""
    num, den = np.asarray(num, float), np.asarray(den, float)
    if num.ndim != 1 or den.ndim != 1:
        return _plant_zoh.__wrapped__(num, den, float(Ts))
    bz, az = _plant_zoh(tuple(num.tolist()), tuple(den.tolist()), float(Ts))
    return bz.copy(), az.copy()


@functools.lru_cache(maxsize=64)
def _plant_zoh(num, den, Ts: float):
    from scipy import signal          # here, not at import: ~1 s of every CLI's start
    bz, az, _ = signal.cont2discrete((np.asarray(num, float), np.asarray(den, float)), Ts, method="zoh")
    return np.ravel(bz), az


def learning_model(robot: str, nominal_scale: str, Ts: float, torque_model: str | None = None,
                   reference_side: str | None = None, config_file: str | None = None) -> LearningModel:
    """The nominal model the iteration's metadata names (robot, ``nominal_scale``) and, per joint,
    the discretised P_u_hat and the L_u (torque_model 'Plu' | 'Pmu') and F1 (reference_side 'M')
    filters the ILC laws apply at sample time Ts."""
    rm = robot_model(robot, config_file, parse_scale(nominal_scale))
    nom, n = rm.nominal, rm.nominal.n
    P_u_zoh = L_u = F1 = F1_inv = ()
    if torque_model in ("Plu", "Pmu"):
        tfs = [plant_tf(nom, i, torque_model) for i in range(n)]
        P_u_zoh = tuple(plant_zoh(num, den, Ts) for num, den in tfs)
        L_u = tuple((np.asarray(den, float), np.asarray(num, float)) for num, den in tfs)
    if reference_side == "M":
        F1 = tuple(feedforward_filters(nom, i, "exact")[0] for i in range(n))
        F1_inv = tuple((a, b) for b, a in F1)
    return LearningModel(nom, n, np.asarray(rm.torque_limit, float), P_u_zoh, L_u, F1, F1_inv)
