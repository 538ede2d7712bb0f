"""GNSS code pseudorange as a measurement of the main filter's error state (docs/model.md §5.2, (M-17); §9.3, (M-34)).

The receiver reports, per channel, the L1 code pseudorange ``z`` and everything the
navigation processor derives from the broadcast message and the standard models
(:class:`~micronav.core.types.GnssObservations`): the satellite position at transmit time in
the ECEF frame of the receive time (so no Sagnac term is needed here), its clock offset and
the ionospheric and tropospheric model delays. The prediction at the estimated state is

    h(x_hat) = |r_ant - r_sat| + c dt_hat - c dt_sat + iono + tropo,
    r_ant    = r_hat + C_hat_e_b l_ant                  (antenna lever from the IMU point)

and the error-state measurement ``y = h(x_hat) - z = H dX + v`` (``dX`` estimated minus true,
:mod:`.base`) has, with ``u = (r_ant - r_sat) / |r_ant - r_sat|`` and
``C_hat = (I - [phi x]) C`` so that ``r_ant_hat - r_ant = dr + (C l) x phi``:

    H_pos = u^T,   H_att = (u x (C l))^T,   H_clock_bias = 1.

The noise variance is the receiver's ``sigma_pr_m^2`` plus a floor for what neither the
receiver nor the filter models (multipath, residual ionosphere and troposphere, orbit and
satellite-clock errors), optionally scaled by 1 / sin(elevation): the filter does not know the
truth's error models.

The nav context (built by :class:`micronav.estimation.main_filter.MainFilter`) is read by
attribute: ``pos_e``, ``vel_e`` (3,), ``C_e_b`` (3, 3), ``omega_ib_b`` (3,) compensated body
rate relative to inertial space, ``clock_bias_m``, ``clock_drift_mps``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numba import njit

from micronav.core.types import GnssObservations
from micronav.core.units import C_LIGHT, DEG
from micronav.estimation.state_layout import StateLayout
from micronav.estimation.measurements.base import Linearized, kernel_columns, require_columns

#: elevation below which the 1/sin(el) scaling of the floors stops growing (factor 5.8)
MIN_SCALING_ELEVATION = 10.0 * DEG


@dataclass(frozen=True)
class LinearizedBatch:
    """The usable measurements of one model at one epoch, stacked: ``y`` (m,), ``H`` (m, n),
    ``R`` (m,), ``channel`` (m,) the receiver channel of each row. Row i is the scalar
    :class:`~.base.Linearized` ``(name, y[i], H[i], R[i])``; the filter processes the rows as
    sequential scalar updates."""

    name: str
    y: np.ndarray
    H: np.ndarray
    R: np.ndarray
    channel: np.ndarray

    def __len__(self) -> int:
        return len(self.y)

    def rows(self) -> list[Linearized]:
        return [Linearized(self.name, float(self.y[i]), self.H[i], float(self.R[i])) for i in range(len(self.y))]


class ChannelContext(NamedTuple):
    """What :meth:`linearize` (the one-measurement contract of :mod:`.base`) needs: the nav
    context, the observations, the epoch index and the channel."""

    nav: object
    obs: GnssObservations
    epoch: int
    channel: int


def floor_scale(elevation, enabled: bool) -> np.ndarray:
    """Factor on the error floors: 1 / sin(max(el, 10 deg)) when ``enabled`` and the elevation
    is known, else 1 (residual atmosphere and multipath grow at low elevation)."""
    el = np.asarray(elevation, dtype=float)
    if not enabled:
        return np.ones_like(el)
    return np.where(np.isfinite(el), 1.0 / np.sin(np.maximum(el, MIN_SCALING_ELEVATION)), 1.0)


def cross_rows(rows: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``cross(rows[i], v)`` for every row of ``rows`` (m, 3) and one vector ``v`` (3,), as
    ``rows @ [v x]`` (a small matrix product; ``np.cross`` costs ten times more here)."""
    x, y, z = v
    return rows @ np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def line_of_sight(nav, lever_b: np.ndarray, sat_pos_e: np.ndarray):
    """Antenna position ``r_ant`` (3,), its lever in ECEF ``C l`` (3,), the ranges ``rho`` (m,)
    and the unit vectors receiver minus satellite ``u`` (m, 3)."""
    lever_e = nav.C_e_b @ lever_b
    r_ant = nav.pos_e + lever_e
    d = r_ant - sat_pos_e
    rho = np.sqrt(np.einsum("ij,ij->i", d, d))
    return r_ant, lever_e, rho, d / rho[:, None]


