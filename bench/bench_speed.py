"""make bench: speed against this machine's own yardsticks, all measured in one run (issue 19).

Absolute times do not carry across machines (a shared 2-core box moves 2x with its load), so each
figure is stated as a ratio to a yardstick measured in the same run:

  * graph: an rclpy JointState ping-pong between two processes with the EventsExecutor
    (bench/pingpong.py; typed, raw=True, pre-serialised), round trips/s. The lockstep
    plant + controller (one round trip per 1 ms period) as periods/s over the typed rate
    (goal >= 0.85); the 4-node demo campaign per iteration x real time (goal >= 2x), over the
    ping-pong rate and over the in-process twin's;
  * FANUC plant step (sense + RK4 step) over its Pinocchio floor: one period's 9 ``aba`` calls +
    forward kinematics + the frames the sensors read (goal <= 2x); with a cProfile breakdown of
    where the rest goes;
  * start-up: the first ``replay offline`` process after ``make build`` (which compiles the numba
    kernels into the cache) over a warm one (goal <= 1.5x), beside a cold compile; every
    console_script's ``--help`` (nodes: start to first diagnostics) over ``python -c "import
    rclpy"`` (goal <= 0.6 s).

Writes docs/results/bench_speed.json/.md with the load average before and after; the README's
"Speed against yardsticks" table is generated from it.
"""
from __future__ import annotations

import cProfile
import json
import os
import pstats
import statistics
import subprocess
import sys
import tempfile
import time
import timeit
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
SIM_S = 4.001                                # the demo campaign's record (4001 samples at 1 kHz)
START_WINDOW_S = 15.0                        # a node start is timed up to this; slower is reported as "> window"
GOALS = {"lockstep_over_typed": 0.85, "campaign_x_realtime": 2.0, "fanuc_over_floor": 2.0,
         "replay_first_over_warm": 1.5, "cli_start_s": 0.6}


def _env(domain: int) -> dict:
    e = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    e.pop("ROS_LOCALHOST_ONLY", None)
    return e


