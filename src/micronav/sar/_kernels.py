"""numba kernels of the SAR simulator (docs/sar.md): cubic Hermite interpolation, echo
simulation and time-domain back-projection. Thin wrappers in :mod:`micronav.sar.focus`."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Taylor coefficients of cos and sin on [-pi, pi] to x^18 / x^19: truncation below
# pi^20 / 20! = 3.6e-9 (cos) and pi^21 / 21! = 4.4e-10 (sin), i.e. phase errors of nrad.
_C = np.array([(-1.0) ** n / math.factorial(2 * n) for n in range(10)])
_S = np.array([(-1.0) ** n / math.factorial(2 * n + 1) for n in range(10)])
C0, C1, C2, C3, C4, C5, C6, C7, C8, C9 = (float(c) for c in _C)
S0, S1, S2, S3, S4, S5, S6, S7, S8, S9 = (float(s) for s in _S)
TWO_PI = 2.0 * math.pi


@njit(cache=True, inline="always")
def cis_turns(turns):
    """(cos, sin) of 2 pi turns: exact range reduction to [-1/2, 1/2] turn, then the
    polynomials above (no libm call, so the pixel loop vectorises)."""
    f = turns - math.floor(turns + 0.5)
    x = TWO_PI * f
    x2 = x * x
    c = C9
    c = c * x2 + C8
    c = c * x2 + C7
    c = c * x2 + C6
    c = c * x2 + C5
    c = c * x2 + C4
    c = c * x2 + C3
    c = c * x2 + C2
    c = c * x2 + C1
    c = c * x2 + C0
    s = S9
    s = s * x2 + S8
    s = s * x2 + S7
    s = s * x2 + S6
    s = s * x2 + S5
    s = s * x2 + S4
    s = s * x2 + S3
    s = s * x2 + S2
    s = s * x2 + S1
    s = s * x2 + S0
    return c, s * x


@njit(cache=True)
def hermite(t_nav, pos, vel, t_out, pos_out, vel_out):
    """Cubic Hermite interpolation of positions with their velocities (docs/sar.md, eq. S1)
    and its derivative; t_nav increasing, t_out inside [t_nav[0], t_nav[-1]]."""
    n = t_nav.shape[0]
    for m in range(t_out.shape[0]):
        t = t_out[m]
        k = np.searchsorted(t_nav, t) - 1
        if k < 0:
            k = 0
        if k > n - 2:
            k = n - 2
        h = t_nav[k + 1] - t_nav[k]
        s = (t - t_nav[k]) / h
        s2 = s * s
        s3 = s2 * s
        h00 = 2.0 * s3 - 3.0 * s2 + 1.0
        h10 = s3 - 2.0 * s2 + s
        h01 = -2.0 * s3 + 3.0 * s2
        h11 = s3 - s2
        d00 = (6.0 * s2 - 6.0 * s) / h
        d10 = 3.0 * s2 - 4.0 * s + 1.0
        d11 = 3.0 * s2 - 2.0 * s
        for i in range(3):
            p0, p1, v0, v1 = pos[k, i], pos[k + 1, i], vel[k, i], vel[k + 1, i]
            pos_out[m, i] = h00 * p0 + h10 * h * v0 + h01 * p1 + h11 * h * v1
            vel_out[m, i] = d00 * (p0 - p1) + d10 * v0 + d11 * v1


@njit(cache=True)
def simulate_echo(apc, target, half_window, dr, inv_cell, a0, a1, two_over_lambda, r0_out, re_out, im_out):
    """Range-compressed echoes of one point target (eq. S2): per pulse p the samples
    ``h((r_n - R_p) / cell) exp(-j 4 pi R_p / lambda)`` on absolute range bins
    ``r_n = (n0_p + n) dr`` starting ``half_window`` before the target's range R_p."""
    nr = re_out.shape[1]
    for p in range(apc.shape[0]):
        d0, d1, d2 = apc[p, 0] - target[0], apc[p, 1] - target[1], apc[p, 2] - target[2]
        R = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        r0 = math.floor((R - half_window) / dr) * dr
        r0_out[p] = r0
        c, s = cis_turns(-R * two_over_lambda)
        for n in range(nr):
            x = (r0 + n * dr - R) * inv_cell
            if abs(x) < 1e-12:
                h = 1.0
            else:
                sp = math.sin(math.pi * x)
                # sinc(x) and sinc(x -/+ 1) = -sin(pi x) / (pi (x -/+ 1)); eq. W2 over a0
                h = sp / (math.pi * x)
                if a1 != 0.0:
                    if abs(abs(x) - 1.0) < 1e-12:
                        h = (a0 * h + a1) / a0
                    else:
                        h = (a0 * h - a1 * sp / math.pi * (1.0 / (x - 1.0) + 1.0 / (x + 1.0))) / a0
            re_out[p, n] = h * c
            im_out[p, n] = h * s


@njit(cache=True, fastmath={"contract"})
def backproject(apc, weights, r0, inv_dr, echo_re, echo_im, two_over_lambda, px, py, pz, out_re, out_im):
    """Time-domain back-projection (eq. S3): ``I(x) = sum_p w_p s_p(R_p(x)) exp(+j 4 pi R_p(x) / lambda)``
    with ``s_p`` linearly interpolated between range bins. Pulses outer, pixels inner, in
    two passes per pulse: ranges and phasors (vectorised: no libm call, no gather), then
    the interpolation and the sum (gathers); ~2x faster than one fused loop."""
    npix = px.shape[0]
    nr = echo_re.shape[1]
    top = nr - 1.000001
    fidx = np.empty(npix)
    cc = np.empty(npix)
    ss = np.empty(npix)
    for p in range(apc.shape[0]):
        ax, ay, az = apc[p, 0], apc[p, 1], apc[p, 2]
        w = weights[p]
        rp = r0[p]
        ere = echo_re[p]
        eim = echo_im[p]
        for i in range(npix):
            dx, dy, dz = px[i] - ax, py[i] - ay, pz[i] - az
            R = math.sqrt(dx * dx + dy * dy + dz * dz)
            fidx[i] = (R - rp) * inv_dr
            c, s = cis_turns(R * two_over_lambda)
            cc[i] = c
            ss[i] = s
        for i in range(npix):
            idx = fidx[i]
            inside = w if (idx >= 0.0) and (idx <= top) else 0.0  # outside the stored bins: no echo
            idx = min(max(idx, 0.0), top)
            k = int(idx)
            f = idx - k
            sr = ere[k] + f * (ere[k + 1] - ere[k])
            si = eim[k] + f * (eim[k + 1] - eim[k])
            c = cc[i] * inside
            s = ss[i] * inside
            out_re[i] += sr * c - si * s
            out_im[i] += sr * s + si * c
