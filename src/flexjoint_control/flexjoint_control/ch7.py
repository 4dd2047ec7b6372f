"""Seed ch. 7 study in process: motor-side disturbance rejection on the FANUC M-16iB/20 (spec 05
B.3-B.12, recipe C.3).

* ``nominal_config()``        the controller's model: the arm YAML with the payload mass scaled
                              (C.3: 0.8) and the "w.o. payload" friction rows of Table B.1.
* ``feedforward()``           B.12.1 offline F1 + F2, Eqs. (7.11)-(7.13): IK of the TCP path ->
                              q_ld, RNEA with the nominal model -> tau_ld, q_md = N(q_ld + K^-1 tau_ld),
                              tau_md, tau_ff, and the split tau_ln = J_n ddq_md + D_n dq_md,
                              tau_nl = tau_ff - tau_ln, as the controller's PlanTables.
* ``Ch7Runner``               the truth plant (flexjoint_sim.fanuc.FlexibleArm, gravity, LuGre) and
                              the controller node's core (baseline.BaselineController with the B.5
                              gains and the DOB / ARC of flexjoint_control.disturbance) in one loop,
                              in the node's order and unit conversions (encoders in load-side scale).
* ``single_axis()``           C.3's single-axis prototype check and C.4's ramp check: one joint
                              (two-mass testbed of Table 2.1, or its rigid nominal model) under
                              given motor / load disturbances, regulation at q_md = 0.
* ``metrics()``               C.3 indices on t in [1.5, 6.0] s: motor error e/N per joint (RMS, max),
                              TCP error from FK of the true load angles, amplitude spectrum and
                              band-limited RMS below 2 Hz, tau_int vs the PID-only tau_pid.

Model code is imported, never restated: the plant, its decoupled nominal model and the Pinocchio
robot from flexjoint_sim.fanuc, IK from flexjoint_sim.cartesian, (7.10) from twomass.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

# --- model layer (flexjoint_sim): every model import of this module ---
from flexjoint_sim import cartesian, linear_model
from flexjoint_sim.fanuc import FanucRobot, FlexibleArm, decoupled_model, load_config
from flexjoint_sim.model.lti import centred_derivative
from flexjoint_sim.model.twomass import rigid_equivalent
from flexjoint_sim.params import load_single_joint_config

from .baseline import BaselineController, NominalJoints, PIDGains, PlanTables
from .disturbance import LowSpeedGate, RejectionConfig, arc_bounds
from .nominal import b5_gains

WINDOW = (1.5, 6.0)          # s, C.3 metric window (the seed's Experimentor initialisation ends at 1.5 s)
BAND_HZ = 2.0                # C.3: band-limited RMS below 2 Hz
SGN_ALPHA = 20.0             # s/rad, Remark 7.2 project choice
LABELS = {"none": "PID", "dob": "PID+DOB", "arc": "PID+ARC"}


# ------------------------------------------------------------------------------- nominal model
def nominal_config(payload_scale: float = 0.8, friction_set: str = "without_payload", base=None):
    """C.3 model mismatch: the controller's copy of the arm YAML (payload mass x payload_scale,
    friction rows `friction_set`); the plant keeps the YAML (with payload, 'w. payload' rows)."""
    truth = base if base is not None else load_config()
    over = {"payload": {"mass": float(truth.payload.mass) * payload_scale},
            "friction": {"set": friction_set}}
    return load_config(overrides=over)


def nominal_joints(cfg_nom) -> NominalJoints:
    """NominalJoints of the decoupled model (2.26) at the nominal posture (spec 01 §5.3)."""
    dm = decoupled_model(cfg_nom)
    return NominalJoints(N=dm.N, Jm=dm.Mm, Jl=dm.Mn, kj=dm.KJ, dj=dm.DJ, dm=dm.Dm, dl=dm.Dl)


# ------------------------------------------------------------------------- feedforward (B.12.1)
@dataclass
class Ch7Feedforward:
    """Per-sample outputs of B.12.1 (rows = samples), motor side unless stated."""

    path: cartesian.TcpPath
    q_ld: np.ndarray
    tau_ld: np.ndarray           # load side, Eq. (7.11a)
    q_md: np.ndarray
    dq_md: np.ndarray
    ddq_md: np.ndarray
    tau_ff: np.ndarray           # Eq. (7.11d)
    tau_ln: np.ndarray           # Eq. (7.13a)
    tau_nl: np.ndarray           # Eq. (7.13b)
    info: dict = field(default_factory=dict)

    def tables(self) -> PlanTables:
        return PlanTables(self.q_md, self.dq_md, self.tau_ln, self.tau_nl)


def feedforward(path: cartesian.TcpPath, cfg_nom, robot_nom=None, sgn_alpha: float = SGN_ALPHA) -> Ch7Feedforward:
    """B.12.1 with the nominal model cfg_nom (IK is kinematics only: the payload mass does not move
    the TCP). Derivatives of tau_ld by centred differences (lti.centred_derivative)."""
    robot = robot_nom if robot_nom is not None else FanucRobot(cfg_nom)
    pl = cartesian.arm_plan(path, cfg_nom, robot, feedforward="none", deflection_compensation=False)
    q, dq, ddq = pl.q, pl.dq, pl.ddq
    Ts = path.Ts
    tau_ld = np.array([robot.rnea(q[k], dq[k], ddq[k]) for k in range(len(q))])     # (7.11a), f_ext,d = 0
    nom = nominal_joints(cfg_nom)
    N, Kj = nom.N, nom.kj
    q_md = N * (q + tau_ld / Kj)                                                     # (7.11b)
    dq_md = N * (dq + centred_derivative(tau_ld, 1, Ts) / Kj)
    ddq_md = N * (ddq + centred_derivative(tau_ld, 2, Ts) / Kj)
    Jn, Dn = rigid_equivalent(nom)                                                   # (7.10), (7.13)
    fr = cfg_nom.friction
    Fc_hat = np.asarray(fr.Fc, float) + np.asarray(cfg_nom.drive.Flc, float) / N    # Remark 7.1
    tau_md = nom.Jm * ddq_md + Dn * dq_md + Fc_hat * (2.0 / np.pi) * np.arctan(sgn_alpha * dq_md)  # (7.11c), (7.12)
    tau_ff = tau_md + tau_ld / N                                                     # (7.11d)
    tau_ln = Jn * ddq_md + Dn * dq_md                                                # (7.13a)
    info = dict(pl.info, sgn_alpha=sgn_alpha, Jn=Jn, Dn=Dn, Fc_hat=Fc_hat)
    return Ch7Feedforward(path, q, tau_ld, q_md, dq_md, ddq_md, tau_ff, tau_ln, tau_ff - tau_ln, info)


def translated_tcp1(dx: float = 0.0, Ts: float = 0.001) -> cartesian.TcpPath:
    """TCP-1 shifted along x0 by dx (S7-3), orientation unchanged."""
    PA, PB = np.array([1.00, 0.05, 1.15]), np.array([0.90, -0.25, 0.75])
    sh = np.array([dx, 0.0, 0.0])
    path = cartesian.ch7_tcp1(Ts, PA=tuple(PA + sh), PB=tuple(PB + sh))
    path.name = "ch7_tcp1" if dx == 0 else f"ch7_tcp1{dx:+.2f}"
    return path


def inertia_range(q_ld: np.ndarray, robot: FanucRobot, joint: int = 1, every: int = 10) -> tuple[float, float]:
    """min / max of M_l(q)[joint, joint] along a joint path (C.3 S7-3: M_n2 with joint = 1)."""
    vals = [robot.M_l(q)[joint, joint] for q in q_ld[::every]]
    return float(min(vals)), float(max(vals))


# -------------------------------------------------------------------------------------- runner
@dataclass
class Ch7Setup:
    rejection: str = "none"                   # none | dob | arc
    dx: float = 0.0                           # S7-3 path translation (m)
    payload_scale: float = 0.8                # C.3 nominal payload mass factor
    friction_set: str = "without_payload"     # C.3 nominal friction rows
    bound_scale: float = 1.0                  # S7-4a: 0.25
    torque_limit_ff_factor: float = 0.0       # S7-4b: 1.2 (tau_max = factor max|tau_ff|); 0 = motor limits
    seed: int = 0                             # encoder phase: initial motor angle + U(-1/2, 1/2) count
    rejection_overrides: dict = field(default_factory=dict)   # RejectionConfig fields (e.g. antiwindup)
    integrator_limit: float = 1.0             # N m, B.12.2 `integrator_limit`


class Ch7Context:
    """What every run of one path shares: true plant config, nominal model, feedforward, gains."""

    def __init__(self, dx: float = 0.0, payload_scale: float = 0.8, friction_set: str = "without_payload",
                 plant_overrides: dict | None = None):
        self.cfg = load_config(overrides=plant_overrides or None)     # the truth plant
        self.cfg_nom = nominal_config(payload_scale, friction_set, load_config())
        self.robot = FanucRobot(self.cfg)
        self.robot_nom = FanucRobot(self.cfg_nom)
        self.path = translated_tcp1(dx, self.cfg.sim.dt)
        t0 = time.perf_counter()
        self.ff = feedforward(self.path, self.cfg_nom, self.robot_nom)
        self.plan_s = time.perf_counter() - t0
        self.nom = nominal_joints(self.cfg_nom)
        self.gains = b5_gains(self.nom)
        self.key = (dx, payload_scale, friction_set)

    def m_n2_range(self) -> tuple[float, float]:
        return inertia_range(self.ff.q_ld, self.robot)


class Ch7Runner:
    def __init__(self, setup: Ch7Setup, ctx: Ch7Context | None = None):
        self.s = setup
        self.ctx = ctx if ctx is not None else Ch7Context(setup.dx, setup.payload_scale, setup.friction_set)
        c = self.ctx
        if c.key != (setup.dx, setup.payload_scale, setup.friction_set):
            raise ValueError("Ch7Runner: the context was built for another path / nominal model")
        tau_motor = np.asarray(c.cfg.limits.tau_max, float)
        peak = np.max(np.abs(c.ff.tau_ff), axis=0)
        self.torque_limit = (setup.torque_limit_ff_factor * peak if setup.torque_limit_ff_factor > 0
                             else tau_motor)
        d_min, d_max = arc_bounds(c.ff.tau_ff, self.torque_limit, setup.bound_scale)     # B.7 rule
        self.rejection = RejectionConfig(setup.rejection, d_min=tuple(d_min), d_max=tuple(d_max),
                                         **setup.rejection_overrides)
        gains = replace(c.gains, integrator_limit=setup.integrator_limit)
        self.ctrl = BaselineController(c.nom, gains, c.cfg.sim.dt, self.torque_limit, "exact",
                                       rejection=self.rejection)
        self.arm = FlexibleArm(c.cfg, seed=setup.seed)

    def initial_state(self) -> dict:
        """Home of the path at rest, springs pre-deflected by the true gravity; the encoder phase
        (seed) shifts the motor angles by a uniform sub-count offset (the only noise of the loop)."""
        c, arm = self.ctx, self.arm
        ql0 = c.ff.q_ld[0]
        qm0 = arm.N * (ql0 + c.robot.G(ql0) / arm.KJ)
        rng = np.random.default_rng(self.s.seed)
        res = c.cfg.sensors.encoder.resolution
        return {"q_l": ql0, "q_m": qm0 + res * rng.uniform(-0.5, 0.5, arm.n)}

    def run(self) -> dict:
        c, ctrl, arm = self.ctx, self.ctrl, self.arm
        ff = c.ff
        ctrl.load_tables(ff.tables())
        ctrl.reset()
        m = arm.reset(**self.initial_state(), seed=self.s.seed)
        Ns, n = ff.q_md.shape
        N = ctrl.nominal.N
        log = {k: np.zeros((Ns, n)) for k in ("q_m", "e", "tau_pid", "tau_int", "u", "gate", "d_hat", "p", "q_l",
                                              "dq_m_true")}
        log["sat"] = np.zeros((Ns, n), dtype=bool)
        tcp = np.zeros((Ns, 3))
        dr = ctrl.dr
        t0 = time.perf_counter()
        for k in range(Ns):
            # plant_node publishes the encoders in load-side scale; controller_node scales back
            q = m.q_m_load * N
            out = ctrl.step(k, q, m.dq_m_load * N)
            log["q_m"][k], log["e"][k] = q, out.q_md - q                 # e = q_md - q_m (spec 05 §0.2)
            log["tau_pid"][k], log["u"][k], log["sat"][k] = out.tau_fb, out.u, out.saturated
            log["q_l"][k], log["dq_m_true"][k], tcp[k] = m.truth.q_l, m.truth.dq_m, m.truth.tcp_position
            if dr is not None:
                log["tau_int"][k], log["gate"][k] = out.tau_int, dr.g
                log["d_hat"][k], log["p"][k] = dr.d_hat, dr.p
            m = arm.step(out.u)
        wall = time.perf_counter() - t0
        if arm.tripped:
            raise RuntimeError(f"{LABELS[self.s.rejection]}: the arm tripped (over-speed) at t = {arm.t:.3f} s")
        gate = (dr.gate if dr is not None else LowSpeedGate(0.01 * N, 0.02 * N, n))(ff.dq_md)   # B.12.5
        return {"label": LABELS[self.s.rejection], "setup": self.s, "log": log, "tcp": tcp,
                "tcp_d": c.path.p, "t": c.path.t, "N": N, "gate": gate, "wall_s": wall,
                "torque_limit": self.torque_limit, "d_min": np.asarray(self.rejection.d_min),
                "d_max": np.asarray(self.rejection.d_max),
                "ks": None if dr is None else dr.ks, "gamma": None if dr is None else dr.gamma,
                "tau_s": None if dr is None else dr.tau_s}


# ------------------------------------------------------------------------- single axis (C.3, C.4)
PROTOTYPE = {"PID": 4.74e-5, "PID+DOB": 1.22e-5, "PID+ARC": 1.18e-5, "corr_dob": 0.997, "corr_arc": 0.999}
PROTOTYPE_GAINS = dict(kp=30.0, kv=0.3, ki=1.0)      # seed ch. 6 testbed gains (C.3 prototype)


def prototype_disturbances(t):
    """C.3 prototype: motor 0.05 + 0.05 sin(pi t) N m, load 3 sin(0.6 pi t) N m."""
    return 0.05 + 0.05 * np.sin(np.pi * t), 3.0 * np.sin(0.6 * np.pi * t)


def single_axis(rejection: str, T: float = 10.0, plant: str = "two_mass", disturbances=prototype_disturbances,
                encoder_counts: int = 0, rejection_overrides: dict | None = None, integrator_limit: float = 1e9,
                torque_limit: float = 1e9, reference=None) -> dict:
    """One joint of the single-joint testbed (Table 2.1) held at q_md = 0 against disturbances(t) ->
    (d_m, d_l), N m, held over each 1 ms period. plant two_mass: the linear two-mass model (2.12),
    exact ZOH (flexjoint_sim.linear_model.discretize); rigid: the nominal model (7.18)
    J_n ddq + D_n dq = tau + d_m + d_l/N. Velocity = backward difference of the (quantised when
    encoder_counts > 0) motor angle, as on the arm. Gate off (no reference motion) unless overridden.
    reference: optional (q_md, dq_md, ddq_md) arrays (motor side) with the nominal linear
    feedforward tau_ln = J_n ddq_md + D_n dq_md, Eq. (7.13a)."""
    from scipy import signal
    cfg = load_single_joint_config()
    p, Ts = cfg.plant, cfg.Ts
    nom = NominalJoints.from_params(p)
    if plant == "two_mass":
        Ad, Bd = linear_model.discretize(p, Ts)                   # inputs [u, d_m, d_l]
    elif plant == "rigid":
        Jn, Dn = (float(a[0]) for a in rigid_equivalent(nom))
        A = np.array([[0.0, 1.0], [0.0, -Dn / Jn]])
        B = np.array([[0.0, 0.0, 0.0], [1.0 / Jn, 1.0 / Jn, 1.0 / (p.N * Jn)]])
        Ad, Bd, *_ = signal.cont2discrete((A, B, np.eye(2), np.zeros((2, 3))), Ts, method="zoh")
    else:
        raise ValueError("plant must be two_mass or rigid")
    Ns = int(round(T / Ts))
    ov = {"gate_v_off": 0.0, "gate_v_on": 0.0, **(rejection_overrides or {})}
    gains = PIDGains(**PROTOTYPE_GAINS, integrator_limit=integrator_limit)
    ctrl = BaselineController(nom, gains, Ts, torque_limit, "exact", rejection=RejectionConfig(rejection, **ov))
    z = np.zeros((Ns, 1))
    if reference is None:
        ctrl.load_tables(PlanTables(z, z, z, z))
    else:
        Jn, Dn = (float(a[0]) for a in rigid_equivalent(nom))
        q_md, dq_md, ddq_md = (np.asarray(a, float).reshape(Ns, 1) for a in reference)
        ctrl.load_tables(PlanTables(q_md, dq_md, Jn * ddq_md + Dn * dq_md, z))
    ctrl.reset()
    res = 2 * np.pi / encoder_counts if encoder_counts else 0.0
    x = np.zeros(Ad.shape[0])
    t = np.arange(Ns) * Ts
    dm, dl = disturbances(t)
    dm, dl = np.broadcast_to(dm, t.shape), np.broadcast_to(dl, t.shape)
    log = {k: np.zeros(Ns) for k in ("e", "tau_pid", "tau_int", "u", "d_hat", "p", "gate")}
    q_prev = None
    for k in range(Ns):
        q = np.rint(x[0] / res) * res if res else x[0]
        v = 0.0 if q_prev is None else (q - q_prev) / Ts
        q_prev = q
        out = ctrl.step(k, np.array([q]), np.array([v]))
        log["e"][k] = (out.q_md[0] - q) / p.N                         # e = q_md - q_m, load scale
        log["tau_pid"][k], log["u"][k] = out.tau_fb[0], out.u[0]
        if ctrl.dr is not None:
            log["tau_int"][k], log["d_hat"][k], log["p"][k] = out.tau_int[0], ctrl.dr.d_hat[0], ctrl.dr.p[0]
            log["gate"][k] = ctrl.dr.g[0]
        x = Ad @ x + Bd @ np.array([out.u[0], dm[k], dl[k]])
    log["t"] = t
    log["rms"] = float(np.sqrt(np.mean(log["e"] ** 2)))
    log["label"] = LABELS[rejection]
    return log


# ------------------------------------------------------------------------------------- metrics
def window_mask(t: np.ndarray, window=WINDOW) -> np.ndarray:
    return (t >= window[0] - 1e-9) & (t <= window[1] + 1e-9)


def amplitude_spectrum(x: np.ndarray, Ts: float):
    """Single-sided amplitude spectrum (rectangular window) along axis 0: (f, A)."""
    M = x.shape[0]
    X = np.fft.rfft(x, axis=0)
    A = np.abs(X) / M
    A[1:] *= 2.0
    if M % 2 == 0:
        A[-1] /= 2.0
    return np.fft.rfftfreq(M, Ts), A


def band_rms(x: np.ndarray, Ts: float, f_max: float = BAND_HZ) -> np.ndarray:
    """RMS of the content of x below f_max (Parseval over the rfft bins, DC included): the
    bins of a full band add up to the RMS of x."""
    M = x.shape[0]
    X = np.fft.rfft(x, axis=0)
    f = np.fft.rfftfreq(M, Ts)
    w = np.full(f.size, 2.0)
    w[0] = 1.0
    if M % 2 == 0:
        w[-1] = 1.0
    sel = f <= f_max
    return np.sqrt(np.sum((w[sel, None] * np.abs(X[sel]) ** 2), axis=0)) / M


def metrics(r: dict, window=WINDOW) -> dict:
    """C.3 indices of one run."""
    t, Ts = r["t"], float(r["t"][1] - r["t"][0])
    w = window_mask(t, window)
    el = r["log"]["e"][w] / r["N"]                      # load-side scale
    etcp = np.linalg.norm(r["tcp"][w] - r["tcp_d"][w], axis=1)
    f, A = amplitude_spectrum(el, Ts)
    return {"motor_rms": np.sqrt(np.mean(el ** 2, axis=0)), "motor_max": np.max(np.abs(el), axis=0),
            "tcp_rms": float(np.sqrt(np.mean(etcp ** 2))), "tcp_max": float(np.max(etcp)),
            "band_rms": band_rms(el, Ts), "spectrum_f": f, "spectrum_A": A,
            "tcp_err": etcp, "sat_samples": int(np.sum(r["log"]["sat"][w].any(axis=1)))}


def torque_match(r_int: dict, r_pid: dict, window=WINDOW) -> dict:
    """Fig. 7.12: tau_int of a DOB / ARC run against tau_pid of the PID-only run, per joint, over
    the samples of the window where the gate is fully open (g = 1)."""
    w = window_mask(r_int["t"], window)
    ti, tp, g = r_int["log"]["tau_int"][w], r_pid["log"]["tau_pid"][w], r_int["gate"][w]
    n = ti.shape[1]
    corr, rmsd, count = np.full(n, np.nan), np.full(n, np.nan), np.zeros(n, dtype=int)
    for i in range(n):
        s = g[:, i] >= 1.0
        count[i] = int(s.sum())
        if count[i] > 2:
            corr[i] = np.corrcoef(ti[s, i], tp[s, i])[0, 1]
            rmsd[i] = np.sqrt(np.mean((ti[s, i] - tp[s, i]) ** 2))
    return {"corr": corr, "rms_diff": rmsd, "samples": count}


def lowpass(x: np.ndarray, Ts: float, f_hz: float = BAND_HZ) -> np.ndarray:
    """Zero-phase 4th-order Butterworth along axis 0 (for comparing slow torques, Fig. 7.12)."""
    from scipy import signal
    sos = signal.butter(4, f_hz, fs=1.0 / Ts, output="sos")
    return signal.sosfiltfilt(sos, x, axis=0)


def torque_match_lowpass(r_int: dict, r_pid: dict, window=WINDOW, f_hz: float = BAND_HZ) -> dict:
    """torque_match on the torques below f_hz: the PID torque carries the velocity quantisation
    (K_v x one count per ms, 0.18 N m on J1), which hides the slow part the inner loop takes over."""
    Ts = float(r_int["t"][1] - r_int["t"][0])
    a = {"t": r_int["t"], "gate": r_int["gate"], "log": {"tau_int": lowpass(r_int["log"]["tau_int"], Ts, f_hz)}}
    b = {"log": {"tau_pid": lowpass(r_pid["log"]["tau_pid"], Ts, f_hz)}}
    return torque_match(a, b, window)


def residual_disturbance(r: dict, ff: Ch7Feedforward) -> np.ndarray:
    """d_l = J_n ddq_m + D_n dq_m - (tau_m - tau_nl) (Eqs. 7.18, 7.35) from the plant's true motor
    velocity: what a perfect inner loop would have to cancel."""
    Ts = float(r["t"][1] - r["t"][0])
    v = r["log"]["dq_m_true"]
    Jn, Dn = ff.info["Jn"], ff.info["Dn"]
    return Jn * np.gradient(v, Ts, axis=0) + Dn * v - (r["log"]["u"] - ff.tau_nl)


def saturation_episodes(sat: np.ndarray, Ts: float, merge_s: float = 0.05) -> list[tuple[int, int]]:
    """[(k_start, k_end)] of one joint's saturated samples, gaps shorter than merge_s merged."""
    idx = np.flatnonzero(sat)
    if idx.size == 0:
        return []
    gap = int(round(merge_s / Ts))
    out, a, b = [], idx[0], idx[0]
    for k in idx[1:]:
        if k - b > gap:
            out.append((int(a), int(b)))
            a = k
        b = k
    out.append((int(a), int(b)))
    return out


