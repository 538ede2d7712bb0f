"""Multi-GNSS single-point positioning: GPS, GLONASS, Galileo, BeiDou (and QZSS), single- or
dual-frequency (ionosphere-free) code, broadcast or precise (SP3 / RINEX clock) orbits and
clocks (docs/gnss.md, "Multi-GNSS SPP"; issue 13).

Per epoch (receive time tag ``t_rx``, GPS scale, receiver clock):

1. pseudorange per satellite: single frequency the first code found of the system's first
   band (:data:`micronav.gnss.signals.DEFAULT_BANDS`, codes in the order of
   :func:`~micronav.gnss.signals.pseudorange_codes`); with ``iono_free`` the combination
   ``P_IF = a1 P1 + a2 P2`` of the system's two bands (GPS L1/L2, GLONASS G1/G2 with the
   satellite's FDMA channel, Galileo E1/E5a, BeiDou B1I/B3I, QZSS L1/L2), satellites lacking
   either code left out;
2. transmission time ``t_tx = t_rx - P / c - dt_sv`` and the satellite state there, from the
   broadcast records (:class:`~micronav.gnss.broadcast.MultiBroadcast`) or, given
   ``orbit`` (SP3) and ``clock`` (RINEX clock; the SP3's own clocks without it), from the
   precise products: Lagrange orbit, linear clock, plus the relativistic clock term
   ``-2 r.v / c^2`` that the products leave out (IGS convention). With precise products a
   satellite without a precise clock at ``t_tx`` is left out -- never filled in from the
   broadcast -- and an epoch that loses its solution that way is flagged
   ``'no_precise_clock'``;
3. group delay of the signals against the clock's reference (TGD / BGD,
   :func:`~micronav.gnss.broadcast.group_delay_s`; with precise clocks, relative to the
   products' reference pair :data:`~micronav.gnss.signals.PRODUCT_BANDS`, so the
   ionosphere-free combination of that pair needs none);
4. weighted least squares for ``(x, y, z, c dt_r, ISB_s...)`` -- one receiver clock (of the
   first system of ``GRECJ`` present at the epoch, GPS in practice) and one inter-system bias
   per further system; model
   ``|R3(w_s tau) r_sat - r_rx| + c dt_r + ISB_s - c (dt_sv - T) + I + T_trop`` with the
   Sagnac rotation at the system's Earth rate ``w_s``, the Klobuchar delay scaled by
   ``(f_L1 / f)^2`` on single frequency (none on the ionosphere-free combination) and the
   Saastamoinen troposphere; weights as :mod:`micronav.gnss.spp` with the noise terms
   multiplied by the combination's noise factor ``sqrt(a1^2 + a2^2)`` (2.98 for GPS L1/L2).

Flags as :mod:`micronav.gnss.spp` (``'insufficient'`` below ``4 + n_ISB`` satellites,
``'poor_geometry'`` without redundancy or GDOP above ``gdop_max``) plus ``'no_precise_clock'``.
For GPS alone on L1 with broadcast orbits this is :func:`micronav.gnss.spp.solve_spp` to the
bit (tested). BeiDou GEO and IGSO satellites enter like the MEO ones (their orbits are
evaluated with their own ICD rules in :mod:`micronav.gnss.broadcast`). No RAIM, as in
:mod:`micronav.gnss.spp`.
"""

from __future__ import annotations

import types
from dataclasses import dataclass

import numpy as np

from micronav.core.earth import C_n_e, ecef_to_geodetic
from micronav.core.units import C_LIGHT, DEG
from micronav.gnss.broadcast import MAX_AGE_S, OMEGA_E, MultiBroadcast, check_coverage
from micronav.gnss.models import earth_rotation, elevation_azimuth, klobuchar_delay_s, tropo_delay_m
from micronav.gnss.precise import PreciseClock, PreciseOrbit, read_rinex_clock, read_sp3
from micronav.gnss.rinex import (
    MixedObs,
    NavData,
    RinexError,
    gps_seconds,
    gps_to_iso,
    read_nav,
    read_obs_mixed,
)
from micronav.gnss.signals import (
    DEFAULT_BANDS,
    GLONASS_CHANNEL_2021,
    PRODUCT_BANDS,
    SYSTEM_NAMES,
    frequency_hz,
    iono_free_coefficients,
    pseudorange_codes,
    sv_code,
)
from micronav.gnss.spp import SIGMA_A_M, SIGMA_B_M, SppResult, dops, write_csv

