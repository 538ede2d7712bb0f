"""The main algorithm over the whole flight (docs/flight.md; docs/model.md §4–§7; §8, §9; §11): simulate the
GNSS receiver and the radar altimeter on the truth, run the 100 Hz deeply coupled filter on
the measured IMU, and keep its state and covariance at every session start.

Orchestration only (like :mod:`micronav.pipeline`): the truth side builds the measurements,
the estimation side sees nothing but them.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass

import numpy as np

from micronav import scenario as scn_mod, world
from micronav.core import earth
from micronav.core.rotations import small_angle_error
from micronav.core.types import GnssObservations, ImuSamples
from micronav.core.units import DEG
from micronav.estimation import strapdown
from micronav.estimation.terrain_grid import TerrainGrid
from micronav.estimation.main_filter.rate_model import epoch_mean_correction
from micronav.estimation.main_filter import (
    LAYOUT as MF,
    MainFilterConfig,
    MainFilterResult,
    initial_covariance,
    micronav_handover,
    run_main_filter,
)
from micronav.simulation import trajectory as traj_sim


@dataclass(frozen=True)
class MainRun:
    """The main algorithm's run: its measurements, its result, and its errors against the
    truth at the filter nodes (``err_pos_n``, ``err_vel_n`` (K, 3) in the local normal frame,
    m and m/s; ``err_att_n`` (K, 3) rad) and its own 1-sigma at the GNSS epochs in ECEF.

    ``gnss_mode`` (M,) the receiver mode of every epoch (``gnss.mode``, kept when a result
    drops the observations); ``truth_samples`` the truth at the session starts and at the
    GNSS epochs: what :func:`summary` and :func:`write_outputs` read of it, so that a result
    need not keep the whole truth."""

    gnss: GnssObservations | None
    filter: MainFilterResult
    err_t: np.ndarray
    err_pos_n: np.ndarray
    err_vel_n: np.ndarray
    err_att_n: np.ndarray
    gnss_mode: np.ndarray | None = None
    truth_samples: object | None = None
    gnss_l2: tuple | None = None  # (L2 carrier phase, cycles; L2 lock counts) (M, S) with an L2 receiver


def _release_freed_memory() -> None:
    """Return the heap's free pages to the OS (glibc ``malloc_trim``; a no-op elsewhere).
    The GNSS simulation frees ~340 MiB of temporaries per flight hour; left in the heap they
    stay resident and the main filter's arrays are placed above them (the 1 h run's peak
    RSS is ~50 MiB lower with the trim)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):  # not glibc
        pass


def _attitude_at(truth, k) -> np.ndarray:
    """``truth.C_e_b[k]`` (the same values) formed for the samples ``k`` only: the property
    forms the attitude of every sample (720 001 a flight hour at 200 Hz)."""
    return traj_sim.trajectory_at(truth, k).C_e_b


