"""The scenario pipeline: truth -> sensors -> micronavigation + radar correction per session
-> metrics, plots and files (docs/architecture.md). Sits on top of both the simulation and the
estimation sides; they never import each other.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from micronav import __version__, scenario as scn_mod, world
from micronav.core import earth
from micronav.core.rotations import rotvec_to_dcm, skew
from micronav.core.sensor_spec import imu_noise_model
from micronav.core.types import ImuSamples
from micronav.core.units import DEG, DEG_PER_H, G0
from micronav.estimation.layout import MICRONAV15 as L
from micronav.estimation.measurements.carrier_phase import CarrierConfig, CarrierObservations
from micronav.estimation.micronav import Handover, MicronavConfig, SessionSolution, run_session
from micronav.estimation.strapdown import EarthFixedFrame
from micronav.evaluation import metrics, plots
from micronav.simulation import sessions as sess_sim
from micronav.simulation import trajectory as traj_sim
from micronav.world import Stream, simulate_flight

DEFAULT_SCENARIO = "paper-1h"


@dataclass(frozen=True)
class SessionOutput:
    """What a run keeps of a session's :class:`SessionSolution` unless asked for the whole
    solution (:func:`execute` ``keep_solutions``): the KSK and the corrected APC trajectory,
    the input of a SAR motion-compensation step and of sessions.nc. The fields carry the
    names they have in :class:`SessionSolution`, so code that reads only them takes either.
    """

    t: np.ndarray
    frame: EarthFixedFrame
    pos_apc_ksk_corr: np.ndarray
    vel_apc_ksk_corr: np.ndarray

    @classmethod
    def of(cls, sol: SessionSolution) -> "SessionOutput":
        # sol.t is a view of the flight's time axis: a copy does not keep that alive
        return cls(sol.t.copy(), sol.frame, sol.pos_apc_ksk_corr, sol.vel_apc_ksk_corr)


@dataclass(frozen=True)
class SessionRecord:
    """One session of a run: ``solution`` the full :class:`SessionSolution` (strapdown
    solution, error-model Phi and Qd, dX, corrected attitude, raw and corrected APC; what a
    smoother needs) or, by default in :func:`execute`, its :class:`SessionOutput`;
    ``errors`` against the truth; ``true_pos_apc_e`` (N+1, 3) the true APC in ECEF;
    ``extra`` what :func:`execute`'s ``extract`` made of the full record (None without)."""

    session: sess_sim.Session
    solution: SessionSolution | SessionOutput
    errors: metrics.SessionErrors
    true_pos_apc_e: np.ndarray
    extra: object = None

    def light(self, extra: object = None) -> "SessionRecord":
        """The record with the solution reduced to its :class:`SessionOutput`."""
        sol = self.solution if isinstance(self.solution, SessionOutput) else SessionOutput.of(self.solution)
        return dataclasses.replace(self, solution=sol, extra=extra)


@dataclass(frozen=True)
class RunResult:
    """One run of a scenario. ``main``: the main algorithm's run when it ran (by default
    without its GNSS observations, see :func:`execute`); ``truth``: the true trajectory,
    kept with ``keep_solutions`` only (the outputs need none of it)."""

    scenario: scn_mod.Scenario
    records: list[SessionRecord]
    requirements: list[dict]
    table: str
    main: object | None = None  # main_run.MainRun when the main algorithm ran
    truth: object | None = None