__all__ = ["SUPPORTED", "Signals", "select_signals", "carrier_smooth", "solve_spp_multi", "run_spp_multi",
           "parse_systems", "check_inputs", "satellite_states", "group_delays", "Precise"]

#: systems the solver takes
SUPPORTED = "GRECJ"
#: the order in which the reference clock is chosen
_CLOCK_ORDER = "GRECJ"


def parse_systems(text: str) -> str:
    """``'GREC'`` -> ``'GREC'`` (upper-cased, in GRECJ order); ValueError naming the letter."""
    t = text.strip().upper()
    bad = sorted(set(t) - set(SUPPORTED))
    if not t or bad:
        raise ValueError(f"--systems {text!r}: {'unknown system letter(s) ' + ''.join(bad) if bad else 'empty'} "
                         f"(expected letters of {SUPPORTED}: G GPS, R GLONASS, E Galileo, C BeiDou, J QZSS)")
    return "".join(s for s in SUPPORTED if s in t)


@dataclass(frozen=True)
class Signals:
    """The pseudoranges chosen: ``sv`` (S,) satellite names, ``pr_m`` (M, S) the code or the
    ionosphere-free combination (NaN where absent), ``bands`` per system (one or two band
    digits), ``codes`` (M, S, 2) the codes used ('' where none), ``coef`` (S, 2) the
    combination coefficients (1, 0 on single frequency), ``freq_hz`` (S, 2), ``noise_factor``
    (S,) ``sqrt(a1^2 + a2^2)``, ``notes`` what was left out and why."""

    sv: tuple[str, ...]
    pr_m: np.ndarray
    bands: types.MappingProxyType
    codes: np.ndarray
    coef: np.ndarray
    freq_hz: np.ndarray
    noise_factor: np.ndarray
    notes: tuple[str, ...]


def _first_code(obs: MixedObs, cols, candidates):
    """Per (epoch, column) the value of the first code of ``candidates`` that is finite, and
    which code it was."""
    m = len(obs)
    val = np.full((m, len(cols)), np.nan)
    code = np.full((m, len(cols)), "", dtype="<U3")
    for c in candidates:
        if c not in obs.obs:
            continue
        v = obs.obs[c][:, cols]
        take = ~np.isfinite(val) & np.isfinite(v)
        val[take] = v[take]
        code[take] = c
    return val, code