# -- graph yardstick -------------------------------------------------------------------------------
def pingpong(mode: str, domain: int, n: int = 3000) -> float:
    """Round trips/s of bench/pingpong.py between two processes."""
    env = _env(domain)
    cmd = [sys.executable, str(HERE / "pingpong.py")]
    pong = subprocess.Popen(cmd + ["pong", "--mode", mode], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    try:
        r = subprocess.run(cmd + ["ping", "--mode", mode, "-n", str(n)], env=env, capture_output=True, text=True,
                           timeout=120)
        if r.returncode:
            raise RuntimeError(f"pingpong {mode} failed: {r.stderr.strip()}")
        return json.loads(r.stdout.strip().splitlines()[-1])["round_trips_per_s"]
    finally:
        try:
            pong.wait(timeout=5)
        except subprocess.TimeoutExpired:
            pong.terminate()
            pong.wait(timeout=5)


def lockstep_periods_per_s(domain: int, tmp: Path, n: int = 3000) -> float:
    """plant_node + controller_node (no compensation) in lockstep: simulated periods per wall second."""
    sys.path.insert(0, str(HERE))
    from bench_control import graph_ratio
    return graph_ratio("none", n, domain, tmp) * 1000.0


def campaign(tmp: Path, domain: int, iterations: int = 3) -> dict:
    from flexjoint_ilc.campaign import CampaignConfig, run_graph_campaign, run_twin_campaign
    g = run_graph_campaign(CampaignConfig(name="speed", iterations=iterations, bags_dir=str(tmp), timeout_s=180,
                                          disturbances=True, domain_id=domain), verbose=False)
    t = run_twin_campaign(CampaignConfig(name="speed_twin", iterations=iterations, bags_dir=str(tmp),
                                         disturbances=True), verbose=False, write=False)
    gi = [SIM_S / m["wall_s"] for m in g["iterations"]]
    ti = [SIM_S / m["wall_s"] for m in t["iterations"]]
    first = g["wall_s"] - sum(m["wall_s"] for m in g["iterations"])
    return {"graph_x_realtime_per_iteration": gi, "twin_x_realtime_per_iteration": ti,
            "graph_x_realtime": statistics.median(gi), "twin_x_realtime": statistics.median(ti),
            "graph_whole_process_x_realtime": g["real_time_ratio"], "graph_start_s": first}


def message_reuse(domain: int, n: int = 20000) -> dict:
    """A JointState built per message vs one built once and refilled (the controller's command and
    reference since issue 19), each published to a topic without subscribers: µs per message."""
    import rclpy
    from sensor_msgs.msg import JointState
    from builtin_interfaces.msg import Time
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("speed_reuse", context=ctx)
    pub = node.create_publisher(JointState, "/yardstick/reuse", 10)
    names, stamp, held = ["joint1"], Time(sec=1, nanosec=2), JointState(name=["joint1"])

    def fresh():
        for k in range(n):
            m = JointState(name=names, effort=[0.1 * k])
            m.header.stamp = stamp
            pub.publish(m)

    def reuse():
        m = held
        for k in range(n):
            m.effort = [0.1 * k]
            m.header.stamp = stamp
            pub.publish(m)
    try:
        t = {"built_per_message": [], "reused": []}
        for _ in range(3):
            for key, fn in (("built_per_message", fresh), ("reused", reuse)):
                w = time.perf_counter()
                fn()
                t[key].append((time.perf_counter() - w) / n * 1e6)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return {k: min(v) for k, v in t.items()}


# -- FANUC step over its Pinocchio floor -------------------------------------------------------------
def fanuc_step(steps: int = 2000, repeats: int = 5) -> dict:
    import numpy as np
    import pinocchio as pin

    from flexjoint_sim import fanuc
    cfg = fanuc.load_config()
    arm = fanuc.FlexibleArm(cfg, seed=0)
    tau = arm.gravity_hold_torque()
    du = 0.05 * np.random.default_rng(0).standard_normal((steps, 6))

    def run():
        for k in range(steps):
            arm.sense()
            arm.step(tau + du[k])
    best = []
    for _ in range(repeats):
        arm.reset()
        t = time.perf_counter()
        run()
        best.append((time.perf_counter() - t) / steps)
    step_s = min(best)
    # the floor: the Pinocchio work of one period at the arm's own state, in the same order
    m = arm.robot.model
    d = m.createData()
    x = arm._x
    n = arm.n
    q, v = x[n:2 * n].copy(), x[3 * n:4 * n].copy()
    tq = np.zeros(n)
    fi, ft = m.getFrameId("imu"), m.getFrameId("tcp")
    LOCAL, LWA = pin.ReferenceFrame.LOCAL, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    n_aba = 4 * arm.substeps + 1                 # RK4 stages per sub-step + the sensing derivative

    def floor():
        for _ in range(n_aba):
            a = pin.aba(m, d, q, v, tq)
        pin.forwardKinematics(m, d, q, v, a)
        pin.updateFramePlacement(m, d, fi)
        pin.updateFramePlacement(m, d, ft)
        pin.getFrameVelocity(m, d, fi, LOCAL)
        pin.getFrameClassicalAcceleration(m, d, fi, LOCAL)
        pin.getFrameVelocity(m, d, ft, LWA)
    k = 2000
    floor_s = min(timeit.repeat(floor, number=k, repeat=5)) / k
    # where the step's time goes: cProfile, own time per function. cProfile does not see calls into
    # Pinocchio's C++ bindings (they land in the caller's own time), so the plant's modules see
    # Pinocchio through a proxy of Python wrappers for the profiled run: their own time is the C++ time
    from flexjoint_sim.fanuc import plant as fplant
    from flexjoint_sim.fanuc import sensors as fsensors

    class _Pin:
        def __getattr__(self, name):
            f = getattr(pin, name)
            if not callable(f) or isinstance(f, type):
                return f

            def _pinocchio_call(*a, **kw):
                return f(*a, **kw)
            return _pinocchio_call
    arm.reset()
    prof = cProfile.Profile()
    fplant.pin, fsensors.pin = _Pin(), _Pin()
    try:
        prof.runcall(run)
    finally:
        fplant.pin, fsensors.pin = pin, pin
    groups: dict[str, float] = {}
    total = 0.0
    for (file, _line, fn), (_cc, _nc, tt, _ct, _callers) in pstats.Stats(prof).stats.items():
        total += tt
        if fn == "_pinocchio_call":
            key = "Pinocchio (C++ calls)"
        elif fn == "__getattr__":
            continue                              # the proxy's own look-up, not the plant's time
        elif "flexjoint_sim" in file:
            key = f"Python: {Path(file).name}:{fn}"
        else:
            key = "numpy, builtins, other"
        groups[key] = groups.get(key, 0.0) + tt
    total = sum(groups.values())
    top = sorted(groups.items(), key=lambda kv: -kv[1])
    share = {k: v / total for k, v in top[:9]}
    prof_us = {k: v / total * step_s * 1e6 for k, v in top[:9]}      # shares of the unprofiled step time
    return {"step_us": step_s * 1e6, "floor_us": floor_s * 1e6, "aba_calls_in_floor": n_aba,
            "step_over_floor": step_s / floor_s, "profile_share": share,
            "profile_us_per_step": prof_us}


# -- start-up ----------------------------------------------------------------------------------------
def _wall(cmd, env, timeout=300) -> float:
    t = time.perf_counter()
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)
    w = time.perf_counter() - t
    if r.returncode:
        raise RuntimeError(f"{' '.join(map(str, cmd))} failed ({r.returncode}): {r.stderr.strip()[-400:]}")
    return w


