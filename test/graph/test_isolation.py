"""Isolation (DESIGN.md, issue 10 item 5): a campaign's private_domain() skips a domain on which
another process runs nodes, and refuses, naming them, when every candidate is busy; the test
folders' own domains stay in 1..101, where the DDS ports sit below Linux's ephemeral range."""
import os
import random

import pytest

from _ros_isolation import pick_domain
from flexjoint_ilc.launch import private_domain

from probe import Probe

pytestmark = pytest.mark.graph

LISTEN_S = 5.0           # discovery on localhost takes milliseconds; the margin is for a loaded machine


def test_private_domain_skips_a_busy_domain_and_refuses_when_all_are(monkeypatch):
    busy = int(os.environ["ROS_DOMAIN_ID"])          # the session's domain, with our foreign node on it
    probe = Probe("foreign_graph_node")
    try:
        monkeypatch.delenv("ROS_DOMAIN_ID")          # private_domain() would skip the caller's own domain
        # the busy domain is probed first, then domains no test folder draws from (1..19: campaigns,
        # benches, which probe too); other sessions on this host may hold some of them
        spare = [d for d in range(1, 20) if d != busy]
        cands = [busy] + spare
        monkeypatch.setattr(random.Random, "sample", lambda self, pop, k: [d for d in cands if d in pop][:k])
        others = set(range(1, 102)) - set(cands)
        try:
            got = private_domain(tries=len(cands), listen_s=LISTEN_S, avoid=others)
            assert got != busy and got in spare
        except RuntimeError as e:                    # every spare busy too: then busy must be named
            assert f"{busy}: " in str(e) and "foreign_graph_node" in str(e), str(e)
        with pytest.raises(RuntimeError, match=rf"{busy}: .*foreign_graph_node"):
            private_domain(tries=1, listen_s=LISTEN_S, avoid=set(range(1, 102)) - {busy})
    finally:
        probe.close()


def test_test_domains_stay_below_the_ephemeral_ports():
    with pytest.raises(ValueError, match="1..101"):
        pick_domain(0, 102, 199)
    assert 20 <= int(os.environ["ROS_DOMAIN_ID"]) <= 59           # test/graph/conftest.py's range
