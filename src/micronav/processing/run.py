"""``micronav process``: recorded IMU and GNSS (and the radar's sessions) through the main
filter and micronavigation, with no truth anywhere (docs/real-data.md; docs/io.md).

:func:`process` reads the files, aligns, forms the GNSS measurements
(:mod:`.gnss_observations`), runs :func:`micronav.estimation.main_filter.run_main_filter`
and, with sessions, :func:`micronav.estimation.session.run_session` per session; the files
are written by :mod:`.outputs`, all into a temporary directory renamed when complete.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from micronav.core import earth
from micronav.core.rotations import euler_to_C_b_n
from micronav.core.sensor_spec import imu_noise_model
from micronav.core.types import GnssObservations, ImuSamples
from micronav.core.units import DEG
from micronav.estimation import strapdown
from micronav.estimation.integrity import sanitize_imu
from micronav.estimation.main_filter import (
    MainFilterConfig,
    MainFilterResult,
    initial_covariance,
    micronav_handover,
    run_main_filter,
)
from micronav.estimation.session import MicronavConfig, SessionSolution, run_session
from micronav.gnss.ephemeris import BroadcastEphemeris
from micronav.gnss.rinex import SECONDS_PER_WEEK
from micronav.processing import alignment
from micronav.processing.config import ProcessConfig, build_imu_spec, load_config
from micronav.processing.gnss_observations import GnssFormOptions, SatelliteSource, form_observations

__all__ = ["ProcessInputs", "ProcessResult", "SessionOutput", "process", "prepare", "run_filter"]

#: SPP solutions used for the receiver's approximate track: one every this many seconds
#: (linear between them: in a 25 deg turn at 200 m/s the track is then off by ~0.5 km, which
#: moves an elevation by 3e-5 rad and a model delay by millimetres)
_SPP_STEP_S = 30.0


class ProcessError(ValueError):
    """Input that cannot be processed: one line naming the file and what is wrong."""


@dataclass(frozen=True)
class ProcessInputs:
    """What :func:`prepare` read and formed: the IMU increments (body axes ``fur``, SI, on the
    time base ``seconds of GPS week week0``), the GNSS observations on the same base, the
    initial state, the datasheet and the filter's configuration."""

    imu: ImuSamples
    imu_rate_hz: float
    imu_events: list
    imu_time_offset_s: float
    gnss: GnssObservations
    week0: int
    nav0: strapdown.NavState
    P0: np.ndarray
    filter_config: MainFilterConfig
    spec: object
    config: ProcessConfig
    alignment: dict
    spp: dict
    clock0: tuple | None = (0.0, 0.0)  # (bias m, drift m/s) at the start; None: the filter's, from the first epoch


@dataclass(frozen=True)
class SessionOutput:
    """One session's micronavigation: ``index`` the file's session number, ``solution`` the
    :class:`~micronav.estimation.session.SessionSolution`, ``sigma_pos_ksk``,
    ``sigma_vel_ksk`` (N+1, 3) its 1-sigma after the correction (interpolated from the
    error-model nodes), ``radar_used`` whether a radar look corrected it."""

    index: int
    solution: SessionSolution
    sigma_pos_ksk: np.ndarray
    sigma_vel_ksk: np.ndarray
    radar_used: bool


@dataclass(frozen=True)
class ProcessResult:
    inputs: ProcessInputs
    filter: MainFilterResult
    sessions: list
    timings_s: dict


def _say(progress: bool, t_start: float, text: str) -> None:
    if progress:
        print(f"[{time.monotonic() - t_start:6.1f} s] {text}", file=sys.stderr, flush=True)


_FAULT_WORDS = {"imu_gap": "gaps", "imu_duplicate": "duplicated samples", "imu_time_jump": "time-tag jumps",
                "imu_nan": "non-finite samples"}


