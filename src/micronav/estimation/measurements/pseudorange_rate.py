"""GNSS pseudorange rate (from the Doppler) as a measurement of the main filter's error state.

Prediction at the estimated state, positive for an opening range:

    h(x_hat) = k u . (v_ant - v_sat) + clock_rate_hat - c ddt_sat,
    v_ant    = v_hat + C_hat (omega_ib_b x l) - U x (C_hat l)     (= v + C (omega_eb_b x l))
    k        = 1 / (1 - u . (v_sat + U x r_sat) / c)

with ``u`` the unit vector receiver minus satellite (:func:`.pseudorange.line_of_sight`),
``omega_ib_b`` the compensated gyro rate, ``U`` the Earth rate and ``l`` the antenna lever.
``k`` is the light-time factor: the receiver measures the rate of the range at its receive
time t, and the signal left the satellite at t - tau(t) with c tau = |r_sat(t - tau) -
r_ant(t)|, so d(c tau)/dt = k u . (v_ant - v_sat) with the satellite's inertial velocity in
``k``. Leaving it out errs by about (u . v_sat)^2 / c, up to 2 mm/s, larger for low satellites:
it biased the handed-over vertical velocity by -1.9 mm/s (docs/accuracy.md; tests/test_rate_model.py
checks the model against a numerically differenced light-time solution).

The receiver clock's part depends on what the receiver reports. A carrier-derived rate is the
phase advance over the last epoch, so its clock term is the *mean* clock rate over that epoch,
``clock_rate = (b(t_k) - b(t_k - D)) / D`` (``clock_mean_rate=True``, the default): with a
TCXO the white frequency noise makes this differ from the instantaneous drift by
sqrt(c^2 h0 / (2 D)) ~ 0.3 m/s at D = 0.1 s, common to all channels, far above the rate
noise. The filter carries the clock bias at the previous epoch as a delayed state
(``clock_bias_prev``), so the term is exact for the two-state clock model. With
``clock_mean_rate=False`` the term is the drift state (an instantaneous Doppler).

With ``dX`` estimated minus true, ``C_hat = (I - [phi x]) C``, ``omega_hat = omega - dbg``,
``v_rel = v_ant - v_sat``, ``g = (v_rel - u (u . v_rel)) / rho`` (the change of ``u . v_rel``
with the antenna position), ``a = C l`` and ``w = C (omega_ib_b x l)``:

    H_vel = k u^T,   H_pos = k g^T,
    H_att = k (g x a + u x w - a x (U x u))^T,
    H_bg  = k ((C^T u) x l)^T,
    H_clock_bias = 1 / D, H_clock_bias_prev = -1 / D   (mean rate)  or  H_clock_drift = 1.

(``k`` itself changes with the state by v_sat / (c rho) ~ 1e-10 per metre: left out.) The
ionospheric and tropospheric rates are not modelled: they go into the error floor with the receiver's unmodelled
rate errors. The nav context attributes are those listed in :mod:`.pseudorange`, plus, for
the mean rate, ``clock_bias_prev_m`` and ``rate_interval_s`` (D, None when there is no
previous epoch: then the rates are not usable).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from micronav.core import earth
from micronav.core.types import GnssObservations
from micronav.core.units import C_LIGHT
from micronav.estimation.state_layout import StateLayout
from micronav.estimation.measurements.base import Linearized, kernel_columns, require_columns
from micronav.estimation.measurements.pseudorange import (
    ChannelContext,
    LinearizedBatch,
    _floor_scale,
    cross_rows,
    line_of_sight,
)


@dataclass(frozen=True)
class PseudorangeRateModel:
    """Pseudorange rate of every usable channel of an epoch (see the module docstring).

    ``layout`` must have blocks ``pos``, ``vel``, ``att``, ``bg`` and ``clock_bias`` with
    ``clock_bias_prev`` (mean rate) or ``clock_drift`` (instantaneous); the other fields as
    in :class:`.pseudorange.PseudorangeModel` (``floor_mps`` in m/s).
    """

    layout: StateLayout
    lever_b: np.ndarray = field(default_factory=lambda: np.zeros(3))
    floor_mps: float = 0.0
    elevation_scaling: bool = True
    elevation_mask_rad: float = -math.pi / 2
    clock_mean_rate: bool = True
    name: str = "pseudorange_rate"

    def _clock_rate(self, nav) -> float:
        if self.clock_mean_rate:
            return (nav.clock_bias_m - nav.clock_bias_prev_m) / nav.rate_interval_s
        return nav.clock_drift_mps

    def usable(self, obs: GnssObservations, k: int) -> np.ndarray:
        """Boolean (S,): channels of epoch ``k`` with a rate and what it needs."""
        el = obs.elevation[k]
        ok = (obs.prn[k] >= 0) & np.isfinite(obs.pseudorange_rate_mps[k]) & np.isfinite(obs.sigma_prr_mps[k])
        ok &= np.isfinite(obs.sat_pos_e[k]).all(axis=-1) & np.isfinite(obs.sat_vel_e[k]).all(axis=-1)
        ok &= np.isfinite(obs.sat_clk_drift[k])
        ok &= ~(np.isfinite(el) & (el < self.elevation_mask_rad))
        return ok

    def _geometry(self, nav, obs, k, ch):
        _, lever_e, rho, u = line_of_sight(nav, self.lever_b, obs.sat_pos_e[k, ch])
        w_e = nav.C_e_b @ cross_rows(nav.omega_ib_b[None, :], self.lever_b)[0]
        v_ant = nav.vel_e + w_e + cross_rows(lever_e[None, :], earth.OMEGA_IE_E)[0]
        v_rel = v_ant - obs.sat_vel_e[k, ch]
        sat_vel_i = obs.sat_vel_e[k, ch] - cross_rows(obs.sat_pos_e[k, ch], earth.OMEGA_IE_E)  # + U x r_sat
        light = 1.0 / (1.0 - np.einsum("ij,ij->i", u, sat_vel_i) / C_LIGHT)  # the light-time factor
        rate = light * np.einsum("ij,ij->i", u, v_rel)
        h = rate + self._clock_rate(nav) - C_LIGHT * obs.sat_clk_drift[k, ch]
        return h, lever_e, w_e, rho, u, v_rel, rate

    def predict(self, nav, obs: GnssObservations, k: int, channels) -> np.ndarray:
        """h(x_hat) (m,) for ``channels`` of epoch ``k``, m/s."""
        return self._geometry(nav, obs, k, np.asarray(channels, dtype=int))[0]

    def linearize_epoch(self, nav, obs: GnssObservations, k: int, channels=None) -> LinearizedBatch | None:
        """All usable pseudorange rates of epoch ``k`` (or those of them on ``channels``), or
        None: the rows of :func:`rows_kernel` with the layout's columns."""
        cols = kernel_columns(self.layout)
        need = ("pos", "vel", "att", "bg") + (("clock_bias", "clock_bias_prev") if self.clock_mean_rate
                                             else ("clock_drift",))
        require_columns(cols, need, self.name)
        y, H, R, ch = pseudorange_rate_rows(nav, obs, k, self.lever_b, self.floor_mps, self.elevation_scaling,
                                            self.elevation_mask_rad, self.clock_mean_rate, cols, self.layout.n)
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
        batch = self.linearize_epoch(context.nav, context.obs, context.epoch, [context.channel])
        return None if batch is None else batch.rows()[0]


