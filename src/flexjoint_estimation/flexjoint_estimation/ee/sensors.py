"""Position sensors of spec 03 §3.7: fictitious 3-D vision, PSD with one marker, PSD with two
markers (triangulation, §3.7.3). The PSD measures two world axes (X-Z when it looks along y);
the filter needs 3-D, so the unmeasured axis gets the fictitious home value with the variance of
the first measured axis (§3.7.2)."""
from __future__ import annotations

import numpy as np

__all__ = ["PSD_AXES", "psd_point", "psd_covariance", "triangulate_two_markers"]

# measured world axes per viewing axis (the plant's sensors.psd.view_axis)
PSD_AXES = {"x": (1, 2), "y": (0, 2), "z": (0, 1)}


def psd_point(xz, fictitious: float, view_axis: str = "y") -> np.ndarray:
    """(..., 2) measured PSD coordinates -> (..., 3) position with the fictitious viewing axis."""
    xz = np.asarray(xz, float)
    a, b = PSD_AXES[view_axis]
    out = np.empty(xz.shape[:-1] + (3,))
    out[..., a], out[..., b] = xz[..., 0], xz[..., 1]
    out[..., 3 - a - b] = fictitious
    return out


def psd_covariance(var_a: float, var_b: float, view_axis: str = "y") -> np.ndarray:
    """V = diag with the fictitious axis' variance = the first measured axis' (§3.7.2, Table 4.2)."""
    a, b = PSD_AXES[view_axis]
    d = np.empty(3)
    d[a], d[b], d[3 - a - b] = var_a, var_b, var_a
    return np.diag(d)


def triangulate_two_markers(m1, m2, d1, d2, R0, fictitious: float, view_axis: str = "y"):
    """TCP from two PSD markers (spec §3.7.3, R10): rotation about the viewing axis only.

    m1, m2 (..., 2): measured marker coordinates on the two PSD axes; d1, d2: marker offsets from
    the TCP in body axes; R0: the reference (home) orientation, R = R_view(beta) R0. Returns
    (p (..., 3) with the fictitious viewing axis, beta (...))."""
    a, b = PSD_AXES[view_axis]
    e1, e2 = np.asarray(R0, float) @ np.asarray(d1, float), np.asarray(R0, float) @ np.asarray(d2, float)
    m1, m2 = np.asarray(m1, float), np.asarray(m2, float)
    dm = m2 - m1
    de = (e2 - e1)[[a, b]]
    # in (a, b) coordinates the rotation about the viewing axis is a planar rotation by -beta for
    # the y axis (R_y maps (x, z) -> (x c + z s, -x s + z c)); +beta for x and z
    sign = -1.0 if view_axis == "y" else 1.0
    ang = np.arctan2(dm[..., 1], dm[..., 0]) - np.arctan2(de[1], de[0])
    beta = np.angle(np.exp(1j * sign * ang))                # wrap to (-pi, pi]
    c, s = np.cos(sign * beta), np.sin(sign * beta)
    rot = lambda e: np.stack([c * e[a] - s * e[b], s * e[a] + c * e[b]], axis=-1)  # noqa: E731
    tcp = 0.5 * ((m1 - rot(e1)) + (m2 - rot(e2)))
    return psd_point(tcp, fictitious, view_axis), beta
