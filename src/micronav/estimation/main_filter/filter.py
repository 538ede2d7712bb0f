"""The main filter's evolving state and its per-node operations (:class:`MainFilter`):
prediction, the corrections of one node through the fused kernel of
:mod:`.correction_kernel`, the FDE bookkeeping, the closed-loop feedback."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from micronav.core import earth
from micronav.core.rotations import skew
from micronav.core.types import GnssObservations, ImuSamples
from micronav.core.units import C_LIGHT
from micronav.core._kernels import ecef_to_geodetic_point
from micronav.estimation import kalman_update as KU
from micronav.estimation import propagation as PG
from micronav.estimation import strapdown
from micronav.estimation.integrity import EventLog, SatelliteMonitor, chi2_threshold
from micronav.estimation.main_filter import correction_kernel as CK
from micronav.estimation.main_filter.config import MainFilterConfig, _inv_tau, initial_covariance
from micronav.estimation.main_filter.loop_kernel import matvec3
from micronav.estimation.main_filter.slots import RangeBiasSlots
from micronav.estimation.main_filter.state import (
    _ECEF,
    _EMPTY_ROWS,
    _GRADIENT_REFRESH_M,
    _MAX_TIME_OFFSET_S,
    _NO_CUSUM,
    _NO_DECAY,
    _NO_QUAR,
    _NO_SLOT,
    _ZERO3,
    LAYOUT,
    N_SYSTEMS as _N_SYSTEMS,
    SYSTEM_STRIDE,
    NavContext,
    UpdateStats,
    _stats,
)
from micronav.estimation import measurements
from micronav.estimation.measurements.base import ScalarContext, kernel_columns
from micronav.estimation.measurements.altimeter import AltimeterModel
from micronav.estimation.measurements.carrier_phase import LAMBDA_L1
from micronav.estimation.measurements.delta_range import N_REC_CH, N_REC_RX
from micronav.estimation.measurements.pseudorange import PseudorangeModel
from micronav.estimation.measurements.pseudorange_rate import PseudorangeRateModel
from micronav.estimation.terrain_grid import TerrainGrid

_NO_SCALARS = (np.zeros(0), np.zeros((0, 0)), np.zeros(0))


class MainFilter(RangeBiasSlots):
    """The evolving state of the main filter: nav state of B in ECEF, bias, clock and
    altimeter-bias estimates, the per-channel pseudorange-bias estimates ``range_bias``
    (slots keyed by PRN), the error covariance ``P`` (:data:`LAYOUT` then the range-bias
    slots, ``n = LAYOUT.n + slots``) and the error estimate ``dx`` of the current epoch (zero
    outside a correction).

    Use: ``predict(imu_chunk)`` over increments starting at ``t``; at a measurement time
    ``update_gnss(k, obs)`` and/or ``update_altimeter(height, sigma)``, then ``feedback()``
    (``predict`` feeds back any pending estimate itself, so the loop is always closed).
    What the filter did beyond routine goes to ``events`` (an
    :class:`~micronav.estimation.integrity.EventLog`).

    ``clock``: initial (bias m, drift m/s); None: set from the first epoch's pseudoranges
    and rates (median residual at the initial position), with the config's prior sigmas.
    ``terrain``: callable ``(lat, lon) -> m`` or an object with ``.height`` (altimeter only).
    ``range_bias_slots``: number of range-bias slots (default the config's; at least the
    receiver's channel count is needed so that every tracked satellite has one).
    ``isb_systems``: the systems (indices into :data:`micronav.gnss.signals.SYSTEM_ORDER`,
    a PRN code's ``prn // 100``) that get an inter-system bias state against the reference
    clock (docs/model.md (M-77)-(M-79)); they follow the range-bias slots in ``P`` and
    ``dx``, their estimates are ``isb`` (m). Empty (GPS alone): no such states.
    """

    layout = LAYOUT

    clock_bias = property(lambda self: float(self._sc[0]), lambda self, v: self._sc.__setitem__(0, v),
                          doc="receiver clock bias estimate, m")
    clock_drift = property(lambda self: float(self._sc[1]), lambda self, v: self._sc.__setitem__(1, v),
                           doc="receiver clock drift estimate, m/s")
    clock_bias_prev = property(lambda self: float(self._sc[2]), lambda self, v: self._sc.__setitem__(2, v),
                               doc="clock bias estimate at the previous GNSS epoch, m")
    alt_bias = property(lambda self: float(self._sc[3]), lambda self, v: self._sc.__setitem__(3, v),
                        doc="altimeter bias estimate, m")

    @property
    def epoch_interval_s(self) -> float | None:
        """Nominal receiver epoch interval, s (set by :func:`run_main_filter`; None: unknown).
        A longer interval since the last epoch voids the mean-rate clock term of the rates;
        with ``pr_noise_corr_s`` it sets the pseudorange noise inflation
        ``(1 + rho) / (1 - rho)``, ``rho = exp(-D / tau)`` (0.1 s assumed when unknown)."""
        return self._epoch_interval_s

    @epoch_interval_s.setter
    def epoch_interval_s(self, value):
        self._epoch_interval_s = None if value is None else float(value)
        tau = self.config.pr_noise_corr_s
        D = 0.1 if value is None else float(value)
        rho = math.exp(-D / tau) if tau > 0.0 else 0.0
        self._pr_infl = (1.0 + rho) / (1.0 - rho)
        self.pseudorange = replace(self.pseudorange, noise_inflation=self._pr_infl)

    def __init__(self, config: MainFilterConfig, t0: float, nav0: strapdown.NavState, P0,
                 accel_bias_b=None, gyro_bias_b=None, clock=None, alt_bias_m: float = 0.0,
                 terrain=None, range_bias_slots: int | None = None, isb_systems=()):
        L = LAYOUT
        self.config = config
        self.t = float(t0)
        self.pos_e = np.array(nav0.pos_f, dtype=float)
        self.vel_e = np.array(nav0.vel_f, dtype=float)
        self.C_e_b = np.array(nav0.C_f_b, dtype=float)
        self.ba = np.zeros(3) if accel_bias_b is None else np.array(accel_bias_b, dtype=float)
        self.bg = np.zeros(3) if gyro_bias_b is None else np.array(gyro_bias_b, dtype=float)
        self.clock_initialized = clock is not None
        b0, d0 = (0.0, 0.0) if clock is None else (float(clock[0]), float(clock[1]))
        #: (clock bias m, clock drift m/s, clock bias at the previous GNSS epoch m, altimeter bias m)
        self._sc = np.array([b0, d0, b0, float(alt_bias_m)])
        self._t_prev_epoch = None  # time of the last GNSS epoch (the delayed clock state's time)
        self._pr_infl = 1.0
        self._epoch_interval_s = None
        # ---- range-bias slots
        nb = config.range_bias_slots if range_bias_slots is None else int(range_bias_slots)
        if not config.range_bias_enabled:
            nb = 0
        self.nb = nb
        # ---- inter-system biases (after the slots): the tail of the bias-state array
        self.isb_systems = tuple(int(k) for k in isb_systems)
        self.n_isb = len(self.isb_systems)
        self.n = L.n + nb + self.n_isb
        self._bias_prior = float(config.range_bias_sigma(np.pi / 2)) if nb else 0.0
        #: every bias state's estimate (m): the range-bias slots, then the inter-system biases
        self._bias = np.zeros(nb + self.n_isb)
        self.range_bias = self._bias[:nb]
        self.isb = self._bias[nb:]
        self._isb_index = np.full(_N_SYSTEMS, -1, dtype=np.int64)  # system -> index into _bias
        for j, k in enumerate(self.isb_systems):
            if not 0 <= k < _N_SYSTEMS:
                raise ValueError(f"MainFilter isb_systems: system index {k} outside 0..{_N_SYSTEMS - 1}")
            self._isb_index[k] = nb + j
        self._isb_q = config.isb_rw_m_rts**2
        self.slot_prn = np.full(nb, -1, dtype=int)
        self._slot_seen = np.full(nb, -math.inf)
        self._slot_sigma2 = np.full(nb, self._bias_prior**2)
        self._prn_slot: dict[int, int] = {}
        self._bias_inv_tau = _inv_tau(config.range_bias_tau_s)
        P0 = np.asarray(P0, dtype=float)
        P = np.diag(np.r_[np.zeros(L.n), self._slot_sigma2, np.full(self.n_isb, config.isb_sigma0_m**2)])
        if P0.shape == (self.n, self.n) and (nb or self.n_isb):
            P = P0.copy()
        else:
            P[: L.n, : L.n] = initial_covariance(config, P0)
        self.P = P
        self.dx = np.zeros(self.n)
        self.omega_ib_b = self.C_e_b.T @ earth.OMEGA_IE_E  # at rest relative to the Earth until the first step
        self._prev = (np.zeros(3), np.zeros(3))
        # the IMU bias states: random walks unless the config asks for decaying Gauss-Markov ones
        decay = config.bias_decay
        self._inv_tau = (_inv_tau(config.accel_gm_tau_s) if decay else 0.0, _inv_tau(config.gyro_gm_tau_s) if decay else 0.0,
                         _inv_tau(config.alt_bias_tau_s))
        self._q = config.process_noise_density()
        Ux = skew(earth.OMEGA_IE_E)
        F0 = np.zeros((L.n, L.n))
        F0[L.pos, L.vel] = np.eye(3)
        F0[L.vel, L.vel] = -2.0 * Ux
        F0[L.att, L.att] = -Ux
        F0[L.ba, L.ba] = -self._inv_tau[0] * np.eye(3)
        F0[L.bg, L.bg] = -self._inv_tau[1] * np.eye(3)
        F0[L.clock_bias, L.clock_drift] = 1.0
        F0[L.alt_bias, L.alt_bias] = -self._inv_tau[2]
        self._F0 = F0
        self._idx = np.array([L.pos.start, L.vel.start, L.att.start, L.ba.start, L.bg.start])
        self._grad_at = np.full(3, np.inf)
        self._grad = np.zeros((3, 3))
        self._g = np.zeros(3)
        lever = np.asarray(config.lever_gnss_b)
        mask = config.elevation_mask_rad
        self.pseudorange = PseudorangeModel(L, lever, config.pr_floor_m, config.floor_elevation_scaling, mask)
        self.pseudorange_rate = PseudorangeRateModel(L, lever, config.prr_floor_mps, config.floor_elevation_scaling, mask,
                                                     config.prr_clock_mean_rate)
        self.altimeter = (None if terrain is None
                          else AltimeterModel(L, terrain, np.asarray(config.lever_alt_b), config.alt_floor_m))
        #: the terrain as a DEM grid (what the fused loop can evaluate), else None
        self.terrain_grid = terrain if isinstance(terrain, TerrainGrid) else None
        self.epoch_interval_s = None
        # ---- integrity
        self.events = EventLog()
        self.monitor = SatelliteMonitor(config.fde) if config.fde is not None and config.fde.enabled else None
        self._rejected_run = 0
        self._ch_prev = None  # the previous epoch's (prn, carrier present, lock count, t) per channel
        self._last_slots = None  # (PRNs, slots) of the last epoch, reused while the satellites stay
        self._next_retire = -math.inf
        self._epoch_bias = None  # (channels, slots) of the last epoch's pseudoranges
        self._epoch_z = None  # (z, bias z) per channel of the last epoch
        self._lever_gnss = np.asarray(config.lever_gnss_b, dtype=float)
        self._cols = kernel_columns(L)  # the row kernels' columns (measurements.base)
        self._lever_alt = np.asarray(config.lever_alt_b, dtype=float)
        self._slot_ch_cache = None  # (prn row, slot per channel) of the last epoch
        z0, z3 = np.zeros(0), np.zeros((0, 3))
        self._no_obs = (np.zeros(0, dtype=np.int64), z3, z3, z0, z0, z0, z0, z0, z0, z0, z0, z0, np.zeros(0, dtype=bool),
                        np.zeros(0, dtype=np.int64))
        self._chi2 = np.zeros(1) if self.monitor is None else np.array(
            [0.0] + [chi2_threshold(config.fde.epoch_pfa, m) for m in range(1, 65)])
        self._mode_prev = None
        self._sky = None  # "none", "few", "ok": for the outage / partial-sky events
        self._sky_since = self.t
        self._structured = PG.structure_ok(F0, self._idx)
        # ---- delta range (measurements.delta_range): switch, floor, wavelength; the previous epoch's record
        self._dr_par = np.array([float(config.delta_range), config.delta_range_floor_m, LAMBDA_L1])
        self._dr_rec = (np.full((0, N_REC_CH), np.nan), np.full(N_REC_RX, np.nan))

    def _dr_args(self, obs, k: int | None) -> tuple:
        """The ``dr`` argument of the fused correction at epoch ``k`` of ``obs`` (None: no epoch)."""
        if k is None:
            return self._dr_par, np.zeros(0), self._dr_rec[0], self._dr_rec[1]
        S = obs.prn.shape[1]
        if self._dr_rec[0].shape[0] != S:
            self._dr_rec = (np.full((S, N_REC_CH), np.nan), np.full(N_REC_RX, np.nan))
        return (self._dr_par, np.ascontiguousarray(obs.carrier_phase_cyc[k], dtype=float), self._dr_rec[0],
                self._dr_rec[1])

    # ------------------------------------------------------------------ prediction
    def _gravity(self) -> tuple[np.ndarray, np.ndarray]:
        """Gravity (3,) and its gradient (3, 3) near the current position (cached)."""
        if np.linalg.norm(self.pos_e - self._grad_at) > _GRADIENT_REFRESH_M:
            self._grad = earth.gravity_gradient_e(self.pos_e)
            self._g = earth.gravity_e(self.pos_e)
            self._grad_at = self.pos_e.copy()
        return self._g, self._grad

    def predict(self, imu: ImuSamples, filled=None) -> strapdown.NavSolution | None:
        """Mechanise over the increments of ``imu`` (which must start at ``self.t``) and
        propagate the covariance to their end. ``filled`` (N,) bool marks increments that were
        held in place of missing or non-finite samples (:func:`~.integrity.sanitize_imu`):
        their duration widens the velocity and attitude covariance (the config's
        ``imu_gap_*``). Returns the strapdown solution over the chunk (at the increment
        boundaries) or None for an empty chunk."""
        self.feedback()
        n_inc = len(imu)
        if n_inc == 0:
            return None
        t = np.asarray(imu.t, dtype=float)
        if abs(t[0] - self.t) > 1e-9:
            raise ValueError(f"predict: the IMU chunk starts at t={t[0]}, the filter is at t={self.t}")
        inv_ta, inv_tg, inv_talt = self._inv_tau
        cfg = self.config
        g_e, grad = self._gravity()
        DT = t[-1] - t[0]
        decay = qd_b = _NO_DECAY
        if self.nb:
            d = math.exp(-DT * self._bias_inv_tau)
            active = self.slot_prn >= 0
            decay = np.where(active, d, 1.0)
            qd_b = np.where(active, self._slot_sigma2 * (1.0 - d * d), 0.0)
            self.range_bias *= decay
        if self.n_isb:  # the inter-system biases: random walks (M-78)
            decay = np.r_[decay, np.ones(self.n_isb)]
            qd_b = np.r_[qd_b, np.full(self.n_isb, self._isb_q * DT)]
        if self._structured:  # the kernels called directly (the arrays are known good)
            dth_c = np.empty((n_inc, 3))
            dv_c = np.empty((n_inc, 3))
            PG._compensate_kernel(t, imu.dtheta_b, imu.dvel_b, self.t, self.ba, self.bg, inv_ta, inv_tg, dth_c, dv_c)
            nav = strapdown.integrate(_ECEF, strapdown.NavState(self.pos_e, self.vel_e, self.C_e_b),
                                      ImuSamples(t, dth_c, dv_c), self._prev)
            n_st = -(-n_inc // cfg.imu_per_step)
            fsf, C_mid, dts, qq = np.empty((n_st, 3)), np.empty((n_st, 3, 3)), np.empty(n_st), np.empty(2)
            PG._step_inputs_kernel(t, nav.fsf_f, nav.C_f_b, dth_c, cfg.imu_per_step, g_e, cfg.gyro_sf_misalign,
                                   cfg.accel_sf_misalign, cfg.sf_misalign_tau_s, fsf, C_mid, dts, qq)
            q_att, q_vel = qq[0], qq[1]
        else:
            dth_c, dv_c = PG.compensate_increments(t, imu.dtheta_b, imu.dvel_b, self.t, self.ba, self.bg, inv_ta,
                                                   inv_tg)
            nav = strapdown.integrate(_ECEF, strapdown.NavState(self.pos_e, self.vel_e, self.C_e_b),
                                      ImuSamples(t, dth_c, dv_c), self._prev)
            fsf, C_mid, dts, q_att, q_vel = PG.step_inputs(t, nav.fsf_f, nav.C_f_b, dth_c, cfg.imu_per_step, g_e,
                                                           cfg.gyro_sf_misalign, cfg.accel_sf_misalign,
                                                           cfg.sf_misalign_tau_s)
        if filled is not None and np.any(filled):  # held IMU samples: unknown change of the inputs
            gap = float(np.sum(np.diff(t)[np.asarray(filled, dtype=bool)]))
            ga, gg = cfg.imu_gap_accel_mps2 * gap, cfg.imu_gap_rate_radps * gap
            q_vel += ga * ga
            q_att += gg * gg
        if self._structured:
            P = np.empty_like(self.P)
            PG._propagate_struct_kernel(self.P, self._F0, grad, fsf, C_mid, dts, DT, self._q, q_vel, q_att, decay, qd_b,
                                        P)
            self.P = P
        else:
            self.P = PG.propagate_covariance(self.P, self._F0, self._idx, grad, fsf, C_mid, dts, DT, self._q, q_vel,
                                             q_att, None if self.n == LAYOUT.n else decay,
                                             None if self.n == LAYOUT.n else qd_b,
                                             structured=False)

        self.pos_e = nav.pos_f[-1].copy()
        self.vel_e = nav.vel_f[-1].copy()
        self.C_e_b = nav.C_f_b[-1].copy()
        self.ba = self.ba * math.exp(-DT * inv_ta)
        self.bg = self.bg * math.exp(-DT * inv_tg)
        self._sc[3] *= math.exp(-DT * inv_talt)
        self._sc[0] += self._sc[1] * DT
        self._prev = (dth_c[-1].copy(), dv_c[-1].copy())
        k_last = (n_inc - 1) // cfg.imu_per_step * cfg.imu_per_step
        self.omega_ib_b = dth_c[k_last:].sum(axis=0) / dts[-1]
        self.t = float(t[-1])
        return nav

    # ------------------------------------------------------------------ corrections
    def context(self, t_meas: float | None = None) -> NavContext:
        """The nav context at ``t_meas`` (default: now), linearly extrapolated over the small
        offset between the measurement and the filter time (position and clock)."""
        dt = 0.0 if t_meas is None else float(t_meas) - self.t
        if abs(dt) > _MAX_TIME_OFFSET_S:
            raise ValueError(f"measurement at t={t_meas} is {dt:+.3f} s from the filter time {self.t}; predict first")
        t = self.t + dt
        interval = None if self._t_prev_epoch is None or t <= self._t_prev_epoch else t - self._t_prev_epoch
        if interval is not None and self.epoch_interval_s is not None and interval > 1.5 * self.epoch_interval_s:
            interval = None  # receiver epochs missing: the rates' mean clock rate is not over this interval
        return NavContext(self.pos_e + self.vel_e * dt, self.vel_e, self.C_e_b, self.omega_ib_b,
                          self.clock_bias + self.clock_drift * dt, self.clock_drift, self.alt_bias,
                          self.clock_bias_prev, interval)

    def _isb_channels(self, prn: np.ndarray) -> np.ndarray:
        """Index into the bias states of each channel's inter-system bias (S,) (-1: none, the
        reference system's channels and empty ones)."""
        if not self.n_isb:
            return np.full(len(prn), -1, dtype=np.int64)
        sys_k = np.clip(prn // SYSTEM_STRIDE, 0, _N_SYSTEMS - 1)
        return np.where(prn >= 0, self._isb_index[sys_k], -1).astype(np.int64)

    def _initialize_clock(self, ctx: NavContext, obs: GnssObservations, k: int) -> None:
        """Clock bias and drift from the median residuals of the epoch at the current state
        (the clock from the reference system's channels; each inter-system bias from its
        system's median residual against that clock, (M-79))."""
        L = LAYOUT
        ch = np.flatnonzero(self.pseudorange.usable(obs, k))
        if ch.size == 0:
            return
        ctx.clock_bias_m = ctx.clock_drift_mps = 0.0
        res = obs.pseudorange_m[k, ch] - self.pseudorange.predict(ctx, obs, k, ch)
        if self.n_isb:
            isb_ch = self._isb_channels(obs.prn[k, ch].astype(np.int64))
            ref = isb_ch < 0
            if not ref.any():
                return  # no satellite of the reference system yet: wait for one
            self.clock_bias = float(np.median(res[ref]))
            for j in range(self.n_isb):
                own = isb_ch == self.nb + j
                if own.any():
                    self.isb[j] = float(np.median(res[own])) - self.clock_bias
        else:
            self.clock_bias = float(np.median(res))
        chr_ = np.flatnonzero(self.pseudorange_rate.usable(obs, k))
        if chr_.size:  # the drift as an instantaneous rate: good to the clock's short-term noise
            instantaneous = replace(self.pseudorange_rate, clock_mean_rate=False)
            self.clock_drift = float(np.median(obs.pseudorange_rate_mps[k, chr_] - instantaneous.predict(ctx, obs, k, chr_)))
        ctx.clock_bias_m, ctx.clock_drift_mps = self.clock_bias, self.clock_drift
        for blk, sigma in ((L.clock_bias, self.config.clock_bias_sigma0_m), (L.clock_drift, self.config.clock_drift_sigma0_mps)):
            self.P[blk, :] = 0.0
            self.P[:, blk] = 0.0
            self.P[blk, blk] = sigma**2
        self._t_prev_epoch = None  # no valid previous clock for this epoch's mean-rate term
        self.clock_initialized = True


    # -------------------------------------------------------------- GNSS epoch
    def _sky_event(self, t: float, n_used: int) -> None:
        state = "none" if n_used == 0 else ("few" if n_used < 4 else "ok")
        prev = self._sky
        if state == prev:
            return
        dur = t - self._sky_since
        if prev is not None:
            if prev == "none":
                self.events.add(t, "gnss_recovered", f"{n_used} pseudoranges after {dur:.1f} s without")
            elif prev == "few" and state == "ok":
                self.events.add(t, "enough_satellites", f"{n_used} pseudoranges after {dur:.1f} s with fewer than 4")
        if state == "none" and prev is not None:
            self.events.add(t, "gnss_outage", "no usable pseudorange: coasting on the IMU (and the altimeter)")
        elif state == "few" and prev != "few":
            self.events.add(t, "few_satellites", f"{n_used} usable pseudoranges")
        self._sky = state
        self._sky_since = t

    def update_gnss(self, k: int, obs: GnssObservations) -> UpdateStats:
        """Sequential gated updates with the pseudoranges, then the pseudorange rates, of
        epoch ``k`` of ``obs`` (no feedback yet), after the satellite FDE
        (:mod:`~micronav.estimation.integrity`)."""
        return self.correct(obs, (k,))

    def update_altimeter(self, height_m: float, sigma_m: float, t_meas: float | None = None) -> UpdateStats:
        """Gated scalar update with one altimeter sample (height above terrain, its sigma)."""
        return self.correct(alt=((height_m, sigma_m, t_meas),))

    def correct(self, obs: GnssObservations | None = None, epochs=(), alt=(), scalars=()) -> UpdateStats:
        """Every correction at the current node (no feedback yet): for each receiver epoch
        ``k`` in ``epochs`` of ``obs`` its pseudoranges then its rates, after the satellite FDE
        (:mod:`~micronav.estimation.integrity`); then the altimeter samples ``alt``, each
        ``(height_m, sigma_m, t_meas)`` -- the m + 1 sequential scalar updates of docs/model.md §9.4, (M-37); then the
        samples ``scalars`` of registered scalar models, each ``(model, sample, t_meas)``
        (:func:`micronav.estimation.measurements.scalar_model`)."""
        epochs = tuple(epochs)
        alt = tuple(alt)
        scalars = tuple(scalars)
        if alt and self.altimeter is None:
            raise ValueError("altimeter update needs a terrain: MainFilter(..., terrain=callable(lat, lon))")
        if not epochs:
            return self._node_fast(None, -1, alt, scalars)
        if len(epochs) == 1:
            return self._node_fast(obs, int(epochs[0]), alt, scalars)
        stats = UpdateStats()
        for i, k in enumerate(epochs):
            last = i == len(epochs) - 1
            stats = stats.plus(self._node_fast(obs, int(k), alt if last else (), scalars if last else ()))
        return stats

    def _scalar_rows(self, scalars):
        """Rows ``(y, H (m, n), R)`` of the samples of registered scalar models (each model's
        ``linearize`` of a :class:`~micronav.estimation.measurements.base.ScalarContext`)."""
        m = len(scalars)
        y, H, R = np.empty(m), np.zeros((m, self.n)), np.empty(m)
        i = 0
        for model, sample, tm in scalars:
            measurements.scalar_model(model)
            lin = model.linearize(ScalarContext(self.context(tm), sample))
            if lin is None:
                continue
            h = np.asarray(lin.H, dtype=float)
            y[i], H[i, : h.shape[0]], R[i] = lin.y, h, lin.R
            i += 1
        return y[:i], np.ascontiguousarray(H[:i]), R[:i]

    def _node_fast(self, obs, k: int, alt, scalars=()) -> UpdateStats:
        """:meth:`correct` for one receiver epoch (or none: ``obs`` None), the altimeter samples
        joining it and the scalar samples of the node, through the fused kernel
        :func:`.correction_kernel._correct_kernel`."""
        cfg = self.config
        mon = self.monitor
        has = obs is not None
        if has:
            t = float(obs.t[k])
            dt_ctx = t - self.t
            if abs(dt_ctx) > _MAX_TIME_OFFSET_S:
                raise ValueError(f"measurement at t={t} is {dt_ctx:+.3f} s from the filter time {self.t}; predict first")
            mode = int(obs.mode[k])
            if self._mode_prev is not None and mode != self._mode_prev:
                self.events.add(t, "receiver_mode", f"{self._mode_prev} -> {mode}")
            self._mode_prev = mode
            if not self.clock_initialized:
                self._initialize_clock(self.context(t), obs, k)
            tp = self._t_prev_epoch
            interval = math.nan if tp is None or t <= tp else t - tp
            if self.epoch_interval_s is not None and interval > 1.5 * self.epoch_interval_s:
                interval = math.nan
            if self.nb and t >= self._next_retire:
                self._retire_slots(t)
                self._next_retire = t + 1.0
            prn = obs.prn[k].astype(np.int64, copy=False)
            S = len(prn)
            slot_ch = self._slot_channels(prn, obs.elevation[k], t) if self.nb else np.full(S, -1, dtype=np.int64)
            isb_ch = self._isb_channels(prn)
            if mon is not None and mon.any_excluded:
                quar_ch = (prn >= 0) & mon.excluded(np.maximum(prn, 0))
            else:
                quar_ch = np.zeros(S, dtype=bool)
            if self._ch_prev is None or len(self._ch_prev[0]) != S:
                self._ch_prev = (np.full(S, -1, dtype=np.int64), np.zeros(S, dtype=bool), np.zeros(S, dtype=np.int64),
                                 math.nan)
            pp, pph, pl, pt = self._ch_prev
            prev_valid = tp is not None and pt == tp
            row = (prn, obs.sat_pos_e[k], obs.sat_vel_e[k], obs.sat_clk_s[k], obs.sat_clk_drift[k], obs.iono_m[k],
                   obs.tropo_m[k], obs.elevation[k], obs.pseudorange_m[k], obs.pseudorange_rate_mps[k],
                   obs.sigma_pr_m[k], obs.sigma_prr_mps[k], np.isfinite(obs.carrier_phase_cyc[k]),
                   obs.lock_count[k].astype(np.int64, copy=False))
        else:
            t, dt_ctx, interval, S = self.t, 0.0, math.nan, 0
            row, slot_ch, quar_ch, isb_ch = self._no_obs, _NO_SLOT, _NO_QUAR, _NO_SLOT
            prn = row[0]
            pp, pph, pl, pt, prev_valid = _NO_SLOT, _NO_QUAR, _NO_SLOT, math.nan, False
        ma = len(alt)
        if ma:
            a_h = np.empty(ma)
            a_lat = np.empty(ma)
            a_lon = np.empty(ma)
            a_ter = np.empty(ma)
            a_meas = np.empty(ma)
            a_sig = np.empty(ma)
            lever_e = np.empty(3)
            matvec3(self.C_e_b, self._lever_alt, lever_e)
            keep = np.ones(ma, dtype=bool)
            for a, (h, sg, tm) in enumerate(alt):
                d = 0.0 if tm is None else float(tm) - self.t
                if abs(d) > _MAX_TIME_OFFSET_S:
                    raise ValueError(f"measurement at t={tm} is {d:+.3f} s from the filter time {self.t}; predict first")
                la, lo, hh = ecef_to_geodetic_point(self.pos_e + self.vel_e * d + lever_e)
                a_lat[a], a_lon[a], a_h[a] = la, lo, hh
                a_ter[a] = float(self.altimeter.terrain(la, lo))
                a_meas[a], a_sig[a] = h, sg
                keep[a] = math.isfinite(h) and math.isfinite(sg)
            if not keep.all():
                a_h, a_lat, a_lon, a_ter, a_meas, a_sig = (v[keep] for v in (a_h, a_lat, a_lon, a_ter, a_meas, a_sig))
                ma = len(a_h)
        else:
            lever_e = _ZERO3
            a_h = a_lat = a_lon = a_ter = a_meas = a_sig = _EMPTY_ROWS[0]
        flag_ch = np.empty(S, dtype=np.int8)
        z_ch = np.empty(S)
        bz_ch = np.empty(S)
        prr_flag_ch = np.empty(S, dtype=np.int8)
        slip_ch = np.empty(S, dtype=bool)
        alt_flag = np.empty(ma, dtype=np.int8)
        sc_y, sc_H, sc_R = self._scalar_rows(scalars) if scalars else _NO_SCALARS
        st = np.empty(KU.N_STATS)
        info = np.zeros(5, dtype=np.int64)
        g_pos, g_neg = (mon.g_pos, mon.g_neg) if mon is not None else (_NO_CUSUM, _NO_CUSUM)
        fde = cfg.fde if mon is not None else None
        on = fde is not None
        gate2 = cfg.gate_nsigma**2 if math.isfinite(cfg.gate_nsigma) else math.inf
        if on and prn.size and np.max(prn) >= len(g_pos):
            mon._ensure(prn)
            g_pos, g_neg = mon.g_pos, mon.g_neg
        status = CK._correct_kernel(
            self.pos_e, self.vel_e, self.C_e_b, self.omega_ib_b, self._sc, self._bias, self.P, self.dx, has,
            dt_ctx, interval, t, t - self.t, self._lever_gnss, earth.OMEGA_IE_E, C_LIGHT, self._cols, LAYOUT.n, *row,
            pp, pph, pl, prev_valid, slot_ch, isb_ch, self._slot_sigma2, self._slot_seen, cfg.range_bias_sigma_m,
            cfg.range_bias_iono_m, quar_ch, a_h, a_lat, a_lon, a_ter, a_meas, a_sig, lever_e, cfg.alt_floor_m,
            cfg.pr_floor_m, cfg.prr_floor_mps, cfg.floor_elevation_scaling, cfg.elevation_mask_rad,
            cfg.prr_clock_mean_rate, cfg.use_pseudorange_rate, gate2, cfg.min_satellites, on, self._chi2,
            fde.w_threshold if on else 0.0, fde.max_exclusions if on else 0, fde.cusum_k if on else 0.0,
            fde.cusum_h if on else math.inf, fde.bias_z if on else math.inf, g_pos, g_neg, self._pr_infl, flag_ch, z_ch,
            bz_ch, prr_flag_ch, slip_ch, alt_flag, sc_y, sc_H, sc_R, np.empty(len(sc_y), dtype=np.int8), st, info,
            self._dr_args(obs, k if has else None))
        if not has:
            return _stats(st)
        return self._node_post(obs, k, t, status, interval, tp, prn, slot_ch, quar_ch, flag_ch, z_ch, bz_ch, slip_ch,
                               st, info, pp, pph, pl)

    def _node_post(self, obs, k, t, status, interval, tp, prn, slot_ch, quar_ch, flag_ch, z_ch, bz_ch, slip_ch, st,
                   info, pp, pph, pl) -> UpdateStats:
        """What :meth:`_node_fast` does after the fused kernel for a receiver epoch (also the
        compiled loop's hand-back, :mod:`.loop_kernel`): the epoch's
        records, the events, the FDE bookkeeping, the sky state."""
        cfg = self.config
        mon = self.monitor
        out = _stats(st)
        self._ch_prev = (pp, pph, pl, t)
        self._t_prev_epoch = t
        self._epoch_z = (z_ch, bz_ch)
        if self.nb:
            has_row = flag_ch != -9
            self._epoch_bias = (np.flatnonzero(has_row), slot_ch[has_row])
        # ---- events and integrity bookkeeping (rare)
        if info[CK.IN_SLIPS]:
            for c in np.flatnonzero(slip_ch):
                self.events.add(t, "cycle_slip", f"PRN {int(prn[c])}: lock count restarted "
                                                 f"({int(obs.lock_count[k, c])}); rate across the slip discarded")
        if mon is not None and (info[CK.IN_ALARMS] or info[CK.IN_QUAR] or status == KU.EPOCH_REJECTED or self._rejected_run):
            self._fde_bookkeeping(t, status, prn, flag_ch, z_ch, bz_ch, slot_ch, quar_ch, st)
        n_pr = int(st[KU.ST_PR_USED] + st[KU.ST_PR_REJ]) if status == KU.EPOCH_OK else 0
        self._sky_event(t, n_pr)
        if cfg.use_pseudorange_rate and cfg.prr_clock_mean_rate and status == KU.EPOCH_OK and math.isnan(interval) \
                and tp is not None:
            out = out._replace(prr_discarded=int(np.sum(self.pseudorange_rate.usable(obs, k))))
        return out

    def _fde_bookkeeping(self, t, status, prn, flag_ch, z_ch, bz_ch, slot_ch, quar_ch, st) -> None:
        """After the fused kernel: quarantine the alarmed satellites, run the probation of the
        excluded ones, count rejected epochs (and reset after too many)."""
        mon = self.monitor
        cfg = self.config.fde
        for c in np.flatnonzero(flag_ch == KU.ALARMED):
            p = int(prn[c])
            detail = mon.alarm_detail(p, float(z_ch[c]), float(bz_ch[c]))
            mon.start_quarantine(p, t)
            if self.nb and slot_ch[c] >= 0:
                self._reset_slot(int(slot_ch[c]), float(self._slot_sigma2[slot_ch[c]]))
            self.events.add(t, "satellite_fault", f"{detail}; excluded for {cfg.quarantine_s:g} s")
        qc = np.flatnonzero(quar_ch & (flag_ch == KU.QUARANTINED))
        if qc.size:
            for i, detail in mon.probation(prn[qc], z_ch[qc], t):
                self.events.add(t, "satellite_readmitted", detail)
        if status == KU.EPOCH_REJECTED:
            self._rejected_run += 1
            if self._rejected_run == 1:
                self.events.add(t, "gnss_epoch_rejected", f"chi2 {st[KU.ST_T]:.1f} of the pseudoranges too large "
                                                          f"after {cfg.max_exclusions} exclusions")
            if self._rejected_run >= cfg.reset_after:
                self._gnss_reset(t)
        else:
            self._rejected_run = 0

    def _gnss_reset(self, t: float) -> None:
        """After ``reset_after`` rejected epochs in a row: the clock and the position and
        velocity are widened to the reset sigmas (their correlations dropped), so that the
        measurements are accepted again."""
        L = LAYOUT
        c = self.config
        for blk, sigma in ((L.pos, c.reset_pos_sigma_m), (L.vel, c.reset_vel_sigma_mps),
                           (L.clock_bias, c.clock_bias_sigma0_m), (L.clock_drift, c.clock_drift_sigma0_mps)):
            self.P[blk, :] = 0.0
            self.P[:, blk] = 0.0
            self.P[blk, blk] = np.eye(blk.stop - blk.start) * sigma**2
        self.events.add(t, "gnss_reset", f"{self._rejected_run} epochs rejected in a row: position, velocity and "
                                          f"clock covariance widened")
        self._rejected_run = 0

    def feedback(self) -> None:
        """Closed loop: apply the error estimate to the nav state, biases, clock and range
        biases; reset it.

        ``C = exp([phi x]) C_hat`` inverts ``C_hat = (I - [phi x]) C``. The covariance is kept
        as it is: the reset's Jacobian differs from I by [dphi x] / 2 (second order).
        """
        KU._feedback_kernel(self.pos_e, self.vel_e, self.C_e_b, self.ba, self.bg, self.omega_ib_b, self._sc,
                            self._bias, self.dx, self._cols)

    def checkpoint(self) -> tuple:
        """What :meth:`restore` needs to undo a correction (the state before it)."""
        return (self.P.copy(), self.dx.copy(), self._sc.copy(), self._t_prev_epoch)

    def restore(self, cp: tuple) -> None:
        self.P, self.dx, self._sc, self._t_prev_epoch = cp[0].copy(), cp[1].copy(), cp[2].copy(), cp[3]

    def state_vector(self) -> np.ndarray:
        """(ba, bg, clock bias, drift, clock bias at the previous epoch, alt bias) as one (10,)
        array (the non-nav estimates)."""
        return np.concatenate((self.ba, self.bg, self._sc))
