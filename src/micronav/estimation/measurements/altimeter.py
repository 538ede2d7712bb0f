"""Radar-altimeter height above the terrain as a measurement of the main filter's error state.

Prediction at the estimated state:

    h(x_hat) = height(r_alt) - terrain(lat(r_alt), lon(r_alt)) + b_alt_hat,
    r_alt    = r_hat + C_hat_e_b l_alt

(geodetic height along the ellipsoid normal, as the truth side's altimeter measures it). With
``dX`` estimated minus true and ``up`` the ellipsoid normal at the antenna in ECEF:

    H_pos = up^T,   H_att = (up x (C l_alt))^T,   H_alt_bias = 1.

The terrain slope is left out of ``H_pos`` (and of the prediction's dependence on the
horizontal position error): over smooth terrain it is small, and the slant-range effects of a
real beam over sloping ground are not modelled on either side. The filter models the
altimeter's systematic errors (bias, height- and speed-proportional terms) by one
Gauss-Markov bias state; the reported sigma is inflated by a floor.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from micronav.estimation._geo_kernels import ecef_to_geodetic
from micronav.estimation.layout import StateLayout
from micronav.estimation.measurements.base import Linearized


class AltimeterContext(NamedTuple):
    """Nav context (attributes ``pos_e``, ``C_e_b``, ``alt_bias_m``) and one altimeter sample:
    measured height above terrain ``height_m`` and its reported 1-sigma ``sigma_m``."""

    nav: object
    height_m: float
    sigma_m: float


def terrain_function(terrain) -> Callable:
    """``terrain`` as a callable ``(lat, lon) -> height above the ellipsoid (m)``: a callable
    itself, or an object with a ``height(lat, lon)`` method (the simulation's terrain models)."""
    if hasattr(terrain, "height"):
        return terrain.height
    if callable(terrain):
        return terrain
    raise ValueError(f"terrain must be a callable (lat, lon) -> m or have .height(lat, lon), got {terrain!r}")


@dataclass(frozen=True)
class AltimeterModel:
    """Height above terrain (see the module docstring). ``layout`` must have blocks ``pos``,
    ``att`` and ``alt_bias``; ``terrain`` a callable ``(lat, lon) -> m`` (or an object with
    ``.height``); ``lever_b`` the altimeter antenna from the IMU point, body axes, m;
    ``floor_m`` added in quadrature to the reported sigma."""

    layout: StateLayout
    terrain: Callable
    lever_b: np.ndarray = field(default_factory=lambda: np.zeros(3))
    floor_m: float = 0.0
    name: str = "altimeter"

    def __post_init__(self):
        object.__setattr__(self, "terrain", terrain_function(self.terrain))

    def _geometry(self, nav):
        lever_e = nav.C_e_b @ self.lever_b
        lat, lon, h = ecef_to_geodetic(nav.pos_e + lever_e)  # the numba twin of earth.ecef_to_geodetic
        pred = h - float(self.terrain(lat, lon)) + nav.alt_bias_m
        return pred, lever_e, lat, lon

    def predict(self, nav) -> float:
        """h(x_hat), m."""
        return self._geometry(nav)[0]

    def linearize(self, context: AltimeterContext) -> Linearized | None:
        if not (np.isfinite(context.height_m) and np.isfinite(context.sigma_m)):
            return None
        L = self.layout
        pred, lever_e, lat, lon = self._geometry(context.nav)
        cl = math.cos(lat)
        u0, u1, u2 = cl * math.cos(lon), cl * math.sin(lon), math.sin(lat)
        a0, a1, a2 = (float(v) for v in lever_e)
        H = np.zeros(L.n)
        H[L.pos] = (u0, u1, u2)
        H[L.att] = (u1 * a2 - u2 * a1, u2 * a0 - u0 * a2, u0 * a1 - u1 * a0)  # up x (C l)
        H[L.alt_bias] = 1.0
        return Linearized(self.name, pred - float(context.height_m), H, float(context.sigma_m) ** 2 + self.floor_m**2)