def select_signals(obs: MixedObs, systems: str, iono_free: bool, glonass_channels: dict | None = None) -> Signals:
    """Choose the pseudoranges of the satellites of ``systems`` (module doc, step 1).

    A system whose file lacks every code of a band it needs is left out with a note; none
    left at all is a :class:`RinexError` naming the file and the codes it has.
    """
    chans = dict(GLONASS_CHANNEL_2021)
    chans.update(glonass_channels or {})
    notes: list[str] = []
    sv_all, pr_cols, code_cols, coef, freq, nf = [], [], [], [], [], []
    bands_used: dict[str, tuple[str, ...]] = {}
    for sysc in systems:
        cols = np.array([j for j, s in enumerate(obs.sv) if s[0] == sysc], dtype=np.int64)
        if not len(cols):
            notes.append(f"{SYSTEM_NAMES[sysc]}: no satellites in the observations")
            continue
        bands = DEFAULT_BANDS[sysc] if iono_free else DEFAULT_BANDS[sysc][:1]
        vals, codes, missing = [], [], []
        for b in bands:
            v, c = _first_code(obs, cols, pseudorange_codes(sysc, b, iono_free))
            if not np.isfinite(v).any():
                missing.append(b)
            vals.append(v)
            codes.append(c)
        if missing:
            have = sorted(c for c in obs.obs_types.get(sysc, next(iter(obs.obs_types.values()), ()))
                          if c[:1] in "CP")
            notes.append(f"{SYSTEM_NAMES[sysc]} left out: no pseudorange on band(s) {' '.join(missing)} "
                         f"(looked for {' '.join(c for b in missing for c in pseudorange_codes(sysc, b, iono_free))}; "
                         f"the file has {' '.join(have) or 'none'})")
            continue
        names = [obs.sv[j] for j in cols]
        f = np.zeros((len(cols), 2))
        keep = np.ones(len(cols), dtype=bool)
        for i, name in enumerate(names):
            ch = chans.get(int(name[1:])) if sysc == "R" else None
            if sysc == "R" and ch is None:
                keep[i] = False
                continue
            f[i, 0] = frequency_hz(sysc, bands[0], ch)
            f[i, 1] = frequency_hz(sysc, bands[1], ch) if len(bands) > 1 else np.nan
        if not keep.all():
            notes.append(f"GLONASS {' '.join(n for n, k in zip(names, keep) if not k)} left out: frequency channel unknown")
        if iono_free:
            a1, a2 = iono_free_coefficients(f[:, 0], f[:, 1])
            pr = a1[None, :] * vals[0] + a2[None, :] * vals[1]
            cf = np.stack([a1, a2], axis=-1)
        else:
            pr = vals[0]
            cf = np.stack([np.ones(len(cols)), np.zeros(len(cols))], axis=-1)
        code2 = np.stack([codes[0], codes[1] if len(codes) > 1 else np.full_like(codes[0], "")], axis=-1)
        for i in np.nonzero(keep)[0]:
            sv_all.append(names[i])
            pr_cols.append(pr[:, i])
            code_cols.append(code2[:, i])
            coef.append(cf[i])
            freq.append(f[i])
            nf.append(float(np.hypot(cf[i, 0], cf[i, 1])))
        bands_used[sysc] = bands
    if not sv_all:
        raise RinexError(obs.path, None, f"no usable pseudoranges for the systems {systems}"
                         f"{' with --iono-free' if iono_free else ''}: " + "; ".join(notes))
    m = len(obs)
    return Signals(
        sv=tuple(sv_all), pr_m=np.stack(pr_cols, axis=1) if pr_cols else np.zeros((m, 0)),
        bands=types.MappingProxyType(bands_used), codes=np.stack(code_cols, axis=1),
        coef=np.array(coef), freq_hz=np.array(freq), noise_factor=np.array(nf), notes=tuple(notes),
    )


def _phase_code(code: str) -> str:
    """The carrier-phase observable of the same signal: ``C1C`` -> ``L1C``; RINEX 2 ``C1`` /
    ``P1`` -> ``L1``, ``P2`` / ``C2`` -> ``L2``, ``C5`` -> ``L5``."""
    return "L" + code[1:] if code else ""


#: a jump of the geometry-free phase (m) or of code minus carrier (m, times the noise factor)
#: between two epochs that is taken as a cycle slip
SLIP_GF_M = 0.10
SLIP_CMC_M = 8.0


