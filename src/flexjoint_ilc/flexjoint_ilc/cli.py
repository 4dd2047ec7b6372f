"""The console_scripts of flexjoint_ilc whose modules are heavy to import (rosbags, numba, scipy, Pinocchio); issue 19:
`--help` <= 0.6 s. A parser here, built from argparse and light names only, answers `--help` and
argument errors; then the module is imported and its main(), which builds the same parser, runs
(flexjoint_sim.cliutil.parse_then_run). A node executable answers `--help` from the node module's
docstring without importing the node. Library users import the modules as before.
"""
from __future__ import annotations

import argparse
import importlib

from flexjoint_sim.cliutil import module_doc, node_main, parse_then_run

from .settings import FRICTION_PLANTS, HYBRID, SETTINGS, SIGNALS

# executable -> the module whose main() starts the node (test/launch holds it to NODE_CLASSES)
NODES = {"recorder_node": "flexjoint_ilc.recorder_node"}


def trainer_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="trainer", description="Compute ILC plan k+1 from iteration bag k.")
    ap.add_argument("bag", help="iteration bag folder (rosbag2, MCAP)")
    ap.add_argument("--out", required=True, help="output plan (.npz)")
    ap.add_argument("--setting", default=HYBRID, choices=list(SETTINGS))
    ap.add_argument("--q-cutoff-hz", type=float, default=30.0)
    ap.add_argument("--q-order", type=int, default=2)
    ap.add_argument("--signal", default="load_encoder", choices=sorted(SIGNALS))
    ap.add_argument("--gain-law", default="auto", choices=["auto", "fixed", "ch8_example", "ch9_eq912"])
    ap.add_argument("--bag-out", default="", help="also write the plan as a JointTrajectory rosbag2/MCAP folder")
    ap.add_argument("--namespace", default=None,
                    help="namespace of the bag's topics, e.g. /my_robot (default: detected from the bag)")
    ap.add_argument("--iteration", type=int, default=None, help="iteration k, when one bag holds several")
    return ap


def campaign_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="campaign",
                                 description=module_doc("flexjoint_ilc.campaign").split("\n\n")[0])
    ap.add_argument("--name", default="demo")
    ap.add_argument("--iterations", type=int, default=5)
    ap.add_argument("--bags-dir", default="bags")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--nominal-scale", default="", help="nominal-model factors, e.g. Jl=1.15,kj=0.85")
    ap.add_argument("--feedforward", default="exact", choices=["exact", "ch6"])
    ap.add_argument("--q-cutoff-hz", type=float, default=30.0)
    ap.add_argument("--signal", default=None, choices=sorted(SIGNALS) + ["truth"],
                    help="single joint: load_encoder (default) | estimate | smoother; arm: estimate (default, the "
                         "ch5 offline estimate) | truth (ground truth, RB-B only)")
    ap.add_argument("--domain-id", type=int, default=None,
                    help="ROS domain of the campaign's graph (default: a free private one, probed)")
    ap.add_argument("--timeout", type=float, default=120.0)
    ap.add_argument("--overwrite", action="store_true")
    ap.add_argument("--twin", action="store_true", help="run the in-process twin instead of the ROS graph")
    ap.add_argument("--setting", default=HYBRID, choices=list(SETTINGS),
                    help="arm: RefILC(L), TrqILC(L), RefILC(L)+TrqILC(L), RefILC(M)+TrqILC(M)")
    ap.add_argument("--disturbances", action="store_true", help="spec 06 §8.1: motor sinusoid + one-sided load spring")
    ap.add_argument("--no-reject", action="store_true", help="never reject an update (pure law, for comparisons)")
    ap.add_argument("--force", action="store_true", help="run even if the convergence check (beta >= 1) fails")
    ap.add_argument("--gain-law", default="auto", choices=["auto", "fixed", "ch8_example", "ch9_eq912"])
    ap.add_argument("--robot", default="single_joint", choices=["single_joint", "fanuc_m16ib"],
                    help="fanuc_m16ib: the 6-DOF arm of seed ch. 9 (flexjoint_ilc.arm.campaign)")
    ap.add_argument("--path", default="ch5_square", help="arm only: the task path (ch5_square, ch5_square_2s)")
    ap.add_argument("--stage-a-friction", default="coulomb", choices=["coulomb", "lugre"],
                    help="arm only: the learning estimate's (5.3) friction term, coulomb (the seed's) or lugre "
                         "(the nominal LuGre, which holds the torque friction carries at rest; docs/ilc_arm.md)")
    return ap


