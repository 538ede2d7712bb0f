"""The simulated world of one run: the truth and every sensor, drawn from the scenario.

This is the one place where a scenario becomes a flight and its measurements (docs/architecture.md,
"Data flow"): :mod:`micronav.pipeline`, :mod:`micronav.main_run`, the campaigns and the scripts all call
it. It sits above both pillars: it reads the scenario, calls the truth side
(:mod:`micronav.simulation`) and hands the estimators only what a real installation records.

Randomness: every draw comes from its own stream, keyed by (seed, run, :class:`Stream`,
session), so a run's result depends on nothing but the scenario and the run index, never on
the worker, the number of workers or the order in which sessions run.
"""

from __future__ import annotations

import math
import dataclasses
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from micronav import scenario as scn_mod
from micronav.core import earth
from micronav.core.rotations import rotvec_to_dcm
from micronav.core.types import GnssObservations, ImuSamples
from micronav.core.units import DEG, G0
from micronav.gnss.constellation import NominalConstellation, default_broadcast
from micronav.simulation import altimeter as alt_sim
from micronav.simulation import dem as dem_sim
from micronav.simulation import flexure as flex_sim
from micronav.simulation import gravity_field as grav_sim
from micronav.simulation import gnss_antenna as gnss_ant
from micronav.simulation import gnss_receiver as gnss_sim
from micronav.simulation import gnss_products
from micronav.simulation import gnss_atmosphere as gnss_atmo
from micronav.simulation import imu as imu_sim
from micronav.simulation import radar as radar_sim
from micronav.simulation import sessions as sess_sim
from micronav.simulation import trajectory as traj_sim
from micronav.simulation import gusts as gust_sim
from micronav.simulation import turbulence as turb_sim
from micronav.simulation import vibration as vib_sim
from micronav.simulation.gnss_errors import oscillator_preset
from micronav.simulation.jamming import JammerConfig
from micronav.simulation.terrain import FlatTerrain


class Stream(IntEnum):
    """The purpose of a random stream; its value is the stream's key after (seed, run), so
    the values are part of the results and never change."""

    IMU = 0  #: the IMU unit's errors and noise
    HANDOVER = 1  #: a drawn handover (``handover.source = 'scenario'``), per session
    RADAR = 2  #: the radar's line-of-sight velocity noise, per session
    GNSS = 10  #: the GNSS receiver and the atmosphere
    ALTIMETER = 11  #: the radar altimeter
    INITIAL_STATE = 12  #: the external system's initial position, velocity and attitude
    IMU_UNIT = 3  #: the hard world: the IMU unit's noise parameters around its datasheet
    IMU_TIMING = 4  #: the hard world: the IMU's time-tag jitter
    GRAVITY = 5  #: the hard world: the gravity anomaly and deflection along the track
    RADAR_BORESIGHT = 6  #: the hard world: the antenna-to-IMU boresight (constant and drift)
    RADAR_DOPPLER = 7  #: the hard world: the Doppler-centroid bias, per session (its scene)
    RADAR_NOISE = 8  #: the hard world: the radar's coloured noise over the flight
    TURBULENCE = 13  #: the hard world: the turbulence response's frequencies and amplitudes
    VIBRATION = 14  #: the hard world: the vibration at the IMU mount (key 1 more: the accelerometers' VRE)
    FLEXURE = 15  #: the hard world: the bending mode and thermal strain between the IMU and the antennas
    GNSS_ANTENNA = 16  #: the hard world: the airframe's reflectors around the GNSS antenna
    GNSS_SLIPS = 17  #: the hard world: which cycle slips are undetected or of half a cycle
    IONOSPHERE_DAY = 18  #: the hard world: the daytime ionosphere's gradient and travelling disturbance
    SAT_CLOCK = 19  #: the hard world: the satellite clocks' short-term instability
    GNSS_PRODUCTS = 20  #: the errors of precise orbit and clock products (``gnss.products = 'precise'``)
    TROPOSPHERE = 21  #: the hard world: the troposphere's column, wet profile and gradient
    TERRAIN = 22  #: the hard world: the true ground's relief
    DEM = 23  #: the hard world: the errors of the installation's DEM
    OSC_G = 24  #: the hard world: the direction of the receiver oscillator's g-sensitivity
    GUSTS = 25  #: the hard world: the discrete gusts' encounters, axes, lengths and signs