def carrier_smooth(obs: MixedObs, sig: Signals, window_s: float) -> Signals:
    """The pseudoranges of ``sig`` smoothed with the carrier of the same signals (Hatch
    filter): ``P_s(k) = P(k) / n + (n - 1) / n (P_s(k-1) + Phi(k) - Phi(k-1))``, ``n`` the
    epochs since the arc began, at most ``window_s / interval``. With the ionosphere-free
    combination the carrier is the same combination (no divergence); on one frequency the
    ionosphere makes code and carrier diverge by ``2 dI`` over the window (keep it short
    then: ~100 s). An arc restarts at a gap, a loss-of-lock indicator (bit 0), a jump of the
    geometry-free phase over :data:`SLIP_GF_M` (two frequencies) or of code minus carrier
    over :data:`SLIP_CMC_M` times the noise factor. Where the phase is missing the code is
    kept as it is."""
    t = gps_seconds(obs.week, obs.sow)
    steps = np.diff(t)
    dt = float(np.median(steps[steps > 0])) if np.any(steps > 0) else 1.0
    n_max = max(1, int(round(window_s / dt)))
    col = {s: j for j, s in enumerate(obs.sv)}
    m, n_sv = sig.pr_m.shape
    out = sig.pr_m.copy()
    for i, name in enumerate(sig.sv):
        j = col[name]
        phase = np.zeros(m)
        gf = np.zeros(m)
        slip = np.zeros(m, dtype=bool)
        have = np.ones(m, dtype=bool)
        for b in range(2):
            a = sig.coef[i, b]
            if a == 0.0:
                continue
            lam = C_LIGHT / sig.freq_hz[i, b]
            codes = sig.codes[:, i, b]
            ph = np.full(m, np.nan)
            lli = np.zeros(m, dtype=np.int8)
            for c in np.unique(codes):
                pc = _phase_code(c)
                if not c or pc not in obs.obs:
                    continue
                sel = codes == c
                ph[sel] = obs.obs[pc][sel, j] * lam
                lli[sel] = obs.lli[pc][sel, j]
            phase = phase + a * ph
            gf = gf + (ph if b == 0 else -ph)  # lambda1 L1 - lambda2 L2
            slip |= (lli & 1) != 0
            have &= np.isfinite(ph)
        ok = have & np.isfinite(sig.pr_m[:, i])
        s_prev, n = np.nan, 0
        k_prev = -1
        for k in range(m):
            if not ok[k]:
                continue
            restart = (n == 0 or slip[k] or t[k] - t[k_prev] > 1.5 * dt
                       or (sig.coef[i, 1] != 0.0 and abs((gf[k] - gf[k_prev])) > SLIP_GF_M)
                       or abs((sig.pr_m[k, i] - phase[k]) - (sig.pr_m[k_prev, i] - phase[k_prev]))
                       > SLIP_CMC_M * sig.noise_factor[i])
            n = 1 if restart else min(n + 1, n_max)
            s_prev = sig.pr_m[k, i] if n == 1 else sig.pr_m[k, i] / n + (n - 1) / n * (s_prev + phase[k] - phase[k_prev])
            out[k, i] = s_prev
            k_prev = k
    return Signals(sig.sv, out, sig.bands, sig.codes, sig.coef, sig.freq_hz, sig.noise_factor,
                   sig.notes + (f"code smoothed with the carrier over {window_s:g} s",))


class Precise:
    """Satellite states from SP3 (+ RINEX clock) at (week, sow) queries, names -> codes."""

    def __init__(self, orbit: PreciseOrbit, clock: PreciseClock | None):
        self.orbit, self.clock = orbit, clock
        self.have_clock = set((clock if clock is not None else orbit).prn.tolist())

    def clock_s(self, codes, sow, week):
        src = self.clock if self.clock is not None else self.orbit
        return src.clock(codes, sow, week)

    def state(self, codes, sow, week):
        """pos (n, 3), vel (n, 3) by central difference of the interpolation (+-0.5 s), clock
        with the relativistic term -2 r.v / c^2, valid."""
        pos, ok = self.orbit.position(codes, sow, week)
        p_hi, ok_hi = self.orbit.position(codes, sow + 0.5, week)
        p_lo, ok_lo = self.orbit.position(codes, sow - 0.5, week)
        vel = p_hi - p_lo
        clk = self.clock_s(codes, sow, week)
        rel = -2.0 * np.sum(pos * vel, axis=-1) / C_LIGHT**2
        valid = ok & ok_hi & ok_lo & np.isfinite(clk)
        return pos, vel, clk + rel, valid, ok & ok_hi & ok_lo


class SatStates(types.SimpleNamespace):
    """What :func:`satellite_states` returns: ``t_tx`` transmission time (s of the query's
    week), ``pos_e``, ``vel_e`` (n, 3) ECEF at ``t_tx`` (not rotated for the flight time),
    ``clk_s`` the clock with the relativistic term and no group delay, ``drift`` (s/s),
    ``valid``, ``orbit_ok`` (a precise orbit but maybe no clock), ``rows`` the broadcast record
    per satellite (None without a navigation file)."""


#: half the interval of the central difference that gives a precise clock's drift, s (the
#: clock files' 30 s records, linear between them)
_PRECISE_DRIFT_H_S = 15.0