def make_handover(scn: scn_mod.Scenario, truth, ideal: ImuSamples, measured: ImuSamples, k0: int,
                  rng: np.random.Generator) -> Handover:
    """The handed-over state at t0 with the scenario's errors (see HandoverConfig).

    Sensor-error estimates: the IMU's true total error over the second before t0 (what the
    main algorithm has calibrated in the current flight condition) plus the residual; with
    ``tilt_consistent`` the accelerometer estimate absorbs the tilt error so that the net
    specific-force error at t0 is the residual (the steady state of an aided INS).
    """
    h = scn.handover
    draw = (lambda s: rng.normal(0.0, s, 3)) if h.mode == "random" else (lambda s: np.full(3, s))
    dpos_n = draw(h.position_sigma_m)
    dvel_n = draw(h.velocity_sigma_mps)
    phi_n = draw(h.attitude_sigma_deg * DEG)
    net_n = draw(h.accel_residual_g * G0)
    dgyro_b = draw(h.gyro_residual_deg_h * DEG_PER_H)
    n_cal = max(1, int(round(scn.imu.rate_hz)))
    ka, kb = (k0 - n_cal, k0) if k0 >= n_cal else (k0, k0 + n_cal)
    dt = np.diff(measured.t[ka : kb + 1])[:, None]  # not .dt: that differences the whole flight
    eff_accel_b = np.mean((measured.dvel_b[ka:kb] - ideal.dvel_b[ka:kb]) / dt, axis=0)
    eff_gyro_b = np.mean((measured.dtheta_b[ka:kb] - ideal.dtheta_b[ka:kb]) / dt, axis=0)
    lat, lon, hh = truth.lat[k0], truth.lon[k0], truth.h[k0]
    C_n_b = truth.C_n_b[k0]
    f_n = C_n_b @ (ideal.dvel_b[k0] / (ideal.t[k0 + 1] - ideal.t[k0]))
    if h.tilt_consistent:
        resid_b = C_n_b.T @ (net_n - np.cross(f_n, phi_n))
    else:
        resid_b = C_n_b.T @ net_n
    accel_est_b = eff_accel_b - resid_b
    gyro_est_b = eff_gyro_b - dgyro_b
    m, n = earth.radii_of_curvature(lat)
    lat_e = lat + dpos_n[0] / (m + hh)
    lon_e = lon + dpos_n[2] / ((n + hh) * np.cos(lat))
    C_n_b_est = rotvec_to_dcm(-phi_n) @ C_n_b
    # covariance of the 15-state error in (approximately) KSK axes, with the tilt cross terms
    P = np.zeros((L.n, L.n))
    P[L.pos, L.pos] = np.eye(3) * h.position_sigma_m**2
    P[L.vel, L.vel] = np.eye(3) * h.velocity_sigma_mps**2
    S_att = np.eye(3) * (h.attitude_sigma_deg * DEG) ** 2
    P[L.att, L.att] = S_att
    S_net = np.eye(3) * (h.accel_residual_g * G0) ** 2
    if h.tilt_consistent:
        Fx = skew(f_n)
        P[L.ba, L.ba] = C_n_b.T @ (S_net + Fx @ S_att @ Fx.T) @ C_n_b
        P[L.ba, L.att] = -C_n_b.T @ Fx @ S_att
        P[L.att, L.ba] = P[L.ba, L.att].T
    else:
        P[L.ba, L.ba] = C_n_b.T @ S_net @ C_n_b
    P[L.bg, L.bg] = np.eye(3) * (h.gyro_residual_deg_h * DEG_PER_H) ** 2
    return Handover(
        t0=float(truth.t[k0]), lat=float(lat_e), lon=float(lon_e), h=float(hh + dpos_n[1]),
        vel_n=truth.vel_n[k0] + dvel_n, C_n_b=C_n_b_est, accel_bias_b=accel_est_b, gyro_bias_b=gyro_est_b, P=P,
    )


def session_config(scn: scn_mod.Scenario, spec) -> MicronavConfig:
    """The micronavigation configuration of every session of a run: the IMU's noise model
    (``spec``) and the scenario's correction and radar settings."""
    noise = imu_noise_model(spec)
    # the bias instability (Gauss-Markov, tau >> 11 s) enters the session model as a random walk
    return MicronavConfig(vrw_mps_rts=noise.accel_vrw_mps_rts, arw_rad_rts=noise.gyro_arw_rad_rts,
                          accel_bias_rw_mps2_rts=float(np.sqrt(noise.accel_gm_psd_m2ps5)),
                          gyro_bias_rw_radps_rts=float(np.sqrt(noise.gyro_gm_psd_rad2ps3)), node_step=scn.correction.node_step,
                          inflation=scn.correction.inflation, attitude_coupling=scn.radar.attitude_coupling,
                          carrier=carrier_config(scn))


def carrier_config(scn: scn_mod.Scenario) -> CarrierConfig | None:
    """The carrier-phase settings of the sessions (``correction.carrier_phase``), or None: the
    antenna lever from the IMU point (the installation survey), the floor, the receiver's mask."""
    c = scn.correction
    if not c.carrier_phase:
        return None
    lever_b = np.array(scn.gnss.antenna_lever_m) - np.array(scn.geometry.imu_lever_m)
    return CarrierConfig(lever_ant_b=tuple(float(x) for x in lever_b), floor_m=c.carrier_floor_m,
                         mask_rad=scn.gnss.mask_deg * DEG, wander_m=c.carrier_wander_m)