def rng(seed: int, run: int, stream: Stream, *more: int) -> np.random.Generator:
    """The generator of ``stream`` in Monte Carlo run ``run`` (``more``: e.g. the session)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(run, int(stream), *more)))


@dataclass(frozen=True)
class Flight:
    """The truth side of a run: the flight plan, the truth (lazy, see
    :func:`simulate_flight`), the ideal and the measured IMU increments, the IMU's datasheet
    (``spec``, what the estimators read), the antenna motion and the mapping sessions;
    ``unit`` the spec of the unit that measured (the datasheet itself unless the hard world's
    ``world.imu_unit`` draws it, docs/world.md). ``ideal``: the increments a perfect IMU
    would output in the true world (the true gravity field included)."""

    plan: object
    truth: object
    ideal: object
    measured: object
    spec: object
    antenna: sess_sim.AntennaMotion
    sessions: list
    unit: object = None
    antenna_truth: object = None  #: the true APC with ``world.flexure`` (a FlexedAntenna), else None

    @property
    def true_antenna(self):
        """The APC the truth (session errors, radar) uses: flexed with ``world.flexure``,
        else the surveyed ``antenna`` the estimators use."""
        return self.antenna if self.antenna_truth is None else self.antenna_truth

    def __iter__(self):  # unpacks as the tuple callers used before
        return iter((self.plan, self.truth, self.ideal, self.measured, self.spec, self.antenna, self.sessions))


def simulate_flight(scn: scn_mod.Scenario, run: int = 0) -> Flight:
    """Truth of the whole flight and the measured IMU (truth side) for Monte Carlo run ``run``.

    The truth is lazy (``generate_trajectory(..., lazy=True)``): its ``euler``, ``omega_nb_b``,
    ``omega_ib_b``, ``f_b`` and ``acc_n``, which a run does not read after the IMU simulation,
    are evaluated (the same values) only if read.
    """
    f = scn_mod.si_flight(scn.flight)
    plan = traj_sim.mapping_flight(
        lat=f["lat"], lon=f["lon"], h=f["h"], speed=f["speed"], chi0=f["heading"],
        leg_length=f["leg"] * f["speed"], bank=f["bank"], duration=f["duration"], angle_of_attack=f["aoa"],
    )
    w = scn.world
    turb = turbulence_of(scn, run)
    truth, ideal = traj_sim.generate_trajectory(plan, rate_hz=scn.imu.rate_hz, lazy=True, turbulence=turb)
    spec = scn_mod.build_imu_spec(scn.imu)
    unit = spec
    if w.imu_unit:
        unit = imu_sim.draw_imu_unit(spec, rng(scn.seed, run, Stream.IMU_UNIT), noise_log_sigma=w.imu_unit_noise_log_sigma,
                                     instability_log_sigma=w.imu_unit_instability_log_sigma,
                                     tau_log_sigma=w.imu_unit_tau_log_sigma)
    if w.gravity_field:
        ideal = grav_sim.add_gravity_disturbance(ideal, truth.C_n_b, gravity_disturbance_n(scn, truth, run))
    vib_sq = None
    if w.vibration:  # the IMU's own motion on its mount, a fact of the world: into the ideal increments
        ideal, vib_sq = vib_sim.vibrate_increments(ideal, vibration_of(scn, run))
    r = rng(scn.seed, run, Stream.IMU)
    errors = imu_sim.worst_case_imu_errors(unit) if scn.imu.worst_case else imu_sim.draw_imu_errors(unit, r)
    sensed = ideal
    if w.imu_time_offset:  # the content of each increment is from the true time (tag - offset - jitter)
        jitter = rng(scn.seed, run, Stream.IMU_TIMING).normal(0.0, w.imu_time_jitter_s, len(ideal.t) - 1)
        sensed = imu_sim.shift_increments(ideal, -(w.imu_time_offset_s + jitter))
    measured, _ = imu_sim.simulate_imu(sensed, errors, unit, r)
    del sensed
    if w.imu_vibration_rectification and vib_sq is not None:  # a sensor error: after the unit's errors
        k_vre = rng(scn.seed, run, Stream.VIBRATION, 1).normal(0.0, w.imu_vre_ug_per_g2 * 1e-6 / G0, 3)
        measured = ImuSamples(measured.t, measured.dtheta_b,
                              measured.dvel_b + vib_sim.rectification_increments(vib_sq, k_vre))
    del vib_sq
    if w.imu_quantisation:
        measured = imu_sim.quantise_imu(measured, w.imu_dtheta_lsb_rad, w.imu_dvel_lsb_mps)
    g = scn.geometry
    antenna = sess_sim.AntennaMotion(np.array(g.apc_lever_m), np.array(g.scan_amplitude_m), g.scan_frequency_hz)
    s = scn.sessions
    sessions = sess_sim.plan_sessions(
        truth, plan, duration=s.duration_s, depression=s.depression_deg * DEG, squint=s.squint_deg * DEG,
        side=s.side, antenna=antenna, lever_imu_b=np.array(g.imu_lever_m),
        terrain_height=scn.altimeter.terrain_height_m,
    )
    sessions = [x for x in sessions if x.t0 >= s.start_s - 1e-9]
    if s.max_sessions is not None:
        sessions = sessions[: s.max_sessions]
    if not sessions:
        raise ValueError("scenario produces no mapping session: make flight.leg_s longer than sessions.duration_s")
    antenna_truth = flex_sim.FlexedAntenna(antenna, flexure_of(scn, run, turb)) if w.flexure else None
    return Flight(plan, truth, ideal, measured, spec, antenna, sessions, unit, antenna_truth)


def turbulence_of(scn: scn_mod.Scenario, run: int = 0):
    """The flight's turbulence response (``world.turbulence``) with its discrete gusts
    (``world.gusts``; alone: a turbulence of one zero component carries them), or None."""
    w = scn.world
    if not (w.turbulence or w.gusts):
        return None
    f = scn_mod.si_flight(scn.flight)
    try:
        sigma = (turb_sim.dryden_sigma_mps(f["h"], w.turbulence_intensity) if w.turbulence_sigma_mps is None
                 else w.turbulence_sigma_mps)
        turb = (turb_sim.draw_turbulence(f["speed"], f["h"], rng(scn.seed, run, Stream.TURBULENCE),
                                         intensity=w.turbulence_intensity, sigma_mps=w.turbulence_sigma_mps,
                                         f_max_hz=w.turbulence_max_frequency_hz) if w.turbulence else
                turb_sim.Turbulence(np.ones(1), np.zeros((1, len(turb_sim.CHANNELS))), sigma, f["speed"],
                                    turb_sim.isa_density_kgpm3(f["h"])))
    except ValueError as exc:
        raise ValueError(f"scenario '{scn.name}': world.turbulence_intensity = {w.turbulence_intensity!r} at "
                         f"flight.h_m = {scn.flight.h_m!r}: {exc} (world.turbulence_sigma_mps)") from None
    if not w.gusts:
        return turb
    if w.gusts_half_length_min_m > w.gusts_half_length_max_m:
        raise ValueError(f"scenario '{scn.name}': world.gusts_half_length_min_m = {w.gusts_half_length_min_m!r} "
                         f"must be <= world.gusts_half_length_max_m = {w.gusts_half_length_max_m!r}")
    g = gust_sim.draw_gusts(f["duration"], f["speed"], turb.rho_kgpm3, sigma, rng(scn.seed, run, Stream.GUSTS),
                            rate_per_h=w.gusts_rate_per_h, half_length_min_m=w.gusts_half_length_min_m,
                            half_length_max_m=w.gusts_half_length_max_m,
                            vertical_fraction=w.gusts_vertical_fraction, magnitude_factor=w.gusts_magnitude_factor,
                            aircraft=turb.aircraft)
    return dataclasses.replace(turb, gusts=g)


def vibration_of(scn: scn_mod.Scenario, run: int = 0) -> vib_sim.Vibration:
    """The vibration at the IMU mount (``world.vibration_*``, docs/model.md (M-62))."""
    w = scn.world
    return vib_sim.draw_vibration(rng(scn.seed, run, Stream.VIBRATION), floor_g2_per_hz=w.vibration_floor_g2_per_hz,
                                  floor_low_hz=w.vibration_floor_low_hz, floor_high_hz=w.vibration_floor_high_hz,
                                  lines_hz=w.vibration_lines_hz, lines_rms_g=w.vibration_lines_rms_g,
                                  rocking_radius_m=w.vibration_rocking_radius_m)


def flexure_of(scn: scn_mod.Scenario, run: int = 0, turb=None) -> flex_sim.Flexure:
    """The flexure of the APC's and the GNSS antenna's lever arms (``world.flexure_*``,
    docs/model.md (M-66)); ``turb`` the flight's turbulence (its vertical load drives the mode)."""
    w = scn.world
    g = scn.geometry
    imu = np.array(g.imu_lever_m)
    return flex_sim.draw_flexure(rng(scn.seed, run, Stream.FLEXURE), scn_mod.si_flight(scn.flight)["duration"],
                                 frequency_hz=w.flexure_frequency_hz, damping=w.flexure_damping,
                                 floor_rms_m=w.flexure_floor_rms_m, load_m_per_mps2=w.flexure_load_m_per_g / G0,
                                 turbulence=turb, gnss_ratio=w.flexure_gnss_ratio,
                                 thermal_strain_sigma=w.flexure_thermal_strain_sigma,
                                 thermal_tau_s=w.flexure_thermal_tau_s, lever_apc_b=np.array(g.apc_lever_m) - imu,
                                 lever_gnss_b=np.array(scn.gnss.antenna_lever_m) - imu)