# ---------------------------------------------------------------------------------- compiled rows
@njit(cache=True)
def rows_kernel(pos, vel, C, omega, clk, clk_prev, interval, drift, mean_rate, lever, omega_e, prn, sat_pos, sat_vel,
                sat_drift, el, prr, sig, floor, scaling, mask, cols, c_light, ch_out, y, H, R):
    """The rows of the usable channels of one epoch (module docstring): writes ``y``, ``H``,
    ``R`` and the channel ``ch_out`` of rows 0..m-1 and returns m. The nav context at the
    measurement time: ``pos``, ``vel``, ``C``, ``omega`` (compensated gyro rate, body),
    ``clk``, ``clk_prev`` (clock bias now and at the previous epoch, m), ``interval`` (D, s),
    ``drift`` (m/s); ``mean_rate`` selects the clock term; ``omega_e`` the Earth rate;
    ``cols`` of :func:`~.base.kernel_columns`."""
    S = prn.shape[0]
    le = np.empty(3)
    for i in range(3):
        le[i] = C[i, 0] * lever[0] + C[i, 1] * lever[1] + C[i, 2] * lever[2]
    # omega x lever (body), rotated: w_e = C (omega x l)
    wl0 = omega[1] * lever[2] - omega[2] * lever[1]
    wl1 = omega[2] * lever[0] - omega[0] * lever[2]
    wl2 = omega[0] * lever[1] - omega[1] * lever[0]
    we = np.empty(3)
    for i in range(3):
        we[i] = C[i, 0] * wl0 + C[i, 1] * wl1 + C[i, 2] * wl2
    # lever_e x Omega
    lo0 = le[1] * omega_e[2] - le[2] * omega_e[1]
    lo1 = le[2] * omega_e[0] - le[0] * omega_e[2]
    lo2 = le[0] * omega_e[1] - le[1] * omega_e[0]
    va0, va1, va2 = vel[0] + we[0] + lo0, vel[1] + we[1] + lo1, vel[2] + we[2] + lo2
    r0, r1, r2 = pos[0] + le[0], pos[1] + le[1], pos[2] + le[2]
    clock_rate = (clk - clk_prev) / interval if mean_rate else drift
    ip, iv, ia, ibg, icb, icd, icp = cols[0], cols[1], cols[2], cols[3], cols[4], cols[5], cols[6]
    m = 0
    for s in range(S):
        if prn[s] < 0 or not (np.isfinite(prr[s]) and np.isfinite(sig[s]) and np.isfinite(sat_drift[s])):
            continue
        ok = True
        for i in range(3):
            if not (np.isfinite(sat_pos[s, i]) and np.isfinite(sat_vel[s, i])):
                ok = False
        if not ok:
            continue
        if np.isfinite(el[s]) and el[s] < mask:
            continue
        d0, d1, d2 = r0 - sat_pos[s, 0], r1 - sat_pos[s, 1], r2 - sat_pos[s, 2]
        rho = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        u0, u1, u2 = d0 / rho, d1 / rho, d2 / rho
        vr0, vr1, vr2 = va0 - sat_vel[s, 0], va1 - sat_vel[s, 1], va2 - sat_vel[s, 2]
        # the rate of the range at the receive time (module docstring, (M-21)): the light time
        # shortens as the range does, so the geometric rate is divided by 1 - u . v_sat_i / c
        # (v_sat_i the satellite's inertial velocity in the receive-time ECEF axes)
        vi0 = sat_vel[s, 0] - omega_e[2] * sat_pos[s, 1] + omega_e[1] * sat_pos[s, 2]
        vi1 = sat_vel[s, 1] - omega_e[0] * sat_pos[s, 2] + omega_e[2] * sat_pos[s, 0]
        vi2 = sat_vel[s, 2] - omega_e[1] * sat_pos[s, 0] + omega_e[0] * sat_pos[s, 1]
        kf = 1.0 / (1.0 - (u0 * vi0 + u1 * vi1 + u2 * vi2) / c_light)
        rate = u0 * vr0 + u1 * vr1 + u2 * vr2
        h = kf * rate + clock_rate - c_light * sat_drift[s]
        g0, g1, g2 = kf * (vr0 - u0 * rate) / rho, kf * (vr1 - u1 * rate) / rho, kf * (vr2 - u2 * rate) / rho
        u0, u1, u2 = kf * u0, kf * u1, kf * u2  # the rows below are linear in u: they take the factor
        for j in range(H.shape[1]):
            H[m, j] = 0.0
        H[m, ip], H[m, ip + 1], H[m, ip + 2] = g0, g1, g2
        H[m, iv], H[m, iv + 1], H[m, iv + 2] = u0, u1, u2
        # g x a + u x w - (u x Omega) x a
        x0 = u1 * omega_e[2] - u2 * omega_e[1]
        x1 = u2 * omega_e[0] - u0 * omega_e[2]
        x2 = u0 * omega_e[1] - u1 * omega_e[0]
        H[m, ia] = (g1 * le[2] - g2 * le[1]) + (u1 * we[2] - u2 * we[1]) - (x1 * le[2] - x2 * le[1])
        H[m, ia + 1] = (g2 * le[0] - g0 * le[2]) + (u2 * we[0] - u0 * we[2]) - (x2 * le[0] - x0 * le[2])
        H[m, ia + 2] = (g0 * le[1] - g1 * le[0]) + (u0 * we[1] - u1 * we[0]) - (x0 * le[1] - x1 * le[0])
        # (C^T u) x l
        cu0 = C[0, 0] * u0 + C[1, 0] * u1 + C[2, 0] * u2
        cu1 = C[0, 1] * u0 + C[1, 1] * u1 + C[2, 1] * u2
        cu2 = C[0, 2] * u0 + C[1, 2] * u1 + C[2, 2] * u2
        H[m, ibg] = cu1 * lever[2] - cu2 * lever[1]
        H[m, ibg + 1] = cu2 * lever[0] - cu0 * lever[2]
        H[m, ibg + 2] = cu0 * lever[1] - cu1 * lever[0]
        if mean_rate:
            H[m, icb] = 1.0 / interval
            H[m, icp] = -1.0 / interval
        else:
            H[m, icd] = 1.0
        f = floor * _floor_scale(el[s], scaling)
        R[m] = sig[s] * sig[s] + f * f
        y[m] = h - prr[s]
        ch_out[m] = s
        m += 1
    return m



