"""Shared fixtures of the ch. 4 (MD-KKF) tests."""
import os
import sys

import pytest

_here = os.path.dirname(os.path.abspath(__file__))
if _here not in sys.path:
    sys.path.insert(0, _here)

from _ee_synth import short_p2p  # noqa: E402

from flexjoint_estimation.ee.kinematic import from_tcp_path  # noqa: E402
from flexjoint_estimation.ee.model import EESettings  # noqa: E402


@pytest.fixture(scope="session")
def settings():
    return EESettings()          # spec §8.4: r = [0.10, 0, 0.15], g = -9.81 z, Table 4.1 / V (a)


@pytest.fixture(scope="session")
def p2p_traj():
    return from_tcp_path(short_p2p())
