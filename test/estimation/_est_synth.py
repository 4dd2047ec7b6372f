"""Synthetic data for the estimator tests, generated here with numpy/scipy only.

Independent of flexjoint_sim: the linear joint (seed Eq. 2.13, Table 2.1) is
discretised exactly (ZOH input) with its own expm; sensors per spec 02 §8.2.
"""
import math

import numpy as np
from scipy.linalg import expm

TABLE_2_1 = dict(J_m=5.313e-4, J_l=6.8, k_j=31000.0, d_j=47.0, d_m=1.114e-3, d_l=0.0, N=80.0)
B_V_TRUE = 8.0e-3      # rad/s   (spec §8.2, proposed)
B_A_TRUE = 0.030       # rad/s^2 (spec §8.2, proposed)
VAR_GYRO = 2.5251e-5
VAR_ACC = 3.2841e-3
D_M = 2 * math.pi / 20000      # motor encoder resolution
D_L = 2 * math.pi / 144000     # load encoder resolution


def plant_matrices(J_m, J_l, k_j, d_j, d_m, d_l, N):
    A = np.array([
        [0, 1, 0, 0],
        [-k_j / (N**2 * J_m), -(d_m + d_j / N**2) / J_m, k_j / (N * J_m), d_j / (N * J_m)],
        [0, 0, 0, 1],
        [k_j / (N * J_l), d_j / (N * J_l), -k_j / J_l, -(d_j + d_l) / J_l]], float)
    B = np.array([0, 1 / J_m, 0, 0], float)
    return A, B


def chirp(T_s=50.0, Ts=1e-3, amp=0.2, f0=0.5, f1=50.0):
    """Quadratic sine chirp of spec §8.3.1 (T_s seconds)."""
    t = np.arange(int(round(T_s / Ts))) * Ts
    return t, amp * np.sin(2 * np.pi * (f0 * t + (f1 - f0) * t**3 / (3 * T_s**2)))


def simulate_linear_joint(u, Ts=1e-3, seed=0, b_v=B_V_TRUE, b_a=B_A_TRUE, params=None):
    """Plant L driven by torque u (ZOH), sampled sensors. Returns dict of arrays."""
    p = dict(TABLE_2_1 if params is None else params)
    A, B = plant_matrices(**p)
    blk = np.zeros((5, 5))
    blk[:4, :4], blk[:4, 4] = A, B
    E = expm(blk * Ts)
    Ad, Bd = E[:4, :4], E[:4, 4]
    T = len(u)
    X = np.empty((T, 4))
    x = np.zeros(4)
    for k in range(T):
        X[k] = x
        x = Ad @ x + Bd * u[k]
    rng = np.random.default_rng(seed)
    acc_true = X @ A[3]
    return dict(
        u=np.asarray(u, float), x=X, theta_l=X[:, 2], dtheta_l=X[:, 3], acc_true=acc_true,
        theta_m_s=D_M * np.round(X[:, 0] / D_M),
        theta_l_s=D_L * np.round(X[:, 2] / D_L),
        gyro_s=X[:, 3] + b_v + rng.normal(0, math.sqrt(VAR_GYRO), T),
        acc_s=acc_true + b_a + rng.normal(0, math.sqrt(VAR_ACC), T),
        b_v=b_v, b_a=b_a, N=p["N"])


def kinematic_motion(T_s=20.0, Ts=1e-3, seed=0, N=80.0, b_v=B_V_TRUE, b_a=B_A_TRUE):
    """Sum-of-sines load motion with analytic derivatives; motor angle = N (theta_l + torsion)
    with the quasi-static torsion J_l ddtheta_l / k_j. Sensors per spec §8.2."""
    t = np.arange(int(round(T_s / Ts))) * Ts
    comps = [(0.4, 0.3), (0.1, 1.1), (0.02, 3.7)]       # (amplitude rad, frequency Hz)
    th = sum(a * np.sin(2 * np.pi * f * t) for a, f in comps)
    dth = sum(a * 2 * np.pi * f * np.cos(2 * np.pi * f * t) for a, f in comps)
    ddth = sum(-a * (2 * np.pi * f) ** 2 * np.sin(2 * np.pi * f * t) for a, f in comps)
    tors = TABLE_2_1["J_l"] * ddth / TABLE_2_1["k_j"]
    rng = np.random.default_rng(seed)
    T = t.size
    return dict(
        t=t, theta_l=th, dtheta_l=dth, acc_true=ddth,
        theta_m_s=D_M * np.round(N * (th + tors) / D_M),
        gyro_s=dth + b_v + rng.normal(0, math.sqrt(VAR_GYRO), T),
        acc_s=ddth + b_a + rng.normal(0, math.sqrt(VAR_ACC), T),
        b_v=b_v, b_a=b_a, N=N)


def rms(e):
    e = np.asarray(e, float)
    return float(np.sqrt(np.mean(e * e)))
