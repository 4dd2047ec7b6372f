"""Identification tests: short excitation runs on the single-joint twin, shared per module.

The in-process nodes of test_identified_yaml.py get their own ROS domain (DESIGN.md isolation).
"""
import pytest

from _ros_isolation import private_ros_domain


@pytest.fixture(scope="session", autouse=True)
def ros_isolation():
    yield from private_ros_domain(20, 90, 99)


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