#: m/s^2 per mGal
_MGAL = 1e-5


def gravity_disturbance_n(scn: scn_mod.Scenario, truth, run: int = 0) -> np.ndarray:
    """The true gravity disturbance (N+1, 3) in the normal frame at the truth's samples, m/s^2
    (:mod:`micronav.simulation.gravity_field`), with the ``world.gravity_*`` values."""
    w = scn.world
    dist = grav_sim.along_track_distance_m(truth.t, truth.vel_n)
    return grav_sim.gravity_disturbance_n(dist, w.gravity_anomaly_rms_mgal * _MGAL,
                                          w.gravity_deflection_rms_arcsec * DEG / 3600.0, w.gravity_correlation_m,
                                          rng(scn.seed, run, Stream.GRAVITY))


#: the radar switches of ``[world]``
RADAR_SOURCES = ("radar_boresight", "radar_subaperture", "radar_doppler_bias", "radar_coloured_noise", "radar_latency")


def radar_boresight_rad(scn: scn_mod.Scenario, run: int, t: float) -> np.ndarray:
    """The antenna-to-IMU boresight rotation vector (3,) at flight time ``t``, rad: a constant
    drawn per run plus a first-order Gauss-Markov drift on a grid of tau / 20 (the value at
    the grid point nearest ``t``); the same numbers whichever session asks."""
    w = scn.world
    r = rng(scn.seed, run, Stream.RADAR_BORESIGHT)
    const = r.normal(0.0, w.radar_boresight_sigma_deg * DEG, 3)
    step = w.radar_boresight_drift_tau_s / 20.0
    i = int(round(t / step))
    drift = radar_sim.gm1_path(i + 1, w.radar_boresight_drift_sigma_deg * DEG, w.radar_boresight_drift_tau_s, step,
                               r, 3)[i]
    return const + drift