def imu_fault_lines(log, path) -> list[str]:
    """One line per kind of fault the IMU log holds (what the main filter's sanitiser will
    repair, docs/robustness.md): how many, the first one's time and, for non-finite values,
    the file line that holds the first of them."""
    out = []
    kinds: dict[str, list] = {}
    for ev in log.events:
        kinds.setdefault(ev[1], []).append(ev)
    for kind, evs in kinds.items():
        first = evs[0]
        where = ""
        if kind == "imu_nan":
            line = _first_nan_line(path)
            where = f":{line}" if line else ""
        out.append(f"{path}{where}: {len(evs)} {_FAULT_WORDS.get(kind, kind)}, the first at t = {first[0]:.6f} s "
                   f"({first[2]}); the filter repairs them (held samples, dropped duplicates, resynchronised tags)")
    return out


def _first_nan_line(path) -> int | None:
    """The number of the first line of ``path`` with a non-finite field (nan, inf)."""
    import re

    pat = re.compile(r"(?<![a-z])(nan|inf)(?![a-z])", re.IGNORECASE)
    with open(path, errors="replace") as fh:
        for lineno, line in enumerate(fh, start=1):
            if not line.lstrip().startswith("#") and pat.search(line):
                return lineno
    return None


def _read_gnss(obs_path, nav_path, sp3_path, clk_path):
    from micronav.gnss import rinex

    obs = rinex.read_obs(obs_path)
    if len(obs) == 0 or len(obs.prn) == 0:
        raise ProcessError(f"{obs_path}: no GPS observations")
    nav = rinex.read_nav(nav_path)
    eph = BroadcastEphemeris.from_nav(nav)
    orbit = clock = None
    if sp3_path is not None:
        from micronav.gnss import precise

        orbit = precise.read_sp3(sp3_path)
        if clk_path is not None:
            clock = precise.read_rinex_clock(clk_path)
    elif clk_path is not None:
        raise ProcessError(f"{clk_path}: a clock file needs its orbits (--sp3)")
    return obs, SatelliteSource(eph, orbit, clock)


def _imu_time_base(t_imu: np.ndarray, week0: int, t_obs: np.ndarray, source: str) -> float:
    """The offset (s) that takes the IMU log's time tags to seconds of GPS week ``week0``:
    continuous GPS seconds lose ``week0`` weeks, seconds of week gain a week where the log's
    week is the next one (a week rollover between the first observation and the log)."""
    t0 = float(t_imu[0])
    if t0 >= SECONDS_PER_WEEK:  # continuous GPS seconds
        off = -week0 * SECONDS_PER_WEEK
    else:
        off = 0.0
        if t0 + SECONDS_PER_WEEK / 2 < float(t_obs[0]):
            off = SECONDS_PER_WEEK
    a, b = t0 + off, float(t_imu[-1]) + off
    if b < float(t_obs[0]) or a > float(t_obs[-1]):
        raise ProcessError(f"{source}: the IMU log spans [{t0:.3f}, {float(t_imu[-1]):.3f}] s and the observations "
                           f"[{float(t_obs[0]):.3f}, {float(t_obs[-1]):.3f}] s of GPS week {week0}: they do not overlap")
    return off


