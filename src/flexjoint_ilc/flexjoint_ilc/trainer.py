"""ILC trainer: iteration bag k -> plan k+1 (seed ch. 8, spec 06 §5.7 and §12.4 "trainer algorithm").

Learning is a pure function of the bag and the trainer configuration: it reads only what the bag
holds (desired trajectory, applied plan, commands, the learning signal the configuration names,
the learner state the campaign put into the iteration metadata) and never simulator ground truth.
A bag that is missing, truncated or foreign raises BagError; an update whose learning error grew
by more than `reject_growth_factor` over the best iteration raises UpdateRejected. In both cases
the caller keeps the best plan it has.

Settings (spec 06 §8.3, §5.6): RefILC(L), TrqILC(L), TrqILC(M), RefILC(L)+TrqILC(L) (the seed's
hybrid), RefILC(L)+TrqILC(M) (Miyazaki-type pairing), RefILC(M)+TrqILC(M), and NormOpt(L): a lifted
norm-optimal ILC on the torque feedforward (not in the seed), for comparison.

CLI (what `ros2 run flexjoint_ilc trainer` runs):
    trainer BAG --out PLAN.npz [--setting 'RefILC(L)+TrqILC(L)'] [--q-cutoff-hz 30]
            [--signal load_encoder|estimate|smoother] [--namespace /my_robot] [--iteration K]
Exit codes: 0 plan written; 2 refused (bag missing, cut off, incomplete or foreign; data not
finite or outliers; update rejected), with one line saying why; 1 bad configuration or output.
"""
from __future__ import annotations

import hashlib
import inspect
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from flexjoint_control.baseline import PIDGains, closed_loop_impulse
from flexjoint_sim import interfaces as ifc
from flexjoint_sim.model.learning import learning_model
from flexjoint_sim.model.nominal import robot_model

from .bagio import BagError, IterationRecord, read_iteration
from .cli import trainer_parser
from .learning_data import DataLimits, TrainingRecord, check_angle, check_learning_data
from .laws import (QFilterConfig, apply_QL, ch8_gains, ch9_gains, ep_norm, filter_columns, q_filter, simulate_zoh,
                   torque_stage_settled)
from .settings import HYBRID, SETTINGS, SIGNALS

SMOOTHER_STREAMS = (ifc.JOINT_STATES, ifc.LOAD_IMU_1, ifc.LOAD_IMU_2)


class UpdateRejected(RuntimeError):
    """The measured error grew too much: keep the best plan (DESIGN principle 7)."""


