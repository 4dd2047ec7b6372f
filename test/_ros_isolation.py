"""The one private-ROS-domain fixture body of the test folders that start nodes (DESIGN.md,
isolation): a free ROS_DOMAIN_ID in [lo, hi] for the session, discovery on localhost only,
the environment restored afterwards.

Each folder draws from its own range inside 1..101, which keeps the DDS ports (7400 + 250 d + ...)
below Linux's ephemeral range (32768-): graph 20-59, faults 60-79, launch 80-89, ident 90-99;
campaigns and benches probe 1..101 (flexjoint_ilc.launch.private_domain). A candidate on which
another process on this host runs nodes (a second clone's tests, a user's graph) is skipped."""
import os
import random

SAFE = range(1, 102)


def pick_domain(seed_offset: int, lo: int, hi: int, tries: int = 4, listen_s: float = 0.5) -> int:
    """A domain in [lo, hi] with no foreign node on it (probed), drawn by pid: two sessions at once
    pick different ones; raises RuntimeError naming the busy candidates."""
    if not (lo in SAFE and hi in SAFE and lo <= hi):
        raise ValueError(f"test domain range {lo}..{hi} must lie in 1..101 (DDS ports below the ephemeral range)")
    from flexjoint_ilc.launch import domain_participants
    rng = random.Random(os.getpid() + seed_offset)
    busy = {}
    for d in rng.sample(range(lo, hi + 1), min(tries, hi - lo + 1)):
        names = domain_participants(d, listen_s)
        if not names:
            return d
        busy[d] = names
    raise RuntimeError("no free ROS domain for the tests; busy: "
                       + "; ".join(f"{d}: {', '.join(n)}" for d, n in busy.items()))


def private_ros_domain(seed_offset: int, lo: int, hi: int, check=None):
    """Generator for a session fixture: sets the domain, runs ``check()`` if given, yields the id."""
    old = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    try:
        if check is not None:
            check()
        os.environ["ROS_DOMAIN_ID"] = str(pick_domain(seed_offset, lo, hi))
        yield int(os.environ["ROS_DOMAIN_ID"])
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