def _spp_track(obs, src: SatelliteSource, t_obs, t_from, mask_rad):
    """SPP at one epoch every :data:`_SPP_STEP_S` (and at the first epochs after ``t_from``):
    the receiver's approximate ECEF track and clock at every epoch (linear between the
    solutions), the first solution at or after ``t_from``, the clock there (bias m, drift m/s)
    and a summary."""
    from micronav.gnss import spp as spp_mod

    M = len(t_obs)
    step = max(1, int(round(_SPP_STEP_S / max(float(np.median(np.diff(t_obs))) if M > 1 else 1.0, 1e-3))))
    k_start = int(np.searchsorted(t_obs, t_from - 1e-6))
    # the last epoch too: the track is held constant past the last solution
    idx = np.unique(np.r_[np.arange(0, M, step), np.arange(k_start, min(M, k_start + 5)), M - 1])
    if isinstance(src, SatelliteSource):
        r = spp_mod.solve_spp(_take_epochs(obs, idx), src.eph, mask_rad)
    else:  # the multi-GNSS inputs: the SPP of the same systems, signals and products
        from micronav.processing.gnss_multi import spp_multi_track

        r = spp_multi_track(src, _take_epochs(obs, idx), mask_rad)
    good = np.isin(r.flag, ("ok", "poor_geometry")) & np.isfinite(r.pos_e).all(axis=1)
    if not good.any():
        raise ProcessError(f"{obs.path}: no epoch with a single-point solution (fewer than 4 satellites with ephemerides?)")
    t_sol = t_obs[idx][good]
    pos = r.pos_e[good]
    track = np.column_stack([np.interp(t_obs, t_sol, pos[:, i]) for i in range(3)])
    after = np.flatnonzero(t_sol >= t_from - 1e-6)
    first = int(after[0]) if len(after) else len(t_sol) - 1
    # the receiver clock at t_from: a line through the first few solutions (free-running
    # receiver clocks drift by hundreds of m/s, far beyond the filter's drift prior)
    clk = r.clock_m[good]
    sel = np.arange(first, min(len(t_sol), first + 5))
    if len(sel) >= 2 and np.ptp(t_sol[sel]) > 0:
        drift, bias_at = np.polyfit(t_sol[sel] - t_from, clk[sel], 1)
    else:
        drift, bias_at = 0.0, float(clk[first])
    summary = {"epochs_solved": int(len(idx)), "epochs_with_solution": int(good.sum()),
               "first_t_s": float(t_sol[first]), "first_pos_ecef_m": pos[first].tolist(),
               "first_clock_m": float(clk[first]), "clock_at_start_m": float(bias_at),
               "clock_drift_at_start_mps": float(drift), "mean_pos_ecef_m": pos.mean(axis=0).tolist()}
    clock_track = np.interp(t_obs, t_sol, clk)  # free-running clocks are smooth: linear between solutions
    return track, clock_track, pos[first], (float(bias_at), float(drift)), summary


def _take_epochs(obs, idx):
    """``obs`` restricted to the epochs ``idx``."""
    from dataclasses import replace

    sel = lambda d: {k: v[idx] for k, v in d.items()}  # noqa: E731
    return replace(obs, week=obs.week[idx], sow=obs.sow[idx], epoch_flag=obs.epoch_flag[idx],
                   rx_clock_offset_s=obs.rx_clock_offset_s[idx], obs=sel(obs.obs), lli=sel(obs.lli), ssi=sel(obs.ssi))


def _initial_state(cfg: ProcessConfig, imu: ImuSamples, pos0_e, spec):
    """(NavState, P0 (9, 9), alignment summary) at ``imu.t[0]``."""
    a = cfg.alignment
    noise = imu_noise_model(spec)
    s0 = cfg.initial_state
    if s0 is not None:
        pos0_e = np.asarray(s0.position_ecef_m, dtype=float)
        C_e_b = np.asarray(s0.C_e_b, dtype=float)
        P0 = np.diag(np.r_[np.full(3, s0.position_sigma_m**2), np.full(3, s0.velocity_sigma_mps**2),
                           np.full(3, (s0.attitude_sigma_deg * DEG) ** 2)])
        nav0 = strapdown.NavState(pos0_e, np.asarray(s0.velocity_ecef_mps, dtype=float), C_e_b)
        return nav0, P0, {"mode": "initial_state", "t_gps_s": s0.t_gps_s}
    lat, lon, h = (float(x) for x in earth.ecef_to_geodetic(pos0_e))
    C_n_e = earth.C_n_e(lat, lon)
    if a.mode == "static":
        if not alignment.is_static(imu, a.duration_s):
            raise ProcessError(f"the first {a.duration_s:g} s of the IMU log are not at rest (specific force or rate "
                               "varies): a static alignment needs them still; give [alignment] mode = 'given'")
        f_b, w_b, n = alignment.static_means(imu, a.duration_s)
        C_n_b = alignment.triad_alignment(f_b, w_b, lat, lon, h)
        ba = math.hypot(noise.accel_bias_sigma_mps2, noise.accel_gm_sigma_mps2)
        bg = math.hypot(noise.gyro_bias_sigma_radps, noise.gyro_gm_sigma_radps)
        tilt, heading = alignment.alignment_sigma(lat, ba, bg, noise.gyro_arw_rad_rts, a.duration_s)
        tilt = max(tilt, 1e-5)
        heading = max(heading, 1e-5)
        vel_n = np.zeros(3)
        vel_sigma = a.velocity_sigma_mps
        info = {"mode": "static", "duration_s": a.duration_s, "increments": n, "f_b_mps2": f_b.tolist(),
                "omega_ib_b_radps": w_b.tolist()}
    else:
        C_n_b = euler_to_C_b_n(a.psi_deg * DEG, a.theta_deg * DEG, a.gamma_deg * DEG).T
        tilt = heading = a.attitude_sigma_deg * DEG
        vel_n = np.asarray(a.velocity_nue_mps, dtype=float)
        vel_sigma = a.velocity_sigma_mps
        info = {"mode": "given"}
    from micronav.core.rotations import C_b_n_to_euler

    psi, theta, gamma = C_b_n_to_euler(C_n_b.T)
    info.update({"psi_deg": float(psi) / DEG, "theta_deg": float(theta) / DEG, "gamma_deg": float(gamma) / DEG,
                 "tilt_sigma_deg": tilt / DEG, "heading_sigma_deg": heading / DEG})
    C_e_n = C_n_e.T
    nav0 = strapdown.NavState(np.asarray(pos0_e, dtype=float), C_e_n @ vel_n, C_e_n @ C_n_b)
    P_att_n = np.diag([tilt**2, heading**2, tilt**2])  # north, up (heading), east
    P0 = np.zeros((9, 9))
    P0[0:3, 0:3] = np.eye(3) * a.position_sigma_m**2
    P0[3:6, 3:6] = np.eye(3) * vel_sigma**2
    P0[6:9, 6:9] = C_e_n @ P_att_n @ C_n_e
    return nav0, P0, info


