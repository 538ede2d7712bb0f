"""Radar-altimeter measurement simulation, truth side (docs/model.md §6, (M-29); §9.3, (M-36)).

docs/model.md §6 (M-29) lists the altimeter's errors (after the paper): a systematic height error, an error
proportional to height, an error proportional to flight speed, and additive random noise::

    h_meas(t) = h_agl(t) + bias + k_h h_agl(t) + k_v v_g(t) + n(t)

with ``h_agl`` the true height of the antenna above the terrain directly below it (along the
ellipsoid normal: ``h_agl = h - terrain(lat, lon)``), ``v_g`` the ground speed (horizontal
speed relative to the Earth) and ``n`` zero-mean Gaussian noise of standard deviation
``sqrt(noise_m^2 + (noise_rel h_agl)^2)``, white or first-order Gauss-Markov. The
systematic terms ``bias``, ``k_h``, ``k_v_s`` are the *values* of this run's errors
(docs/model.md §11 item 7 puts them at their 3-sigma maxima; draw them elsewhere for Monte Carlo).
Where ``h_agl`` is outside ``[min_range_m, max_range_m]`` the output is NaN (no track).

The altimeter's reported 1-sigma is the random part only (what the unit can state);
the systematic terms are for the navigation filter to estimate. With
``beam_half_angle_rad > 0`` (the hard world's ``altimeter_footprint``) ``h_agl`` is the
leading edge of the echo, the range to the nearest ground inside the beam ((M-85)); the beam
stays about the local vertical (the aircraft's attitude does not tilt it: a stabilised or
wide-beam antenna).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from micronav.core import earth
from micronav.simulation.dem import leading_edge_range
from micronav.simulation.gnss_errors import gauss_markov_unit
from micronav.simulation.terrain import FlatTerrain, Terrain

__all__ = ["AltimeterConfig", "AltimeterMeasurements", "simulate_altimeter", "true_height_above_terrain"]


@dataclass(frozen=True)
class AltimeterConfig:
    """Radar-altimeter parameters, SI (docs/model.md §6, (M-29)).

    Defaults are of the order of a civil/military FMCW radar altimeter (accuracy of the order
    of "1 m or 1-2 % of height"); the paper gives no numbers.

    Attributes
    ----------
    rate_hz : float
        Output rate, Hz (default 20).
    bias_m : float
        Systematic height error, m (default 0.5).
    k_h : float
        Error proportional to height, dimensionless (default 2e-3 = 0.2 %).
    k_v_s : float
        Error proportional to ground speed, s (m per m/s; default 1e-3 s: 0.2 m at 200 m/s).
    noise_m : float
        Standard deviation of the additive random noise, m (default 0.3).
    noise_rel : float
        Height-proportional part of the noise standard deviation (default 1e-3).
    noise_tau_s : float
        Correlation time of the noise, s; 0 = white (default 0).
    min_range_m, max_range_m : float
        Tracking range of heights above terrain, m (default 0 to infinity).
    beam_half_angle_rad : float
        Half-angle of the beam about the local vertical, rad. 0 (default): the height above
        the ground at nadir; > 0: the range to the nearest ground inside the beam, the
        leading edge of the echo (:func:`micronav.simulation.dem.leading_edge_range`, (M-85)).
    """

    rate_hz: float = 20.0
    bias_m: float = 0.5
    k_h: float = 2e-3
    k_v_s: float = 1e-3
    noise_m: float = 0.3
    noise_rel: float = 1e-3
    noise_tau_s: float = 0.0
    min_range_m: float = 0.0
    max_range_m: float = math.inf
    beam_half_angle_rad: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0.0):
            raise ValueError(f"altimeter.rate_hz must be > 0 Hz, got {self.rate_hz!r}")
        if not (0.0 <= self.beam_half_angle_rad < math.pi / 2):
            raise ValueError(f"altimeter.beam_half_angle_rad must be in [0, pi/2) rad, got {self.beam_half_angle_rad!r}")
        for key in ("bias_m", "k_h", "k_v_s"):
            if not math.isfinite(getattr(self, key)):
                raise ValueError(f"altimeter.{key} must be finite, got {getattr(self, key)!r}")
        for key in ("noise_m", "noise_rel", "noise_tau_s"):
            v = getattr(self, key)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"altimeter.{key} must be finite and >= 0, got {v!r}")
        if not self.max_range_m > self.min_range_m:
            raise ValueError(f"altimeter.max_range_m ({self.max_range_m}) must exceed min_range_m ({self.min_range_m})")


@dataclass(frozen=True)
class AltimeterMeasurements:
    """Altimeter output: ``t`` (K,) s, ``height_m`` (K,) measured height above terrain (NaN
    when not tracking), ``sigma_m`` (K,) the altimeter's own 1-sigma of its random error."""

    t: np.ndarray
    height_m: np.ndarray
    sigma_m: np.ndarray


