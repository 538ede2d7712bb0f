"""GNSS delta range (the epoch-to-epoch carrier phase) as a measurement of the main filter's
error state (docs/model.md §9.3, (M-80)–(M-82)).

A satellite tracked in lock from epoch k-1 to epoch k (same channel and PRN, carrier present at
both, lock count continuing: not 0 and larger than before, i.e. no slip or loss of lock between)
gives ``z = lambda (Phi_k - Phi_{k-1})`` (m): the ambiguity cancels. The prediction at the
estimated state, with the carrier's sign of the ionosphere (advanced) and the receiver's own
model corrections (:class:`~micronav.core.types.GnssObservations` ``iono_m``, ``tropo_m``):

    h = |r_ant,k - r_s,k| - |r_ant,k-1 - r_s,k-1| + (c_b - c_b^-) - c (dt_s,k - dt_s,k-1)
        - (I_k - I_k-1) + (T_k - T_k-1)                                              (M-80)

``r_ant,k = r_hat + C_hat l`` now, ``r_ant,k-1`` the antenna position *after* the previous
epoch's correction (what the INS integrated from), ``c_b^-`` the delayed clock state
(``clock_bias_prev``, the clock bias at the previous epoch). The receiver clock change is exact
through that delayed state (no approximation: the state is cloned at every epoch). The
previous position is not a state: with ``D = t_k - t_k-1`` the position error at k-1 is taken
from the state at k through the error dynamics, ``dr_k-1 = dr_k - D dv_k`` (a
Delta-position formulation), so with ``u`` the unit vector receiver minus satellite and
``a = C l`` at each epoch and ``dX`` estimated minus true:

    H_pos = (u_k - u_k-1)^T,   H_vel = D u_k-1^T,   H_att = (u_k x a_k - u_k-1 x a_k-1)^T,
    H_clock_bias = 1,          H_clock_bias_prev = -1                                (M-81)

What the formulation leaves out: the acceleration error over the epoch, ``dr_k-1 = dr_k - D
dv_k + (D^2 / 2) (f x phi + C dba + ...)``, ``|f| |phi| D^2 / 2`` = 5 um for a 1e-4 rad attitude
error at 1 g and D = 0.1 s (0.5 mm while the heading is still unaligned at 1e-2 rad); the
attitude change over the epoch in the lever term (gyro bias times D, < 1e-7 rad); the process
noise over the epoch, ``q_vel^(1/2) D^(3/2) / sqrt(3)`` = 18 um for a 1e-3 m/s/sqrt(s) VRW.
All are far below the carrier's noise (sub-millimetre to millimetre).

Noise (M-82): ``sigma^2 = (D sigma_prr)^2 + (floor s(el))^2`` where ``sigma_prr`` is the
receiver's sigma of its carrier-derived rate, ``sqrt(2) sigma_phi / D`` (so ``D sigma_prr =
sqrt(2) sigma_phi``, two phase readings), and the floor covers the unmodelled change over one
epoch of multipath, residual ionosphere and troposphere (``s(el) = 1 / sin(max(el, 10 deg))``
when elevation scaling is on). The rows are processed as white noise; consecutive delta ranges
share a phase reading, so their thermal errors are correlated (-1/2): over many epochs the
filter under-uses them (docs/accuracy.md).

In the main filter (``MainFilterConfig.delta_range``) a channel's delta range replaces its
pseudorange rate at an epoch (both come from the same carrier phase: using both would count it
twice); channels without one (carrier lost, a slip, the first epoch after acquisition) keep the
rate. Like the rates, they are used only where the channel's pseudorange was processed
(``measurements.GROUP_AFTER_FDE``).

A new broadcast ephemeris set between the epochs (every ~2 h; at the start of the paper
scenarios, at their second epoch) moves the broadcast satellite position by dm and its clock by
m, which differencing would take for a range change: where the change of the broadcast position
(clock) over the epoch differs from the mean broadcast velocity (drift) times D by more than
:data:`EPHEMERIS_JUMP_M` (the legitimate difference, the change of the light time and of the
Earth rotation, is ~1 mm), the channel has no delta range at that epoch (it keeps its rate).

The record of the previous epoch (:func:`record_kernel`): per channel ``rec_ch`` (S, 10) =
(lambda Phi, r_s (3), c dt_s, -I + T, v_s (3), ddt_s), NaN without a carrier, and ``rec_rx``
(6,) = the corrected antenna position and ``C l`` at that epoch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from micronav.core.types import GnssObservations
from micronav.core.units import C_LIGHT
from micronav.estimation.measurements.base import kernel_columns, require_columns
from micronav.estimation.measurements.carrier_phase import LAMBDA_L1
from micronav.estimation.measurements.pseudorange import LinearizedBatch, _floor_scale
from micronav.estimation.state_layout import StateLayout

#: columns of the per-channel record
REC_PHASE, REC_SAT, REC_CLK, REC_MODEL, REC_VEL, REC_DRIFT = 0, 1, 4, 5, 6, 9
N_REC_CH = 10
N_REC_RX = 6
#: largest difference (m) between the change of the broadcast satellite position (or clock,
#: times c) over an epoch and its mean broadcast velocity (drift) times D that is still the
#: same ephemeris set: the legitimate difference is the change of the light time and of the
#: Earth rotation over it, ~1 mm; a new broadcast set jumps by cm to m
EPHEMERIS_JUMP_M = 0.01


@njit(cache=True)
def rows_kernel(pos, C, clk, clk_prev, interval, lever, prn, sat_pos, sat_vel, sat_clk, sat_drift, iono, tropo, el,
                phase_cyc, sig_prr, lock, prev_prn, prev_lock, prev_valid, rec_ch, rec_rx, floor, scaling, mask, cols,
                c_light, lam, ch_out, y, H, R):
    """The delta ranges (M-80)–(M-82) of the channels of one epoch whose carrier continues
    from the previous epoch's record: writes ``y``, ``H``, ``R`` and the channel ``ch_out`` of
    rows 0..m-1 and returns m. ``pos``, ``C``, ``clk`` the nav context at the measurement time,
    ``clk_prev`` the delayed clock state, ``interval`` D (s); ``lock``, ``prev_prn``,
    ``prev_lock``, ``prev_valid`` the lock-count continuity; ``rec_ch``, ``rec_rx`` the
    record (module docstring); ``cols`` of :func:`~.base.kernel_columns`; ``lam`` the
    carrier's wavelength (m)."""
    S = prn.shape[0]
    if not (prev_valid and np.isfinite(interval) and interval > 0.0):
        return 0
    for i in range(6):
        if not np.isfinite(rec_rx[i]):
            return 0
    le0 = C[0, 0] * lever[0] + C[0, 1] * lever[1] + C[0, 2] * lever[2]
    le1 = C[1, 0] * lever[0] + C[1, 1] * lever[1] + C[1, 2] * lever[2]
    le2 = C[2, 0] * lever[0] + C[2, 1] * lever[1] + C[2, 2] * lever[2]
    r0, r1, r2 = pos[0] + le0, pos[1] + le1, pos[2] + le2
    q0, q1, q2 = rec_rx[0], rec_rx[1], rec_rx[2]
    b0, b1, b2 = rec_rx[3], rec_rx[4], rec_rx[5]
    ip, iv, ia, icb, icp = cols[0], cols[1], cols[2], cols[4], cols[6]
    m = 0
    for s in range(S):
        if prn[s] < 0 or prev_prn[s] != prn[s] or lock[s] <= 0 or lock[s] <= prev_lock[s]:
            continue
        if not (np.isfinite(phase_cyc[s]) and np.isfinite(sig_prr[s]) and np.isfinite(sat_clk[s])
                and np.isfinite(iono[s]) and np.isfinite(tropo[s])):
            continue
        ok = np.isfinite(sat_drift[s])
        for i in range(3):
            if not (np.isfinite(sat_pos[s, i]) and np.isfinite(sat_vel[s, i])):
                ok = False
        for i in range(N_REC_CH):
            if not np.isfinite(rec_ch[s, i]):
                ok = False
        if not ok:
            continue
        # a change of the broadcast ephemeris set between the epochs: no delta range
        jump = 0.0
        for i in range(3):
            j = sat_pos[s, i] - rec_ch[s, REC_SAT + i] - 0.5 * (sat_vel[s, i] + rec_ch[s, REC_VEL + i]) * interval
            jump += j * j
        jc = c_light * (sat_clk[s] - 0.5 * (sat_drift[s] + rec_ch[s, REC_DRIFT]) * interval) - rec_ch[s, REC_CLK]
        if jump > EPHEMERIS_JUMP_M * EPHEMERIS_JUMP_M or abs(jc) > EPHEMERIS_JUMP_M:
            continue
        if np.isfinite(el[s]) and el[s] < mask:
            continue
        d0, d1, d2 = r0 - sat_pos[s, 0], r1 - sat_pos[s, 1], r2 - sat_pos[s, 2]
        rho = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        u0, u1, u2 = d0 / rho, d1 / rho, d2 / rho
        e0, e1, e2 = q0 - rec_ch[s, 1], q1 - rec_ch[s, 2], q2 - rec_ch[s, 3]
        rho_p = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        w0, w1, w2 = e0 / rho_p, e1 / rho_p, e2 / rho_p
        model = tropo[s] - iono[s]
        h = (rho - rho_p) + (clk - clk_prev) - (c_light * sat_clk[s] - rec_ch[s, REC_CLK]) + (model
                                                                                             - rec_ch[s, REC_MODEL])
        for j in range(H.shape[1]):
            H[m, j] = 0.0
        H[m, ip], H[m, ip + 1], H[m, ip + 2] = u0 - w0, u1 - w1, u2 - w2
        H[m, iv], H[m, iv + 1], H[m, iv + 2] = interval * w0, interval * w1, interval * w2
        # u_k x a_k - u_k-1 x a_k-1
        H[m, ia] = (u1 * le2 - u2 * le1) - (w1 * b2 - w2 * b1)
        H[m, ia + 1] = (u2 * le0 - u0 * le2) - (w2 * b0 - w0 * b2)
        H[m, ia + 2] = (u0 * le1 - u1 * le0) - (w0 * b1 - w1 * b0)
        H[m, icb] = 1.0
        H[m, icp] = -1.0
        f = floor * _floor_scale(el[s], scaling)
        sd = interval * sig_prr[s]
        R[m] = sd * sd + f * f
        y[m] = h - (lam * phase_cyc[s] - rec_ch[s, REC_PHASE])
        ch_out[m] = s
        m += 1
    return m


