"""Scenarios: TOML files validated on load, in the engineer's units, converted once.

A scenario file has the sections below; every key is optional except where noted, unknown
keys are errors. Units are in the key names (``_deg``, ``_m``, ``_mps``, ``_g``, ``_deg_h``)
and are converted to SI exactly once by :meth:`Scenario.si`. Built-in scenarios live in
``micronav/scenarios/*.toml``.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Iterable
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from micronav.core import units
from micronav.core.sensor_spec import ENGINEERING_KEYS, ImuSpec, imu_preset, spec_from_engineering


class ScenarioError(ValueError):
    """A scenario that cannot be used: the message names the key, the value and what was
    expected, on one line."""


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class FlightConfig(_Section):
    """The mapping flight (docs/model.md §3.4, §11 item 2): straight legs joined by turns."""

    lat_deg: float = Field(55.75, ge=-85.0, le=85.0)
    lon_deg: float = Field(37.6, ge=-180.0, le=360.0)
    h_m: float = Field(6000.0, ge=0.0, le=20000.0)
    speed_mps: float = Field(200.0, gt=30.0, le=400.0)
    heading_deg: float = Field(90.0, ge=-360.0, le=360.0, description="true heading of the first leg")
    duration_s: float = Field(3600.0, gt=0.0, le=86400.0)
    leg_s: float = Field(600.0, gt=11.0, description="duration of one straight mapping leg")
    turn_bank_deg: float = Field(25.0, gt=0.0, le=60.0)
    angle_of_attack_deg: float = Field(2.0, ge=-10.0, le=15.0)


class SessionsConfig(_Section):
    """Mapping sessions on the legs (docs/model.md §1, §3.3, §2.4): side-looking geometry."""

    duration_s: float = Field(11.0, gt=0.5, le=120.0)
    depression_deg: float = Field(30.0, gt=0.0, lt=90.0)
    squint_deg: float = Field(0.0, gt=-80.0, lt=80.0)
    side: Literal["left", "right"] = "right"
    start_s: float = Field(0.0, ge=0.0, description="no session starts before this flight time (main filter convergence)")
    max_sessions: int | None = Field(None, ge=1)


class GeometryConfig(_Section):
    """Lever arms from the centre of mass O in body axes (forward, up, starboard), m (docs/model.md §2.4, (M-6), (M-7))."""

    apc_lever_m: tuple[float, float, float] = (3.0, -0.8, 0.4)
    imu_lever_m: tuple[float, float, float] = (1.0, 0.0, 0.0)
    scan_amplitude_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    scan_frequency_hz: float = Field(0.0, ge=0.0, le=50.0)


class ImuConfig(_Section):
    """Strapdown IMU: a named preset plus overrides in engineering units (docs/model.md §4, (M-13)-(M-15); §11 item 4)."""

    preset: Literal["paper", "navigation", "tactical", "ideal"] = "paper"
    rate_hz: float = Field(200.0, ge=50.0, le=2000.0)
    worst_case: bool = True
    overrides: dict[str, float] = Field(default_factory=dict)


class GnssConfig(_Section):
    """The GNSS receiver (docs/model.md §5): GPS L1 (optionally L2) code, carrier and Doppler."""

    rate_hz: float = Field(10.0, ge=1.0, le=20.0)
    mask_deg: float = Field(10.0, ge=0.0, lt=90.0)
    constellation: Literal["broadcast", "nominal"] = "broadcast"
    gps_week: int = Field(1590, ge=0, le=5000, description="GPS week of the flight start (brdc1820.10n: 1590)")
    gps_sow_s: float = Field(352800.0, ge=0.0, lt=604800.0, description="seconds of week of the flight start")
    dual_frequency: bool = False
    oscillator: Literal["tcxo", "ocxo"] = "tcxo"
    products: Literal["broadcast", "precise"] = Field(
        "broadcast", description="satellite orbits and clocks the processor uses: the broadcast message, or precise "
                                 "(SP3/clock) products of IGS-final accuracy (docs/world.md, GNSS products)")
    antenna_lever_m: tuple[float, float, float] = (0.0, 1.2, 0.0)


class JammerSettings(_Section):
    """A jammer as a J/S profile over time (docs/model.md §5.5, (M-28)) and the anti-jam antenna's nulling."""

    enabled: bool = False
    profile_t_s: list[float] = Field(default_factory=lambda: [0.0, 600.0, 900.0, 1200.0, 1500.0])
    profile_js_db: list[float] = Field(default_factory=lambda: [0.0, 0.0, 40.0, 40.0, 0.0])
    antijam_gain_db: float = Field(0.0, ge=0.0, le=80.0)

    @model_validator(mode="after")
    def _profile(self):
        t, js = self.profile_t_s, self.profile_js_db
        if len(t) != len(js) or not t:
            raise ValueError(f"profile_t_s ({len(t)} values) and profile_js_db ({len(js)}) must be equally long, >= 1")
        if any(b < a for a, b in zip(t, t[1:])):
            raise ValueError("profile_t_s must be non-decreasing")
        return self


