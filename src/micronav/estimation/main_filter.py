"""The main algorithm: a tightly coupled IMU/GNSS/altimeter error-state EKF (spec section 5, Fig. 2).

One "integral" extended Kalman filter at 100 Hz mechanises the IMU point B in ECEF with the
strapdown of eq. (2)-(4) (:func:`micronav.estimation.strapdown.integrate`, the frame
``EarthFixedFrame.ecef()``), driven by the bias-compensated IMU increments (``imu_per_step``
increments per filter step: two at 200 Hz), and corrects it at every GNSS epoch by m + 1
sequential scalar updates: the m pseudoranges and pseudorange rates of all visible
satellites, then the radar altimeter. It also calibrates the IMU's systematic errors.

State (estimated minus true, :data:`LAYOUT`, 19 core states)::

    pos (3)  ECEF position of B, m          vel (3)  Earth-relative velocity, ECEF axes, m/s
    att (3)  phi, C_hat_e_b = (I - [phi x]) C_e_b, rad (ECEF axes)
    ba (3)   accelerometer bias, body, m/s^2  bg (3)  gyro bias, body, rad/s
    clock_bias (1) receiver clock, m          clock_drift (1) m/s
    clock_bias_prev (1) the clock bias at the previous GNSS epoch (a delayed copy), m
    alt_bias (1) altimeter systematic error, m

followed by ``range_bias_slots`` per-channel pseudorange-bias states (m, keyed by PRN: a
slot is taken when a satellite appears and freed ``range_bias_retention_s`` after it was
last tracked), each a first-order Gauss-Markov process with an elevation-dependent sigma:
the slowly varying range errors the receiver does not correct (residual ionosphere,
broadcast orbit and satellite clock, multipath; correlation times of 30 s to 2 h), which as
white noise would be averaged away and make the position over-confident
(docs/robustness.md). The outputs (``sigma``, ``handover_P``) are of the 19 core states;
``range_bias_m`` holds the bias estimates.

Continuous error model (extends :func:`micronav.estimation.error_model.system_matrices`;
here the bias states are the *estimated-minus-true* bias, so their couplings change sign
relative to that module's residual sensor errors)::

    d dpos = dvel
    d dvel = Gamma dpos - 2 [U x] dvel + [f_e x] phi - C_e_b dba + C_e_b w_a
    d phi  = -[U x] phi + C_e_b dbg - C_e_b w_g
    d dba  = -dba / tau_a + w_ba      (first-order Gauss-Markov, E[w w] = 2 sigma_a^2 / tau_a)
    d dbg  = -dbg / tau_g + w_bg
    d dclk = ddrift + w_b,   d ddrift = w_d      (S_b = c^2 h0 / 2, S_d = 2 pi^2 c^2 h_-2)
    d dalt = -dalt / tau_alt + w_alt
    d dclk_prev = 0                   (set to dclk at every GNSS epoch, with its row of P)
    d db_s = -db_s / tau_b + w_s      (range bias of satellite s, E[w w] = 2 sigma_b(el)^2 / tau_b)

The delayed clock state makes the pseudorange rate exact: a carrier-derived rate holds the
mean clock rate over the last epoch, (b_k - b_{k-1}) / D, not the instantaneous drift (see
:mod:`.measurements.pseudorange_rate`).

The nav state's bias estimates follow the same Gauss-Markov mean (they decay by
exp(-dt / tau)); the clock estimate integrates its drift. Unmodelled scale-factor and
misalignment errors add input-driven process noise to velocity and attitude
(:class:`MainFilterConfig`).

Discretisation (per filter step of dt = 10 ms): ``Phi_k = I + F_k dt + (F_k dt)^2 / 2`` with
F_k at the step (mean specific force over its increments, attitude at its middle). The
covariance is needed only at measurement (and handover) instants, so it is propagated once
per interval between them with the product of the step transitions ``Phi = Phi_K ... Phi_1``
(the exact composition of the discrete linear system: nothing is lost by not forming P at
the intermediate steps) and the process noise of the whole interval DT by the second-order
Taylor series of the Van Loan integral about the interval-mean F,
``Qd = Q DT + (F Q + Q F^T) DT^2 / 2 + F Q F^T DT^3 / 3``. The terms left out are of order
(|F| DT)^3 relative to Q DT (below 1e-3 for DT = 0.1 s, the largest entry of F being the unit
coupling of position to velocity), and it costs three 19 x 19 products instead of a 38 x 38
``expm`` per epoch (the exact :func:`~micronav.estimation.error_model.van_loan`).

Corrections: each scalar measurement (:mod:`.measurements.pseudorange` (plus the channel's
range bias, H = 1 on its slot), :mod:`.measurements.pseudorange_rate`,
:mod:`.measurements.altimeter`, all behind the ``Linearized`` contract) is gated by its
normalised innovation ``|nu| / sqrt(S) <= gate`` (rejections counted), then applied in Joseph
form (:func:`micronav.estimation.correction.scalar_update`; the compiled twin in
:mod:`micronav.estimation._kernels`). Before the pseudoranges of an epoch are used, the
satellite fault detection and exclusion of :mod:`micronav.estimation.integrity` runs on
their innovations (per-satellite CUSUM and range-bias tests, the epoch chi-square test with
exclusion of the worst satellite, quarantine and re-admission); a rate is discarded across a
cycle slip (a restarted lock count) or when its satellite is excluded. After the epoch's
updates the error estimate is fed back into the nav state (closed loop: position, velocity,
attitude through exp, biases, clock, range biases) and reset to zero. A NaN measurement is
absent; with fewer than ``min_satellites`` usable pseudoranges the epoch's GNSS measurements
are not used and the filter coasts on the IMU (and the altimeter).

Faulty input (issue 5): :func:`run_main_filter` repairs the IMU stream (gaps, duplicates,
NaN, time-tag jumps) and the receiver's time tags first, undoes a correction that would
leave a non-finite state, and records everything it did in ``MainFilterResult.events``
(:class:`~micronav.estimation.integrity.FilterEvents`; docs/robustness.md).

Speed: the per-epoch work (the rows of every measurement, the FDE, the sequential updates,
the feedback) and the covariance propagation are numba kernels
(:mod:`micronav.estimation._kernels`), each with a numpy reference twin that
``MainFilterConfig(use_numba=False)`` runs and the tests compare against. The loop over the
nodes itself runs compiled too (:mod:`micronav.estimation._loop_kernel`): it hands a node back
to the Python code of this module whenever the node needs it (an event to log, an FDE
decision, a new satellite's slot, the clock's initialisation, a gravity refresh, an
altimeter sample over a terrain that is not a :class:`~.terrain_grid.TerrainGrid`), and its
results are bit-identical to the Python loop's (``fused_loop=False``;
``tests/test_main_filter_fused.py``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, fields, replace
from typing import NamedTuple

import numpy as np

from micronav.core import earth
from micronav.core.rotations import rotvec_to_dcm, skew
from micronav.core.sensor_spec import ImuSpec
from micronav.core.types import GnssObservations, ImuSamples
from micronav.core.units import C_LIGHT, DEG, G0
from micronav.estimation import _kernels, _loop_kernel, strapdown
from micronav.estimation.integrity import (
    EventLog,
    FdeConfig,
    FilterEvents,
    SatelliteMonitor,
    chi2_threshold,
    gnss_epoch_order,
    sanitize_imu,
)
from micronav.estimation.layout import MICRONAV15, StateLayout
from micronav.estimation.measurements.altimeter import AltimeterContext, AltimeterModel
from micronav.estimation.measurements.pseudorange import MIN_SCALING_ELEVATION, PseudorangeModel
from micronav.estimation.measurements.pseudorange_rate import PseudorangeRateModel
from micronav.estimation.terrain_grid import TerrainGrid

#: The main filter's error state (estimated minus true), see the module docstring.
LAYOUT = StateLayout(
    (
        ("pos", 3),
        ("vel", 3),
        ("att", 3),
        ("ba", 3),
        ("bg", 3),
        ("clock_bias", 1),
        ("clock_drift", 1),
        ("clock_bias_prev", 1),
        ("alt_bias", 1),
    )
)

_ECEF = strapdown.EarthFixedFrame.ecef()
#: the nav-error part of the state: (pos, vel, att)
_NAV9 = slice(LAYOUT.pos.start, LAYOUT.att.stop)
#: the 15 states shared with MICRONAV15 (same order: pos, vel, att, ba, bg)
_NAV15 = slice(LAYOUT.pos.start, LAYOUT.bg.stop)
#: largest |measurement time - filter time| that the linear extrapolation of the context covers
_MAX_TIME_OFFSET_S = 0.1
#: the gravity gradient is re-evaluated after the position moved this far (its relative change
#: is 3 dr / r ~ 2e-3)
_GRADIENT_REFRESH_M = 5000.0
#: number of core states (the range-bias slots follow)
L_N = LAYOUT.n



def _inv_tau(tau: float) -> float:
    return 0.0 if math.isinf(tau) else 1.0 / tau


def _gm_psd(sigma: float, tau: float) -> float:
    return 0.0 if math.isinf(tau) else 2.0 * sigma**2 / tau


@dataclass(frozen=True)
class MainFilterConfig:
    """Parameters of the main filter, SI.

    IMU model (from the shared :class:`~micronav.core.sensor_spec.ImuSpec`, see
    :meth:`from_imu_spec`): ``accel_vrw`` (m/s/sqrt(s)) and ``gyro_arw`` (rad/sqrt(s)) white
    noise densities; ``accel_gm_sigma`` (m/s^2), ``gyro_gm_sigma`` (rad/s) the stationary
    1-sigma of the Gauss-Markov bias states and ``accel_gm_tau``, ``gyro_gm_tau`` (s) their
    correlation times (``inf``: random constants). The bias prior is the stationary sigma.

    ``imu_per_step``: IMU increments per filter step (2 at 200 Hz -> 100 Hz).
    Receiver clock: ``clock_h0`` (s) and ``clock_h_2`` (1/s), the white-frequency and
    random-walk-frequency coefficients of the fractional-frequency PSD (default: a TCXO,
    Brown and Hwang's table); ``clock_bias_sigma0`` (m), ``clock_drift_sigma0`` (m/s) the prior.
    Altimeter: ``alt_bias_sigma`` (m) and ``alt_bias_tau`` (s) of its Gauss-Markov bias.
    Levers (body axes, from the IMU point B, m): ``lever_gnss_b`` the GNSS antenna phase
    centre, ``lever_alt_b`` the altimeter antenna.
    Noise floors added in quadrature to the reported sigmas for unmodelled errors (multipath,
    residual ionosphere/troposphere, orbit/clock): ``pr_floor_m``, ``prr_floor_mps`` (scaled by
    1/sin(elevation) when ``floor_elevation_scaling``), ``alt_floor_m``.
    ``elevation_mask_rad``: satellites below are not used. ``gate_sigma``: innovation gate in
    sigmas (``inf`` disables it). ``min_satellites``: fewer usable pseudoranges in an epoch and
    its GNSS measurements are skipped (coasting). ``use_pseudorange_rate``: process the rates;
    ``prr_clock_mean_rate``: their clock term is the mean clock rate over the last epoch
    (carrier-derived rates; needs every receiver epoch in the observations, NaN where nothing
    is tracked) rather than the instantaneous drift.

    Unmodelled scale-factor and misalignment errors (no states for them): ``accel_sf_misalign``
    and ``gyro_sf_misalign`` (dimensionless 1-sigma, e.g. sqrt(sf^2 + 2 mis^2)) add, in each
    filter step, white process noise of density ``(sigma |x|)^2 tau`` on velocity and attitude,
    ``x`` the kinematic acceleration (specific force plus gravity) or the body rate, ``tau =
    sf_misalign_tau`` (s): a constant error m acting over a manoeuvre of length T gives an error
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

    Integrity (:mod:`micronav.estimation.integrity`): ``fde`` the satellite fault detection
    and exclusion thresholds (:class:`~micronav.estimation.integrity.FdeConfig`, None: off);
    ``imu_gap_accel_mps2``, ``imu_gap_rate_radps`` the 1-sigma of the unknown change of
    specific force and body rate over IMU samples the filter had to hold (missing or
    non-finite), which widens the velocity and attitude covariance by ``(sigma T)^2`` for a
    gap of length T; ``reset_pos_sigma_m``, ``reset_vel_sigma_mps`` the covariance a
    ``gnss_reset`` widens position and velocity to. ``use_numba``: the compiled kernels of
    :mod:`micronav.estimation._kernels` (False: their numpy references, for tests);
    ``fused_loop``: with ``use_numba``, :func:`run_main_filter` walks its nodes in the
    compiled loop of :mod:`micronav.estimation._loop_kernel` (bit-identical to the per-node
    Python loop, which False selects).
    """

    accel_vrw: float
    gyro_arw: float
    accel_gm_sigma: float
    accel_gm_tau: float
    gyro_gm_sigma: float
    gyro_gm_tau: float
    imu_per_step: int = 2
    clock_h0: float = 2e-19
    clock_h_2: float = 2e-20
    clock_bias_sigma0: float = 30.0
    clock_drift_sigma0: float = 1.0
    alt_bias_sigma: float = 5.0
    alt_bias_tau: float = 1800.0
    lever_gnss_b: tuple = (0.0, 0.0, 0.0)
    lever_alt_b: tuple = (0.0, 0.0, 0.0)
    pr_floor_m: float = 0.3
    prr_floor_mps: float = 0.02
    alt_floor_m: float = 0.5
    floor_elevation_scaling: bool = True
    elevation_mask_rad: float = 5.0 * DEG
    gate_sigma: float = 5.0
    min_satellites: int = 1
    use_pseudorange_rate: bool = True
    prr_clock_mean_rate: bool = True
    accel_sf_misalign: float = 0.0
    gyro_sf_misalign: float = 0.0
    sf_misalign_tau: float = 30.0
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
    use_numba: bool = True
    fused_loop: bool = True

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name.startswith("lever_"):
                a = np.asarray(v, dtype=float)
                if a.shape != (3,) or not np.all(np.isfinite(a)):
                    raise ValueError(f"MainFilterConfig.{f.name} must be 3 finite numbers (m), got {v!r}")
                object.__setattr__(self, f.name, tuple(float(x) for x in a))
            elif f.name == "fde":
                if v is not None and not isinstance(v, FdeConfig):
                    raise ValueError(f"MainFilterConfig.fde must be an FdeConfig or None, got {v!r}")
            elif f.name in ("imu_per_step", "min_satellites", "range_bias_slots"):
                lowest = 1 if f.name == "imu_per_step" else 0
                if int(v) != v or v < lowest:
                    raise ValueError(f"MainFilterConfig.{f.name} must be an integer >= {lowest}, got {v!r}")
                object.__setattr__(self, f.name, int(v))
            elif f.name in ("floor_elevation_scaling", "use_pseudorange_rate", "prr_clock_mean_rate", "use_numba",
                            "fused_loop"):
                object.__setattr__(self, f.name, bool(v))
            elif f.name.endswith("_tau") or f.name in ("gate_sigma", "range_bias_tau_s", "range_bias_retention_s"):
                if not float(v) > 0.0:
                    raise ValueError(f"MainFilterConfig.{f.name} must be > 0 (inf allowed), got {v!r}")
                object.__setattr__(self, f.name, float(v))
            elif f.name == "elevation_mask_rad":
                object.__setattr__(self, f.name, float(v))
            else:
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
        sfm_a = math.sqrt(a.scale_factor**2 + 2.0 * a.misalignment**2)
        sfm_g = math.sqrt(g.scale_factor**2 + 2.0 * g.misalignment**2)
        base = dict(
            accel_vrw=a.vrw,
            gyro_arw=g.arw,
            accel_gm_sigma=math.sqrt(a.bias**2 + a.bias_instability**2 + (G0 * sfm_a) ** 2),
            accel_gm_tau=a.bias_tau,
            gyro_gm_sigma=math.sqrt(g.bias**2 + g.bias_instability**2 + (G0 * g.g_sensitivity) ** 2),
            gyro_gm_tau=g.bias_tau,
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
        q[L.vel] = self.accel_vrw**2
        q[L.att] = self.gyro_arw**2
        q[L.ba] = _gm_psd(self.accel_gm_sigma, self.accel_gm_tau)
        q[L.bg] = _gm_psd(self.gyro_gm_sigma, self.gyro_gm_tau)
        q[L.clock_bias] = C_LIGHT**2 * self.clock_h0 / 2.0
        q[L.clock_drift] = 2.0 * math.pi**2 * C_LIGHT**2 * self.clock_h_2
        q[L.alt_bias] = _gm_psd(self.alt_bias_sigma, self.alt_bias_tau)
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
        s[L.ba] = self.accel_gm_sigma
        s[L.bg] = self.gyro_gm_sigma
        s[L.clock_bias] = self.clock_bias_sigma0
        s[L.clock_drift] = self.clock_drift_sigma0
        s[L.clock_bias_prev] = self.clock_bias_sigma0
        s[L.alt_bias] = self.alt_bias_sigma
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




_EMPTY_ROWS = (np.zeros(0), np.zeros((0, LAYOUT.n)), np.zeros(0))
_NO_CUSUM = np.zeros(1)
_NO_SLOT = np.zeros(0, dtype=np.int64)
_NO_QUAR = np.zeros(0, dtype=bool)
_ZERO3 = np.zeros(3)
_NO_DECAY = np.zeros(0)


@dataclass
class NavContext:
    """The nav state the measurement models linearise about (attributes documented in
    :mod:`.measurements.pseudorange` and :mod:`.measurements.altimeter`)."""

    pos_e: np.ndarray
    vel_e: np.ndarray
    C_e_b: np.ndarray
    omega_ib_b: np.ndarray
    clock_bias_m: float
    clock_drift_mps: float
    alt_bias_m: float
    clock_bias_prev_m: float = 0.0
    rate_interval_s: float | None = None


class UpdateStats(NamedTuple):
    """Counts of one correction: used and gated-out pseudoranges, rates and altimeter samples,
    the NIS (sum of squared normalised innovations of the used ones) with its dof, the
    pseudoranges excluded by the FDE (quarantined satellites, epoch exclusions, rejected
    epochs) and the rates discarded (across a cycle slip, an excluded satellite, or a missed
    receiver epoch)."""

    pr_used: int = 0
    pr_rejected: int = 0
    prr_used: int = 0
    prr_rejected: int = 0
    alt_used: int = 0
    alt_rejected: int = 0
    nis: float = 0.0
    dof: int = 0
    pr_excluded: int = 0
    prr_discarded: int = 0
    nis_pr: float = 0.0
    nis_prr: float = 0.0
    nis_alt: float = 0.0

    def plus(self, other: "UpdateStats") -> "UpdateStats":
        return UpdateStats(*(a + b for a, b in zip(self, other)))


def _stats(st: np.ndarray) -> "UpdateStats":
    """UpdateStats from the ``stats`` output of :func:`._kernels.epoch_update`."""
    K = _kernels
    used = int(st[K.ST_PR_USED] + st[K.ST_PRR_USED] + st[K.ST_ALT_USED])
    return UpdateStats(int(st[K.ST_PR_USED]), int(st[K.ST_PR_REJ]), int(st[K.ST_PRR_USED]), int(st[K.ST_PRR_REJ]),
                       int(st[K.ST_ALT_USED]), int(st[K.ST_ALT_REJ]), float(st[K.ST_NIS]), used,
                       int(st[K.ST_PR_EXCL]), int(st[K.ST_PRR_DISC]), float(st[K.ST_NIS_PR]), float(st[K.ST_NIS_PRR]),
                       float(st[K.ST_NIS_ALT]))


class MainFilter:
    """The evolving state of the main filter: nav state of B in ECEF, bias, clock and
    altimeter-bias estimates, the per-channel pseudorange-bias estimates ``range_bias``
    (slots keyed by PRN), the error covariance ``P`` (:data:`LAYOUT` then the range-bias
    slots, ``n = LAYOUT.n + slots``) and the error estimate ``dx`` of the current epoch (zero
    outside a correction).

    Use: ``predict(imu_chunk)`` over increments starting at ``t``; at a measurement time
    ``update_gnss(k, obs)`` and/or ``update_altimeter(height, sigma)``, then ``feedback()``
    (``predict`` feeds back any pending estimate itself, so the loop is always closed).
    What the filter did beyond routine goes to ``events`` (an
    :class:`~micronav.estimation.integrity.EventLog`).

    ``clock``: initial (bias m, drift m/s); None: set from the first epoch's pseudoranges
    and rates (median residual at the initial position), with the config's prior sigmas.
    ``terrain``: callable ``(lat, lon) -> m`` or an object with ``.height`` (altimeter only).
    ``range_bias_slots``: number of range-bias slots (default the config's; at least the
    receiver's channel count is needed so that every tracked satellite has one).
    """

    layout = LAYOUT

    clock_bias = property(lambda self: float(self._sc[0]), lambda self, v: self._sc.__setitem__(0, v),
                          doc="receiver clock bias estimate, m")
    clock_drift = property(lambda self: float(self._sc[1]), lambda self, v: self._sc.__setitem__(1, v),
                           doc="receiver clock drift estimate, m/s")
    clock_bias_prev = property(lambda self: float(self._sc[2]), lambda self, v: self._sc.__setitem__(2, v),
                               doc="clock bias estimate at the previous GNSS epoch, m")
    alt_bias = property(lambda self: float(self._sc[3]), lambda self, v: self._sc.__setitem__(3, v),
                        doc="altimeter bias estimate, m")

    @property
    def epoch_interval_s(self) -> float | None:
        """Nominal receiver epoch interval, s (set by :func:`run_main_filter`; None: unknown).
        A longer interval since the last epoch voids the mean-rate clock term of the rates;
        with ``pr_noise_corr_s`` it sets the pseudorange noise inflation
        ``(1 + rho) / (1 - rho)``, ``rho = exp(-D / tau)`` (0.1 s assumed when unknown)."""
        return self._epoch_interval_s

    @epoch_interval_s.setter
    def epoch_interval_s(self, value):
        self._epoch_interval_s = None if value is None else float(value)
        tau = self.config.pr_noise_corr_s
        D = 0.1 if value is None else float(value)
        rho = math.exp(-D / tau) if tau > 0.0 else 0.0
        self._pr_infl = (1.0 + rho) / (1.0 - rho)
        self.pseudorange = replace(self.pseudorange, noise_inflation=self._pr_infl)

    def __init__(self, config: MainFilterConfig, t0: float, nav0: strapdown.NavState, P0,
                 accel_bias_b=None, gyro_bias_b=None, clock=None, alt_bias_m: float = 0.0,
                 terrain=None, range_bias_slots: int | None = None):
        L = LAYOUT
        self.config = config
        self.t = float(t0)
        self.pos_e = np.array(nav0.pos_f, dtype=float)
        self.vel_e = np.array(nav0.vel_f, dtype=float)
        self.C_e_b = np.array(nav0.C_f_b, dtype=float)
        self.ba = np.zeros(3) if accel_bias_b is None else np.array(accel_bias_b, dtype=float)
        self.bg = np.zeros(3) if gyro_bias_b is None else np.array(gyro_bias_b, dtype=float)
        self.clock_initialized = clock is not None
        b0, d0 = (0.0, 0.0) if clock is None else (float(clock[0]), float(clock[1]))
        #: (clock bias m, clock drift m/s, clock bias at the previous GNSS epoch m, altimeter bias m)
        self._sc = np.array([b0, d0, b0, float(alt_bias_m)])
        self._t_prev_epoch = None  # time of the last GNSS epoch (the delayed clock state's time)
        self._pr_infl = 1.0
        self._epoch_interval_s = None
        # ---- range-bias slots
        nb = config.range_bias_slots if range_bias_slots is None else int(range_bias_slots)
        if not config.range_bias_enabled:
            nb = 0
        self.nb = nb
        self.n = L.n + nb
        self._bias_prior = float(config.range_bias_sigma(np.pi / 2)) if nb else 0.0
        self.range_bias = np.zeros(nb)
        self.slot_prn = np.full(nb, -1, dtype=int)
        self._slot_seen = np.full(nb, -math.inf)
        self._slot_sigma2 = np.full(nb, self._bias_prior**2)
        self._prn_slot: dict[int, int] = {}
        self._bias_inv_tau = _inv_tau(config.range_bias_tau_s)
        P0 = np.asarray(P0, dtype=float)
        P = np.diag(np.r_[np.zeros(L.n), self._slot_sigma2])
        if P0.shape == (self.n, self.n) and nb:
            P = P0.copy()
        else:
            P[: L.n, : L.n] = initial_covariance(config, P0)
        self.P = P
        self.dx = np.zeros(self.n)
        self.omega_ib_b = self.C_e_b.T @ earth.OMEGA_IE_E  # at rest relative to the Earth until the first step
        self._prev = (np.zeros(3), np.zeros(3))
        self._inv_tau = (_inv_tau(config.accel_gm_tau), _inv_tau(config.gyro_gm_tau), _inv_tau(config.alt_bias_tau))
        self._q = config.process_noise_density()
        Ux = skew(earth.OMEGA_IE_E)
        F0 = np.zeros((L.n, L.n))
        F0[L.pos, L.vel] = np.eye(3)
        F0[L.vel, L.vel] = -2.0 * Ux
        F0[L.att, L.att] = -Ux
        F0[L.ba, L.ba] = -self._inv_tau[0] * np.eye(3)
        F0[L.bg, L.bg] = -self._inv_tau[1] * np.eye(3)
        F0[L.clock_bias, L.clock_drift] = 1.0
        F0[L.alt_bias, L.alt_bias] = -self._inv_tau[2]
        self._F0 = F0
        self._idx = np.array([L.pos.start, L.vel.start, L.att.start, L.ba.start, L.bg.start])
        self._grad_at = np.full(3, np.inf)
        self._grad = np.zeros((3, 3))
        self._g = np.zeros(3)
        lever = np.asarray(config.lever_gnss_b)
        mask = config.elevation_mask_rad
        self.pseudorange = PseudorangeModel(L, lever, config.pr_floor_m, config.floor_elevation_scaling, mask)
        self.pseudorange_rate = PseudorangeRateModel(L, lever, config.prr_floor_mps, config.floor_elevation_scaling, mask,
                                                     config.prr_clock_mean_rate)
        self.altimeter = (None if terrain is None
                          else AltimeterModel(L, terrain, np.asarray(config.lever_alt_b), config.alt_floor_m))
        #: the terrain as a DEM grid (what the fused loop can evaluate), else None
        self.terrain_grid = terrain if isinstance(terrain, TerrainGrid) else None
        self.epoch_interval_s = None
        # ---- integrity
        self.events = EventLog()
        self.monitor = SatelliteMonitor(config.fde) if config.fde is not None and config.fde.enabled else None
        self._rejected_run = 0
        self._ch_prev = None  # the previous epoch's (prn, carrier present, lock count, t) per channel
        self._last_slots = None  # (PRNs, slots) of the last epoch, reused while the satellites stay
        self._next_retire = -math.inf
        self._epoch_bias = None  # (channels, slots) of the last epoch's pseudoranges
        self._epoch_z = None  # (z, bias z) per channel of the last epoch
        self._lever_gnss = np.asarray(config.lever_gnss_b, dtype=float)
        self._cols = np.array([L.pos.start, L.vel.start, L.att.start, L.bg.start, L.clock_bias.start,
                               L.clock_drift.start, L.clock_bias_prev.start, L.alt_bias.start, L.ba.start],
                              dtype=np.int64)
        self._lever_alt = np.asarray(config.lever_alt_b, dtype=float)
        self._slot_ch_cache = None  # (prn row, slot per channel) of the last epoch
        self._empty_pr = (np.zeros(0), np.zeros((0, self.n)), np.zeros(0), np.zeros(0, dtype=np.int64),
                          np.zeros(0, dtype=np.int64), np.zeros(0, dtype=bool))
        self._empty_prr = (np.zeros(0), np.zeros((0, self.n)), np.zeros(0), np.zeros(0, dtype=np.int64),
                           np.zeros(0, dtype=bool))
        z0, z3 = np.zeros(0), np.zeros((0, 3))
        self._no_obs = (np.zeros(0, dtype=np.int64), z3, z3, z0, z0, z0, z0, z0, z0, z0, z0, z0, np.zeros(0, dtype=bool),
                        np.zeros(0, dtype=np.int64))
        self._chi2 = np.zeros(1) if self.monitor is None else np.array(
            [0.0] + [chi2_threshold(config.fde.epoch_pfa, m) for m in range(1, 65)])
        self._mode_prev = None
        self._sky = None  # "none", "few", "ok": for the outage / partial-sky events
        self._sky_since = self.t
        self._structured = _kernels.structure_ok(F0, self._idx)
        if config.use_numba:
            self._update_rows = _kernels.sequential_update
            self._propagate = functools.partial(_kernels.propagate_covariance, structured=self._structured)
            self._epoch_update = _kernels.epoch_update
        else:
            self._update_rows = self._update_rows_reference
            self._propagate = _kernels.propagate_covariance_reference
            self._epoch_update = _kernels.epoch_update_reference

    # ------------------------------------------------------------------ prediction
    def _gravity(self) -> tuple[np.ndarray, np.ndarray]:
        """Gravity (3,) and its gradient (3, 3) near the current position (cached)."""
        if np.linalg.norm(self.pos_e - self._grad_at) > _GRADIENT_REFRESH_M:
            self._grad = earth.gravity_gradient_e(self.pos_e)
            self._g = earth.gravity_e(self.pos_e)
            self._grad_at = self.pos_e.copy()
        return self._g, self._grad

    def predict(self, imu: ImuSamples, filled=None) -> strapdown.NavSolution | None:
        """Mechanise over the increments of ``imu`` (which must start at ``self.t``) and
        propagate the covariance to their end. ``filled`` (N,) bool marks increments that were
        held in place of missing or non-finite samples (:func:`~.integrity.sanitize_imu`):
        their duration widens the velocity and attitude covariance (the config's
        ``imu_gap_*``). Returns the strapdown solution over the chunk (at the increment
        boundaries) or None for an empty chunk."""
        self.feedback()
        n_inc = len(imu)
        if n_inc == 0:
            return None
        t = np.asarray(imu.t, dtype=float)
        if abs(t[0] - self.t) > 1e-9:
            raise ValueError(f"predict: the IMU chunk starts at t={t[0]}, the filter is at t={self.t}")
        inv_ta, inv_tg, inv_talt = self._inv_tau
        cfg = self.config
        g_e, grad = self._gravity()
        DT = t[-1] - t[0]
        decay = qd_b = _NO_DECAY
        if self.nb:
            d = math.exp(-DT * self._bias_inv_tau)
            active = self.slot_prn >= 0
            decay = np.where(active, d, 1.0)
            qd_b = np.where(active, self._slot_sigma2 * (1.0 - d * d), 0.0)
            self.range_bias *= decay
        if cfg.use_numba and self._structured:  # the kernels called directly (the arrays are known good)
            K = _kernels
            dth_c = np.empty((n_inc, 3))
            dv_c = np.empty((n_inc, 3))
            K._compensate_kernel(t, imu.dtheta_b, imu.dvel_b, self.t, self.ba, self.bg, inv_ta, inv_tg, dth_c, dv_c)
            nav = strapdown.integrate(_ECEF, strapdown.NavState(self.pos_e, self.vel_e, self.C_e_b),
                                      ImuSamples(t, dth_c, dv_c), self._prev)
            n_st = -(-n_inc // cfg.imu_per_step)
            fsf, C_mid, dts, qq = np.empty((n_st, 3)), np.empty((n_st, 3, 3)), np.empty(n_st), np.empty(2)
            K._step_inputs_kernel(t, nav.fsf_f, nav.C_f_b, dth_c, cfg.imu_per_step, g_e, cfg.gyro_sf_misalign,
                                  cfg.accel_sf_misalign, cfg.sf_misalign_tau, fsf, C_mid, dts, qq)
            q_att, q_vel = qq[0], qq[1]
        else:
            comp_fn = _kernels.compensate_increments if cfg.use_numba else _kernels.compensate_increments_reference
            dth_c, dv_c = comp_fn(t, imu.dtheta_b, imu.dvel_b, self.t, self.ba, self.bg, inv_ta, inv_tg)
            nav = strapdown.integrate(_ECEF, strapdown.NavState(self.pos_e, self.vel_e, self.C_e_b),
                                      ImuSamples(t, dth_c, dv_c), self._prev)
            steps_fn = _kernels.step_inputs if cfg.use_numba else _kernels.step_inputs_reference
            fsf, C_mid, dts, q_att, q_vel = steps_fn(t, nav.fsf_f, nav.C_f_b, dth_c, cfg.imu_per_step, g_e,
                                                     cfg.gyro_sf_misalign, cfg.accel_sf_misalign, cfg.sf_misalign_tau)
        if filled is not None and np.any(filled):  # held IMU samples: unknown change of the inputs
            gap = float(np.sum(np.diff(t)[np.asarray(filled, dtype=bool)]))
            ga, gg = cfg.imu_gap_accel_mps2 * gap, cfg.imu_gap_rate_radps * gap
            q_vel += ga * ga
            q_att += gg * gg
        if cfg.use_numba and self._structured:
            P = np.empty_like(self.P)
            _kernels._propagate_struct_kernel(self.P, self._F0, grad, fsf, C_mid, dts, DT, self._q, q_vel, q_att,
                                              decay, qd_b, P)
            self.P = P
        else:
            self.P = self._propagate(self.P, self._F0, self._idx, grad, fsf, C_mid, dts, DT, self._q, q_vel, q_att,
                                     None if not self.nb else decay, None if not self.nb else qd_b)

        self.pos_e = nav.pos_f[-1].copy()
        self.vel_e = nav.vel_f[-1].copy()
        self.C_e_b = nav.C_f_b[-1].copy()
        self.ba = self.ba * math.exp(-DT * inv_ta)
        self.bg = self.bg * math.exp(-DT * inv_tg)
        self._sc[3] *= math.exp(-DT * inv_talt)
        self._sc[0] += self._sc[1] * DT
        self._prev = (dth_c[-1].copy(), dv_c[-1].copy())
        k_last = (n_inc - 1) // cfg.imu_per_step * cfg.imu_per_step
        self.omega_ib_b = dth_c[k_last:].sum(axis=0) / dts[-1]
        self.t = float(t[-1])
        return nav

    # ------------------------------------------------------------------ corrections
    def context(self, t_meas: float | None = None) -> NavContext:
        """The nav context at ``t_meas`` (default: now), linearly extrapolated over the small
        offset between the measurement and the filter time (position and clock)."""
        dt = 0.0 if t_meas is None else float(t_meas) - self.t
        if abs(dt) > _MAX_TIME_OFFSET_S:
            raise ValueError(f"measurement at t={t_meas} is {dt:+.3f} s from the filter time {self.t}; predict first")
        t = self.t + dt
        interval = None if self._t_prev_epoch is None or t <= self._t_prev_epoch else t - self._t_prev_epoch
        if interval is not None and self.epoch_interval_s is not None and interval > 1.5 * self.epoch_interval_s:
            interval = None  # receiver epochs missing: the rates' mean clock rate is not over this interval
        return NavContext(self.pos_e + self.vel_e * dt, self.vel_e, self.C_e_b, self.omega_ib_b,
                          self.clock_bias + self.clock_drift * dt, self.clock_drift, self.alt_bias,
                          self.clock_bias_prev, interval)

    @staticmethod
    def _update_rows_reference(dx, P, H, y, R, gate_sigma):
        dx2, P2, out = _kernels.sequential_update_reference(dx, P, H, y, R, gate_sigma)
        dx[:] = dx2
        P[:] = P2
        return out

    def _sequential(self, y, H, R) -> tuple[int, int, float]:
        """Gated sequential scalar updates of rows (y, H, R); returns (used, rejected, nis).
        ``H`` may have the core's columns only (:data:`LAYOUT`) or all ``n``."""
        H = np.asarray(H, dtype=float)
        if H.shape[1] != self.n:
            H = np.hstack([H, np.zeros((H.shape[0], self.n - H.shape[1]))])
        flag, _, _, nis = self._update_rows(self.dx, self.P, H, np.asarray(y, dtype=float),
                                            np.asarray(R, dtype=float), self.config.gate_sigma)
        return int(np.sum(flag == _kernels.USED)), int(np.sum(flag != _kernels.USED)), nis

    def _initialize_clock(self, ctx: NavContext, obs: GnssObservations, k: int) -> None:
        """Clock bias and drift from the median residuals of the epoch at the current state."""
        L = LAYOUT
        ch = np.flatnonzero(self.pseudorange.usable(obs, k))
        if ch.size == 0:
            return
        ctx.clock_bias_m = ctx.clock_drift_mps = 0.0
        self.clock_bias = float(np.median(obs.pseudorange_m[k, ch] - self.pseudorange.predict(ctx, obs, k, ch)))
        chr_ = np.flatnonzero(self.pseudorange_rate.usable(obs, k))
        if chr_.size:  # the drift as an instantaneous rate: good to the clock's short-term noise
            instantaneous = replace(self.pseudorange_rate, clock_mean_rate=False)
            self.clock_drift = float(np.median(obs.pseudorange_rate_mps[k, chr_] - instantaneous.predict(ctx, obs, k, chr_)))
        ctx.clock_bias_m, ctx.clock_drift_mps = self.clock_bias, self.clock_drift
        for blk, sigma in ((L.clock_bias, self.config.clock_bias_sigma0), (L.clock_drift, self.config.clock_drift_sigma0)):
            self.P[blk, :] = 0.0
            self.P[:, blk] = 0.0
            self.P[blk, blk] = sigma**2
        self._t_prev_epoch = None  # no valid previous clock for this epoch's mean-rate term
        self.clock_initialized = True

    # -------------------------------------------------------------- range-bias slots
    def _reset_slot(self, s: int, sigma2: float) -> None:
        self.P[s + LAYOUT.n, :] = 0.0
        self.P[:, s + LAYOUT.n] = 0.0
        self.P[s + LAYOUT.n, s + LAYOUT.n] = sigma2
        self.dx[s + LAYOUT.n] = 0.0
        self.range_bias[s] = 0.0
        self._slot_sigma2[s] = sigma2

    def _slot_channels(self, prn_row: np.ndarray, el_row: np.ndarray, t: float) -> np.ndarray:
        """Range-bias slot of every receiver channel (S,) (-1: empty channel or no slot): a
        satellite keeps its slot while it is tracked and for ``range_bias_retention_s`` after;
        a new one gets a free slot, or the one seen longest ago (its prior sigma from the
        elevation). Reused as long as the channels hold the same satellites."""
        cache = self._slot_ch_cache
        if cache is not None and np.array_equal(prn_row, cache[0]):
            return cache[1]
        out = np.full(len(prn_row), -1, dtype=np.int64)
        taken = set()
        tracked = set(int(p) for p in prn_row.tolist() if p >= 0)
        for c, prn in enumerate(prn_row.tolist()):
            if prn < 0:
                continue
            s = self._prn_slot.get(prn)
            if s is None:
                cand = [i for i in np.argsort(self._slot_seen, kind="stable").tolist() if i not in taken
                        and int(self.slot_prn[i]) not in tracked]
                if not cand:
                    continue
                s = cand[0]
                old = int(self.slot_prn[s])
                if old >= 0:
                    del self._prn_slot[old]
                    self.events.add(t, "range_bias_removed", f"PRN {old}: slot {s} taken by PRN {prn}")
                sig = float(self.config.range_bias_sigma(el_row[c]))
                self.slot_prn[s] = prn
                self._prn_slot[prn] = s
                self._reset_slot(s, sig * sig)
                self._slot_seen[s] = t
                self.events.add(t, "range_bias_added", f"PRN {prn}: slot {s}, sigma {sig:.2f} m")
            taken.add(s)
            out[c] = s
        self._slot_ch_cache = (prn_row.copy(), out)
        return out

    def _touch_slots(self, slot_ch: np.ndarray, el_row: np.ndarray, t: float) -> None:
        """The slots of this epoch's satellites: sigma from the current elevation, seen now
        (the numpy twin of what the fused kernel does)."""
        has = slot_ch >= 0
        if np.any(has):
            self._slot_sigma2[slot_ch[has]] = self.config.range_bias_sigma(el_row[has]) ** 2
            self._slot_seen[slot_ch[has]] = t

    def _retire_slots(self, t: float) -> None:
        """Free the slots of satellites not seen for ``range_bias_retention_s``."""
        old = (self.slot_prn >= 0) & (t - self._slot_seen > self.config.range_bias_retention_s)
        if not np.any(old):
            return
        self._slot_ch_cache = None
        for s in np.flatnonzero(old):
            prn = int(self.slot_prn[s])
            del self._prn_slot[prn]
            self.slot_prn[s] = -1
            self._reset_slot(int(s), self._bias_prior**2)
            self.events.add(t, "range_bias_removed", f"PRN {prn}: not seen for {t - self._slot_seen[s]:.0f} s")

    def range_bias_of(self, prns) -> np.ndarray:
        """Current range-bias estimates (m) of the given PRNs (NaN without a slot)."""
        prns = np.asarray(prns, dtype=int)
        out = np.full(prns.shape, np.nan)
        if not self.nb or not self._prn_slot:
            return out
        ok = prns >= 0
        sl = np.array([self._prn_slot.get(p, -1) for p in prns[ok].tolist()], dtype=int)
        v = np.full(len(sl), np.nan)
        has = sl >= 0
        v[has] = self.range_bias[sl[has]] - self.dx[LAYOUT.n + sl[has]]
        out[ok] = v
        return out

    # -------------------------------------------------------------- GNSS epoch
    def _sky_event(self, t: float, n_used: int) -> None:
        state = "none" if n_used == 0 else ("few" if n_used < 4 else "ok")
        prev = self._sky
        if state == prev:
            return
        dur = t - self._sky_since
        if prev is not None:
            if prev == "none":
                self.events.add(t, "gnss_recovered", f"{n_used} pseudoranges after {dur:.1f} s without")
            elif prev == "few" and state == "ok":
                self.events.add(t, "enough_satellites", f"{n_used} pseudoranges after {dur:.1f} s with fewer than 4")
        if state == "none" and prev is not None:
            self.events.add(t, "gnss_outage", "no usable pseudorange: coasting on the IMU (and the altimeter)")
        elif state == "few" and prev != "few":
            self.events.add(t, "few_satellites", f"{n_used} usable pseudoranges")
        self._sky = state
        self._sky_since = t

    def _slip_filter(self, obs: GnssObservations, k: int, t: float) -> np.ndarray:
        """Keep mask (S,) of the rates of epoch ``k``: a carrier-derived rate (carrier phase
        present) whose lock count restarted (0, or not above the previous epoch's on the same
        satellite) spans a cycle slip or a re-acquisition and is discarded (``cycle_slip``
        when the carrier was tracked at the previous epoch)."""
        prn = obs.prn[k]
        phase = np.isfinite(obs.carrier_phase_cyc[k]) & (prn >= 0)
        lock = obs.lock_count[k]
        prev = self._ch_prev
        if prev is not None and len(prev[0]) == len(prn) and self._t_prev_epoch is not None \
                and abs(prev[3] - self._t_prev_epoch) < 1e-9:
            same = phase & prev[1] & (prev[0] == prn)
            slip = same & ((lock == 0) | (lock <= prev[2]))
        else:
            slip = np.zeros(len(prn), dtype=bool)
        keep = ~(phase & ((lock == 0) | slip))
        self._ch_prev = (prn.copy(), phase, lock.copy(), t)
        for c in np.flatnonzero(slip):
            self.events.add(t, "cycle_slip", f"PRN {int(prn[c])}: lock count {int(prev[2][c])} -> {int(lock[c])}; "
                                             f"rate across the slip discarded")
        return keep

    def _pr_rows(self, ctx, obs, k):
        """(y, H, R, channel) of the usable pseudoranges, H with all ``n`` columns."""
        c = self.config
        if c.use_numba:
            return _kernels.pseudorange_rows(ctx, obs, k, self._lever_gnss, c.pr_floor_m, c.floor_elevation_scaling,
                                             c.elevation_mask_rad, self._cols, self.n, self._pr_infl)
        b = self.pseudorange.linearize_epoch(ctx, obs, k)
        if b is None:
            return np.empty(0), np.empty((0, self.n)), np.empty(0), np.empty(0, dtype=int)
        H = np.zeros((len(b), self.n))
        H[:, : LAYOUT.n] = b.H
        return b.y, H, b.R, b.channel

    def _prr_rows(self, ctx, obs, k):
        """(y, H, R, channel) of the usable pseudorange rates."""
        c = self.config
        if c.use_numba:
            return _kernels.pseudorange_rate_rows(ctx, obs, k, self._lever_gnss, c.prr_floor_mps,
                                                  c.floor_elevation_scaling, c.elevation_mask_rad,
                                                  c.prr_clock_mean_rate, self._cols, self.n)
        b = self.pseudorange_rate.linearize_epoch(ctx, obs, k)
        if b is None:
            return np.empty(0), np.empty((0, self.n)), np.empty(0), np.empty(0, dtype=int)
        H = np.zeros((len(b), self.n))
        H[:, : LAYOUT.n] = b.H
        return b.y, H, b.R, b.channel

    def update_gnss(self, k: int, obs: GnssObservations) -> UpdateStats:
        """Sequential gated updates with the pseudoranges, then the pseudorange rates, of
        epoch ``k`` of ``obs`` (no feedback yet), after the satellite FDE
        (:mod:`~micronav.estimation.integrity`)."""
        return self.correct(obs, (k,))

    def update_altimeter(self, height_m: float, sigma_m: float, t_meas: float | None = None) -> UpdateStats:
        """Gated scalar update with one altimeter sample (height above terrain, its sigma)."""
        return self.correct(alt=((height_m, sigma_m, t_meas),))

    def _alt_rows(self, alt) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rows ``(y, H (ma, LAYOUT.n), R)`` of altimeter samples ``(height_m, sigma_m, t_meas)``."""
        if not alt:
            return _EMPTY_ROWS
        if self.altimeter is None:
            raise ValueError("altimeter update needs a terrain: MainFilter(..., terrain=callable(lat, lon))")
        rows = [self.altimeter.linearize(AltimeterContext(self.context(tm), h, s)) for h, s, tm in alt]
        rows = [r for r in rows if r is not None]
        if not rows:
            return _EMPTY_ROWS
        if len(rows) == 1:
            return np.array([rows[0].y]), rows[0].H[None, :], np.array([rows[0].R])
        return (np.array([r.y for r in rows]), np.array([r.H for r in rows]), np.array([r.R for r in rows]))

    def correct(self, obs: GnssObservations | None = None, epochs=(), alt=()) -> UpdateStats:
        """Every correction at the current node (no feedback yet): for each receiver epoch
        ``k`` in ``epochs`` of ``obs`` its pseudoranges then its rates, after the satellite FDE
        (:mod:`~micronav.estimation.integrity`); then the altimeter samples ``alt``, each
        ``(height_m, sigma_m, t_meas)`` -- spec 5's m + 1 sequential scalar updates."""
        epochs = tuple(epochs)
        alt = tuple(alt)
        if alt and self.altimeter is None:
            raise ValueError("altimeter update needs a terrain: MainFilter(..., terrain=callable(lat, lon))")
        if self.config.use_numba:
            if not epochs:
                return self._node_fast(None, -1, alt)
            if len(epochs) == 1:
                return self._node_fast(obs, int(epochs[0]), alt)
            stats = UpdateStats()
            for i, k in enumerate(epochs):
                stats = stats.plus(self._node_fast(obs, int(k), alt if i == len(epochs) - 1 else ()))
            return stats
        alt_rows = self._alt_rows(alt)
        if not epochs:
            return self._epoch(None, -1, alt_rows)
        stats = UpdateStats()
        for i, k in enumerate(epochs):
            stats = stats.plus(self._epoch(obs, int(k), alt_rows if i == len(epochs) - 1 else _EMPTY_ROWS))
        return stats

    def _node_fast(self, obs, k: int, alt) -> UpdateStats:
        """:meth:`correct` for one receiver epoch (or none: ``obs`` None) and the altimeter
        samples joining it, through the fused kernel
        :func:`micronav.estimation._kernels._correct_kernel` (the twin of :meth:`_epoch`)."""
        K = _kernels
        cfg = self.config
        mon = self.monitor
        has = obs is not None
        if has:
            t = float(obs.t[k])
            dt_ctx = t - self.t
            if abs(dt_ctx) > _MAX_TIME_OFFSET_S:
                raise ValueError(f"measurement at t={t} is {dt_ctx:+.3f} s from the filter time {self.t}; predict first")
            mode = int(obs.mode[k])
            if self._mode_prev is not None and mode != self._mode_prev:
                self.events.add(t, "receiver_mode", f"{self._mode_prev} -> {mode}")
            self._mode_prev = mode
            if not self.clock_initialized:
                self._initialize_clock(self.context(t), obs, k)
            tp = self._t_prev_epoch
            interval = math.nan if tp is None or t <= tp else t - tp
            if self.epoch_interval_s is not None and interval > 1.5 * self.epoch_interval_s:
                interval = math.nan
            if self.nb and t >= self._next_retire:
                self._retire_slots(t)
                self._next_retire = t + 1.0
            prn = obs.prn[k].astype(np.int64, copy=False)
            S = len(prn)
            slot_ch = self._slot_channels(prn, obs.elevation[k], t) if self.nb else np.full(S, -1, dtype=np.int64)
            if mon is not None and mon.any_excluded:
                quar_ch = (prn >= 0) & mon.excluded(np.maximum(prn, 0))
            else:
                quar_ch = np.zeros(S, dtype=bool)
            if self._ch_prev is None or len(self._ch_prev[0]) != S:
                self._ch_prev = (np.full(S, -1, dtype=np.int64), np.zeros(S, dtype=bool), np.zeros(S, dtype=np.int64),
                                 math.nan)
            pp, pph, pl, pt = self._ch_prev
            prev_valid = tp is not None and pt == tp
            row = (prn, obs.sat_pos_e[k], obs.sat_vel_e[k], obs.sat_clk_s[k], obs.sat_clk_drift[k], obs.iono_m[k],
                   obs.tropo_m[k], obs.elevation[k], obs.pseudorange_m[k], obs.pseudorange_rate_mps[k],
                   obs.sigma_pr_m[k], obs.sigma_prr_mps[k], np.isfinite(obs.carrier_phase_cyc[k]),
                   obs.lock_count[k].astype(np.int64, copy=False))
        else:
            t, dt_ctx, interval, S = self.t, 0.0, math.nan, 0
            row, slot_ch, quar_ch = self._no_obs, _NO_SLOT, _NO_QUAR
            prn = row[0]
            pp, pph, pl, pt, prev_valid = _NO_SLOT, _NO_QUAR, _NO_SLOT, math.nan, False
        ma = len(alt)
        if ma:
            a_h = np.empty(ma)
            a_lat = np.empty(ma)
            a_lon = np.empty(ma)
            a_ter = np.empty(ma)
            a_meas = np.empty(ma)
            a_sig = np.empty(ma)
            lever_e = np.empty(3)
            _loop_kernel.matvec3(self.C_e_b, self._lever_alt, lever_e)
            keep = np.ones(ma, dtype=bool)
            for a, (h, sg, tm) in enumerate(alt):
                d = 0.0 if tm is None else float(tm) - self.t
                if abs(d) > _MAX_TIME_OFFSET_S:
                    raise ValueError(f"measurement at t={tm} is {d:+.3f} s from the filter time {self.t}; predict first")
                la, lo, hh = K.ecef_to_geodetic(self.pos_e + self.vel_e * d + lever_e)
                a_lat[a], a_lon[a], a_h[a] = la, lo, hh
                a_ter[a] = float(self.altimeter.terrain(la, lo))
                a_meas[a], a_sig[a] = h, sg
                keep[a] = math.isfinite(h) and math.isfinite(sg)
            if not keep.all():
                a_h, a_lat, a_lon, a_ter, a_meas, a_sig = (v[keep] for v in (a_h, a_lat, a_lon, a_ter, a_meas, a_sig))
                ma = len(a_h)
        else:
            lever_e = _ZERO3
            a_h = a_lat = a_lon = a_ter = a_meas = a_sig = _EMPTY_ROWS[0]
        flag_ch = np.empty(S, dtype=np.int8)
        z_ch = np.empty(S)
        bz_ch = np.empty(S)
        prr_flag_ch = np.empty(S, dtype=np.int8)
        slip_ch = np.empty(S, dtype=bool)
        alt_flag = np.empty(ma, dtype=np.int8)
        st = np.empty(K.N_STATS)
        info = np.zeros(5, dtype=np.int64)
        g_pos, g_neg = (mon.g_pos, mon.g_neg) if mon is not None else (_NO_CUSUM, _NO_CUSUM)
        fde = cfg.fde if mon is not None else None
        on = fde is not None
        gate2 = cfg.gate_sigma**2 if math.isfinite(cfg.gate_sigma) else math.inf
        if on and prn.size and np.max(prn) >= len(g_pos):
            mon._ensure(prn)
            g_pos, g_neg = mon.g_pos, mon.g_neg
        status = K._correct_kernel(
            self.pos_e, self.vel_e, self.C_e_b, self.omega_ib_b, self._sc, self.range_bias, self.P, self.dx, has,
            dt_ctx, interval, t, t - self.t, self._lever_gnss, earth.OMEGA_IE_E, C_LIGHT, self._cols, LAYOUT.n, *row,
            pp, pph, pl, prev_valid, slot_ch, self._slot_sigma2, self._slot_seen, cfg.range_bias_sigma_m,
            cfg.range_bias_iono_m, quar_ch, a_h, a_lat, a_lon, a_ter, a_meas, a_sig, lever_e, cfg.alt_floor_m,
            cfg.pr_floor_m, cfg.prr_floor_mps, cfg.floor_elevation_scaling, cfg.elevation_mask_rad,
            cfg.prr_clock_mean_rate, cfg.use_pseudorange_rate, gate2, cfg.min_satellites, on, self._chi2,
            fde.w_threshold if on else 0.0, fde.max_exclusions if on else 0, fde.cusum_k if on else 0.0,
            fde.cusum_h if on else math.inf, fde.bias_z if on else math.inf, g_pos, g_neg, self._pr_infl, flag_ch, z_ch,
            bz_ch, prr_flag_ch, slip_ch, alt_flag, st, info)
        if not has:
            return _stats(st)
        return self._node_post(obs, k, t, status, interval, tp, prn, slot_ch, quar_ch, flag_ch, z_ch, bz_ch, slip_ch,
                               st, info, pp, pph, pl)

    def _node_post(self, obs, k, t, status, interval, tp, prn, slot_ch, quar_ch, flag_ch, z_ch, bz_ch, slip_ch, st,
                   info, pp, pph, pl) -> UpdateStats:
        """What :meth:`_node_fast` does after the fused kernel for a receiver epoch (also the
        compiled loop's hand-back, :mod:`~micronav.estimation._loop_kernel`): the epoch's
        records, the events, the FDE bookkeeping, the sky state."""
        K = _kernels
        cfg = self.config
        mon = self.monitor
        out = _stats(st)
        self._ch_prev = (pp, pph, pl, t)
        self._t_prev_epoch = t
        self._epoch_z = (z_ch, bz_ch)
        if self.nb:
            has_row = flag_ch != -9
            self._epoch_bias = (np.flatnonzero(has_row), slot_ch[has_row])
        # ---- events and integrity bookkeeping (rare)
        if info[K.IN_SLIPS]:
            for c in np.flatnonzero(slip_ch):
                self.events.add(t, "cycle_slip", f"PRN {int(prn[c])}: lock count restarted "
                                                 f"({int(obs.lock_count[k, c])}); rate across the slip discarded")
        if mon is not None and (info[K.IN_ALARMS] or info[K.IN_QUAR] or status == K.EPOCH_REJECTED or self._rejected_run):
            self._fde_bookkeeping(t, status, prn, flag_ch, z_ch, bz_ch, slot_ch, quar_ch, st)
        n_pr = int(st[K.ST_PR_USED] + st[K.ST_PR_REJ]) if status == K.EPOCH_OK else 0
        self._sky_event(t, n_pr)
        if cfg.use_pseudorange_rate and cfg.prr_clock_mean_rate and status == K.EPOCH_OK and math.isnan(interval) \
                and tp is not None:
            out = out._replace(prr_discarded=int(np.sum(self.pseudorange_rate.usable(obs, k))))
        return out

    def _fde_bookkeeping(self, t, status, prn, flag_ch, z_ch, bz_ch, slot_ch, quar_ch, st) -> None:
        """After the fused kernel: quarantine the alarmed satellites, run the probation of the
        excluded ones, count rejected epochs (and reset after too many)."""
        K = _kernels
        mon = self.monitor
        cfg = self.config.fde
        for c in np.flatnonzero(flag_ch == K.ALARMED):
            p = int(prn[c])
            detail = mon.alarm_detail(p, float(z_ch[c]), float(bz_ch[c]))
            mon.start_quarantine(p, t)
            if self.nb and slot_ch[c] >= 0:
                self._reset_slot(int(slot_ch[c]), float(self._slot_sigma2[slot_ch[c]]))
            self.events.add(t, "satellite_fault", f"{detail}; excluded for {cfg.quarantine_s:g} s")
        qc = np.flatnonzero(quar_ch & (flag_ch == K.QUARANTINED))
        if qc.size:
            for i, detail in mon.probation(prn[qc], z_ch[qc], t):
                self.events.add(t, "satellite_readmitted", detail)
        if status == K.EPOCH_REJECTED:
            self._rejected_run += 1
            if self._rejected_run == 1:
                self.events.add(t, "gnss_epoch_rejected", f"chi2 {st[K.ST_T]:.1f} of the pseudoranges too large "
                                                          f"after {cfg.max_exclusions} exclusions")
            if self._rejected_run >= cfg.reset_after:
                self._gnss_reset(t)
        else:
            self._rejected_run = 0

    def _epoch(self, obs, k, alt_rows) -> UpdateStats:
        L = LAYOUT
        n = self.n
        mon = self.monitor
        if obs is None:
            y, H, R, prns, slots, quar = self._empty_pr
            yr, Hr, Rr, prr_row, prr_ok = self._empty_prr
            t = self.t
        else:
            t = float(obs.t[k])
            mode = int(obs.mode[k])
            if self._mode_prev is not None and mode != self._mode_prev:
                self.events.add(t, "receiver_mode", f"{self._mode_prev} -> {mode}")
            self._mode_prev = mode
            ctx = self.context(t)
            if not self.clock_initialized:
                self._initialize_clock(ctx, obs, k)
            slip_keep = self._slip_filter(obs, k, t)
            if self.nb and t >= self._next_retire:
                self._retire_slots(t)
                self._next_retire = t + 1.0
            y, H, R, ch = self._pr_rows(ctx, obs, k)
            prns = obs.prn[k, ch]
            slots = np.full(len(y), -1, dtype=np.int64)
            if self.nb:
                slot_ch = self._slot_channels(obs.prn[k], obs.elevation[k], t)
                self._touch_slots(slot_ch, obs.elevation[k], t)
                slots = slot_ch[ch]
                if not np.all(slots >= 0):  # no slot for it (more satellites than slots): not used
                    keep = slots >= 0
                    y, H, R, ch, prns, slots = y[keep], H[keep], R[keep], ch[keep], prns[keep], slots[keep]
                if len(y):
                    y = y + self.range_bias[slots]
                    H[np.arange(len(y)), L.n + slots] = 1.0
            quar = mon.excluded(prns) if mon is not None and mon.any_excluded else np.zeros(len(y), dtype=bool)
            self._epoch_bias = (ch, slots)
            yr, Hr, Rr, prr_row, prr_ok = self._empty_prr
            if self.config.use_pseudorange_rate and len(y):
                yr, Hr, Rr, chr_ = self._prr_rows(ctx, obs, k)
                pos = np.full(obs.prn.shape[1], -1, dtype=np.int64)
                pos[ch] = np.arange(len(ch))
                prr_row = pos[chr_]
                prr_ok = slip_keep[chr_]
        g_pos, g_neg = (mon.g_pos, mon.g_neg) if mon is not None else (_NO_CUSUM, _NO_CUSUM)
        status, flag, z, bz, prr_flag, alt_flag, st = self._epoch_update(
            self.P, self.dx, y, H, R, prns, slots, L.n, self.range_bias, self._slot_sigma2, quar, yr, Hr, Rr, prr_row,
            prr_ok, alt_rows[0], alt_rows[1], alt_rows[2], self.config.gate_sigma, self.config.min_satellites,
            self.config.fde, self._chi2, g_pos, g_neg)
        if obs is None:
            return _stats(st)
        zc = np.full(obs.prn.shape[1], np.nan)
        bzc = zc.copy()
        zc[ch] = z
        bzc[ch] = bz
        self._epoch_z = (zc, bzc)
        # ---- integrity bookkeeping
        if mon is not None and len(y) and (status != _kernels.EPOCH_OK or self._rejected_run or quar.any()
                                           or (flag == _kernels.ALARMED).any()):
            cfg = self.config.fde
            for i in np.flatnonzero(flag == _kernels.ALARMED):
                prn = int(prns[i])
                detail = mon.alarm_detail(prn, float(z[i]), float(bz[i]))
                mon.start_quarantine(prn, t)
                if self.nb:
                    self._reset_slot(int(slots[i]), float(self._slot_sigma2[slots[i]]))
                self.events.add(t, "satellite_fault", f"{detail}; excluded for {cfg.quarantine_s:g} s")
            qi = np.flatnonzero(quar)
            if qi.size:
                for i, detail in mon.probation(prns[qi], z[qi], t):
                    self.events.add(t, "satellite_readmitted", detail)
            if status == _kernels.EPOCH_REJECTED:
                self._rejected_run += 1
                if self._rejected_run == 1:
                    self.events.add(t, "gnss_epoch_rejected", f"chi2 {st[_kernels.ST_T]:.1f} of "
                                    f"{int(np.sum(~quar))} satellites too large after {cfg.max_exclusions} exclusions")
                if self._rejected_run >= cfg.reset_after:
                    self._gnss_reset(t)
            else:
                self._rejected_run = 0
        n_pr = int(st[_kernels.ST_PR_USED] + st[_kernels.ST_PR_REJ]) if status == _kernels.EPOCH_OK else 0
        self._sky_event(t, n_pr)
        out = _stats(st)
        if self.config.use_pseudorange_rate and status == _kernels.EPOCH_OK and not len(yr) \
                and self._t_prev_epoch is not None and self.config.prr_clock_mean_rate and ctx.rate_interval_s is None:
            out = out._replace(prr_discarded=int(np.sum(self.pseudorange_rate.usable(obs, k))))
        self._capture_clock(t)
        return out

    def _gnss_reset(self, t: float) -> None:
        """After ``reset_after`` rejected epochs in a row: the clock and the position and
        velocity are widened to the reset sigmas (their correlations dropped), so that the
        measurements are accepted again."""
        L = LAYOUT
        c = self.config
        for blk, sigma in ((L.pos, c.reset_pos_sigma_m), (L.vel, c.reset_vel_sigma_mps),
                           (L.clock_bias, c.clock_bias_sigma0), (L.clock_drift, c.clock_drift_sigma0)):
            self.P[blk, :] = 0.0
            self.P[:, blk] = 0.0
            self.P[blk, blk] = np.eye(blk.stop - blk.start) * sigma**2
        self.events.add(t, "gnss_reset", f"{self._rejected_run} epochs rejected in a row: position, velocity and "
                                          f"clock covariance widened")
        self._rejected_run = 0

    def _capture_clock(self, t_epoch: float) -> None:
        """Start the delayed clock state at this epoch: clock_bias_prev := clock_bias (estimate,
        pending error estimate and covariance row), so the next epoch's rates see this one."""
        L = LAYOUT
        b, bp = L.clock_bias, L.clock_bias_prev
        self.clock_bias_prev = self.clock_bias + self.clock_drift * (t_epoch - self.t)
        self.dx[bp] = self.dx[b]
        self.P[bp, :] = self.P[b, :]
        self.P[:, bp] = self.P[:, b]
        self._t_prev_epoch = t_epoch

    def feedback(self) -> None:
        """Closed loop: apply the error estimate to the nav state, biases, clock and range
        biases; reset it.

        ``C = exp([phi x]) C_hat`` inverts ``C_hat = (I - [phi x]) C``. The covariance is kept
        as it is: the reset's Jacobian differs from I by [dphi x] / 2 (second order).
        """
        if self.config.use_numba:
            _kernels._feedback_kernel(self.pos_e, self.vel_e, self.C_e_b, self.ba, self.bg, self.omega_ib_b, self._sc,
                                      self.range_bias, self.dx, self._cols)
            return
        dx = self.dx
        if not np.any(dx):
            return
        L = LAYOUT
        self.pos_e = self.pos_e - dx[L.pos]
        self.vel_e = self.vel_e - dx[L.vel]
        self.C_e_b = rotvec_to_dcm(dx[L.att]) @ self.C_e_b
        self.ba = self.ba - dx[L.ba]
        self.bg = self.bg - dx[L.bg]
        self.omega_ib_b = self.omega_ib_b + dx[L.bg]
        self._sc = self._sc - dx[L.clock_bias.start : L.alt_bias.stop]
        if self.nb:
            self.range_bias = self.range_bias - dx[L.n:]
        self.dx = np.zeros(self.n)

    def checkpoint(self) -> tuple:
        """What :meth:`restore` needs to undo a correction (the state before it)."""
        return (self.P.copy(), self.dx.copy(), self._sc.copy(), self._t_prev_epoch)

    def restore(self, cp: tuple) -> None:
        self.P, self.dx, self._sc, self._t_prev_epoch = cp[0].copy(), cp[1].copy(), cp[2].copy(), cp[3]

    def state_vector(self) -> np.ndarray:
        """(ba, bg, clock bias, drift, clock bias at the previous epoch, alt bias) as one (10,)
        array (the non-nav estimates)."""
        return np.concatenate((self.ba, self.bg, self._sc))


# ---------------------------------------------------------------------- driver and result
@dataclass(frozen=True)
class MainFilterResult:
    """Output of :func:`run_main_filter`.

    At the 100 Hz filter nodes ``t`` (K,): ``pos_e``, ``vel_e`` (K, 3), ``C_e_b`` (K, 3, 3)
    of the IMU point B (after the correction at measurement nodes).
    At the correction epochs ``epoch_t`` (E,) (nodes ``epoch_node`` (E,) into ``t``), after
    the updates: ``accel_bias_b``, ``gyro_bias_b`` (E, 3) estimates; ``clock_bias_m``,
    ``clock_drift_mps``, ``alt_bias_m`` (E,); ``sigma`` (E, n) square roots of diag(P) in
    :data:`LAYOUT`; ``nis`` (E,) and ``nis_dof`` (E,) the epoch's NIS and its degrees of
    freedom (number of used scalars); ``pr_used``, ``pr_rejected``, ``prr_used``,
    ``prr_rejected``, ``alt_used``, ``alt_rejected`` (E,) counts.
    At the handover times ``handover_t`` (H,) (snapped to the nodes, after any correction
    there): ``handover_pos_e``, ``handover_vel_e`` (H, 3), ``handover_C_e_b`` (H, 3, 3),
    ``handover_accel_bias_b``, ``handover_gyro_bias_b`` (H, 3), ``handover_clock`` (H, 3)
    (bias m, drift m/s, bias at the previous GNSS epoch m), ``handover_alt_bias_m`` (H,), ``handover_P`` (H, n, n) the full
    covariance with cross terms (of the :data:`LAYOUT` states: the range-bias states are
    marginalised out). ``layout`` names the states.

    Integrity (issue 5): ``events`` the :class:`~micronav.estimation.integrity.FilterEvents`
    (what the filter did: outages, exclusions, slips, IMU and time-tag repairs);
    ``pr_excluded`` (E,) pseudoranges excluded by the FDE, ``prr_discarded`` (E,) rates
    discarded (cycle slips, excluded satellites, missed receiver epochs); ``nis_pr``,
    ``nis_prr``, ``nis_alt`` (E,) the NIS per measurement type (dof ``pr_used``,
    ``prr_used``, ``alt_used``); ``pr_z`` (E, S) the normalised pseudorange innovations before
    the epoch's updates and ``pr_bias_z`` (E, S) the range-bias statistics of the FDE, per
    receiver channel (NaN where none); ``range_bias_m``
    (E, S) the per-channel pseudorange-bias estimates at the GNSS epochs, on the receiver's
    channels (NaN where none; empty (E, 0) without GNSS or bias states).
    """

    t: np.ndarray
    pos_e: np.ndarray
    vel_e: np.ndarray
    C_e_b: np.ndarray
    epoch_t: np.ndarray
    epoch_node: np.ndarray
    accel_bias_b: np.ndarray
    gyro_bias_b: np.ndarray
    clock_bias_m: np.ndarray
    clock_drift_mps: np.ndarray
    alt_bias_m: np.ndarray
    sigma: np.ndarray
    nis: np.ndarray
    nis_dof: np.ndarray
    pr_used: np.ndarray
    pr_rejected: np.ndarray
    prr_used: np.ndarray
    prr_rejected: np.ndarray
    alt_used: np.ndarray
    alt_rejected: np.ndarray
    handover_t: np.ndarray
    handover_pos_e: np.ndarray
    handover_vel_e: np.ndarray
    handover_C_e_b: np.ndarray
    handover_accel_bias_b: np.ndarray
    handover_gyro_bias_b: np.ndarray
    handover_clock: np.ndarray
    handover_alt_bias_m: np.ndarray
    handover_P: np.ndarray
    layout: StateLayout = field(default=LAYOUT, repr=False)
    events: FilterEvents = field(default_factory=FilterEvents, repr=False)
    pr_excluded: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int), repr=False)
    prr_discarded: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int), repr=False)
    nis_pr: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    nis_prr: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    nis_alt: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    pr_z: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), repr=False)
    pr_bias_z: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), repr=False)
    range_bias_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), repr=False)

    @property
    def rejected_total(self) -> int:
        return int(self.pr_rejected.sum() + self.prr_rejected.sum() + self.alt_rejected.sum())

    @property
    def used_total(self) -> int:
        return int(self.pr_used.sum() + self.prr_used.sum() + self.alt_used.sum())