def prepare(imu_path, imu_format: str, obs_path, nav_path, *, sp3_path=None, clk_path=None, config=None,
            axes: str | None = None, progress: bool = False, t_start: float | None = None) -> ProcessInputs:
    """Read and form everything the main filter needs (see :class:`ProcessInputs`)."""
    from micronav.io.imu_log import read_imu_log

    t_start = time.monotonic() if t_start is None else t_start
    cfg = config if isinstance(config, ProcessConfig) else load_config(config)
    log = read_imu_log(imu_path, imu_format, axes if axes is not None else cfg.imu.axes)
    _say(progress, t_start, f"IMU log {imu_path}: {len(log.imu)} increments at {log.rate_hz:.4g} Hz"
         + (f", {len(log.events)} faults reported" if log.events else ""))
    if progress:
        for line in imu_fault_lines(log, imu_path):
            print(line, file=sys.stderr, flush=True)
    if cfg.gnss.multi:  # [gnss] systems / iono_free: the multi-GNSS observations (processing/gnss_multi.py)
        from micronav.processing import gnss_multi

        src = gnss_multi.read_multi(obs_path, nav_path, sp3_path, clk_path, cfg.gnss.systems, cfg.gnss.iono_free)
        obs = src.obs
    else:
        obs, src = _read_gnss(obs_path, nav_path, sp3_path, clk_path)
    week0 = int(obs.week[0])
    from micronav.processing.gnss_observations import epoch_times

    t_obs = epoch_times(obs, week0)
    off = _imu_time_base(np.asarray(log.imu.t, dtype=float), week0, t_obs, str(imu_path))
    imu = ImuSamples(np.asarray(log.imu.t, dtype=float) + off, log.imu.dtheta_b, log.imu.dvel_b)
    _say(progress, t_start, f"RINEX {obs_path}: {len(obs)} epochs, " + (f"{len(obs.prn)} GPS satellites"
         if not cfg.gnss.multi else f"systems {cfg.gnss.systems}{' ionosphere-free' if cfg.gnss.iono_free else ''}"))
    mask = cfg.gnss.spp_mask_deg * DEG
    track, clock_track, pos0, clock0, spp_info = _spp_track(obs, src, t_obs, float(imu.t[0]), mask)
    _say(progress, t_start, f"SPP: {spp_info['epochs_with_solution']} of {spp_info['epochs_solved']} epochs solved")
    g = cfg.gnss
    opts = GnssFormOptions(code=g.code, rate_source=g.rate_source, sigma_pr_m=g.pr_sigma_m,
                           sigma_phase_m=g.phase_sigma_m, sigma_doppler_mps=g.doppler_sigma_mps, gf_slip_m=g.gf_slip_m,
                           iono_free_rate=g.iono_free_rate, dll_bandwidth_hz=g.dll_bandwidth_hz,
                           dll_spacing_chips=g.dll_spacing_chips, time_tags=g.time_tags,
                           doppler_pll_bandwidth_hz=g.doppler_pll_bandwidth_hz)
    if cfg.gnss.multi:
        gnss = gnss_multi.form_observations_multi(src, track, week0, opts, rx_clock_m=clock_track)
    else:
        gnss = form_observations(obs, src, track, week0, opts, rx_clock_m=clock_track)
    inside = (gnss.t >= imu.t[0] - 1e-6) & (gnss.t <= imu.t[-1] + 1e-6)
    gnss = _epochs(gnss, np.flatnonzero(inside))
    _say(progress, t_start, f"GNSS measurements: {len(gnss.t)} epochs in the IMU span, {gnss.prn.shape[1]} channels")
    spec = build_imu_spec(cfg, log.rate_hz)
    if cfg.initial_state is not None:
        t_s0 = cfg.initial_state.t_gps_s + off
        if abs(t_s0 - float(imu.t[0])) > 1.5 / log.rate_hz:
            raise ProcessError(f"config [initial_state] t_gps_s = {cfg.initial_state.t_gps_s}: the IMU log starts at "
                               f"{float(imu.t[0]) - off} s; the initial state must be at the log's first sample")
    nav0, P0, info = _initial_state(cfg, imu, pos0, spec)
    if cfg.initial_state is not None:
        # an external system's state: the filter takes the receiver clock from the first epoch's
        # residuals at that state (as the simulated runs do), not from the SPP solutions
        clock0 = None
    inst = cfg.installation
    fcfg = MainFilterConfig.from_imu_spec(
        spec, lever_gnss_b=tuple(inst.lever_gnss_m), pr_floor_m=g.pr_floor_m, prr_floor_mps=g.prr_floor_mps,
        gate_nsigma=g.gate_nsigma, elevation_mask_rad=g.mask_deg * DEG,
        prr_clock_mean_rate=(g.rate_source == "carrier") if g.rate_clock_mean is None else g.rate_clock_mean,
        clock_bias_sigma0_m=max(30.0, 3.0 * cfg.alignment.position_sigma_m),
    )
    return ProcessInputs(imu, log.rate_hz, list(log.events), off, gnss, week0, nav0, P0, fcfg, spec, cfg, info,
                         spp_info, clock0)