class AltimeterSettings(_Section):
    """The radar altimeter (docs/model.md §6, (M-29)) over flat terrain at ``terrain_height_m``."""

    enabled: bool = True
    rate_hz: float = Field(20.0, gt=0.0, le=200.0)
    bias_m: float = Field(0.5, ge=-100.0, le=100.0)
    height_error_ppm: float = Field(2000.0, ge=-1e5, le=1e5)
    speed_error_s: float = Field(1e-3, ge=-1.0, le=1.0)
    noise_m: float = Field(0.3, ge=0.0, le=100.0)
    terrain_height_m: float = Field(0.0, ge=-500.0, le=9000.0)


class MainFilterSettings(_Section):
    """The main algorithm (docs/model.md §8, §9, §11): initial errors from an external system at GNSS
    accuracy (docs/model.md §11 item 1) and the initial alignment (§11 item 5); measurement noise floors."""

    initial_position_sigma_m: float = Field(3.0, ge=0.0, le=1000.0)
    initial_velocity_sigma_mps: float = Field(0.1, ge=0.0, le=10.0)
    alignment_sigma_deg: float = Field(0.01, ge=0.0, le=10.0)
    pr_floor_m: float = Field(0.3, ge=0.0, le=100.0)
    prr_floor_mps: float = Field(0.02, ge=0.0, le=10.0)
    gate_nsigma: float = Field(5.0, gt=0.0, le=1e6)
    rate_model: Literal["instantaneous", "epoch_mean"] = Field(
        "instantaneous", description="how the receiver forms its rates (docs/main_filter.md, (M-72))")
    #: the epoch-to-epoch carrier phase in place of the rate where the carrier continues (docs/model.md (M-80)-(M-82))
    delta_range: bool = False
    delta_range_floor_m: float = Field(2e-4, ge=0.0, le=1.0)


class HandoverConfig(_Section):
    """Errors of the state the main algorithm hands micronavigation at t0 (docs/model.md §10.6, §9.6, §11).

    Drawn per session from N(0, sigma^2) per axis (``mode = 'random'``) or set to +sigma on
    every axis (``'fixed'``). The sensor-error estimates are the IMU's true total error at t0
    (what the main algorithm has calibrated in the current flight condition) plus a residual
    of ``accel_residual_g`` / ``gyro_residual_deg_h``. ``tilt_consistent``: the accelerometer
    estimate also absorbs the tilt error, as in the steady state of every aided INS (net
    horizontal specific-force error at t0 equals the residual).
    With ``source = 'main_filter'`` the main algorithm is simulated over the whole flight and
    hands over its own state, sensor-error estimates and covariance; the sigmas here are then
    not used.
    """

    source: Literal["scenario", "main_filter"] = "scenario"
    mode: Literal["random", "fixed"] = "random"
    position_sigma_m: float = Field(20.0, ge=0.0, le=1000.0)
    velocity_sigma_mps: float = Field(0.1, ge=0.0, le=10.0)
    attitude_sigma_deg: float = Field(0.01, ge=0.0, le=5.0)
    accel_residual_g: float = Field(0.0, ge=0.0, le=0.01)
    gyro_residual_deg_h: float = Field(0.0, ge=0.0, le=100.0)
    tilt_consistent: bool = True


class RadarConfig(_Section):
    """The radar's line-of-sight velocity at the session end (the paper's eq. 1, docs/model.md (M-30))."""

    enabled: bool = True
    sigma_mps: float = Field(0.001, gt=0.0, le=1.0)
    attitude_coupling: bool = True
    looks_hz: float = Field(0.0, ge=0.0, le=10.0, description="radar looks per second inside the session besides "
                                                              "the one at T (0: the paper's single look at T)")