def _snap(t_nodes: np.ndarray, times) -> np.ndarray:
    """Index of the nearest node of each time (within half the largest node spacing), else -1."""
    times = np.atleast_1d(np.asarray(times, dtype=float))
    if len(t_nodes) == 1:
        return np.where(np.abs(times - t_nodes[0]) < 1e-9, 0, -1)
    j = np.clip(np.searchsorted(t_nodes, times), 1, len(t_nodes) - 1)
    j = np.where(times - t_nodes[j - 1] <= t_nodes[j] - times, j - 1, j)
    half = 0.5 * np.max(np.diff(t_nodes)) + 1e-9
    return np.where(np.abs(t_nodes[j] - times) <= half, j, -1)


def run_main_filter(imu: ImuSamples, gnss: GnssObservations | None, altimeter, nav0: strapdown.NavState, P0,
                    config: MainFilterConfig, handover_times=None, terrain=None, clock=None,
                    accel_bias_b=None, gyro_bias_b=None) -> MainFilterResult:
    """Run the main filter over ``imu`` (raw increments, the filter starts at ``imu.t[0]``).

    ``gnss``: receiver epochs (None: none); ``altimeter``: ``(t, height_m, sigma_m)`` arrays
    (or an object with those attributes) or None; ``nav0``: the initial nav state of B in
    ECEF (``NavState(pos_e, vel_e, C_e_b)``) at ``imu.t[0]``; ``P0``: its covariance, see
    :func:`initial_covariance`; ``handover_times``: times (s) at which to keep the full state
    and covariance; ``terrain``: callable ``(lat, lon) -> m`` (needed with an altimeter);
    ``clock``: initial (bias m, drift m/s) or None (from the first epoch); initial bias
    estimates ``accel_bias_b`` (m/s^2), ``gyro_bias_b`` (rad/s), default zero.

    Measurement and handover times are snapped to the nearest 100 Hz node (the context is
    extrapolated over the offset). An altimeter sample is processed with the next GNSS epoch
    less than 0.1 s after it (after that epoch's pseudoranges and rates: the m + 1 updates),
    else at its own node; then the estimate is fed back.

    Faulty input (issue 5, docs/robustness.md): the IMU stream is first made regular and
    finite by :func:`~micronav.estimation.integrity.sanitize_imu` (held samples over gaps and
    NaN, duplicates dropped, time-tag jumps resynchronised; the output nodes are on the
    repaired time base); receiver epochs whose tag is not after the previous one are
    dropped; a correction that would leave a non-finite state or covariance is undone.
    Everything done is in ``result.events``.
    """
    log = EventLog()
    san = sanitize_imu(imu)
    imu = san.imu
    log.extend(san.events)
    filled = san.filled if np.any(san.filled) else None
    r = config.imu_per_step
    n_inc = len(imu)
    nodes = np.arange(0, n_inc + 1, r)
    if nodes[-1] != n_inc:  # (= np.unique(np.r_[arange, n_inc]), without the sort)
        nodes = np.append(nodes, n_inc)
    t_nodes = np.asarray(imu.t, dtype=float)[nodes]
    K = len(nodes)

    ev_gnss: dict[int, list[int]] = {}
    epoch_interval = None
    if gnss is not None and len(gnss.t):
        order, gev = gnss_epoch_order(gnss.t)
        log.extend(gev)
        t_ok = np.asarray(gnss.t, dtype=float)[order]
        if len(t_ok) > 1:
            gaps = np.diff(t_ok)
            epoch_interval = float(np.median(gaps))
            for i in np.flatnonzero(gaps > 1.5 * epoch_interval):
                log.add(t_ok[i + 1], "gnss_epoch_gap", f"{gaps[i]:.2f} s without receiver epochs (nominal {epoch_interval:.3g} s)")
        for k, j in zip(order.tolist(), _snap(t_nodes, t_ok).tolist()):
            if j >= 0:
                ev_gnss.setdefault(j, []).append(k)
    ev_alt: dict[int, list[int]] = {}
    if altimeter is not None:
        if isinstance(altimeter, tuple):
            t_alt, h_alt, s_alt = (np.asarray(a, dtype=float) for a in altimeter)
        else:
            t_alt, h_alt, s_alt = (np.asarray(getattr(altimeter, a), dtype=float) for a in ("t", "height_m", "sigma_m"))
        if terrain is None and len(t_alt):
            raise ValueError("altimeter measurements need terrain=callable(lat, lon) -> height above the ellipsoid (m)")
        # a sample joins the correction of the next GNSS epoch within _MAX_TIME_OFFSET_S (the
        # m + 1 updates of spec 5; no extra covariance propagation), else its own node
        g_nodes = np.array(sorted(ev_gnss), dtype=int)
        j_alt = _snap(t_nodes, t_alt)
        ok = np.flatnonzero((j_alt >= 0) & np.isfinite(h_alt))
        j_ok = j_alt[ok]
        if len(g_nodes):
            g = np.searchsorted(g_nodes, j_ok)
            gc = np.minimum(g, len(g_nodes) - 1)
            join = (g < len(g_nodes)) & (t_nodes[g_nodes[gc]] - t_alt[ok] < _MAX_TIME_OFFSET_S - 1e-9)
            j_ok = np.where(join, g_nodes[gc], j_ok)
        for i, j in zip(ok.tolist(), j_ok.tolist()):
            ev_alt.setdefault(j, []).append(i)
    ev_hand: dict[int, int] = {}
    if handover_times is not None:
        for tau, j in zip(np.atleast_1d(handover_times), _snap(t_nodes, handover_times)):
            if j < 0:
                raise ValueError(f"handover time {tau} is outside the IMU span [{t_nodes[0]}, {t_nodes[-1]}]")
            ev_hand[int(j)] = ev_hand.get(int(j), 0) + 1
    events = sorted(set(ev_gnss) | set(ev_alt) | set(ev_hand) | {K - 1})

    n_ch = gnss.prn.shape[1] if gnss is not None else 0
    slots = max(config.range_bias_slots, n_ch) if (config.range_bias_enabled and n_ch) else 0
    flt = MainFilter(config, float(imu.t[0]), nav0, P0, accel_bias_b, gyro_bias_b, clock, terrain=terrain,
                     range_bias_slots=slots)
    flt.events = log
    flt.epoch_interval_s = epoch_interval
    n = LAYOUT.n
    pos = np.empty((K, 3))
    vel = np.empty((K, 3))
    Cs = np.empty((K, 3, 3))
    pos[0], vel[0], Cs[0] = flt.pos_e, flt.vel_e, flt.C_e_b
    n_stats = len(UpdateStats._fields)
    E = len(events)
    ep_node = np.zeros(E, dtype=np.int64)
    ep_st = np.zeros((E, n_stats))
    ep_x = np.zeros((E, 10))
    ep_sig = np.zeros((E, n))
    n_bias = n_ch if flt.nb else 0
    ep_bias = np.full((E, n_bias), np.nan)
    ep_z = np.full((E, n_ch), np.nan)
    ep_bz = np.full((E, n_ch), np.nan)
    H = sum(ev_hand.values())
    ho_t = np.zeros(H)
    ho_pos = np.zeros((H, 3))
    ho_vel = np.zeros((H, 3))
    ho_C = np.zeros((H, 3, 3))
    ho_x = np.zeros((H, 10))
    ho_P = np.zeros((H, n, n))
    cnt = {"ep": 0, "ho": 0}

    def finish_correction(j: int, cp, stats: UpdateStats, ks) -> None:
        """The node's records after its correction (the estimate not yet fed back)."""
        e = cnt["ep"]
        if not math.isfinite(float(flt.P.sum()) + float(flt.dx.sum())):
            flt.restore(cp)
            flt.events.add(t_nodes[j], "nonfinite_update", "a non-finite correction was undone")
            stats = UpdateStats()
        elif ks:
            ep_z[e], ep_bz[e] = flt._epoch_z
            if flt.nb:
                ch_b, sl_b = flt._epoch_bias
                ep_bias[e, ch_b] = flt.range_bias[sl_b] - flt.dx[n + sl_b]
        flt.feedback()
        pos[j], vel[j], Cs[j] = flt.pos_e, flt.vel_e, flt.C_e_b
        ep_node[e] = j
        ep_st[e] = np.array(stats, dtype=float)
        ep_x[e] = flt.state_vector()
        ep_sig[e] = np.sqrt(flt.P.diagonal()[:n])
        cnt["ep"] = e + 1

    def correction_node(j: int) -> None:
        cp = flt.checkpoint()
        ks = ev_gnss.get(j, ())
        ia = ev_alt.get(j)
        stats = flt.correct(gnss, ks, () if ia is None else [(h_alt[i], s_alt[i], t_alt[i]) for i in ia])
        finish_correction(j, cp, stats, ks)

    def handover_node(j: int) -> None:
        for _ in range(ev_hand.get(j, 0)):
            flt.feedback()
            h = cnt["ho"]
            ho_t[h] = t_nodes[j]
            ho_pos[h], ho_vel[h], ho_C[h] = flt.pos_e, flt.vel_e, flt.C_e_b
            ho_x[h] = flt.state_vector()
            ho_P[h] = flt.P[:n, :n]
            cnt["ho"] = h + 1

    if config.use_numba and config.fused_loop and flt._structured:
        _run_fused(flt, imu, filled, nodes, t_nodes, events, ev_gnss, ev_alt, ev_hand, gnss, (t_alt, h_alt, s_alt)
                   if altimeter is not None else None, (pos, vel, Cs),
                   (ep_node, ep_st, ep_x, ep_sig, ep_bias, ep_z, ep_bz), (ho_t, ho_pos, ho_vel, ho_C, ho_x, ho_P),
                   cnt, correction_node, finish_correction, handover_node)
    else:
        j_prev = 0
        for j in events:
            if j > j_prev:
                k0, k1 = nodes[j_prev], nodes[j]
                nav = flt.predict(imu.slice(k0, k1), None if filled is None else filled[k0:k1])
                local = nodes[j_prev + 1 : j + 1] - k0
                pos[j_prev + 1 : j + 1] = nav.pos_f[local]
                vel[j_prev + 1 : j + 1] = nav.vel_f[local]
                Cs[j_prev + 1 : j + 1] = nav.C_f_b[local]
                j_prev = j
            if j in ev_gnss or j in ev_alt:
                correction_node(j)
            handover_node(j)

    ne = cnt["ep"]
    st = ep_st[:ne]
    col = {name: i for i, name in enumerate(UpdateStats._fields)}
    ex = ep_x[:ne]
    hx = ho_x
    ep_node = ep_node[:ne]
    ints = lambda name: st[:, col[name]].astype(int)  # noqa: E731
    return MainFilterResult(
        t=t_nodes, pos_e=pos, vel_e=vel, C_e_b=Cs,
        epoch_t=t_nodes[ep_node], epoch_node=ep_node,
        accel_bias_b=ex[:, 0:3], gyro_bias_b=ex[:, 3:6], clock_bias_m=ex[:, 6], clock_drift_mps=ex[:, 7],
        alt_bias_m=ex[:, 9], sigma=ep_sig[:ne],
        nis=st[:, col["nis"]], nis_dof=ints("dof"), pr_used=ints("pr_used"), pr_rejected=ints("pr_rejected"),
        prr_used=ints("prr_used"), prr_rejected=ints("prr_rejected"), alt_used=ints("alt_used"),
        alt_rejected=ints("alt_rejected"),
        handover_t=ho_t, handover_pos_e=ho_pos, handover_vel_e=ho_vel, handover_C_e_b=ho_C,
        handover_accel_bias_b=hx[:, 0:3], handover_gyro_bias_b=hx[:, 3:6], handover_clock=hx[:, 6:9],
        handover_alt_bias_m=hx[:, 9], handover_P=ho_P,
        events=flt.events.freeze(), pr_excluded=ints("pr_excluded"), prr_discarded=ints("prr_discarded"),
        nis_pr=st[:, col["nis_pr"]], nis_prr=st[:, col["nis_prr"]], nis_alt=st[:, col["nis_alt"]],
        range_bias_m=ep_bias[:ne], pr_z=ep_z[:ne], pr_bias_z=ep_bz[:ne],
    )