def satellite_states(nav, prec, names, codes, t_sv, week, prefer_fnav: bool = False) -> SatStates:
    """The satellite states at transmission for the pseudoranges of ``names`` (n,) (their
    :func:`~micronav.gnss.signals.sv_code` ``codes``) whose satellite clocks read ``t_sv`` (s of
    GPS ``week``): ``t_tx = t_sv - dt_sv(t_sv)`` and the state there from the precise products
    ``prec`` (:class:`Precise`; the broadcast records ``rows`` still looked up for the group
    delays) or the broadcast ``nav`` (module doc, step 2; also what ``micronav process``
    forms its multi-GNSS observations with, :mod:`micronav.processing.gnss_multi`)."""
    if prec is not None:
        c0 = prec.clock_s(codes, t_sv, week)
        t_tx = t_sv - np.nan_to_num(c0)
        pos, vel, clk, good, orbit_ok = prec.state(codes, t_tx, week)
        h = _PRECISE_DRIFT_H_S
        drift = (prec.clock_s(codes, t_tx + h, week) - prec.clock_s(codes, t_tx - h, week)) / (2.0 * h)
        rows = None
        if nav is not None:
            _, rows = nav.sat_state(names, t_tx, week, prefer_fnav)
        return SatStates(t_tx=t_tx, pos_e=pos, vel_e=vel, clk_s=clk, drift=drift, valid=good, orbit_ok=orbit_ok,
                         rows=rows)
    st0, _ = nav.sat_state(names, t_sv, week, prefer_fnav)
    t_tx = t_sv - np.nan_to_num(st0.clk_s)
    st, rows = nav.sat_state(names, t_tx, week, prefer_fnav)
    return SatStates(t_tx=t_tx, pos_e=st.pos_e, vel_e=st.vel_e, clk_s=st.clk_s, drift=st.clk_drift, valid=st.valid,
                     orbit_ok=st.valid, rows=rows)


def _design(los, sys_idx, present):
    """Rows ``[-los, 1, one-hot of the further systems present]``: the clock column is the
    clock of the first system present, each other system present gets its bias column."""
    ref = int(np.argmax(present))
    cols = [-los, np.ones((len(los), 1))]
    isb = [s for s in range(1, len(present)) if present[s] and s != ref]
    cols += [(sys_idx == s).astype(float)[:, None] for s in isb]
    return np.hstack(cols), isb


def _solve_epoch(pr, sat_pos, sat_clk, sys_idx, omega, iono_scale, noise, alpha, beta, t_gps, mask_rad, x0,
                 n_sys, max_iter=15):
    """WLS of one epoch (module doc, step 4). ``x = [r_rx (3), c dt_r, ISB_1 .. ISB_{n_sys-1}]``
    (m); ``sys_idx`` (n,) each satellite's system, 0 the reference (its bias is 0 by
    definition). Returns ``(x, use, los, v, iterations, converged, systems present)``."""
    x = np.zeros(3 + n_sys)
    x[:4] = x0[:4]
    n = len(pr)
    use = np.ones(n, dtype=bool)
    iono = tropo = np.zeros(n)
    present = np.zeros(n_sys, dtype=bool)
    it = 0

    def model(x):
        tau = np.linalg.norm(sat_pos - x[:3], axis=1) / C_LIGHT
        sat = earth_rotation(sat_pos, tau, omega)
        d = sat - x[:3]
        rho = np.linalg.norm(d, axis=1)
        bias = np.where(sys_idx > 0, x[3 + sys_idx], 0.0)
        return sat, d / rho[:, None], rho + x[3] + bias

    for it in range(1, max_iter + 1):
        rx = x[:3]
        sat, los, rng = model(x)
        near_surface = abs(np.linalg.norm(rx) - 6.371e6) < 1.0e5
        if near_surface:
            lat, lon, h = ecef_to_geodetic(rx)
            el, az = elevation_azimuth(rx, sat)
            iono = C_LIGHT * klobuchar_delay_s(alpha, beta, lat, lon, el, az, t_gps) * iono_scale
            iono = np.nan_to_num(iono)  # no coefficients (or ionosphere-free): no correction
            tropo = tropo_delay_m(lat, h, el)
            use = el >= mask_rad
            s_el = np.maximum(np.sin(el), 0.05)
            var = (SIGMA_A_M**2 + SIGMA_B_M**2 / s_el**2) * noise**2 + (0.5 * iono) ** 2 + (0.1 * tropo) ** 2
        else:
            iono = tropo = np.zeros(n)
            use = np.ones(n, dtype=bool)
            var = np.ones(n)
        v = pr - (rng - C_LIGHT * sat_clk + iono + tropo)
        present = np.array([np.any(use & (sys_idx == s)) for s in range(n_sys)])
        h_mat, isb = _design(los[use], sys_idx[use], present)
        if use.sum() < h_mat.shape[1]:
            return x, use, los, v, it, False, present
        w = 1.0 / np.sqrt(var[use])
        dx_p, *_ = np.linalg.lstsq(h_mat * w[:, None], v[use] * w, rcond=None)
        dx = np.zeros_like(x)
        dx[:4] = dx_p[:4]
        dx[[3 + s for s in isb]] = dx_p[4:]
        x = x + dx
        ref = int(np.argmax(present))
        if ref > 0:  # the reference system is absent: the clock is system ref's
            x[3 + ref] = 0.0
        if np.linalg.norm(dx) < 1e-4 and near_surface:
            break
    sat, los, rng = model(x)
    v = pr - (rng - C_LIGHT * sat_clk + iono + tropo)
    converged = abs(np.linalg.norm(x[:3]) - 6.371e6) < 1.0e5
    return x, use, los, v, it, converged, present