class CorrectionConfig(_Section):
    """Least-squares correction (docs/model.md §10.5, (M-49), (M-50)): procedure 1's inflation of the a-priori sigmas."""

    inflation: float = Field(1.0, ge=1.0, le=1e6)
    node_step: int = Field(20, ge=1, le=1000)
    carrier_phase: bool = Field(False, description="carrier phase since the session start in a filter + smoother (docs/model.md §10.7)")
    carrier_floor_m: float = Field(0.001, gt=0.0, le=1.0, description="carrier 1-sigma floor at zenith, scaled by 1/sin(el)")
    carrier_wander_m: float = Field(0.002, ge=0.0, le=1.0, description="carrier range error wander per 10 s at zenith, scaled by 1/sin(el)")


class SarConfig(_Section):
    """The SAR radar of ``micronav sar`` (docs/sar.md): X band (docs/model.md §1), a spotlight beam
    held on the scene for the whole aperture, range-compressed pulses. Defaults: the
    paper's X-band radar (wavelength 3.2 cm), 300 MHz chirp, a 1 m antenna (Doppler
    bandwidth 2 v / D = 400 Hz at 200 m/s) and a PRF of 500 Hz above it."""

    wavelength_m: float = Field(0.032, gt=0.005, le=0.3)
    bandwidth_hz: float = Field(300e6, gt=1e6, le=5e9, description="chirp bandwidth")
    prf_hz: float = Field(500.0, gt=10.0, le=1e5)
    antenna_length_m: float = Field(1.0, gt=0.05, le=20.0, description="azimuth length: Doppler bandwidth 2 v / D")
    window: Literal["rect", "hamming", "hann"] = "rect"
    aperture_s: float | None = Field(None, gt=0.0, description="aperture from the session start (default the session)")
    range_oversampling: int = Field(16, ge=4, le=64, description="range bins per c / (2 B)")
    target_spacing_m: float = Field(100.0, gt=0.0, le=5000.0, description="grid spacing, ground range and along track")
    patch_cells: int = Field(16, ge=4, le=128, description="patch half-width in resolution cells")
    pixels_per_cell: int = Field(4, ge=2, le=16)


