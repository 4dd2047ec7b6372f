"""One lockstep run of the six-joint arm on the ROS graph: plant (robot:=fanuc_m16ib, lockstep),
controller (robot:=fanuc_m16ib and the given parameters) and recorder as processes, one planned path
(flexjoint_sim.cartesian.ArmPlan), one bag; and its in-process twin (the same plant and controller
cores in one loop, in the node's order and unit conversions). Used by the arm's graph tests and the
seed ch. 7 bench (graph against twin, and the speed: simulated time / wall time).

The graph's own waits are liveness bounds (a hang is still caught), never speed bounds.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

from flexjoint_sim import cartesian
from flexjoint_sim import interfaces as ifc

from .bagio import TYPESTORE
from .campaign import Orchestrator
from .launch import Graph, NodeSpec

TWIN_FIELDS = ("gate", "tau_int", "d_hat", "p")        # controller/disturbance_estimate per joint


@dataclass
class ArmRun:
    bag: Path
    recorder: dict                 # the recorder's last diagnostics (complete, counts ...)
    controller: dict               # the controller's last diagnostics
    wall_s: float                  # plant/run to bag closed
    t0_ns: int
    n_samples: int
    received: dict = field(default_factory=dict)     # topic -> messages stamped >= t0 (subscribe=...)

    @property
    def x_realtime(self) -> float:
        """Simulated time / wall time of the run (1 kHz samples)."""
        return self.n_samples * 1e-3 / self.wall_s


def settle_discovery(orch: Orchestrator, graph: Graph, more_than: dict | None = None, margin_s: float = 1.0):
    """Diagnostics prove that each node reached the orchestrator, not that the recorder matched the
    controller's publishers; volatile samples sent before that match are lost. Wait until this
    node sees every endpoint (and more subscribers than `more_than` on its topics), then a margin."""
    n = orch.node
    orch.spin_until(lambda: n.count_subscribers(ifc.COMMAND) >= 2 and n.count_subscribers(ifc.CONTROLLER_REFERENCE) >= 1
                    and n.count_subscribers(ifc.JOINT_STATES) >= 2 and n.count_publishers(ifc.COMMAND) >= 1
                    and all(n.count_subscribers(t) > c for t, c in (more_than or {}).items()), "graph discovery",
                    graph=graph)
    end = time.monotonic() + margin_s
    while time.monotonic() < end:
        orch.executor.spin_once(timeout_sec=0.05)


def run_arm_lockstep(plan: cartesian.ArmPlan, joint_names: list[str], folder: Path, domain_id: int,
                     controller: dict | None = None, seed: int = 0, trajectory_id: str = "arm",
                     subscribe: dict | None = None, timeout_s: float = 300.0) -> ArmRun:
    """Run `plan` once: plant reset, plan + desired + iteration meta published, plant/run, bag closed.
    controller: extra controller_node parameters; subscribe: {topic: message class} taken by this
    process beside the recorder (e.g. controller/disturbance_estimate, whose last sample comes
    after the recorder closed on the last command), all of the run's samples awaited."""
    from flexjoint_sim.rosutil import qos_stream
    Ns = len(plan.q)
    folder = Path(folder)
    bag = folder / trajectory_id
    nodes = [
        NodeSpec("flexjoint_sim", "plant_node", {"robot": "fanuc_m16ib", "mode": "lockstep", "noise_seed": seed,
                                                 "run_steps": Ns, "initial_positions": plan.q[0].tolist()}),
        NodeSpec("flexjoint_control", "controller_node", {"robot": "fanuc_m16ib", "use_sim_time": True,
                                                          **(controller or {})}),
        NodeSpec("flexjoint_ilc", "recorder_node", {"use_sim_time": True}),
    ]
    extra = dict(ifc.ARM_EXTRA_TOPICS)
    with Graph(nodes, folder / "logs", domain_id) as graph:
        orch = Orchestrator(timeout_s, domain_id)
        got = {t: [] for t in (subscribe or {})}
        for topic, cls in (subscribe or {}).items():       # subscribed early: discovery long settled
            orch.node.create_subscription(cls, topic, got[topic].append, qos_stream(Ns + 100))

        def stamped(m):
            return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec >= t0

        t0 = None
        try:
            st = orch.status
            orch.spin_until(lambda: all(f"/{n}" in st for n in ("plant", "controller", "recorder")),
                            "nodes on diagnostics", graph=graph)
            settle_discovery(orch, graph)
            before = {t: orch.node.count_subscribers(t) for t in extra}
            t0 = json.loads(orch.call(orch.cli_reset, orch.Trigger.Request(), "plant/reset", graph).message)["t_ns"]
            meta = {"schema_version": 1, "iteration_k": 0, "t0_ns": t0, "Ts": 1e-3, "N_s": Ns,
                    "joint_names": list(joint_names), "bag_path": str(bag), "trajectory_id": trajectory_id,
                    "sample_topics": list(ifc.ARM_SAMPLE_TOPICS), "extra_topics": extra}
            orch.pub_desired.publish(cartesian.joint_trajectory_msg(plan.q, joint_names, 1e-3, t0))
            orch.pub_plan.publish(cartesian.joint_trajectory_msg(plan.positions, joint_names, 1e-3, t0, plan.dq,
                                                                 plan.ddq, plan.effort))
            orch.pub_meta.publish(orch.String(data=json.dumps(meta)))
            orch.spin_until(lambda: st.get("/controller", {}).get("plan_t0_ns") == str(t0)
                            and st["/controller"].get("plan_points") == str(Ns), "controller to arm the plan",
                            graph=graph)
            orch.spin_until(lambda: st.get("/recorder", {}).get("state") == "recording", "recorder to open",
                            graph=graph)
            settle_discovery(orch, graph, before, margin_s=0.5)   # the recorder subscribes to the extras only now
            wall = time.monotonic()
            orch.call(orch.cli_run, orch.SetBool.Request(data=True), "plant/run", graph)
            orch.spin_until(lambda: st.get("/recorder", {}).get("state") == "closed", "bag to close", graph=graph)
            wall = time.monotonic() - wall
            orch.spin_until(lambda: all(sum(map(stamped, v)) >= Ns for v in got.values()), "every subscribed sample",
                            graph=graph)
            rec, ctrl = dict(st["/recorder"]), dict(st["/controller"])
        finally:
            orch.close()
    return ArmRun(bag, rec, ctrl, wall, t0, Ns, {t: [m for m in v if stamped(m)] for t, v in got.items()})


