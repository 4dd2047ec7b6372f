"""The console_scripts of flexjoint_estimation whose modules are heavy to import (scipy, numba, rosbags); issue 19:
`--help` <= 0.6 s. A parser here, built from argparse and light names only, answers `--help` and
argument errors; then the module is imported and its main(), which builds the same parser, runs
(flexjoint_sim.cliutil.parse_then_run). A node executable answers `--help` from the node module's
docstring without importing the node. Library users import the modules as before.
"""
from __future__ import annotations

import argparse
import importlib

from flexjoint_sim.cliutil import module_doc, node_main, parse_then_run

# executable -> the module whose main() starts the node (test/launch holds it to NODE_CLASSES)
NODES = {"estimator_node": "flexjoint_estimation.estimator_node",
         "ee_estimator_node": "flexjoint_estimation.ee_estimator_node"}


def replay_parser() -> argparse.ArgumentParser:
    doc = module_doc("flexjoint_estimation.replay")
    ap = argparse.ArgumentParser(prog="replay", description=doc.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=doc.split("\n\n", 1)[1])
    sub = ap.add_subparsers(dest="mode", required=True)
    for name in ("offline", "graph"):
        p = sub.add_parser(name)
        p.add_argument("bag", help="rosbag2 folder (MCAP or sqlite3)")
        p.add_argument("-p", "--param", action="append", default=[],
                       help="estimator parameter name:=value (repeatable)")
        p.add_argument("--params-file", default=None)
        p.add_argument("--ns", default="", help="namespace prefix of the bag's topics")
        p.add_argument("--csv", default=None, help="CSV of the estimates")
        if name == "offline":
            p.add_argument("--out", default=None, help="output bag (default: BAG_estimates)")
            p.add_argument("--no-debug", action="store_true", help="do not write load_estimate/debug "
                           "(else every debug_every-th sample, as the node publishes it)")
            p.add_argument("--no-csv", action="store_true", help="do not write the CSV")
            p.add_argument("--plot", default=None,
                           help="also write a PNG: estimate vs load encoder / Torsion, error, biases")
            p.add_argument("--engine", choices=("auto", "fast", "exact"), default="auto",
                           help="auto: compiled whole-record pass for clean records, else per-sample")
            p.add_argument("--robot", choices=("single_joint", "fanuc_m16ib"), default="single_joint",
                           help="fanuc_m16ib: the seed ch. 5 arm estimator over joint_states + ee/imu "
                                "(flexjoint_estimation.arm.replay; writes a CSV per setting)")
            p.add_argument("--modes", default=None, help="arm: settings to run, e.g. online,online_fix,offline")
            p.add_argument("--covariances", default=None,
                           help="arm: pre-tuned Q, R (JSON from an earlier arm replay) for online / online_fix")
            p.add_argument("--reader", choices=("auto", "rosbags"), default="auto",
                           help="exact engine's bag reader: auto (columnar when the bag allows) or rosbags")
        else:
            p.add_argument("--rate", type=float, default=1.0,
                           help="x real time at most (it waits for an estimator more than 200 samples behind, "
                                "whose best-effort inputs would overflow); 0: as fast as possible")
            p.add_argument("--record", default=None, help="record the estimator's outputs to this bag")
            p.add_argument("--wait", type=float, default=15.0, help="s to wait for the estimator")
            p.add_argument("--timeout", type=float, default=60.0)
            p.add_argument("--domain-id", type=int, default=None)
    from . import fleet                         # (light) replay batch: many bags, local pool or Ray
    fleet.add_parser(sub)
    return ap


def replay(argv=None) -> int:
    return parse_then_run("flexjoint_estimation.replay", replay_parser, argv)


def estimator_node(args=None) -> None:
    node_main(NODES["estimator_node"], args)


def ee_estimator_node(args=None) -> None:
    from .ee_estimator_params import help_requested       # its usage lists the parameters: their module
    if help_requested(args):
        return
    importlib.import_module(NODES["ee_estimator_node"]).main(args)