@dataclass(frozen=True)
class TrainerConfig:
    setting: str = HYBRID
    learning_signal: str = "load_encoder"
    gain_law: str = "auto"             # auto: fixed gains for one stage, ch9_eq912 for two (see docs/ilc.md)
    ep_settled_latch: bool = True      # (9.12a): rho = 1 once ||e_p|| rose above its best (laws.torque_stage_settled)
    gamma_r: float = 1.0               # fixed-gain values (single-stage settings)
    gamma_u: float = 1.0
    ch8_norm: str = "l1_of_l2"         # spec 06 §5.3 switch
    q: QFilterConfig = field(default_factory=QFilterConfig)
    reject_growth_factor: float = 2.0  # reject if e_rms > factor * best e_rms so far (inf: never)
    rho_limit: float = 0.05            # rad, bound on the learned load-side reference offset
    tau_nl_limit: float = 2.0          # N·m, bound on the learned torque feedforward
    normopt_weight: float = 1e-2       # NormOpt(L): change penalty relative to ||G||^2
    gains: PIDGains = field(default_factory=PIDGains)   # the controller's C for NormOpt's lifted model
    # learning_signal 'smoother': variance (rad^2) of the KKF pseudo-measurement theta_m/N. Its error
    # is the joint deflection (sigma ~ 4e-4 rad, correlated over ~0.1 s = 100 samples), taken as
    # white noise of the same low-frequency power, sigma^2 tau_c / Ts ~ 1e-5 (docs/ilc.md)
    smoother_R11: float = 1e-5

    def __post_init__(self):
        if self.setting not in SETTINGS:
            raise ValueError(f"unknown ILC setting {self.setting!r}; choose from {list(SETTINGS)}")
        if self.learning_signal not in SIGNALS:
            raise ValueError(f"learning_signal must be one of {sorted(SIGNALS)}")
        if not (self.smoother_R11 > 0 and math.isfinite(self.smoother_R11)):
            raise ValueError(f"smoother_R11 must be > 0, got {self.smoother_R11!r}")
        if self.gain_law not in ("auto", "fixed", "ch8_example", "ch9_eq912"):
            raise ValueError("gain_law must be auto, fixed, ch8_example or ch9_eq912")

    @property
    def stages(self):
        return SETTINGS[self.setting]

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

    @property
    def learner_state(self) -> dict:
        return self.info.get("learner_state", {})

    def save(self, path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, positions=self.positions, effort=self.effort, Ts=self.Ts,
                 joint_names=np.array(self.joint_names), info=json.dumps(self.info))
        return path

    def save_bag(self, path, t0_ns: int = 0) -> Path:
        """The plan as a one-message rosbag2/MCAP bag on `plan` (trajectory_msgs/JointTrajectory),
        readable by `ros2 bag play` to feed a controller node directly."""
        from flexjoint_sim.topic_names import absolute_name

        from .bagio import TYPESTORE, serialize
        from .mcapbag import BagWriter, qos_entry
        T = TYPESTORE.types
        P, D = T["trajectory_msgs/msg/JointTrajectoryPoint"], T["builtin_interfaces/msg/Duration"]
        Ts_ns = int(round(self.Ts * 1e9))
        pts = [P(positions=self.positions[j].copy(), velocities=np.zeros(0), accelerations=np.zeros(0),
                 effort=self.effort[j].copy(), time_from_start=D(sec=(j * Ts_ns) // 10**9, nanosec=(j * Ts_ns) % 10**9))
               for j in range(self.positions.shape[0])]
        stamp = T["builtin_interfaces/msg/Time"](sec=t0_ns // 10**9, nanosec=t0_ns % 10**9)
        hdr = T["std_msgs/msg/Header"](stamp=stamp, frame_id="")
        msg = T["trajectory_msgs/msg/JointTrajectory"](header=hdr, joint_names=list(self.joint_names), points=pts)
        path = Path(path)
        w = BagWriter(path, TYPESTORE)          # rosbag2 conventions: absolute name, the latched QoS offered
        c = w.add_topic(absolute_name(ifc.PLAN), ifc.TYPES[ifc.PLAN],
                        [qos_entry(depth=1, durability="transient_local")])
        w.write(c, t0_ns, serialize(msg, ifc.TYPES[ifc.PLAN]))
        w.close()
        return path

    @classmethod
    def load(cls, path) -> "Plan":
        with np.load(path, allow_pickle=False) as z:
            return cls(z["positions"], z["effort"], [str(s) for s in z["joint_names"]], float(z["Ts"]),
                       json.loads(str(z["info"])))


def trainer_streams(cfg: TrainerConfig) -> tuple:
    if cfg.learning_signal == "smoother":
        return SMOOTHER_STREAMS + (ifc.COMMAND,)
    return (SIGNALS[cfg.learning_signal], ifc.COMMAND, ifc.JOINT_STATES)


def smoothed_load_angle(rec: IterationRecord, R11: float = 1e-5) -> np.ndarray:
    """The acausal learning signal: KKF-AG + RTS smoother over iteration k's motor encoder, gyro
    and accelerometer pair (flexjoint_estimation.smoother; spec 06 §7, spec 04 §7.3). The model
    constants (N, R_a) come from the single-joint parameter file, as for the estimator node."""
    from flexjoint_estimation.pipeline import EstimatorSettings, model_from_settings
    from flexjoint_estimation.smoother import kkf_smooth
    if len(rec.meta.get("joint_names", [])) != 1:
        raise BagError(f"{rec.path}: the smoother learning signal is single-joint only "
                       f"(joints {rec.meta.get('joint_names')})")
    for topic in SMOOTHER_STREAMS:
        if topic not in rec.streams:
            raise BagError(f"{rec.path}: the smoother learning signal needs {topic}, which is not in the bag")
    from flexjoint_estimation.kkf import TABLE_3_1, combine_accelerometers
    s = EstimatorSettings(filter="kkf_ag", R=f"{R11!r},{TABLE_3_1['n_vl']!r}")
    model = model_from_settings(s)
    if abs(model.Ts - rec.Ts) > 1e-12:
        raise BagError(f"{rec.path}: bag sample time {rec.Ts} s differs from the estimator model's "
                       f"{model.Ts} s; the smoother cannot use it")
    js, i1, i2 = (rec.streams[t] for t in SMOOTHER_STREAMS)
    acc = combine_accelerometers(i1["acc_x"][:, 0], i2["acc_x"][:, 0], model.R_a)   # Eq. (2.37)
    gyro = i1["gyro_z"][:, 0].copy()
    if "gyro_valid" in i1:
        gyro[i1["gyro_valid"][:, 0] == 0] = np.nan          # flagged "no gyro": coasted, as live
    out = kkf_smooth(js["position"][:, 0] * model.N, acc, gyro, s, model)
    return out["theta_l"][:, None]


def learning_signal(rec: IterationRecord, cfg: TrainerConfig) -> np.ndarray:
    if cfg.learning_signal == "smoother":
        return smoothed_load_angle(rec, cfg.smoother_R11)
    topic = SIGNALS[cfg.learning_signal]
    if topic not in rec.streams:
        raise BagError(f"{rec.path}: learning signal {cfg.learning_signal} ({topic}) is not in the bag")
    return rec.streams[topic]["position"]


@lru_cache(maxsize=8)
def _torque_limit(robot: str) -> tuple:
    """The actuators' torque limits (model YAML), which no recorded command can exceed."""
    return tuple(float(v) for v in robot_model(robot).torque_limit)


def _stream(rec, topic, field_):
    try:
        return rec.streams[topic][field_]
    except KeyError:
        raise BagError(f"{rec.path}: {topic}.{field_} is needed by the trainer but not in the bag") from None


def _normopt_step(e: np.ndarray, g: np.ndarray, weight: float) -> np.ndarray:
    """d = argmin ||e - G d||^2 + w ||d||^2 with G lower-triangular Toeplitz(g): (G'G + wI) d = G'e,
    solved by conjugate gradients with FFT Toeplitz products (no 4001x4001 matrix is formed)."""
    from scipy.linalg import matmul_toeplitz
    from scipy.sparse.linalg import LinearOperator, cg
    n = g.size
    z = np.zeros(n)
    Gx = lambda v: matmul_toeplitz((g, z), v)            # noqa: E731
    GTx = lambda v: matmul_toeplitz((z, g), v)           # noqa: E731 (transpose: upper triangular)
    z[0] = g[0]
    w = weight * float(np.max(np.abs(np.fft.rfft(g, 2 * n)))) ** 2   # ||G||^2 <~ max |symbol|^2
    op = LinearOperator((n, n), matvec=lambda v: GTx(Gx(v)) + w * v, dtype=float)
    # scipy < 1.12 (Jazzy's apt 1.11.4) names the relative tolerance `tol`; atol=0 is 1.12's default,
    # so both stop at ||r|| <= 1e-8 ||b||
    tol = "rtol" if "rtol" in inspect.signature(cg).parameters else "tol"
    d, info = cg(op, GTx(e), maxiter=500, atol=0.0, **{tol: 1e-8})
    return d


def train(rec: IterationRecord | TrainingRecord, cfg: TrainerConfig) -> Plan:
    """One ILC update (spec 06 §5.7). Returns plan k+1; raises UpdateRejected or BagError
    (BadLearningData when the record holds values it must not learn from), ValueError for a
    robot or nominal_scale the model layer does not know.

    Three stages, each once (issue 13): the record's fields, one call into the model layer
    (learning_model), the checks and laws on the arrays it returned."""
    t_start = time.perf_counter()
    # (1) the bag's learnable part (no ground truth past this line) and the fields read from it
    rec = TrainingRecord.of(rec)
    Ts, k, N_s = rec.Ts, rec.k, rec.N_s
    info = {"parent_bag": str(rec.path), "parent_k": k, "bag_hash": rec.content_hash()}
    ref_side, trq_model = cfg.stages
    # (2) one call into the model layer: the nominal model the metadata names, built once, and every
    # filter the laws below apply (issue 13: the laws never call back into the model layer)
    model = learning_model(rec.meta.get("robot", "single_joint"), rec.meta.get("nominal_scale", ""), Ts,
                           trq_model, ref_side)
    nom, n = model.nominal, model.n
    if trq_model == "normopt":                   # NormOpt's lifted G: the nominal loop with the real controller
        key = tuple(float(np.asarray(getattr(nom, f))[0]) for f in ("N", "Jm", "Jl", "kj", "dj", "dm", "dl"))
        g = closed_loop_impulse(key, cfg.gains, Ts, N_s)
    # (3) the checks and the laws, on plain data
    check_learning_data(rec, cfg, model.torque_limit)
    ls = dict(rec.meta.get("learner_state") or {})
    y = learning_signal(rec, cfg)
    if cfg.learning_signal == "smoother":
        check_angle(f"{rec.path}: smoothed load angle", y, rec.desired, Ts, DataLimits())
    e = rec.desired - y                                        # e_k = q_ld - q_l (RefILC(L))
    e_rms = float(np.sqrt(np.mean(e ** 2)))
    best = ls.get("best_e_rms")
    if best is not None and math.isfinite(cfg.reject_growth_factor) and e_rms > cfg.reject_growth_factor * best:
        raise UpdateRejected(f"learning error RMS {e_rms:.3e} rad grew more than {cfg.reject_growth_factor}x "
                             f"over the best iteration ({best:.3e} rad); update rejected")
    rho = rec.plan - rec.desired
    tau = rec.plan_effort
    info.update({"trainer": cfg.to_dict(), "setting": cfg.setting, "e_rms": e_rms, "e_max": float(np.max(np.abs(e)))})

    # model-following error of the torque stage (8.16): e_p = P_u_hat mu - q
    e_p = None
    if trq_model in ("Plu", "Pmu"):
        mu = _stream(rec, ifc.COMMAND, "effort") - tau          # mu = tau_ln + tau_fb (u minus the learned part)
        q_meas = y if trq_model == "Plu" else _stream(rec, ifc.JOINT_STATES, "position") * nom.N
        e_p = np.column_stack([simulate_zoh(*model.P_u_zoh[i], mu[:, i], q_meas[0, i]) - q_meas[:, i]
                               for i in range(n)])
        info["e_p_max"] = float(np.max(np.abs(e_p)))
        info["E_p"] = ep_norm(e_p, cfg.ch8_norm)

    # stage gains
    law = cfg.gain_law
    if law == "auto":
        law = "ch9_eq912" if (ref_side and trq_model in ("Plu", "Pmu")) else "fixed"
    if law in ("ch8_example", "ch9_eq912") and e_p is None:
        raise ValueError(f"the {law} gain law needs a torque stage")
    if law == "ch8_example":
        g_u, g_r = ch8_gains(info["E_p"], ls.get("E_p1"))
    elif law == "ch9_eq912":
        ep2, e_inf = float(np.linalg.norm(e_p)), float(np.max(np.abs(e)))
        settled = cfg.ep_settled_latch and torque_stage_settled(ep2, ls.get("ep2_best"), bool(ls.get("ep_settled")))
        g_u, g_r = ch9_gains(ep2, ls.get("ep2_prev"), ls.get("gamma_u_prev"), e_inf, ls.get("e0_inf"), settled=settled)
        info.update(ep2=ep2, e_inf=e_inf, ep_settled=settled,
                    ep2_best=min(ep2, ls["ep2_best"]) if ls.get("ep2_best") is not None else ep2)
    else:
        g_r = cfg.gamma_r if ref_side else 0.0
        g_u = cfg.gamma_u if trq_model else 0.0
    info.update(gamma_r=g_r, gamma_u=g_u)

    # stage 1: reference update (8.27) in plan coordinates
    if ref_side == "L":
        rho_next = q_filter(rho + g_r * e, cfg.q, Ts)
    elif ref_side == "M":
        q_md = filter_columns(model.F1, rec.desired, Ts)        # q_md = F1 q_ld (8.3a)
        e_m = q_md - _stream(rec, ifc.JOINT_STATES, "position") * nom.N
        corr = np.column_stack([apply_QL(*model.F1_inv[i], e_m[:, i], cfg.q, Ts) for i in range(n)])
        rho_next = q_filter(rho, cfg.q, Ts) + g_r * corr
    else:
        rho_next = q_filter(rho, cfg.q, Ts)      # literal (9.11) with gamma_r = 0: Q applied to the held offset

    # stage 2: torque update (8.26)
    if trq_model in ("Plu", "Pmu"):
        corr = np.column_stack([apply_QL(*model.L_u[i], e_p[:, i], cfg.q, Ts) for i in range(n)])
        tau_next = q_filter(tau, cfg.q, Ts) + g_u * corr
    elif trq_model == "normopt":
        d = np.column_stack([_normopt_step(e[:, i], g, cfg.normopt_weight) for i in range(n)])
        tau_next = q_filter(tau + g_u * d, cfg.q, Ts)
    else:
        tau_next = q_filter(tau, cfg.q, Ts)
    clipped = {"rho": int(np.sum(np.abs(rho_next) > cfg.rho_limit)),
               "tau_nl": int(np.sum(np.abs(tau_next) > cfg.tau_nl_limit))}
    rho_next = np.clip(rho_next, -cfg.rho_limit, cfg.rho_limit)
    tau_next = np.clip(tau_next, -cfg.tau_nl_limit, cfg.tau_nl_limit)
    info["clipped_samples"] = clipped
    info["learner_state"] = {"E_p1": ls.get("E_p1", info.get("E_p")), "best_e_rms": min(e_rms, best) if best else e_rms,
                             "gamma_u_prev": g_u, "ep2_prev": info.get("ep2"), "ep2_best": info.get("ep2_best"),
                             "ep_settled": info.get("ep_settled", False),
                             "e0_inf": ls.get("e0_inf", float(np.max(np.abs(e)))), "k": k + 1}
    info["train_time_s"] = time.perf_counter() - t_start
    return Plan(rec.desired + rho_next, tau_next, list(rec.meta["joint_names"]), Ts, info)


def train_from_bag(path, cfg: TrainerConfig | None = None, namespace: str | None = None,
                   iteration: int | None = None) -> Plan:
    cfg = cfg or TrainerConfig()
    return train(read_iteration(path, streams=trainer_streams(cfg), namespace=namespace, iteration=iteration), cfg)


def main(argv=None) -> int:
    ap = trainer_parser()
    a = ap.parse_args(argv)
    try:
        cfg = TrainerConfig(setting=a.setting, learning_signal=a.signal, q=QFilterConfig(a.q_cutoff_hz, a.q_order),
                            gain_law=a.gain_law)
    except ValueError as e:
        print(f"trainer: bad configuration: {e}", file=sys.stderr)
        return 1
    try:
        plan = train_from_bag(a.bag, cfg, namespace=a.namespace, iteration=a.iteration)
    except (BagError, UpdateRejected) as e:
        print(f"trainer: refused: {e}", file=sys.stderr)
        return 2
    try:
        plan.save(a.out)
        if a.bag_out:
            plan.save_bag(a.bag_out)
    except (OSError, RuntimeError) as e:
        print(f"trainer: cannot write the plan: {e}", file=sys.stderr)
        return 1
    print(f"trainer: {cfg.setting} plan {plan.digest()} from {a.bag} (e_rms {plan.info['e_rms']:.3e} rad, "
          f"gamma_r {plan.info['gamma_r']:.2f}, gamma_u {plan.info['gamma_u']:.2f}) -> {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
