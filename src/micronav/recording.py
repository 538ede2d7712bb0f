"""A simulated flight as the files a real installation records (issue 13, item 4; docs/io.md,
"A flight exported").

Orchestration, beside :mod:`micronav.pipeline`: it asks :mod:`micronav.world` for the same
flight and sensors a run of the scenario uses (the same random streams, so the same numbers)
and hands the recorded part to :mod:`micronav.io.export`:

* the measured IMU increments (what the unit output, the hard world's errors included);
* the GNSS receiver's observations (L1, and the L2 carrier where the receiver has it) and the
  broadcast ephemeris the receiver used;
* per session its start and end and the radar's line-of-sight velocity at its end, as
  :func:`micronav.pipeline.run_one_session` forms it (:func:`micronav.world.radar_observation`);
* the installation's knowledge, in the sections ``micronav process`` reads
  (:mod:`micronav.processing.config`): the IMU datasheet (``[imu]``, not the unit the hard
  world drew), the lever arms from the IMU point, the receiver's mask and the filters'
  settings, the radar's datasheet sigma, and the external system's initial state
  (:func:`micronav.world.initial_state`, the same draw as the run's).

Times in the files are GPS seconds of week ``gnss.gps_week`` (the flight time ``t`` is
``gnss.gps_sow_s + t``), except the RINEX epochs: a receiver tags its epochs by its own clock,
so each epoch is written at its receiver time ``t + dt_r(t)`` (the simulated receiver's true
clock offset), the time its measurements refer to (the pseudorange ``c (t_rx - t_tx)`` holds
the same ``dt_r``). Software that reads the file as a receiver's (the transmit time from the
tag minus the pseudorange) then places the satellites right; the receiver clock offset field
is left blank, as most receivers leave it.

Not exported: the radar altimeter (no recording format for it yet), the truth.
"""

from __future__ import annotations

import dataclasses
import types
from pathlib import Path

import numpy as np

from micronav import scenario as scn_mod
from micronav import world
from micronav.core.types import ImuSamples
from micronav.gnss.constellation import default_broadcast
from micronav.gnss.rinex_writer import ObsHeader, receiver_observables, write_nav, write_obs
from micronav.io.export import FILES, Recording, write_recording
from micronav.io.sessions_file import SessionsFile
from micronav.simulation import gnss_receiver as gnss_sim
from micronav.simulation import sessions as sess_sim
from micronav.simulation import trajectory as traj_sim

__all__ = ["simulate_recording", "export_scenario", "write_run_rinex", "check_exportable", "RINEX_FILES"]

#: the files ``micronav run --rinex`` adds to the run directory
RINEX_FILES = ("gnss_obs.rnx", "gnss_nav.rnx")


def check_exportable(scn) -> None:
    """Refuse, in one line, a scenario whose receiver has no navigation message to write."""
    _ephemeris(scn)


def _ephemeris(scn):
    if scn.gnss.constellation != "broadcast":
        raise ValueError(f"scenario {scn.name!r}: gnss.constellation = {scn.gnss.constellation!r} has no broadcast "
                         "navigation message to write; RINEX needs gnss.constellation = 'broadcast'")
    return default_broadcast()


def _gnss_grid(scn, sensors):
    """The receiver's observations as a RINEX grid, tagged at receiver time (module docstring):
    ``sensors`` from :func:`micronav.world.simulate_main_sensors` with ``gnss_truth=True``."""
    g = scn.gnss
    l2 = getattr(sensors, "gnss_l2", None)
    l2_obs = None if l2 is None else types.SimpleNamespace(carrier_phase_cyc=l2[0], lock_count=l2[1])
    obs = dataclasses.replace(sensors.gnss, t=sensors.gnss.t + sensors.gnss_truth.rcv_clock_bias_s)
    return receiver_observables(g.gps_week, g.gps_sow_s, obs, l2_obs)


