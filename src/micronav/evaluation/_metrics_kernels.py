"""Private numba kernel of :func:`micronav.evaluation.metrics.session_errors`: the same
operations as its numpy lines (kept as the oracle in tests/reference/evaluation.py),
equal bit for bit (products as numpy's matmul forms them, :mod:`micronav._numba`;
``np.gradient``'s non-uniform or uniform second-order formula)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from micronav._numba import dot3_fma


@njit(cache=True)
def gradient_axis0(f, t, out):
    """``np.gradient(f, t, axis=0)`` (edge_order 1) for (N, 3) ``f`` and (N,) ``t``, N >= 2."""
    n = f.shape[0]
    dx = np.empty(n - 1)
    for k in range(n - 1):
        dx[k] = t[k + 1] - t[k]
    uniform = True
    for k in range(1, n - 1):
        if dx[k] != dx[0]:
            uniform = False
            break
    for k in range(1, n - 1):
        if uniform:
            for i in range(3):
                out[k, i] = (f[k + 1, i] - f[k - 1, i]) / (2.0 * dx[0])
        else:
            dx1, dx2 = dx[k - 1], dx[k]
            a = -dx2 / (dx1 * (dx1 + dx2))
            b = (dx2 - dx1) / (dx1 * dx2)
            c = dx1 / (dx2 * (dx1 + dx2))
            for i in range(3):
                out[k, i] = a * f[k - 1, i] + b * f[k, i] + c * f[k + 1, i]
    for i in range(3):
        out[0, i] = (f[1, i] - f[0, i]) / dx[0]
        out[n - 1, i] = (f[n - 1, i] - f[n - 2, i]) / dx[n - 2]


@njit(cache=True)
def session_errors(t, C, pos_apc_ksk, vel_apc_ksk, true_pos_e, true_vel_e, true_C_e_b, scene_e,
                   dpos, dpos_los, dvel, dacc, C_true_ksk_b):
    """Everything of metrics.session_errors but the attitude log: the displacement, LOS,
    velocity and acceleration errors, and C_ksk_e @ true_C_e_b (for the attitude error)."""
    n = t.shape[0]
    p0 = true_pos_e[0]
    q0 = pos_apc_ksk[0]
    for k in range(n):
        d0, d1, d2 = true_pos_e[k, 0] - p0[0], true_pos_e[k, 1] - p0[1], true_pos_e[k, 2] - p0[2]
        l0, l1, l2 = scene_e[0] - true_pos_e[k, 0], scene_e[1] - true_pos_e[k, 1], scene_e[2] - true_pos_e[k, 2]
        nrm = math.sqrt(l0 * l0 + l1 * l1 + l2 * l2)
        u0, u1, u2 = l0 / nrm, l1 / nrm, l2 / nrm
        s = 0.0
        for i in range(3):
            true_disp = dot3_fma(d0, d1, d2, C[i, 0], C[i, 1], C[i, 2])
            dp = (pos_apc_ksk[k, i] - q0[i]) - true_disp
            dpos[k, i] = dp
            los = dot3_fma(u0, u1, u2, C[i, 0], C[i, 1], C[i, 2])
            s = s + dp * los if i else dp * los
            dvel[k, i] = vel_apc_ksk[k, i] - dot3_fma(true_vel_e[k, 0], true_vel_e[k, 1], true_vel_e[k, 2],
                                                       C[i, 0], C[i, 1], C[i, 2])
            for j in range(3):
                C_true_ksk_b[k, i, j] = dot3_fma(C[i, 0], C[i, 1], C[i, 2], true_C_e_b[k, 0, j],
                                                 true_C_e_b[k, 1, j], true_C_e_b[k, 2, j])
        dpos_los[k] = s
    gradient_axis0(dvel, t, dacc)