def replay_startup(tmp: Path) -> dict:
    """First `replay offline` process after the build step's compile vs a warm one; a cold compile."""
    sys.path.insert(0, str(HERE))
    from bench_estimation import SECONDS, write_bag

    from flexjoint_control.repro_ch3 import simulate_chirp
    from flexjoint_estimation.bagreplay import replay_offline
    from flexjoint_estimation.pipeline import EstimatorSettings
    bag = tmp / "replay_bag"
    write_bag(bag, simulate_chirp("NL", seed=0, duration_s=SECONDS))
    par = ["-p", "config_overrides:={sensors: {R_a: 0.25}}"]
    k = [0]

    def replay(env):
        k[0] += 1
        return _wall([sys.executable, "-m", "flexjoint_estimation.replay", "offline", str(bag), "--out",
                      str(tmp / f"replay_out_{k[0]}"), "--no-csv", *par], env)
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp / "numba_cold"))
    cold = replay(env)                                          # an empty cache: compiles
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp / "numba_build"))
    build = _wall([sys.executable, "-m", "flexjoint_estimation.precompile"], env)   # what make build runs
    first = replay(env)
    warm = min(replay(env) for _ in range(3))
    s = EstimatorSettings(filter="kkf_ag", config_overrides="{sensors: {R_a: 0.25}}")
    replay_offline(bag, s)
    r = replay_offline(bag, s)
    inproc = r.read_s + r.filter_s
    return {"record_s": SECONDS, "cold_compile_process_s": cold, "build_precompile_s": build,
            "first_after_build_s": first, "warm_s": warm, "first_over_warm": first / warm,
            "cold_over_warm": cold / warm, "whole_process_x_realtime": SECONDS / warm,
            "in_process_x_realtime": SECONDS / inproc}


def console_scripts() -> list[tuple[str, str]]:
    import re
    out = []
    for setup in sorted((ROOT / "src").glob("*/setup.py")):
        pkg = setup.parent.name
        for name in re.findall(r"'([A-Za-z0-9_]+) = [A-Za-z0-9_.]+:[A-Za-z0-9_]+'", setup.read_text()):
            out.append((pkg, name))
    return out


