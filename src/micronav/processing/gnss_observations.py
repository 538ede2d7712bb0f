"""A receiver's RINEX into the main filter's observation arrays (docs/real-data.md, "The GNSS
measurements"; docs/model.md §5.2, (M-17); §9.3, (M-34)).

The main filter takes :class:`~micronav.core.types.GnssObservations`: per epoch and receiver
channel the L1 code pseudorange, a pseudorange rate, the satellite state at transmit time in
the ECEF frame of the receive time, its clock, the receiver's model corrections and sigmas.
The simulator forms them from its truth; :func:`form_observations` forms the same arrays from a
RINEX observation file and an ephemeris (broadcast, or SP3 orbits and clock files), so the
filter cannot tell where they came from:

* **time base**: seconds of the GPS week of the first epoch (``t = (week - week0) 604800 +
  sow``): float64 keeps 1e-10 s there, where continuous GPS seconds (~1.4e9) keep only 2e-7 s;
  tags at receiver time (``time_tags = 'receiver'``) go out on GPS time, ``t = tag - b / c``
  with ``b`` the epoch's receiver clock from its own pseudoranges at ``rx_pos_e`` (the
  filter's epoch is then the instant the antenna was where the ranges say: at 200 m/s a
  0.2 ms clock offset is 3 cm along track otherwise; docs/io.md, "Round trip");
* **transmit time** from the pseudorange, ``t_sv = t_rx - P / c`` (the satellite clock's
  reading, whatever the receiver clock's offset), then GPS time ``t_tx = t_sv - dt_sv(t_sv)``
  (``time_tags = 'gps'``: tags already in GPS time with the receiver clock only an additive
  term of the pseudorange, as micronav's simulator writes them: ``t_sv = t - (P - c dt_r) / c``
  with the SPP clock);
  the satellite's position and velocity there, rotated by the Earth's rotation over the flight
  time ``tau = |r_sat - r_rx| / c`` into the ECEF frame of the receive time
  (:func:`micronav.gnss.models.earth_rotation`, as the simulator does);
* **satellite clock**: broadcast ``af0..af2`` plus the relativistic term minus TGD (the L1 C/A
  user's clock); with precise products the clock file's (or the SP3's) clock plus the
  relativistic term ``-2 r.v / c^2`` minus the broadcast TGD (IGS clocks refer to the P1/P2
  ionosphere-free combination and leave the relativistic term out). SP3 positions are the
  satellite's centre of mass: the antenna offset (0.5-2.6 m, mostly radial) is not applied;
* **model corrections**: Klobuchar (the navigation file's ALPHA/BETA) and Saastamoinen with
  the MOPS mapping at the elevation seen from ``rx_pos_e`` (the SPP position);
* **pseudorange rate**, positive as the range opens, from the carrier (default): the phase
  advance over the last epoch ``lambda_1 (L1_k - L1_{k-1}) / D``. That is the *mean* rate over
  the epoch, which is what the filter's clock term takes (``prr_clock_mean_rate``, the mean
  clock rate over the epoch), but the filter predicts the *instantaneous* geometric rate at
  ``t_k`` (the simulator gives it). At D = 30 s the satellite's line-of-sight acceleration
  (up to ~0.2 m/s^2) makes the two differ by up to metres per second, so the part of the
  difference that the ephemeris knows is added:
  ``rho_dot(t_k) - (rho(t_k) - rho(t_k - D)) / D`` with the receiver held at ``rx_pos_e``
  (what the receiver's own motion adds is not known here: it is ``a_los D / 2``, 5 mm/s for
  0.1 m/s^2 along the line of sight at 10 Hz), and the mean rate of the model troposphere and
  ionosphere ``(T - I)`` over the epoch is taken out (the filter models neither rate;
  at 10 deg elevation the troposphere's alone is ~1 cm/s). ``rate_source = 'doppler'`` takes
  ``-lambda_1 D1`` instead (instantaneous: run the filter with ``prr_clock_mean_rate=False``);
* **carrier continuity** (``lock_count``): restarts at 0 where the phase is missing at the
  previous epoch, the loss-of-lock indicator's bit 0 is set, the epoch gap exceeds 1.5
  nominal intervals, or (with L2 phase) the geometry-free combination ``lambda_1 L1 -
  lambda_2 L2`` jumps by more than ``gf_slip_m`` over the epoch (against the previous
  epoch's change where there is one); a rate is formed only over a continuous arc;
* **channels**: a satellite keeps its receiver channel while it is tracked, a new one takes
  the lowest free channel (``S`` = the most satellites seen at once): the filter's cycle-slip
  and range-bias bookkeeping is per channel, as a receiver's is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from micronav.core.earth import ecef_to_geodetic
from micronav.core.types import GnssObservations
from micronav.core.units import C_LIGHT
from micronav.gnss.ephemeris import BroadcastEphemeris
from micronav.gnss.models import F_L1, F_L2, earth_rotation, elevation_azimuth, klobuchar_delay_s, tropo_delay_m
from micronav.gnss.rinex import SECONDS_PER_WEEK, ObsData

__all__ = ["SatelliteSource", "GnssFormOptions", "form_observations", "assign_channels", "epoch_times"]

LAMBDA_L1 = C_LIGHT / F_L1
LAMBDA_L2 = C_LIGHT / F_L2


@dataclass(frozen=True)
class GnssFormOptions:
    """How the measurements are formed (all SI): ``code`` the RINEX pseudorange observable
    (``'C1'`` or ``'P1'``); ``rate_source`` ``'carrier'`` or ``'doppler'``; ``iono_free_rate``
    the ionosphere-free combination of the L1 and L2 carrier rates where both are tracked;
    the code sigma from the C/N0 (``S1``, dB-Hz) by the DLL's thermal-noise formula with
    ``dll_bandwidth_hz`` and ``dll_spacing_chips`` (:func:`dll_sigma_m`), ``sigma_pr_m``
    where the file has no C/N0; ``sigma_phase_m`` the carrier-phase sigma (the rate's sigma is
    ``sqrt(2) sigma_phase_m / D``), ``sigma_doppler_mps`` the Doppler rate's; ``gf_slip_m``
    the geometry-free jump that marks a cycle slip; ``rate_geometry_correction`` whether the
    mean carrier rate is moved to the epoch (module docstring); ``doppler_pll_bandwidth_hz``
    (None: ``sigma_doppler_mps``) the carrier loop's bandwidth, for the Doppler rate's sigma
    from the C/N0 (:func:`doppler_sigma_mps`) where the carrier is tracked."""

    code: str = "C1"
    rate_source: str = "carrier"
    iono_free_rate: bool = False
    time_tags: str = "receiver"
    dll_bandwidth_hz: float = 1.0
    dll_spacing_chips: float = 0.5
    sigma_pr_m: float = 0.3
    sigma_phase_m: float = 0.003
    sigma_doppler_mps: float = 0.05
    gf_slip_m: float = 0.05
    rate_geometry_correction: bool = True
    doppler_pll_bandwidth_hz: float | None = None

    def __post_init__(self):
        if self.code not in ("C1", "P1"):
            raise ValueError(f"gnss.code must be 'C1' or 'P1', got {self.code!r}")
        if self.time_tags not in ("receiver", "gps"):
            raise ValueError(f"gnss.time_tags must be 'receiver' or 'gps', got {self.time_tags!r}")
        if self.rate_source not in ("carrier", "doppler"):
            raise ValueError(f"gnss.rate_source must be 'carrier' or 'doppler', got {self.rate_source!r}")


@dataclass(frozen=True)
class SatelliteSource:
    """Where satellite states come from: the broadcast ephemeris ``eph`` (always: TGD, the
    Klobuchar coefficients), optionally a precise orbit (:class:`micronav.gnss.precise.PreciseOrbit`)
    and a precise clock (:class:`~micronav.gnss.precise.PreciseClock`; default the SP3's clock)."""

    eph: BroadcastEphemeris
    orbit: object | None = None
    clock: object | None = None

    @property
    def precise(self) -> bool:
        return self.orbit is not None

    def clock_s(self, prns, t, week):
        """L1 C/A user's satellite clock (s) and its drift (s/s) at GPS time ``t`` of ``week``
        (transmit time), with validity; TGD removed."""
        st, tgd = self.eph.sat_state_tgd(prns, t, week)
        if not self.precise:
            return st.clk_s - np.nan_to_num(tgd), st.clk_drift, st.valid
        pos, vel, ok = self.state(prns, t, week)
        src = self.clock if self.clock is not None else self.orbit
        clk = src.clock(prns, t, week)
        rel = -2.0 * np.einsum("...i,...i->...", pos, vel) / C_LIGHT**2
        clk = clk + rel - np.nan_to_num(tgd)
        ok = ok & np.isfinite(clk)
        return clk, st.clk_drift, ok

    def state(self, prns, t, week):
        """Satellite position (m) and velocity (m/s) in ECEF at GPS time ``t``, valid mask."""
        if not self.precise:
            st = self.eph.sat_state(prns, t, week)
            return st.pos_e, st.vel_e, st.valid
        h = 0.5
        p, ok = self.orbit.position(prns, t, week)
        pa, oka = self.orbit.position(prns, np.asarray(t) + h, week)
        pb, okb = self.orbit.position(prns, np.asarray(t) - h, week)
        return p, (pa - pb) / (2.0 * h), ok & oka & okb


#: GPS C/A code chip, m
CHIP_CA_M = C_LIGHT / 1.023e6


def dll_sigma_m(cn0_dbhz, bandwidth_hz: float, spacing_chips: float, integration_s: float = 0.02):
    """Thermal-noise 1-sigma (m) of a coherent early-minus-late DLL (Kaplan & Hegarty,
    *Understanding GPS*, 2nd ed., 2006, eq. 5.70):
    ``chip sqrt(B d / (2 c/n0) (1 + 2 / ((2 - d) T c/n0)))``, ``c/n0 = 10^(C/N0 / 10)``."""
    cn0 = 10.0 ** (np.asarray(cn0_dbhz, dtype=float) / 10.0)
    d = spacing_chips
    return CHIP_CA_M * np.sqrt(bandwidth_hz * d / (2.0 * cn0) * (1.0 + 2.0 / ((2.0 - d) * integration_s * cn0)))


def doppler_sigma_mps(cn0_dbhz, bandwidth_hz: float, interval_s: float, integration_s: float = 0.02):
    """1-sigma (m/s) of a rate from the carrier loop's phase over one epoch ``interval_s``:
    ``sqrt(2) lambda_1 / (2 pi) sigma_PLL / interval``, with the PLL's thermal phase jitter
    (rad; Kaplan & Hegarty, *Understanding GPS*, 2nd ed., 2006, eq. 5.6)
    ``sigma_PLL = sqrt(B / c/n0 (1 + 1 / (2 T c/n0)))``, ``c/n0 = 10^(C/N0 / 10)`` (the phase
    noise of the two ends of the interval, independent; what micronav's simulated receiver
    reports for its rates)."""
    cn0 = 10.0 ** (np.asarray(cn0_dbhz, dtype=float) / 10.0)
    s_pll = np.sqrt(bandwidth_hz / cn0 * (1.0 + 1.0 / (2.0 * integration_s * cn0)))
    return np.sqrt(2.0) * s_pll * LAMBDA_L1 / (2.0 * np.pi) / interval_s


def epoch_times(obs: ObsData, week0: int) -> np.ndarray:
    """The receive time tags of ``obs`` as seconds of GPS week ``week0`` (module docstring)."""
    return (np.asarray(obs.week, dtype=np.int64) - int(week0)) * SECONDS_PER_WEEK + np.asarray(obs.sow, dtype=float)


def assign_channels(tracked: np.ndarray) -> tuple[np.ndarray, int]:
    """Receiver channels for the satellites tracked per epoch: ``tracked`` (M, P) bool over the
    file's satellites; returns ``channel`` (M, P) int (-1 where not tracked) and the number of
    channels. A satellite keeps its channel while tracked in consecutive epochs; a new one takes
    the lowest free channel."""
    M, P = tracked.shape
    channel = np.full((M, P), -1, dtype=np.int64)
    if M == 0:
        return channel, 0
    # only the epochs where the tracked set changes need the bookkeeping; the others repeat it
    change = np.r_[True, np.any(tracked[1:] != tracked[:-1], axis=1)]
    starts = np.flatnonzero(change)
    rows = np.full((len(starts), P), -1, dtype=np.int64)
    held: dict[int, int] = {}
    n_ch = 0
    for r, k in enumerate(starts.tolist()):
        now = set(np.flatnonzero(tracked[k]).tolist())
        held = {p: c for p, c in held.items() if p in now}
        used = set(held.values())
        free = (c for c in range(P) if c not in used)
        for p in sorted(now - held.keys()):
            held[p] = next(free)
        for p, c in held.items():
            rows[r, p] = c
            n_ch = max(n_ch, c + 1)
    channel[:] = rows[np.cumsum(change) - 1]
    return channel, n_ch


def _geometric_range(src: SatelliteSource, prns, t_rx, week, rx_pos_e, iterations: int = 3):
    """Light-time range (m) from receiver ``rx_pos_e`` (..., 3) at GPS time ``t_rx`` to the
    satellites (the receiver held still), the satellite position in the ECEF frame of the
    receive time, and validity."""
    tau = np.full(np.shape(t_rx), 0.075)
    for _ in range(iterations):
        pos, _, ok = src.state(prns, t_rx - tau, week)
        sat = earth_rotation(pos, tau)
        rho = np.linalg.norm(sat - rx_pos_e, axis=-1)
        tau = np.where(np.isfinite(rho), rho / C_LIGHT, 0.075)
    return rho, sat, ok


def _atmosphere(alpha, beta, rx_pos_e, sat_e, t_gps):
    """(iono_m, tropo_m, elevation) of the model corrections at the receiver."""
    lat, lon, h = ecef_to_geodetic(rx_pos_e)
    el, az = elevation_azimuth(rx_pos_e, sat_e)
    iono = C_LIGHT * klobuchar_delay_s(alpha, beta, lat, lon, el, az, t_gps)
    iono = np.nan_to_num(iono)  # no coefficients in the navigation file: no correction
    tropo = tropo_delay_m(lat, h, np.maximum(el, np.radians(1.0)))
    return iono, tropo, el


def form_observations(obs: ObsData, src: SatelliteSource, rx_pos_e, week0: int,
                      options: GnssFormOptions = GnssFormOptions(), rx_clock_m=None) -> GnssObservations:
    """The epochs of ``obs`` (GPS satellites) as :class:`GnssObservations` on the time base of
    ``week0`` (module docstring). ``rx_pos_e`` (3,) or (M, 3): where the receiver is, within
    kilometres (the SPP solution), for the elevations, the model corrections, the flight time
    and the carrier rate's geometry correction; ``rx_clock_m`` (M,) the receiver clock's bias
    (c dt_r, m; SPP) or None (zero): the epochs' true times ``t - dt_r`` for that correction."""
    M = len(obs)
    prn_file = np.asarray(obs.prn, dtype=np.int64)
    P = len(prn_file)
    t = epoch_times(obs, week0)
    rx = np.broadcast_to(np.asarray(rx_pos_e, dtype=float), (M, 3))
    rx_mp = np.broadcast_to(rx[:, None, :], (M, P, 3))
    pr = np.asarray(obs.get(options.code), dtype=float)
    prn_grid = np.broadcast_to(prn_file[None, :], (M, P))
    wk = np.int64(week0)
    eph = src.eph
    # transmit time from the pseudorange, then GPS time with the satellite clock; with tags in
    # GPS time (a simulator's convention) the receiver clock is not part of the flight time
    rx_b = np.zeros(M) if (rx_clock_m is None or options.time_tags == "receiver") else np.asarray(rx_clock_m, float)
    t_sv = t[:, None] - (np.where(np.isfinite(pr), pr, 0.0) - rx_b[:, None]) / C_LIGHT
    clk0, _, _ = src.clock_s(prn_grid, t_sv, wk)
    t_tx = t_sv - np.nan_to_num(clk0)
    clk, drift, ok_clk = src.clock_s(prn_grid, t_tx, wk)
    pos_tx, vel_tx, ok_st = src.state(prn_grid, t_tx, wk)
    tau = np.linalg.norm(pos_tx - rx_mp, axis=-1) / C_LIGHT
    sat_pos = earth_rotation(pos_tx, tau)
    sat_vel = earth_rotation(vel_tx, tau)
    t_gps = t + week0 * SECONDS_PER_WEEK
    iono, tropo, el = _atmosphere(eph.iono_alpha, eph.iono_beta, rx_mp, sat_pos, t_gps[:, None])
    ok = np.isfinite(pr) & ok_clk & ok_st & np.isfinite(sat_pos).all(axis=-1)

    # carrier continuity and the rates
    L1 = np.asarray(obs.get("L1"), dtype=float)
    lli1 = np.asarray(obs.lli["L1"], dtype=np.int64) if "L1" in obs.lli else np.zeros((M, P), dtype=np.int64)
    D = np.r_[np.nan, np.diff(t)]
    gf = LAMBDA_L1 * L1 - LAMBDA_L2 * np.asarray(obs.get("L2"), dtype=float) if "L2" in obs.obs else None
    cont, lock = carrier_continuity(t, L1, lli1, gf, options.gf_slip_m)
    prr = np.full((M, P), np.nan)
    sig_prr = np.full((M, P), np.nan)
    if options.rate_source == "carrier":
        dual = np.zeros((M, P), dtype=bool)
        if M > 1:
            rate1 = LAMBDA_L1 * (L1[1:] - L1[:-1]) / D[1:, None]
            sig1 = np.sqrt(2.0) * options.sigma_phase_m / D[1:, None]
            prr[1:] = np.where(cont[1:], rate1, np.nan)
            sig_prr[1:] = np.broadcast_to(sig1, rate1.shape)
            if options.iono_free_rate and "L2" in obs.obs:
                # the ionosphere-free combination of the two carrier rates (no ionospheric rate)
                L2 = np.asarray(obs.get("L2"), dtype=float)
                rate2 = LAMBDA_L2 * (L2[1:] - L2[:-1]) / D[1:, None]
                g1, g2 = F_L1**2 / (F_L1**2 - F_L2**2), F_L2**2 / (F_L1**2 - F_L2**2)
                dual[1:] = cont[1:] & np.isfinite(rate2)
                prr[1:] = np.where(dual[1:], g1 * rate1 - g2 * rate2, prr[1:])
                sig_prr[1:] = np.where(dual[1:], np.hypot(g1, g2) * sig1, sig_prr[1:])
        if options.rate_geometry_correction and M > 1:
            dt_r = np.zeros(M) if (rx_clock_m is None or options.time_tags == "gps") else \
                np.asarray(rx_clock_m, dtype=float) / C_LIGHT
            prr += _carrier_rate_correction(src, prn_grid, t, D, wk, rx_mp, dt_r, eph.iono_alpha, eph.iono_beta,
                                            week0, dual)
    else:
        d1 = np.asarray(obs.get("D1"), dtype=float)
        prr = -LAMBDA_L1 * d1
        sig_prr = np.where(np.isfinite(d1), options.sigma_doppler_mps, np.nan)
        if options.doppler_pll_bandwidth_hz is not None and M > 1:
            nominal = float(np.median(np.diff(t)))  # the receiver's epoch interval
            cn0_d = np.asarray(obs.get("S1"), dtype=float)
            pll = np.isfinite(d1) & np.isfinite(L1) & (cn0_d > 10.0) & (cn0_d < 70.0)
            sig_prr = np.where(pll, doppler_sigma_mps(np.where(pll, cn0_d, 40.0), options.doppler_pll_bandwidth_hz,
                                                      nominal), sig_prr)

    t_out = t
    if options.time_tags == "receiver":
        # receiver-time tags on GPS time: the receiver clock of each epoch from its own
        # pseudoranges at the approximate position (an error of 1 km there moves it by 3 us,
        # the tag by 0.7 mm of flight at 200 m/s; a receiver's millisecond clock jumps are followed)
        t_out = t - _epoch_clock_m(pr, ok, sat_pos, rx_mp, clk, iono, tropo) / C_LIGHT

    phase = np.where(np.isfinite(L1), L1, np.nan)
    cn0 = np.asarray(obs.get("S1"), dtype=float)
    cn0 = np.where((cn0 > 10.0) & (cn0 < 70.0), cn0, np.nan)  # dB-Hz; RINEX 2 receivers may write other units
    sig_pr = np.where(np.isfinite(cn0), dll_sigma_m(cn0, options.dll_bandwidth_hz, options.dll_spacing_chips),
                      options.sigma_pr_m)
    return pack_observations(t_out, ok, prn_file, sat_pos, sat_vel, clk, drift, iono, tropo, el, pr, prr, phase, cn0,
                             sig_pr, sig_prr, lock)


def carrier_continuity(t, phase, lli, gf, gf_slip_m: float):
    """``(cont, lock)`` (M, P): whether the carrier ``phase`` (M, P) is continuous from the
    previous epoch (both epochs have it, no loss-of-lock bit 0 in ``lli``, no gap over 1.5
    nominal intervals, the geometry-free ``gf`` (m; None: one frequency) not jumping by more
    than ``gf_slip_m``) and the lock count (module docstring, "carrier continuity")."""
    M, P = phase.shape
    D = np.r_[np.nan, np.diff(t)]
    nominal = float(np.median(np.diff(t))) if M > 1 else np.nan
    cont = np.zeros((M, P), dtype=bool)
    if M > 1:
        cont[1:] = np.isfinite(phase[1:]) & np.isfinite(phase[:-1]) & ((lli[1:] & 1) == 0)
        cont[1:] &= (D[1:] <= 1.5 * nominal + 1e-6)[:, None]
        if gf is not None:
            d1 = gf[1:] - gf[:-1]  # the ionosphere's change over the epoch, plus any slip
            # against the previous epoch's change where there is one (the ionosphere's trend
            # over 30 s reaches several cm near noon: the second difference removes it)
            jump = np.abs(d1)
            jump[1:] = np.where(np.isfinite(d1[:-1]), np.abs(d1[1:] - d1[:-1]), jump[1:])
            cont[1:] &= ~(np.isfinite(jump) & (jump > gf_slip_m))
    lock = np.zeros((M, P), dtype=np.int64)
    for k in range(1, M):
        lock[k] = np.where(cont[k], lock[k - 1] + 1, 0)
    return cont, lock


def pack_observations(t, ok, prn_file, sat_pos, sat_vel, clk, drift, iono, tropo, el, pr, prr, phase, cn0, sig_pr,
                      sig_prr, lock) -> GnssObservations:
    """The per-satellite arrays (M, P) (``sat_pos``, ``sat_vel`` (M, P, 3)) of the usable
    measurements ``ok`` on receiver channels (:func:`assign_channels`) as
    :class:`GnssObservations`; ``prn_file`` (P,) the satellites' PRN codes."""
    M = len(t)
    ch, S = assign_channels(ok)
    rows = np.nonzero(ch >= 0)
    k_i, p_i = rows
    c_i = ch[rows]

    def place(values, fill=np.nan, dtype=float, trailing=()):
        out = np.full((M, S) + trailing, fill, dtype=dtype)
        out[k_i, c_i] = values[k_i, p_i]
        return out

    prn_out = np.full((M, S), -1, dtype=np.int64)
    prn_out[k_i, c_i] = np.asarray(prn_file, dtype=np.int64)[p_i]
    prr_ok = np.where(ok, prr, np.nan)
    has_phase = np.isfinite(phase) & ok
    mode = np.where(has_phase.any(axis=1), 0, np.where(ok.any(axis=1), 1, 2)).astype(np.int64)
    return GnssObservations(
        t=t, prn=prn_out, sat_pos_e=place(sat_pos, trailing=(3,)), sat_vel_e=place(sat_vel, trailing=(3,)),
        sat_clk_s=place(clk), sat_clk_drift=place(drift), iono_m=place(iono), tropo_m=place(tropo),
        elevation=place(el), pseudorange_m=place(pr), pseudorange_rate_mps=place(prr_ok),
        carrier_phase_cyc=place(phase), cn0_dbhz=place(cn0),
        sigma_pr_m=place(sig_pr), sigma_prr_mps=place(sig_prr),
        lock_count=place(lock, fill=0, dtype=np.int64), mode=mode,
    )


def _epoch_clock_m(pr, ok, sat_pos, rx_mp, clk, iono, tropo) -> np.ndarray:
    """The receiver clock's bias ``c dt_r`` (m) of each epoch (M,): the median over its
    satellites of ``P - |r_sat - r_rx| + c dt_sv - I - T`` at the approximate position
    ``rx_mp``; 0 at an epoch without a usable pseudorange."""
    rho = np.linalg.norm(sat_pos - rx_mp, axis=-1)
    b = np.where(ok, pr - rho + C_LIGHT * clk - iono - tropo, np.nan)
    has = np.isfinite(b).any(axis=1)
    out = np.zeros(len(b))
    if has.any():
        out[has] = np.nanmedian(b[has], axis=1)
    return out


def _carrier_rate_correction(src, prn_grid, t, D, wk, rx_mp, dt_r, alpha, beta, week0, iono_free):
    """``rho_dot(t_k) - (rho(tau_k) - rho(tau_k-1)) / D - ((T - I)(tau_k) - (T - I)(tau_k-1)) / D``
    (M, P) with ``tau = t - dt_r`` the true times of the tags, the receiver held at ``rx_mp``
    (module docstring); NaN at the first epoch; no ionospheric term where ``iono_free`` (M, P).
    (A receiver clock drifting at 1.4e-6 s/s, as the GEONET receiver's does, shortens the true
    interval by that fraction: 1.1 mm/s on a rate of 800 m/s.)"""
    M = len(t)
    out = np.full(prn_grid.shape, np.nan)
    if M < 2:
        return out
    Dk = D[1:, None]
    tk = np.broadcast_to(t[1:, None], prn_grid[1:].shape)
    rx = rx_mp[1:]
    rho_k, sat_k, _ = _geometric_range(src, prn_grid[1:], tk - dt_r[1:, None], wk, rx)
    rho_p, sat_p, _ = _geometric_range(src, prn_grid[1:], tk - Dk - dt_r[:-1, None], wk, rx)
    # the instantaneous rate at t_k as the filter models it (light-time factor included)
    u = sat_k - rx
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    _, vel_k, _ = src.state(prn_grid[1:], tk - rho_k / C_LIGHT, wk)
    vel_k = earth_rotation(vel_k, rho_k / C_LIGHT)
    w = 7.2921151467e-5
    v_in = vel_k + np.stack([-w * sat_k[..., 1], w * sat_k[..., 0], np.zeros_like(rho_k)], axis=-1)
    k_fac = 1.0 / (1.0 + np.einsum("...i,...i->...", u, v_in) / C_LIGHT)
    rho_dot = k_fac * np.einsum("...i,...i->...", u, vel_k)
    t_gps = (tk + week0 * SECONDS_PER_WEEK)
    i_k, t_k_tropo, _ = _atmosphere(alpha, beta, rx, sat_k, t_gps)
    i_p, t_p_tropo, _ = _atmosphere(alpha, beta, rx, sat_p, t_gps - Dk)
    mean_geo = (rho_k - rho_p) / Dk
    mean_atm = (t_k_tropo - t_p_tropo) / Dk - np.where(iono_free[1:], 0.0, (i_k - i_p) / Dk)
    out[1:] = rho_dot - mean_geo - mean_atm
    return out
