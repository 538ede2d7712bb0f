"""Numpy oracle of the GNSS receiver simulation (issue 9, item 4): the whole-run simulation
over all epochs at once (:func:`simulate`) and its pieces, which the blocked numba path of
:func:`micronav.simulation.gnss_receiver.simulate_gnss` replaced. The blocked path repeats
these operations in the same order, so on one machine the arrays agree bit for bit; the tests
compare them to the tolerances they state.
"""

from __future__ import annotations

import math

import numpy as np

from micronav.core.earth import (
    GM,
    ecef_to_geodetic,
)
from micronav.core.types import (
    GnssObservations,
)
from micronav.core.units import (
    C_LIGHT,
)
from micronav.gnss.ephemeris import (
    OMEGA_E_GPS,
    split_time,
)
from micronav.gnss.models import (
    F_L1,
    F_L2,
    earth_rotation,
    elevation_azimuth,
    klobuchar_delay_s,
    tropo_delay_m,
    tropo_mapping,
)
from micronav.simulation import _kernels as _nb
from micronav.simulation.gnss_errors import (
    SmoothField,
    SmoothProcess,
    costas_mean_time_to_slip,
    dll_jitter_chips,
    fll_jitter_hz,
    gauss_markov_unit,
    pll_dynamic_stress_rad,
    pll_jitter_rad,
    simulate_oscillator,
)
from micronav.simulation.gnss_receiver import (
    GnssL2Observations,
    GnssReceiverConfig,
    GnssSimulation,
    GnssTruth,
    _CHIP_M,
    _IONO_SHELL_M,
    _NODE_S,
    _R_EARTH_MEAN,
    _SatTable,
    _epoch_jerk,
    _gnss_epochs,
    cn0_nominal_dbhz,
)
from micronav.simulation.jamming import (
    CA_CHIP_RATE,
    MODE_FULL,
    MODE_NO_CARRIER,
    MODE_NO_TRACK,
    effective_cn0_dbhz,
    epoch_mode,
    jammer_to_signal_db,
    track_channels,
)


def sat_table_eval(table, p, s, pos_only: bool = False):
    """``_SatTable.eval`` in plain numpy (the oracle of its kernel)."""
    x = (s - table.s0) / _NODE_S
    i = np.clip(np.floor(x).astype(np.int64), 0, table.n - 2)
    u = x - i
    u2, u3 = u * u, u * u * u
    h00, h10, h01, h11 = 2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + u, -2 * u3 + 3 * u2, u3 - u2
    d00, d10, d01, d11 = 6 * u2 - 6 * u, 3 * u2 - 4 * u + 1, -6 * u2 + 6 * u, 3 * u2 - 2 * u
    h = _NODE_S

    def interp(y, dy, w00, w10, w01, w11, scale):
        a0, a1, b0, b1 = y[i, p], y[i + 1, p], dy[i, p], dy[i + 1, p]
        if y.ndim == 3:
            w00, w10, w01, w11 = (w[..., None] for w in (w00, w10, w01, w11))
        return (w00 * a0 + w10 * h * b0 + w01 * a1 + w11 * h * b1) * scale

    pos = interp(table.pos, table.vel, h00, h10, h01, h11, 1.0)
    valid = table.valid[i, p] & table.valid[i + 1, p]
    if pos_only:
        return pos, valid
    vel = interp(table.pos, table.vel, d00, d10, d01, d11, 1.0 / h)
    clk = interp(table.clk, table.drift, h00, h10, h01, h11, 1.0)
    drift = interp(table.clk, table.drift, d00, d10, d01, d11, 1.0 / h)
    return pos, vel, clk, drift, valid