def excite_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="excite",
                                 description=module_doc("flexjoint_ilc.ident_runs").split("\n\n")[0])
    ap.add_argument("--robot", default="single_joint", choices=["single_joint", "fanuc_m16ib"])
    ap.add_argument("--out", default="bags/ident", help="folder for the bags (one per plan)")
    ap.add_argument("--joints", nargs="*", help="joint names (default: all)")
    ap.add_argument("--kinds", nargs="*", default=["frf", "friction_sweep"],
                    choices=["frf", "friction_sweep", "sigma0"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--nominal-scale", default="", help="the controller's nominal model error, e.g. Jl=1.3,kj=0.7")
    ap.add_argument("--config", help="the simulated robot's YAML (default: packaged)")
    ap.add_argument("--duration", type=float, help="chirp length (s); default 50 (spec 01 §8.2 a)")
    ap.add_argument("--posture", choices=["f26", "search"], default="f26",
                    help="FANUC chirp posture (spec 01 §8.1): the F26 defaults or searched on the braked arm model")
    ap.add_argument("--amplitude-rule", choices=["friction", "fixed"], default="friction",
                    help="FANUC chirp amplitude per joint (procedure.chirp_amplitudes): 'friction' from the YAML's "
                         "F_s, between 0.1 and 0.5 of the torque limit; 'fixed' 0.1 of the torque limit")
    ap.add_argument("--drift-rule", choices=["stribeck", "fixed"], default="stribeck",
                    help="FANUC drift under the chirp (procedure.drift_speeds): 'stribeck' 3 v_s at the motor for a "
                         "joint whose angle does not enter M(q) (J1), reversing at its limits, else 0.04 rad/s; "
                         "'fixed' 0.04 rad/s at the load on every joint")
    ap.add_argument("--speeds", type=int, default=15, help="speeds per direction (spec 01 §8.4: 15)")
    ap.add_argument("--fs", nargs="*", help="JOINT=F_s for the sigma_0 plans (N m)")
    ap.add_argument("--from", dest="fs_yaml", help="identified YAML to take F_s from for the sigma_0 plans")
    ap.add_argument("--overwrite", action="store_true")
    ap.add_argument("--graph", action="store_true",
                    help="run the plans on the ROS graph (plant, controller, recorder nodes; single joint, "
                         "closed-loop plans) instead of the in-process twin")
    ap.add_argument("--domain-id", type=int, default=None, help="ROS domain for --graph (default: a free private one)")
    return ap


def identify_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="identify",
                                 description=module_doc("flexjoint_ilc.identify").split("\n\n")[0])
    ap.add_argument("bags", nargs="+", help="identification bags (rosbag2 folders)")
    ap.add_argument("--out", "-o", help="identified robot YAML to write")
    ap.add_argument("--report", help="folder for report.md, plots and identification.json")
    ap.add_argument("--robot", choices=["single_joint", "fanuc_m16ib"], help="default: from the bags' metadata")
    ap.add_argument("--base", help="the robot's base YAML (gear ratios, limits, sensors; default: packaged)")
    ap.add_argument("--residual", default="dB", choices=["linear", "dB"],
                    help="(B.2) residual: dB (default, better conditioned) or linear (the seed's), spec 01 §8.2 e")
    ap.add_argument("--jm", nargs="*", help="known motor inertias JOINT=VALUE (kg m^2, datasheet); else estimated")
    return ap


def reproduce_ch9_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="reproduce_ch9",
                                 description=module_doc("flexjoint_ilc.arm.experiments").split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--iterations", type=int, default=10)
    ap.add_argument("--path", default="ch5_square")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--load-friction-velocity", choices=sorted(FRICTION_PLANTS), default="motor",
                    help="the simulated arm's load friction: motor = r_l F(v_m) (seed Eq. 2.21, the default), "
                         "load = the spec's passive option; writes ch9_arm_load_friction unless --name is given")
    ap.add_argument("--stage-a-friction", choices=["coulomb", "lugre"], default="coulomb",
                    help="the learning estimate's (5.3) friction term: coulomb (the seed's, default) or lugre "
                         "(the nominal LuGre, docs/ilc_arm.md); lugre adds _lugre to the result name")
    ap.add_argument("--name", default=None,
                    help="result name (default ch9_arm, with _load_friction and _lugre for those options)")
    ap.add_argument("--results", default=None, help="result folder (default docs/results)")
    ap.add_argument("--no-plots", action="store_true")
    return ap


def trainer(argv=None) -> int:
    return parse_then_run("flexjoint_ilc.trainer", trainer_parser, argv)


def campaign(argv=None) -> int:
    return parse_then_run("flexjoint_ilc.campaign", campaign_parser, argv)


def excite(argv=None) -> int:
    return parse_then_run("flexjoint_ilc.ident_runs", excite_parser, argv)


def identify(argv=None) -> int:
    return parse_then_run("flexjoint_ilc.identify", identify_parser, argv)


def reproduce_ch9(argv=None) -> int:
    import sys
    argv = sys.argv[1:] if argv is None else list(argv)
    if "--rounding-probes" in argv or "--iteration-map" in argv:   # other studies, their own parsers
        return importlib.import_module("flexjoint_ilc.arm.experiments").main(argv)
    return parse_then_run("flexjoint_ilc.arm.experiments", reproduce_ch9_parser, argv)


def recorder_node(args=None) -> None:
    node_main(NODES["recorder_node"], args)
