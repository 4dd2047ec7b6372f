"""The console_scripts of flexjoint_control whose modules are heavy to import (numba, scipy, Pinocchio); issue 19:
`--help` <= 0.6 s. A parser here, built from argparse and light names only, answers `--help` and
argument errors; then the module is imported and its main(), which builds the same parser, runs
(flexjoint_sim.cliutil.parse_then_run). A node executable answers `--help` from the node module's
docstring without importing the node. Library users import the modules as before.
"""
from __future__ import annotations

import argparse

from flexjoint_sim.cliutil import module_doc, node_main, parse_then_run
from flexjoint_sim.results import ROUNDING_PROBES, study_arguments

# executable -> the module whose main() starts the node (test/launch holds it to NODE_CLASSES)
NODES = {"controller_node": "flexjoint_control.controller_node"}


def reproduce_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="reproduce",
                                 description=module_doc("flexjoint_control.repro_ch3").split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=5, help="Monte-Carlo seeds (spec §8.2: 5)")
    ap.add_argument("--plants", default="L,NL")
    ap.add_argument("--scenarios", default="S1,S2,S3")
    ap.add_argument("--chirp-s", type=float, default=50.0, help="chirp duration (spec: 50 s)")
    ap.add_argument("--out", default="estimation_repro")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--result", default=None, metavar="NAME",
                    help="also write docs/results/NAME.json/.md (flexjoint_sim.results), e.g. "
                         "ch3_estimation; docs/estimation.md embeds its tables")
    ap.add_argument("--steady-state-tol", type=float, default=0.0,
                    help="freeze fixed-covariance gains (faster; 0 = the seed's exact form)")
    ap.add_argument("--r-cap", default=None, choices=["envelope", "safe", "none"],
                    help="S2/S3 R cap profile (default: the spec §8.4 'envelope'; §8.6 sensitivity run)")
    ap.add_argument("-p", "--param", action="append", default=[],
                    help="S2/S3 estimator parameter name:=value for the §8.6 sensitivity runs, e.g. "
                         "nominal_scale:=Jl=0.8,kj=1.2, N_R:=200, adapt_mode:=diag (repeatable)")
    ap.add_argument("--default-param", action="append", default=[],
                    help="parameter name:=value of the 'KKF-AG default' row over the node's defaults, "
                         "e.g. deflection_model:=gauss_markov (an opt-in mode; repeatable)")
    return ap


def reproduce_ee_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="reproduce_ee",
                                 description=module_doc("flexjoint_control.repro_ch4").split("\n")[0])
    study_arguments(ap, "estimation_ee", 5, "noise realisations (spec §8.4: >= 5)")
    ap.add_argument("--modes", default="R,K", help="R (robot in closed loop) and/or K (kinematic)")
    ap.add_argument("--scenarios", default="S1,S2a,S2b,S3,S4,S5")
    return ap


def reproduce_arm_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="reproduce_arm",
                                 description=module_doc("flexjoint_control.repro_ch5").split("\n")[0])
    study_arguments(ap, "estimation_arm", 10, "noise realisations (spec §13.1: 10)")
    ap.add_argument("--scenarios", default="S0,S0-U")
    ap.add_argument("--no-extras", action="store_true", help="skip the V2/V3/V4 and §8.6-init rows")
    return ap


def repro_ch6_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="repro_ch6",
                                 description=module_doc("flexjoint_control.repro_ch6").split("\n\n")[0])
    ap.add_argument("--executions", type=int, default=10, help="back-to-back executions of the trajectory (K)")
    ap.add_argument("--trajectory", default="sj1", choices=["sj1", "sj0"])
    ap.add_argument("--out", default="out/ch6", help="folder for summary.json and the PNGs")
    ap.add_argument("--load-angle", default="both", choices=["both", "kkf", "truth"],
                    help="hybrid theta_l_hat: KKF-AG (full system), true theta_l (unit level), or both")
    ap.add_argument("--literal", action="store_true", help="also run S6-2L/3L/4L (seed laws: no gate, literal rule)")
    ap.add_argument("--only-literal", action="store_true", help="run only the literal-seed set")
    ap.add_argument("--load-friction-velocity", default="", choices=["", "motor", "load"],
                    help="plant override of the load-friction velocity (default: the YAML's)")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--results", action="store_true",
                    help="write docs/results/ch6_friction (every docs/friction.md figure over --realisations runs: "
                         "noise seed i, plan rounding probe i) instead of the single run")
    ap.add_argument("--realisations", type=int, default=len(ROUNDING_PROBES))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--reuse-runs", action="store_true", help="results mode: keep the raw runs in --out/runs.json "
                                                              "and table from them when present")
    return ap


def repro_ch7_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="repro_ch7",
                                 description=module_doc("flexjoint_control.repro_ch7").split("\n\n")[0])
    ap.add_argument("--seeds", default="0,1,2", help="encoder-phase seeds, comma separated")
    ap.add_argument("--jobs", type=int, default=1, help="seeds run in parallel processes")
    ap.add_argument("--out", default="out/ch7", help="folder for the PNGs")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--no-result", action="store_true", help="do not write docs/results/ch7.*")
    ap.add_argument("--quick", action="store_true", help="TCP-1 S7-0/1/2 only (smoke run; no result file)")
    return ap


def reproduce(argv=None) -> int:
    return parse_then_run("flexjoint_control.repro_ch3", reproduce_parser, argv)


def reproduce_ee(argv=None) -> int:
    return parse_then_run("flexjoint_control.repro_ch4", reproduce_ee_parser, argv)


def reproduce_arm(argv=None) -> int:
    return parse_then_run("flexjoint_control.repro_ch5", reproduce_arm_parser, argv)


def repro_ch6(argv=None) -> int:
    return parse_then_run("flexjoint_control.repro_ch6", repro_ch6_parser, argv)


def repro_ch7(argv=None) -> int:
    return parse_then_run("flexjoint_control.repro_ch7", repro_ch7_parser, argv)


def controller_node(args=None) -> None:
    node_main(NODES["controller_node"], args)
