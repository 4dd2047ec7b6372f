"""Graph tests start the installed nodes as separate processes over DDS.

Isolation (DESIGN.md): one fresh ROS_DOMAIN_ID per test session, discovery limited to localhost,
every process killed at the end (flexjoint_ilc.launch.Graph kills process groups).
"""
import os
import random

import pytest

from flexjoint_ilc.launch import find_install


@pytest.fixture(scope="session", autouse=True)
def ros_isolation():
    old = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    os.environ["ROS_DOMAIN_ID"] = str(random.Random(os.getpid()).randint(20, 99))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    try:
        find_install()
    except FileNotFoundError as e:
        pytest.fail(f"{e} (make test builds the workspace first)")
    yield int(os.environ["ROS_DOMAIN_ID"])
    for k, v in old.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v