def run_one_session(scn, truth, ideal, measured, spec, antenna, session, run: int = 0,
                    handover: Handover | None = None, config: MicronavConfig | None = None,
                    carrier: CarrierObservations | None = None, antenna_truth=None) -> SessionRecord:
    """Micronavigation + radar correction of one session, and its errors (Monte Carlo run
    ``run``); the record holds the full solution. ``handover``: the main filter's (default:
    drawn per the scenario, which needs ``ideal``; otherwise ``ideal`` may be None);
    ``config``: :func:`session_config` (formed here when not given); ``carrier``: the
    receiver's carrier observations of the session window (``correction.carrier_phase``);
    ``antenna_truth``: the true APC when it differs from the surveyed ``antenna`` the
    estimator uses (``world.flexure``: ``Flight.true_antenna``; default ``antenna``)."""
    g = scn.geometry
    k0, k1 = session.k0, session.k1
    if handover is None:
        handover = make_handover(scn, truth, ideal, measured, k0, world.rng(scn.seed, run, Stream.HANDOVER, session.index))
    if config is None:
        config = session_config(scn, spec)
    imu = measured.slice(k0, k1)
    t = truth.t[k0 : k1 + 1]
    lever_apc = antenna.a(t)
    lever_apc_rate = antenna.a_dot(t)
    true_k = traj_sim.trajectory_at(truth, slice(k0, k1 + 1))
    apc_true = antenna if antenna_truth is None else antenna_truth
    true_pos_apc, true_vel_apc = sess_sim.apc_trajectory(true_k, apc_true, np.array(g.imu_lever_m))
    radar = None
    if scn.radar.enabled:
        # the kind radar bit for bit with the [world] radar switches off (world.radar_observation);
        # with radar.looks_hz more looks inside the session (world.radar_looks)
        radar = world.radar_looks(scn, run, truth, apc_true, session, true_pos_apc, true_vel_apc, true_k.C_e_b)
    prev = (measured.dtheta_b[k0 - 1], measured.dvel_b[k0 - 1]) if k0 > 0 else None
    sol = run_session(handover, imu, g.imu_lever_m, lever_apc, lever_apc_rate, config, radar, prev, carrier)
    err = metrics.session_errors(t, sol.frame.C_f_e, sol.pos_apc_ksk_corr, sol.vel_apc_ksk_corr, sol.C_ksk_b_corr,
                                 true_pos_apc, true_vel_apc, true_k.C_e_b, session.scene_e)
    return SessionRecord(session, sol, err, true_pos_apc)


_last_progress = [0.0]


def _progress(enabled: bool, done: int, total: int, t_start: float):
    """Sessions done with an ETA on stderr: redrawn in place on a terminal at most 4 times a
    second, one line every 5 s in a log."""
    if not enabled:
        return
    now = time.monotonic()
    tty = sys.stderr.isatty()
    if done != total and now - _last_progress[0] < (0.25 if tty else 5.0):
        return
    _last_progress[0] = now
    el = now - t_start
    eta = el / done * (total - done) if done else float("nan")
    line = f"sessions {done}/{total}  elapsed {el:5.1f} s  ETA {eta:5.1f} s"
    if tty:
        print("\r" + line, end="\n" if done == total else "", file=sys.stderr, flush=True)
    else:
        print(line, file=sys.stderr, flush=True)