def set_change_offsets(constellation, prns, s_nodes, week, rows, valid):
    """Offsets that keep the *true* satellite continuous where the broadcast set changes.

    ``rows`` (G, P) the broadcast set (row of the ephemeris table, ``constellation.select``)
    used at the nodes ``s_nodes`` (G,) for the PRNs ``prns`` (P,), ``valid`` (G, P). A real
    satellite's orbit and clock are continuous; only the broadcast description of them jumps
    when the receiver switches to a new set (a few cm of clock, dm of orbit). Without a
    correction the truth (broadcast + smooth error) would jump too, and the carrier phase and
    its mean rate with it: a jump of 20 cm within one 0.1 s epoch is 2 m/s on the
    pseudorange rate (the paper scenarios start at 02:00 GPS, where every satellite switches
    to its 04:00 set: the receiver's second epoch).

    Each switch is located by bisection of ``select`` between its two nodes to 1 us, and its
    jump is the change of the broadcast state across that instant less the rate times the
    (1 us) interval: exact to ~1e-9 m and 1e-17 s. The offset of a set is the sum of the jumps
    since the first set of its continuous run (that set: zero).

    Returns ``(offsets on the nodes (G, P, 7), {row: offset (7,)})``: position (3, m),
    velocity (3, m/s) and L1 clock (s), to be *subtracted* from the broadcast (+ smooth
    error) to give the truth.
    """
    g_n, n_p = rows.shape
    ok = valid & (rows >= 0)
    sw = np.zeros((g_n, n_p), dtype=bool)  # node g is the first on a new set
    sw[1:] = ok[1:] & ok[:-1] & (rows[1:] != rows[:-1])
    off = np.zeros((g_n, n_p, 7))
    gs, ps = np.nonzero(sw)
    if gs.size == 0:
        return off, {}
    pr = prns[ps]
    new_row = rows[gs, ps]
    lo, hi = s_nodes[gs - 1].astype(float), s_nodes[gs].astype(float)
    wk = np.int64(week)
    for _ in range(20):  # 1 s / 2^20 = 1 us
        mid = 0.5 * (lo + hi)
        is_new = np.asarray(constellation.select(pr, mid, wk)) == new_row
        hi, lo = np.where(is_new, mid, hi), np.where(is_new, lo, mid)
    tgd_fn = getattr(constellation, "tgd", None)
    states = []
    for tq in (lo, hi):
        st = constellation.sat_state(pr, tq, wk)
        tgd = 0.0 if tgd_fn is None else np.nan_to_num(tgd_fn(pr, tq, wk))
        states.append((st.pos_e, st.vel_e, st.clk_s - tgd, st.clk_drift))
    (p0, v0, c0, d0), (p1, v1, c1, d1) = states
    dt = (hi - lo)[:, None]
    jump = np.zeros((g_n, n_p, 7))
    jump[gs, ps, 0:3] = p1 - p0 - 0.5 * dt * (v0 + v1)
    jump[gs, ps, 3:6] = v1 - v0
    jump[gs, ps, 6] = c1 - c0 - 0.5 * dt[:, 0] * (d0 + d1)
    jump = np.nan_to_num(jump)
    cum = np.cumsum(jump, axis=0)
    # a node without a set ends a continuous run: the next run starts again from zero
    last_gap = np.maximum.accumulate(np.where(ok, -1, np.arange(g_n)[:, None]), axis=0)
    base = np.where((last_gap >= 0)[..., None], cum[np.maximum(last_gap, 0), np.arange(n_p)[None, :]], 0.0)
    off = np.where(ok[..., None], cum - base, 0.0)
    uniq, first = np.unique(rows[ok], return_index=True)  # time-major: first = earliest
    flat_off = off[ok]
    return off, {int(r): flat_off[i] for r, i in zip(uniq, first)}


def geometry(ps_b, vs_b, clk_bc, d_pos, d_vel, d_clk, off_q, tau, pos_rx, vel_rx, jerk_rx):
    """The numpy lines :func:`micronav.simulation._kernels.geometry` replaces (for tests):
    returns ps_t, vs_t, clk_t, ps_b, vs_b (rotated), rho, u, rho_dot, jerk_los."""
    ps_t, vs_t, clk_t = ps_b + d_pos, vs_b + d_vel, clk_bc + d_clk
    if off_q is not None:
        ps_t, vs_t, clk_t = ps_t - off_q[..., 0:3], vs_t - off_q[..., 3:6], clk_t - off_q[..., 6]
    ps_t, vs_t = earth_rotation(ps_t, tau), earth_rotation(vs_t, tau)
    ps_b, vs_b = earth_rotation(ps_b, tau), earth_rotation(vs_b, tau)
    rr = pos_rx[:, None, :]
    los = ps_t - rr
    rho = np.linalg.norm(los, axis=-1)
    u = los / rho[..., None]
    w_cross_r = np.stack([-OMEGA_E_GPS * ps_t[..., 1], OMEGA_E_GPS * ps_t[..., 0], np.zeros_like(rho)], axis=-1)
    a_term = np.einsum("msi,msi->ms", u, vs_t - vel_rx[:, None, :])
    d_term = np.einsum("msi,msi->ms", u, vs_t + w_cross_r)
    rho_dot = a_term / (1.0 + d_term / C_LIGHT)
    jerk_los = np.abs(np.einsum("msi,mi->ms", u, jerk_rx))
    return ps_t, vs_t, clk_t, ps_b, vs_b, rho, u, rho_dot, jerk_los