def recovery(r_sat: dict, r_ref: dict, settle_s: float = 0.5, tol: float = 0.10, window=WINDOW) -> list[dict]:
    """C.3 S7-4: after each saturated episode (per joint), the largest |e_sat - e_ref| from
    settle_s after the episode to the next episode (or the end), relative to the unsaturated run's
    peak |e| of that joint in the window; holds when <= tol."""
    t, Ts = r_sat["t"], float(r_sat["t"][1] - r_sat["t"][0])
    e1, e0 = r_sat["log"]["e"] / r_sat["N"], r_ref["log"]["e"] / r_ref["N"]
    w = window_mask(t, window)
    out = []
    for i in range(e1.shape[1]):
        eps = saturation_episodes(r_sat["log"]["sat"][:, i], Ts)
        scale = float(np.max(np.abs(e0[w, i])))
        for n_ep, (a, b) in enumerate(eps):
            k0 = b + int(round(settle_s / Ts))
            k1 = eps[n_ep + 1][0] if n_ep + 1 < len(eps) else len(t)
            if k0 >= k1:
                out.append({"joint": i + 1, "t_start": t[a], "t_end": t[b], "evaluated": False,
                            "ratio": None, "holds": None})
                continue
            ratio = float(np.max(np.abs(e1[k0:k1, i] - e0[k0:k1, i]))) / scale
            out.append({"joint": i + 1, "t_start": float(t[a]), "t_end": float(t[b]), "evaluated": True,
                        "ratio": ratio, "holds": ratio <= tol})
    return out