def run_main_algorithm(scn: scn_mod.Scenario, truth, measured: ImuSamples, spec, sessions, run: int = 0) -> MainRun:
    g = scn.gnss
    # --- truth side: sensors and the external system's initial state (micronav.world)
    sensors = world.simulate_main_sensors(scn, truth, run)
    obs, alt, lever_gnss_b = sensors.gnss, sensors.altimeter, sensors.lever_gnss_b
    _release_freed_memory()
    m = scn.main_filter
    pos0_e, vel0_e, C_e_b0, P0 = world.initial_state(scn, truth, run)
    nav0 = strapdown.NavState(pos0_e, vel0_e, C_e_b0)
    # --- estimation side
    cfg = MainFilterConfig.from_imu_spec(
        spec, lever_gnss_b=tuple(lever_gnss_b), pr_floor_m=m.pr_floor_m, prr_floor_mps=m.prr_floor_mps,
        gate_nsigma=m.gate_nsigma, elevation_mask_rad=g.mask_deg * DEG, delta_range=m.delta_range,
        delta_range_floor_m=m.delta_range_floor_m,
    )
    dem = sensors.dem  # the installation's DEM (world.terrain_dem), else the surveyed flat height
    if dem is None:
        terrain = TerrainGrid.constant(scn.altimeter.terrain_height_m)
    else:
        terrain = TerrainGrid(dem.lat0, dem.lon0, dem.dlat, dem.dlon, dem.height_m)
        # the DEM's stated accuracy joins the altimeter's floor (what its specification says)
        cfg = dataclasses.replace(cfg, alt_floor_m=math.hypot(cfg.alt_floor_m, dem.stated_sigma_m))
    obs_f = obs
    if m.rate_model == "epoch_mean" and obs is not None and cfg.use_pseudorange_rate:
        # the receiver's rates are epoch means (M-72): a first pass on the pseudoranges gives
        # the receiver's motion over each epoch, and the rates lose their epoch-mean offset
        first = run_main_filter(measured, obs, alt, nav0, initial_covariance(cfg, P0),
                                dataclasses.replace(cfg, use_pseudorange_rate=False), terrain=terrain)
        obs_f = epoch_mean_correction(obs, first)
        del first
    result = run_main_filter(measured, obs_f, alt, nav0, initial_covariance(cfg, P0), cfg,
                             handover_times=[s.t0 for s in sessions], terrain=terrain)
    del obs_f
    # --- errors against the truth at the filter nodes
    k = np.searchsorted(truth.t, result.t - 1e-9)
    C_n_e = earth.C_n_e(truth.lat[k], truth.lon[k])
    err_pos = np.einsum("kij,kj->ki", C_n_e, result.pos_e - truth.pos_e[k])
    err_vel = np.einsum("kij,kj->ki", C_n_e, result.vel_e - truth.vel_e[k])
    err_att = np.einsum("kij,kj->ki", C_n_e, small_angle_error(result.C_e_b, _attitude_at(truth, k)))
    del C_n_e, k
    # the truth samples the summary and the plot read (handover times, GNSS epochs)
    kk = np.unique(np.searchsorted(truth.t, np.r_[result.handover_t, result.epoch_t] - 1e-9))
    samples = traj_sim.trajectory_at(truth, np.minimum(kk, len(truth.t) - 1))
    return MainRun(obs, result, result.t, err_pos, err_vel, err_att, None if obs is None else obs.mode, samples,
                   sensors.gnss_l2)


def l2_carrier(main: MainRun) -> tuple:
    """``(phase_cyc, lock)`` of the receiver's L2 carrier (M, S), or ``(None, None)``."""
    return main.gnss_l2 if main.gnss_l2 is not None else (None, None)


def handovers(main: MainRun, lever_imu_b) -> list:
    """The micronavigation handover of every session, from the main filter."""
    return [micronav_handover(main.filter, i, lever_imu_b) for i in range(len(main.filter.handover_t))]


def handover_accuracy(main: MainRun, truth=None) -> dict:
    """Velocity and attitude errors of the main filter at the session starts (the paper
    needs velocity <= 0.0016 m/s at t0, docs/model.md §11): RMS and max over sessions, per normal axis.
    ``truth``: the whole truth or None (``main.truth_samples``; the same values)."""
    r = main.filter
    truth = main.truth_samples if truth is None else truth
    k = np.searchsorted(truth.t, r.handover_t - 1e-9)
    C_n_e = earth.C_n_e(truth.lat[k], truth.lon[k])
    dv = np.einsum("kij,kj->ki", C_n_e, r.handover_vel_e - truth.vel_e[k])
    dphi = np.einsum("kij,kj->ki", C_n_e, small_angle_error(r.handover_C_e_b, _attitude_at(truth, k)))
    sig_v = np.sqrt(np.einsum("kii->ki", r.handover_P[:, MF.vel, MF.vel]))
    return {
        "velocity_rms_mps": np.sqrt(np.mean(dv**2, axis=0)).tolist(),
        "velocity_max_mps": np.abs(dv).max(axis=0).tolist(),
        "velocity_sigma_median_mps": np.median(sig_v, axis=0).tolist(),
        "attitude_rms_deg": (np.sqrt(np.mean(dphi**2, axis=0)) / DEG).tolist(),
        "required_velocity_mps": 0.0016,
    }


def handover_errors(main: MainRun, truth=None) -> dict:
    """The main filter's velocity and attitude errors at the session starts and its own
    covariance of them, in ECEF (for the handover NEES of docs/metrics.md, issue 11 item 2):
    ``t`` (H,), ``vel_err_e`` (H, 3) m/s, ``att_err_e`` (H, 3) rad (``C_hat = (I - [phi x]) C``),
    ``vel_cov_e``, ``att_cov_e`` (H, 3, 3) the filter's blocks of them. ``truth`` as in
    :func:`handover_accuracy`."""
    r = main.filter
    truth = main.truth_samples if truth is None else truth
    k = np.searchsorted(truth.t, r.handover_t - 1e-9)
    return {
        "t": np.asarray(r.handover_t, dtype=float),
        "vel_err_e": r.handover_vel_e - truth.vel_e[k],
        "att_err_e": small_angle_error(r.handover_C_e_b, _attitude_at(truth, k)),
        "vel_cov_e": r.handover_P[:, MF.vel, MF.vel],
        "att_cov_e": r.handover_P[:, MF.att, MF.att],
    }