def true_height_above_terrain(pos_e, terrain: Terrain):
    """Height of ECEF points ``pos_e`` (..., 3) above the terrain, m (along the normal)."""
    lat, lon, h = earth.ecef_to_geodetic(pos_e)
    return h - terrain.height(lat, lon)


def simulate_altimeter(
    pos_e,
    vel_e,
    t,
    config: AltimeterConfig,
    rng: np.random.Generator,
    terrain: Terrain | None = None,
) -> AltimeterMeasurements:
    """Simulate the radar-altimeter output along a trajectory (docs/model.md §6, (M-29)).

    Parameters
    ----------
    pos_e, vel_e : array_like (N, 3)
        ECEF position (m) of the altimeter antenna and its velocity relative to the Earth
        (m/s, ECEF axes) at times ``t``.
    t : array_like (N,)
        Strictly increasing times, s. The output epochs are ``t[0] + k / rate_hz`` up to
        ``t[-1]``; position and velocity are interpolated there by cubic Hermite splines.
    config : AltimeterConfig
    rng : numpy.random.Generator
        The only source of randomness.
    terrain : terrain model, optional
        Default: flat terrain at ellipsoidal height 0.

    Returns
    -------
    AltimeterMeasurements
    """
    pos_e = np.asarray(pos_e, dtype=float)
    vel_e = np.asarray(vel_e, dtype=float)
    t = np.asarray(t, dtype=float)
    if pos_e.shape != vel_e.shape or pos_e.ndim != 2 or pos_e.shape[1] != 3 or pos_e.shape[0] != t.shape[0]:
        raise ValueError(
            f"pos_e and vel_e must be (N, 3) with N = len(t) = {t.shape[0]}, got {pos_e.shape}, {vel_e.shape}"
        )
    if t.shape[0] < 2 or np.any(np.diff(t) <= 0.0):
        raise ValueError("t must hold at least 2 strictly increasing times")
    terrain = FlatTerrain() if terrain is None else terrain
    dt = 1.0 / config.rate_hz
    n_out = int(math.floor((t[-1] - t[0]) / dt * (1.0 + 1e-12))) + 1
    t_out = t[0] + dt * np.arange(n_out)
    # A cubic Hermite piece depends only on its two knots (values and slopes), so the spline
    # is built on the knots that bracket an output epoch: the same pieces, hence the same
    # values, as the spline through all N samples (200 Hz truth, 20 Hz output: 1/5 of them).
    j = np.clip(np.searchsorted(t, t_out, side="right") - 1, 0, len(t) - 2)
    knots = np.unique(np.concatenate((j, j + 1)))
    spline = CubicHermiteSpline(t[knots], pos_e[knots], vel_e[knots], axis=0)
    p = spline(t_out)
    v = spline.derivative()(t_out)
    lat, lon, h = earth.ecef_to_geodetic(p)
    if config.beam_half_angle_rad > 0.0:
        # the leading edge of the echo: the nearest ground inside the beam (M-85)
        h_agl = leading_edge_range(lat, lon, h, terrain, config.beam_half_angle_rad)
    else:
        h_agl = h - terrain.height(lat, lon)
    vel_n = np.einsum("kij,kj->ki", earth.C_n_e(lat, lon), v)
    v_ground = np.hypot(vel_n[:, 0], vel_n[:, 2])
    sigma = np.sqrt(config.noise_m**2 + (config.noise_rel * h_agl) ** 2)
    noise = sigma * gauss_markov_unit(rng, n_out, (), config.noise_tau_s, dt)
    meas = h_agl + config.bias_m + config.k_h * h_agl + config.k_v_s * v_ground + noise
    ok = (h_agl >= config.min_range_m) & (h_agl <= config.max_range_m)
    return AltimeterMeasurements(t_out, np.where(ok, meas, np.nan), sigma)
