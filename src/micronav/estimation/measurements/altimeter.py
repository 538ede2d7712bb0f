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

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numba import njit

from micronav.core._kernels import ecef_to_geodetic_point as ecef_to_geodetic
from micronav.estimation.state_layout import StateLayout
from micronav.estimation.measurements.base import Linearized, kernel_columns, require_columns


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
        lat, lon, h = ecef_to_geodetic(nav.pos_e + lever_e)  # core's compiled earth.ecef_to_geodetic
        pred = h - float(self.terrain(lat, lon)) + nav.alt_bias_m
        return pred, lever_e, lat, lon

    def predict(self, nav) -> float:
        """h(x_hat), m."""
        return self._geometry(nav)[0]

    def linearize(self, context: AltimeterContext) -> Linearized | None:
        """The row of one sample (:func:`row_kernel`), or None for a NaN sample."""
        if not (np.isfinite(context.height_m) and np.isfinite(context.sigma_m)):
            return None
        L = self.layout
        cols = kernel_columns(L)
        require_columns(cols, ("pos", "att", "alt_bias"), self.name)
        nav = context.nav
        lever_e = nav.C_e_b @ self.lever_b
        lat, lon, h = ecef_to_geodetic(nav.pos_e + lever_e)
        H = np.zeros(L.n)
        y, R = row_kernel(lat, lon, h, float(self.terrain(lat, lon)), np.asarray(lever_e, dtype=float),
                          float(nav.alt_bias_m), float(context.height_m), float(context.sigma_m), float(self.floor_m),
                          cols, H)
        return Linearized(self.name, y, H, R)


@njit(cache=True)
def row_kernel(lat, lon, h_geo, terrain_m, lever_e, alt_bias_m, height_m, sigma_m, floor_m, cols, h_row):
    """The row of one altimeter sample (module docstring): writes the non-zero entries of
    ``h_row`` (the rest must be zero) and returns ``(y, R)``. ``lat``, ``lon``, ``h_geo``
    the geodetic position of the antenna ``r_hat + C_hat l`` (rad, m), ``terrain_m`` the
    terrain height there, ``lever_e`` = ``C_hat l`` (m), ``alt_bias_m`` the bias estimate,
    ``height_m``, ``sigma_m`` the sample; ``cols`` of :func:`~.base.kernel_columns`."""
    cl = np.cos(lat)
    u0, u1, u2 = cl * np.cos(lon), cl * np.sin(lon), np.sin(lat)
    l0, l1, l2 = lever_e[0], lever_e[1], lever_e[2]
    ip, ia, ialt = cols[0], cols[2], cols[7]
    h_row[ip], h_row[ip + 1], h_row[ip + 2] = u0, u1, u2
    h_row[ia] = u1 * l2 - u2 * l1  # up x (C l)
    h_row[ia + 1] = u2 * l0 - u0 * l2
    h_row[ia + 2] = u0 * l1 - u1 * l0
    h_row[ialt] = 1.0
    y = h_geo - terrain_m + alt_bias_m - height_m
    R = sigma_m * sigma_m + floor_m * floor_m
    return y, R