def _run_fused(flt: MainFilter, imu, filled, nodes, t_nodes, events, ev_gnss, ev_alt, ev_hand, gnss, alt, out_nav,
               out_ep, out_ho, cnt, correction_node, finish_correction, handover_node) -> None:
    """Walk the events in :func:`micronav.estimation._loop_kernel.run_events`, doing in
    Python the nodes it hands back (same results as the per-node loop of
    :func:`run_main_filter`)."""
    LK = _loop_kernel
    K = _kernels
    cfg = flt.config
    mon = flt.monitor
    n_ev = len(events)
    events_a = np.asarray(events, dtype=np.int64)
    ev_k = np.full(n_ev, -1, dtype=np.int64)
    ev_a0 = np.zeros(n_ev, dtype=np.int64)
    ev_a1 = np.zeros(n_ev, dtype=np.int64)
    ev_h = np.zeros(n_ev, dtype=np.int64)
    alt_list = []
    for i, j in enumerate(events):
        ks = ev_gnss.get(j)
        if ks is not None:
            ev_k[i] = ks[0] if len(ks) == 1 else -2
        ia = ev_alt.get(j)
        ev_a0[i] = len(alt_list)
        if ia:
            alt_list.extend(ia)
        ev_a1[i] = len(alt_list)
        ev_h[i] = ev_hand.get(j, 0)
    # the prediction's held-sample widening per event interval (as MainFilter.predict forms it)
    has_fill = np.zeros(n_ev, dtype=np.bool_)
    gap = np.zeros(n_ev)
    if filled is not None:
        t_imu = np.asarray(imu.t, dtype=float)
        j_prev = 0
        for i, j in enumerate(events):
            if j > j_prev:
                k0, k1 = nodes[j_prev], nodes[j]
                f = filled[k0:k1]
                if np.any(f):
                    has_fill[i] = True
                    gap[i] = float(np.sum(np.diff(t_imu[k0:k1 + 1])[np.asarray(f, dtype=bool)]))
                j_prev = j
    f64 = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
    imu_t, imu_dth, imu_dv = f64(imu.t), f64(imu.dtheta_b), f64(imu.dvel_b)
    if gnss is not None and len(gnss.t):
        S = gnss.prn.shape[1]
        g_prn = np.ascontiguousarray(gnss.prn, dtype=np.int64)
        gn = (f64(gnss.t), np.ascontiguousarray(gnss.mode, dtype=np.int64), g_prn, f64(gnss.sat_pos_e),
              f64(gnss.sat_vel_e), f64(gnss.sat_clk_s), f64(gnss.sat_clk_drift), f64(gnss.iono_m), f64(gnss.tropo_m),
              f64(gnss.elevation), f64(gnss.pseudorange_m), f64(gnss.pseudorange_rate_mps), f64(gnss.sigma_pr_m),
              f64(gnss.sigma_prr_mps), np.isfinite(gnss.carrier_phase_cyc),
              np.ascontiguousarray(gnss.lock_count, dtype=np.int64))
        if mon is not None and g_prn.size and g_prn.max() >= 0:
            mon._ensure(g_prn[g_prn >= 0])
    else:
        S = 0
        z2, z1, z3 = np.zeros((1, 0)), np.zeros(1), np.zeros((1, 0, 3))
        gn = (z1, np.zeros(1, dtype=np.int64), np.zeros((1, 0), dtype=np.int64), z3, z3, z2, z2, z2, z2, z2, z2, z2,
              z2, z2, np.zeros((1, 0), dtype=bool), np.zeros((1, 0), dtype=np.int64))
    if alt is not None:
        al = (f64(alt[0]), f64(alt[1]), f64(alt[2]), np.asarray(alt_list, dtype=np.int64), f64(flt._lever_alt))
    else:
        al = (np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros(3))
    tg = flt.terrain_grid
    terr = (tg.lat0, tg.lon0, tg.dlat, tg.dlon, tg.height_m) if tg is not None else (0.0, 0.0, 1.0, 1.0,
                                                                                      np.zeros((1, 1)))
    fde = cfg.fde if mon is not None else None
    on = fde is not None
    gate2 = cfg.gate_sigma**2 if math.isfinite(cfg.gate_sigma) else math.inf
    inv_ta, inv_tg, inv_talt = flt._inv_tau
    cf = np.array([inv_ta, inv_tg, inv_talt, flt._bias_inv_tau, cfg.gyro_sf_misalign, cfg.accel_sf_misalign,
                   cfg.sf_misalign_tau, cfg.imu_gap_accel_mps2, cfg.imu_gap_rate_radps, _GRADIENT_REFRESH_M,
                   _MAX_TIME_OFFSET_S, cfg.range_bias_retention_s, gate2, cfg.range_bias_sigma_m, cfg.range_bias_iono_m,
                   cfg.alt_floor_m, cfg.pr_floor_m, cfg.prr_floor_mps, cfg.elevation_mask_rad,
                   fde.w_threshold if on else 0.0, fde.cusum_k if on else 0.0, fde.cusum_h if on else math.inf,
                   fde.bias_z if on else math.inf, flt._pr_infl, 0.0, C_LIGHT, *flt._lever_gnss, 0.0,
                   earth.A, earth.B, earth.E2])
    ci = np.array([cfg.imu_per_step, LAYOUT.n, cfg.min_satellites, fde.max_exclusions if on else 0,
                   int(cfg.use_pseudorange_rate), int(cfg.prr_clock_mean_rate), int(cfg.floor_elevation_scaling)],
                  dtype=np.int64)
    n_all = flt.n
    buf0 = (np.empty(S, dtype=np.int8), np.empty(S), np.empty(S), np.empty(S, dtype=np.int8),
            np.empty(S, dtype=bool), np.empty(K.N_STATS), np.zeros(5, dtype=np.int64), np.empty((n_all, n_all)),
            np.empty(n_all), np.empty(4), np.empty(2))
    fs = np.zeros(LK.N_FS)
    iv = np.zeros(LK.N_IV, dtype=np.int64)
    iv[LK.IV_GRAV_OK] = -1
    prev = np.empty((2, 3))
    nan = math.nan
    sky_code = {None: -1, "none": 0, "few": 1, "ok": 2}
    empty_i = np.zeros(0, dtype=np.int64)
    j_reached = 0  # the node the prediction has reached
    i = 0
    while i < n_ev:
        # ---- pack the filter's state (its arrays are updated in place)
        fs[LK.FS_T] = flt.t
        fs[LK.FS_TPREV] = nan if flt._t_prev_epoch is None else flt._t_prev_epoch
        fs[LK.FS_RETIRE] = flt._next_retire
        chp = flt._ch_prev
        chp_ok = chp is not None and len(chp[0]) == S
        fs[LK.FS_PT] = chp[3] if chp_ok else nan
        fs[LK.FS_INTERVAL] = nan if flt.epoch_interval_s is None else flt.epoch_interval_s
        cf[23] = flt._pr_infl
        iv[LK.IV_MODE] = LK.IV_NONE if flt._mode_prev is None else flt._mode_prev
        iv[LK.IV_SKY] = sky_code[flt._sky]
        iv[LK.IV_NEP], iv[LK.IV_NHO] = cnt["ep"], cnt["ho"]
        cache = flt._slot_ch_cache
        flags = 0
        flags |= LK.FL_CLOCK if flt.clock_initialized else 0
        flags |= LK.FL_CHPREV if chp_ok else 0
        flags |= LK.FL_CACHE if (cache is not None and len(cache[0]) == S) else 0
        flags |= LK.FL_EXCL if (mon is not None and mon.any_excluded) else 0
        flags |= LK.FL_REJ if flt._rejected_run else 0
        flags |= LK.FL_MON if on else 0
        flags |= LK.FL_GRID if tg is not None else 0
        flags |= LK.FL_ALT if flt.altimeter is not None else 0
        iv[LK.IV_FLAGS] = flags
        prev[0], prev[1] = flt._prev
        for name in ("pos_e", "vel_e", "C_e_b", "omega_ib_b", "ba", "bg"):
            a = getattr(flt, name)
            if not (a.flags.c_contiguous and a.flags.writeable and a.dtype == np.float64):
                setattr(flt, name, np.array(a, dtype=float))
        if not chp_ok:
            chp = (np.full(S, -1, dtype=np.int64), np.zeros(S, dtype=bool), np.zeros(S, dtype=np.int64), nan)
        cache_prn, cache_slot = (cache[0].astype(np.int64), cache[1]) if (flags & LK.FL_CACHE) else (empty_i,
                                                                                                      empty_i)
        g_pos, g_neg = (mon.g_pos, mon.g_neg) if mon is not None else (_NO_CUSUM, _NO_CUSUM)
        iv[LK.IV_JPREV] = j_reached
        code, i = LK.run_events(
            i, events_a, ev_k, ev_a0, ev_a1, ev_h, nodes, imu_t, imu_dth, imu_dv, has_fill, gap,
            (flt.pos_e, flt.vel_e, flt.C_e_b, flt.omega_ib_b), (flt.ba, flt.bg, flt._sc, flt.range_bias, prev),
            flt.P, flt.dx, (flt.slot_prn.astype(np.int64), flt._slot_sigma2, flt._slot_seen, cache_prn, cache_slot),
            (chp[0], chp[1], chp[2]), fs, iv, flt._g, flt._grad, flt._grad_at, flt._F0, flt._q, cf, ci, flt._cols,
            flt._chi2, earth.OMEGA_IE_E, gn, al, terr, out_nav, out_ep, out_ho, (*buf0, g_pos, g_neg))
        # ---- unpack
        flt.t = float(fs[LK.FS_T])
        flt._t_prev_epoch = None if math.isnan(fs[LK.FS_TPREV]) else float(fs[LK.FS_TPREV])
        flt._next_retire = float(fs[LK.FS_RETIRE])
        if chp_ok or not math.isnan(fs[LK.FS_PT]):
            flt._ch_prev = (chp[0], chp[1], chp[2], float(fs[LK.FS_PT]))
        flt._mode_prev = None if iv[LK.IV_MODE] == LK.IV_NONE else int(iv[LK.IV_MODE])
        flt._prev = (prev[0].copy(), prev[1].copy())
        cnt["ep"], cnt["ho"] = int(iv[LK.IV_NEP]), int(iv[LK.IV_NHO])
        j_reached = int(iv[LK.IV_JPREV])
        if code == LK.EXIT_DONE:
            break
        j = events[i]
        if code == LK.EXIT_GRAVITY:
            flt.feedback()
            flt._gravity()
            iv[LK.IV_GRAV_OK] = i
            continue
        if code == LK.EXIT_PRE:
            correction_node(j)
        else:  # EXIT_POST: the fused correction ran; finish it as MainFilter._node_fast does
            k = int(iv[LK.IV_EXIT_K])
            flag_ch, z_ch, bz_ch, prr_flag_ch, slip_ch, st, info, P_cp, dx_cp, sc_cp, ex_f = buf0
            tp = None if math.isnan(ex_f[0]) else float(ex_f[0])
            cp = (P_cp.copy(), dx_cp.copy(), sc_cp.copy(), tp)
            prn = gn[2][k]
            slot_ch = cache_slot if flt.nb else np.full(S, -1, dtype=np.int64)
            stats = flt._node_post(gnss, k, float(gn[0][k]), int(info[K.IN_STATUS]), float(ex_f[1]), tp, prn,
                                   slot_ch, np.zeros(S, dtype=bool), flag_ch.copy(), z_ch.copy(), bz_ch.copy(),
                                   slip_ch.copy(), st.copy(), info.copy(), chp[0], chp[1], chp[2])
            finish_correction(j, cp, stats, ev_gnss.get(j, ()))
        handover_node(j)
        i += 1


