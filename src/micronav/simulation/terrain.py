"""Terrain models for the radar-altimeter truth (docs/model.md §6, (M-29), the radar altimeter).

A terrain gives the height of the ground above the WGS-84 ellipsoid (m) at geodetic
latitude and longitude (rad) through one method, ``height(lat, lon)``, vectorised over any
array shape. Three models:

* :class:`FlatTerrain` -- a constant height (the default);
* :class:`SinusoidTerrain` -- a mean plus a sum of plane-wave sinusoids in local
  north/east metres about a reference point (smooth, any roughness spectrum);
* :class:`GaussianHillTerrain` -- a mean plus a field of Gaussian hills.

Local metres are ``north = (lat - lat0) (M0)``, ``east = (lon - lon0) (N0 cos lat0)`` with the
radii of curvature at the reference point: a tangent-plane approximation that is smooth and
exact enough for a synthetic terrain within a few hundred km of the reference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from micronav.core.earth import radii_of_curvature

__all__ = ["FlatTerrain", "SinusoidTerrain", "GaussianHillTerrain", "Terrain"]


def _local_ne(lat, lon, lat0: float, lon0: float):
    m0, n0 = radii_of_curvature(lat0)
    dlon = np.angle(np.exp(1j * (np.asarray(lon, dtype=float) - lon0)))  # wrapped to (-pi, pi]
    return (np.asarray(lat, dtype=float) - lat0) * m0, dlon * n0 * math.cos(lat0)


@dataclass(frozen=True)
class FlatTerrain:
    """Ground at a constant ellipsoidal height ``height_m`` (m)."""

    height_m: float = 0.0

    def height(self, lat, lon) -> np.ndarray:
        """Terrain height above the ellipsoid, m, shape of ``lat`` and ``lon`` broadcast."""
        return np.full(np.broadcast(np.asarray(lat), np.asarray(lon)).shape, float(self.height_m))


@dataclass(frozen=True)
class SinusoidTerrain:
    """``h = mean + sum_i a_i cos(kn_i north + ke_i east + phase_i)`` about ``(lat0, lon0)``.

    Attributes
    ----------
    lat0, lon0 : float
        Reference point, rad.
    mean_m : float
        Mean height above the ellipsoid, m.
    amplitude_m, k_north, k_east, phase : ndarray (K,)
        Amplitudes (m), wave numbers (rad/m) and phases (rad) of the components.
    """

    lat0: float
    lon0: float
    mean_m: float
    amplitude_m: np.ndarray
    k_north: np.ndarray
    k_east: np.ndarray
    phase: np.ndarray

    @staticmethod
    def draw(
        rng: np.random.Generator,
        lat0: float,
        lon0: float,
        mean_m: float = 0.0,
        rms_m: float = 50.0,
        wavelength_min_m: float = 2000.0,
        wavelength_max_m: float = 30000.0,
        n_components: int = 12,
    ) -> "SinusoidTerrain":
        """A random smooth terrain: ``n_components`` plane waves with random directions,
        wavelengths log-uniform in ``[wavelength_min_m, wavelength_max_m]``, equal
        amplitudes giving an RMS height variation of ``rms_m``."""
        lam = np.exp(rng.uniform(math.log(wavelength_min_m), math.log(wavelength_max_m), n_components))
        direction = rng.uniform(0.0, 2.0 * math.pi, n_components)
        k = 2.0 * math.pi / lam
        amp = np.full(n_components, rms_m * math.sqrt(2.0 / n_components))
        phase = rng.uniform(0.0, 2.0 * math.pi, n_components)
        return SinusoidTerrain(lat0, lon0, mean_m, amp, k * np.cos(direction), k * np.sin(direction), phase)

    def height(self, lat, lon) -> np.ndarray:
        north, east = _local_ne(lat, lon, self.lat0, self.lon0)
        arg = north[..., None] * self.k_north + east[..., None] * self.k_east + self.phase
        return self.mean_m + (self.amplitude_m * np.cos(arg)).sum(axis=-1)


@dataclass(frozen=True)
class GaussianHillTerrain:
    """``h = mean + sum_i a_i exp(-d_i^2 / (2 r_i^2))``, ``d_i`` the local distance to hill i.

    Attributes
    ----------
    lat0, lon0 : float
        Reference point of the local metres, rad.
    mean_m : float
        Height of the plain, m.
    north_m, east_m, amplitude_m, radius_m : ndarray (K,)
        Hill centres (local metres), heights (m, negative for a valley) and radii (m).
    """

    lat0: float
    lon0: float
    mean_m: float
    north_m: np.ndarray
    east_m: np.ndarray
    amplitude_m: np.ndarray
    radius_m: np.ndarray

    @staticmethod
    def draw(
        rng: np.random.Generator,
        lat0: float,
        lon0: float,
        mean_m: float = 0.0,
        extent_m: float = 100e3,
        n_hills: int = 40,
        height_max_m: float = 300.0,
        radius_range_m: tuple[float, float] = (1000.0, 8000.0),
    ) -> "GaussianHillTerrain":
        """Random hills uniformly over a square of side ``2 extent_m`` about the reference."""
        return GaussianHillTerrain(
            lat0,
            lon0,
            mean_m,
            rng.uniform(-extent_m, extent_m, n_hills),
            rng.uniform(-extent_m, extent_m, n_hills),
            rng.uniform(0.0, height_max_m, n_hills),
            rng.uniform(radius_range_m[0], radius_range_m[1], n_hills),
        )

    def height(self, lat, lon) -> np.ndarray:
        north, east = _local_ne(lat, lon, self.lat0, self.lon0)
        d2 = (north[..., None] - self.north_m) ** 2 + (east[..., None] - self.east_m) ** 2
        return self.mean_m + (self.amplitude_m * np.exp(-0.5 * d2 / self.radius_m**2)).sum(axis=-1)


Terrain = FlatTerrain | SinusoidTerrain | GaussianHillTerrain
