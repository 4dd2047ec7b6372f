"""Graph tests start the installed nodes as separate processes over DDS.

Isolation (DESIGN.md): one fresh ROS_DOMAIN_ID per test session, discovery limited to localhost,
every process killed at the end (flexjoint_ilc.launch.Graph kills process groups).
"""

import pytest

from _ros_isolation import private_ros_domain

from flexjoint_ilc.launch import find_install


def _built():
    try:
        find_install()
    except FileNotFoundError as e:
        pytest.fail(f"{e} (make test builds the workspace first)")


@pytest.fixture(scope="session", autouse=True)
def ros_isolation():
    yield from private_ros_domain(0, 20, 59, check=_built)