class WorldConfig(_Section):
    """The hard world (docs/world.md): one switch per error source of the truth
    side, each with its parameters (unit in every name), every switch off by default (the
    kind world, bit for bit). Only :mod:`micronav.world` and :mod:`micronav.simulation` read
    this section; the estimators keep reading the datasheets (``[imu]``, ``[radar]``)."""

    # the IMU unit in the aircraft, drawn around its datasheet (log-normal, median = datasheet)
    imu_unit: bool = False
    imu_unit_noise_log_sigma: float = Field(0.2, ge=0.0, le=1.0, description="VRW and ARW of the unit")
    imu_unit_instability_log_sigma: float = Field(0.3, ge=0.0, le=1.0, description="bias-instability sigmas")
    imu_unit_tau_log_sigma: float = Field(0.5, ge=0.0, le=1.5, description="bias correlation times")
    # quantisation of the output increments (the remainder carried, as the unit's counters do)
    imu_quantisation: bool = False
    imu_dtheta_lsb_rad: float = Field(4.8481368110953599e-7, gt=0.0, le=1e-3, description="0.1 arcsec (iMAR FSAS)")
    imu_dvel_lsb_mps: float = Field(0.05 * 2.0**-15, gt=0.0, le=0.1, description="1.5e-6 m/s (iMAR FSAS)")
    # IMU time tags against GNSS time: a constant offset and a white jitter per sample
    imu_time_offset: bool = False
    imu_time_offset_s: float = Field(1e-4, ge=-0.1, le=0.1, description="IMU tag minus true time")
    imu_time_jitter_s: float = Field(1e-6, ge=0.0, le=1e-2, description="1 sigma per time tag")
    # gravity anomaly and deflection of the vertical along the track (second-order Gauss-Markov)
    gravity_field: bool = False
    gravity_anomaly_rms_mgal: float = Field(30.0, ge=0.0, le=300.0)
    gravity_deflection_rms_arcsec: float = Field(6.0, ge=0.0, le=60.0, description="per component")
    gravity_correlation_m: float = Field(20000.0, ge=500.0, le=1e6, description="of the along-track model")
    # the radar's line-of-sight velocity
    radar_boresight: bool = False
    radar_boresight_sigma_deg: float = Field(0.003, ge=0.0, le=1.0, description="constant, per axis")
    radar_boresight_drift_sigma_deg: float = Field(0.001, ge=0.0, le=1.0, description="Gauss-Markov, per axis")
    radar_boresight_drift_tau_s: float = Field(1800.0, gt=1.0, le=1e6)
    radar_subaperture: bool = False
    radar_subaperture_s: float = Field(0.5, gt=0.0, le=5.0, description="centred on the time tag")
    radar_doppler_bias: bool = False
    radar_doppler_bias_sigma_mps: float = Field(0.002, ge=0.0, le=1.0, description="per session (scene)")
    radar_coloured_noise: bool = False
    radar_noise_tau_s: float = Field(30.0, gt=0.0, le=1e5, description="Gauss-Markov, sigma = radar.sigma_mps")
    radar_latency: bool = False
    radar_latency_s: float = Field(1e-4, ge=-0.1, le=0.1, description="time tag minus the measurement's centre")
    # continuous turbulence (Dryden, MIL-F-8785C) and the aircraft's response with its autopilot's holds
    turbulence: bool = False
    turbulence_intensity: Literal["light", "moderate"] = Field("light", description="MIL-F-8785C 1e-2 / 1e-3 exceedance")
    turbulence_sigma_mps: float | None = Field(None, gt=0.0, le=10.0, description="rms gust per axis (default: the "
                                               "intensity's at flight.h_m)")
    turbulence_max_frequency_hz: float = Field(3.0, gt=0.1, le=10.0, description="highest response component")
    # discrete "1 - cos" gusts (MIL-F-8785C 3.7.3), the same aircraft response; sigma of the turbulence's intensity
    gusts: bool = False
    gusts_rate_per_h: float = Field(6.0, ge=0.0, le=3600.0, description="Poisson rate of encounters")
    gusts_half_length_min_m: float = Field(30.0, gt=0.0, le=5000.0, description="d_m, log-uniform from here")
    gusts_half_length_max_m: float = Field(400.0, gt=0.0, le=5000.0, description="d_m, log-uniform up to here")
    gusts_vertical_fraction: float = Field(0.8, ge=0.0, le=1.0, description="the rest lateral")
    gusts_magnitude_factor: float = Field(2.0, gt=0.0, le=10.0, description="V_m / rms Dryden change over d_m")
    # terrain with relief (a fractional-Brownian surface) and the installation's DEM of it
    terrain_dem: bool = False
    terrain_rms_m: float = Field(50.0, ge=0.0, le=2000.0, description="RMS relief about altimeter.terrain_height_m")
    terrain_hurst: float = Field(0.8, gt=0.0, le=1.0, description="Hurst exponent of the relief")
    terrain_outer_scale_m: float = Field(20000.0, ge=500.0, le=1e6, description="beyond it the relief stops growing")
    terrain_spacing_m: float = Field(45.0, ge=5.0, le=1000.0, description="of the true ground's grid")
    dem_spacing_arcsec: float = Field(3.0, gt=0.1, le=60.0, description="SRTM's 3 arc-seconds")
    dem_error_long_m: float = Field(3.5, ge=0.0, le=100.0, description="correlated part, 1 sigma")
    dem_error_correlation_m: float = Field(10000.0, ge=500.0, le=1e6)
    dem_error_white_m: float = Field(2.5, ge=0.0, le=100.0, description="per node, 1 sigma")
    dem_stated_le90_m: float = Field(16.0, gt=0.0, le=1000.0, description="the product's specification: what the "
                                     "filter is told")
    # the radar altimeter's beam: the leading edge of the echo is the nearest ground inside it
    altimeter_footprint: bool = False
    altimeter_beam_half_angle_deg: float = Field(20.0, gt=0.0, le=60.0, description="about the local vertical")
    # the GNSS antenna on the aircraft (simulation/gnss_antenna.py, docs/model.md (M-67)-(M-71))
    gnss_antenna_attitude: bool = False
    gnss_antenna_mask_deg: float = Field(0.0, ge=-30.0, le=30.0, description="antenna elevation below which the "
                                         "fuselage shadows")
    gnss_wing_azimuth_deg: tuple[float, float] = Field((50.0, 130.0), description="|body azimuth| range of the wings")
    gnss_wing_elevation_deg: float = Field(5.0, ge=-30.0, le=45.0, description="antenna elevation of the wing's edge")
    gnss_shadow_db: float = Field(30.0, ge=0.0, le=80.0, description="attenuation in the shadow")
    gnss_phase_windup: bool = False
    gnss_antenna_pcv: bool = False
    gnss_antenna_pco_m: tuple[float, float, float] = Field((0.0, 0.05, 0.0), description="L1 phase centre from the "
                                                           "surveyed reference point, body axes")
    gnss_antenna_pcv_scale: float = Field(1.0, ge=0.0, le=5.0, description="times the PCV table (gnss_antenna.PCV_L1_M)")
    gnss_antenna_pcv_azimuth_m: float = Field(1e-3, ge=0.0, le=0.02, description="azimuthal PCV amplitude")
    gnss_airframe_multipath: bool = False
    gnss_airframe_reflectors: int = Field(3, ge=1, le=20)
    gnss_airframe_distance_m: tuple[float, float] = Field((1.0, 5.0), description="range of the reflectors' distances")
    gnss_airframe_alpha_floor: float = Field(0.03, ge=0.0, le=0.5, description="reflection amplitude at the zenith")
    gnss_airframe_alpha_amp: float = Field(0.12, ge=0.0, le=0.5, description="added at the antenna horizon")
    gnss_airframe_alpha_el0_deg: float = Field(10.0, gt=0.0, le=90.0, description="its elevation scale")
    gnss_undetected_slips: bool = False
    gnss_undetected_slip_fraction: float = Field(0.1, ge=0.0, le=1.0, description="of the slips, not detected")
    gnss_half_cycle_fraction: float = Field(0.2, ge=0.0, le=1.0, description="of the slips, half a cycle")
    gnss_half_cycle_flag_miss: float = Field(0.1, ge=0.0, le=1.0, description="flag raisings the receiver misses")
    gnss_half_cycle_resolve_s: float = Field(6.0, ge=0.0, le=60.0, description="half-cycle flag duration (a subframe)")

    @model_validator(mode="after")
    def _gnss_antenna_ranges(self):
        a0, a1 = self.gnss_wing_azimuth_deg
        if not 0.0 <= a0 <= a1 <= 180.0:
            raise ValueError(f"world.gnss_wing_azimuth_deg must be (min, max) with 0 <= min <= max <= 180, "
                             f"got {self.gnss_wing_azimuth_deg!r}")
        d0, d1 = self.gnss_airframe_distance_m
        if not 0.1 <= d0 <= d1 <= 50.0:
            raise ValueError(f"world.gnss_airframe_distance_m must be (min, max) with 0.1 <= min <= max <= 50 m, "
                             f"got {self.gnss_airframe_distance_m!r}")
        if any(not math.isfinite(v) or abs(v) > 0.5 for v in self.gnss_antenna_pco_m):
            raise ValueError(f"world.gnss_antenna_pco_m must be 3 finite values within 0.5 m, "
                             f"got {self.gnss_antenna_pco_m!r}")
        return self
    # GNSS: the receiver's rates as the mean over the epoch of the whole carrier (M-72)
    gnss_rate_from_phase: bool = False
    # GNSS: a daytime, solar-maximum ionosphere with a gradient and a travelling disturbance (M-73)
    ionosphere_daytime: bool = False
    ionosphere_vtec_day_tecu: float = Field(40.0, ge=0.0, le=300.0, description="vertical TEC at 14:00 local time")
    ionosphere_vtec_night_tecu: float = Field(8.0, ge=0.0, le=100.0, description="the night floor")
    ionosphere_period_s: float = Field(100800.0, ge=72000.0, le=172800.0, description="the diurnal cosine's period")
    ionosphere_gradient_mm_per_km: float = Field(2.0, ge=0.0, le=500.0, description="of the L1 vertical delay")
    ionosphere_tid_amplitude_tecu: float = Field(0.5, ge=0.0, le=10.0, description="MSTID, vertical TEC")
    ionosphere_tid_wavelength_m: float = Field(200e3, ge=10e3, le=3e6)
    ionosphere_tid_speed_mps: float = Field(150.0, gt=0.0, le=2000.0)
    # GNSS: the truth troposphere at the antenna's height, with a horizontal gradient (M-74, M-75)
    troposphere_altitude: bool = False
    troposphere_temperature_offset_k: float = Field(10.0, ge=-40.0, le=40.0, description="column minus ISA")
    troposphere_pressure_sigma_hpa: float = Field(5.0, ge=0.0, le=50.0, description="surface, drawn")
    troposphere_wet_sigma: float = Field(0.3, ge=0.0, le=2.0, description="relative, surface wet delay, drawn")
    troposphere_wet_scale_height_m: float = Field(2000.0, ge=500.0, le=5000.0)
    troposphere_gradient_sigma_m: float = Field(0.001, ge=0.0, le=0.05, description="per component, at the surface")
    # GNSS: the satellite clocks' short-term instability, white frequency noise (M-76)
    gnss_sat_clock_short_term: bool = False
    gnss_sat_clock_adev_1s: float = Field(1e-12, ge=0.0, le=1e-9, description="Allan deviation at 1 s")
    # GNSS: the receiver oscillator's acceleration sensitivity, y = Gamma . f_b / g0 (M-86)-(M-87)
    gnss_oscillator_g_sensitivity: bool = False
    oscillator_g_sensitivity_per_g: float = Field(1e-9, ge=0.0, le=1e-7, description="|Gamma|, per g (a TCXO)")
    oscillator_g_axis_b: tuple[float, float, float] | None = Field(
        None, description="Gamma's direction in body axes; None: drawn uniform on the sphere per run")
    # airframe vibration at the (isolated) IMU mount: a broadband floor and engine lines, with coning and sculling
    vibration: bool = False
    vibration_floor_g2_per_hz: float = Field(1e-5, ge=0.0, le=1.0, description="linear acceleration PSD per axis")
    vibration_floor_low_hz: float = Field(20.0, gt=0.0, le=1000.0)
    vibration_floor_high_hz: float = Field(300.0, gt=0.0, le=1000.0, description="above 350 Hz the kernel takes more nodes")
    vibration_lines_hz: tuple[float, ...] = Field((160.0,), description="engine lines (turbofan N1)")
    vibration_lines_rms_g: tuple[float, ...] = Field((0.01,), description="RMS per axis of each line")
    vibration_rocking_radius_m: float = Field(0.3, gt=0.01, le=10.0, description="angular = linear / radius")
    # the accelerometers' vibration rectification (second-order, g^2 sensitivity), on the vibration's force
    imu_vibration_rectification: bool = False
    imu_vre_ug_per_g2: float = Field(20.0, ge=0.0, le=1000.0, description="1 sigma per axis")
    # structural flexure between the IMU and the antennas: a first bending mode and a thermal strain
    flexure: bool = False
    flexure_frequency_hz: float = Field(4.0, gt=0.1, le=50.0, description="first bending mode")
    flexure_damping: float = Field(0.03, gt=0.0, lt=1.0)
    flexure_floor_rms_m: float = Field(1e-4, ge=0.0, le=0.05, description="at the APC, body up, broadband")
    flexure_load_m_per_g: float = Field(5e-4, ge=0.0, le=0.05, description="quasi-static, per g of vertical load")
    flexure_gnss_ratio: float = Field(0.5, ge=-10.0, le=10.0, description="GNSS antenna's share of the mode")
    flexure_thermal_strain_sigma: float = Field(2.3e-4, ge=0.0, le=0.01, description="23 ppm/K x 10 K")
    flexure_thermal_tau_s: float = Field(1800.0, gt=1.0, le=1e6)

    @model_validator(mode="after")
    def _oscillator_axis(self):
        a = self.oscillator_g_axis_b
        if a is not None and (not all(math.isfinite(v) for v in a) or math.hypot(*a) == 0.0):
            raise ValueError(f"world.oscillator_g_axis_b must be 3 finite values, not all zero, or None, got {a!r}")
        return self

    @model_validator(mode="after")
    def _vibration_band(self):
        if self.vibration_floor_low_hz >= self.vibration_floor_high_hz:
            raise ValueError(f"vibration_floor_low_hz = {self.vibration_floor_low_hz!r} must be below "
                             f"vibration_floor_high_hz = {self.vibration_floor_high_hz!r}")
        if len(self.vibration_lines_hz) != len(self.vibration_lines_rms_g):
            raise ValueError(f"vibration_lines_hz ({len(self.vibration_lines_hz)}) and vibration_lines_rms_g "
                             f"({len(self.vibration_lines_rms_g)}) need the same length")
        if any(not (0.0 < f <= 1000.0) for f in self.vibration_lines_hz) or any(
                not (0.0 <= a <= 10.0) for a in self.vibration_lines_rms_g):
            raise ValueError("vibration_lines_hz must lie in (0, 1000] Hz and vibration_lines_rms_g in [0, 10] g")
        return self


