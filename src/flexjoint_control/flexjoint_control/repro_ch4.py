"""reproduce_ee: spec 03 §8 -- the seed's ch. 4 study (MD-KKF), in process.

    reproduce_ee [--seeds 5] [--modes R,K] [--scenarios S1,S2a,S2b,S3,S4,S5] [--name estimation_ee]

* Mode R (§8.1, the project's robot): flexjoint_sim.fanuc.FlexibleArm (flexible joints, LuGre,
  gravity) tracking the scenario's TCP path (flexjoint_sim.cartesian, IK + rigid-body RNEA
  feedforward) in closed loop with the baseline controller (flexjoint_control.baseline, the
  gains of bench_fanuc); the plant's own IMU (Table A.2 / 4.2 noise), its CompuGauge model as the
  fictitious vision (10 ms period, delivered 10 ms after its stamp, sigma 0.15 mm) and its PSD
  camera (1 kHz, one marker; two markers triangulated, §3.7.3). Geometry (IMU frame, lever arm,
  markers) and gravity from the robot YAML. "Desired" = FK of the joint plan; "actual" = the
  plant's truth (tracking error and joint deflection included: Remark 4.1 / S5 in Mode R).
* Mode K (§8.1): the TCP pose trajectory itself is the truth (body = flange axes, r = [0.10, 0,
  0.15] m, g = -9.81 z), sensors synthesised per §8.2; S5 adds the 5 Hz deviation of §8.4.
* Estimators: the MD-KKF as §8.4 prescribes (Variant A, gains pre-computed on the desired
  trajectory, §5.8 initialisation; real-time and off-line outputs), the MD-KKF with online gains
  and Variant B, the baselines B1-B3 and B4 (history replay, robot_localization style).
* S1 again with the vision delivered 10, 50 and 100 ms late: MD-KKF (online gains) vs B4 on the
  same data (accuracy; CPU is in bench/bench_ee.py).
* Metrics §8.6 (first 0.1 s excluded; X, Z only for the PSD), acceptance E1-E8 of §8.7 per seed.
Writes docs/results/<name>.json/.md (flexjoint_sim.results) and the Figs. 4.3-4.9 analogues.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from typing import Optional

import numpy as np

from flexjoint_estimation.ee.kinematic import from_tcp_path, kinematic_record, with_deviation
from flexjoint_estimation.ee.mdkkf import Reference
from flexjoint_estimation.ee.model import EESettings
from flexjoint_estimation.ee.record import EERecord, Truth, metrics, run_baselines, run_history_replay, run_mdkkf
from flexjoint_estimation.ee.sensors import psd_covariance, triangulate_two_markers

from .cli import reproduce_ee_parser

GAINS = dict(kp=25.0, kv=0.15, ki=0.5)          # bench_fanuc's scalar set (as reproduce_arm)
VISION_SIGMA = 1.5e-4                           # §3.7.1 reading (a): Gaussian, 0.15 mm
DELAYS = (10, 50, 100)                          # vision latency sweep for MD-KKF vs B4 (steps)
# Table 4.1 (diagonal of Table A.2): the filter's IMU variances with vision (S1, S5)
TABLE_41 = (np.array([1.8434e-4, 5.1036e-4, 1.2451e-4]), np.array([0.0075, 0.0155, 0.0133]))
# Table 4.2: (gyro diag, accel diag, PSD var x, PSD var z) per trajectory (sim and filter)
TABLE_42 = {"square": (np.array([1.1523e-4, 2.0687e-4, 8.4825e-5]), np.array([0.0043, 0.0519, 0.0056]),
                       1.9394e-9, 1.9675e-9),
            "circle": (np.array([1.5012e-4, 2.8791e-4, 8.3399e-5]), np.array([0.0028, 0.0062, 0.0064]),
                       1.2914e-9, 2.1795e-9),
            "curve": (np.array([1.0813e-4, 1.1889e-4, 9.1414e-5]), np.array([0.0046, 0.0092, 0.0064]),
                      7.3892e-9, 7.1242e-9)}
TABLE_A2 = (np.array([[1.8434e-4, 4.9530e-6, -2.0275e-6], [4.9530e-6, 5.1036e-4, -1.4175e-6],
                      [-2.0275e-6, -1.4175e-6, 1.2451e-4]]),
            np.array([[7.5071e-3, -1.1562e-3, 4.4898e-4], [-1.1562e-3, 1.5481e-2, -3.0192e-3],
                      [4.4898e-4, -3.0192e-3, 1.3316e-2]]))
K_LEVER, K_GRAVITY = np.array([0.10, 0.0, 0.15]), np.array([0.0, 0.0, -9.81])   # §8.4 (Mode K)
K_MARKERS = (np.array([-0.06, 0.0, -0.05]), np.array([0.06, 0.0, -0.05]))       # §8.4 S3 (body axes)
# §8.8: indicative values of an independent prototype (Mode K, 5 seeds) -- NOT from the seed
PROTOTYPE = {"S1": (0.14, 3.9, 5.1, 41, 61, 1.0), "S2a": (0.017, 0.063, 2.7, 89, 22, 1.1),
             "S2b": (0.016, 0.059, 3.1, 84, 25, 1.0), "S3": (0.027, 0.12, 2.2, 171, 16, 1.0),
             "S4 (2e-3)": (0.029, 0.12, 2.3, 171, 103, 1.6), "S4 (1e-2)": (0.070, 0.12, 3.8, 171, 546, 6.2)}


@dataclass(frozen=True)
class Scenario:
    name: str
    path: str                  # flexjoint_sim.cartesian.PATHS key
    sensor: str                # vision | psd1 | psd2
    table: Optional[str]       # Table 4.2 column (None: Table A.2 simulated, 4.1 in the filter)
    gyro_bias: tuple = (0.0, 0.0, 0.0)
    deviation: bool = False    # S5 in Mode K


SCENARIOS = {
    "S1": Scenario("S1", "ch4_p2p", "vision", None),
    "S2a": Scenario("S2a", "ch4_square", "psd1", "square"),
    "S2b": Scenario("S2b", "ch4_circle", "psd1", "circle"),
    "S3": Scenario("S3", "ch4_curve", "psd2", "curve"),
    "S4 (2e-3)": Scenario("S4 (2e-3)", "ch4_curve", "psd2", "curve", (0.0, 2e-3, 0.0)),
    "S4 (1e-2)": Scenario("S4 (1e-2)", "ch4_curve", "psd2", "curve", (0.0, 1e-2, 0.0)),
    "S5": Scenario("S5", "ch4_p2p", "vision", None, deviation=True),
}
GROUPS = {"S1": ("S1",), "S2a": ("S2a",), "S2b": ("S2b",), "S3": ("S3",), "S4": ("S4 (2e-3)", "S4 (1e-2)"),
          "S5": ("S5",)}
MAIN = "MD-KKF"                                   # §8.4 settings, real-time output
ROWS = (MAIN, "MD-KKF off-line", "MD-KKF online gains", "MD-KKF Variant B", "B1 sensor position",
        "B2 sensor velocity", "B3 open-loop IMU", "B4 history replay")


def imu_covs(sc: Scenario):
    """(simulated Sigma_w, Sigma_f), (filter Sigma_w, Sigma_f) of a scenario (§8.4 last column)."""
    if sc.table is None:
        return TABLE_A2, (np.diag(TABLE_41[0]), np.diag(TABLE_41[1]))
    g, a, _, _ = TABLE_42[sc.table]
    return (np.diag(g), np.diag(a)), (np.diag(g), np.diag(a))


def position_cov(sc: Scenario) -> np.ndarray:
    if sc.sensor == "vision":
        return VISION_SIGMA ** 2 * np.eye(3)
    _, _, vx, vz = TABLE_42[sc.table]
    return psd_covariance(vx, vz)


def marker_variances(target_xz, R0, d1, d2) -> tuple:
    """Per-marker PSD variances (x, z) for which the triangulated TCP (§3.7.3) has the target
    variances (Table 4.2 "Curve"): the triangulation Jacobian at the home pose, TCP cov =
    J diag(vx, vz, vx, vz) J^T, diagonals matched (spec §8.2 S3 Level 2 scaling, here for
    both markers sampled at 1 kHz)."""
    m = np.r_[(R0 @ d1)[[0, 2]], (R0 @ d2)[[0, 2]]]
    J = np.empty((2, 4))
    h = 1e-7
    for i in range(4):
        mp, mm = m.copy(), m.copy()
        mp[i] += h
        mm[i] -= h
        tp = triangulate_two_markers(mp[:2], mp[2:], d1, d2, R0, 0.0)[0][[0, 2]]
        tm = triangulate_two_markers(mm[:2], mm[2:], d1, d2, R0, 0.0)[0][[0, 2]]
        J[:, i] = (tp - tm) / (2 * h)
    A = np.stack([J[:, 0] ** 2 + J[:, 2] ** 2, J[:, 1] ** 2 + J[:, 3] ** 2], axis=1)
    v = np.linalg.solve(A, np.asarray(target_xz, float))
    if not (v > 0).all():
        raise ValueError(f"marker_variances: no positive per-marker variances reach {target_xz}")
    return float(v[0]), float(v[1])


# --------------------------------------------------------------------------------------------
# Mode R: the robot in closed loop
# --------------------------------------------------------------------------------------------

class ModeR:
    """Plans, desired-trajectory references and plant configurations, built once per scenario."""

    def __init__(self):
        from flexjoint_sim import cartesian

        from flexjoint_estimation.ee.robot import EEGeometry, ImuKinematics, load_config
        self.cfg0 = load_config()
        self.geo = EEGeometry.from_config(self.cfg0)
        self.kin = ImuKinematics(self.cfg0)
        self._plans, self._cart = {}, cartesian

    def plan(self, path: str):
        if path not in self._plans:
            p = self._cart.PATHS[path]()
            pl = self._cart.arm_plan(p, self.cfg0, self.kin.robot, feedforward="rnea")
            self._plans[path] = (pl, self.kin.series(pl.q, pl.dq, pl.ddq))
        return self._plans[path]

    def overrides(self, sc: Scenario) -> dict:
        (gs, as_), _ = imu_covs(sc)
        imu = {"gyro_cov": gs.tolist(), "accel_cov": as_.tolist(), "gyro_bias": list(sc.gyro_bias)}
        if sc.sensor == "vision":
            return {"sensors": {"imu": imu, "psd": {"enabled": False},
                                "compugauge": {"enabled": True, "period": 0.01, "latency": 0.01,
                                               "noise_std": VISION_SIGMA, "bias": [0.0, 0.0, 0.0], "resolution": 0.0}}}
        _, _, vx, vz = TABLE_42[sc.table]
        if sc.sensor == "psd1":
            psd = {"enabled": True, "variance": [vx, vz], "markers_tcp_offset": [[0.0, 0.0, 0.0]]}
        else:
            R0 = self.plan(sc.path)[1]["R"][0]
            d1, d2 = self.geo.markers
            psd = {"enabled": True, "variance": list(marker_variances((vx, vz), R0, d1, d2))}
        return {"sensors": {"imu": imu, "psd": psd, "compugauge": {"enabled": False}}}

    def settings(self, sc: Scenario) -> EESettings:
        _, (gf, af) = imu_covs(sc)
        return EESettings(lever_arm=self.geo.lever_arm, gravity=self.geo.gravity, gyro_cov=gf, accel_cov=af,
                          position_cov=position_cov(sc))

    def record(self, sc: Scenario, seed: int):
        """One closed-loop run -> (EERecord, actual reference (R, w, f) from the truth joints)."""
        from .arm_loop import fanuc_loop
        from flexjoint_sim.fanuc import load_config
        pl, des = self.plan(sc.path)
        cfg = load_config(overrides=self.overrides(sc))
        ctrl, arm, m = fanuc_loop(cfg, pl, seed, GAINS)
        T, n = pl.n_samples, cfg.n
        G, A, P, V, W = (np.empty((T, 3)) for _ in range(5))
        R = np.empty((T, 3, 3))
        Q, dQ, ddQ = np.empty((T, n)), np.empty((T, n)), np.empty((T, n))
        psd = np.empty((T,) + ((2,) if sc.sensor == "psd1" else (4,))) if sc.sensor != "vision" else None
        vis = []
        qm0 = m.q_m_load.copy()
        for k in range(T):
            tr = m.truth
            G[k], A[k] = m.imu_gyro, m.imu_accel
            P[k], V[k], W[k], R[k] = tr.tcp_position, tr.tcp_velocity, tr.tcp_angular_velocity, tr.imu_rotation
            Q[k], dQ[k], ddQ[k] = tr.q_l, tr.dq_l, tr.ddq_l
            if m.cg_new:
                vis.append((int(round(m.cg_stamp / cfg.sim.dt)), k, m.cg_position.copy()))
            if psd is not None:
                psd[k] = m.psd_xz.reshape(-1)
            m = arm.step(ctrl.step(k, m.q_m, m.dq_m).u)
        if arm.tripped:
            raise RuntimeError(f"{sc.name} seed {seed}: the arm tripped (over-speed)")
        r = self.geo.lever_arm
        v_wr = V - np.cross(W, np.einsum("kij,j->ki", R, r))
        truth = Truth(P, V, v_wr, R)
        R0 = self.kin.rest_orientation(qm0)
        y_home = float(pl.path.p[0, 1])
        info = {}
        if sc.sensor == "vision":
            st = np.array([v[0] for v in vis])
            ar = np.array([v[1] for v in vis])
            z = np.array([v[2] for v in vis])
            axes = (0, 1, 2)
        else:
            st = ar = np.arange(T)
            if sc.sensor == "psd1":
                z = np.column_stack([psd[:, 0], np.full(T, y_home), psd[:, 1]])
            else:
                d1, d2 = self.geo.markers
                z, beta = triangulate_two_markers(psd[:, 0:2], psd[:, 2:4], d1, d2, des["R"][0], y_home)
                info["beta"] = beta
            axes = (0, 2)
        rec = EERecord(cfg.sim.dt, G, A, st, ar, z, R0, truth, axes, info)
        actual = self.kin.series(Q, dQ, ddQ)
        return rec, des, actual


# --------------------------------------------------------------------------------------------
# Mode K: the pose trajectory is the truth
# --------------------------------------------------------------------------------------------

class ModeK:
    def __init__(self):
        from flexjoint_sim import cartesian
        self._cart = cartesian
        self._paths = {}

    def desired(self, sc: Scenario):
        if sc.path not in self._paths:
            self._paths[sc.path] = from_tcp_path(self._cart.PATHS[sc.path]())
        return self._paths[sc.path]

    def settings(self, sc: Scenario) -> EESettings:
        _, (gf, af) = imu_covs(sc)
        return EESettings(lever_arm=K_LEVER, gravity=K_GRAVITY, gyro_cov=gf, accel_cov=af,
                          position_cov=position_cov(sc))

    def record(self, sc: Scenario, seed: int):
        des_t = self.desired(sc)
        act_t = with_deviation(des_t) if sc.deviation else des_t
        s = self.settings(sc)
        (gs, as_), _ = imu_covs(sc)
        y_home = float(des_t.p[0, 1])
        if sc.sensor == "vision":
            sensor = {"kind": "vision", "Nv": 10, "D": 10, "sigma": VISION_SIGMA}
        elif sc.sensor == "psd1":
            _, _, vx, vz = TABLE_42[sc.table]
            sensor = {"kind": "psd1", "var": (vx, vz), "y_home": y_home}
        else:
            _, _, vx, vz = TABLE_42[sc.table]
            sensor = {"kind": "psd2", "markers": K_MARKERS, "y_home": y_home,
                      "var_marker": marker_variances((vx, vz), des_t.R[0], *K_MARKERS)}
        rec = kinematic_record(act_t, s, sensor, seed, gyro_bias=np.array(sc.gyro_bias), imu_cov=(gs, as_))

        def ref(t):
            w, f, _ = t.imu_truth(s.lever_arm, s.gravity)
            return {"R": t.R, "w": w, "f": f}
        return rec, ref(des_t), ref(act_t)


# --------------------------------------------------------------------------------------------
# one record: every estimator, metrics
# --------------------------------------------------------------------------------------------

def _nv(rec: EERecord) -> int:
    d = np.diff(np.sort(rec.pos_stamp))
    return int(np.median(d)) if len(d) else 1


def evaluate(rec: EERecord, s: EESettings, des: dict, actual: dict, delays=(), keep: bool = False) -> dict:
    """{estimator: metrics} (+ "_series" with the first seed's outputs when keep)."""
    Nv = _nv(rec)
    sref = s.replace(gain_mode="offline_reference")

    def ref_of(d):
        return Reference(d["R"], d["w"], d["f"], s).schedule(Nv, int(rec.pos_stamp.min()) % Nv)
    ref_d = ref_of(des)
    main = run_mdkkf(rec, sref, ref_d)
    online = run_mdkkf(rec, s)
    vb = run_mdkkf(rec, sref.replace(variant="B"), ref_d)
    base = run_baselines(rec, s)
    b4 = run_history_replay(rec, s)
    series = {MAIN: main["rt"], "MD-KKF off-line": main["off"], "MD-KKF online gains": online["rt"],
              "MD-KKF Variant B": vb["rt"], "B1 sensor position": base["B1"], "B2 sensor velocity": base["B2"],
              "B3 open-loop IMU": main["open_loop"], "B4 history replay": b4}
    out = {k: metrics(rec, v) for k, v in series.items()}
    out["_err"] = _errors(rec, series)
    out["_tail"] = {k: _tail_vel(rec, series[k]) for k in (MAIN, "B3 open-loop IMU")}
    # Remark 4.1 / E7: Phi and gains from the actual instead of the desired trajectory
    out["MD-KKF gains from actual"] = metrics(rec, run_mdkkf(rec, sref, ref_of(actual))["rt"])
    out["_delays"] = {}
    for D in delays:
        rd = EERecord(rec.Ts, rec.gyro, rec.accel, rec.pos_stamp, rec.pos_stamp + D, rec.pos, rec.R0, rec.truth,
                      rec.axes)
        o = run_mdkkf(rd, s)
        b = run_history_replay(rd, s)
        out["_delays"][D] = {"MD-KKF online gains": metrics(rd, o["rt"]), "B4 history replay": metrics(rd, b),
                             "MD-KKF off-line": metrics(rd, o["off"]),
                             "B1 sensor position": metrics(rd, run_baselines(rd, s)["B1"]),
                             "reruns": o["reruns"], "replayed": b.counts["replayed_steps"]}
    if keep:
        out["_series"] = series
    return out


def _errors(rec: EERecord, series: dict) -> dict:
    """Per-step error norms (measured axes) for the figures' median / min-max bands."""
    from flexjoint_estimation.ee.model import rotation_error
    ax = list(rec.axes)
    tr = rec.truth
    out = {}
    for key, est, a in (("pos", MAIN, "p_tcp"), ("pos_B1", "B1 sensor position", "p_tcp"), ("vel", MAIN, "v_tcp"),
                        ("vel_B2", "B2 sensor velocity", "v_tcp"), ("vel_B3", "B3 open-loop IMU", "v_tcp")):
        out[key] = np.linalg.norm((getattr(series[est], a) - getattr(tr, a[:1] + a[1:]))[:, ax], axis=1)
    R = series[MAIN].R
    ok = np.isfinite(R).all(axis=(1, 2))
    ang = np.full(rec.T, np.nan)
    ang[ok] = np.linalg.norm(rotation_error(R[ok], tr.R[ok]), axis=1)
    out["rot"] = ang
    return out


def _tail_vel(rec: EERecord, est, seconds: float = 1.0) -> float:
    """RMS of |v^ - v| (measured axes) over the last `seconds` (E8: bounded vs drifting)."""
    n = int(round(seconds / rec.Ts))
    e = np.linalg.norm((est.v_tcp - rec.truth.v_tcp)[-n:][:, list(rec.axes)], axis=1)
    return float(np.sqrt(np.mean(e ** 2)))


# --------------------------------------------------------------------------------------------
# §8.7 acceptance per seed
# --------------------------------------------------------------------------------------------

E_ITEMS = ("E1", "E2", "E3", "E4", "E4 tilt/yaw", "E5", "E6", "E7", "E8")


def checks(res: dict) -> dict:
    """{item: (measured, passed or None)} for one seed (res[scenario] = evaluate(...))."""
    c = {}
    have = [s for s in ("S1", "S2a", "S2b", "S3", "S4 (2e-3)", "S4 (1e-2)") if s in res]
    if have:
        r = max(res[s][MAIN]["vel_rms"] / res[s]["B2 sensor velocity"]["vel_rms"] for s in have)
        c["E1: RMS_v(MD-KKF) <= 0.25 RMS_v(B2), all scenarios (max ratio)"] = (r, r <= 0.25)
    if "S1" in res:
        r = res["S1"][MAIN]["pos_rms"] / res["S1"]["B1 sensor position"]["pos_rms"]
        c["E2: S1 RMS_p(MD-KKF) <= 0.2 RMS_p(B1) (ratio)"] = (r, r <= 0.2)
        off, rt = res["S1"]["MD-KKF off-line"], res["S1"][MAIN]
        r5 = max(off[k] / rt[k] for k in ("pos_rms", "vel_rms", "rot_rms"))
        c["E5: S1 off-line <= real-time, pos/vel/rot RMS (max ratio)"] = (r5, r5 <= 1.0)
    psd = [s for s in ("S2a", "S2b", "S3") if s in res]
    if psd:
        r = max(res[s][MAIN]["pos_rms"] / res[s]["B1 sensor position"]["pos_rms"] for s in psd)
        c["E3: S2a/S2b/S3 RMS_p(MD-KKF) <= RMS_p(PSD) (max ratio)"] = (r, r <= 1.0)
    ori = [s for s in ("S1", "S3") if s in res]
    if ori:
        r = max(res[s][MAIN]["rot_rms"] for s in ori) * 1e3
        c["E4: S1/S3 orientation RMS <= 5 mrad, no orientation sensor (max, mrad)"] = (r, r <= 5.0)
        ty = max(res[s][MAIN]["tilt_rms"] / math.sqrt(2) / res[s][MAIN]["yaw_rms"] for s in ori)
        c["E4: tilt better than yaw, per-axis tilt RMS / yaw RMS (max)"] = (ty, ty < 1.0)
    if all(s in res for s in ("S3", "S4 (2e-3)", "S4 (1e-2)")):
        seq = [res[s][MAIN] for s in ("S3", "S4 (2e-3)", "S4 (1e-2)")]
        grow = min(seq[i + 1][k] / seq[i][k] for i in range(2) for k in ("rot_rms",))
        grow_pv = min(seq[2][k] / seq[0][k] for k in ("pos_rms", "vel_rms"))
        e1 = max(res[s][MAIN]["vel_rms"] / res[s]["B2 sensor velocity"]["vel_rms"] for s in ("S4 (2e-3)", "S4 (1e-2)"))
        c["E6: S4 orientation error grows with the gyro bias (min step ratio)"] = (grow, grow > 1.0)
        c["E6: S4 1e-2 vs S3, position and velocity RMS (min ratio)"] = (grow_pv, grow_pv > 1.0)
        c["E6: E1 still holds under gyro bias (max ratio)"] = (e1, e1 <= 0.25)
    if "S5" in res:
        d, a = res["S5"][MAIN], res["S5"]["MD-KKF gains from actual"]
        r = max(abs(d[k] / a[k] - 1.0) for k in ("pos_rms", "vel_rms", "rot_rms"))
        c["E7: S5 gains from desired vs actual, max |RMS ratio - 1|"] = (r, r < 0.10)
    tails = [s for s in have if "_tail" in res[s]]
    if tails:
        b3 = min(res[s]["_tail"]["B3 open-loop IMU"] for s in tails) * 1e3
        r = max(res[s]["_tail"][MAIN] / res[s]["_tail"]["B3 open-loop IMU"] for s in tails)
        c["E8: B3 velocity error in the last second (min over scenarios, mm/s)"] = (b3, b3 >= 10.0)
        c["E8: MD-KKF / B3 velocity error in the last second (max ratio)"] = (r, r <= 0.2)
    return c


# --------------------------------------------------------------------------------------------
# the study
# --------------------------------------------------------------------------------------------

def study(seeds, modes=("R", "K"), scenarios=tuple(SCENARIOS), progress=print) -> dict:
    out = {"seeds": list(seeds), "modes": {}}
    for mode in modes:
        harness = ModeR() if mode == "R" else ModeK()
        per_seed, first = [], {}
        for j, seed in enumerate(seeds):
            t0 = time.perf_counter()
            res = {}
            for name in scenarios:
                sc = SCENARIOS[name]
                if mode == "R" and name == "S5":
                    continue                             # Mode R: S5 = S1's own tracking error
                rec, des, act = harness.record(sc, seed)
                s = harness.settings(sc)
                res[name] = evaluate(rec, s, des, act, DELAYS if name == "S1" else (), keep=(j == 0))
                if j == 0:
                    first[name] = (rec, res[name].pop("_series"))
            if mode == "R" and "S1" in res and "S5" in scenarios:
                res["S5"] = {k: res["S1"][k] for k in (MAIN, "MD-KKF gains from actual")}
            res["_checks"] = checks(res)
            per_seed.append(res)
            progress(f"Mode {mode} [{'#' * (j + 1)}{'.' * (len(seeds) - j - 1)}] seed {seed}: "
                     f"{time.perf_counter() - t0:.1f} s")
        out["modes"][mode] = {"per_seed": per_seed, "first": first}
    return out


def _stat(vals):
    v = np.asarray(vals, float)
    return float(np.median(v)), float(np.min(v)), float(np.max(v))


def _mmm(vals, scale=1.0, digits=3) -> str:
    from flexjoint_sim.results import fmt
    v = np.asarray(vals, float) * scale
    if not np.isfinite(v).all():
        return "–"
    med, lo, hi = _stat(v)
    return f"{fmt(med, digits)} [{fmt(lo, digits)}–{fmt(hi, digits)}]"


def tables(st: dict) -> tuple[dict, dict]:
    from flexjoint_sim.results import fmt, md_table
    data, tab = {"seeds": st["seeds"]}, {}
    for mode, m in st["modes"].items():
        ps = m["per_seed"]
        scen = [s for s in ps[0] if not s.startswith("_")]
        # summary in the layout of spec §8.8
        rows = []
        for s in scen:
            if s == "S5" or MAIN not in ps[0][s] or "B1 sensor position" not in ps[0][s]:
                continue
            g = lambda est, key, sc=1e3: _mmm([r[s][est][key] for r in ps], sc)  # noqa: E731
            row = [s, g(MAIN, "pos_rms"), g("B1 sensor position", "pos_rms"), g(MAIN, "vel_rms"),
                   g("B2 sensor velocity", "vel_rms"), g("B3 open-loop IMU", "vel_rms"), g(MAIN, "rot_rms"),
                   g(MAIN, "rot_max"), g(MAIN, "tilt_rms", 1e3 / math.sqrt(2)), g(MAIN, "yaw_rms")]
            if mode == "K":
                pr = PROTOTYPE.get(s)
                row.append(" / ".join(fmt(x) for x in pr) if pr else "–")
            rows.append(row)
        head = ["scenario", "RMS pos MD-KKF (mm)", "RMS pos B1 (mm)", "RMS vel MD-KKF (mm/s)", "RMS vel B2 (mm/s)",
                "RMS vel B3 (mm/s)", "orientation RMS (mrad)", "orientation max (mrad)", "tilt RMS per axis (mrad)",
                "yaw RMS (mrad)"]
        if mode == "K":
            head.append("§8.8 prototype: pos / B1 / vel / B2 / B3 / rot")
        tab[f"summary_{mode}"] = md_table(head, rows)
        # every estimator, every scenario
        rows = []
        for s in scen:
            for est in ROWS + ("MD-KKF gains from actual",):
                if est not in ps[0][s]:
                    continue
                if est == "MD-KKF gains from actual" and s not in ("S1", "S5"):
                    continue
                if s == "S5" and est not in (MAIN, "MD-KKF gains from actual"):
                    continue
                cells = [_mmm([r[s][est][k] for r in ps], 1e3) for k in
                         ("pos_rms", "pos_max", "vel_rms", "vel_max", "rot_rms", "rot_max")]
                rows.append([s, est] + cells)
        tab[f"estimators_{mode}"] = md_table(["scenario", "estimator", "pos RMS (mm)", "pos max (mm)",
                                              "vel RMS (mm/s)", "vel max (mm/s)", "orientation RMS (mrad)",
                                              "orientation max (mrad)"], rows)
        # MD-KKF vs B4 over the delays
        if "S1" in scen and ps[0]["S1"]["_delays"]:
            rows = []
            for D in ps[0]["S1"]["_delays"]:
                dd = [r["S1"]["_delays"][D] for r in ps]
                mk, b4 = "MD-KKF online gains", "B4 history replay"
                rp = [x[mk]["pos_rms"] / x[b4]["pos_rms"] for x in dd]
                rv = [x[mk]["vel_rms"] / x[b4]["vel_rms"] for x in dd]
                col = lambda est, k: _mmm([x[est][k] for x in dd], 1e3)  # noqa: E731
                rows.append([f"{D} ms", col(mk, "pos_rms"), col(b4, "pos_rms"), _mmm(rp), col(mk, "vel_rms"),
                             col(b4, "vel_rms"),
                             _mmm(rv), _mmm([x[mk]["rot_rms"] / x[b4]["rot_rms"] for x in dd]),
                             col("MD-KKF off-line", "pos_rms"), col("B1 sensor position", "pos_rms"),
                             fmt(dd[0]["reruns"]), fmt(dd[0]["replayed"])])
            tab[f"b4_{mode}"] = md_table(
                ["vision delay", "pos RMS MD-KKF (mm)", "pos RMS B4 (mm)", "pos MD-KKF / B4", "vel RMS MD-KKF (mm/s)",
                 "vel RMS B4 (mm/s)", "vel MD-KKF / B4", "orientation MD-KKF / B4", "pos RMS MD-KKF off-line (mm)",
                 "pos RMS B1 (mm)", "MD-KKF 9-vector re-runs (first seed)", "B4 replayed full steps (first seed)"],
                rows)
        # acceptance
        rows, dchk = [], {}
        for name in ps[0]["_checks"]:
            vals = [r["_checks"][name][0] for r in ps]
            ok = [r["_checks"][name][1] for r in ps]
            verdict = ("holds for every seed" if all(ok) else f"fails for {len(ok) - sum(ok)} of {len(ok)} seeds")
            rows.append([name, _mmm(vals), verdict])
            dchk[name] = {"values": vals, "passed": ok}
        tab[f"checks_{mode}"] = md_table(["§8.7 item", "measured, median [min–max] over seeds", "verdict"], rows)
        data[mode] = {"checks": dchk,
                      "per_seed": [{s: ({k: v for k, v in r[s].items() if not k.startswith("_")}
                                        | ({"delays": {str(D): v for D, v in r[s]["_delays"].items()}}
                                           if r[s].get("_delays") else {})
                                        | ({"tail_vel": r[s]["_tail"]} if "_tail" in r[s] else {}))
                                    for s in scen} for r in ps]}
    return data, tab


def main(argv=None) -> int:
    from flexjoint_sim.results import run_study
    ap = reproduce_ee_parser()
    a = ap.parse_args(argv)
    modes = tuple(m.strip() for m in a.modes.split(",") if m.strip())
    groups = [g.strip() for g in a.scenarios.split(",") if g.strip()]
    bad = (set(modes) - {"R", "K"}) | (set(groups) - set(GROUPS))
    if bad or a.seeds < 1:
        ap.error(f"unknown modes/scenarios {sorted(bad)} (modes R, K; scenarios {', '.join(GROUPS)}); --seeds >= 1")
    scen = tuple(s for g in groups for s in GROUPS[g])
    seeds = list(range(a.first_seed, a.first_seed + a.seeds))
    print(f"reproduce_ee: spec 03 §8, modes {', '.join(modes)}, scenarios {', '.join(scen)}, {len(seeds)} seeds",
          flush=True)
    t0 = time.perf_counter()
    st = study(seeds, modes, scen, progress=lambda s: print(s, flush=True))
    data, tab = tables(st)
    from .repro_ch4_plots import plots
    run_study(a.name, "reproduce_ee", argv, data, tab, seeds=seeds, plot_dir=a.plots, t0=t0,
              plots=lambda figdir: [f for mode in modes for f in plots(st, figdir, mode)],
              summary=[(f"Mode {mode}: summary (median [min–max] over seeds)",
                        (f"summary_{mode}", f"checks_{mode}", f"b4_{mode}")) for mode in modes])
    return 0


if __name__ == "__main__":
    sys.exit(main())
