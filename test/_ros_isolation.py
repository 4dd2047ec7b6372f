"""The one private-ROS-domain fixture body of the test folders that start nodes (DESIGN.md,
isolation): a random ROS_DOMAIN_ID in [lo, hi] for the session, discovery on localhost only,
the environment restored afterwards."""
import os
import random


def private_ros_domain(seed_offset: int, lo: int, hi: int, check=None):
    """Generator for a session fixture: sets the domain, runs ``check()`` if given, yields the id."""
    old = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    os.environ["ROS_DOMAIN_ID"] = str(random.Random(os.getpid() + seed_offset).randint(lo, hi))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    try:
        if check is not None:
            check()
        yield int(os.environ["ROS_DOMAIN_ID"])
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
