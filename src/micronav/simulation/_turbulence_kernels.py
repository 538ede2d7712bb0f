"""numba kernel of the turbulent flight's position integrator (docs/world.md, ``world.turbulence``).

:meth:`micronav.simulation.trajectory._Position._rhs_turbulent` in one compiled call: the
flight plan's channels (``simulation._kernels._channel``), plus the turbulence's speed, track
and flight-path perturbations ``Re sum_j A_j exp(i w_j t)`` (``turbulence.Turbulence``), into
the geodetic rates (``core._kernels.geodetic_rates_one``). Kept in its own module so that the
turbulence model's module carries no kernel (an edit of a kernel module recompiles every
kernel: ``micronav._numba_cache``).
"""

from __future__ import annotations

import math

from numba import njit

from micronav.core._kernels import geodetic_rates_one
from micronav.simulation._kernels import _channel


@njit(cache=True)
def turbulent_geodetic_rates(tau, y, ch_t0, ch_tr, ch_th, ch_p, ch_before, ch_x0, ch_n, y0, omega, a_re, a_im,
                             g_on, g_off, g_ref, g_lre, g_lim, g_re, g_im):
    """(lat_dot, lon_dot, h_dot) at plan time ``tau`` of the deviation ``y`` from ``y0``: the
    channels plus the perturbations of ``omega`` (N,), ``a_re``/``a_im`` (N, 3) (speed, track,
    flight-path angle), plus the discrete gusts' terms ``Re A exp(lam (tau - t_ref))`` on
    ``[g_on, g_off)`` (K,) (``gusts.Gusts``; K = 0: none)."""
    V, _, _ = _channel(ch_t0[0], ch_tr[0], ch_th[0], ch_p[0], ch_before[0], ch_x0[0], ch_n[0], tau)
    chi, _, _ = _channel(ch_t0[1], ch_tr[1], ch_th[1], ch_p[1], ch_before[1], ch_x0[1], ch_n[1], tau)
    fpa, _, _ = _channel(ch_t0[2], ch_tr[2], ch_th[2], ch_p[2], ch_before[2], ch_x0[2], ch_n[2], tau)
    d0 = 0.0
    d1 = 0.0
    d2 = 0.0
    for j in range(omega.shape[0]):
        ph = omega[j] * tau
        c = math.cos(ph)
        s = math.sin(ph)
        d0 += c * a_re[j, 0] - s * a_im[j, 0]
        d1 += c * a_re[j, 1] - s * a_im[j, 1]
        d2 += c * a_re[j, 2] - s * a_im[j, 2]
    for j in range(g_on.shape[0]):
        if g_on[j] <= tau < g_off[j]:
            dt = tau - g_ref[j]
            e = math.exp(g_lre[j] * dt)
            c = e * math.cos(g_lim[j] * dt)
            s = e * math.sin(g_lim[j] * dt)
            d0 += c * g_re[j, 0] - s * g_im[j, 0]
            d1 += c * g_re[j, 1] - s * g_im[j, 1]
            d2 += c * g_re[j, 2] - s * g_im[j, 2]
    V += d0
    chi += d1
    fpa += d2
    cf = math.cos(fpa)
    return geodetic_rates_one(y0[0] + y[0], y0[2] + y[2], V * cf * math.cos(chi), V * math.sin(fpa),
                              V * cf * math.sin(chi))