def _dops_multi(los, sys_idx, present, pos_e):
    """DOPs from the unweighted design with the bias columns of the systems present (GDOP
    over position and the clock); :func:`micronav.gnss.spp.dops` for one system."""
    if present.sum() <= 1:
        return dops(los, pos_e)
    g, _ = _design(los, sys_idx, present)
    if len(los) < g.shape[1]:
        return (np.nan,) * 4
    try:
        q = np.linalg.inv(g.T @ g)
    except np.linalg.LinAlgError:
        return (np.inf,) * 4
    lat, lon, _ = ecef_to_geodetic(pos_e)
    c = C_n_e(lat, lon)  # rows north, up, east
    q_n = c @ q[:3, :3] @ c.T
    return (float(np.sqrt(np.trace(q[:4, :4]))), float(np.sqrt(np.trace(q[:3, :3]))),
            float(np.sqrt(q_n[0, 0] + q_n[2, 2])), float(np.sqrt(q_n[1, 1])))


def solve_spp_multi(
    obs: MixedObs,
    nav: MultiBroadcast | NavData | None,
    *,
    systems: str = "G",
    iono_free: bool = False,
    orbit: PreciseOrbit | None = None,
    clock: PreciseClock | None = None,
    mask_rad: float = 15.0 * DEG,
    gdop_max: float = 6.0,
    smooth_s: float | None = None,
) -> SppResult:
    """Multi-GNSS SPP over every epoch of ``obs`` (module doc). ``nav`` gives the broadcast
    orbits (and the Klobuchar coefficients, the group delays and the GLONASS channels);
    ``orbit`` / ``clock`` the precise products, read with the systems wanted
    (``read_sp3(path, "GREC")``). The result's ``isb_m`` holds per further system its bias
    against the reference clock, m (NaN where the system is absent or the reference is not
    GPS); ``svs_used`` the satellite names per epoch. ``smooth_s``: smooth the code with
    the carrier over that window first (:func:`carrier_smooth`; None: raw code)."""
    systems = parse_systems(systems)
    if isinstance(nav, NavData):
        nav = MultiBroadcast(nav)
    if orbit is None and clock is not None:
        raise ValueError("a precise clock file needs the SP3 orbits (--sp3) as well")
    chans = dict(nav.glonass_channels()) if nav is not None else {}
    chans.update(obs.glonass_channels)  # the receiver's own word first
    sig = select_signals(obs, systems, iono_free, chans)
    if smooth_s:
        sig = carrier_smooth(obs, sig, smooth_s)
    sv = np.array(sig.sv)
    sysl = np.array([s[0] for s in sv])
    sys_used = "".join(s for s in _CLOCK_ORDER if s in set(sysl))
    prec = Precise(orbit, clock) if orbit is not None else None
    codes_int = np.array([sv_code(s) for s in sv], dtype=np.int64)
    omega = np.array([OMEGA_E[s] for s in sysl])
    # Klobuchar (an L1 delay) on each signal: (f_L1 / f)^2 on the first band; none on IF
    iono_scale = np.zeros(len(sv)) if iono_free else (1575.42e6 / sig.freq_hz[:, 0]) ** 2
    alpha = nav.iono_alpha if nav is not None else np.full(4, np.nan)
    beta = nav.iono_beta if nav is not None else np.full(4, np.nan)
    prefer_fnav = bool(iono_free or sig.bands.get("E", ("1",))[0] == "5")
    m = len(obs)
    pos = np.full((m, 3), np.nan)
    clk = np.full(m, np.nan)
    isb = {s: np.full(m, np.nan) for s in sys_used[1:]}
    nsat = np.zeros(m, dtype=np.int64)
    used, used_sv = [], []
    dop = np.full((m, 4), np.nan)
    flags = np.empty(m, dtype=object)
    res_rms = np.full(m, np.nan)
    iters = np.zeros(m, dtype=np.int64)
    x_prev = np.zeros(4)
    for k in range(m):
        w, sow = int(obs.week[k]), float(obs.sow[k])
        ok = np.isfinite(sig.pr_m[k])
        names, pr, cint, sl = sv[ok], sig.pr_m[k, ok], codes_int[ok], sysl[ok]
        t_sv = sow - pr / C_LIGHT
        sat = satellite_states(nav, prec, names, cint, t_sv, w, prefer_fnav)
        sat_pos, sat_clk, good, rows = sat.pos_e, sat.clk_s, sat.valid, sat.rows
        lost_clock = sat.orbit_ok & ~good
        tgd = group_delays(nav, names, rows, sl, sig, ok, prec is not None)
        names, pr, sat_pos, sl = names[good], pr[good], sat_pos[good], sl[good]
        sat_clk = sat_clk[good] - tgd[good]
        sys_idx = np.array([sys_used.index(s) for s in sl], dtype=np.int64)
        n_sys = len(sys_used)
        if len(names) < 4:
            flags[k] = "no_precise_clock" if (lost_clock.any() and len(names) + lost_clock.sum() >= 4) else "insufficient"
            used.append(())
            used_sv.append(())
            continue
        x, use, los, v, it, conv, present = _solve_epoch(
            pr, sat_pos, sat_clk, sys_idx, omega[ok][good], iono_scale[ok][good], sig.noise_factor[ok][good],
            alpha, beta, gps_seconds(w, sow), mask_rad, x_prev, n_sys,
        )
        iters[k] = it
        n_use = int(use.sum())
        nsat[k] = n_use
        n_par = 3 + int(present.sum())
        if n_use < n_par or not conv:
            flags[k] = "no_precise_clock" if lost_clock.any() else "insufficient"
            used.append(())
            used_sv.append(())
            continue
        x_prev = x[:4].copy()
        pos[k] = x[:3]
        clk[k] = x[3]
        if sys_used[0] == "G":
            for s_i, s in enumerate(sys_used[1:], start=1):
                if present[s_i]:
                    isb[s][k] = x[3 + s_i]
        used.append(tuple(int(n[1:]) for n in names[use] if n[0] == "G"))
        used_sv.append(tuple(str(n) for n in names[use]))
        dop[k] = _dops_multi(los[use], sys_idx[use], present, x[:3])
        res_rms[k] = float(np.sqrt(np.mean(v[use] ** 2)))
        flags[k] = "poor_geometry" if (n_use < n_par + 1 or not dop[k, 0] <= gdop_max) else "ok"
    return SppResult(
        week=obs.week.copy(), sow=obs.sow.copy(),
        epoch_iso=tuple(gps_to_iso(w, s) for w, s in zip(obs.week, obs.sow)),
        pos_e=pos, clock_m=clk, clock_s=clk / C_LIGHT, n_sats=nsat, prns_used=tuple(used),
        gdop=dop[:, 0], pdop=dop[:, 1], hdop=dop[:, 2], vdop=dop[:, 3], flag=flags.astype(str),
        residual_rms_m=res_rms, iterations=iters,
        svs_used=tuple(used_sv), isb_m=types.MappingProxyType(isb), systems=sys_used, iono_free=bool(iono_free),
        notes=sig.notes,
    )