def pseudorange_rate_rows(nav, obs, k, lever_b, floor_mps, elevation_scaling, elevation_mask_rad, mean_rate, cols,
                          n_cols):
    """The usable pseudorange rates of epoch ``k`` as rows ``(y, H, R, channel)`` (the
    wrapper of :func:`rows_kernel`); empty when the mean clock rate has no interval."""
    S = obs.prn.shape[1]
    if mean_rate and nav.rate_interval_s is None:
        return np.empty(0), np.empty((0, n_cols)), np.empty(0), np.empty(0, dtype=np.int64)
    y, R = np.empty(S), np.empty(S)
    H = np.empty((S, n_cols))
    ch = np.empty(S, dtype=np.int64)
    interval = np.nan if nav.rate_interval_s is None else float(nav.rate_interval_s)
    m = rows_kernel(np.asarray(nav.pos_e, dtype=float), np.asarray(nav.vel_e, dtype=float),
                    np.ascontiguousarray(nav.C_e_b, dtype=float), np.asarray(nav.omega_ib_b, dtype=float),
                    float(nav.clock_bias_m), float(nav.clock_bias_prev_m), interval, float(nav.clock_drift_mps),
                    bool(mean_rate), np.asarray(lever_b, dtype=float), earth.OMEGA_IE_E,
                    obs.prn[k].astype(np.int64, copy=False), obs.sat_pos_e[k], obs.sat_vel_e[k], obs.sat_clk_drift[k],
                    obs.elevation[k], obs.pseudorange_rate_mps[k], obs.sigma_prr_mps[k], float(floor_mps),
                    bool(elevation_scaling), float(elevation_mask_rad), np.asarray(cols, dtype=np.int64), C_LIGHT, ch,
                    y, H, R)
    return y[:m], H[:m], R[:m], ch[:m]

