"""Fault catalogue (docs/faults.md): every row of issues 11/12 as a test, bounded runtime.

Isolation as in test/graph: one fresh ROS_DOMAIN_ID per session, discovery on localhost only,
every process killed at the end. In-process nodes get their own rclpy context on that domain.
"""
import sys
from pathlib import Path

import pytest

from _ros_isolation import private_ros_domain

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "graph"))   # probe.Probe


@pytest.fixture(scope="session", autouse=True)
def ros_isolation():
    yield from private_ros_domain(7, 60, 79)