def light_time(table, p, s_rx, pos_rx, n_iter=3, tau0=0.075):
    """The numpy light-time iteration :func:`micronav.simulation._kernels.light_time` replaces."""
    m_ep, n_ch = p.shape
    rr = np.broadcast_to(pos_rx[:, None, :], (m_ep, n_ch, 3))
    s_q = np.broadcast_to(s_rx[:, None], (m_ep, n_ch))
    tau = np.full((m_ep, n_ch), tau0)
    for _ in range(n_iter):
        ps, _ = sat_table_eval(table, p, s_q - tau, pos_only=True)
        tau = np.linalg.norm(earth_rotation(ps, tau) - rr, axis=-1) / C_LIGHT
    return tau


def rac_axes(pos_e, vel_e):
    """Radial, along-track, cross-track unit vectors (..., 3, 3 as rows) from an ECEF state
    (inertial velocity ``v + w x r`` for the orbital plane)."""
    w = np.array([0.0, 0.0, OMEGA_E_GPS])
    v_i = vel_e + np.cross(w, pos_e)
    r_hat = pos_e / np.linalg.norm(pos_e, axis=-1, keepdims=True)
    c = np.cross(pos_e, v_i)
    c_hat = c / np.linalg.norm(c, axis=-1, keepdims=True)
    a_hat = np.cross(c_hat, r_hat)
    return np.stack([r_hat, a_hat, c_hat], axis=-2)


def assign_channels(vis, el, n_ch: int):
    """Sticky channel assignment: PRN index per (epoch, channel) (-1 empty), and the flags of
    channels that receive a new satellite (after the first epoch)."""
    m_ep, _ = vis.shape
    out = np.full((m_ep, n_ch), -1, dtype=np.int64)
    current = np.full(n_ch, -1, dtype=np.int64)
    change = np.ones(m_ep, dtype=bool)
    change[1:] = np.any(vis[1:] != vis[:-1], axis=1)
    starts = np.flatnonzero(change)
    ends = np.append(starts[1:], m_ep)
    for a, b in zip(starts, ends):
        v = vis[a]
        keep = (current >= 0) & v[np.maximum(current, 0)]
        current = np.where(keep, current, -1)
        held = set(current.tolist())
        new = [p for p in np.flatnonzero(v)[np.argsort(-el[a, v])] if p not in held]
        free = np.flatnonzero(current < 0)
        for ch, p in zip(free, new):
            current[ch] = p
        out[a:b] = current
    new_sat = np.zeros((m_ep, n_ch), dtype=bool)
    new_sat[1:] = (out[1:] != out[:-1]) & (out[1:] >= 0)
    return out, new_sat


def track_channels_of(cn0_dbhz, carrier_ok, new_sat, dt: float, cfg) -> np.ndarray:
    """:func:`micronav.simulation.jamming.track_channels` (one implementation of the state
    machine: its numba kernel; the numpy reference is ``jamming.track_channels_reference``)."""
    return track_channels(cn0_dbhz, carrier_ok, new_sat, dt, cfg)


def mean_rate(x, same_prev, dt):
    """``(x_k - x_{k-1}) / dt`` along axis 0 where the channel held the same satellite at
    k-1, else the forward difference, else 0 (x: (M, S))."""
    back = np.zeros_like(x)
    back[1:] = (x[1:] - x[:-1]) / dt
    fwd = np.zeros_like(x)
    fwd[:-1] = (x[1:] - x[:-1]) / dt
    same_next = np.zeros_like(same_prev)
    same_next[:-1] = same_prev[1:]
    return np.where(same_prev, back, np.where(same_next, fwd, 0.0))


def segments_last(event, m_ep):
    """Index of the last epoch <= k where ``event`` (M, S) holds (event[0] must be True)."""
    idx = np.where(event, np.arange(m_ep)[:, None], 0)
    return np.maximum.accumulate(idx, axis=0)


