"""Shared fixtures for the FANUC M-16iB/20 model tests (spec01 §5-§7, §9 V17-V28)."""
import pytest

from flexjoint_sim import fanuc


@pytest.fixture(scope="session")
def cfg():
    return fanuc.load_config()


@pytest.fixture(scope="session")
def robot(cfg):
    return fanuc.FanucRobot(cfg)