def radar_noise_mps(scn: scn_mod.Scenario, run: int, t: float) -> float:
    """The radar's coloured noise at flight time ``t``, m/s: a first-order Gauss-Markov process
    of sigma ``radar.sigma_mps`` and correlation time ``world.radar_noise_tau_s`` on a grid of
    tau / 20 (the grid point nearest ``t``)."""
    w = scn.world
    step = w.radar_noise_tau_s / 20.0
    i = int(round(t / step))
    return float(radar_sim.gm1_path(i + 1, scn.radar.sigma_mps, w.radar_noise_tau_s, step,
                                    rng(scn.seed, run, Stream.RADAR_NOISE))[i, 0])


def radar_observation(scn: scn_mod.Scenario, run: int, truth, antenna: sess_sim.AntennaMotion, session,
                      apc_pos_e, apc_vel_e, C_e_b, t_look: float | None = None, look: int = 0):
    """The radar's line-of-sight velocity of ``session`` at its end T (the paper's eq. 1, docs/model.md (M-30)), Monte Carlo run
    ``run``; ``apc_pos_e``, ``apc_vel_e``, ``C_e_b`` the truth at T. With every radar switch
    of ``[world]`` off: the kind radar (instantaneous, exact LOS, white noise of
    ``radar.sigma_mps``), bit for bit; otherwise the hard world's (docs/world.md).
    ``t_look``, ``look``: a look inside the session (:func:`radar_looks`) at flight time
    ``t_look`` (the truth arguments at that time), its index ``look`` >= 1 keying its own
    noise; the scene's Doppler-centroid bias is the session's for every look."""
    w = scn.world
    T = float(session.T) if t_look is None else float(t_look)
    noise_key = (session.index,) if look == 0 else (session.index, int(look))
    if not any(getattr(w, k) for k in RADAR_SOURCES):
        return radar_sim.radar_los_observation(T, apc_pos_e, apc_vel_e, C_e_b, session.scene_e, scn.radar.sigma_mps,
                                               rng(scn.seed, run, Stream.RADAR, *noise_key))
    centre = T - (w.radar_latency_s if w.radar_latency else 0.0)
    half = 0.5 * w.radar_subaperture_s if w.radar_subaperture else 0.0
    ta, tb = centre - half, centre + half
    if ta == tb == T:
        v_true = radar_sim.los_velocity_mean(np.array([T]), np.asarray(apc_pos_e)[None], np.asarray(apc_vel_e)[None],
                                             session.scene_e, T, T)
    else:
        tt = truth.t
        ka = max(int(np.searchsorted(tt, ta)) - 1, 0)
        kb = min(int(np.searchsorted(tt, tb)) + 1, len(tt) - 1)
        if tt[ka] > ta + 1e-9 or tt[kb] < tb - 1e-9:
            raise ValueError(f"radar sub-aperture [{ta:.3f}, {tb:.3f}] s of session {session.index} "
                             "runs past the flight")
        part = traj_sim.trajectory_at(truth, slice(ka, kb + 1))
        pos, vel = sess_sim.apc_trajectory(part, antenna, np.array(scn.geometry.imu_lever_m))
        v_true = radar_sim.los_velocity_mean(part.t, pos, vel, session.scene_e, ta, tb)
    bore = radar_boresight_rad(scn, run, T) if w.radar_boresight else np.zeros(3)
    bias = (rng(scn.seed, run, Stream.RADAR_DOPPLER, session.index).normal(0.0, w.radar_doppler_bias_sigma_mps)
            if w.radar_doppler_bias else 0.0)
    if w.radar_coloured_noise:
        noise = radar_noise_mps(scn, run, T)
    else:
        noise = float(rng(scn.seed, run, Stream.RADAR, *noise_key).normal(0.0, scn.radar.sigma_mps))
    return radar_sim.hard_radar_los_observation(T, v_true, apc_pos_e, C_e_b, session.scene_e, bore, bias, noise,
                                                scn.radar.sigma_mps)