def summary(main: MainRun, truth=None) -> dict:
    """Whole-flight figures of the main filter for summary.json (``truth`` as in
    :func:`handover_accuracy`)."""
    r = main.filter
    out = {
        "duration_s": float(r.t[-1] - r.t[0]),
        "position_rms_m": np.sqrt(np.mean(main.err_pos_n**2, axis=0)).tolist(),
        "velocity_rms_mps": np.sqrt(np.mean(main.err_vel_n**2, axis=0)).tolist(),
        "attitude_rms_deg": (np.sqrt(np.mean(main.err_att_n**2, axis=0)) / DEG).tolist(),
        "axes": ["north", "up", "east"],
        "measurements_rejected": int(r.rejected_total),
        "pseudoranges_excluded_by_fde": int(np.sum(r.pr_excluded)),
        "events": r.events.kinds(),
        "at_session_starts": handover_accuracy(main, truth),
    }
    mode = main.gnss.mode if main.gnss is not None else main.gnss_mode
    if mode is not None:
        modes, counts = np.unique(mode, return_counts=True)
        out["gnss_epochs_per_mode"] = {str(int(m)): int(c) for m, c in zip(modes, counts)}
    return out


def write_outputs(main: MainRun, truth, out_dir) -> None:
    """main_filter.png: errors (north, up, east) over the flight with the filter's 1-sigma
    (``truth`` as in :func:`handover_accuracy`). Every line is min-max decimated to one bin
    per pixel column of its panel (:func:`plots.minmax_decimate`, :func:`plots.axis_bins`:
    the extremes of every bin kept), so the figure shows what the 360 000 samples of a
    flight hour show, drawn from about 700 of them per line."""
    from micronav.evaluation import plots

    plt = plots.pyplot()
    r = main.filter
    truth = main.truth_samples if truth is None else truth
    k = np.searchsorted(r.t, r.epoch_t - 1e-9)
    kt = np.searchsorted(truth.t, r.epoch_t - 1e-9)
    C_n_e = earth.C_n_e(truth.lat[kt], truth.lon[kt])
    rows = [("position", main.err_pos_n, MF.pos, 1.0, "m"), ("velocity", main.err_vel_n, MF.vel, 1.0, "m/s"),
            ("attitude", main.err_att_n, MF.att, 1 / DEG, "deg")]
    fig, axs = plt.subplots(3, 3, figsize=(13, 9), sharex=True)
    fig.subplots_adjust(left=0.06, right=0.99, bottom=0.06, top=0.97, wspace=0.25, hspace=0.15)
    names = ("north", "up", "east")
    for i, (label, err, blk, sc, unit) in enumerate(rows):
        # 1-sigma rotated into the normal frame: sqrt of diag(C P C^T) of the block
        sig_e = r.sigma[:, blk]
        sig_n = np.sqrt(np.einsum("kij,kj->ki", C_n_e**2, sig_e**2))
        for j in range(3):
            ax = axs[i, j]
            bins = plots.axis_bins(ax, dpi=100)
            ax.plot(*plots.minmax_decimate(r.t, err[:, j] * sc, bins), lw=0.6, color="C0", label="error")
            t_s, sig_s = plots.minmax_decimate(r.epoch_t, sig_n[:, j] * sc, bins)
            ax.plot(t_s, sig_s, color="C3", lw=0.8, label="±1σ (filter)")
            ax.plot(t_s, -sig_s, color="C3", lw=0.8)
            ax.set_title(f"{label} {names[j]}, {unit}", fontsize=9, y=1.0)  # y given: no placement pass
            ax.grid(alpha=0.3)
    axs[0, 0].legend(fontsize=7)
    for ax in axs[-1]:
        ax.set_xlabel("flight time, s")
    del k
    tmp = out_dir / "main_filter.tmp.png"
    fig.savefig(tmp, dpi=100, pil_kwargs={"compress_level": plots.PNG_COMPRESS_LEVEL})  # margins set above
    plt.close(fig)
    tmp.replace(out_dir / "main_filter.png")
