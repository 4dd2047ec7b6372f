"""Identification tests: short excitation runs on the single-joint twin, shared per module.

The in-process nodes of test_identified_yaml.py get their own ROS domain (DESIGN.md isolation).
"""
import os
import random

import pytest


@pytest.fixture(scope="session", autouse=True)
def ros_isolation():
    old = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    os.environ["ROS_DOMAIN_ID"] = str(random.Random(os.getpid() + 20).randint(101, 199))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    yield
    for k, v in old.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.fixture(scope="session")
def rs():
    from flexjoint_sim.ident import procedure as P
    return P.robot_setup("single_joint")


@pytest.fixture(scope="session")
def chirp_rec(rs):
    """A 12 s chirp 0.5 -> 50 Hz on the twin (the seed's is 50 s; long enough for the checks)."""
    from flexjoint_ilc.ident_runs import run_single_joint
    from flexjoint_sim.ident import procedure as P
    return run_single_joint(P.frf_plan(rs, "joint1", duration=12.0), seed=3)