#: the switches of :class:`WorldConfig`, one per error source, in the order of docs/world.md
WORLD_SOURCES: tuple[str, ...] = tuple(k for k, f in WorldConfig.model_fields.items() if f.annotation is bool)


class Scenario(_Section):
    name: str
    description: str = ""
    seed: int = Field(20130201, ge=0)
    flight: FlightConfig = FlightConfig()
    sessions: SessionsConfig = SessionsConfig()
    geometry: GeometryConfig = GeometryConfig()
    imu: ImuConfig = ImuConfig()
    handover: HandoverConfig = HandoverConfig()
    radar: RadarConfig = RadarConfig()
    correction: CorrectionConfig = CorrectionConfig()
    gnss: GnssConfig = GnssConfig()
    jammer: JammerSettings = JammerSettings()
    altimeter: AltimeterSettings = AltimeterSettings()
    main_filter: MainFilterSettings = MainFilterSettings()
    world: WorldConfig = WorldConfig()
    sar: SarConfig = SarConfig()

    @model_validator(mode="after")
    def _carrier_needs_gnss(self):
        if self.correction.carrier_phase and self.handover.source != "main_filter":
            raise ValueError("correction.carrier_phase = true needs handover.source = 'main_filter' (the GNSS receiver "
                             "is simulated with the main filter)")
        return self

    @field_validator("name")
    @classmethod
    def _name(cls, v: str) -> str:
        if not v or any(c in v for c in "/\\"):
            raise ValueError("a non-empty name without slashes")
        return v


