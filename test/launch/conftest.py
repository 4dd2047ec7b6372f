"""Launch-file, params-file and shutdown tests build or start real nodes: a private ROS domain
for the session, discovery limited to localhost (DESIGN.md, isolation)."""
import pytest

from _ros_isolation import private_ros_domain


@pytest.fixture(scope="session", autouse=True)
def ros_isolation():
    yield from private_ros_domain(18, 80, 89)
