"""The node executables of flexjoint_sim: `--help` is answered from the node module's docstring
without importing the module (rclpy, numpy, Pinocchio); otherwise its main() runs (issue 19).
"""
from __future__ import annotations

from .cliutil import node_main

# executable -> the module whose main() starts the node (test/launch holds it to NODE_CLASSES)
NODES = {"plant_node": "flexjoint_sim.plant_node", "arm_trajectory": "flexjoint_sim.arm_trajectory_node"}


def plant_node(args=None) -> None:
    node_main(NODES["plant_node"], args)


def arm_trajectory(args=None) -> None:
    node_main(NODES["arm_trajectory"], args)
