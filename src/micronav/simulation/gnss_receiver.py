"""GNSS receiver measurement simulation, truth side (docs/model.md §5; §11 item 6).

:func:`simulate_gnss` turns a true antenna trajectory into what a multichannel GPS receiver
delivers (:class:`micronav.core.types.GnssObservations`): per channel and epoch the L1 C/A
code pseudorange, carrier phase and pseudorange rate (Doppler), C/N0, the receiver's own
sigmas and lock counts, the broadcast satellite states and the receiver's model corrections;
:func:`simulate_gnss_with_truth` also returns every truth component (:class:`GnssTruth`)
and, with ``dual_frequency``, the L2 measurements (:class:`GnssL2Observations`; the shared
observation type has no L2 fields).

Measurement equations (receive time ``t``, GPS time ``gps_time0 + t``; channel of satellite
``s``)::

    P   = rho + c (dt_r - dt_s) + I + T + d_shapiro + m_P + e_P                   (m)
    Phi = (rho + c (dt_r - dt_s) - I + T + d_shapiro + m_Phi + e_Phi) / lambda + N (cycles)
    Pdot = rho_dot + D[c (dt_r - dt_s) - I + T + d_shapiro + m_Phi] + e_Pdot       (m/s)

* ``rho = |R3(w tau) r_s(t - tau) - r_r(t)|`` the geometric range with the light-time
  equation solved (3 fixed-point iterations, converged to < 1e-12 s) for the **true**
  satellite position, and the Earth rotation during the flight ``tau`` applied
  (:func:`micronav.gnss.models.earth_rotation`). ``rho_dot`` is its exact time derivative,
  ``u . (R3 v_s - v_r) / (1 + u . (R3 v_s + w x R3 r_s) / c)`` (the ``1 - tau_dot`` factor of
  the transmit time and the rotation rate of ``R3`` are kept: each is ~1 cm/s).
* ``D[x]`` is the mean rate of ``x`` over the last epoch, ``(x_k - x_{k-1}) / dt``: the
  carrier loop measures how the phase advanced, and white frequency noise of the oscillator
  has no instantaneous value. The geometric part is instantaneous, unless the hard world's
  ``gnss_rate_from_phase`` (``hard``, :mod:`.gnss_atmosphere`, (M-72)) makes it ``D[rho]`` too.
  ``hard`` also adds the daytime ionosphere, the troposphere at altitude and the satellite
  clocks' white frequency noise ((M-73)-(M-76)) to the truth, after the atmosphere kernel,
  and the receiver oscillator's acceleration sensitivity (M-86)-(M-87) to ``dt_r``.
* Carrier phase sign as RINEX and the real receiver data in ``tests/data/gnss``:
  ``lambda Phi`` follows the pseudorange (it *increases* with range), ``Pdot = -lambda f_D``.
  (The docstring of :class:`~micronav.core.types.GnssObservations` says "decreases": that
  contradicts RINEX and the data; this module follows the data.)
* ``N`` a random integer per satellite, constant until a slip (changed by a nonzero
  integer) or a loss of carrier lock (a new random integer at re-lock).

Truth error sources (each on by default, each switched off by a zero magnitude)
-----------------------------------------------------------------------------
* receiver clock ``dt_r``: oscillator with Allan-variance coefficients h0, h-1, h-2
  (:func:`micronav.simulation.gnss_errors.simulate_oscillator`: exact two-state model plus a
  flicker bank), preset ``tcxo`` by default; initial bias and frequency random.
* satellite orbit: true position = broadcast + a smooth random error in radial / along /
  cross-track axes (0.3, 0.8, 0.5 m, 2 h correlation: ~1 m 3-D, the size of broadcast-vs-
  precise differences, e.g. Montenbruck et al., GPS Solutions 19, 2015); satellite clock:
  true = broadcast + a smooth error of 1.5 ns (1 h). The observations carry the
  *broadcast* values (``sat_pos_e``, ``sat_clk_s``), the measurements the true ones.
  Where the receiver switches to a new broadcast set (new Toe, every ~2 h; at 02:00 GPS, the
  start of the paper scenarios, at the second epoch) the broadcast jumps by cm (clock) to dm
  (orbit) and the truth does not: it continues the previous set's truth, offset by the sum
  of the jumps since the first set (:func:`_set_change_offsets`), so the carrier phase and
  the pseudorange rate stay continuous and the broadcast error changes by the jump.
* ionosphere (code delayed, carrier advanced): the Klobuchar delay (broadcast alpha/beta,
  or the defaults below when the source has none) times ``1 + eps``, ``eps`` a smooth field
  over the ionospheric pierce point (thin shell, 350 km) and time, 30 % RMS, 1000 km and 2 h
  correlation: nearby pierce points share their error. L2: ``(f1/f2)^2`` times L1.
* troposphere: Saastamoinen + MOPS mapping (:func:`micronav.gnss.models.tropo_delay_m`) plus a
  zenith residual of 3 cm RMS (a smooth field over position and time, 100 km, 1 h), scaled
  by ``exp(-h / 3000 m)`` and mapped with the same mapping function.
* Shapiro delay ``2 GM/c^2 ln((r_s + r_r + rho) / (r_s + r_r - rho))`` (~2 cm; no receiver
  model corrects it).
* multipath: per satellite and frequency, a first-order Gauss-Markov process (30 s) with an
  elevation-dependent sigma ``floor + amp exp(-el / 15 deg)``: code 0.05 + 0.5 m, carrier
  0.5 + 5 mm.
* thermal noise from C/N0 through the DLL / PLL / FLL formulas
  (:mod:`micronav.simulation.gnss_errors`), each a Gauss-Markov process with the loop's
  correlation time ``1 / (4 B_n)``; C/N0 from a link budget with the elevation-dependent
  antenna gain (:class:`~micronav.simulation.jamming.AntennaPattern`) and, with a jammer,
  the effective C/N0 (:mod:`micronav.simulation.jamming`).
* cycle slips (mode 0 only): random at ``slip_rate_hz`` per channel, plus forced ones with
  the Costas-loop hazard ``forced_slip_scale / T_slip(sigma)`` of the total phase jitter
  (thermal, other, and a third of the dynamic-stress error of the line-of-sight jerk); the
  hazard climbs steeply near the PLL threshold. A loop overstressed by the 3-sigma rule
  (``3 sigma_total > 45 deg``) loses the carrier (mode 1). Each slip resets
  ``lock_count`` to 0 and changes ``N`` by a nonzero integer (P(|dN| = k) = 2^-k).

What the receiver reports about itself: ``sigma_pr_m`` the DLL thermal sigma; ``sigma_prr_mps``
the sigma of the carrier-derived rate (mode 0: ``sqrt(2) sigma_PLL lambda / (2 pi dt)``) or of
the FLL rate (mode 1); ``iono_m`` / ``tropo_m`` its model corrections (Klobuchar, Saastamoinen);
``sat_clk_s`` the broadcast clock of the L1 C/A user (``af0..af2`` + relativistic term - TGD).
The truth residuals are not told.

Receiver modes (per epoch ``mode``, and per channel in :class:`GnssTruth`): see
:mod:`micronav.simulation.jamming` -- 0 full tracking, 1 carrier lost (pseudorange and FLL
rate only), 2 code lost (nothing).

Channels: ``n_channels`` (12); a satellite keeps its channel while it stays above the mask;
a freed channel takes the highest new satellite. Time tags are true GPS time (the receiver
clock error appears only in the measurements).

The antenna on the aircraft (optional ``antenna``, :mod:`micronav.simulation.gnss_antenna`,
(M-67)-(M-70)): the gain and the fuselage and wing shadow at the antenna's elevation in body
axes, the phase wind-up, the phase-centre variation and the airframe multipath enter through
three hooks (the block's geometry, the link budget, the code and carrier terms); undetected
and half-cycle slips (optional ``slips``, (M-71)) are applied to each block's output.

Limitations: without ``antenna`` the antenna axis is the local vertical (no attitude input);
the satellite transmit-power variation with off-nadir angle, C/N0 fading and receiver clock
steering are not modelled.

Implementation (docs/performance.md): :func:`_simulate` draws every random array first, in
the order of the whole-run numpy simulation the whole-run oracle (tests/reference/gnss_receiver.py) (kept as the
reference), then runs over the epochs in blocks of :data:`_BLOCK_EPOCHS` with numba kernels
(:mod:`micronav.simulation._gnss_kernels`; numpy's SVML functions between them), carrying the
sequential state (Gauss-Markov paths, tracking state machine, ambiguity and lock segments,
carrier-rate differences) from block to block: the working arrays stay in the cache and time
and memory are linear in the flight length. The smooth orbit and clock errors and the
visibility sub-grid are evaluated only near satellites that may be above the mask
(:func:`_candidate_nodes`). The arrays are those of the reference bit for bit (tested).
"""

