"""Controller node: the seed's F1/F2 + motor-side P-PI tracking controller with optional adaptive
friction compensation (spec 05 Part A, seed ch. 6).

Thin ROS shell around flexjoint_control.baseline (+ friction). Input: joint_states from any driver
(the joints of `joint_names` picked by name: a subset, any order, extra joints; load-side scale),
a load-side plan (trajectory_msgs/JointTrajectory, one point per control period, optional
per-point effort = torque feedforward). Output: effort_command (only the commanded joints'
names) answering each fresh state sample once, with the same stamp. Only fresh states are
answered (input depth 1; repeated or older stamps dropped, StateGate). Bad, missing or stale input
-> safe torque and a diagnostic (stale: within state_timeout_s, stamped fresh); a bad plan is
rejected and the previous one kept; states at another rate than the controller's own period ->
the plan is refused and safe torque commanded. After a plan's last point the final point is held
at standstill (baseline.PlanTables.hold_*); a plan that does not end at rest is ramped to rest or
refused (plan_end). Every parameter is declared with its range; run-time changes are applied at
the next sample (gains, limits, timeouts) or the next plan, or refused with a reason.

friction_compensation (none | ff_coulomb | fb_adaptive | ff_adaptive | hybrid) selects the
compensator; its estimates go out on controller/friction_estimate. The hybrid's load-angle
estimate comes, by default, from a KKF-AG run inside this node on the load IMU topics (after the
command of the sample is sent, off the plant <-> controller path; see docs/friction.md).

disturbance_rejection (none | dob | arc) adds seed ch. 7's motor-side inner loop (spec 05 B.6,
B.7, B.12.3-B.12.5; flexjoint_control.disturbance): its gate, torque and estimate go out on
controller/disturbance_estimate. Samples answered with safe torque are samples the loop did not
see: its estimate is kept and its one-sample relations restart at the next valid state (resync).
"""
from __future__ import annotations

import hashlib
import math
import time

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState
from trajectory_msgs.msg import JointTrajectory

from flexjoint_sim import interfaces as ifc
from flexjoint_sim.jointmap import JointMapCache
from flexjoint_sim.model.nominal import parse_scale
from flexjoint_sim.paramspec import ConfigError
from flexjoint_sim.rosutil import (Diagnostics, Parameters, advertise, ns_from_stamp, qos_latched, qos_recorded,
                                   qos_sensor, run_node, set_realtime_priority, stamp_from_ns, subscribe,
                                   wall_timer)

from .baseline import BaselineController, PIDGains, PlanError
from .controller_params import FRICTION_PARAMS, GAIN_KEYS, REJECTION_FIELDS, SPECS, gain_spec, plan_arrays
from .disturbance import RejectionConfig
from .friction import SNAPSHOT_FIELDS, FrictionConfig
from .nominal import nominal_for_robot
from .stategate import DUPLICATE, RESTART, STALE, StateGate