def radar_looks(scn: scn_mod.Scenario, run: int, truth, antenna: sess_sim.AntennaMotion, session,
                apc_pos_e, apc_vel_e, C_e_b) -> list:
    """The radar's line-of-sight velocities of ``session`` (docs/model.md §10.8): the look at
    T (:func:`radar_observation`, bit for bit the paper's single measurement) and, with
    ``radar.looks_hz`` > 0, one more every ``1 / looks_hz`` before it, back to the session
    start (exclusive), each from its own sub-aperture at the IMU sample nearest its time.
    ``apc_pos_e``, ``apc_vel_e``, ``C_e_b`` the truth over the session's samples
    (k0 ... k1)."""
    looks = [radar_observation(scn, run, truth, antenna, session, apc_pos_e[-1], apc_vel_e[-1], C_e_b[-1])]
    rate = float(scn.radar.looks_hz)
    if rate <= 0.0:
        return looks
    t = truth.t[session.k0 : session.k1 + 1]
    m = 1
    while True:
        tl = float(session.T) - m / rate
        if tl <= float(session.t0) + 1e-9:
            break
        i = int(np.argmin(np.abs(t - tl)))
        looks.append(radar_observation(scn, run, truth, antenna, session, apc_pos_e[i], apc_vel_e[i], C_e_b[i],
                                       t_look=float(t[i]), look=m))
        m += 1
    return looks


def jammer_config(scn: scn_mod.Scenario) -> JammerConfig | None:
    """The scenario's jammer, or None when it has none."""
    if not scn.jammer.enabled:
        return None
    j = scn.jammer
    return JammerConfig(profile_t_s=tuple(j.profile_t_s), profile_js_db=tuple(j.profile_js_db),
                        antijam_gain_db=j.antijam_gain_db)


@dataclass(frozen=True)
class MainSensors:
    """What the main algorithm's receivers record over the flight: the GNSS observations,
    the radar altimeter's samples (None when the scenario has none), and the installation's
    facts the estimators may know (the GNSS antenna's lever arm from the IMU, body axes, m;
    the receiver's elevation mask, rad; the true terrain, flat at a surveyed height or, with
    ``world.terrain_dem``, a relief, and then ``dem``, the installation's DEM of it);
    ``gnss_l2`` the L2 carrier phase and lock counts ``(phase_cyc, lock)`` on the channels of
    ``gnss`` when the receiver has L2 (``gnss.dual_frequency``), else None."""

    gnss: GnssObservations
    altimeter: tuple | None
    lever_gnss_b: np.ndarray
    mask_rad: float
    terrain: object  # FlatTerrain, or dem.GridTerrain with world.terrain_dem (the truth: estimators read dem)
    gnss_l2: tuple | None = None
    gnss_truth: object | None = None  # GnssTruth, with simulate_main_sensors(..., gnss_truth=True)
    dem: object | None = None  # dem.DemProduct: the installation's DEM (world.terrain_dem), else None


