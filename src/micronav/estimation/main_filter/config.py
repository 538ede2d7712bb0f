"""Configuration of the main filter (:class:`MainFilterConfig`) and its prior covariance."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from micronav.core.sensor_spec import ImuSpec
from micronav.core.units import C_LIGHT, DEG, G0
from micronav.estimation.integrity import FdeConfig
from micronav.estimation.main_filter.state import LAYOUT
from micronav.estimation.measurements.pseudorange import MIN_SCALING_ELEVATION



def _inv_tau(tau: float) -> float:
    return 0.0 if math.isinf(tau) else 1.0 / tau


def _gm_psd(sigma: float, tau: float) -> float:
    return 0.0 if math.isinf(tau) else 2.0 * sigma**2 / tau


@dataclass(frozen=True)
class MainFilterConfig:
    """Parameters of the main filter, SI.

    IMU model (from the shared :class:`~micronav.core.sensor_spec.ImuSpec`, see
    :meth:`from_imu_spec`): ``accel_vrw_mps_rts`` (m/s/sqrt(s)) and ``gyro_arw_rad_rts`` (rad/sqrt(s)) white
    noise densities; ``accel_gm_sigma_mps2`` (m/s^2), ``gyro_gm_sigma_radps`` (rad/s) the stationary
    1-sigma of the Gauss-Markov bias states and ``accel_gm_tau_s``, ``gyro_gm_tau_s`` (s) their
    correlation times (``inf``: random constants). The bias prior is the stationary sigma.
    ``bias_decay``: whether the bias states decay as those Gauss-Markov processes (True, the
    paper's model) or are random walks driven by the same noise density ``2 sigma^2 / tau``
    (False, the default). The default is what the bias is: its largest parts -- the turn-on
    bias, and in level flight scale factor and misalignment times gravity -- are constant over
    the flight, and a decaying state pulls its estimate of a constant toward zero between
    updates; the estimate then lags the truth (by 0.49 mm/s^2 in the vertical of ``paper-1h``,
    which drifted every session upward by +0.65 mm/s^2; docs/accuracy.md). The random walk keeps the
    Gauss-Markov's short-time growth, so the filter follows the instability as before.

    ``imu_per_step``: IMU increments per filter step (2 at 200 Hz -> 100 Hz).
    Receiver clock: ``clock_h0_s`` (s) and ``clock_h_2_per_s`` (1/s), the white-frequency and
    random-walk-frequency coefficients of the fractional-frequency PSD (default: a TCXO,
    Brown and Hwang's table); ``clock_bias_sigma0_m`` (m), ``clock_drift_sigma0_mps`` (m/s) the prior.
    Altimeter: ``alt_bias_sigma_m`` (m) and ``alt_bias_tau_s`` (s) of its Gauss-Markov bias.
    Levers (body axes, from the IMU point B, m): ``lever_gnss_b`` the GNSS antenna phase
    centre, ``lever_alt_b`` the altimeter antenna.
    Noise floors added in quadrature to the reported sigmas for unmodelled errors (multipath,
    residual ionosphere/troposphere, orbit/clock): ``pr_floor_m``, ``prr_floor_mps`` (scaled by
    1/sin(elevation) when ``floor_elevation_scaling``), ``alt_floor_m``.
    ``elevation_mask_rad``: satellites below are not used. ``gate_nsigma``: innovation gate in
    sigmas (``inf`` disables it). ``min_satellites``: fewer usable pseudoranges in an epoch and
    its GNSS measurements are skipped (coasting). ``use_pseudorange_rate``: process the rates;
    ``prr_clock_mean_rate``: their clock term is the mean clock rate over the last epoch
    (carrier-derived rates; needs every receiver epoch in the observations, NaN where nothing
    is tracked) rather than the instantaneous drift.

    Unmodelled scale-factor and misalignment errors (no states for them): ``accel_sf_misalign``
    and ``gyro_sf_misalign`` (dimensionless 1-sigma, e.g. sqrt(sf^2 + 2 mis^2)) add, in each
    filter step, white process noise of density ``(sigma |x|)^2 tau`` on velocity and attitude,
    ``x`` the kinematic acceleration (specific force plus gravity) or the body rate, ``tau =
    sf_misalign_tau_s`` (s): a constant error m acting over a manoeuvre of length T gives an error
    variance m^2 x^2 T^2, which this noise gives for T = tau. The noise lasts only while the
    input does (noise on the bias states instead would outlive the manoeuvre: an unobservable
    vertical gyro then keeps a large sigma for the rest of the flight). In steady level flight
    the accelerometers' part is a constant bias (see :meth:`from_imu_spec`).

    Per-channel pseudorange biases (the slowly varying errors the receiver does not correct:
    residual ionosphere, broadcast orbit and satellite clock, multipath, with correlation
    times from 30 s to 2 h, which white noise would average away): one first-order
    Gauss-Markov state per satellite, keyed by PRN, added when the satellite appears and
    removed ``range_bias_retention_s`` after it was last seen, in ``range_bias_slots`` slots
    after the 19 core states. Its stationary sigma at elevation el is
    ``sqrt(range_bias_sigma_m^2 + (range_bias_iono_m / sin(max(el, 10 deg)))^2)`` (m), its
    correlation time ``range_bias_tau_s``. ``range_bias_sigma_m = range_bias_iono_m = 0``
    (or ``range_bias_slots = 0``) turns them off. With them, ``pr_floor_m`` only covers
    the fast part (multipath of tens of seconds). ``pr_noise_corr_s``: correlation time of
    the receiver's code tracking noise (``1 / (4 B_n)`` of its DLL, s; 0: white): the
    receiver's variance is inflated by ``(1 + rho) / (1 - rho)``, ``rho = exp(-D / tau)``
    at the epoch interval D, the variance of white noise whose mean over many epochs
    matches the correlated one's.

    Delta range (:mod:`micronav.estimation.measurements.delta_range`, docs/model.md
    (M-80)–(M-82)): ``delta_range`` processes the epoch-to-epoch carrier phase of every channel
    whose carrier continues, in place of its pseudorange rate; ``delta_range_floor_m`` (m) the
    floor added in quadrature to its carrier noise for the unmodelled change of multipath and
    atmosphere over one epoch (scaled by 1/sin(elevation) when ``floor_elevation_scaling``;
    default 0.2 mm: a carrier multipath of ~1 mm at the zenith, ~5 mm low, with a correlation
    time of ~10 s, changes by ``sigma sqrt(2 D / tau)`` = 0.14–0.7 mm over D = 0.1 s).

    Integrity (:mod:`micronav.estimation.integrity`): ``fde`` the satellite fault detection
    and exclusion thresholds (:class:`~micronav.estimation.integrity.FdeConfig`, None: off);
    ``imu_gap_accel_mps2``, ``imu_gap_rate_radps`` the 1-sigma of the unknown change of
    specific force and body rate over IMU samples the filter had to hold (missing or
    non-finite), which widens the velocity and attitude covariance by ``(sigma T)^2`` for a
    gap of length T; ``reset_pos_sigma_m``, ``reset_vel_sigma_mps`` the covariance a
    ``gnss_reset`` widens position and velocity to.

    Inter-system biases (docs/model.md (M-77)-(M-79); only when the observations hold
    satellites of more than one system, PRN codes ``100 k + n`` of
    :data:`micronav.gnss.signals.SYSTEM_ORDER`): one state per system beyond the reference
    (the first of GRECJ present; GPS in practice), the receiver's delay of that system's
    signals against the reference clock, m. A random walk of density ``isb_rw_m_rts^2``
    (m^2/s; default 1 mm/sqrt(s), 6 cm over an hour: receivers' inter-system biases vary
    with temperature by centimetres to decimetres a day) from the first epoch's median
    residuals with prior 1-sigma ``isb_sigma0_m`` (default 30 m: receivers' GPS-Galileo and
    GPS-GLONASS biases are a few to ~100 ns). The rates carry no such term (the bias's
    drift is zero: the systems share the clock drift).
    """

    accel_vrw_mps_rts: float
    gyro_arw_rad_rts: float
    accel_gm_sigma_mps2: float
    accel_gm_tau_s: float
    gyro_gm_sigma_radps: float
    gyro_gm_tau_s: float
    imu_per_step: int = 2
    bias_decay: bool = False
    clock_h0_s: float = 2e-19
    clock_h_2_per_s: float = 2e-20
    clock_bias_sigma0_m: float = 30.0
    clock_drift_sigma0_mps: float = 1.0
    alt_bias_sigma_m: float = 5.0
    alt_bias_tau_s: float = 1800.0
    lever_gnss_b: tuple = (0.0, 0.0, 0.0)
    lever_alt_b: tuple = (0.0, 0.0, 0.0)
    pr_floor_m: float = 0.3
    prr_floor_mps: float = 0.02
    alt_floor_m: float = 0.5
    floor_elevation_scaling: bool = True
    elevation_mask_rad: float = 5.0 * DEG
    gate_nsigma: float = 5.0
    min_satellites: int = 1
    use_pseudorange_rate: bool = True
    prr_clock_mean_rate: bool = True
    accel_sf_misalign: float = 0.0
    gyro_sf_misalign: float = 0.0
    sf_misalign_tau_s: float = 30.0
    range_bias_sigma_m: float = 0.8
    range_bias_iono_m: float = 0.4
    range_bias_tau_s: float = 1800.0
    range_bias_slots: int = 12
    range_bias_retention_s: float = 300.0
    fde: FdeConfig | None = field(default_factory=FdeConfig)
    imu_gap_accel_mps2: float = 0.5
    imu_gap_rate_radps: float = 0.01
    reset_pos_sigma_m: float = 100.0
    reset_vel_sigma_mps: float = 10.0
    pr_noise_corr_s: float = 0.25
    isb_sigma0_m: float = 30.0
    isb_rw_m_rts: float = 1e-3
    delta_range: bool = False
    delta_range_floor_m: float = 2e-4

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            kind = _FIELD_KIND[f.name]
            if kind == "vector_m":
                a = np.asarray(v, dtype=float)
                if a.shape != (3,) or not np.all(np.isfinite(a)):
                    raise ValueError(f"MainFilterConfig.{f.name} must be 3 finite numbers (m), got {v!r}")
                object.__setattr__(self, f.name, tuple(float(x) for x in a))
            elif kind == "fde":
                if v is not None and not isinstance(v, FdeConfig):
                    raise ValueError(f"MainFilterConfig.fde must be an FdeConfig or None, got {v!r}")
            elif kind in ("count>=1", "count>=0"):
                lowest = 1 if kind == "count>=1" else 0
                if int(v) != v or v < lowest:
                    raise ValueError(f"MainFilterConfig.{f.name} must be an integer >= {lowest}, got {v!r}")
                object.__setattr__(self, f.name, int(v))
            elif kind == "flag":
                object.__setattr__(self, f.name, bool(v))
            elif kind == "positive":
                if not float(v) > 0.0:
                    raise ValueError(f"MainFilterConfig.{f.name} must be > 0 (inf allowed), got {v!r}")
                object.__setattr__(self, f.name, float(v))
            elif kind == "real":
                object.__setattr__(self, f.name, float(v))
            else:  # "sigma": a finite, non-negative magnitude
                if not (math.isfinite(float(v)) and float(v) >= 0.0):
                    raise ValueError(f"MainFilterConfig.{f.name} must be finite and >= 0, got {v!r}")
                object.__setattr__(self, f.name, float(v))

    @classmethod
    def from_imu_spec(cls, spec: ImuSpec, **overrides) -> "MainFilterConfig":
        """Config whose IMU model comes from the shared spec (style, practice 6).

        The white densities are the spec's VRW and ARW. Each bias state is one first-order
        Gauss-Markov process with the spec's correlation time whose stationary sigma holds the
        constant turn-on bias and the bias instability together,
        ``sigma = hypot(bias, bias_instability)``: the filter does not split them (it would
        take six more states), and a Gauss-Markov state with that sigma covers a constant of
        that size over times up to tau. Scale factors and misalignments have no states: in level
        flight (specific force 1 g along the body's up axis) they act on the accelerometers as
        a bias of 1-sigma ``g sqrt(sf^2 + 2 mis^2)`` and the g-sensitive drift on the gyros as
        one of ``g_sensitivity g``, which are added to the bias sigmas; in manoeuvres they enter
        through ``accel_sf_misalign`` and ``gyro_sf_misalign`` (see the class docstring).
        ``imu_per_step`` follows the spec's rate (100 Hz filter steps) unless overridden.
        """
        a, g = spec.accel, spec.gyro
        sfm_a = math.sqrt(a.scale_factor**2 + 2.0 * a.misalignment_rad**2)
        sfm_g = math.sqrt(g.scale_factor**2 + 2.0 * g.misalignment_rad**2)
        base = dict(
            accel_vrw_mps_rts=a.vrw_mps_rts,
            gyro_arw_rad_rts=g.arw_rad_rts,
            accel_gm_sigma_mps2=math.sqrt(a.bias_mps2**2 + a.bias_instability_mps2**2 + (G0 * sfm_a) ** 2),
            accel_gm_tau_s=a.bias_tau_s,
            gyro_gm_sigma_radps=math.sqrt(g.bias_radps**2 + g.bias_instability_radps**2 + (G0 * g.g_sensitivity_radps_per_mps2) ** 2),
            gyro_gm_tau_s=g.bias_tau_s,
            accel_sf_misalign=sfm_a,
            gyro_sf_misalign=sfm_g,
            imu_per_step=max(1, int(round(spec.rate_hz / 100.0))),
        )
        base.update(overrides)
        return cls(**base)

    # ------------------------------------------------------------------ derived model
    def process_noise_density(self) -> np.ndarray:
        """Diagonal (n,) of the continuous noise density G Qc G^T of :data:`LAYOUT` (the white
        accelerometer and gyro noise is isotropic, so rotating it into ECEF leaves it diagonal)."""
        L = LAYOUT
        q = np.zeros(L.n)
        q[L.vel] = self.accel_vrw_mps_rts**2
        q[L.att] = self.gyro_arw_rad_rts**2
        q[L.ba] = _gm_psd(self.accel_gm_sigma_mps2, self.accel_gm_tau_s)
        q[L.bg] = _gm_psd(self.gyro_gm_sigma_radps, self.gyro_gm_tau_s)
        q[L.clock_bias] = C_LIGHT**2 * self.clock_h0_s / 2.0
        q[L.clock_drift] = 2.0 * math.pi**2 * C_LIGHT**2 * self.clock_h_2_per_s
        q[L.alt_bias] = _gm_psd(self.alt_bias_sigma_m, self.alt_bias_tau_s)
        return q

    @property
    def range_bias_enabled(self) -> bool:
        """Whether the per-channel pseudorange-bias states are on."""
        return self.range_bias_slots > 0 and (self.range_bias_sigma_m > 0.0 or self.range_bias_iono_m > 0.0)

    def range_bias_sigma(self, elevation) -> np.ndarray:
        """Stationary 1-sigma (m) of a channel's pseudorange-bias state at ``elevation`` (rad;
        NaN: taken as 90 deg)."""
        el = np.asarray(elevation, dtype=float)
        scale = np.where(np.isfinite(el), 1.0 / np.sin(np.maximum(np.where(np.isfinite(el), el, 0.5 * np.pi),
                                                                    MIN_SCALING_ELEVATION)), 1.0)
        return np.sqrt(self.range_bias_sigma_m**2 + (self.range_bias_iono_m * scale) ** 2)

    def prior_sigma(self) -> np.ndarray:
        """Prior 1-sigma (n,) of the states beyond the nav errors (zeros for pos, vel, att)."""
        L = LAYOUT
        s = np.zeros(L.n)
        s[L.ba] = self.accel_gm_sigma_mps2
        s[L.bg] = self.gyro_gm_sigma_radps
        s[L.clock_bias] = self.clock_bias_sigma0_m
        s[L.clock_drift] = self.clock_drift_sigma0_mps
        s[L.clock_bias_prev] = self.clock_bias_sigma0_m
        s[L.alt_bias] = self.alt_bias_sigma_m
        return s




def initial_covariance(config: MainFilterConfig, P0) -> np.ndarray:
    """The full (n, n) prior from ``P0``: (9, 9) for (pos, vel, att) or (15, 15) for
    (pos, vel, att, ba, bg), the rest from the config's priors; or already (n, n)."""
    P0 = np.asarray(P0, dtype=float)
    n = LAYOUT.n
    if P0.shape == (n, n):
        P = P0.copy()
    elif P0.shape in ((9, 9), (15, 15)):
        P = np.diag(config.prior_sigma() ** 2)
        m = P0.shape[0]
        P[:m, :m] = P0
    else:
        raise ValueError(f"initial covariance must be (9, 9), (15, 15) or ({n}, {n}), got {P0.shape}")
    if not np.all(np.isfinite(P)) or np.any(np.diag(P) < 0.0):
        raise ValueError("initial covariance must be finite with a non-negative diagonal")
    return 0.5 * (P + P.T)


#: What each :class:`MainFilterConfig` field must be (checked in ``__post_init__``; a field
#: missing here fails at import): ``sigma`` finite and >= 0 (sigmas, densities, floors),
#: ``positive`` > 0 with ``inf`` allowed (correlation times, the gate), ``real`` any float,
#: ``count>=0``/``count>=1`` integers, ``flag`` booleans, ``vector_m`` three finite metres,
#: ``fde`` an :class:`~micronav.estimation.integrity.FdeConfig` or None.
_FIELD_KIND: dict[str, str] = {
    "accel_vrw_mps_rts": "sigma", "gyro_arw_rad_rts": "sigma",
    "accel_gm_sigma_mps2": "sigma", "accel_gm_tau_s": "positive",
    "gyro_gm_sigma_radps": "sigma", "gyro_gm_tau_s": "positive",
    "imu_per_step": "count>=1", "bias_decay": "flag",
    "clock_h0_s": "sigma", "clock_h_2_per_s": "sigma",
    "clock_bias_sigma0_m": "sigma", "clock_drift_sigma0_mps": "sigma",
    "alt_bias_sigma_m": "sigma", "alt_bias_tau_s": "positive",
    "lever_gnss_b": "vector_m", "lever_alt_b": "vector_m",
    "pr_floor_m": "sigma", "prr_floor_mps": "sigma", "alt_floor_m": "sigma",
    "floor_elevation_scaling": "flag", "elevation_mask_rad": "real", "gate_nsigma": "positive",
    "min_satellites": "count>=0", "use_pseudorange_rate": "flag", "prr_clock_mean_rate": "flag",
    "accel_sf_misalign": "sigma", "gyro_sf_misalign": "sigma", "sf_misalign_tau_s": "positive",
    "range_bias_sigma_m": "sigma", "range_bias_iono_m": "sigma", "range_bias_tau_s": "positive",
    "range_bias_slots": "count>=0", "range_bias_retention_s": "positive", "fde": "fde",
    "imu_gap_accel_mps2": "sigma", "imu_gap_rate_radps": "sigma",
    "reset_pos_sigma_m": "sigma", "reset_vel_sigma_mps": "sigma", "pr_noise_corr_s": "sigma",
    "isb_sigma0_m": "sigma", "isb_rw_m_rts": "sigma",
    "delta_range": "flag", "delta_range_floor_m": "sigma",
}
_missing = {f.name for f in fields(MainFilterConfig)} ^ set(_FIELD_KIND)
if _missing:  # a field added without saying what it must be
    raise TypeError(f"MainFilterConfig fields and _FIELD_KIND differ: {sorted(_missing)}")
