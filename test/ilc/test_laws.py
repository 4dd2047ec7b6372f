"""Zero-phase Q filter and reference-update law (seed ch. 8, spec 06 §2.3, §3)."""
import numpy as np
import pytest
from scipy import signal

from flexjoint_ilc.laws import QFilterConfig, q_filter, reference_update

Ts = 1e-3


def test_q_is_zero_phase_with_squared_butterworth_gain():
    q = QFilterConfig(30.0, 2)
    t = np.arange(0, 4, Ts)
    for f in (2.0, 30.0):
        x = np.sin(2 * np.pi * f * t)
        y = q_filter(x, q, Ts)
        sel = slice(1000, 3000)
        gain = np.dot(y[sel], x[sel]) / np.dot(x[sel], x[sel])
        quad = np.dot(y[sel], np.cos(2 * np.pi * f * t[sel])) / np.dot(x[sel], x[sel])
        expect = q.magnitude(np.array([2 * np.pi * f]), Ts)[0]
        assert gain == pytest.approx(expect, rel=1e-3)
        assert abs(quad) < 1e-3           # no phase shift
    assert q.magnitude(np.array([2 * np.pi * 30.0]), Ts)[0] == pytest.approx(0.5, rel=1e-6)  # |Q1|^2 at cut-off


def test_reference_update_converges_on_a_static_map():
    """rho_{k+1} = Q(rho_k + e_k) with y = rho + d (plan offset maps one-to-one to output) removes
    the low-frequency part of a repetitive disturbance d; the high-frequency part stays."""
    t = np.arange(0, 4, Ts)
    d = 1e-4 * np.sin(2 * np.pi * 1.0 * t) + 1e-5 * np.sin(2 * np.pi * 150 * t)
    q = QFilterConfig()
    rho = np.zeros_like(t)
    for _ in range(30):
        e = -(rho + d)               # desired 0, output rho + d
        rho = reference_update(rho, e, q, Ts)
    resid = -(rho + d)
    low = signal.filtfilt(*signal.butter(2, 10, fs=1 / Ts), resid)
    assert np.max(np.abs(low[200:-200])) < 2e-6
    assert np.std(resid) > 0.5e-5   # the 150 Hz part is not learned (Q rolls it off)


def test_bad_cutoff_rejected():
    with pytest.raises(ValueError):
        QFilterConfig(600.0).coeffs(Ts)