def _epochs(g: GnssObservations, idx) -> GnssObservations:
    from dataclasses import fields as dc_fields

    return GnssObservations(**{f.name: getattr(g, f.name)[idx] for f in dc_fields(g)})


#: above this speed (m/s) anywhere in the first pass, carrier-derived rates get the receiver's
#: own motion over the epoch (:func:`receiver_motion_correction`) and the filter runs again
_MOVING_MPS = 0.5


def run_filter(inp: ProcessInputs, handover_times=None) -> MainFilterResult:
    """The main filter over the prepared inputs (no altimeter). With carrier-derived rates and
    a receiver that moves, twice: the first pass gives the receiver's motion over each epoch,
    which the rates then take (:func:`receiver_motion_correction`)."""
    P0 = initial_covariance(inp.filter_config, inp.P0)
    cfg = inp.filter_config
    carrier = inp.config.gnss.rate_source == "carrier" and len(inp.gnss.t) > 1
    moving = carrier and float(np.linalg.norm(inp.nav0.vel_f)) > _MOVING_MPS
    if not moving:
        r = run_main_filter(inp.imu, inp.gnss, None, inp.nav0, P0, cfg, handover_times=handover_times,
                            clock=inp.clock0)
        if not (carrier and np.nanmax(np.linalg.norm(r.vel_e, axis=1)) > _MOVING_MPS):
            return r
    # the first pass on the pseudoranges alone: its acceleration over an epoch is the IMU's,
    # good to mm/s^2, whatever its slowly varying errors (they cancel in the correction)
    first = run_main_filter(inp.imu, inp.gnss, None, inp.nav0, P0, dataclasses.replace(cfg, use_pseudorange_rate=False),
                            clock=inp.clock0)
    gnss = receiver_motion_correction(inp.gnss, first)
    return run_main_filter(inp.imu, gnss, None, inp.nav0, P0, cfg, handover_times=handover_times, clock=inp.clock0)