@njit(cache=True)
def record_kernel(pos, C, dx, dt_ctx, vel, lever, prn, sat_pos, sat_vel, sat_clk, sat_drift, iono, tropo, phase_cyc,
                  cols, c_light, lam, rec_ch, rec_rx):
    """Store the record of this epoch (module docstring) at the end of its correction: the
    antenna position and lever as the feedback of ``dx`` will leave them (``r - dr``,
    ``exp([phi x]) C l`` to first order), at the measurement time (``dt_ctx`` after the
    node), and each channel's carrier terms (NaN without a carrier)."""
    ip, ia = cols[0], cols[2]
    le = np.empty(3)
    for i in range(3):
        le[i] = C[i, 0] * lever[0] + C[i, 1] * lever[1] + C[i, 2] * lever[2]
    p0, p1, p2 = dx[ia], dx[ia + 1], dx[ia + 2]
    a0 = le[0] + (p1 * le[2] - p2 * le[1])
    a1 = le[1] + (p2 * le[0] - p0 * le[2])
    a2 = le[2] + (p0 * le[1] - p1 * le[0])
    rec_rx[0] = pos[0] + vel[0] * dt_ctx - dx[ip] + a0
    rec_rx[1] = pos[1] + vel[1] * dt_ctx - dx[ip + 1] + a1
    rec_rx[2] = pos[2] + vel[2] * dt_ctx - dx[ip + 2] + a2
    rec_rx[3], rec_rx[4], rec_rx[5] = a0, a1, a2
    for s in range(prn.shape[0]):
        if prn[s] < 0 or not np.isfinite(phase_cyc[s]):
            for i in range(N_REC_CH):
                rec_ch[s, i] = np.nan
            continue
        rec_ch[s, REC_PHASE] = lam * phase_cyc[s]
        for i in range(3):
            rec_ch[s, REC_SAT + i] = sat_pos[s, i]
            rec_ch[s, REC_VEL + i] = sat_vel[s, i]
        rec_ch[s, REC_CLK] = c_light * sat_clk[s]
        rec_ch[s, REC_DRIFT] = sat_drift[s]
        rec_ch[s, REC_MODEL] = tropo[s] - iono[s]