def handover_covariance_ksk(P, C_ksk_e) -> np.ndarray:
    """The main filter's covariance as the 15-state micronavigation covariance (eq. 6,
    :data:`~micronav.estimation.layout.MICRONAV15`) in the KSK axes.

    ``P`` (n, n) in :data:`LAYOUT` (or its leading (15, 15) block); ``C_ksk_e`` the ECEF ->
    KSK rotation (``C_n_e(lat0, lon0)`` at the session origin). The vector blocks pos, vel
    and att rotate by ``C_ksk_e`` (``C_hat_ksk_b = C_ksk_e (I - [phi_e x]) C_e_b =
    (I - [C_ksk_e phi_e x]) C_ksk_b``); the bias blocks stay in body axes but change sign:
    the micronavigation's ba, bg are the residual sensor errors after compensation (measured
    minus true, :mod:`micronav.estimation.error_model`), i.e. ``b_true - b_hat``, whereas this
    filter's states are ``b_hat - b_true``. Cross terms transform with the same matrix.
    """
    P = np.asarray(P, dtype=float)
    if P.shape not in ((LAYOUT.n, LAYOUT.n), (15, 15)):
        raise ValueError(f"P must be ({LAYOUT.n}, {LAYOUT.n}) or (15, 15), got {P.shape}")
    C = np.asarray(C_ksk_e, dtype=float)
    M = MICRONAV15
    T = np.zeros((M.n, P.shape[0]))
    T[M.pos, LAYOUT.pos] = C
    T[M.vel, LAYOUT.vel] = C
    T[M.att, LAYOUT.att] = C
    T[M.ba, LAYOUT.ba] = -np.eye(3)
    T[M.bg, LAYOUT.bg] = -np.eye(3)
    Pk = T @ P @ T.T
    return 0.5 * (Pk + Pk.T)


def micronav_handover(result: MainFilterResult, i: int, lever_imu_b=(0.0, 0.0, 0.0)):
    """The :class:`micronav.estimation.micronav.Handover` of handover ``i`` of ``result``.

    ``lever_imu_b`` (l, m): the IMU point B from the centre of mass O; the KSK is the normal
    frame at O(t0) as :func:`micronav.estimation.micronav.start_state` builds it.
    """
    from micronav.estimation.micronav import Handover

    pos_b = result.handover_pos_e[i]
    C_e_b = result.handover_C_e_b[i]
    lat, lon, h = (float(v) for v in earth.ecef_to_geodetic(pos_b))
    C_n_e = earth.C_n_e(lat, lon)
    lat_o, lon_o, _ = earth.ecef_to_geodetic(pos_b - C_e_b @ np.asarray(lever_imu_b, dtype=float))
    P = handover_covariance_ksk(result.handover_P[i], earth.C_n_e(float(lat_o), float(lon_o)))
    return Handover(float(result.handover_t[i]), lat, lon, h, C_n_e @ result.handover_vel_e[i], C_n_e @ C_e_b,
                    result.handover_accel_bias_b[i].copy(), result.handover_gyro_bias_b[i].copy(), P)
