"""Small geometry kernels of the main filter: the rotation vector applied on the left of a
DCM and one ECEF point to geodetic coordinates."""

from __future__ import annotations

import numpy as np
from numba import njit

from micronav.core import earth as _earth

_WGS_A, _WGS_B, _WGS_E2 = _earth.A, _earth.B, _earth.E2


@njit(cache=True)
def _rotvec_left_kernel(v, C, out):
    th2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    th = np.sqrt(th2)
    if th < 1e-8:
        a = 1.0 - th2 / 6.0
        b = 0.5 - th2 / 24.0
    else:
        a = np.sin(th) / th
        b = (1.0 - np.cos(th)) / th2
    K = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    E = np.eye(3) + a * K + b * (K @ K)
    for i in range(3):
        for j in range(3):
            out[i, j] = E[i, 0] * C[0, j] + E[i, 1] * C[1, j] + E[i, 2] * C[2, j]


def rotate_left(rotvec, C):
    """``exp([rotvec x]) @ C`` (Rodrigues; numba kernel; twin:
    ``micronav.core.rotations.rotvec_to_dcm(rotvec) @ C``)."""
    out = np.empty((3, 3))
    _rotvec_left_kernel(np.asarray(rotvec, dtype=float), np.ascontiguousarray(C, dtype=float), out)
    return out


@njit(cache=True)
def _geodetic_kernel(pos, a, b, e2, out):
    x, y, z = pos[0], pos[1], pos[2]
    lon = np.arctan2(y, x)
    p = np.hypot(x, y)
    ep2 = (a * a - b * b) / (b * b)
    beta = np.arctan2(z * a, p * b)
    lat = np.arctan2(z + ep2 * b * np.sin(beta) ** 3, p - e2 * a * np.cos(beta) ** 3)
    for _ in range(3):
        n = a / np.sqrt(1.0 - e2 * np.sin(lat) ** 2)
        cl = abs(np.cos(lat))
        if cl > 1e-3:
            h = p / max(cl, 1e-300) - n
        else:
            h = abs(z) / max(abs(np.sin(lat)), 1e-300) - n * (1.0 - e2)
        lat = np.arctan2(z, p * (1.0 - e2 * n / (n + h)))
    cl, sl = np.cos(lat), np.sin(lat)
    out[0] = lat
    out[1] = lon
    out[2] = p * cl + z * sl - a * np.sqrt(1.0 - e2 * sl * sl)


def ecef_to_geodetic(pos_e):
    """(lat, lon, h) of one ECEF point (numba twin of
    :func:`micronav.core.earth.ecef_to_geodetic`)."""
    out = np.empty(3)
    _geodetic_kernel(np.asarray(pos_e, dtype=float), _WGS_A, _WGS_B, _WGS_E2, out)
    return float(out[0]), float(out[1]), float(out[2])