@dataclass(frozen=True)
class PseudorangeModel:
    """Pseudorange of every usable channel of an epoch (see the module docstring).

    ``layout`` must have blocks ``pos``, ``att`` and ``clock_bias``; ``lever_b`` the GNSS
    antenna phase centre from the IMU point in body axes, m; ``floor_m`` the 1-sigma floor
    added in quadrature to the receiver's sigma; ``elevation_scaling`` scales the floor by
    1/sin(el); channels below ``elevation_mask_rad`` are not used; ``noise_inflation``
    multiplies the receiver's variance (time-correlated tracking noise, see
    :class:`micronav.estimation.main_filter.MainFilterConfig`).
    """

    layout: StateLayout
    lever_b: np.ndarray = field(default_factory=lambda: np.zeros(3))
    floor_m: float = 0.0
    elevation_scaling: bool = True
    elevation_mask_rad: float = -math.pi / 2
    noise_inflation: float = 1.0
    name: str = "pseudorange"

    def usable(self, obs: GnssObservations, k: int) -> np.ndarray:
        """Boolean (S,): channels of epoch ``k`` with a pseudorange and what it needs."""
        el = obs.elevation[k]
        ok = (obs.prn[k] >= 0) & np.isfinite(obs.pseudorange_m[k]) & np.isfinite(obs.sigma_pr_m[k])
        ok &= np.isfinite(obs.sat_pos_e[k]).all(axis=-1) & np.isfinite(obs.sat_clk_s[k])
        ok &= np.isfinite(obs.iono_m[k]) & np.isfinite(obs.tropo_m[k])
        ok &= ~(np.isfinite(el) & (el < self.elevation_mask_rad))
        return ok

    def predict(self, nav, obs: GnssObservations, k: int, channels) -> np.ndarray:
        """h(x_hat) (m,) for ``channels`` of epoch ``k``, m."""
        _, _, rho, _ = line_of_sight(nav, self.lever_b, obs.sat_pos_e[k, channels])
        return (rho + nav.clock_bias_m - C_LIGHT * obs.sat_clk_s[k, channels]
                + obs.iono_m[k, channels] + obs.tropo_m[k, channels])

    def linearize_epoch(self, nav, obs: GnssObservations, k: int, channels=None) -> LinearizedBatch | None:
        """All usable pseudoranges of epoch ``k`` (or those of them on ``channels``), or None:
        the rows of :func:`rows_kernel` with the layout's columns."""
        cols = kernel_columns(self.layout)
        require_columns(cols, ("pos", "att", "clock_bias"), self.name)
        y, H, R, ch = pseudorange_rows(nav, obs, k, self.lever_b, self.floor_m, self.elevation_scaling,
                                       self.elevation_mask_rad, cols, self.layout.n, self.noise_inflation)
        if channels is not None:
            keep = np.isin(ch, np.asarray(channels, dtype=int))
            y, H, R, ch = y[keep], H[keep], R[keep], ch[keep]
        if ch.size == 0:
            return None
        return LinearizedBatch(self.name, y, H, R, ch)

    def linearize(self, context: ChannelContext) -> Linearized | None:
        """The one-measurement contract of :mod:`.base` for one channel."""
        if not self.usable(context.obs, context.epoch)[context.channel]:
            return None
        return self.linearize_epoch(context.nav, context.obs, context.epoch, [context.channel]).rows()[0]


# ---------------------------------------------------------------------------------- compiled rows
@njit(cache=True)
def _floor_scale(el, enabled):
    if not enabled or not np.isfinite(el):
        return 1.0
    return 1.0 / np.sin(max(el, 10.0 * np.pi / 180.0))


