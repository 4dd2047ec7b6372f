"""Isolation (DESIGN.md, issue 10 item 5): a campaign's private_domain() skips a domain on which
another process runs nodes, and refuses, naming them, when every candidate is busy; the test
folders' own domains stay in 1..101, where the DDS ports sit below Linux's ephemeral range."""
import os

import pytest

from _ros_isolation import pick_domain
from flexjoint_ilc.launch import domain_participants, private_domain

from probe import Probe

pytestmark = pytest.mark.graph

LISTEN_S = 3.0           # discovery on localhost takes milliseconds; the margin is for a loaded machine


def test_private_domain_skips_a_busy_domain_and_refuses_when_all_are(monkeypatch):
    busy = int(os.environ["ROS_DOMAIN_ID"])          # the session's domain, with our foreign node on it
    probe = Probe("foreign_graph_node")
    try:
        free = next(d for d in range(20, 60) if d != busy and not domain_participants(d, 0.5))
        monkeypatch.delenv("ROS_DOMAIN_ID")          # private_domain() would skip the caller's own domain
        others = set(range(1, 102)) - {busy, free}
        assert private_domain(tries=2, listen_s=LISTEN_S, avoid=others) == free
        with pytest.raises(RuntimeError, match=rf"{busy}: .*foreign_graph_node"):
            private_domain(tries=1, listen_s=LISTEN_S, avoid=others | {free})
    finally:
        probe.close()


def test_test_domains_stay_below_the_ephemeral_ports():
    with pytest.raises(ValueError, match="1..101"):
        pick_domain(0, 102, 199)
    assert 20 <= int(os.environ["ROS_DOMAIN_ID"]) <= 59           # test/graph/conftest.py's range
