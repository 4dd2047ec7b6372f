"""arm_trajectory: plan one of the seed's TCP paths for the 6-DOF arm and run it on the graph.

    ros2 run flexjoint_sim arm_trajectory --ros-args -p path:=ch5_square -p feedforward:=gravity

Sequence (a thin ROS shell over flexjoint_sim.cartesian): IK plan of `path` -> set the plant's
`initial_positions` (the path's first posture) and `run_steps` (the plan length) -> plant/reset ->
publish ilc/desired and the plan (latched JointTrajectory, stamp = reset time, effort = motor-side
feedforward) and, with `bag_path`, an ilc/iteration_meta that makes a running recorder write the
run's bag -> wait for the controller to arm the plan -> plant/run -> wait for the run to finish ->
print the summary and exit (0 on success, 1 on a timeout or a refused step).
"""
from __future__ import annotations

import json
import sys
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from . import cartesian
from . import interfaces as ifc
from .rosutil import advertise, declare, qos_latched, qos_sensor, subscribe


class ArmTrajectory(Node):
    def __init__(self, **node_kw):
        super().__init__("arm_trajectory", **node_kw)
        self.path_name = declare(self, "path", "ch5_square", f"TCP path: {' | '.join(cartesian.PATHS)}")
        self.ff = declare(self, "feedforward", "gravity", "none | gravity | rnea (rigid-body remainder)")
        self.friction = bool(declare(self, "friction", False, "add Coulomb/Stribeck friction feedforward"))
        self.defl = bool(declare(self, "deflection_compensation", True,
                                 "plan positions += K^-1 tau (static joint deflection)"))
        self.names = list(declare(self, "joint_names", [f"joint{i + 1}" for i in range(6)], "controller joint names"))
        self.plant = declare(self, "plant", "plant", "plant node name (its set_parameters service)")
        self.run_it = bool(declare(self, "run", True, "start the plant once the controller armed the plan"))
        self.bag_path = declare(self, "bag_path", "",
                                "non-empty: publish ilc/iteration_meta so a recorder writes this bag")
        self.timeout = float(declare(self, "timeout_s", 60.0, "wall time per waiting step"))
        if self.path_name not in cartesian.PATHS:
            raise ValueError(f"path must be one of {list(cartesian.PATHS)}, got {self.path_name!r}")
        self.cli_par = self.create_client(SetParameters, f"{self.plant}/set_parameters")
        self.cli_reset = self.create_client(Trigger, ifc.PLANT_RESET)
        self.cli_run = self.create_client(SetBool, ifc.PLANT_RUN)
        self.pub_plan = advertise(self, JointTrajectory, ifc.PLAN, qos_latched())
        self.pub_desired = advertise(self, JointTrajectory, ifc.DESIRED, qos_latched())
        self.pub_meta = advertise(self, String, ifc.ITERATION_META, qos_latched())
        self.status: dict[str, dict] = {}
        # status is re-sent every second, so a best-effort driver's diagnostics are good enough
        subscribe(self, DiagnosticArray, ifc.DIAGNOSTICS, self._on_diag, qos_sensor(500))

    def _on_diag(self, msg):
        for st in msg.status:
            self.status[st.name] = {kv.key: kv.value for kv in st.values}

    def spin_until(self, pred, what):
        end = time.monotonic() + self.timeout
        while not pred():
            if time.monotonic() > end:
                raise TimeoutError(f"timed out after {self.timeout:.0f} s waiting for {what}")
            rclpy.spin_once(self, timeout_sec=0.05)

    def _spin_for(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            rclpy.spin_once(self, timeout_sec=0.05)

    def call(self, client, req, what):
        self.spin_until(client.service_is_ready, f"service {what}")
        fut = client.call_async(req)
        self.spin_until(fut.done, f"{what} response")
        return fut.result()

    def execute(self) -> dict:
        log = self.get_logger()
        t = time.monotonic()
        path = cartesian.PATHS[self.path_name]()
        pl = cartesian.arm_plan(path, feedforward=self.ff, friction=self.friction,
                                deflection_compensation=self.defl, joint_names=self.names)
        N_s = pl.n_samples
        # every endpoint of the loop matched before anything is sent (volatile samples are not resent)
        self.spin_until(lambda: self.count_subscribers(ifc.COMMAND) >= 1 and self.count_publishers(ifc.COMMAND) >= 1
                        and self.count_subscribers(ifc.JOINT_STATES) >= 1, "plant and controller")
        log.info(f"planned {self.path_name}: {N_s} samples ({N_s * pl.Ts:.3f} s), IK residual "
                 f"{pl.info['ik_residual_max']:.1e}, in {time.monotonic() - t:.2f} s")
        req = SetParameters.Request(parameters=[
            Parameter("initial_positions", Parameter.Type.DOUBLE_ARRAY, [float(v) for v in pl.q[0]]).to_parameter_msg(),
            Parameter("run_steps", Parameter.Type.INTEGER, int(N_s)).to_parameter_msg()])
        res = self.call(self.cli_par, req, f"{self.plant}/set_parameters")
        bad = [r.reason for r in res.results if not r.successful]
        if bad:
            raise RuntimeError(f"plant refused the parameters: {bad}")
        resp = self.call(self.cli_reset, Trigger.Request(), "plant/reset")
        if not resp.success:
            raise RuntimeError(f"plant/reset failed: {resp.message}")
        t0 = json.loads(resp.message)["t_ns"]
        self.pub_desired.publish(cartesian.joint_trajectory_msg(pl.q, self.names, pl.Ts, t0))
        self.pub_plan.publish(cartesian.joint_trajectory_msg(pl.positions, self.names, pl.Ts, t0, pl.dq, pl.ddq,
                                                             pl.effort))
        if self.bag_path:
            meta = {"schema_version": 1, "iteration_k": 0, "t0_ns": t0, "Ts": pl.Ts, "N_s": N_s,
                    "joint_names": self.names, "bag_path": self.bag_path, "trajectory_id": self.path_name,
                    "feedforward": self.ff, "sample_topics": list(ifc.ARM_SAMPLE_TOPICS),
                    "extra_topics": dict(ifc.ARM_EXTRA_TOPICS)}
            self.pub_meta.publish(String(data=json.dumps(meta)))
        self.spin_until(lambda: self.status.get("/controller", {}).get("plan_t0_ns") == str(t0),
                        "the controller to arm the plan")
        if self.bag_path:
            self.spin_until(lambda: self.status.get("/recorder", {}).get("state") == "recording",
                            "the recorder to open the bag")
            # the recorder subscribes to the arm's extra topics only now: let discovery match them
            self.spin_until(lambda: all(self.count_subscribers(t) >= 1 for t in ifc.ARM_EXTRA_TOPICS),
                            "the recorder's subscriptions")
            self._spin_for(0.5)
        out = {"path": self.path_name, "t0_ns": t0, "N_s": N_s}
        if not self.run_it:
            return out
        t = time.monotonic()
        self.call(self.cli_run, SetBool.Request(data=True), "plant/run")
        plant = f"/{self.plant}"
        self.spin_until(lambda: self.status.get(plant, {}).get("state") == "paused"
                        and self.status[plant].get("steps_in_run") == str(N_s), "the run to finish")
        out["wall_s"] = time.monotonic() - t
        out["x_realtime"] = N_s * pl.Ts / out["wall_s"]
        log.info(f"{self.path_name} done: {N_s} samples in {out['wall_s']:.2f} s wall "
                 f"({out['x_realtime']:.2f}x real time)")
        return out


def main(args=None):
    from .rosutil import help_requested, init
    if help_requested(__doc__, args):
        return
    stop = init(args, interrupt=True)   # SIGINT / SIGTERM: KeyboardInterrupt out of the waiting loops
    node = None
    code = 0
    try:
        try:
            node = ArmTrajectory()
        except ValueError as e:
            print(f"[arm_trajectory] configuration error: {e}", file=sys.stderr, flush=True)
            raise SystemExit(2)
        print(json.dumps(node.execute()), flush=True)
    except (TimeoutError, RuntimeError, cartesian.IKError) as e:
        if stop is not None and stop.is_set():
            # the interrupt raised inside an rclpy (pybind11) call comes out as its cast error
            print("[arm_trajectory] interrupted (SIGINT/SIGTERM) before the trajectory finished", file=sys.stderr,
                  flush=True)
            code = 130
        else:
            print(f"[arm_trajectory] failed: {e}", file=sys.stderr, flush=True)
            code = 1
    except KeyboardInterrupt:
        # stopped before the trajectory finished: not a success for a script that waits on us
        print("[arm_trajectory] interrupted (SIGINT/SIGTERM) before the trajectory finished", file=sys.stderr,
              flush=True)
        code = 130
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    raise SystemExit(code)


if __name__ == "__main__":
    main()
