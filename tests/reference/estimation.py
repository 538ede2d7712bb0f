"""Numpy oracles of the estimation kernels (issue 9, item 4): the code paths the compiled
kernels replaced, kept as test references (the tests compare to ``tests/_tolerance.py``
bounds or to tolerances in physical units, not bit identity).

Measurement rows (the models' row kernels in ``micronav.estimation.measurements``):
:func:`pseudorange_rows`, :func:`pseudorange_rate_rows`, :func:`altimeter_row`,
:func:`radar_los_row`.
"""

from __future__ import annotations

import math

import numpy as np

from micronav.core import earth
from micronav.core.units import C_LIGHT
from micronav.estimation.measurements.pseudorange import cross_rows, floor_scale, line_of_sight


# ----------------------------------------------------------------------------- measurement rows
def pseudorange_rows(model, nav, obs, k):
    """``(y, H, R, channel)`` of the usable pseudoranges of epoch ``k`` for a
    :class:`~micronav.estimation.measurements.pseudorange.PseudorangeModel` (H in its
    layout's columns)."""
    ch = np.flatnonzero(model.usable(obs, k))
    L = model.layout
    _, lever_e, rho, u = line_of_sight(nav, model.lever_b, obs.sat_pos_e[k, ch])
    h = rho + nav.clock_bias_m - C_LIGHT * obs.sat_clk_s[k, ch] + obs.iono_m[k, ch] + obs.tropo_m[k, ch]
    H = np.zeros((ch.size, L.n))
    H[:, L.pos] = u
    H[:, L.att] = cross_rows(u, lever_e)
    H[:, L.clock_bias] = 1.0
    floor = model.floor_m * floor_scale(obs.elevation[k, ch], model.elevation_scaling)
    R = model.noise_inflation * obs.sigma_pr_m[k, ch] ** 2 + floor**2
    return h - obs.pseudorange_m[k, ch], H, R, ch


def pseudorange_rate_rows(model, nav, obs, k):
    """``(y, H, R, channel)`` of the usable pseudorange rates of epoch ``k`` for a
    :class:`~micronav.estimation.measurements.pseudorange_rate.PseudorangeRateModel`."""
    L = model.layout
    if model.clock_mean_rate and nav.rate_interval_s is None:
        return np.zeros(0), np.zeros((0, L.n)), np.zeros(0), np.zeros(0, dtype=int)
    ch = np.flatnonzero(model.usable(obs, k))
    _, lever_e, rho, u = line_of_sight(nav, model.lever_b, obs.sat_pos_e[k, ch])
    w_e = nav.C_e_b @ cross_rows(nav.omega_ib_b[None, :], model.lever_b)[0]
    v_ant = nav.vel_e + w_e + cross_rows(lever_e[None, :], earth.OMEGA_IE_E)[0]
    v_rel = v_ant - obs.sat_vel_e[k, ch]
    rate = np.einsum("ij,ij->i", u, v_rel)
    clock_rate = ((nav.clock_bias_m - nav.clock_bias_prev_m) / nav.rate_interval_s if model.clock_mean_rate
                  else nav.clock_drift_mps)
    h = rate + clock_rate - C_LIGHT * obs.sat_clk_drift[k, ch]
    g = (v_rel - u * rate[:, None]) / rho[:, None]
    H = np.zeros((ch.size, L.n))
    H[:, L.pos] = g
    H[:, L.vel] = u
    # a x (U x u) = -(U x u) x a = (u x U) x a
    H[:, L.att] = cross_rows(g, lever_e) + cross_rows(u, w_e) - cross_rows(cross_rows(u, earth.OMEGA_IE_E), lever_e)
    H[:, L.bg] = cross_rows(u @ nav.C_e_b, model.lever_b)
    if model.clock_mean_rate:
        H[:, L.clock_bias] = 1.0 / nav.rate_interval_s
        H[:, L.clock_bias_prev] = -1.0 / nav.rate_interval_s
    else:
        H[:, L.clock_drift] = 1.0
    floor = model.floor_mps * floor_scale(obs.elevation[k, ch], model.elevation_scaling)
    R = obs.sigma_prr_mps[k, ch] ** 2 + floor**2
    return h - obs.pseudorange_rate_mps[k, ch], H, R, ch


def altimeter_row(model, nav, height_m, sigma_m):
    """``(y, H, R)`` of one altimeter sample for an
    :class:`~micronav.estimation.measurements.altimeter.AltimeterModel` (geodetic height by
    :func:`micronav.core.earth.ecef_to_geodetic`)."""
    L = model.layout
    lever_e = nav.C_e_b @ model.lever_b
    lat, lon, h = (float(v) for v in earth.ecef_to_geodetic(nav.pos_e + lever_e))
    pred = h - float(model.terrain(lat, lon)) + nav.alt_bias_m
    cl = math.cos(lat)
    u = np.array([cl * math.cos(lon), cl * math.sin(lon), math.sin(lat)])
    H = np.zeros(L.n)
    H[L.pos] = u
    H[L.att] = np.cross(u, lever_e)  # up x (C l)
    H[L.alt_bias] = 1.0
    return pred - height_m, H, sigma_m**2 + model.floor_m**2


def radar_los_row(model, ctx):
    """``(y, H, R)`` of a :class:`~micronav.estimation.measurements.radar_los.RadarLosVelocity`
    (eq. 1, 10)."""
    L = model.layout
    u_f = ctx.C_f_b @ model.obs.los_b
    H = np.zeros(L.n)
    H[L.vel] = u_f
    if model.attitude_coupling:
        H[L.att] = np.cross(ctx.vel_f, u_f)
    vel_apc_b = ctx.C_f_b.T @ ctx.vel_f + np.cross(ctx.omega_eb_b, ctx.lever_b) + ctx.lever_rate_b
    return float(model.obs.los_b @ vel_apc_b) - model.obs.v_los_mps, H, model.obs.sigma_mps**2