from __future__ import annotations

import math

import numpy as np

from micronav.core.earth import GM, ecef_to_geodetic
from micronav.core.units import C_LIGHT
from micronav.gnss.ephemeris import OMEGA_E_GPS, split_time
from micronav.core.types import GnssObservations
from micronav.gnss.models import (
    F_L1,
    F_L2,
    tropo_zenith_m,
)
from micronav.simulation.gnss_errors import (
    ClockSeries,
    SmoothField,
    SmoothProcess,
    GaussMarkovStream,
    costas_mean_time_to_slip,
    dbhz_to_ratio,
    gauss_markov_unit,
    simulate_oscillator,
)
from micronav.simulation import _gnss_kernels as _gk
from micronav.simulation import gnss_atmosphere as _ga
from micronav.simulation.gnss_atmosphere import GnssHardWorld
# the satellite side and the configuration are in their own modules; the names the tests,
# the oracle and the callers import from here stay importable from here
from micronav.simulation._gnss_satellites import (  # noqa: F401
    _CAND_DILATE,
    _SatTable,
    _assign_chunk,
    _candidate_nodes,
    _dilate,
    _epoch_jerk,
    _gnss_epochs,
    _gnss_epochs_step,
    _grid_state,
    _set_change_offsets,
    _transmit_state,
)
from micronav.simulation.gnss_receiver_types import (  # noqa: F401
    _CHIP_M,
    _IONO_SHELL_M,
    _NODE_S,
    _R_EARTH_MEAN,
    DEFAULT_KLOBUCHAR_ALPHA,
    DEFAULT_KLOBUCHAR_BETA,
    GnssL2Observations,
    GnssReceiverConfig,
    GnssSimulation,
    GnssTruth,
    cn0_nominal_dbhz,
)
from micronav.simulation.jamming import (
    CA_CHIP_RATE,
    ChannelTracker,
    JammerConfig,
    effective_cn0_dbhz,
    jammer_to_signal_db,
)

__all__ = [
    "GnssReceiverConfig",
    "GnssTruth",
    "GnssL2Observations",
    "GnssSimulation",
    "simulate_gnss",
    "simulate_gnss_with_truth",
    "cn0_nominal_dbhz",
    "DEFAULT_KLOBUCHAR_ALPHA",
    "DEFAULT_KLOBUCHAR_BETA",
]


def simulate_gnss_with_truth(
    antenna_pos_e,
    antenna_vel_e,
    t,
    gps_time0,
    constellation,
    config: GnssReceiverConfig,
    rng: np.random.Generator,
    jammer: JammerConfig | None = None,
    *,
    antenna=None,
    slips=None,
    hard: GnssHardWorld | None = None,
) -> GnssSimulation:
    """Simulate the receiver's output and keep the truth (see :func:`simulate_gnss`)."""
    return _simulate(antenna_pos_e, antenna_vel_e, t, gps_time0, constellation, config, rng, jammer, True,
                     antenna, slips, hard)



