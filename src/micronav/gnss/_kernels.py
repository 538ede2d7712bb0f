"""Private numba kernels of the broadcast ephemeris (:mod:`micronav.gnss.ephemeris`).

Each kernel repeats, operation for operation, the numpy code it replaces (the oracles of
tests/reference/gnss.py, which use :func:`~micronav.gnss.ephemeris.kepler_state`), so the
results can agree bit for bit on one machine (:mod:`micronav._numba`: no fused multiply-adds, ``sin``, ``cos`` and ``sqrt``
of libm and numpy agree). ``arctan2`` and ``x ** 3`` differ between numpy (SVML) and libm,
so the true anomaly's ``arctan2`` is a numpy call between the two passes of the evaluation
and ``sqrt(mu / a ** 3)`` is formed by numpy once per ephemeris row.

Kepler's equation: the reference takes 12 Newton steps from ``E = M``. The iteration is a
deterministic map ``E -> f(E)`` of the floating-point number, so once an iterate repeats the
one before it (a fixed point) or the one two steps back (a 2-cycle, rounding noise) every
later iterate is known: the kernel stops there and takes the 12th iterate from the cycle, the
same number, after ~4 steps instead of 12 (GPS orbits, e ~ 0.01).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_SECONDS_PER_WEEK = 604800.0
_N_KEPLER = 12


@njit(cache=True)
def select(prn, w, sow, prn_start, prn_count, rows_flat, rank_flat, toe_week, toe, half_fit, latest, out):
    """BroadcastEphemeris.select for flat queries ``prn``, ``w`` (int week), ``sow`` (s):
    ``out`` the row of the set used, -1 where none. The PRN's healthy rows are
    ``rows_flat[prn_start[prn]:prn_start[prn] + prn_count[prn]]`` (ascending), ``rank_flat``
    their rank for the ``latest`` policy (toe, transmission time, IODE)."""
    n_tab = prn_start.shape[0]
    for q in range(prn.shape[0]):
        pq = prn[q]
        out[q] = -1
        if pq < 0 or pq >= n_tab:
            continue
        st = prn_start[pq]
        best = -1
        best_rank = -1
        best_abs = np.inf
        for j in range(prn_count[pq]):
            r = rows_flat[st + j]
            dt = float(w[q] - toe_week[r]) * _SECONDS_PER_WEEK + (sow[q] - toe[r])
            if abs(dt) <= half_fit[r] + 1e-6:
                if latest:
                    if rank_flat[st + j] > best_rank:
                        best_rank = rank_flat[st + j]
                        best = r
                elif best < 0 or abs(dt) < best_abs:
                    best_abs = abs(dt)
                    best = r
        out[q] = best


@njit(cache=True, inline="always")
def _eccentric_anomaly(m, e):
    """The 12th Newton iterate of ``E - e sin E = M`` from ``E = M`` (ephemeris._eccentric_anomaly)
    and its sine and cosine, stopping at a fixed point or a 2-cycle of the iteration."""
    x = m
    xp = m
    s_x = 0.0
    c_x = 0.0
    for it in range(_N_KEPLER):
        s_x = math.sin(x)
        c_x = math.cos(x)
        xn = x - (x - e * s_x - m) / (1.0 - e * c_x)
        if xn == x and xn != 0.0:
            return x, s_x, c_x  # fixed point: every later iterate is x (sin, cos are of x)
        if it >= 1 and xn == xp and xn != 0.0:
            # 2-cycle: x_{it+1} = x_{it-1}; iterates alternate xn, x, xn, ...
            if (_N_KEPLER - (it + 1)) % 2 == 0:
                return xn, math.sin(xn), math.cos(xn)
            return x, s_x, c_x
        xp = x
        x = xn
    return x, math.sin(x), math.cos(x)


@njit(cache=True)
def kepler_pass1(idx, w, sow, toe_week, toe, m0, e, n_row, work, y_nu, x_nu):
    """First pass of BroadcastEphemeris.sat_state: ``tk``, Kepler's equation, and the two
    arguments of the true anomaly's ``arctan2`` (numpy's, between the passes). ``work``
    (Q, 4) keeps tk, E, sin E, cos E."""
    for q in range(idx.shape[0]):
        k = idx[q]
        if k < 0:
            work[q, 0] = work[q, 1] = work[q, 2] = work[q, 3] = 0.0
            y_nu[q] = 0.0
            x_nu[q] = 1.0
            continue
        tk = float(w[q] - toe_week[k]) * _SECONDS_PER_WEEK + (sow[q] - toe[k])
        ek = e[k]
        m = m0[k] + n_row[k] * tk
        ecc, sin_e, cos_e = _eccentric_anomaly(m, ek)
        sq = math.sqrt(1.0 - ek * ek)
        work[q, 0] = tk
        work[q, 1] = ecc
        work[q, 2] = sin_e
        work[q, 3] = cos_e
        y_nu[q] = sq * sin_e
        x_nu[q] = cos_e - ek


@njit(cache=True)
def kepler_pass2(idx, w, sow, work, nu, sqrt_a, e, n_row, omega, cus, cuc, crs, crc, cis, cic, i0, idot, omega0,
                 omega_dot, toe, toc_week, toc, af0, af1, af2, omega_e, f_rel, include_rel, pos, vel, clk, drift):
    """Second pass of BroadcastEphemeris.sat_state (ephemeris.kepler_state after the true
    anomaly, and the clock): NaN where ``idx`` is -1."""
    nan = np.nan
    for q in range(idx.shape[0]):
        if idx[q] < 0:
            for c in range(3):
                pos[q, c] = nan
                vel[q, c] = nan
            clk[q] = nan
            drift[q] = nan
            continue
        k = idx[q]
        tk = work[q, 0]
        sin_e = work[q, 2]
        cos_e = work[q, 3]
        sa = sqrt_a[k]
        a = sa * sa
        ek = e[k]
        n = n_row[k]
        one_m_ecos = 1.0 - ek * cos_e
        sq = math.sqrt(1.0 - ek * ek)
        phi = nu[q] + omega[k]
        s2 = math.sin(2.0 * phi)
        c2 = math.cos(2.0 * phi)
        du = cus[k] * s2 + cuc[k] * c2
        dr = crs[k] * s2 + crc[k] * c2
        di = cis[k] * s2 + cic[k] * c2
        u = phi + du
        r = a * one_m_ecos + dr
        inc = i0[k] + di + idot[k] * tk
        cu = math.cos(u)
        su = math.sin(u)
        x_orb = r * cu
        y_orb = r * su
        omega_k = omega0[k] + (omega_dot[k] - omega_e) * tk - omega_e * toe[k]
        so = math.sin(omega_k)
        co = math.cos(omega_k)
        si = math.sin(inc)
        ci = math.cos(inc)
        pos[q, 0] = x_orb * co - y_orb * ci * so
        pos[q, 1] = x_orb * so + y_orb * ci * co
        pos[q, 2] = y_orb * si
        e_dot = n / one_m_ecos
        nu_dot = e_dot * sq / one_m_ecos
        inc_dot = idot[k] + 2.0 * nu_dot * (cis[k] * c2 - cic[k] * s2)
        u_dot = nu_dot * (1.0 + 2.0 * (cus[k] * c2 - cuc[k] * s2))
        r_dot = a * ek * sin_e * e_dot + 2.0 * nu_dot * (crs[k] * c2 - crc[k] * s2)
        om_dot = omega_dot[k] - omega_e
        xo_dot = r_dot * cu - y_orb * u_dot
        yo_dot = r_dot * su + x_orb * u_dot
        vel[q, 0] = (-x_orb * om_dot * so + xo_dot * co - yo_dot * so * ci
                     - y_orb * (om_dot * co * ci - inc_dot * so * si))
        vel[q, 1] = (x_orb * om_dot * co + xo_dot * so + yo_dot * co * ci
                     - y_orb * (om_dot * so * ci + inc_dot * co * si))
        vel[q, 2] = yo_dot * si + y_orb * inc_dot * ci
        dtc = float(w[q] - toc_week[k]) * _SECONDS_PER_WEEK + (sow[q] - toc[k])
        ck = af0[k] + af1[k] * dtc + af2[k] * (dtc * dtc)
        dk = af1[k] + 2.0 * af2[k] * dtc
        if include_rel:
            fe = f_rel * ek * sa
            ck = ck + fe * sin_e
            dk = dk + fe * cos_e * e_dot
        clk[q] = ck
        drift[q] = dk