def builtin_names() -> list[str]:
    return sorted(p.name[:-5] for p in resources.files("micronav.scenarios").iterdir() if p.name.endswith(".toml"))


def _builtin_text(name: str) -> str:
    return (resources.files("micronav.scenarios") / f"{name}.toml").read_text()


def _format_error(source: str, err: ValidationError) -> str:
    e = err.errors()[0]
    names = [str(p) for p in e["loc"] if not isinstance(p, int)]
    key = ".".join(names) or "(top level)"
    value = e.get("input")
    msg = e["msg"]
    if e["type"] == "extra_forbidden":
        msg = "unknown key"
    elif len(names) < len(e["loc"]):  # an item of a fixed-length list (a 3-vector)
        msg = f"expected a list of 3 numbers ({msg.lower()} for item {e['loc'][-1]})"
        value = None
    vtxt = "" if isinstance(value, dict) or value is None else f" = {value!r}"
    more = f" (and {len(err.errors()) - 1} more)" if len(err.errors()) > 1 else ""
    return f"scenario {source}: key '{key}'{vtxt}: {msg}{more}"


def _parse_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    """Apply ``key.path=value`` overrides (value in TOML syntax, bare words as strings)."""
    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in data.items()}
    for item in overrides:
        if "=" not in item:
            raise ScenarioError(f"--set {item!r}: expected key=value, e.g. radar.sigma_mps=0.002")
        key, text = item.split("=", 1)
        parts = key.strip().split(".")
        node = data
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ScenarioError(f"--set {item!r}: '{p}' is not a section")
        node[parts[-1]] = _parse_value(text.strip())
    return data