# --------------------------------------------------------------------------------------------
# the simulation in blocks of epochs (numba kernels; the same arrays as the whole-run oracle (tests/reference/gnss_receiver.py))
# --------------------------------------------------------------------------------------------

#: epochs per block of the simulation (51 s at 10 Hz): the block's working arrays (a few
#: dozen of (block, channels)) stay in the L2 cache whatever the flight's length
_BLOCK_EPOCHS = 512
#: rows per chunk of the visibility and multipath passes
_CHUNK_ROWS = 2048




def _with_osc_g(clock: ClockSeries, osc_g, k_ep: np.ndarray, dt: float) -> ClockSeries:
    """``clock`` (the epochs, one ``dt`` before the first included) plus the oscillator's
    acceleration-induced bias and frequency ``osc_g = (x_s, y)`` on the input grid, taken at the
    epochs ``k_ep`` (M-87); the sample before the first epoch continues it with ``y`` there."""
    x_s, y = (np.asarray(v, dtype=float)[k_ep] for v in osc_g)
    x_full = np.concatenate([[x_s[0] - y[0] * dt], x_s])
    return ClockSeries(clock.bias_s + x_full, clock.drift + np.concatenate([[y[0]], y]))


def _hard_block(hard, occ, p, el, az, lat, lon, s_rx, t_ep, h, same_prev, dt, rho_last, clk_x, W, iono_true):
    """The hard world's GNSS sources on one block's rows (in place on ``iono_true``,
    ``W['slow']``, ``W['tropo_true']``, ``W['clk_t']``); returns the carrier's geometric rate
    (:mod:`.gnss_atmosphere`, (M-72)-(M-76))."""
    ex = lambda a: np.broadcast_to(a[:, None], occ.shape)  # noqa: E731  per epoch -> (rows, channels)
    if hard.iono_day is not None:  # (M-73): the relative residual field stays as the day-to-day factor
        scale = np.where(occ, iono_true / np.where(occ, W["iono_model"], 1.0), 1.0)
        day = _ga.iono_daytime_m(hard.iono_day, ex(lat), ex(lon), el, az, ex(s_rx), ex(t_ep), scale)
        np.copyto(iono_true, np.where(occ, day, iono_true))
    if hard.tropo is not None:  # (M-75): the wet gradient, decaying with the wet profile
        g_n, g_e = hard.tropo.gradient_m
        grad = _ga.gradient_mapping(el) * (g_n * np.cos(az) + g_e * np.sin(az)) * ex(
            np.exp(-np.maximum(h, 0.0) / hard.tropo.wet_scale_height_m))
        grad = np.where(occ, grad, 0.0)
        W["tropo_true"] += grad
        W["slow"] += grad
    if clk_x is not None:  # (M-76): the satellite's clock runs ahead by x: the range shortens by c x
        x = np.where(occ, np.take_along_axis(clk_x, p, axis=1), 0.0)
        W["clk_t"] += x
        W["slow"] -= C_LIGHT * x
    if hard.rate_from_phase:
        return _ga.epoch_mean_rate(W["rho"], W["rho_dot"], same_prev, dt, rho_last)
    return W["rho_dot"]