def track_frequency(
    *,
    freq_hz,
    power_offset_db,
    el,
    occupied,
    new_sat,
    same_prev,
    t,
    pos_rx,
    jerk_los,
    range_code,
    slow,
    rcv_rate_mps,
    iono_code,
    range_rate,
    mp_unit_code,
    mp_unit_carrier,
    jammer,
    config,
    rng,
    dt,
):
    """Measurements of one frequency on given channels (returns a dict of (M, S) arrays);
    the whole-run numpy reference of the block kernels of :func:`_simulate`."""
    m_ep, n_ch = el.shape
    lam = C_LIGHT / freq_hz
    nan = np.nan
    el_safe = np.where(occupied, el, 0.5 * math.pi)
    gain = config.antenna.gain_db(el_safe)
    cn0_clear = cn0_nominal_dbhz(el_safe, config, power_offset_db)
    if jammer is not None and (freq_hz == F_L1 or jammer.affects_l2):
        power = config.signal_power_dbw + power_offset_db
        js = jammer_to_signal_db(jammer, t, pos_rx, gain, power, config.antenna, freq_hz)
        cn0 = effective_cn0_dbhz(cn0_clear, js, jammer.q_factor, CA_CHIP_RATE)
    else:
        js = np.full((m_ep, n_ch), -np.inf)
        cn0 = cn0_clear
    cn0 = np.where(occupied, cn0, nan)

    # loop jitters
    sig_dll_chips = dll_jitter_chips(
        cn0, config.dll_bandwidth_hz, config.correlator_spacing_chips, config.integration_time_s
    )
    sig_dll_m = sig_dll_chips * _CHIP_M
    sig_pll = pll_jitter_rad(cn0, config.pll_bandwidth_hz, config.integration_time_s)
    sig_pll_m = sig_pll * lam / (2.0 * math.pi)
    sig_fll_mps = fll_jitter_hz(cn0, config.fll_bandwidth_hz, config.fll_integration_time_s) * lam
    stress = pll_dynamic_stress_rad(jerk_los, config.pll_bandwidth_hz, lam)
    sig_total = np.sqrt(sig_pll**2 + config.pll_other_jitter_rad**2) + stress / 3.0
    carrier_ok = 3.0 * sig_total <= 0.25 * math.pi  # Kaplan & Hegarty rule of thumb: 3 sigma <= 45 deg

    ch_mode = track_channels_of(cn0, carrier_ok, new_sat, dt, config.tracking)
    ch_mode = np.where(occupied, ch_mode, MODE_NO_TRACK)

    # thermal noise: Gauss-Markov with the loop's correlation time 1 / (4 B_n) (a first-order
    # loop's), the carrier's with one extra epoch first for the rate at k = 0
    def loop_noise(n, b_n):
        return gauss_markov_unit(rng, n, n_ch, 1.0 / (4.0 * b_n), dt)

    e_code = np.nan_to_num(sig_dll_m) * loop_noise(m_ep, config.dll_bandwidth_hz)
    u_pll = loop_noise(m_ep + 1, config.pll_bandwidth_hz)
    s_pll = np.nan_to_num(sig_pll_m)
    e_carr = s_pll * u_pll[1:]
    e_carr_prev = np.vstack([s_pll[:1], s_pll[:-1]]) * u_pll[:-1]
    e_fll = np.nan_to_num(sig_fll_mps) * loop_noise(m_ep, config.fll_bandwidth_hz)

    # multipath
    low = np.exp(-el_safe / config.multipath_el0_rad)
    mp_code = (config.multipath_code_floor_m + config.multipath_code_amp_m * low) * mp_unit_code
    mp_carr = (config.multipath_carrier_floor_m + config.multipath_carrier_amp_m * low) * mp_unit_carrier

    # cycle slips and ambiguities
    full = ch_mode == MODE_FULL
    acquired = full.copy()
    acquired[1:] &= ~full[:-1]  # carrier (re)acquired at this epoch
    acquired[0] = True
    t_slip = costas_mean_time_to_slip(np.nan_to_num(sig_total, nan=1.0), config.pll_bandwidth_hz)
    hazard = config.slip_rate_hz + config.forced_slip_scale / t_slip
    slip = full & ~acquired & (rng.random((m_ep, n_ch)) < -np.expm1(-hazard * dt))
    mag = rng.geometric(0.5, (m_ep, n_ch)) * rng.choice(np.array([-1, 1]), (m_ep, n_ch))
    base = rng.integers(-(2**23), 2**23, (m_ep, n_ch)).astype(float)
    last_acq = segments_last(acquired, m_ep)
    cols = np.arange(n_ch)[None, :]
    cum = np.cumsum(np.where(slip, mag, 0), axis=0)
    amb = base[last_acq, cols] + (cum - cum[last_acq, cols])
    last_event = segments_last(acquired | slip, m_ep)
    lock = np.where(full, np.arange(m_ep)[:, None] - last_event, 0)

    # measurements
    code_ok = ch_mode <= MODE_NO_CARRIER
    carrier_slow = slow - iono_code + mp_carr
    pr = np.where(code_ok, range_code + slow + iono_code + mp_code + e_code, nan)
    phase = np.where(full, (range_code + carrier_slow + e_carr) / lam + amb, nan)
    slow_rate = mean_rate(carrier_slow, same_prev, dt) + rcv_rate_mps[:, None]
    e_rate = np.where(full, (e_carr - e_carr_prev) / dt, e_fll)
    prr = np.where(code_ok, range_rate + slow_rate + e_rate, nan)
    sig_prr = np.where(full, math.sqrt(2.0) * sig_pll_m / dt, np.where(code_ok, sig_fll_mps, nan))
    return {
        "cn0": cn0,
        "cn0_reported": np.where(code_ok, cn0, nan),
        "cn0_clear": np.where(occupied, cn0_clear, nan),
        "js": np.where(occupied, js, nan),
        "mode": ch_mode,
        "pr": pr,
        "phase": phase,
        "prr": prr,
        "sigma_pr": np.where(code_ok, sig_dll_m, nan),
        "sigma_prr": sig_prr,
        "lock": np.where(occupied, lock, 0).astype(np.int64),
        "slip": slip,
        "amb": np.where(occupied, amb, nan),
        "mp_code": np.where(occupied, mp_code, nan),
        "mp_carr": np.where(occupied, mp_carr, nan),
        "e_code": np.where(occupied, e_code, nan),
        "e_carr": np.where(occupied, e_carr, nan),
        "e_rate": np.where(occupied, e_rate, nan),
    }


