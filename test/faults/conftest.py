"""Fault catalogue (docs/faults.md): every row of issues 11/12 as a test, bounded runtime.

Isolation as in test/graph: one fresh ROS_DOMAIN_ID per session, discovery on localhost only,
every process killed at the end. In-process nodes get their own rclpy context on that domain.
"""
import os
import random
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "graph"))   # probe.Probe


@pytest.fixture(scope="session", autouse=True)
def ros_isolation():
    old = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    os.environ["ROS_DOMAIN_ID"] = str(random.Random(os.getpid() + 7).randint(101, 199))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    yield int(os.environ["ROS_DOMAIN_ID"])
    for k, v in old.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v
