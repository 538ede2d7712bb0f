"""Multi-GNSS, dual-frequency observations for ``micronav process``'s main filter
(docs/real-data.md, "Multi-GNSS through the whole filter"; issue 13 item 3).

With ``[gnss] systems`` other than ``"G"`` or ``iono_free = true`` the RINEX 2/3 file is read
with every system (:func:`micronav.gnss.rinex.read_obs_mixed`) and formed into the same
:class:`~micronav.core.types.GnssObservations` as the GPS L1 path of
:mod:`.gnss_observations`, with these differences:

* **satellites**: those of the systems asked for, PRN codes ``100 k + n``
  (:func:`micronav.gnss.signals.sv_code`: GPS keeps its PRNs), so that the main filter gives
  each system beyond the reference clock its inter-system-bias state (docs/model.md (M-77));
* **pseudorange**: the signal choice of :func:`micronav.gnss.spp_multi.select_signals`: one
  frequency (the system's first band) or, with ``iono_free``, the ionosphere-free combination
  ``a1 P1 + a2 P2`` of the system's two bands (GLONASS with the satellite's FDMA channel);
  its sigma the DLL's (from the first band's C/N0, :func:`.gnss_observations.dll_sigma_m`)
  times the combination's noise factor ``sqrt(a1^2 + a2^2)``;
* **satellite states**: :func:`micronav.gnss.spp_multi.satellite_states`, the SPP's own
  (broadcast records of every system, or SP3 orbits and RINEX clocks; a precise clock's drift
  by a central difference over +-15 s), the Sagnac rotation at each system's Earth rate;
* **satellite clock reference**: the broadcast clock refers to each system's own signal
  (GPS L1 C/A-P1 ... ), the precise clocks to the ionosphere-free combination of the
  products' pair (:data:`~micronav.gnss.signals.PRODUCT_BANDS`): the group delays of
  :func:`~micronav.gnss.spp_multi.group_delays` (TGD / BGD) are taken off, which is nothing
  for the ionosphere-free combination against precise clocks, and the broadcast TGD for one
  frequency against them (no DCB file is read: GPS C1 against P1 keeps its P1-C1 bias,
  +-0.8 m; GLONASS has no TGD at all);
* **model corrections**: no ionosphere on the combination, Klobuchar scaled by
  ``(f_L1 / f)^2`` on one frequency; Saastamoinen;
* **rates**: carrier-derived as on GPS L1, the carrier of the same signals (the
  ionosphere-free combination of the two carriers with ``iono_free``), sigma
  ``sqrt(2) sigma_phase_m nf / D``; or the Doppler of the same signals;
  the continuity from both carriers' loss-of-lock bits and the geometry-free combination.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from micronav.core.types import GnssObservations
from micronav.core.units import C_LIGHT
from micronav.gnss import spp_multi as SM
from micronav.gnss.broadcast import OMEGA_E, MultiBroadcast
from micronav.gnss.models import earth_rotation
from micronav.gnss.rinex import RinexError
from micronav.gnss.signals import SYSTEM_NAMES, sv_code
from micronav.processing.gnss_observations import (
    GnssFormOptions,
    _atmosphere,
    _carrier_rate_correction,
    carrier_continuity,
    dll_sigma_m,
    epoch_times,
    pack_observations,
)

__all__ = ["MultiSource", "read_multi", "form_observations_multi", "spp_multi_track"]


@dataclass(frozen=True)
class MultiSource:
    """The multi-GNSS inputs: the observations (every system), the broadcast records
    (``nav``, every system the navigation files hold), the precise orbit and clock (or None),
    the systems asked for and whether the ionosphere-free combination is."""

    obs: object
    nav: MultiBroadcast
    orbit: object | None
    clock: object | None
    systems: str
    iono_free: bool

    @property
    def precise(self):
        return SM.Precise(self.orbit, self.clock) if self.orbit is not None else None


class ProcessInputError(ValueError):
    """One line naming the file and what it lacks."""


def read_multi(obs_path, nav_path, sp3_path, clk_path, systems: str, iono_free: bool) -> MultiSource:
    """Read the files and check that every system asked for is in the observations and has
    an orbit source (one line naming the file and the system otherwise)."""
    from micronav.gnss import precise
    from micronav.gnss.rinex import read_nav, read_obs_mixed

    systems = SM.parse_systems(systems)
    obs = read_obs_mixed(obs_path)
    missing = [s for s in systems if s not in obs.systems]
    if missing:
        raise ProcessInputError(f"{obs_path}: no {' '.join(SYSTEM_NAMES[s] + ' (' + s + ')' for s in missing)} "
                                f"observations ([gnss] systems = {systems!r}; the file has "
                                f"{' '.join(s for s in SM.SUPPORTED if s in obs.systems) or 'no system'})")
    nav = MultiBroadcast([read_nav(p) for p in (nav_path if isinstance(nav_path, (list, tuple)) else [nav_path])])
    orbit = clock = None
    if sp3_path is not None:
        orbit = precise.read_sp3(sp3_path, systems)
        clock = precise.read_rinex_clock(clk_path, systems) if clk_path is not None else None
        have = {int(p) // 100 for p in orbit.prn}
        lack = [s for s in systems if sv_code(s + "01") // 100 not in have]
        if lack:
            raise ProcessInputError(f"{sp3_path}: no orbits of {' '.join(SYSTEM_NAMES[s] for s in lack)} "
                                    f"([gnss] systems = {systems!r})")
    elif clk_path is not None:
        raise ProcessInputError(f"{clk_path}: a clock file needs its orbits (--sp3)")
    else:
        lack = [s for s in systems if s not in nav.record_times]
        if lack:
            raise ProcessInputError(f"{', '.join(nav.paths)}: no navigation records of "
                                    f"{' '.join(SYSTEM_NAMES[s] for s in lack)} ([gnss] systems = {systems!r}; "
                                    f"give their navigation file or --sp3/--clk)")
    try:
        SM.check_inputs(obs, nav, systems, orbit, clock)
    except RinexError as e:
        raise ProcessInputError(str(e)) from None
    return MultiSource(obs, nav, orbit, clock, systems, bool(iono_free))


def spp_multi_track(src: MultiSource, obs, mask_rad: float):
    """:func:`~micronav.gnss.spp_multi.solve_spp_multi` of ``obs`` (epochs of ``src.obs``) with
    the same systems, signals and products as the filter's observations."""
    return SM.solve_spp_multi(obs, src.nav, systems=src.systems, iono_free=src.iono_free, orbit=src.orbit,
                              clock=src.clock, mask_rad=mask_rad)