def receiver_motion_correction(gnss: GnssObservations, first: MainFilterResult) -> GnssObservations:
    """Carrier-derived rates moved to the epoch for the receiver's own motion too
    (docs/real-data.md, "What a moving receiver needs"): the carrier measures the receiver's
    part of the range rate as its mean over the epoch, ``-u . mean(v)``, the filter predicts
    ``-u . v(t_k)``; the difference ``u . (mean(v) - v(t_k))`` (``-a D / 2`` for a constant
    acceleration: 0.23 m/s in a 25 deg turn at 10 Hz) is added, with ``v`` the first pass's
    velocity (its errors enter only through their change over one epoch). ``u`` the unit line
    of sight receiver to satellite."""
    t = np.asarray(gnss.t, dtype=float)
    D = np.r_[np.nan, np.diff(t)]
    ok_t = np.isfinite(D) & (t - D >= first.t[0]) & (t <= first.t[-1])
    corr = np.zeros_like(gnss.pseudorange_rate_mps)
    k = np.flatnonzero(ok_t)
    if len(k):
        # the mean velocity over the epoch from the integral of the node velocities (not from the
        # positions: their corrections at every epoch would enter as cm / D)
        tn, vn = first.t, first.vel_e
        V = np.zeros_like(vn)
        V[1:] = np.cumsum(0.5 * (vn[1:] + vn[:-1]) * np.diff(tn)[:, None], axis=0)
        at = lambda x, tq: np.column_stack([np.interp(tq, tn, x[:, i]) for i in range(3)])  # noqa: E731
        mean_v = (at(V, t[k]) - at(V, t[k] - D[k])) / D[k][:, None]
        vel_k = at(vn, t[k])
        pos_k = at(first.pos_e, t[k])
        u = gnss.sat_pos_e[k] - pos_k[:, None, :]
        u = u / np.linalg.norm(u, axis=-1, keepdims=True)
        corr[k] = np.einsum("ksi,ki->ks", u, mean_v - vel_k)
    prr = np.where(np.isfinite(corr), gnss.pseudorange_rate_mps + corr, gnss.pseudorange_rate_mps)
    return dataclasses.replace(gnss, pseudorange_rate_mps=prr)


def _session_config(inp: ProcessInputs) -> MicronavConfig:
    """Micronavigation's noise model from the datasheet (as the simulated runs form it)."""
    noise = imu_noise_model(inp.spec)
    s = inp.config.session
    # the bias instability (Gauss-Markov, tau >> a session) enters the session model as a random walk
    return MicronavConfig(vrw_mps_rts=noise.accel_vrw_mps_rts, arw_rad_rts=noise.gyro_arw_rad_rts,
                          accel_bias_rw_mps2_rts=float(np.sqrt(noise.accel_gm_psd_m2ps5)),
                          gyro_bias_rw_radps_rts=float(np.sqrt(noise.gyro_gm_psd_rad2ps3)),
                          node_step=s.node_step, inflation=s.inflation)