def load(source: str | Path, overrides: list[str] | None = None) -> Scenario:
    """A built-in name or a TOML file path -> validated :class:`Scenario`.

    Raises :class:`ScenarioError` with a one-line message naming the key on any problem.
    """
    src = str(source)
    if src in builtin_names():
        text, label = _builtin_text(src), f"'{src}'"
    else:
        path = Path(src)
        if not path.is_file():
            raise ScenarioError(
                f"scenario '{src}': neither a built-in ({', '.join(builtin_names())}) nor a file"
            )
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise ScenarioError(f"scenario file {src}: cannot be read: {exc}") from None
        label = f"file {src}"
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"scenario {label}: not valid TOML: {exc}") from None
    data = apply_overrides(data, overrides or [])
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(_format_error(label, exc)) from None


def to_toml(scn: Scenario) -> str:
    """The resolved scenario as TOML in engineering units (``micronav show``)."""
    d = scn.model_dump()
    lines = [f"name = {_toml(d.pop('name'))}", f"description = {_toml(d.pop('description'))}",
             f"seed = {d.pop('seed')}"]
    for section, body in d.items():
        lines.append("")
        lines.append(f"[{section}]")
        for k, v in body.items():
            if v is None:
                lines.append(f"# {k} = (not set)")
            elif isinstance(v, dict):
                inner = ", ".join(f"{_toml(kk)} = {_toml(vv)}" for kk, vv in v.items())
                lines.append(f"{k} = {{ {inner} }}")
            else:
                lines.append(f"{k} = {_toml(v)}")
    return "\n".join(lines) + "\n"