def gnss_hard_world(scn: scn_mod.Scenario, origin_lat_lon, run: int = 0,
                    truth=None) -> gnss_atmo.GnssHardWorld | None:
    """The hard world's GNSS sources of ``[world]`` for run ``run`` (docs/world.md "GNSS"),
    each from its own stream; None when every one is off (the kind receiver, bit for bit).
    ``origin_lat_lon`` (rad): the ionosphere's reference pierce point, the receiver's zenith
    at the start; ``truth``: the trajectory whose specific force ``f_b`` drives the
    oscillator's g-sensitivity (``gnss_oscillator_g_sensitivity``); None (a receiver at rest,
    the twin's station): its static 1 g is a constant frequency offset, left out."""
    w = scn.world
    if not (w.gnss_rate_from_phase or w.ionosphere_daytime or w.troposphere_altitude or w.gnss_sat_clock_short_term
            or w.gnss_oscillator_g_sensitivity):
        return None
    osc_g = None
    if w.gnss_oscillator_g_sensitivity and truth is not None:  # (M-86)-(M-87): the airframe's specific force
        axis = (gnss_atmo.random_unit_vector(rng(scn.seed, run, Stream.OSC_G)) if w.oscillator_g_axis_b is None
                else np.asarray(w.oscillator_g_axis_b, dtype=float) / np.linalg.norm(w.oscillator_g_axis_b))
        osc_g = gnss_atmo.oscillator_g_shift(truth.t, truth.f_b, w.oscillator_g_sensitivity_per_g * axis)
    iono = tropo = clk = None
    if w.ionosphere_daytime:
        iono = gnss_atmo.draw_iono_day(
            rng(scn.seed, run, Stream.IONOSPHERE_DAY), vtec_day_tecu=w.ionosphere_vtec_day_tecu,
            vtec_night_tecu=w.ionosphere_vtec_night_tecu, period_s=w.ionosphere_period_s,
            gradient_mm_per_km=w.ionosphere_gradient_mm_per_km, tid_amplitude_tecu=w.ionosphere_tid_amplitude_tecu,
            tid_wavelength_m=w.ionosphere_tid_wavelength_m, tid_speed_mps=w.ionosphere_tid_speed_mps,
            origin_lat_lon=(float(origin_lat_lon[0]), float(origin_lat_lon[1])))
    if w.troposphere_altitude:
        tropo = gnss_atmo.draw_tropo_altitude(
            rng(scn.seed, run, Stream.TROPOSPHERE), dT_k=w.troposphere_temperature_offset_k,
            dP_sigma_hpa=w.troposphere_pressure_sigma_hpa, wet_rel_sigma=w.troposphere_wet_sigma,
            wet_scale_height_m=w.troposphere_wet_scale_height_m, gradient_sigma_m=w.troposphere_gradient_sigma_m)
    if w.gnss_sat_clock_short_term:
        clk = gnss_atmo.SatClockParams(w.gnss_sat_clock_adev_1s)
    return gnss_atmo.GnssHardWorld(w.gnss_rate_from_phase, iono, tropo, clk,
                                   rng(scn.seed, run, Stream.SAT_CLOCK) if clk is not None else None, osc_g)