class ControllerNode(Node):
    def __init__(self, **node_kw):
        # scipy.signal (lazy in the model modules, for --help) is needed by the first plan's
        # feedforward filters: import it at start, not inside the first iteration
        import scipy.signal  # noqa: F401
        super().__init__("controller", **node_kw)
        P = self.params = Parameters(self)
        robot = P.declare(SPECS["robot"])
        config_file = P.declare(SPECS["config_file"])
        scale_text = P.declare(SPECS["nominal_scale"])
        ff = P.declare(SPECS["feedforward"])
        comp = P.declare(SPECS["friction_compensation"])
        rn = nominal_for_robot(robot, config_file or None, parse_scale(scale_text))
        nom = rn.nominal
        self.joint_names = P.declare(SPECS["joint_names"], default=list(rn.joint_names))
        if nom.n != len(self.joint_names):
            raise ConfigError(f"joint_names: {len(self.joint_names)} names for a {nom.n}-joint model")
        self.jidx = {jn: i for i, jn in enumerate(self.joint_names)}
        self.Ts = rn.Ts
        self.Ts_ns = int(round(self.Ts * 1e9))
        self.N = nom.N
        self.model_limit = np.asarray(rn.torque_limit, float)
        # gains: gains.<joint>.<k> (default: -p <k>:=... for all joints, else the robot's rule)
        self.gain = {}
        for k in GAIN_KEYS:
            every = P.declare(SPECS[k], uninitialised=True)
            robot_default = np.broadcast_to(np.asarray(getattr(rn.gains, k), float), (nom.n,))
            self.gain[k] = np.array([P.declare(gain_spec(jn, k),
                                               default=float(robot_default[i] if every is None else every))
                                     for i, jn in enumerate(self.joint_names)])
            P.expand[k] = lambda v, k=k: {f"gains.{jn}.{k}": float(v) for jn in self.joint_names}
        self.integrator_limit = P.declare(SPECS["integrator_limit"])
        self.torque_limit_param = P.declare(SPECS["torque_limit"])
        self.safe_value = P.declare(SPECS["safe_torque"])
        limit = self._torque_limit(self.torque_limit_param)
        self._check_safe(self.safe_value, limit)
        self.state_timeout = P.declare(SPECS["state_timeout_s"])
        self.gate = StateGate(self.Ts_ns, P.declare(SPECS["rate_tolerance"]))
        plan_end = P.declare(SPECS["plan_end"])
        rest_v = P.declare(SPECS["plan_rest_velocity"])
        ramp_s = P.declare(SPECS["plan_ramp_s"])
        fcfg = self._friction_config(comp, float(nom.N[0])) if comp != "none" else None
        self.rejection = P.declare(SPECS["disturbance_rejection"])
        unused = sorted(k for k in getattr(self, "_parameter_overrides", {}) if k.startswith("rejection"))
        if self.rejection == "none" and unused:
            self.get_logger().warning(f"{unused} ignored: disturbance_rejection is none")
        rcfg = self._rejection_config(self.rejection, comp) if self.rejection != "none" else None
        try:
            self.ctrl = BaselineController(nom, self._pid_gains(self.gain, self.integrator_limit), self.Ts, limit,
                                           ff, fcfg, plan_end, rest_v, ramp_s, rcfg)
        except ValueError as e:                       # the cores' own checks (e.g. K_s T / J_n < 1)
            raise ConfigError(f"disturbance_rejection {self.rejection}: {e}") from None
        self.comp = comp
        self.hybrid = comp == "hybrid"
        self.jmap = JointMapCache(self.joint_names)
        self.plan_t0_ns: int | None = None
        self.plan_id = ""
        self.plan_started = False
        self.last_state_wall = None
        self.last_stamp_ns = 0
        self.last_j = -1
        self.stale = False
        self.rate_refused = False
        self._shown_period = None

        self.pub_cmd = advertise(self, JointState, ifc.COMMAND, qos_recorded())
        self.pub_ref = advertise(self, JointState, ifc.CONTROLLER_REFERENCE, qos_recorded())
        # built once and refilled per sample (publish serialises at once): a JointState built per
        # message cost more than the control law (bench_speed: message_reuse)
        self.m_cmd = JointState(name=self.joint_names)
        self.m_ref = JointState(name=self.joint_names)
        # depth 1: only the newest state waits, never a queue of stale ones (issue 12 §4)
        subscribe(self, JointState, ifc.JOINT_STATES, self.on_state, qos_sensor(1))
        subscribe(self, JointTrajectory, ifc.PLAN, self.on_plan, qos_latched())
        self.diag = Diagnostics(self)
        self.diag.set("ok", "waiting for plan", state="hold", plan_t0_ns="", plan_points=0, plan_id="",
                      friction_compensation=comp, state_period_ms="")
        self._init_friction_io(config_file)
        self._init_rejection_io()
        self._watchdog = None
        self._set_watchdog()
        wall_timer(self, 1.0, self.diag.publish)
        prio = P.declare(SPECS["realtime_priority"])
        P.start(self._apply_params)
        why = set_realtime_priority(prio) if prio else ""
        if why:
            self.get_logger().warning(why)
        g = self.ctrl.gains
        self.get_logger().info(f"controller ready: joints={self.joint_names}, feedforward={ff}, "
                               f"kp={g.kp.tolist()} kv={g.kv.tolist()} ki={g.ki.tolist()}, "
                               f"nominal scale={scale_text or 'none'}, friction_compensation={comp}, "
                               f"state timeout {self.state_timeout * 1e3:.1f} ms, plan_end={plan_end}"
                               + (f" (load angle from {self.load_source})" if self.hybrid else "")
                               + self._rejection_text())

    # -- parameters ------------------------------------------------------------------------
    @staticmethod
    def _pid_gains(gain: dict, integrator_limit: float) -> PIDGains:
        return PIDGains(kp=gain["kp"].copy(), kv=gain["kv"].copy(), ki=gain["ki"].copy(),
                        integrator_limit=integrator_limit)

    def _torque_limit(self, value: float) -> np.ndarray:
        if value <= 0:
            return self.model_limit.copy()
        if np.any(value > self.model_limit * (1 + 1e-12)):
            raise ConfigError(f"torque_limit {value:g} N·m exceeds the model's limit {self.model_limit.tolist()} N·m")
        return np.full(len(self.joint_names), float(value))

    @staticmethod
    def _check_safe(safe: float, limit: np.ndarray) -> None:
        if np.any(abs(safe) > limit):
            raise ConfigError(f"safe_torque {safe:g} N·m exceeds the torque limit {limit.tolist()} N·m")

    def _friction_config(self, compensation: str, N: float) -> FrictionConfig:
        P = self.params
        kw = {"compensation": compensation}
        for pname, field_, _ in FRICTION_PARAMS:
            v = P.declare(SPECS[pname])
            if field_ == "k_bounds":
                v = tuple((float(v[2 * i]), float(v[2 * i + 1])) for i in range(3))
            elif isinstance(v, list):
                v = tuple(float(x) for x in v)
            kw[field_] = v
        kw["rl_init"] = P.declare(SPECS["rl_init"], default=1.0 * N)
        rb = P.declare(SPECS["rl_bounds"], default=[0.0, float(N)])
        kw["rl_bounds"] = (rb[0], rb[1])
        return FrictionConfig(**kw)

    def _per_joint(self, name: str, v) -> tuple | None:
        """An array parameter as one value per joint (1 value: every joint); None stays None."""
        if v is None:
            return None
        n = len(self.joint_names)
        if len(v) not in (1, n):
            raise ConfigError(f"{name} needs 1 or {n} values (one per joint), got {len(v)}")
        return tuple(float(x) for x in np.broadcast_to(np.asarray(v, float), (n,)))

    def _rejection_config(self, kind: str, comp: str) -> RejectionConfig:
        if comp != "none":
            raise ConfigError(f"disturbance_rejection {kind} and friction_compensation {comp} are not combined "
                              "(the inner loop would estimate the friction the compensator already cancels)")
        P = self.params
        arr = {k: self._per_joint(f"rejection.{k}", P.declare(SPECS[f"rejection.{k}"], uninitialised=True))
               for k in ("tau_s", "ks", "gamma", "d_min", "d_max")}
        if (arr["d_min"] is None) != (arr["d_max"] is None):
            raise ConfigError("rejection.d_min and rejection.d_max are given together (or neither: B.7 rule)")
        if arr["d_min"] is not None and any(lo > hi for lo, hi in zip(arr["d_min"], arr["d_max"])):
            raise ConfigError(f"rejection.d_min {list(arr['d_min'])} must be <= rejection.d_max "
                              f"{list(arr['d_max'])} per joint")
        gate = {k: self._per_joint(f"rejection.{k}", P.declare(SPECS[f"rejection.{k}"]))
                for k in ("gate_v_off", "gate_v_on")}
        for a, b in zip(gate["gate_v_off"], gate["gate_v_on"]):
            if not ((a == 0 and b == 0) or b > a):
                raise ConfigError(f"rejection.gate_v_on {list(gate['gate_v_on'])} must exceed rejection.gate_v_off "
                                  f"{list(gate['gate_v_off'])} per joint (both 0: no gate)")
        return RejectionConfig(
            kind, tau_s=arr["tau_s"], q_bandwidth_ratio=P.declare(SPECS["rejection.q_bandwidth_ratio"]),
            q_bandwidth_definition=P.declare(SPECS["rejection.q_bandwidth_definition"]),
            damping=P.declare(SPECS["rejection.damping"]), ks=arr["ks"], gamma=arr["gamma"],
            d_min=arr["d_min"], d_max=arr["d_max"], bounds_from_plan=kind == "arc" and arr["d_min"] is None,
            bound_scale=P.declare(SPECS["rejection.bound_scale"]),
            gate_v_off=tuple(np.multiply(gate["gate_v_off"], self.N)),      # load-side scale -> motor side
            gate_v_on=tuple(np.multiply(gate["gate_v_on"], self.N)),
            gate_mode=P.declare(SPECS["rejection.gate_mode"]),
            integrator_handover=P.declare(SPECS["rejection.integrator_handover"]),
            antiwindup=P.declare(SPECS["rejection.antiwindup"]))

    def _rejection_text(self) -> str:
        dr = self.ctrl.dr
        if dr is None:
            return ""
        txt = f", disturbance_rejection={dr.kind} (tau_s={np.round(dr.tau_s, 5).tolist()} s"
        if dr.kind == "arc":
            bounds = ("from each plan (B.7)" if dr.cfg.bounds_from_plan
                      else f"[{dr.d_min.tolist()}, {dr.d_max.tolist()}]")
            txt += f", K_s={np.round(dr.ks, 5).tolist()}, Gamma={np.round(dr.gamma, 5).tolist()}, bounds {bounds}"
        return txt + f", gate {dr.cfg.gate_mode})"

    def _apply_params(self, ch: dict) -> None:
        """Run-time changes (each value already passed its Spec): checked together, then applied
        from the next sample (gains, limits, timeouts, rate tolerance) or the next plan."""
        gain = {k: v.copy() for k, v in self.gain.items()}
        for name, v in ch.items():
            if name.startswith("gains."):
                _, jn, k = name.rsplit(".", 2)
                gain[k][self.jidx[jn]] = v
        ilim = ch.get("integrator_limit", self.integrator_limit)
        tl_param = ch.get("torque_limit", self.torque_limit_param)
        limit = self._torque_limit(tl_param)
        safe = ch.get("safe_torque", self.safe_value)
        self._check_safe(safe, limit)
        # commit (nothing above raised)
        self.gain, self.integrator_limit, self.torque_limit_param, self.safe_value = gain, ilim, tl_param, safe
        self.ctrl.gains = self._pid_gains(gain, ilim)
        self.ctrl.torque_limit = limit
        if "state_timeout_s" in ch:
            self.state_timeout = ch["state_timeout_s"]
            self._set_watchdog()
        if "rate_tolerance" in ch:
            self.gate.tolerance = ch["rate_tolerance"]
        for name, attr in (("plan_end", "plan_end"), ("plan_rest_velocity", "plan_rest_velocity"),
                           ("plan_ramp_s", "plan_ramp_s")):
            if name in ch:
                setattr(self.ctrl, attr, ch[name])      # used by the next plan

    def _set_watchdog(self):
        """A wall timer four times finer than the state timeout: safe torque at most
        1.25 state_timeout_s after the last valid state (plus scheduling)."""
        if self._watchdog is not None:
            self.destroy_timer(self._watchdog)
        self._watchdog = wall_timer(self, self.state_timeout / 4.0, self.on_watchdog)

    # -- friction compensation I/O ---------------------------------------------------------
    def _init_friction_io(self, config_file: str):
        self.pub_fric = None
        self.load_source = ""
        if self.comp == "none":
            return
        P = self.params
        self.fric_every = P.declare(SPECS["friction_publish_every"])
        self.pub_fric = advertise(self, JointState, ifc.FRICTION_ESTIMATE, qos_recorded())
        self.m_fric = JointState(name=[f"{jn}/{f}" for jn in self.joint_names for f in SNAPSHOT_FIELDS])
        if not self.hybrid:
            return
        self.load_source = P.declare(SPECS["load_angle_source"])
        if len(self.joint_names) != 1:
            raise ConfigError("the hybrid compensator's load-angle input is single-joint (seed ch. 6)")
        self.pending: dict[int, dict] = {}
        self.last_load_ns = -1
        q = qos_sensor()
        if self.load_source == "kkf":
            from flexjoint_sim.params import load_single_joint_config

            from .load_observer import LoadAngleObserver
            cfg = load_single_joint_config(config_file or None)
            self.N_enc = cfg.plant.N        # the estimator node's conversion (plant gear ratio)
            self.obs = LoadAngleObserver(cfg.plant.N, cfg.sensors.R_a, cfg.Ts, P.declare(SPECS["kkf_beta"]))
            subscribe(self, Imu, ifc.LOAD_IMU_1, lambda m: self.on_load_part(
                "imu1", ns_from_stamp(m.header.stamp),
                (float(m.angular_velocity.z), float(m.linear_acceleration.x))), q)
            subscribe(self, Imu, ifc.LOAD_IMU_2, lambda m: self.on_load_part(
                "imu2", ns_from_stamp(m.header.stamp), float(m.linear_acceleration.x)), q)
        else:
            topic = ifc.LOAD_ESTIMATE if self.load_source == "load_estimate" else ifc.GROUND_TRUTH
            subscribe(self, JointState, topic, self.on_load_angle, q)
        self.load_updates = 0

    # -- disturbance rejection I/O (seed ch. 7) ----------------------------------------------
    def _init_rejection_io(self):
        self.pub_dr = None
        self.dr_resync = False          # a safe torque went out: the inner loop missed samples
        self.dr_resyncs = 0
        if self.ctrl.dr is None:
            return
        self.dr_every = self.params.declare(SPECS["rejection_publish_every"])
        self.pub_dr = advertise(self, JointState, ifc.DISTURBANCE_ESTIMATE, qos_recorded())
        self.m_dr = JointState(name=[f"{jn}/{f}" for jn in self.joint_names for f in REJECTION_FIELDS])
        self.diag.set(self.diag.level, None, disturbance_rejection=self.rejection, rejection_resyncs=0)

    def _publish_rejection(self, stamp, j: int):
        if j % self.dr_every:
            return
        dr = self.ctrl.dr
        m = self.m_dr
        m.header.stamp = stamp
        m.position = np.column_stack([dr.g, dr.tau_int, dr.d_hat, dr.p]).ravel().tolist()
        self.pub_dr.publish(m)

    def _j_of(self, t_ns: int) -> int | None:
        if self.plan_t0_ns is None or t_ns < self.plan_t0_ns or not self.plan_started:
            return None
        return int(round((t_ns - self.plan_t0_ns) / self.Ts_ns))

    def _apply_load(self, t_ns: int, theta_l_hat: float):
        j = self._j_of(t_ns)
        if j is None:
            return
        if self.load_source == "kkf" and j < self.last_j:
            self.diag.problem("load_update_late", f"load sample {j} processed after state sample {self.last_j}")
        if self.ctrl.load_update(j, theta_l_hat):
            self.load_updates += 1

    def on_load_angle(self, msg: JointState):
        """load_estimate / ground_truth: applied to its own sample whenever it arrives."""
        m = self.jmap.get(msg.name)
        try:
            th = m.take(msg.position)
        except ValueError as e:
            self.diag.problem("bad_load_angle", f"{self.load_source} sample unusable ({e}): ignored")
            return
        if not math.isfinite(th[0]):
            self.diag.problem("bad_load_angle", f"{self.load_source} sample with a non-finite position: ignored")
            return
        self._apply_load(ns_from_stamp(msg.header.stamp), float(th[0]))

    def on_load_part(self, kind: str, t: int, vals):
        """Pair joint_states / imu_1 / imu_2 by stamp, then one KKF-AG step and the r_l law."""
        if t <= self.last_load_ns:
            if t < self.last_load_ns - 500_000_000:        # restart: the plant went back in time
                self.obs.reset()
                self.pending.clear()
                self.last_load_ns = -1
            else:
                return
        p = self.pending.setdefault(t, {})
        p[kind] = vals
        if len(p) == 3:
            del self.pending[t]
            self._kkf_sample(t, p)
        if len(self.pending) > 200:                        # a stream stopped: drop the oldest
            old = min(self.pending)
            del self.pending[old]
            self.diag.problem("load_sample_incomplete", f"load sample at {old * 1e-9:.3f} s incomplete: skipped")

    def _kkf_sample(self, t: int, p: dict):
        for old in [s for s in self.pending if s < t]:      # older incomplete samples can no longer be used
            del self.pending[old]
            self.diag.problem("load_sample_incomplete", f"load sample at {old * 1e-9:.3f} s incomplete: skipped")
        self.last_load_ns = t
        if self.plan_started and self.plan_t0_ns is not None and t < self.plan_t0_ns:
            return                                          # belongs to before the current plan
        gyro, a1 = p["imu1"]
        try:
            th_l = self.obs.sample(p["js"] * self.N_enc, a1, p["imu2"], gyro)
        except ValueError as e:
            self.diag.problem("bad_load_sample", f"load IMU sample at {t * 1e-9:.3f} s rejected: {e}")
            return
        self._apply_load(t, th_l)

    def _publish_friction(self, stamp, j: int):
        if self.pub_fric is None or (j % self.fric_every):
            return
        m = self.m_fric
        m.header.stamp = stamp
        m.position = [float(d[f]) for d in self.ctrl.friction_snapshot() for f in SNAPSHOT_FIELDS]
        self.pub_fric.publish(m)

    # -- plan / state ----------------------------------------------------------------------
    def on_plan(self, msg: JointTrajectory):
        try:
            pos, eff = plan_arrays(msg, self.joint_names, self.Ts)
            tables = self.ctrl.load_plan(pos, eff)
        except PlanError as e:
            self.diag.problem("bad_plan", f"rejected plan: {e}; keeping the previous plan", level="error")
            return
        self.plan_t0_ns = ns_from_stamp(msg.header.stamp)
        self.plan_started = False
        self.plan_id = hashlib.sha1(pos.tobytes() + (eff.tobytes() if eff is not None else b"")).hexdigest()[:12]
        ramp = f", ramped to rest over {tables.ramp_samples} more samples" if tables.ramp_samples else ""
        self.diag.set("ok", f"plan {self.plan_id} loaded: {len(pos)} points from "
                            f"t={self.plan_t0_ns * 1e-9:.3f} s{ramp}",
                      plan_t0_ns=self.plan_t0_ns, plan_points=len(pos), plan_ramp_points=tables.ramp_samples,
                      plan_id=self.plan_id, state="armed")
        self.diag.publish()
        self.get_logger().info(f"plan {self.plan_id}: {len(pos)} points, start t={self.plan_t0_ns * 1e-9:.3f} s{ramp}")
        if tables.ramp_samples:
            self.diag.problem("plan_ramped", f"plan {self.plan_id} does not end at rest: ramped to rest "
                                             f"over {tables.ramp_samples * self.Ts:.3f} s")

    def _publish_cmd(self, stamp, u):
        cmd = self.m_cmd
        cmd.effort = np.asarray(u, dtype=float).tolist()
        cmd.header.stamp = stamp
        self.pub_cmd.publish(cmd)

    def _safe(self, stamp):
        self._publish_cmd(stamp, np.full(len(self.joint_names), self.safe_value))
        self.dr_resync = self.ctrl.dr is not None

    def on_state(self, msg: JointState):
        m = self.jmap.get(msg.name)
        bad = None
        if not m.ok:
            bad = ("missing_joint" if m.missing else "bad_state_names", f"joint_states unusable: {m.problem()}")
        else:
            try:
                pos = m.take(msg.position)
                vel = m.take(msg.velocity)
            except ValueError as e:
                bad = ("bad_state_length", f"joint_states with {len(msg.position)} positions / {len(msg.velocity)} "
                                           f"velocities for {len(msg.name)} names ({e})")
            else:
                th, dth = pos * self.N, vel * self.N          # load-side scale -> motor side
                if not (np.all(np.isfinite(th)) and np.all(np.isfinite(dth))):
                    bad = ("bad_state_nonfinite", "joint_states with non-finite values")
        if bad is not None:
            self.diag.problem(bad[0], f"{bad[1]}: commanding safe torque", level="error")
            self._safe(msg.header.stamp)
            return
        t_ns = ns_from_stamp(msg.header.stamp)
        verdict = self.gate.admit(t_ns)
        if verdict == DUPLICATE:           # answered already: a second answer would step the PI twice
            self.diag.problem("duplicate_state", f"state stamped {t_ns} ns again: answered once, repeat dropped")
            return
        if verdict == STALE:
            self.diag.problem("stale_state", f"state stamped {t_ns} ns is older than the newest "
                                             f"({self.gate.last_ns} ns): dropped")
            return
        if verdict == RESTART:
            self.diag.problem("time_backwards", f"state stamps went back to {t_ns * 1e-9:.3f} s: source restarted")
        self.last_state_wall = time.monotonic()
        self.last_stamp_ns = t_ns
        if self.stale:
            self.stale = False
            self.diag.set("ok", "state input back")
        if not self._rate_ok(msg.header.stamp):
            return
        j = None
        if self.plan_t0_ns is not None and t_ns >= self.plan_t0_ns:
            j = int(round((t_ns - self.plan_t0_ns) / self.Ts_ns))
            if not self.plan_started:
                if j != 0:
                    self.diag.problem("plan_started_late", f"plan started at sample {j}, not 0")
                self.ctrl.reset()
                if self.hybrid and self.load_source == "kkf":
                    self.obs.reset()                        # the KKF restarts at sample 0, as in process
                    self.last_load_ns = -1
                self.plan_started = True
                self.diag.set("ok", f"tracking plan {self.plan_id}", state="tracking")
        if self.dr_resync:                            # after safe torque: no relation across the gap
            self.ctrl.dr.resync()
            self.dr_resyncs += 1
            self.diag.set(self.diag.level, None, rejection_resyncs=self.dr_resyncs)
        self.dr_resync = False
        out = self.ctrl.step(j, th, dth)
        self._publish_cmd(msg.header.stamp, out.u)
        ref = self.m_ref
        ref.position, ref.velocity = (out.q_md / self.N).tolist(), (out.dq_md / self.N).tolist()
        ref.effort = np.asarray(out.tau_ln, dtype=float).tolist()
        ref.header.stamp = msg.header.stamp
        self.pub_ref.publish(ref)
        if np.any(out.saturated):
            self.diag.problem("saturated", f"torque saturated at t={t_ns * 1e-9:.3f} s")
        if self.pub_dr is not None and j is not None:
            self._publish_rejection(msg.header.stamp, j)
        if self.pub_fric is not None:
            if j is not None:
                self.last_j = j
                self._publish_friction(msg.header.stamp, j)
            if self.hybrid:
                if self.load_source == "kkf":       # after the command: off the real-time path
                    self.on_load_part("js", t_ns, float(pos[0]))
                self._supervisor_diag()

    def _rate_ok(self, stamp) -> bool:
        """States at another rate than the controller's period: no plan runs, safe torque."""
        p = self.gate.period_ns
        if p != self._shown_period:
            self._shown_period = p
            self.diag.set(self.diag.level, None, state_period_ms="" if p is None else round(p * 1e-6, 3))
        ok = self.gate.rate_ok()
        if ok is not False:
            if self.rate_refused:
                self.rate_refused = False
                self.diag.set("ok", f"state period {p * 1e-6:.3f} ms matches Ts again: holding", state="hold")
            return True
        dropped = ""
        if not self.rate_refused:
            self.rate_refused = True
            if self.plan_t0_ns is not None:
                dropped = f"; plan {self.plan_id} refused"
            self.plan_t0_ns, self.plan_started = None, False
            self.diag.set("error", None, state="refused", plan_t0_ns="", plan_points=0)
        self.diag.problem("rate_mismatch", f"joint_states come every {p * 1e-6:.3f} ms (shortest recent interval), "
                          f"the controller runs at Ts = {self.Ts * 1e3:.3f} ms{dropped}: commanding safe torque",
                          level="error")
        self._safe(stamp)
        return False

    def _supervisor_diag(self):
        c = self.ctrl.fr[0]
        h = c.sup.history
        if h and len(h) != getattr(self, "_n_hist", 0):
            self._n_hist = len(h)
            r = h[-1]
            norm = f"{r.norm:.5g}" if r.norm is not None else "n/a"
            self.get_logger().info(f"execution {r.index} in q{r.state}: ||Theta_m||_2 = {norm} rad; {r.decision}; "
                                   f"next q{c.state}, r_l/N = {c.load.r / self.N[0]:.4f}")
            self.diag.set(self.diag.level, None, supervisor_state=f"q{c.state}", executions=len(h),
                          last_motor_norm=norm, r_l=f"{c.load.r:.5g}", load_updates=self.load_updates)
            self.diag.publish()

    def state_age_s(self) -> float | None:
        """Time since the last valid state: sim time while /clock drives this node (a lockstep
        plant that waits is not a lost input), else wall time."""
        if self.last_state_wall is None:
            return None
        clk = self.get_clock()
        if getattr(clk, "ros_time_is_active", False):
            return (clk.now().nanoseconds - self.last_stamp_ns) * 1e-9
        return time.monotonic() - self.last_state_wall

    def on_watchdog(self):
        if self.stale:
            return
        age = self.state_age_s()
        if age is None or age <= self.state_timeout:
            return
        self.stale = True
        self.diag.problem("state_stale", f"no valid joint_states for {age * 1e3:.1f} ms (timeout "
                                         f"{self.state_timeout * 1e3:.1f} ms): commanding safe torque "
                                         f"{self.safe_value}", level="error")
        # its own stamp, newer than every answered state (a driver that drops repeated stamps takes
        # it) and, in sim time, never equal to a sample a lockstep plant still waits for
        now = self.get_clock().now().nanoseconds
        self._safe(stamp_from_ns(max(now, self.last_stamp_ns + 1)))


def main(args=None):
    run_node(ControllerNode, "controller", args)


if __name__ == "__main__":
    main()