def read_bag(bag: Path) -> tuple[dict, dict]:
    """({relative topic: [deserialised messages]}, {relative topic: message type}) of a bag, read by
    rosbags' AnyReader (an independent reader)."""
    from rosbags.highlevel import AnyReader
    out = {}
    with AnyReader([Path(bag)], default_typestore=TYPESTORE) as r:
        conns = {c.topic.lstrip("/"): c for c in r.connections}      # bags hold absolute names
        for c, _, raw in r.messages(connections=list(conns.values())):
            out.setdefault(c.topic.lstrip("/"), []).append(r.deserialize(raw, c.msgtype))
        types = {t: c.msgtype for t, c in conns.items()}
    return out, types


def arm_twin(plan: cartesian.ArmPlan, rejection: str = "none", seed: int = 0) -> dict:
    """The graph of run_arm_lockstep in one process: the controller node's core with the node's
    defaults for `rejection` (none | dob | arc; ARC bounds from the plan), the plant with the
    graph's seed. Per sample: q_l (truth), u, e = (q_md - q_m)/N, tcp, and the inner loop's
    TWIN_FIELDS; wall_s of the loop."""
    import numpy as np

    from flexjoint_control.baseline import BaselineController
    from flexjoint_control.disturbance import RejectionConfig
    from flexjoint_control.nominal import nominal_for_robot
    from flexjoint_sim import fanuc
    rn = nominal_for_robot("fanuc_m16ib")
    N = rn.nominal.N
    rc = None if rejection == "none" else RejectionConfig(rejection, bounds_from_plan=rejection == "arc")
    ctrl = BaselineController(rn.nominal, rn.gains, rn.Ts, rn.torque_limit, "exact", rejection=rc)
    ctrl.load_plan(plan.positions, plan.effort)
    ctrl.reset()
    arm = fanuc.FlexibleArm(fanuc.load_config(), seed=seed)
    m = arm.reset(q_l=plan.q[0], seed=seed)
    Ns, n = plan.q.shape
    out = {k: np.zeros((Ns, n)) for k in ("q_l", "u", "e", *TWIN_FIELDS)}
    out["tcp"] = np.zeros((Ns, 3))
    dr = ctrl.dr
    t = time.perf_counter()
    for k in range(Ns):
        out["q_l"][k], out["tcp"][k] = m.truth.q_l, m.truth.tcp_position
        th = m.q_m_load * N                     # plant_node publishes load-side scale; the node scales back
        o = ctrl.step(k, th, m.dq_m_load * N)
        out["u"][k], out["e"][k] = o.u, (o.q_md - th) / N
        if dr is not None:
            out["gate"][k], out["tau_int"][k], out["d_hat"][k], out["p"][k] = dr.g, dr.tau_int, dr.d_hat, dr.p
        m = arm.step(o.u)
    out["wall_s"] = time.perf_counter() - t
    return out