def _node_start(exe: Path, env: dict, domain: int) -> float:
    """Spawn a node; seconds until its first /diagnostics status arrives (transient-local)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    from flexjoint_sim import interfaces as ifc
    from flexjoint_sim.rosutil import qos_recorded
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("speed_watch", context=ctx)
    ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    seen = []
    node.create_subscription(DiagnosticArray, ifc.DIAGNOSTICS, lambda m: seen.append(time.perf_counter()),
                             qos_recorded(50))
    for _ in range(20):                          # the watcher's own discovery settles first
        ex.spin_once(timeout_sec=0.01)
    t = time.perf_counter()
    p = subprocess.Popen([str(exe)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        end = t + START_WINDOW_S
        while not seen and time.perf_counter() < end and p.poll() is None:
            ex.spin_once(timeout_sec=0.005)
        if p.poll() is not None:
            raise RuntimeError(f"{exe.name}: exited ({p.poll()}) at start")
        return seen[0] - t if seen else None           # None: no diagnostics inside the window
    finally:
        p.terminate()
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def cli_start(domain: int, repeats: int = 3) -> dict:
    install = ROOT / "ros2_ws" / "install"
    env = _env(domain)
    rclpy_s = min(_wall([sys.executable, "-c", "import rclpy"], env) for _ in range(repeats))
    python_s = min(_wall([sys.executable, "-c", "pass"], env) for _ in range(repeats))
    out = {}
    for pkg, name in console_scripts():
        exe = install / pkg / "lib" / pkg / name
        if not exe.exists():
            raise FileNotFoundError(f"{exe} missing: run make build")
        h = min(_wall([str(exe), "--help"], env, timeout=60) for _ in range(repeats))
        out[name] = {"package": pkg, "help_s": h, "help_over_import_rclpy": h / rclpy_s}
        if name.endswith("_node"):
            st = [_node_start(exe, env, domain) for _ in range(repeats)]
            # a start without diagnostics inside the window is slower than the window, not a missing figure
            out[name]["start_timed_out"] = None in st
            out[name]["start_s"] = START_WINDOW_S if None in st else min(st)
    nodes = [k for k in out if "start_s" in out[k]]
    slowest = max(nodes, key=lambda k: (out[k]["start_timed_out"], out[k]["start_s"]))
    return {"import_rclpy_s": rclpy_s, "python_bare_s": python_s, "scripts": out,
            "slowest_help": max(out, key=lambda k: out[k]["help_s"]),
            "max_help_s": max(v["help_s"] for v in out.values()),
            "slowest_start": slowest, "max_start_s": out[slowest]["start_s"],
            "slowest_start_timed_out": out[slowest]["start_timed_out"]}


def _met(ok: bool) -> str:
    return "met" if ok else "**not met**"


def main() -> None:
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    from flexjoint_ilc.launch import private_domain
    domain = private_domain()        # probed free, in 1..101 (DDS ports below the ephemeral range)
    from flexjoint_sim.results import loadavg
    res: dict = {"ros_domain_id": domain, "goals": GOALS, "load_average_before": loadavg()}
    pp = {m: [] for m in ("typed", "raw", "bytes")}
    lock = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        print(f"yardstick ping-pong and lockstep plant + controller, interleaved x3 (domain {domain}) ...", flush=True)
        for _ in range(3):
            for m in pp:
                pp[m].append(pingpong(m, domain))
            lock.append(lockstep_periods_per_s(domain, tmp))
        print("demo campaign on the graph and in the twin, 3 iterations ...", flush=True)
        camp = campaign(tmp, domain)
        reuse = message_reuse(domain)
        for m in pp:                               # the yardstick once more after the campaign
            pp[m].append(pingpong(m, domain))
        print("FANUC step and its Pinocchio floor ...", flush=True)
        fan = fanuc_step()
        print("replay offline: cold compile, build step, first and warm processes ...", flush=True)
        rep = replay_startup(tmp)
        print("console_scripts: --help / node start ...", flush=True)
        cli = cli_start(domain)
    res["load_average_after"] = loadavg()
    typed = statistics.median(pp["typed"])
    raw = statistics.median(pp["raw"])
    lk = statistics.median(lock)
    res.update({
        "pingpong_round_trips_per_s": {m: statistics.median(v) for m, v in pp.items()},
        "pingpong_round_trips_per_s_runs": pp,
        "lockstep_periods_per_s": lk, "lockstep_periods_per_s_runs": lock,
        "lockstep_over_typed": lk / typed, "lockstep_over_raw": lk / raw,
        "campaign": camp,
        # a campaign iteration needs 4001 lockstep periods: the rate it reached over the ping-pong's
        "campaign_periods_per_s_over_typed": camp["graph_x_realtime"] * 1000.0 / typed,
        "campaign_over_twin": camp["graph_x_realtime"] / camp["twin_x_realtime"],
        "fanuc": fan, "replay": rep, "cli": cli, "message_us": reuse,
    })
    res["met"] = {"lockstep_over_typed": res["lockstep_over_typed"] >= GOALS["lockstep_over_typed"],
                  "campaign_x_realtime": camp["graph_x_realtime"] >= GOALS["campaign_x_realtime"],
                  "fanuc_over_floor": fan["step_over_floor"] <= GOALS["fanuc_over_floor"],
                  "replay_first_over_warm": rep["first_over_warm"] <= GOALS["replay_first_over_warm"],
                  "cli_help_s": cli["max_help_s"] <= GOALS["cli_start_s"],
                  "node_start_s": cli["max_start_s"] <= GOALS["cli_start_s"]}
    from flexjoint_sim.results import md_table, write_result
    ppm = res["pingpong_round_trips_per_s"]
    rows = [
        ["yardstick: rclpy JointState ping-pong, 2 processes, EventsExecutor (typed / raw=True / pre-serialised)",
         f"{ppm['typed']:,.0f} / {ppm['raw']:,.0f} / {ppm['bytes']:,.0f} round trips/s"],
        ["lockstep plant + controller (one round trip per period)",
         f"{lk:,.0f} periods/s = **{res['lockstep_over_typed']:.2f}×** typed ping-pong "
         f"({res['lockstep_over_raw']:.2f}× raw); goal ≥ {GOALS['lockstep_over_typed']}: "
         + _met(res["met"]["lockstep_over_typed"])],
        ["demo campaign on the graph (4 nodes), per iteration",
         f"**{camp['graph_x_realtime']:.2f}×** real time (goal ≥ {GOALS['campaign_x_realtime']:g}×: "
         + _met(res["met"]["campaign_x_realtime"])
         + f"); {res['campaign_periods_per_s_over_typed']:.2f}× typed ping-pong; "
           f"{res['campaign_over_twin']:.2f}× the in-process twin ({camp['twin_x_realtime']:.1f}× real time); "
           f"graph start {camp['graph_start_s']:.1f} s"],
        ["publish a JointState: built per message / built once and refilled (the controller since issue 19)",
         f"{reuse['built_per_message']:.1f} / {reuse['reused']:.1f} µs per message"],
        ["FANUC plant step (sense + RK4 2 × 0.5 ms) over its Pinocchio floor "
         f"({fan['aba_calls_in_floor']} aba + kinematics + frames)",
         f"{fan['step_us']:.0f} / {fan['floor_us']:.0f} µs = **{fan['step_over_floor']:.1f}×** "
         f"(goal ≤ {GOALS['fanuc_over_floor']:g}×: " + _met(res["met"]["fanuc_over_floor"]) + ")"],
        ["first `replay offline` after `make build` (kernels compiled by the build) over a warm one",
         f"{rep['first_after_build_s']:.2f} / {rep['warm_s']:.2f} s = **{rep['first_over_warm']:.2f}×** "
         f"(goal ≤ {GOALS['replay_first_over_warm']:g}×: " + _met(res["met"]["replay_first_over_warm"])
         + f"); without the build's compile {rep['cold_over_warm']:.1f}× ({rep['cold_compile_process_s']:.1f} s)"],
        [f"`replay offline` of a {rep['record_s']:g} s bag: whole process / in-process",
         f"{rep['whole_process_x_realtime']:.0f}× / {rep['in_process_x_realtime']:.0f}× real time"],
        ["slowest console_script `--help`",
         f"`{cli['slowest_help']}` **{cli['max_help_s']:.2f} s** = {cli['max_help_s'] / cli['import_rclpy_s']:.1f}× "
         f"`python -c \"import rclpy\"` ({cli['import_rclpy_s']:.2f} s); goal ≤ {GOALS['cli_start_s']} s: "
         + _met(res["met"]["cli_help_s"])],
        ["slowest node start (spawn to its first /diagnostics)",
         f"`{cli['slowest_start']}` **{'> ' if cli['slowest_start_timed_out'] else ''}{cli['max_start_s']:.2f} s**"
         + (" (no diagnostics inside the window)" if cli["slowest_start_timed_out"] else "") + " = "
         f"{cli['max_start_s'] / cli['import_rclpy_s']:.1f}× `import rclpy`; goal ≤ {GOALS['cli_start_s']} s: "
         + _met(res["met"]["node_start_s"])],
        [f"load average 1 / 5 / 15 min, before → after ({os.cpu_count()} cores)",
         " / ".join(f"{x:.1f}" for x in res["load_average_before"]) + " → "
         + " / ".join(f"{x:.1f}" for x in res["load_average_after"])],
    ]
    cli_rows = [[f"`{k}`", v["package"], f"{v['help_s']:.2f}", f"{v['help_over_import_rclpy']:.1f}×",
                 (f"> {v['start_s']:.2f} (no diagnostics inside the window)" if v["start_timed_out"]
                  else f"{v['start_s']:.2f}")
                 if "start_s" in v else "–"]
                for k, v in sorted(cli["scripts"].items(), key=lambda kv: -kv[1]["help_s"])]
    prof_rows = [[k, f"{100 * v:.0f} %", f"{fan['profile_us_per_step'][k]:.1f}"]
                 for k, v in fan["profile_share"].items()]
    tables = {"readme": md_table(["measure (ratio to a yardstick measured in the same run)", "value"], rows),
              "cli": md_table(["console_script", "package", "`--help` s (best of 3)", "× import rclpy",
                               "node start s (to first diagnostics)"], cli_rows),
              "fanuc_profile": md_table(["FANUC step, own time under cProfile", "share", "µs per step"], prof_rows)}
    print()
    print(tables["readme"])
    print(tables["cli"])
    print(tables["fanuc_profile"])
    write_result("bench_speed", res, tables, command="python bench/bench_speed.py", volatile=True)


if __name__ == "__main__":
    main()