def _simulate(antenna_pos_e, antenna_vel_e, t, gps_time0, constellation, config, rng, jammer,
              keep_truth: bool, antenna=None, slips=None, hard: GnssHardWorld | None = None) -> GnssSimulation:
    """The simulation in blocks of :data:`_BLOCK_EPOCHS` epochs (numba kernels and numpy's
    transcendental functions between them; the arrays of the whole-run oracle (tests/reference/gnss_receiver.py) bit for
    bit). ``keep_truth`` False skips the :class:`GnssTruth` (then None)."""
    pos_in = np.asarray(antenna_pos_e, dtype=float)
    vel_in = np.asarray(antenna_vel_e, dtype=float)
    t_in = np.asarray(t, dtype=float)
    if pos_in.shape != vel_in.shape or pos_in.ndim != 2 or pos_in.shape[1] != 3 or pos_in.shape[0] != t_in.shape[0]:
        raise ValueError(
            f"antenna_pos_e and antenna_vel_e must be (N, 3) with N = len(t) = {t_in.shape[0]}, "
            f"got {pos_in.shape}, {vel_in.shape}"
        )
    if not isinstance(config, GnssReceiverConfig):
        raise ValueError(f"config must be a GnssReceiverConfig, got {type(config).__name__}")
    k_ep, dt_in = _gnss_epochs_step(t_in, config.rate_hz)
    if k_ep.size < 2:
        raise ValueError(f"t spans {t_in[-1] - t_in[0]} s: the receiver needs at least two epochs "
                         f"({1.0 / config.rate_hz} s apart at rate_hz = {config.rate_hz})")
    dt = 1.0 / config.rate_hz
    t_ep = t_in[k_ep]
    pos_rx = np.ascontiguousarray(pos_in[k_ep])
    vel_rx = np.ascontiguousarray(vel_in[k_ep])
    if vel_in.shape[0] >= 3:
        jerk_rx = np.empty((k_ep.size, 3))
        _gk.epoch_jerk(np.ascontiguousarray(vel_in), dt_in, k_ep, jerk_rx)
    else:
        jerk_rx = np.ascontiguousarray(_epoch_jerk(vel_in, dt_in, k_ep))
    m_ep = t_ep.size
    n_ch = int(config.n_channels)
    if isinstance(gps_time0, tuple):
        week0, sow0 = int(gps_time0[0]), float(gps_time0[1])
    else:
        w, s = split_time(float(gps_time0))
        week0, sow0 = int(w), float(s)
    s_rx = sow0 + t_ep
    prns = np.asarray(constellation.prns, dtype=np.int64)
    n_prn = prns.size
    c = np.ascontiguousarray

    # ---- satellite tables on the 1 s node grid (as the whole-run oracle (tests/reference/gnss_receiver.py)) ------------------
    g0 = math.floor(s_rx[0] - 0.2) - 1.0
    g1 = math.ceil(s_rx[-1]) + 2.0
    s_nodes = np.arange(g0, g1 + 0.5 * _NODE_S, _NODE_S)
    pos_g, vel_g, valid_g, rows_nodes = _grid_state(constellation, prns, s_nodes, week0)
    if rows_nodes is not None:
        rows_nodes = c(rows_nodes, dtype=np.int64)
    valid_b = valid_g & np.all(np.isfinite(pos_g), axis=-1)
    pos_b = np.where(valid_b[..., None], pos_g, 0.0)
    vel_b = np.where(valid_b[..., None], vel_g, 0.0)
    del pos_g, vel_g, valid_g
    zeros = np.zeros(valid_b.shape)
    cand_base = _candidate_nodes(pos_b, vel_b, valid_b, s_nodes, s_rx, pos_rx, vel_rx,
                                 float(config.elevation_mask_rad))
    cand = _dilate(cand_base, _CAND_DILATE)
    orbit_err = SmoothProcess.draw(rng, (n_prn, 3), np.array(config.orbit_error_rac_m), config.orbit_error_tau_s)
    d_rac = c(orbit_err.value(s_nodes - s_nodes[0], where=cand))
    d_e = np.empty(d_rac.shape)
    _gk.rac_to_ecef(pos_b, vel_b, valid_b & cand, d_rac, OMEGA_E_GPS, d_e)
    del d_rac
    dv_e = np.gradient(d_e, _NODE_S, axis=0, edge_order=2)
    clk_err = SmoothProcess.draw(rng, n_prn, config.sat_clock_error_s, config.sat_clock_error_tau_s)
    dc = clk_err.value(s_nodes - s_nodes[0], where=cand)
    dcd = clk_err.rate(s_nodes - s_nodes[0], where=cand)
    tgd_fn = getattr(constellation, "tgd", None)
    select_fn = getattr(constellation, "select", None)
    set_offsets = None
    off_nodes = None
    if select_fn is not None:
        off_nodes, off_rows = _set_change_offsets(constellation, prns, s_nodes, week0, rows_nodes, valid_b)
        if off_rows:
            set_offsets = off_rows
    if set_offsets is None:
        table_t = _SatTable(s_nodes[0], pos_b + d_e, vel_b + dv_e, zeros, zeros, valid_b)
    else:
        table_t = _SatTable(s_nodes[0], pos_b + d_e - off_nodes[..., 0:3], vel_b + dv_e - off_nodes[..., 3:6],
                            zeros, zeros, valid_b)
    table_err = _SatTable(s_nodes[0], d_e, dv_e, dc, dcd, valid_b)
    del pos_b, vel_b, d_e, dv_e, dc, dcd

    # ---- visibility and channels (chunks of epochs) --------------------------------------
    n_sub = max(int(round(config.rate_hz)), 1)
    k_sub = np.unique(np.append(np.arange(0, m_ep, n_sub), m_ep - 1))
    n_ks = k_sub.size
    lat, lon, h = ecef_to_geodetic(pos_rx)
    # the sub-grid's elevations where a satellite may be visible (near a candidate node),
    # else below the mask (-10 rad) and v_sub False
    gi = np.clip(np.floor((s_rx[k_sub] - 0.075 - table_t.s0) / _NODE_S).astype(np.int64), 0, s_nodes.size - 2)
    cand_sub = c(_dilate(cand_base, 1)[gi])
    del cand_base
    el_sub = np.full((n_ks, n_prn), -10.0)
    v_sub = np.empty((n_ks, n_prn), dtype=bool)
    los_sub = np.empty((int(np.count_nonzero(cand_sub)), 3))
    n_c = _gk.sub_grid_los(k_sub, cand_sub, float(table_t.s0), float(_NODE_S), table_t.pos, table_t.vel,
                           table_t.valid, s_rx, pos_rx, lat, lon, OMEGA_E_GPS, 0.075, v_sub, los_sub)
    el_sub[cand_sub] = np.arctan2(los_sub[:n_c, 1], np.hypot(los_sub[:n_c, 0], los_sub[:n_c, 2]))
    del los_sub, cand_sub, gi
    pidx = np.empty((m_ep, n_ch), dtype=np.int64)
    current = np.full(n_ch, -1, dtype=np.int64)
    prev_vis = None
    vis = np.empty((_CHUNK_ROWS, n_prn), dtype=bool)
    el_all = np.empty((_CHUNK_ROWS, n_prn))
    for a in range(0, m_ep, _CHUNK_ROWS):
        b = min(a + _CHUNK_ROWS, m_ep)
        ks = np.arange(a, b)
        j = np.clip(np.searchsorted(k_sub, ks, side="right") - 1, 0, n_ks - 2)
        _gk.visibility(ks, k_sub, j, el_sub, v_sub, float(config.elevation_mask_rad), vis, el_all)
        current = _assign_chunk(vis[: b - a], el_all[: b - a], current, prev_vis, pidx[a:b])
        prev_vis = vis[b - a - 1].copy()
    del el_sub, v_sub, vis, el_all

    # ---- draws, in the order of the whole-run oracle (tests/reference/gnss_receiver.py) --------------------------------------
    clock = simulate_oscillator(
        m_ep + 1,
        dt,
        config.oscillator,
        rng,
        bias0=config.clock_bias0_sigma_s * rng.standard_normal(),
        drift0=config.clock_drift0_sigma * rng.standard_normal(),
    )
    if hard is not None and hard.osc_g is not None:  # the oscillator's g-sensitivity (M-86)-(M-87), no draw
        clock = _with_osc_g(clock, hard.osc_g, k_ep, dt)
    b_r = clock.bias_s[1:]
    rcv_rate_mps = C_LIGHT * np.diff(clock.bias_s) / dt
    alpha = np.asarray(getattr(constellation, "iono_alpha", np.full(4, np.nan)), dtype=float)
    beta = np.asarray(getattr(constellation, "iono_beta", np.full(4, np.nan)), dtype=float)
    if not (np.all(np.isfinite(alpha)) and np.all(np.isfinite(beta))):
        alpha, beta = np.array(config.klobuchar_alpha), np.array(config.klobuchar_beta)
    iono_field = SmoothField.draw(rng, config.iono_residual, config.iono_length_m, config.iono_tau_s)
    tropo_field = SmoothField.draw(rng, config.tropo_residual_m, config.tropo_length_m, config.tropo_tau_s)
    tropo_fv = tropo_field.value(pos_rx, t_ep)
    if hard is not None and hard.tropo is not None:  # the hard world's troposphere at altitude (M-74)
        tropo_zen_res = _ga.tropo_zenith_residual_m(hard.tropo, lat, h, tropo_fv)
    else:
        tropo_zen_res = tropo_fv * np.exp(-np.maximum(h, 0.0) / config.tropo_scale_height_m)
    zhd, zwd = tropo_zenith_m(lat, h)
    tropo_zen = zhd + zwd
    p_gather = np.maximum(pidx, 0)

    def mp_units():
        out = []
        for _ in range(2):
            stream = GaussMarkovStream(rng, n_prn, config.multipath_tau_s, dt)
            units = np.empty((m_ep, n_ch))
            buf = np.empty((_CHUNK_ROWS, n_prn))
            for a in range(0, m_ep, _CHUNK_ROWS):
                b = min(a + _CHUNK_ROWS, m_ep)
                z = stream.next(b - a, buf[: b - a])
                _gk.gather_columns(z, p_gather[a:b], units[a:b])
            out.append(units)
        return out

    freqs = [(F_L1, 0.0)] + ([(F_L2, config.l2_power_offset_db)] if config.dual_frequency else [])
    draws = []
    for freq_hz, _ in freqs:
        mpc, mpp = mp_units()
        u_dll = gauss_markov_unit(rng, m_ep, n_ch, 1.0 / (4.0 * config.dll_bandwidth_hz), dt)
        u_pll = gauss_markov_unit(rng, m_ep + 1, n_ch, 1.0 / (4.0 * config.pll_bandwidth_hz), dt)
        u_fll = gauss_markov_unit(rng, m_ep, n_ch, 1.0 / (4.0 * config.fll_bandwidth_hz), dt)
        rnd = rng.random((m_ep, n_ch))
        mag = rng.geometric(0.5, (m_ep, n_ch)) * rng.choice(np.array([-1, 1]), (m_ep, n_ch))
        base = rng.integers(-(2**23), 2**23, (m_ep, n_ch)).astype(float)
        draws.append((mpc, mpp, u_dll, u_pll, u_fll, rnd, mag, base))
    del p_gather
    sat_clk_x = None  # the hard world's short-term satellite clocks (M-76), after every other draw
    if hard is not None and hard.sat_clock is not None:
        sat_clk_x = _ga.sat_clock_white_fm(hard.clock_rng, m_ep, n_prn, dt, hard.sat_clock.adev_1s)
    rho_last = None  # gnss_rate_from_phase (M-72): the ranges of the epoch before the block

    # ---- outputs -------------------------------------------------------------------------
    shp, shp3 = (m_ep, n_ch), (m_ep, n_ch, 3)
    obs_a = {k: np.empty(shp3) for k in ("sat_pos_e", "sat_vel_e")}
    obs_a.update({k: np.empty(shp) for k in ("sat_clk_s", "sat_clk_drift", "iono_m", "tropo_m", "elevation")})
    prn_out = np.empty(shp, dtype=np.int64)
    epoch_modes = np.empty(m_ep, dtype=np.int64)
    tru_a = {}
    if keep_truth:
        tru_a = {k: np.empty(shp3) for k in ("sat_pos_e", "sat_vel_e")}
        tru_a.update({k: np.empty(shp) for k in ("range_m", "range_rate_mps", "sat_clk_s", "iono_m", "tropo_m",
                                                 "shapiro_m")})
    tgd_out = np.empty(shp) if config.dual_frequency else None
    _OBS_F = ("cn0_rep", "mode", "pr", "phase", "prr", "sig_pr", "sig_prr", "lock")
    _TRU_F = ("cn0", "cn0_clear", "js", "slip", "amb", "mp_code", "mp_carr", "e_code", "e_carr", "e_rate")
    _INT_F = {"mode": np.int64, "lock": np.int64, "slip": bool}
    f_out = []  # per frequency: the run's arrays (None: not kept), the block's scratch rows
    for fi in range(len(freqs)):
        kept = set(_OBS_F) - ({"mode"} if fi == 0 and not keep_truth else set())
        kept |= set(_TRU_F) if keep_truth else set()
        d = {k: (np.empty(shp, dtype=_INT_F.get(k, float)) if k in kept else None) for k in _OBS_F + _TRU_F}
        blk = {k: np.empty((_BLOCK_EPOCHS, n_ch), dtype=_INT_F.get(k, float)) for k in _OBS_F + _TRU_F if k not in kept}
        f_out.append((d, blk))

    # ---- per-block work arrays and carries -----------------------------------------------
    R = _BLOCK_EPOCHS + 1
    w2 = {k: np.zeros((R, n_ch)) for k in (
        "tau", "s_tx", "clk_b", "drift_b", "tgd", "clk_t", "rho", "rho_dot", "jerk_los", "iono_eps",
        "shapiro_ratio", "el_safe", "iono_model", "tropo_model", "tropo_true", "shapiro", "slow", "range_code",
        "gain", "cn0_clear", "sig_dll_m", "sig_pll_m", "sig_fll_mps", "sig_total")}
    w3 = {k: np.zeros((R, n_ch, 3)) for k in ("ps_b", "vs_b", "ps_t", "vs_t", "ps_br", "vs_br", "los_n")}
    carrier_ok = np.zeros((R, n_ch), dtype=bool)
    same_prev = np.zeros((R, n_ch), dtype=bool)
    slip_idx = np.empty(R * n_ch, dtype=np.int64)
    trackers = [ChannelTracker(n_ch, dt, config.tracking) for _ in freqs]
    carries = [(np.zeros((n_ch, 3)), np.zeros((n_ch, 5), dtype=np.int64)) for _ in freqs]
    occ_prev = np.zeros(n_ch, dtype=bool)
    pidx_prev = np.full(n_ch, -1, dtype=np.int64)
    f_k, f_om, f_ph = (c(x, dtype=float) for x in (iono_field.k, iono_field.omega, iono_field.phase))
    if f_om.shape[0] > 128:
        raise ValueError("the ionospheric field has more than 128 terms")
    f_c = iono_field.sigma * math.sqrt(2.0 / len(iono_field.omega))
    shapiro_c = 2.0 * GM / C_LIGHT**2
    r_shell = _R_EARTH_MEAN + _IONO_SHELL_M
    ant = config.antenna
    nan = np.nan
    gamma = (F_L1 / F_L2) ** 2
    l2_c = -C_LIGHT * (1.0 - gamma)
    ant_blk = antenna.start(k_ep, lat, lon) if antenna is not None else None  # gnss_antenna's hooks
    slip_st = [slips.start(n_ch, dt) for _ in freqs] if slips is not None else None
    half_flag = np.zeros(shp, dtype=bool) if slips is not None else None

    for k0 in range(0, m_ep, _BLOCK_EPOCHS):
        k1 = min(k0 + _BLOCK_EPOCHS, m_ep)
        k1e = min(k1 + 1, m_ep)  # one epoch more: the forward difference of the carrier rate
        r_n, n_out = k1e - k0, k1 - k0
        first = k0 == 0
        W = {k: v[:r_n] for k, v in w2.items()}
        W3 = {k: v[:r_n] for k, v in w3.items()}
        pb = pidx[k0:k1e]
        occ = pb >= 0
        p = np.maximum(pb, 0)
        _gk.light_time(float(table_t.s0), float(_NODE_S), table_t.pos, table_t.vel, p, occ, s_rx[k0:k1e],
                       pos_rx[k0:k1e], OMEGA_E_GPS, C_LIGHT, 0.075, 3, W["tau"], W["s_tx"])
        # the broadcast exactly at the transmit time (a set change is a jump of the broadcast)
        qi = np.flatnonzero(occ)
        q_prn = prns[p.reshape(-1)[qi]]
        q_s = W["s_tx"].reshape(-1)[qi]
        q_pos, q_vel, q_clk, q_drift, q_tgd = _transmit_state(constellation, q_prn, q_s, week0, tgd_fn)
        _gk.scatter_broadcast(occ, c(q_pos), c(q_vel), c(q_clk), c(q_drift), c(q_tgd), W3["ps_b"], W3["vs_b"],
                              W["clk_b"], W["drift_b"], W["tgd"])
        sp = same_prev[:r_n]
        sp[0] = (occ[0] & occ_prev & (pb[0] == pidx_prev)) if not first else False
        sp[1:] = occ[1:] & occ[:-1] & (pb[1:] == pb[:-1])
        # set-change offsets of the queries (as the whole-run oracle (tests/reference/gnss_receiver.py))
        off = np.zeros((1, 7))
        if set_offsets is not None:
            n_occ = int(np.count_nonzero(occ))
            off = np.empty((n_occ, 7))
            amb = np.empty(n_occ, dtype=np.int64)
            n_amb = _gk.query_offsets(occ, p, W["s_tx"], float(s_nodes[0]), float(_NODE_S), rows_nodes, off_nodes,
                                      off, amb)
            if n_amb:
                qi = np.flatnonzero(occ)[amb[:n_amb]]
                rows_q = np.asarray(select_fn(prns[p.reshape(-1)[qi]], W["s_tx"].reshape(-1)[qi], np.int64(week0)))
                off[amb[:n_amb]] = [set_offsets.get(int(r), np.zeros(7)) for r in rows_q]
        _gk.geometry(occ, p, W["s_tx"], W["tau"], W3["ps_b"], W3["vs_b"], W["clk_b"], off, set_offsets is not None,
                     float(table_err.s0), float(_NODE_S), table_err.pos, table_err.vel, table_err.clk,
                     table_err.drift, pos_rx[k0:k1e], vel_rx[k0:k1e], jerk_rx[k0:k1e], lat[k0:k1e], lon[k0:k1e],
                     t_ep[k0:k1e],
                     OMEGA_E_GPS, C_LIGHT, r_shell**2, f_k, f_om, f_ph, f_c, W3["ps_t"], W3["vs_t"], W["clk_t"],
                     W3["ps_br"], W3["vs_br"], W["rho"], W["rho_dot"], W["jerk_los"], W3["los_n"], W["iono_eps"],
                     W["shapiro_ratio"])
        if ant_blk is not None:
            ant_blk.block(k0, n_out, occ, pb, W3["ps_t"], W3["vs_t"], pos_rx[k0:k1e], first)
        los_n = W3["los_n"]
        north, up, east = los_n[..., 0], los_n[..., 1], los_n[..., 2]
        el = np.arctan2(up, np.hypot(north, east))
        az = np.arctan2(east, north)  # taken modulo 2 pi in the kernel
        el_safe = W["el_safe"]
        np.copyto(el_safe, np.where(occ, el, 0.5 * math.pi))
        f_obl = 1.0 + 16.0 * (0.53 - el_safe / np.pi) ** 3
        log_ratio = np.log(W["shapiro_ratio"]) if config.shapiro else W["shapiro_ratio"]
        iono_true = W["iono_eps"]  # the field, turned into the ionospheric truth in place
        _gk.atmosphere(occ, el_safe, az, f_obl, log_ratio, lat[k0:k1e], lon[k0:k1e], s_rx[k0:k1e], alpha, beta,
                       tropo_zen[k0:k1e], tropo_zen_res[k0:k1e], W["rho"], W["clk_t"], b_r[k0:k1e], C_LIGHT,
                       shapiro_c, bool(config.shapiro), W["iono_model"], iono_true, W["tropo_model"],
                       W["tropo_true"], W["shapiro"], W["slow"], W["range_code"])
        rate_geo = W["rho_dot"]
        if hard is not None and hard.any:
            rate_geo = _hard_block(hard, occ, p, el_safe, az, lat[k0:k1e], lon[k0:k1e], s_rx[k0:k1e], t_ep[k0:k1e],
                                   h[k0:k1e], sp, dt, rho_last, sat_clk_x[k0:k1e] if sat_clk_x is not None else None,
                                   W, iono_true)
            rho_last = W["rho"][n_out - 1].copy()
        low = np.exp(-el_safe / config.multipath_el0_rad)
        before = pidx[k0 - 1:k1 - 1] if not first else np.concatenate([pb[:1], pb[:n_out - 1]])
        new_sat = (pb[:n_out] != before) & (pb[:n_out] >= 0)  # the first epoch: False
        for fi, (freq_hz, power_offset_db) in enumerate(freqs):
            mpc, mpp, u_dll, u_pll, u_fll, rnd, mag, base = draws[fi]
            d, blk = f_out[fi]
            lam = C_LIGHT / freq_hz
            _gk.link_budget(occ, el_safe, float(ant.zenith_dbic), float(ant.horizon_dbic), float(ant.nadir_dbic),
                            config.signal_power_dbw + power_offset_db, float(config.noise_density_dbw_hz),
                            float(config.implementation_loss_db), W["gain"], W["cn0_clear"])
            if ant_blk is not None:
                ant_blk.link(W["gain"], W["cn0_clear"], ant)
            if jammer is not None and (freq_hz == F_L1 or jammer.affects_l2):
                power = config.signal_power_dbw + power_offset_db
                js = jammer_to_signal_db(jammer, t_ep[k0:k1e], pos_rx[k0:k1e], W["gain"], power, config.antenna,
                                         freq_hz)
                cn0 = effective_cn0_dbhz(W["cn0_clear"], js, jammer.q_factor, CA_CHIP_RATE)
            else:
                js = np.full((r_n, n_ch), -np.inf)
                cn0 = W["cn0_clear"]
            cn0 = np.where(occ, cn0, nan)
            ratio = dbhz_to_ratio(cn0)
            w0 = config.pll_bandwidth_hz / 0.7845
            _gk.jitters(occ, ratio, W["jerk_los"], float(config.dll_bandwidth_hz),
                        float(config.correlator_spacing_chips), float(config.integration_time_s),
                        float(config.pll_bandwidth_hz), float(config.fll_bandwidth_hz),
                        float(config.fll_integration_time_s), 2.0, lam, _CHIP_M, 2.0 * math.pi / lam, w0**3,
                        config.pll_other_jitter_rad**2, W["sig_dll_m"], W["sig_pll_m"], W["sig_fll_mps"],
                        W["sig_total"], carrier_ok[:r_n])
            mode = d["mode"][k0:k1] if d["mode"] is not None else blk["mode"][:n_out]
            if fi == 0:
                l1_mode = mode
            trackers[fi].step(cn0[:n_out], carrier_ok[:n_out], new_sat, mode)
            carry_f, carry_i = carries[fi]
            n_slip = _gk.slip_candidates(n_out, occ, mode, first, carry_i[:, 0], slip_idx)
            sig = W["sig_total"].reshape(-1)[slip_idx[:n_slip]]
            t_slip = costas_mean_time_to_slip(np.nan_to_num(sig, nan=1.0), config.pll_bandwidth_hz)
            hazard = config.slip_rate_hz + config.forced_slip_scale / t_slip
            p_slip = c(-np.expm1(-hazard * dt))
            if fi == 0:
                iono_code, slow_f = iono_true, W["slow"]
            else:
                iono_code, slow_f = gamma * iono_true, W["slow"] + l2_c * W["tgd"]
            if ant_blk is not None:
                slow_f, iono_code = ant_blk.fold(slow_f, iono_code, lam)
            o = {k: (d[k][k0:k1] if d[k] is not None else blk[k][:n_out]) for k in _OBS_F + _TRU_F}
            _gk.measurements(n_out, occ, mode, first, sp, cn0, W["cn0_clear"], js, W["sig_dll_m"], W["sig_pll_m"],
                             W["sig_fll_mps"], low, W["range_code"], slow_f, iono_code, rate_geo,
                             rcv_rate_mps[k0:k1e], u_dll[k0:k1e], u_pll[k0:k1 + 1], u_fll[k0:k1e], mpc[k0:k1e],
                             mpp[k0:k1e], float(config.multipath_code_floor_m), float(config.multipath_code_amp_m),
                             float(config.multipath_carrier_floor_m), float(config.multipath_carrier_amp_m),
                             slip_idx, n_slip, p_slip, rnd[k0:k1e], mag[k0:k1e], base[k0:k1e], k0, lam, dt,
                             carry_f, carry_i, o["cn0"], o["cn0_rep"], o["cn0_clear"], o["js"], o["mode"], o["pr"],
                             o["phase"], o["prr"], o["sig_pr"], o["sig_prr"], o["lock"], o["slip"], o["amb"],
                             o["mp_code"], o["mp_carr"], o["e_code"], o["e_carr"], o["e_rate"])
            if slip_st is not None:
                slip_st[fi].apply(k0, n_out, first, o["mode"], o["slip"], o["lock"], o["phase"], o["amb"],
                                  half_flag[k0:k1] if fi == 0 else np.zeros((n_out, n_ch), dtype=bool))
        # ---- the block's observations (and truth) ---------------------------------------
        _gk.block_observations(n_out, occ, prns, p, W3["ps_br"], W3["vs_br"], W["clk_b"], W["drift_b"],
                               W["iono_model"], W["tropo_model"], el, W["tgd"], l1_mode,
                               int(config.tracking.min_channels), prn_out[k0:k1], obs_a["sat_pos_e"][k0:k1],
                               obs_a["sat_vel_e"][k0:k1], obs_a["sat_clk_s"][k0:k1], obs_a["sat_clk_drift"][k0:k1],
                               obs_a["iono_m"][k0:k1], obs_a["tropo_m"][k0:k1], obs_a["elevation"][k0:k1],
                               tgd_out[k0:k1] if tgd_out is not None else W["tgd"], tgd_out is not None,
                               epoch_modes[k0:k1])
        if keep_truth:
            _gk.block_truth(n_out, occ, W["rho"], W["rho_dot"], W3["ps_t"], W3["vs_t"], W["clk_t"], iono_true,
                            W["tropo_true"], W["shapiro"], *(tru_a[k][k0:k1] for k in (
                                "range_m", "range_rate_mps", "sat_pos_e", "sat_vel_e", "sat_clk_s", "iono_m",
                                "tropo_m", "shapiro_m")))
        occ_prev = occ[n_out - 1].copy()
        pidx_prev = pb[n_out - 1].copy()

    l1 = f_out[0][0]
    obs = GnssObservations(
        t=t_ep.copy(),
        prn=prn_out,
        sat_pos_e=obs_a["sat_pos_e"],
        sat_vel_e=obs_a["sat_vel_e"],
        sat_clk_s=obs_a["sat_clk_s"],
        sat_clk_drift=obs_a["sat_clk_drift"],
        iono_m=obs_a["iono_m"],
        tropo_m=obs_a["tropo_m"],
        elevation=obs_a["elevation"],
        pseudorange_m=l1["pr"],
        pseudorange_rate_mps=l1["prr"],
        carrier_phase_cyc=l1["phase"],
        cn0_dbhz=l1["cn0_rep"],
        sigma_pr_m=l1["sig_pr"],
        sigma_prr_mps=l1["sig_prr"],
        lock_count=l1["lock"],
        mode=epoch_modes,
    )
    l2_obs = None
    if config.dual_frequency:
        l2 = f_out[1][0]
        l2_obs = GnssL2Observations(
            pseudorange_m=l2["pr"],
            pseudorange_rate_mps=l2["prr"],
            carrier_phase_cyc=l2["phase"],
            cn0_dbhz=l2["cn0_rep"],
            sigma_pr_m=l2["sig_pr"],
            sigma_prr_mps=l2["sig_prr"],
            lock_count=l2["lock"],
            channel_mode=l2["mode"],
            tgd_s=tgd_out,
        )
    if not keep_truth:
        return GnssSimulation(obs, None, l2_obs, half_flag)
    truth = GnssTruth(
        t=t_ep.copy(),
        prn=prn_out,
        range_m=tru_a["range_m"],
        range_rate_mps=tru_a["range_rate_mps"],
        sat_pos_e=tru_a["sat_pos_e"],
        sat_vel_e=tru_a["sat_vel_e"],
        sat_clk_s=tru_a["sat_clk_s"],
        rcv_clock_bias_s=b_r,
        rcv_clock_drift=clock.drift[1:],
        iono_m=tru_a["iono_m"],
        tropo_m=tru_a["tropo_m"],
        shapiro_m=tru_a["shapiro_m"],
        multipath_code_m=l1["mp_code"],
        multipath_carrier_m=l1["mp_carr"],
        noise_code_m=l1["e_code"],
        noise_carrier_m=l1["e_carr"],
        noise_rate_mps=l1["e_rate"],
        ambiguity_cyc=l1["amb"],
        channel_mode=l1["mode"],
        cn0_dbhz=l1["cn0"],
        cn0_clear_dbhz=l1["cn0_clear"],
        js_db=l1["js"],
        slip=l1["slip"],
    )
    return GnssSimulation(obs, truth, l2_obs, half_flag)