def _signal_obs(obs, sig, kind: str):
    """(M, S, 2) the observable ``kind`` (``'L'`` phase, ``'D'`` Doppler, ``'S'`` C/N0) of the
    signals whose codes ``sig`` chose per epoch and band, and (M, S, 2) its loss-of-lock
    indicators (zeros where the file has none)."""
    col = {s: j for j, s in enumerate(obs.sv)}
    M = len(obs)
    n = len(sig.sv)
    val = np.full((M, n, 2), np.nan)
    lli = np.zeros((M, n, 2), dtype=np.int64)
    for i, name in enumerate(sig.sv):
        j = col[name]
        for b in range(2):
            codes = sig.codes[:, i, b]
            for c in np.unique(codes):
                oc = kind + c[1:] if c else ""
                if not c or oc not in obs.obs:
                    continue
                sel = codes == c
                val[sel, i, b] = obs.obs[oc][sel, j]
                if oc in obs.lli:
                    lli[sel, i, b] = obs.lli[oc][sel, j]
    return val, lli


def form_observations_multi(src: MultiSource, rx_pos_e, week0: int, options: GnssFormOptions = GnssFormOptions(),
                            rx_clock_m=None) -> GnssObservations:
    """The epochs of ``src.obs`` (the systems of ``src``) as :class:`GnssObservations` on the
    time base of ``week0`` (module docstring); ``rx_pos_e`` (3,) or (M, 3) and ``rx_clock_m``
    (M,) as in :func:`.gnss_observations.form_observations`."""
    obs, nav = src.obs, src.nav
    chans = dict(nav.glonass_channels())
    chans.update(obs.glonass_channels)
    sig = SM.select_signals(obs, src.systems, src.iono_free, chans)
    M, P = sig.pr_m.shape
    t = epoch_times(obs, week0)
    rx = np.broadcast_to(np.asarray(rx_pos_e, dtype=float), (M, 3))
    rx_mp = np.broadcast_to(rx[:, None, :], (M, P, 3))
    names = np.array(sig.sv)
    sysl = np.array([s[0] for s in names])
    codes = np.array([sv_code(s) for s in names], dtype=np.int64)
    pr = sig.pr_m
    prefer_fnav = bool(src.iono_free or sig.bands.get("E", ("1",))[0] == "5")
    wk = np.int64(week0)
    rx_b = np.zeros(M) if (rx_clock_m is None or options.time_tags == "receiver") else np.asarray(rx_clock_m, float)
    t_sv = t[:, None] - (np.where(np.isfinite(pr), pr, 0.0) - rx_b[:, None]) / C_LIGHT
    # the satellite states of every (epoch, satellite) at once (the SPP's function)
    name_g = np.broadcast_to(names[None, :], (M, P)).ravel()
    code_g = np.broadcast_to(codes[None, :], (M, P)).ravel()
    st = SM.satellite_states(nav, src.precise, name_g, code_g, t_sv.ravel(), wk, prefer_fnav)
    col_g = np.broadcast_to(np.arange(P)[None, :], (M, P)).ravel()
    tgd = SM.group_delays(nav, name_g, st.rows, sysl[col_g], sig, col_g, src.precise is not None)
    shape = (M, P)
    clk = (st.clk_s - tgd).reshape(shape)
    drift = st.drift.reshape(shape)
    pos_tx, vel_tx = st.pos_e.reshape(shape + (3,)), st.vel_e.reshape(shape + (3,))
    omega = np.array([OMEGA_E[s] for s in sysl])[None, :]
    tau = np.linalg.norm(pos_tx - rx_mp, axis=-1) / C_LIGHT
    sat_pos = earth_rotation(pos_tx, tau, omega)
    sat_vel = earth_rotation(vel_tx, tau, omega)
    t_gps = t + week0 * 604800.0
    iono, tropo, el = _atmosphere(nav.iono_alpha, nav.iono_beta, rx_mp, sat_pos, t_gps[:, None])
    iono = np.zeros_like(iono) if src.iono_free else iono * (1575.42e6 / sig.freq_hz[:, 0])[None, :] ** 2
    ok = np.isfinite(pr) & st.valid.reshape(shape) & np.isfinite(sat_pos).all(axis=-1) & np.isfinite(clk)

    # carrier: the same signals (the combination with iono_free), metres
    lam = C_LIGHT / sig.freq_hz  # (P, 2); NaN on the second band with one frequency
    ph, lli = _signal_obs(obs, sig, "L")
    ph_m = ph * lam[None]
    two = sig.coef[:, 1] != 0.0
    phase_m = np.where(two[None, :], sig.coef[None, :, 0] * ph_m[..., 0] + sig.coef[None, :, 1] * ph_m[..., 1],
                       ph_m[..., 0])
    gf = np.where(two[None, :], ph_m[..., 0] - ph_m[..., 1], np.nan) if two.any() else None
    cont, lock = carrier_continuity(t, phase_m, lli[..., 0] | np.where(two[None, :], lli[..., 1], 0), gf,
                                    options.gf_slip_m)
    D = np.r_[np.nan, np.diff(t)]
    prr = np.full(shape, np.nan)
    sig_prr = np.full(shape, np.nan)
    nf = sig.noise_factor[None, :]
    if options.rate_source == "carrier":
        if M > 1:
            prr[1:] = np.where(cont[1:], (phase_m[1:] - phase_m[:-1]) / D[1:, None], np.nan)
            sig_prr[1:] = np.sqrt(2.0) * options.sigma_phase_m * nf / D[1:, None]
        if options.rate_geometry_correction and M > 1:
            dt_r = np.zeros(M) if (rx_clock_m is None or options.time_tags == "gps") else \
                np.asarray(rx_clock_m, dtype=float) / C_LIGHT
            geo = _StateOf(src, names, codes, prefer_fnav)
            prr += _carrier_rate_correction(geo, np.broadcast_to(np.arange(P)[None, :], shape), t, D, wk, rx_mp,
                                            dt_r, nav.iono_alpha, nav.iono_beta, week0,
                                            np.full(shape, src.iono_free))
    else:
        dop, _ = _signal_obs(obs, sig, "D")
        d_m = -dop * lam[None]
        prr = np.where(two[None, :], sig.coef[None, :, 0] * d_m[..., 0] + sig.coef[None, :, 1] * d_m[..., 1],
                       d_m[..., 0])
        sig_prr = np.where(np.isfinite(prr), options.sigma_doppler_mps * nf, np.nan)
    cn0, _ = _signal_obs(obs, sig, "S")
    cn0 = cn0[..., 0]
    cn0 = np.where((cn0 > 10.0) & (cn0 < 70.0), cn0, np.nan)
    sig_pr = np.where(np.isfinite(cn0), dll_sigma_m(cn0, options.dll_bandwidth_hz, options.dll_spacing_chips),
                      options.sigma_pr_m) * nf
    phase_cyc = np.where(np.isfinite(phase_m), ph[..., 0], np.nan)
    return pack_observations(t, ok, codes, sat_pos, sat_vel, clk, drift, iono, tropo, el, pr, prr, phase_cyc, cn0,
                             sig_pr, sig_prr, lock)


class _StateOf:
    """The ``state(columns, t, week) -> (pos, vel, ok)`` of the satellites of the columns
    (what :func:`.gnss_observations._carrier_rate_correction` asks its source for)."""

    def __init__(self, src: MultiSource, names, codes, prefer_fnav):
        self.src, self.names, self.codes, self.prefer_fnav = src, names, codes, prefer_fnav
        self.prec = src.precise

    def state(self, cols, t, week):
        cols = np.asarray(cols)
        shp = np.broadcast_shapes(cols.shape, np.shape(t))
        c = np.broadcast_to(cols, shp).ravel()
        tt = np.broadcast_to(np.asarray(t, dtype=float), shp).ravel()
        if self.prec is not None:
            pos, vel, _, _, ok = self.prec.state(self.codes[c], tt, week)
        else:
            s, _ = self.src.nav.sat_state(self.names[c], tt, week, self.prefer_fnav)
            pos, vel, ok = s.pos_e, s.vel_e, s.valid
        return pos.reshape(shp + (3,)), vel.reshape(shp + (3,)), ok.reshape(shp)
