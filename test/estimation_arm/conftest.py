"""The arm estimator's passes are numba kernels (batch.kf_pass / rts_pass, arm.em, arm.stages); without
the optional numba they run as plain Python loops, far too slow for a unit suite (make test-jazzy-deps
did not finish test/estimation_arm in 28 min): they are skipped there, with the reason."""
import pytest

from flexjoint_estimation import batch


def pytest_collection_modifyitems(config, items):
    if batch.HAVE_NUMBA:
        return
    skip = pytest.mark.skip(reason="numba (optional extra) is not installed: the arm passes would run as Python loops")
    for item in items:
        if "estimation_arm" in str(item.path):
            item.add_marker(skip)
