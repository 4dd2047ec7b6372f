"""Estimator tests: make the local helper module (_est_synth) importable whatever the
pytest import mode or package layout."""
import os
import sys

_here = os.path.dirname(os.path.abspath(__file__))
if _here not in sys.path:
    sys.path.insert(0, _here)


import pytest  # noqa: E402


@pytest.fixture(scope="session")
def closed_loop_data():
    """A closed-loop record no other test or the reproduction uses (see _closed_loop.py)."""
    from _closed_loop import simulate
    return simulate()