def group_delays(nav, names, rows, sl, sig: Signals, ok, precise: bool):
    """T (s) of each satellite's pseudorange or combination: ``a1 T(b1) + a2 T(b2)`` against
    the broadcast clock; against precise clocks the same minus that of the products'
    reference pair (module doc, step 3). 0 where the records do not say (GLONASS, or no
    broadcast record of the satellite)."""
    n = len(names)
    out = np.zeros(n)
    if nav is None or rows is None:
        return out
    coef = sig.coef[ok]
    for sysc in np.unique(sl):
        if sysc == "R":
            continue
        q = np.nonzero(sl == sysc)[0]
        bands = sig.bands[sysc]
        t = coef[q, 0] * nav.group_delay_s(names[q], rows[q], bands[0])
        if len(bands) > 1:
            t = t + coef[q, 1] * nav.group_delay_s(names[q], rows[q], bands[1])
        if precise:
            r1, r2 = PRODUCT_BANDS[sysc]
            a1, a2 = iono_free_coefficients(frequency_hz(sysc, r1), frequency_hz(sysc, r2))
            t = t - (a1 * nav.group_delay_s(names[q], rows[q], r1) + a2 * nav.group_delay_s(names[q], rows[q], r2))
        out[q] = np.nan_to_num(t)
    return out