@njit(cache=True)
def rows_kernel(pos, C, clk, lever, prn, sat_pos, sat_clk, iono, tropo, el, pr, sig, floor, scaling, mask, cols,
                c_light, infl, ch_out, y, H, R):
    """The rows of the usable channels of one epoch (module docstring): writes ``y``, ``H``
    (all of each row's columns), ``R`` and the channel ``ch_out`` of rows 0..m-1 and returns
    m. ``pos``, ``C``, ``clk`` the nav context at the measurement time, ``lever`` the antenna
    lever (body, m), the per-channel arrays one epoch of
    :class:`~micronav.core.types.GnssObservations`; ``cols`` of
    :func:`~.base.kernel_columns`; ``infl`` multiplies the receiver's variance."""
    S = prn.shape[0]
    le0 = C[0, 0] * lever[0] + C[0, 1] * lever[1] + C[0, 2] * lever[2]
    le1 = C[1, 0] * lever[0] + C[1, 1] * lever[1] + C[1, 2] * lever[2]
    le2 = C[2, 0] * lever[0] + C[2, 1] * lever[1] + C[2, 2] * lever[2]
    r0, r1, r2 = pos[0] + le0, pos[1] + le1, pos[2] + le2
    ip, ia, icb = cols[0], cols[2], cols[4]
    m = 0
    for s in range(S):
        if prn[s] < 0 or not (np.isfinite(pr[s]) and np.isfinite(sig[s]) and np.isfinite(sat_clk[s])
                              and np.isfinite(iono[s]) and np.isfinite(tropo[s])):
            continue
        if not (np.isfinite(sat_pos[s, 0]) and np.isfinite(sat_pos[s, 1]) and np.isfinite(sat_pos[s, 2])):
            continue
        if np.isfinite(el[s]) and el[s] < mask:
            continue
        d0, d1, d2 = r0 - sat_pos[s, 0], r1 - sat_pos[s, 1], r2 - sat_pos[s, 2]
        rho = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        u0, u1, u2 = d0 / rho, d1 / rho, d2 / rho
        h = rho + clk - c_light * sat_clk[s] + iono[s] + tropo[s]
        for j in range(H.shape[1]):
            H[m, j] = 0.0
        H[m, ip], H[m, ip + 1], H[m, ip + 2] = u0, u1, u2
        # u x (C l)
        H[m, ia] = u1 * le2 - u2 * le1
        H[m, ia + 1] = u2 * le0 - u0 * le2
        H[m, ia + 2] = u0 * le1 - u1 * le0
        H[m, icb] = 1.0
        f = floor * _floor_scale(el[s], scaling)
        R[m] = infl * sig[s] * sig[s] + f * f
        y[m] = h - pr[s]
        ch_out[m] = s
        m += 1
    return m


def pseudorange_rows(nav, obs, k, lever_b, floor_m, elevation_scaling, elevation_mask_rad, cols, n_cols,
                     noise_inflation=1.0):
    """The usable pseudoranges of epoch ``k`` as rows ``(y, H, R, channel)`` with ``n_cols``
    columns (the wrapper of :func:`rows_kernel`); ``cols`` of :func:`~.base.kernel_columns`;
    ``noise_inflation`` multiplies the receiver's variance."""
    S = obs.prn.shape[1]
    y, R = np.empty(S), np.empty(S)
    H = np.empty((S, n_cols))
    ch = np.empty(S, dtype=np.int64)
    m = rows_kernel(np.asarray(nav.pos_e, dtype=float), np.ascontiguousarray(nav.C_e_b, dtype=float),
                    float(nav.clock_bias_m), np.asarray(lever_b, dtype=float), obs.prn[k].astype(np.int64, copy=False),
                    obs.sat_pos_e[k], obs.sat_clk_s[k], obs.iono_m[k], obs.tropo_m[k], obs.elevation[k],
                    obs.pseudorange_m[k], obs.sigma_pr_m[k], float(floor_m), bool(elevation_scaling),
                    float(elevation_mask_rad), np.asarray(cols, dtype=np.int64), C_LIGHT, float(noise_inflation), ch,
                    y, H, R)
    return y[:m], H[:m], R[:m], ch[:m]