@njit(cache=True)
def merge_rows(yd, Hd, Rd, chd, md, yr, Hr, Rr, chr_, mr):
    """Put the delta-range rows 0..md-1 in place of the rate rows of their channels (appending
    those whose channel has no rate row); returns the new number of rate rows."""
    n = Hr.shape[1]
    for a in range(md):
        c = chd[a]
        k = mr
        for b in range(mr):
            if chr_[b] == c:
                k = b
                break
        if k == mr:
            mr += 1
        yr[k] = yd[a]
        Rr[k] = Rd[a]
        chr_[k] = c
        for j in range(n):
            Hr[k, j] = Hd[a, j]
    return mr


# ---------------------------------------------------------------------------------- Python model
@dataclass
class DeltaRangeRecord:
    """The previous epoch's record (module docstring): ``rec_ch`` (S, 6), ``rec_rx`` (6,),
    with the previous epoch's ``prn`` and ``lock`` (S,)."""

    rec_ch: np.ndarray
    rec_rx: np.ndarray
    prn: np.ndarray
    lock: np.ndarray


@dataclass(frozen=True)
class DeltaRangeModel:
    """Delta range of every channel of an epoch whose carrier continues (module docstring).

    ``layout`` must have blocks ``pos``, ``vel``, ``att``, ``clock_bias`` and
    ``clock_bias_prev``; ``lever_b`` the antenna lever (body, m); ``floor_m`` (m) the floor of
    (M-82), scaled by 1/sin(el) with ``elevation_scaling``; satellites below
    ``elevation_mask_rad`` are not used. The nav context is that of
    :mod:`.pseudorange_rate` (``clock_bias_prev_m``, ``rate_interval_s`` D).
    """

    layout: StateLayout
    lever_b: np.ndarray = field(default_factory=lambda: np.zeros(3))
    floor_m: float = 0.0
    elevation_scaling: bool = True
    elevation_mask_rad: float = -math.pi / 2
    wavelength_m: float = LAMBDA_L1
    name: str = "delta_range"

    def record(self, nav, obs: GnssObservations, k: int, dx=None) -> DeltaRangeRecord:
        """The record of epoch ``k`` at the nav context ``nav`` (after the correction ``dx``,
        default none)."""
        S = obs.prn.shape[1]
        rec_ch, rec_rx = np.empty((S, N_REC_CH)), np.empty(N_REC_RX)
        cols = kernel_columns(self.layout)
        d = np.zeros(self.layout.n) if dx is None else np.asarray(dx, dtype=float)
        record_kernel(np.asarray(nav.pos_e, dtype=float), np.ascontiguousarray(nav.C_e_b, dtype=float), d, 0.0,
                      np.asarray(nav.vel_e, dtype=float), np.asarray(self.lever_b, dtype=float),
                      obs.prn[k].astype(np.int64), obs.sat_pos_e[k], obs.sat_vel_e[k], obs.sat_clk_s[k],
                      obs.sat_clk_drift[k], obs.iono_m[k], obs.tropo_m[k], obs.carrier_phase_cyc[k], cols, C_LIGHT,
                      float(self.wavelength_m), rec_ch, rec_rx)
        return DeltaRangeRecord(rec_ch, rec_rx, obs.prn[k].astype(np.int64), obs.lock_count[k].astype(np.int64))

    def linearize_epoch(self, nav, obs: GnssObservations, k: int, prev: DeltaRangeRecord) -> LinearizedBatch | None:
        """The delta ranges of epoch ``k`` against the record ``prev`` of the previous epoch,
        or None."""
        cols = kernel_columns(self.layout)
        require_columns(cols, ("pos", "vel", "att", "clock_bias", "clock_bias_prev"), self.name)
        S = obs.prn.shape[1]
        y, R, H, ch = np.empty(S), np.empty(S), np.empty((S, self.layout.n)), np.empty(S, dtype=np.int64)
        D = math.nan if nav.rate_interval_s is None else float(nav.rate_interval_s)
        m = rows_kernel(np.asarray(nav.pos_e, dtype=float), np.ascontiguousarray(nav.C_e_b, dtype=float),
                        float(nav.clock_bias_m), float(nav.clock_bias_prev_m), D, np.asarray(self.lever_b, dtype=float),
                        obs.prn[k].astype(np.int64), obs.sat_pos_e[k], obs.sat_vel_e[k], obs.sat_clk_s[k],
                        obs.sat_clk_drift[k], obs.iono_m[k], obs.tropo_m[k], obs.elevation[k], obs.carrier_phase_cyc[k], obs.sigma_prr_mps[k],
                        obs.lock_count[k].astype(np.int64), prev.prn, prev.lock, True, prev.rec_ch, prev.rec_rx,
                        float(self.floor_m), bool(self.elevation_scaling), float(self.elevation_mask_rad), cols,
                        C_LIGHT, float(self.wavelength_m), ch, y, H, R)
        if m == 0:
            return None
        return LinearizedBatch(self.name, y[:m], H[:m], R[:m], ch[:m])