def simulate(antenna_pos_e, antenna_vel_e, t, gps_time0, constellation, config, rng, jammer,
                        keep_truth: bool) -> GnssSimulation:
    """The simulation over the whole run at once in numpy (the reference of :func:`_simulate`,
    which gives the same arrays bit for bit); ``keep_truth`` False skips assembling
    :class:`GnssTruth` (then None) and frees the large intermediate arrays early (the
    observations are the same)."""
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
    k_ep = _gnss_epochs(t_in, config.rate_hz)
    dt = 1.0 / config.rate_hz
    # line-of-sight jerk input: third derivative of position from the velocity series
    dt_in = float(np.median(np.diff(t_in)))
    t_ep = t_in[k_ep]
    pos_rx = pos_in[k_ep]
    vel_rx = vel_in[k_ep]
    jerk_rx = _epoch_jerk(vel_in, dt_in, k_ep)  # = np.gradient(np.gradient(vel_in, dt_in), dt_in)[k_ep]
    m_ep = t_ep.size
    n_ch = int(config.n_channels)

    if isinstance(gps_time0, tuple):
        week0, sow0 = int(gps_time0[0]), float(gps_time0[1])
    else:
        w, s = split_time(float(gps_time0))
        week0, sow0 = int(w), float(s)
    s_rx = sow0 + t_ep  # seconds of week0 (may exceed a week: the sources accept that)

    prns = np.asarray(constellation.prns, dtype=np.int64)
    n_prn = prns.size

    # ---- satellite states: broadcast positions on a 1 s node grid (for visibility and the
    # light-time iteration) and the smooth broadcast errors on the same grid --------------
    g0 = math.floor(s_rx[0] - 0.2) - 1.0
    g1 = math.ceil(s_rx[-1]) + 2.0
    s_nodes = np.arange(g0, g1 + 0.5 * _NODE_S, _NODE_S)
    st = constellation.sat_state(prns[None, :], s_nodes[:, None], np.int64(week0))
    valid_b = np.asarray(st.valid, dtype=bool) & np.all(np.isfinite(st.pos_e), axis=-1)
    pos_b = np.where(valid_b[..., None], st.pos_e, 0.0)
    vel_b = np.where(valid_b[..., None], st.vel_e, 0.0)
    zeros = np.zeros(valid_b.shape)

    orbit_err = SmoothProcess.draw(rng, (n_prn, 3), np.array(config.orbit_error_rac_m), config.orbit_error_tau_s)
    d_rac = orbit_err.value(s_nodes - s_nodes[0])  # (G, P, 3)
    axes = rac_axes(
        np.where(valid_b[..., None], pos_b, [1.0, 0.0, 0.0]), np.where(valid_b[..., None], vel_b, [0.0, 1.0, 0.0])
    )
    d_e = np.where(valid_b[..., None], np.einsum("gpji,gpj->gpi", axes, d_rac), 0.0)  # rows R, A, C -> ECEF
    dv_e = np.gradient(d_e, _NODE_S, axis=0, edge_order=2)
    clk_err = SmoothProcess.draw(rng, n_prn, config.sat_clock_error_s, config.sat_clock_error_tau_s)
    dc = clk_err.value(s_nodes - s_nodes[0])
    dcd = clk_err.rate(s_nodes - s_nodes[0])
    # a broadcast set change is a jump of the broadcast only: the true satellite stays
    # continuous (offsets per set, zero for the first one; see _set_change_offsets)
    tgd_fn = getattr(constellation, "tgd", None)
    select_fn = getattr(constellation, "select", None)
    set_offsets = None
    if select_fn is not None:
        rows_nodes = np.asarray(select_fn(prns[None, :], s_nodes[:, None], np.int64(week0)))
        off_nodes, off_rows = set_change_offsets(constellation, prns, s_nodes, week0, rows_nodes, valid_b)
        if off_rows:
            set_offsets = off_rows
    if set_offsets is None:
        table_t = _SatTable(s_nodes[0], pos_b + d_e, vel_b + dv_e, zeros, zeros, valid_b)
    else:
        table_t = _SatTable(s_nodes[0], pos_b + d_e - off_nodes[..., 0:3], vel_b + dv_e - off_nodes[..., 3:6],
                            zeros, zeros, valid_b)
    table_err = _SatTable(s_nodes[0], d_e, dv_e, dc, dcd, valid_b)

    # ---- visibility and channels ---------------------------------------------------------
    # elevations of every PRN on a ~1 s sub-grid of epochs, linearly interpolated between
    # (the error is ~1e-9 rad: elevation varies on the scale of minutes)
    n_sub = max(int(round(config.rate_hz)), 1)
    k_sub = np.unique(np.append(np.arange(0, m_ep, n_sub), m_ep - 1))
    pgrid = np.broadcast_to(np.arange(n_prn)[None, :], (k_sub.size, n_prn))
    sgrid = np.broadcast_to(s_rx[k_sub, None] - 0.075, (k_sub.size, n_prn))
    p_approx, v_sub = table_t.eval(pgrid, sgrid, pos_only=True)
    el_sub, _ = elevation_azimuth(pos_rx[k_sub, None, :], earth_rotation(p_approx, 0.075))
    j = np.clip(np.searchsorted(k_sub, np.arange(m_ep), side="right") - 1, 0, k_sub.size - 2)
    frac = ((np.arange(m_ep) - k_sub[j]) / (k_sub[j + 1] - k_sub[j]))[:, None]
    el_all = (1.0 - frac) * el_sub[j] + frac * el_sub[j + 1]
    vis = v_sub[j] & v_sub[j + 1] & (el_all >= config.elevation_mask_rad)
    pidx, new_sat = assign_channels(vis, el_all, n_ch)
    occupied = pidx >= 0
    p = np.maximum(pidx, 0)
    del el_all, vis, frac, j, el_sub, p_approx, v_sub, st, pos_b, vel_b, axes, d_rac  # peak memory

    # ---- light time, geometry ------------------------------------------------------------
    rr = np.broadcast_to(pos_rx[:, None, :], (m_ep, n_ch, 3))
    s_q = np.broadcast_to(s_rx[:, None], (m_ep, n_ch))
    # tau = 0.075, then 3 times tau = |earth_rotation(table_t(p, s_q - tau), tau) - rr| / c
    tau = np.empty((m_ep, n_ch))
    _nb.light_time(float(table_t.s0), float(_NODE_S), table_t.pos, table_t.vel, np.ascontiguousarray(p),
                   np.ascontiguousarray(s_rx, dtype=float), np.ascontiguousarray(pos_rx, dtype=float), OMEGA_E_GPS,
                   C_LIGHT, 0.075, 3, tau)
    s_tx = s_q - tau
    # the broadcast state exactly at the transmit time (no interpolation: a set change is
    # a jump in the broadcast), plus the errors (and set-change offsets) for the truth
    ps_b, vs_b = np.full((m_ep, n_ch, 3), np.nan), np.full((m_ep, n_ch, 3), np.nan)
    clk_bc, drift_bc, tgd = np.full((m_ep, n_ch), np.nan), np.full((m_ep, n_ch), np.nan), np.zeros((m_ep, n_ch))
    ex = constellation.sat_state(prns[p[occupied]], s_tx[occupied], np.int64(week0))
    ps_b[occupied], vs_b[occupied] = ex.pos_e, ex.vel_e
    clk_bc[occupied], drift_bc[occupied] = ex.clk_s, ex.clk_drift
    if tgd_fn is not None:
        tgd[occupied] = np.nan_to_num(tgd_fn(prns[p[occupied]], s_tx[occupied], np.int64(week0)))
    clk_bc = clk_bc - tgd  # the L1 C/A user's satellite clock
    occupied = occupied & np.all(np.isfinite(ps_b), axis=-1) & np.isfinite(clk_bc)
    ps_b, vs_b = np.where(occupied[..., None], ps_b, 0.0), np.where(occupied[..., None], vs_b, 0.0)
    clk_bc, drift_bc = np.where(occupied, clk_bc, 0.0), np.where(occupied, np.nan_to_num(drift_bc), 0.0)
    same_prev = np.zeros((m_ep, n_ch), dtype=bool)
    same_prev[1:] = occupied[1:] & occupied[:-1] & (pidx[1:] == pidx[:-1])
    d_pos, d_vel, d_clk, _, _ = table_err.eval(p, s_tx)
    del table_t, table_err, ex
    off_q = None
    if set_offsets is not None:
        # the offset of the set each query used: that of its node interval where both ends
        # hold the same set, else (the interval of a switch) by the set's own row
        off_q = np.zeros((m_ep, n_ch, 7))
        qi = np.flatnonzero(occupied.reshape(-1))
        qp = p.reshape(-1)[qi]
        qs = s_tx.reshape(-1)[qi]
        g = np.clip(np.floor((qs - s_nodes[0]) / _NODE_S).astype(np.int64), 0, s_nodes.size - 2)
        same = rows_nodes[g, qp] == rows_nodes[g + 1, qp]
        vals = np.where(same[:, None], off_nodes[g, qp], 0.0)
        amb = np.flatnonzero(~same)
        if amb.size:
            rows_q = np.asarray(select_fn(prns[qp[amb]], qs[amb], np.int64(week0)))
            vals[amb] = [set_offsets.get(int(r), np.zeros(7)) for r in rows_q]
        off_q.reshape(-1, 7)[qi] = vals
        del vals, qi, qp, qs, g, same
    # true state = broadcast + error (- offset), all rotated by earth_rotation(., tau); range,
    # unit vector, exact range rate, LOS jerk: one numba pass (the operations of
    # geometry)
    shp3 = (m_ep, n_ch, 3)
    ps_t, vs_t, ps_br, vs_br, u = (np.empty(shp3) for _ in range(5))
    clk_t, rho, rho_dot, jerk_los = (np.empty((m_ep, n_ch)) for _ in range(4))
    c = np.ascontiguousarray
    _nb.geometry(c(ps_b), c(vs_b), c(clk_bc), c(d_pos), c(d_vel), c(d_clk),
                 off_q if off_q is not None else np.zeros((1, 1, 7)), off_q is not None, c(tau), c(pos_rx), c(vel_rx),
                 c(jerk_rx), OMEGA_E_GPS, C_LIGHT, ps_t, vs_t, clk_t, ps_br, vs_br, rho, u, rho_dot, jerk_los)
    ps_b, vs_b = ps_br, vs_br
    del off_q, d_pos, d_vel, d_clk, ps_br, vs_br
    el, az = elevation_azimuth(pos_rx[:, None, :], ps_t)

    # ---- receiver clock ------------------------------------------------------------------
    clock = simulate_oscillator(
        m_ep + 1,
        dt,
        config.oscillator,
        rng,
        bias0=config.clock_bias0_sigma_s * rng.standard_normal(),
        drift0=config.clock_drift0_sigma * rng.standard_normal(),
    )
    b_r = clock.bias_s[1:]
    rcv_rate_mps = C_LIGHT * np.diff(clock.bias_s) / dt

    # ---- atmosphere, relativity ----------------------------------------------------------
    lat, lon, h = ecef_to_geodetic(pos_rx)
    alpha = np.asarray(getattr(constellation, "iono_alpha", np.full(4, np.nan)), dtype=float)
    beta = np.asarray(getattr(constellation, "iono_beta", np.full(4, np.nan)), dtype=float)
    if not (np.all(np.isfinite(alpha)) and np.all(np.isfinite(beta))):
        alpha, beta = np.array(config.klobuchar_alpha), np.array(config.klobuchar_beta)
    el_safe = np.where(occupied, el, 0.5 * math.pi)
    iono_model = C_LIGHT * klobuchar_delay_s(alpha, beta, lat[:, None], lon[:, None], el_safe, az, s_rx[:, None])
    tropo_model = tropo_delay_m(lat[:, None], h[:, None], el_safe)
    # pierce point on the thin shell: |r + s u| = R + H
    r_shell = _R_EARTH_MEAN + _IONO_SHELL_M
    ru = np.einsum("msi,msi->ms", rr, u)
    s_ipp = -ru + np.sqrt(np.maximum(ru**2 - np.einsum("msi,msi->ms", rr, rr) + r_shell**2, 0.0))
    ipp = rr + s_ipp[..., None] * u
    iono_field = SmoothField.draw(rng, config.iono_residual, config.iono_length_m, config.iono_tau_s)
    iono_true = iono_model * np.maximum(1.0 + iono_field.value(ipp, t_ep[:, None]), 0.1)
    tropo_field = SmoothField.draw(rng, config.tropo_residual_m, config.tropo_length_m, config.tropo_tau_s)
    tropo_zen_res = tropo_field.value(pos_rx, t_ep) * np.exp(-np.maximum(h, 0.0) / config.tropo_scale_height_m)
    tropo_true = tropo_model + tropo_zen_res[:, None] * tropo_mapping(el_safe)
    if config.shapiro:
        r_s = np.linalg.norm(ps_t, axis=-1)
        r_r = np.linalg.norm(rr, axis=-1)
        shapiro = 2.0 * GM / C_LIGHT**2 * np.log((r_s + r_r + rho) / (r_s + r_r - rho))
    else:
        shapiro = np.zeros_like(rho)

    # ---- multipath (per PRN, then gathered) ---------------------------------------------
    def mp_units():
        code = gauss_markov_unit(rng, m_ep, n_prn, config.multipath_tau_s, dt)
        carr = gauss_markov_unit(rng, m_ep, n_prn, config.multipath_tau_s, dt)
        rows = np.arange(m_ep)[:, None]
        return code[rows, p], carr[rows, p]

    # ---- per frequency -------------------------------------------------------------------
    slow = -C_LIGHT * clk_t + tropo_true + shapiro  # slowly varying; the carrier rate sees their mean rate
    range_code = rho + C_LIGHT * b_r[:, None]
    common = dict(
        el=el,
        occupied=occupied,
        new_sat=new_sat,
        same_prev=same_prev,
        t=t_ep,
        pos_rx=pos_rx,
        jerk_los=jerk_los,
        rcv_rate_mps=rcv_rate_mps,
        range_rate=rho_dot,
        jammer=jammer,
        config=config,
        rng=rng,
        dt=dt,
    )
    mpc, mpp = mp_units()
    l1 = track_frequency(
        freq_hz=F_L1,
        power_offset_db=0.0,
        range_code=range_code,
        slow=slow,
        iono_code=iono_true,
        mp_unit_code=mpc,
        mp_unit_carrier=mpp,
        **common,
    )
    l2_obs = None
    if config.dual_frequency:
        gamma = (F_L1 / F_L2) ** 2
        l2_extra = -C_LIGHT * (1.0 - gamma) * tgd  # the L2 clock is clk - gamma TGD, the L1 one clk - TGD
        mpc2, mpp2 = mp_units()
        l2 = track_frequency(
            freq_hz=F_L2,
            power_offset_db=config.l2_power_offset_db,
            range_code=range_code,
            slow=slow + l2_extra,
            iono_code=gamma * iono_true,
            mp_unit_code=mpc2,
            mp_unit_carrier=mpp2,
            **common,
        )
        l2_obs = GnssL2Observations(
            pseudorange_m=l2["pr"],
            pseudorange_rate_mps=l2["prr"],
            carrier_phase_cyc=l2["phase"],
            cn0_dbhz=l2["cn0_reported"],
            sigma_pr_m=l2["sigma_pr"],
            sigma_prr_mps=l2["sigma_prr"],
            lock_count=l2["lock"],
            channel_mode=l2["mode"],
            tgd_s=np.where(occupied, tgd, np.nan),
        )

    # ---- assemble ------------------------------------------------------------------------
    nan = np.nan
    occ3 = occupied[..., None]
    prn_out = np.where(occupied, prns[p], -1)
    obs = GnssObservations(
        t=t_ep.copy(),
        prn=prn_out,
        sat_pos_e=np.where(occ3, ps_b, nan),
        sat_vel_e=np.where(occ3, vs_b, nan),
        sat_clk_s=np.where(occupied, clk_bc, nan),
        sat_clk_drift=np.where(occupied, drift_bc, nan),
        iono_m=np.where(occupied, iono_model, nan),
        tropo_m=np.where(occupied, tropo_model, nan),
        elevation=np.where(occupied, el, nan),
        pseudorange_m=l1["pr"],
        pseudorange_rate_mps=l1["prr"],
        carrier_phase_cyc=l1["phase"],
        cn0_dbhz=l1["cn0_reported"],
        sigma_pr_m=l1["sigma_pr"],
        sigma_prr_mps=l1["sigma_prr"],
        lock_count=l1["lock"],
        mode=epoch_mode(l1["mode"], occupied, config.tracking.min_channels),
    )
    if not keep_truth:
        return GnssSimulation(obs, None, l2_obs)
    truth = GnssTruth(
        t=t_ep.copy(),
        prn=prn_out,
        range_m=np.where(occupied, rho, nan),
        range_rate_mps=np.where(occupied, rho_dot, nan),
        sat_pos_e=np.where(occ3, ps_t, nan),
        sat_vel_e=np.where(occ3, vs_t, nan),
        sat_clk_s=np.where(occupied, clk_t, nan),
        rcv_clock_bias_s=b_r,
        rcv_clock_drift=clock.drift[1:],
        iono_m=np.where(occupied, iono_true, nan),
        tropo_m=np.where(occupied, tropo_true, nan),
        shapiro_m=np.where(occupied, shapiro, nan),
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
    return GnssSimulation(obs, truth, l2_obs)