def check_inputs(obs: MixedObs, nav: MultiBroadcast | None, systems: str, orbit=None, clock=None) -> None:
    """One-line errors for inputs that cannot give a single solution: a navigation file
    with no record of the systems wanted (and no SP3), or none within the validity of any
    epoch; SP3 or clock files of another time (docs/gnss.md, "Bad input")."""
    if obs.time_system not in ("GPS", "GAL", "QZS"):
        raise RinexError(obs.path, None, f"epochs in the time system {obs.time_system!r} (TIME OF FIRST OBS): "
                         "expected GPS time tags (GPS, GAL or QZS, which are GPS time)")
    t_obs = gps_seconds(obs.week, obs.sow)
    want = "".join(s for s in parse_systems(systems) if s in obs.systems)
    if not want:
        raise RinexError(obs.path, None, f"no satellites of the systems {parse_systems(systems)} "
                         f"(the file has {' '.join(obs.systems) or 'none'})")
    if orbit is not None:
        check_coverage(obs.path, t_obs, orbit.path, orbit.t_gps_s, 900.0, "SP3 epoch")
        have = {s for s in want if any(sv_code(s + "01") // 100 == p // 100 for p in orbit.prn)}
        if not have:
            raise RinexError(orbit.path, None, f"no orbits of the systems {want} in the SP3 file")
        if clock is not None:
            check_coverage(obs.path, t_obs, clock.path, clock.t_gps_s, 900.0, "clock record")
        return
    if nav is None:
        raise ValueError("no orbit source: give a navigation file or --sp3")
    have = [s for s in want if s in nav.record_times]
    path = ", ".join(nav.paths)
    if not have:
        raise RinexError(path, None, f"navigation records of {' '.join(nav.systems) or 'no system'} only: the "
                         f"observations of {obs.path} need {' '.join(SYSTEM_NAMES[s] for s in want)} "
                         f"(give a navigation file of those systems, or --sp3/--clk)")
    best = None
    for s in have:
        try:
            check_coverage(obs.path, t_obs, path, nav.record_times[s], MAX_AGE_S[s],
                           f"{SYSTEM_NAMES[s]} navigation record")
            return
        except RinexError as e:
            best = best or e
    raise best


def run_spp_multi(obs_path, nav_path, *, sp3_path=None, clk_path=None, systems: str = "G",
                  iono_free: bool = False, out_csv=None, mask_deg: float = 15.0,
                  gdop_max: float = 6.0, smooth_s: float | None = None) -> SppResult:
    """Read the files (RINEX 2/3, compressed or not), check that they belong together
    (:func:`check_inputs`), solve (:func:`solve_spp_multi`), optionally write the CSV."""
    systems = parse_systems(systems)
    obs = read_obs_mixed(obs_path)
    navs = [read_nav(p) for p in ([nav_path] if not isinstance(nav_path, (list, tuple)) else nav_path)]
    nav = MultiBroadcast(navs)
    orbit = read_sp3(sp3_path, systems) if sp3_path is not None else None
    clock = read_rinex_clock(clk_path, systems) if clk_path is not None else None
    check_inputs(obs, nav, systems, orbit, clock)
    result = solve_spp_multi(obs, nav, systems=systems, iono_free=iono_free, orbit=orbit, clock=clock,
                             mask_rad=mask_deg * DEG, gdop_max=gdop_max, smooth_s=smooth_s)
    if out_csv is not None:
        write_csv(result, out_csv)
    return result