def execute(scn: scn_mod.Scenario, run: int = 0, progress: bool = False, keep_solutions: bool = False,
            extract: Callable[[SessionRecord], object] | None = None) -> RunResult:
    """One run of a scenario (no files): every random draw comes from streams keyed by
    (seed, run, purpose, session), so a run's result does not depend on which worker or in
    which order runs are executed.

    What the result keeps (the values are the same either way):

    * ``keep_solutions=False`` (default): per session a light record, the errors, the true
      APC and the :class:`SessionOutput` (KSK, corrected APC trajectory), about 0.4 MiB for
      an 11 s session; the main run without its GNSS observations; no truth. Everything the
      outputs (:func:`write_outputs`) need; memory ~100 MiB per flight hour for the records.
    * ``keep_solutions=True``: the full :class:`SessionSolution` of every session (~1.5 MiB
      each: what a smoother needs), the main run's GNSS observations and the truth.

    ``extract``: a function of each session's full record (solution included), called as
    the session ends; its value is kept as ``record.extra`` (a campaign takes what it stores
    this way without keeping the solutions)."""
    flight = simulate_flight(scn, run)
    plan, truth, ideal, measured, spec, antenna, sessions = flight
    antenna_truth = flight.antenna_truth
    del flight
    main = None
    hand = [None] * len(sessions)
    carrier = [None] * len(sessions)
    if scn.handover.source == "main_filter":
        from micronav import main_run

        ideal = None  # the sessions take the main filter's handover: the ideal increments are not needed
        if progress:
            print(f"main filter over {truth.t[-1] - truth.t[0]:.0f} s of flight ...", file=sys.stderr, flush=True)
        main = main_run.run_main_algorithm(scn, truth, measured, spec, sessions, run)
        hand = main_run.handovers(main, np.array(scn.geometry.imu_lever_m))
        if scn.correction.carrier_phase:  # what the receiver delivered in each session's window
            carrier = [CarrierObservations.window(main.gnss, s.t0, s.T, *main_run.l2_carrier(main)) for s in sessions]
        if not keep_solutions:
            main = dataclasses.replace(main, gnss=None, gnss_l2=None)  # 63 MiB per flight hour; main.gnss_mode stays
    config = session_config(scn, spec)
    records = []
    t_start = time.monotonic()
    for i, s in enumerate(sessions):
        rec = run_one_session(scn, truth, ideal, measured, spec, antenna, s, run, hand[i], config, carrier[i],
                              antenna_truth)
        carrier[i] = None  # ~0.1 MiB a session window: freed as the sessions go
        extra = extract(rec) if extract is not None else None
        records.append(dataclasses.replace(rec, extra=extra) if keep_solutions else rec.light(extra))
        del rec
        _progress(progress, i + 1, len(sessions), t_start)
    reqs = metrics.requirement_table([r.errors for r in records])
    return RunResult(scn, records, reqs, metrics.format_table(reqs), main, truth if keep_solutions else None)


def run_scenario(scn: scn_mod.Scenario, out: Path | None, force: bool = False, progress: bool = True) -> RunResult:
    """Run a scenario; write summary.json, sessions.nc and the plots to ``out`` (if given).

    The output directory is written under a temporary name and renamed when complete; an
    existing directory is an error unless ``force``.
    """
    out = Path(out) if out is not None else None
    if out is not None and out.exists() and not force:
        raise FileExistsError(f"output directory {out} exists; choose another --out or pass --force")
    result = execute(scn, 0, progress)
    if out is not None:
        write_outputs(result, out, force)
    return result


def write_outputs(result: RunResult, out: Path, force: bool) -> None:
    from micronav.io.results import write_sessions_netcdf

    tmp = out.with_name(out.name + ".partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    scn = result.scenario
    summary = {
        "scenario": scn.name,
        "micronav_version": __version__,
        "seed": scn.seed,
        "n_sessions": len(result.records),
        "requirements": [{k: r[k] for k in ("name", "limit", "value", "rms", "unit", "met")} for r in result.requirements],
        "config": scn.model_dump(mode="json"),
    }
    if result.main is not None:
        from micronav import main_run

        summary["main_filter"] = main_run.summary(result.main, result.truth)
        main_run.write_outputs(result.main, result.truth, tmp)
    (tmp / "summary.json").write_text(json.dumps(summary, indent=2))
    (tmp / "scenario.toml").write_text(scn_mod.to_toml(scn))
    write_sessions_netcdf(result, tmp / "sessions.nc")
    errs = [r.errors for r in result.records]
    lim = {r["name"]: r["limit"] for r in result.requirements}
    title = f"{scn.name}: APC position error"
    plots.session_error_figure(errs, "apc_pos_ksk", lim["apc_position"], 1e3, "mm", title, tmp / "apc_position.png")
    plots.session_error_figure(errs, "vel_ksk", lim["velocity"], 1e3, "mm/s", f"{scn.name}: APC velocity error",
                               tmp / "apc_velocity.png")
    t0 = np.array([r.session.t0 for r in result.records])
    plots.sessions_envelope_figure(t0, errs, lim, tmp / "sessions.png")
    if out.exists():
        if not force:
            raise FileExistsError(f"output directory {out} exists")
        shutil.rmtree(out)
    tmp.rename(out)
