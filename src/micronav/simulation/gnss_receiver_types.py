"""The GNSS receiver simulation's configuration and outputs (docs/model.md §5).

:class:`GnssReceiverConfig` (the receiver and the truth-error parameters, SI), the outputs
:class:`GnssTruth`, :class:`GnssL2Observations` and :class:`GnssSimulation`, the link budget
:func:`cn0_nominal_dbhz` and the constants the simulation shares with its oracle. The
measurement equations and the error sources are described in
:mod:`micronav.simulation.gnss_receiver`, which runs the simulation and re-exports every
public name of this module.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from micronav.core.types import GnssObservations
from micronav.core.units import C_LIGHT, DEG
from micronav.simulation.gnss_errors import OSCILLATOR_PRESETS, OscillatorConfig
from micronav.simulation.jamming import CA_CHIP_RATE, AntennaPattern, TrackingConfig

__all__ = [
    "GnssReceiverConfig",
    "GnssTruth",
    "GnssL2Observations",
    "GnssSimulation",
    "cn0_nominal_dbhz",
    "DEFAULT_KLOBUCHAR_ALPHA",
    "DEFAULT_KLOBUCHAR_BETA",
]

#: Klobuchar coefficients used when the satellite source has none (NaN): the header of the
#: IGS broadcast file brdc1820.10n (2010-07-01), s and s/semicircle^n
DEFAULT_KLOBUCHAR_ALPHA = (0.4657e-08, 0.1490e-07, -0.5960e-07, -0.1192e-06)
DEFAULT_KLOBUCHAR_BETA = (0.8192e05, 0.8192e05, -0.6554e05, -0.5243e06)

_CHIP_M = C_LIGHT / CA_CHIP_RATE
#: thin-shell height of the ionospheric pierce point, m
_IONO_SHELL_M = 350e3
_R_EARTH_MEAN = 6371e3
#: node spacing of the satellite-state interpolation tables, s
_NODE_S = 1.0


@dataclass(frozen=True)
class GnssReceiverConfig:
    """Receiver and truth-error parameters, SI (docs/model.md §5; module docstring).

    Attributes
    ----------
    rate_hz : float
        Measurement rate, 1-20 Hz (default 10).
    elevation_mask_rad : float
        Elevation mask, rad (default 10 deg).
    n_channels : int
        Number of channels (default 12).
    dual_frequency : bool
        Also simulate L2 (L2C-like: 1.023 Mchip/s) (default False).
    signal_power_dbw : float
        Received L1 C/A power for a 0 dBic antenna, dBW (default -157; IS-GPS-200 minimum
        -158.5 dBW, typically 1-3 dB above).
    l2_power_offset_db : float
        L2 power relative to L1, dB (default -1.5; L2C minimum -160 dBW).
    noise_density_dbw_hz : float
        Thermal noise density N0 = k T_sys, dBW/Hz (default -204: T_sys ~ 290 K).
    implementation_loss_db : float
        Front-end and correlation losses, dB (default 2). Zenith C/N0 is then ~48 dB-Hz.
    antenna : AntennaPattern
        Gain versus elevation (default +3 dBic zenith, -5 dBic horizon).
    dll_bandwidth_hz, correlator_spacing_chips, integration_time_s : float
        DLL noise bandwidth (1 Hz, carrier-aided), early-late spacing (0.5 chip) and
        predetection integration (20 ms).
    pll_bandwidth_hz : float
        Third-order Costas PLL noise bandwidth (15 Hz).
    fll_bandwidth_hz, fll_integration_time_s : float
        FLL used when the carrier phase is lost (2 Hz, 10 ms).
    pll_other_jitter_rad : float
        Oscillator (Allan) and vibration phase jitter of the PLL, rad (2 deg).
    tracking : TrackingConfig
        Mode thresholds and reacquisition delays.
    oscillator : OscillatorConfig
        Receiver oscillator (default preset ``tcxo``).
    clock_bias0_sigma_s, clock_drift0_sigma : float
        1-sigma of the initial clock bias (1e-4 s) and frequency offset (1e-7).
    orbit_error_rac_m : tuple of 3 floats
        RMS broadcast orbit error, radial / along / cross, m (0.3, 0.8, 0.5).
    orbit_error_tau_s : float
        Its correlation time (7200 s).
    sat_clock_error_s, sat_clock_error_tau_s : float
        RMS broadcast clock error (1.5 ns) and correlation time (3600 s).
    iono_residual, iono_length_m, iono_tau_s : float
        Relative RMS of the Klobuchar residual (0.3), its correlation length (1000 km) and
        time (7200 s).
    klobuchar_alpha, klobuchar_beta : tuple of 4 floats
        Used when the satellite source gives NaN coefficients.
    tropo_residual_m, tropo_length_m, tropo_tau_s, tropo_scale_height_m : float
        Zenith residual RMS at sea level (0.03 m), correlation length (100 km), time
        (3600 s) and height scale (3000 m).
    shapiro : bool
        Include the Shapiro delay in the truth (True).
    multipath_code_floor_m, multipath_code_amp_m : float
        Code multipath sigma ``floor + amp exp(-el / el0)`` (0.05 m, 0.5 m).
    multipath_carrier_floor_m, multipath_carrier_amp_m : float
        Carrier multipath sigma (0.5 mm, 5 mm).
    multipath_el0_rad, multipath_tau_s : float
        Elevation scale (15 deg) and correlation time (30 s).
    slip_rate_hz : float
        Random cycle-slip rate per tracked channel (1e-4 /s).
    forced_slip_scale : float
        Multiplier of the Costas-loop slip hazard ``1 / T_slip(sigma)`` (10: the first-order
        loop formula is optimistic for the third-order loops receivers use; the factor is an
        engineering allowance, not a cited value). Near 26 dB-Hz it gives a slip every
        ~1000 s per channel, at 45 dB-Hz none.
    """

    rate_hz: float = 10.0
    elevation_mask_rad: float = 10.0 * DEG
    n_channels: int = 12
    dual_frequency: bool = False
    signal_power_dbw: float = -157.0
    l2_power_offset_db: float = -1.5
    noise_density_dbw_hz: float = -204.0
    implementation_loss_db: float = 2.0
    antenna: AntennaPattern = field(default_factory=AntennaPattern)
    dll_bandwidth_hz: float = 1.0
    correlator_spacing_chips: float = 0.5
    integration_time_s: float = 0.02
    pll_bandwidth_hz: float = 15.0
    fll_bandwidth_hz: float = 2.0
    fll_integration_time_s: float = 0.01
    pll_other_jitter_rad: float = 2.0 * DEG
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    oscillator: OscillatorConfig = OSCILLATOR_PRESETS["tcxo"]
    clock_bias0_sigma_s: float = 1e-4
    clock_drift0_sigma: float = 1e-7
    orbit_error_rac_m: tuple[float, float, float] = (0.3, 0.8, 0.5)
    orbit_error_tau_s: float = 7200.0
    sat_clock_error_s: float = 1.5e-9
    sat_clock_error_tau_s: float = 3600.0
    iono_residual: float = 0.3
    iono_length_m: float = 1.0e6
    iono_tau_s: float = 7200.0
    klobuchar_alpha: tuple[float, float, float, float] = DEFAULT_KLOBUCHAR_ALPHA
    klobuchar_beta: tuple[float, float, float, float] = DEFAULT_KLOBUCHAR_BETA
    tropo_residual_m: float = 0.03
    tropo_length_m: float = 100e3
    tropo_tau_s: float = 3600.0
    tropo_scale_height_m: float = 3000.0
    shapiro: bool = True
    multipath_code_floor_m: float = 0.05
    multipath_code_amp_m: float = 0.5
    multipath_carrier_floor_m: float = 0.5e-3
    multipath_carrier_amp_m: float = 5e-3
    multipath_el0_rad: float = 15.0 * DEG
    multipath_tau_s: float = 30.0
    slip_rate_hz: float = 1e-4
    forced_slip_scale: float = 10.0

    def __post_init__(self) -> None:
        if not 1.0 <= self.rate_hz <= 20.0:
            raise ValueError(f"gnss.rate_hz must be within 1-20 Hz (docs/model.md §5), got {self.rate_hz!r}")
        if not 0.0 <= self.elevation_mask_rad < 0.5 * math.pi:
            raise ValueError(f"gnss.elevation_mask_rad must be in [0, pi/2), got {self.elevation_mask_rad!r}")
        if int(self.n_channels) != self.n_channels or self.n_channels < 1:
            raise ValueError(f"gnss.n_channels must be a positive integer, got {self.n_channels!r}")
        if not 0.0 < self.correlator_spacing_chips <= 1.0:
            raise ValueError(f"gnss.correlator_spacing_chips must be in (0, 1], got {self.correlator_spacing_chips!r}")
        positive = (
            "dll_bandwidth_hz", "integration_time_s", "pll_bandwidth_hz", "fll_bandwidth_hz",
            "fll_integration_time_s", "orbit_error_tau_s", "sat_clock_error_tau_s", "iono_length_m",
            "iono_tau_s", "tropo_length_m", "tropo_tau_s", "tropo_scale_height_m", "multipath_el0_rad",
        )
        for key in positive:
            v = getattr(self, key)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"gnss.{key} must be finite and > 0, got {v!r}")
        nonneg = (
            "pll_other_jitter_rad", "clock_bias0_sigma_s", "clock_drift0_sigma", "sat_clock_error_s",
            "iono_residual", "tropo_residual_m", "multipath_code_floor_m", "multipath_code_amp_m",
            "multipath_carrier_floor_m", "multipath_carrier_amp_m", "multipath_tau_s", "slip_rate_hz",
            "forced_slip_scale",
        )
        for key in nonneg:
            v = getattr(self, key)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"gnss.{key} must be finite and >= 0, got {v!r}")
        rac = tuple(float(v) for v in self.orbit_error_rac_m)
        if len(rac) != 3 or any(not (math.isfinite(v) and v >= 0.0) for v in rac):
            raise ValueError(
                f"gnss.orbit_error_rac_m must be 3 sigmas >= 0 (radial, along, cross), got {self.orbit_error_rac_m!r}"
            )
        object.__setattr__(self, "orbit_error_rac_m", rac)
        for key in ("klobuchar_alpha", "klobuchar_beta"):
            v = tuple(float(x) for x in getattr(self, key))
            if len(v) != 4:
                raise ValueError(f"gnss.{key} must hold 4 coefficients, got {getattr(self, key)!r}")
            object.__setattr__(self, key, v)


@dataclass(frozen=True)
class GnssTruth:
    """Truth components behind the observations (same (M, S) layout, L1, metres unless said).

    ``range_m`` geometric range (true satellite, light time, Earth rotation);
    ``range_rate_mps`` its exact derivative; ``sat_pos_e``, ``sat_vel_e`` true satellite
    state (receive-time ECEF); ``sat_clk_s`` true satellite clock of the L1 user, s;
    ``rcv_clock_bias_s`` (M,), ``rcv_clock_drift`` (M,) receiver clock bias and smooth
    frequency; ``iono_m`` true L1 code delay; ``tropo_m``; ``shapiro_m``;
    ``multipath_code_m``, ``multipath_carrier_m``; ``noise_code_m``, ``noise_carrier_m``
    (thermal, carrier in metres), ``noise_rate_mps``; ``ambiguity_cyc``; ``channel_mode``
    (M, S) per-channel mode; ``cn0_dbhz`` the effective C/N0 (also where the receiver reports
    none, mode 2); ``cn0_clear_dbhz`` C/N0 without jamming; ``js_db`` J/S
    (-inf without a jammer); ``slip`` (M, S) bool, a cycle slip at this epoch.
    """

    t: np.ndarray
    prn: np.ndarray
    range_m: np.ndarray
    range_rate_mps: np.ndarray
    sat_pos_e: np.ndarray
    sat_vel_e: np.ndarray
    sat_clk_s: np.ndarray
    rcv_clock_bias_s: np.ndarray
    rcv_clock_drift: np.ndarray
    iono_m: np.ndarray
    tropo_m: np.ndarray
    shapiro_m: np.ndarray
    multipath_code_m: np.ndarray
    multipath_carrier_m: np.ndarray
    noise_code_m: np.ndarray
    noise_carrier_m: np.ndarray
    noise_rate_mps: np.ndarray
    ambiguity_cyc: np.ndarray
    channel_mode: np.ndarray
    cn0_dbhz: np.ndarray
    cn0_clear_dbhz: np.ndarray
    js_db: np.ndarray
    slip: np.ndarray


@dataclass(frozen=True)
class GnssL2Observations:
    """L2 measurements on the channels of the L1 observations (same (M, S) layout).

    As the L1 fields of :class:`~micronav.core.types.GnssObservations`; ``tgd_s`` the
    broadcast group delay (the L2 user's satellite clock is ``sat_clk_s + TGD - (f1/f2)^2 TGD``
    in terms of the L1 user's ``sat_clk_s``), ``channel_mode`` the L2 channel's tracking mode.
    """

    pseudorange_m: np.ndarray
    pseudorange_rate_mps: np.ndarray
    carrier_phase_cyc: np.ndarray
    cn0_dbhz: np.ndarray
    sigma_pr_m: np.ndarray
    sigma_prr_mps: np.ndarray
    lock_count: np.ndarray
    channel_mode: np.ndarray
    tgd_s: np.ndarray


@dataclass(frozen=True)
class GnssSimulation:
    """Output of :func:`simulate_gnss_with_truth`: observations, truth, L2 (or None);
    ``half_cycle`` (M, S) bool the receiver's L1 half-cycle flag (RINEX LLI bit 1), only with
    the undetected and half-cycle slips of :mod:`micronav.simulation.gnss_antenna` (else None)."""

    obs: GnssObservations
    truth: GnssTruth
    l2: GnssL2Observations | None
    half_cycle: np.ndarray | None = None


def cn0_nominal_dbhz(elevation, config: GnssReceiverConfig, power_offset_db: float = 0.0):
    """Clear-sky C/N0 (dB-Hz): ``P + G(el) - N0 - L`` (the link budget of the config)."""
    return (
        config.signal_power_dbw
        + power_offset_db
        + config.antenna.gain_db(elevation)
        - config.noise_density_dbw_hz
        - config.implementation_loss_db
    )