def _toml(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return repr(v)


# Conversions to SI, once (used by the pipeline).
def si_flight(f: FlightConfig) -> dict:
    return dict(lat=f.lat_deg * units.DEG, lon=f.lon_deg * units.DEG, h=f.h_m, speed=f.speed_mps,
                heading=f.heading_deg * units.DEG, duration=f.duration_s, leg=f.leg_s,
                bank=f.turn_bank_deg * units.DEG, aoa=f.angle_of_attack_deg * units.DEG)


def build_imu_spec(cfg: ImuConfig) -> ImuSpec:
    """The IMU datasheet of a scenario's ``[imu]`` section: the preset with the engineering
    overrides applied, at the section's rate."""
    spec = spec_from_engineering(dict(cfg.overrides), base=cfg.preset) if cfg.overrides else imu_preset(cfg.preset)
    if cfg.rate_hz != spec.rate_hz:
        spec = dataclasses.replace(spec, rate_hz=cfg.rate_hz)
    return spec


IMU_OVERRIDES = "imu.overrides."


def _split_imu_override(key: str) -> str | None:
    """``imu.overrides.accel.bias_instability_g`` or ``imu.overrides."accel.bias_instability_g"``
    -> ``accel.bias_instability_g``; None for other keys."""
    k = key.strip()
    if not k.startswith(IMU_OVERRIDES):
        return None
    rest = k[len(IMU_OVERRIDES):].strip()
    if len(rest) >= 2 and rest[0] == rest[-1] and rest[0] in "\"'":
        rest = rest[1:-1]
    return rest


def resolve_scenario(source: str | Path, sets: Iterable[str] = (), seed: int | None = None) -> Scenario:
    """``load(source, sets)`` where a key ``imu.overrides.<engineering key>`` (dotted,
    optionally quoted) sets one entry of the ``imu.overrides`` dict (``apply_overrides``
    would split it into nested tables); ``seed`` overrides the scenario's seed.

    Raises :class:`ScenarioError` naming the key.
    """
    plain, eng = [], {}
    for item in sets:
        if "=" not in item:
            raise ScenarioError(f"--set {item!r}: expected key=value, e.g. radar.sigma_mps=0.002")
        key, text = item.split("=", 1)
        name = _split_imu_override(key)
        if name is None:
            plain.append(item)
            continue
        if name not in ENGINEERING_KEYS:
            raise ScenarioError(
                f"--set {item!r}: key 'imu.overrides.{name}': unknown engineering key; expected one of "
                f"{', '.join(ENGINEERING_KEYS)}")
        try:
            value = float(text.strip())
        except ValueError:
            raise ScenarioError(f"--set {item!r}: key 'imu.overrides.{name}' = {text.strip()!r}: "
                                "expected a number") from None
        eng[name] = value
    if seed is not None:
        plain.append(f"seed={int(seed)}")
    scn = load(source, plain)
    if eng:
        data = scn.model_dump()
        data["imu"]["overrides"] = {**data["imu"]["overrides"], **eng}
        try:
            scn = Scenario.model_validate(data)
        except ValidationError as exc:
            raise ScenarioError(f"scenario {source}: imu.overrides: {exc}") from None
    try:
        build_imu_spec(scn.imu)
    except ValueError as exc:
        raise ScenarioError(f"scenario {source}: key 'imu.overrides': {exc}") from None
    return scn