def _header(scn, pos0_e) -> ObsHeader:
    return ObsHeader(marker_name=scn.name[:60].upper(), marker_type="AIRBORNE", receiver_type="MICRONAV SIM",
                     antenna_type="MICRONAV NONE", approx_pos_e=tuple(float(x) for x in pos0_e),
                     interval_s=1.0 / scn.gnss.rate_hz,
                     comments=(f"simulated by micronav, scenario {scn.name}, seed {scn.seed}",
                               "epochs at receiver time: GPS time plus the receiver clock offset"))


def _sessions_file(scn, flight, run, sow0) -> SessionsFile | None:
    truth, antenna = flight.truth, flight.true_antenna  # the true APC (flexed with world.flexure)
    lever = np.array(scn.geometry.imu_lever_m)
    n = len(flight.sessions)
    idx = np.empty(n, dtype=np.int64)
    t0, t1, tl, v, sig = (np.full(n, np.nan) for _ in range(5))
    los, scene = np.zeros((n, 3)), np.zeros((n, 3))
    for i, s in enumerate(flight.sessions):
        idx[i], t0[i], t1[i], scene[i] = s.index, sow0 + s.t0, sow0 + s.T, s.scene_e
        true_k = traj_sim.trajectory_at(truth, slice(s.k0, s.k1 + 1))  # as pipeline.run_one_session
        pos, vel = sess_sim.apc_trajectory(true_k, antenna, lever)
        tl[i] = t1[i]
        if scn.radar.enabled:
            obs = world.radar_observation(scn, run, truth, antenna, s, pos[-1], vel[-1], true_k.C_e_b[-1])
            tl[i], v[i], sig[i], los[i] = sow0 + obs.t, obs.v_los_mps, obs.sigma_mps, obs.los_b
        else:
            d = s.scene_e - pos[-1]
            los[i] = true_k.C_e_b[-1].T @ (d / np.linalg.norm(d))  # the beam's pointing, no velocity measured
    return SessionsFile(session=idx, t_start_gps_s=t0, t_end_gps_s=t1, t_los_gps_s=tl, los_velocity_mps=v,
                        los_sigma_mps=sig, los_b=los, scene_e=scene, gps_week=int(scn.gnss.gps_week))


def _config(scn, init) -> dict:
    """The installation's configuration in the sections ``micronav process`` reads
    (:mod:`micronav.processing.config`): lever arms from the IMU point, the datasheet, the
    receiver's and the filters' settings, the external system's initial state."""
    d = scn.model_dump()
    pos0, vel0, C_e_b0, _ = init
    m, g = d["main_filter"], d["geometry"]
    imu_lever = np.array(g["imu_lever_m"], dtype=float)
    return {
        "imu": {"preset": d["imu"]["preset"], "overrides": dict(d["imu"]["overrides"])},
        "installation": {"lever_gnss_m": (np.array(d["gnss"]["antenna_lever_m"]) - imu_lever).tolist(),
                         "lever_apc_m": (np.array(g["apc_lever_m"]) - imu_lever).tolist()},
        "gnss": {"mask_deg": d["gnss"]["mask_deg"], "pr_floor_m": m["pr_floor_m"], "prr_floor_mps": m["prr_floor_mps"],
                 "gate_nsigma": m["gate_nsigma"],
                 # epochs at receiver time (module docstring); the simulated receiver reports the
                 # Doppler rate with the mean clock rate over the epoch (simulation.gnss_receiver)
                 "time_tags": "receiver", "rate_source": "doppler", "rate_clock_mean": True,
                 # its rates' sigma: the carrier loop's thermal noise from the C/N0, as it reports it
                 "doppler_pll_bandwidth_hz": float(gnss_sim.GnssReceiverConfig().pll_bandwidth_hz)},
        "radar": {"sigma_mps": d["radar"]["sigma_mps"]},
        "session": {"node_step": d["correction"]["node_step"], "inflation": d["correction"]["inflation"]},
        "initial_state": {"t_gps_s": float(scn.gnss.gps_sow_s), "position_ecef_m": [float(x) for x in pos0],
                          "velocity_ecef_mps": [float(x) for x in vel0],
                          "C_e_b": [[float(x) for x in row] for row in C_e_b0],
                          "position_sigma_m": m["initial_position_sigma_m"],
                          "velocity_sigma_mps": m["initial_velocity_sigma_mps"],
                          "attitude_sigma_deg": m["alignment_sigma_deg"]},
    }