def _run_sessions(inp: ProcessInputs, result: MainFilterResult, sessions, k_ranges) -> list:
    """Micronavigation of every session from the main filter's handovers."""
    from micronav.core.types import RadarLosObservation

    imu = inp.imu
    cfg = _session_config(inp)
    lever_apc = np.asarray(inp.config.installation.lever_apc_m, dtype=float)
    out = []
    for i, (k0, k1) in enumerate(k_ranges):
        ho = micronav_handover(result, i, np.zeros(3))
        radar = sessions.radar_observation(i, inp.config.radar.sigma_mps)
        used = radar is not None
        radar_list = None
        if used:
            # the error-model nodes are every node_step increments from t0, and the session end
            t_nodes = np.r_[imu.t[k0:k1:cfg.node_step], imu.t[k1]]
            tr = float(radar.t) + inp.imu_time_offset_s
            j = int(np.argmin(np.abs(t_nodes - tr)))
            radar_list = [RadarLosObservation(float(t_nodes[j]), radar.los_b, radar.v_los_mps, radar.sigma_mps)]
        prev = (imu.dtheta_b[k0 - 1], imu.dvel_b[k0 - 1]) if k0 > 0 else None
        sol = run_session(ho, imu.slice(k0, k1), np.zeros(3), lever_apc, np.zeros(3), cfg, radar_list, prev)
        P = sol.covariance(posterior=True)
        from micronav.estimation.state_layout import MICRONAV15 as L

        sp = np.sqrt(np.einsum("kii->ki", P[:, L.pos, L.pos]))
        sv = np.sqrt(np.einsum("kii->ki", P[:, L.vel, L.vel]))
        tn = sol.propagation.t
        sig_p = np.column_stack([np.interp(sol.t, tn, sp[:, a]) for a in range(3)])
        sig_v = np.column_stack([np.interp(sol.t, tn, sv[:, a]) for a in range(3)])
        out.append(SessionOutput(int(sessions.session[i]), sol, sig_p, sig_v, used))
    return out


def process(imu_path, imu_format: str, obs_path, nav_path, out_dir, *, sp3_path=None, clk_path=None,
            sessions_path=None, config=None, rate_hz: float | None = None, axes: str | None = None,
            force: bool = False, progress: bool = True, plots: bool = True) -> ProcessResult:
    """The whole ``micronav process`` run; writes ``out_dir`` (docs/real-data.md)."""
    from micronav.processing import outputs

    t_start = time.monotonic()
    out_dir = Path(out_dir)
    outputs.check_out_dir(out_dir, force)
    timings = {}
    inp = prepare(imu_path, imu_format, obs_path, nav_path, sp3_path=sp3_path, clk_path=clk_path, config=config,
                  axes=axes, progress=progress, t_start=t_start)
    timings["prepare"] = time.monotonic() - t_start
    sessions = None
    k_ranges = []
    if sessions_path is not None:
        from micronav.io.sessions_file import check_within, read_sessions

        sessions = read_sessions(sessions_path)
        off = inp.imu_time_offset_s
        check_within(sessions, float(inp.imu.t[0]) - off, float(inp.imu.t[-1]) - off)
    imu_san = sanitize_imu(inp.imu).imu
    inp = dataclasses.replace(inp, imu=imu_san)
    ho_times = None
    if sessions is not None:
        t = np.asarray(imu_san.t)
        r = inp.filter_config.imu_per_step
        node_t = t[::r]
        for i in range(len(sessions)):
            ts = float(sessions.t_start_gps_s[i]) + inp.imu_time_offset_s
            te = float(sessions.t_end_gps_s[i]) + inp.imu_time_offset_s
            k0 = int(np.argmin(np.abs(node_t - ts))) * r  # the handover is on a filter node
            k1 = int(np.argmin(np.abs(t - te)))
            if k1 <= k0:
                raise ProcessError(f"{sessions_path}: session {int(sessions.session[i])} is shorter than one IMU step")
            k_ranges.append((k0, k1))
        ho_times = [float(t[k0]) for k0, _ in k_ranges]
    _say(progress, t_start, f"main filter over {inp.imu.t[-1] - inp.imu.t[0]:.0f} s ...")
    t1 = time.monotonic()
    result = run_filter(inp, ho_times)
    timings["main_filter"] = time.monotonic() - t1
    sess_out = []
    if sessions is not None:
        t1 = time.monotonic()
        _say(progress, t_start, f"micronavigation of {len(sessions)} sessions ...")
        sess_out = _run_sessions(inp, result, sessions, k_ranges)
        timings["sessions"] = time.monotonic() - t1
    res = ProcessResult(inp, result, sess_out, timings)
    t1 = time.monotonic()
    _say(progress, t_start, f"writing {out_dir} ...")
    outputs.write_all(res, out_dir, rate_hz=rate_hz, force=force, plots=plots)
    timings["write"] = time.monotonic() - t1
    timings["total"] = time.monotonic() - t_start
    _say(progress, t_start, "done")
    return res