def simulate_gnss(
    antenna_pos_e,
    antenna_vel_e,
    t,
    gps_time0,
    constellation,
    config: GnssReceiverConfig,
    rng: np.random.Generator,
    jammer: JammerConfig | None = None,
    *,
    antenna=None,
    slips=None,
    hard: GnssHardWorld | None = None,
) -> GnssObservations:
    """Simulate a multichannel GPS receiver on a moving antenna (docs/model.md §5; §11 item 6).

    Parameters
    ----------
    antenna_pos_e, antenna_vel_e : array_like (N, 3)
        True antenna phase-centre position (m) and velocity relative to the Earth (m/s),
        ECEF, at times ``t``.
    t : array_like (N,)
        Uniform times since the start, s, at ``config.rate_hz`` or an integer multiple of it
        (then decimated to the GNSS rate).
    gps_time0 : float or (int, float)
        GPS time of ``t = 0``: continuous GPS seconds since 1980-01-06, or ``(week, sow)``
        (preferred: keeps sub-nanosecond resolution).
    constellation : satellite source
        Anything with ``prns`` and ``sat_state(prns, t, week)`` as
        :class:`micronav.gnss.ephemeris.BroadcastEphemeris` (e.g.
        :func:`micronav.gnss.constellation.default_broadcast`) or
        :class:`micronav.gnss.constellation.NominalConstellation`; optional ``tgd``,
        ``iono_alpha``, ``iono_beta``.
    config : GnssReceiverConfig
    rng : numpy.random.Generator
        The only source of randomness: the same seed gives the same arrays.
    jammer : JammerConfig, optional
    antenna : gnss_antenna.AntennaTruth, optional
        The antenna on the aircraft (attitude, wind-up, PCV, airframe multipath; (M-67)-(M-70)).
    slips : gnss_antenna.SlipModel, optional
        Undetected and half-cycle slips (M-71).
    hard : GnssHardWorld, optional
        The hard world's GNSS sources (:mod:`micronav.simulation.gnss_atmosphere`); None or
        all off: the arrays of the kind world, bit for bit.

    Returns
    -------
    GnssObservations
        ``t`` the GNSS epochs (time since the start, s); mode codes as in
        :mod:`micronav.simulation.jamming`.
    """
    return _simulate(antenna_pos_e, antenna_vel_e, t, gps_time0, constellation, config, rng, jammer, False,
                     antenna, slips, hard).obs
