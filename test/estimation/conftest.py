"""Estimator tests: make the local helper module (_est_synth) importable whatever the
pytest import mode or package layout."""
import os
import sys

_here = os.path.dirname(os.path.abspath(__file__))
if _here not in sys.path:
    sys.path.insert(0, _here)