def simulate_main_sensors(scn: scn_mod.Scenario, truth, run: int = 0, *, mask_deg: float | None = None,
                          jammer: JammerConfig | None = None, altimeter: bool | None = None,
                          gnss_truth: bool = False) -> MainSensors:
    """The GNSS receiver on the antenna's true path and the radar altimeter over the terrain,
    for Monte Carlo run ``run``. ``mask_deg`` overrides the receiver's elevation mask,
    ``jammer`` the scenario's jammer, ``altimeter`` whether the altimeter is simulated
    (default: the scenario's ``altimeter.enabled``); ``gnss_truth``: also keep the receiver's
    truth (``MainSensors.gnss_truth``, the same observations: e.g. its clock, for the time tags
    of a recording)."""
    g = scn.gnss
    terrain, dem = terrain_and_dem(scn, truth, run)
    lever_gnss_b = np.array(g.antenna_lever_m) - np.array(scn.geometry.imu_lever_m)
    w = scn.world
    # the phase centre's offset (M-69) moves the true antenna; the estimators keep lever_gnss_b
    lever_true_b = lever_gnss_b + np.array(w.gnss_antenna_pco_m) if w.gnss_antenna_pcv else lever_gnss_b
    if w.flexure:  # the antenna's true arm flexes (docs/model.md (M-66)); the filter keeps the survey
        d, d_dot = flexure_of(scn, run, turbulence_of(scn, run)).deflection(truth.t, "gnss")
        ant_pos_e, ant_vel_e = traj_sim.lever_point(truth, lever_true_b + d, d_dot)
        del d, d_dot
    else:
        ant_pos_e, ant_vel_e = traj_sim.lever_point(truth, lever_true_b)
    constellation = default_broadcast() if g.constellation == "broadcast" else NominalConstellation()
    mask = (g.mask_deg if mask_deg is None else mask_deg) * DEG
    rcfg = gnss_sim.GnssReceiverConfig(rate_hz=g.rate_hz, elevation_mask_rad=mask, dual_frequency=g.dual_frequency,
                                       oscillator=oscillator_preset(g.oscillator))
    antenna, slips = gnss_antenna_truth(scn, truth, run)
    if w.gnss_airframe_multipath:  # the airframe's multipath replaces the receiver's generic one (M-70)
        rcfg = dataclasses.replace(rcfg, multipath_code_floor_m=0.0, multipath_code_amp_m=0.0,
                                   multipath_carrier_floor_m=0.0, multipath_carrier_amp_m=0.0)
    hooks = {"antenna": antenna, "slips": slips}
    jam = jammer if jammer is not None else jammer_config(scn)
    hard = gnss_hard_world(scn, (truth.lat[0], truth.lon[0]), run, truth)
    l2 = gtruth = None
    if g.dual_frequency or g.products == "precise" or gnss_truth:
        # the L2 observations and the true satellite states come with the truth; only the
        # receiver's L2 carrier and the precise product (truth + its error) are kept
        sim = gnss_sim.simulate_gnss_with_truth(ant_pos_e, ant_vel_e, truth.t, (g.gps_week, g.gps_sow_s),
                                                constellation, rcfg, rng(scn.seed, run, Stream.GNSS), jam,
                                                hard=hard, **hooks)
        obs = sim.obs
        if g.dual_frequency:
            l2 = (sim.l2.carrier_phase_cyc, sim.l2.lock_count)
        if g.products == "precise":
            obs = gnss_products.apply_precise_products(obs, sim.truth, rng(scn.seed, run, Stream.GNSS_PRODUCTS))
        if gnss_truth:
            gtruth = sim.truth
        del sim
    else:
        obs = gnss_sim.simulate_gnss(ant_pos_e, ant_vel_e, truth.t, (g.gps_week, g.gps_sow_s), constellation, rcfg,
                                     rng(scn.seed, run, Stream.GNSS), jam, hard=hard, **hooks)
    del ant_pos_e, ant_vel_e  # 17 MiB each per flight hour
    alt = None
    if scn.altimeter.enabled if altimeter is None else altimeter:
        a = scn.altimeter
        w = scn.world
        acfg = alt_sim.AltimeterConfig(rate_hz=a.rate_hz, bias_m=a.bias_m, k_h=a.height_error_ppm * 1e-6,
                                       k_v_s=a.speed_error_s, noise_m=a.noise_m,
                                       beam_half_angle_rad=w.altimeter_beam_half_angle_deg * DEG
                                       if w.altimeter_footprint else 0.0)
        alt = alt_sim.simulate_altimeter(truth.pos_e, truth.vel_e, truth.t, acfg, rng(scn.seed, run, Stream.ALTIMETER),
                                         terrain)
    return MainSensors(obs, alt, lever_gnss_b, mask, terrain, l2, gtruth, dem)


def terrain_and_dem(scn: scn_mod.Scenario, truth, run: int = 0):
    """The true ground under the flight and the installation's DEM of it (docs/world.md,
    ``terrain_dem``; (M-83), (M-84)): without the switch the flat terrain at the surveyed
    ``altimeter.terrain_height_m`` and no DEM (the filter is told the same flat height). With
    it a relief drawn over the flight's box (the footprint of the altimeter's beam and 5 km
    added on every side) and the DEM over the same box."""
    w = scn.world
    if not w.terrain_dem:
        return FlatTerrain(scn.altimeter.terrain_height_m), None
    lat, lon, h = np.asarray(truth.lat), np.asarray(truth.lon), np.asarray(truth.h)
    lat0, lon0 = 0.5 * (lat.min() + lat.max()), 0.5 * (lon.min() + lon.max())
    m0, n0 = earth.radii_of_curvature(lat0)
    margin_m = 5000.0 + float(h.max() - scn.altimeter.terrain_height_m) * math.tan(
        min(w.altimeter_beam_half_angle_deg, 60.0) * DEG)
    north = ((lat.min() - lat0) * m0 - margin_m, (lat.max() - lat0) * m0 + margin_m)
    east_scale = n0 * math.cos(lat0)
    east = ((lon.min() - lon0) * east_scale - margin_m, (lon.max() - lon0) * east_scale + margin_m)
    ground = dem_sim.fractal_terrain(rng(scn.seed, run, Stream.TERRAIN), lat0, lon0, north, east,
                                     spacing_m=w.terrain_spacing_m, mean_m=scn.altimeter.terrain_height_m,
                                     rms_m=w.terrain_rms_m, hurst=w.terrain_hurst,
                                     outer_scale_m=w.terrain_outer_scale_m)
    m_in = (margin_m - 1000.0)
    box_lat = (lat.min() - m_in / m0, lat.max() + m_in / m0)
    box_lon = (lon.min() - m_in / east_scale, lon.max() + m_in / east_scale)
    dem = dem_sim.dem_product(ground, rng(scn.seed, run, Stream.DEM), box_lat, box_lon,
                              spacing_arcsec=w.dem_spacing_arcsec, error_white_m=w.dem_error_white_m,
                              error_long_m=w.dem_error_long_m, error_correlation_m=w.dem_error_correlation_m,
                              stated_le90_m=w.dem_stated_le90_m)
    return ground, dem