def _config_comment(scn, run, rec_imu_t) -> str:
    g = scn.geometry
    lines = [f"micronav installation config of the simulated flight '{scn.name}' (seed {scn.seed}, run {run}),",
             "written by micronav run --export (docs/io.md, 'A flight exported'); micronav process reads it:",
             f"  micronav process --imu {FILES['imu']} --imu-format csv --obs {FILES['obs']} --nav {FILES['nav']} "
             f"--sessions {FILES['sessions']} --config {FILES['config']} --out OUT",
             f"times: GPS seconds of week {scn.gnss.gps_week}, {rec_imu_t[0]:.3f} to {rec_imu_t[-1]:.3f}",
             f"GNSS receiver: {scn.gnss.rate_hz} Hz, dual frequency {str(scn.gnss.dual_frequency).lower()}, "
             f"oscillator {scn.gnss.oscillator}"]
    if any(g.scan_amplitude_m):
        lines.append(f"the antenna scans ({g.scan_amplitude_m} m at {g.scan_frequency_hz} Hz): lever_apc_m is its "
                     "mean, the scan is not in this file")
    if not scn.radar.attitude_coupling or scn.correction.carrier_phase:
        lines.append(f"radar.attitude_coupling = {str(scn.radar.attitude_coupling).lower()}, correction.carrier_phase"
                     f" = {str(scn.correction.carrier_phase).lower()} in the scenario (no key for them here)")
    return "\n".join(lines)


def simulate_recording(scn: scn_mod.Scenario, run: int = 0) -> Recording:
    """What the installation of Monte Carlo run ``run`` of ``scn`` records (module docstring)."""
    eph = _ephemeris(scn)
    flight = world.simulate_flight(scn, run)
    sensors = world.simulate_main_sensors(scn, flight.truth, run, gnss_truth=True)
    init = world.initial_state(scn, flight.truth, run)
    sow0 = float(scn.gnss.gps_sow_s)
    m = flight.measured
    imu = ImuSamples(sow0 + np.asarray(m.t, dtype=float), m.dtheta_b, m.dvel_b)
    grid = _gnss_grid(scn, sensors)
    return Recording(imu=imu, gps_week=int(scn.gnss.gps_week), gnss=grid, gnss_header=_header(scn, init[0]),
                     nav_table=eph.table, iono_alpha=eph.iono_alpha, iono_beta=eph.iono_beta,
                     sessions=_sessions_file(scn, flight, run, sow0), config=_config(scn, init))


def export_scenario(scn: scn_mod.Scenario, out_dir, force: bool = False, run: int = 0) -> Path:
    """``micronav run SCENARIO --export DIR``: the recording of ``scn`` written to ``out_dir``."""
    rec = simulate_recording(scn, run)
    return write_recording(out_dir, rec, force=force, comment=_config_comment(scn, run, rec.imu.t))


def write_run_rinex(scn: scn_mod.Scenario, run_dir, run: int = 0) -> list[Path]:
    """``micronav run SCENARIO --rinex``: the flight's GNSS observations and navigation data
    as :data:`RINEX_FILES` in the (existing) run directory, each written atomically."""
    eph = _ephemeris(scn)
    flight = world.simulate_flight(scn, run)
    sensors = world.simulate_main_sensors(scn, flight.truth, run, gnss_truth=True)
    pos0 = world.initial_state(scn, flight.truth, run)[0]
    del flight
    d = Path(run_dir)
    return [write_obs(d / RINEX_FILES[0], _gnss_grid(scn, sensors), _header(scn, pos0)),
            write_nav(d / RINEX_FILES[1], eph.table, eph.iono_alpha, eph.iono_beta,
                      comments=("the broadcast ephemeris the simulated receiver used",))]