#: the GNSS antenna switches of ``[world]`` (M-67)-(M-70)
GNSS_ANTENNA_SOURCES = ("gnss_antenna_attitude", "gnss_phase_windup", "gnss_antenna_pcv", "gnss_airframe_multipath")


def gnss_antenna_truth(scn: scn_mod.Scenario, truth, run: int = 0):
    """The receiver's antenna on the aircraft and its slips, ``(AntennaTruth or None,
    SlipModel or None)`` (:mod:`micronav.simulation.gnss_antenna`), from the ``world.gnss_*``
    switches; None where every one of them is off (the kind receiver)."""
    w = scn.world
    antenna = slips = None
    if any(getattr(w, k) for k in GNSS_ANTENNA_SOURCES):
        refl = phase = None
        if w.gnss_airframe_multipath:
            refl, phase = gnss_ant.draw_reflectors(rng(scn.seed, run, Stream.GNSS_ANTENNA), w.gnss_airframe_reflectors,
                                                   *w.gnss_airframe_distance_m)
        antenna = gnss_ant.AntennaTruth(
            C_n_b=truth.C_n_b, attitude=w.gnss_antenna_attitude, windup=w.gnss_phase_windup, pcv=w.gnss_antenna_pcv,
            airframe=w.gnss_airframe_multipath, mask_rad=w.gnss_antenna_mask_deg * DEG,
            wing_az_rad=tuple(v * DEG for v in w.gnss_wing_azimuth_deg), wing_el_rad=w.gnss_wing_elevation_deg * DEG,
            shadow_db=w.gnss_shadow_db, pcv_table_m=tuple(w.gnss_antenna_pcv_scale * v for v in gnss_ant.PCV_L1_M),
            pcv_az_m=w.gnss_antenna_pcv_azimuth_m, refl_b=refl, refl_phase=phase,
            alpha_floor=w.gnss_airframe_alpha_floor, alpha_amp=w.gnss_airframe_alpha_amp,
            alpha_el0_rad=w.gnss_airframe_alpha_el0_deg * DEG)
    if w.gnss_undetected_slips:
        slips = gnss_ant.SlipModel(w.gnss_undetected_slip_fraction, w.gnss_half_cycle_fraction,
                                   w.gnss_half_cycle_flag_miss, w.gnss_half_cycle_resolve_s,
                                   rng(scn.seed, run, Stream.GNSS_SLIPS))
    return antenna, slips


def initial_state(scn: scn_mod.Scenario, truth, run: int = 0):
    """The external system's initial position, velocity and attitude at the flight's start
    (docs/model.md, the main filter's initialisation): the truth plus errors drawn with the
    scenario's ``main_filter`` sigmas. Returns ``(pos_e, vel_e, C_e_b, P0)`` with ``P0`` the
    9 x 9 covariance (position m^2, velocity (m/s)^2, attitude rad^2) those sigmas state."""
    m = scn.main_filter
    r = rng(scn.seed, run, Stream.INITIAL_STATE)
    C_e_n0 = earth.C_n_e(truth.lat[0], truth.lon[0]).T
    dpos_e = C_e_n0 @ r.normal(0.0, m.initial_position_sigma_m, 3)
    dvel_e = C_e_n0 @ r.normal(0.0, m.initial_velocity_sigma_mps, 3)
    phi_e = C_e_n0 @ r.normal(0.0, m.alignment_sigma_deg * DEG, 3)
    C_e_b0 = traj_sim.trajectory_at(truth, 0).C_e_b
    P0 = np.diag(np.r_[np.full(3, m.initial_position_sigma_m**2), np.full(3, m.initial_velocity_sigma_mps**2),
                       np.full(3, (m.alignment_sigma_deg * DEG) ** 2)])
    return truth.pos_e[0] + dpos_e, truth.vel_e[0] + dvel_e, rotvec_to_dcm(-phi_e) @ C_e_b0, P0
