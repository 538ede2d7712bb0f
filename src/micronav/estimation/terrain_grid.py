"""The filter's terrain model: a digital elevation model on a latitude/longitude grid.

The altimeter update (docs/model.md §9.3, (M-36), :mod:`.measurements.altimeter`) needs the height of the
ground above the WGS-84 ellipsoid under the aircraft. A real navigation processor reads it
from a DEM; so does this one: :class:`TerrainGrid` holds heights (m) at the nodes of a
regular grid in geodetic latitude and longitude (rad) and interpolates them bilinearly.
Outside the grid the height is NaN (the altimeter sample is then unusable and counted as
rejected, never extrapolated).

A DEM sampled from the truth terrain differs from it by the interpolation error between
the nodes: that is the honest mismatch (a flat terrain is represented exactly by one node,
:meth:`TerrainGrid.constant`). The grid is also what the fused main-filter loop evaluates
inside its compiled kernel (:func:`grid_height`), where a Python callable cannot run.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = ["TerrainGrid", "grid_height"]


@njit(cache=True)
def grid_height(lat0, lon0, dlat, dlon, h, lat, lon):
    """Bilinear height (m) of the grid ``h`` (nlat, nlon) with node (0, 0) at (lat0, lon0)
    and spacings (dlat, dlon) rad at (lat, lon) rad; NaN outside; a 1 x 1 grid is constant."""
    nla, nlo = h.shape
    if nla == 1 and nlo == 1:
        return h[0, 0]
    u = (lat - lat0) / dlat if nla > 1 else 0.0
    v = (lon - lon0) / dlon if nlo > 1 else 0.0
    tol = 1e-9  # of a cell: a point on the edge stays inside despite rounding
    if not (u >= -tol and u <= nla - 1 + tol and v >= -tol and v <= nlo - 1 + tol):
        return np.nan
    u = min(max(u, 0.0), nla - 1.0)
    v = min(max(v, 0.0), nlo - 1.0)
    i = min(int(u), max(nla - 2, 0))
    j = min(int(v), max(nlo - 2, 0))
    fu = u - i if nla > 1 else 0.0
    fv = v - j if nlo > 1 else 0.0
    i1 = min(i + 1, nla - 1)
    j1 = min(j + 1, nlo - 1)
    a = h[i, j] + (h[i, j1] - h[i, j]) * fv
    b = h[i1, j] + (h[i1, j1] - h[i1, j]) * fv
    return a + (b - a) * fu


@dataclass(frozen=True)
class TerrainGrid:
    """Heights ``height_m`` (nlat, nlon), m above the ellipsoid, at latitudes
    ``lat0 + i dlat`` and longitudes ``lon0 + j dlon`` (rad); bilinear in between."""

    lat0: float
    lon0: float
    dlat: float
    dlon: float
    height_m: np.ndarray

    def __post_init__(self):
        h = np.ascontiguousarray(self.height_m, dtype=float)
        if h.ndim != 2 or h.size == 0:
            raise ValueError(f"TerrainGrid.height_m must be a non-empty 2-D array, got shape {h.shape}")
        if not np.all(np.isfinite(h)):
            raise ValueError("TerrainGrid.height_m must be finite (fill the voids of the DEM first)")
        for name in ("dlat", "dlon"):
            if not (getattr(self, name) > 0.0):
                raise ValueError(f"TerrainGrid.{name} must be > 0 rad, got {getattr(self, name)}")
        object.__setattr__(self, "height_m", h)

    @classmethod
    def constant(cls, height_m: float) -> "TerrainGrid":
        """A flat terrain at ``height_m`` everywhere (one node)."""
        return cls(0.0, 0.0, 1.0, 1.0, np.array([[float(height_m)]]))

    @classmethod
    def sample(cls, height_fn, lat_min: float, lat_max: float, lon_min: float, lon_max: float,
               spacing_rad: float) -> "TerrainGrid":
        """A DEM of ``height_fn(lat, lon)`` (vectorised, m) over the box, nodes ``spacing_rad``
        apart (the box is widened to whole cells)."""
        nla = max(int(np.ceil((lat_max - lat_min) / spacing_rad)) + 1, 2)
        nlo = max(int(np.ceil((lon_max - lon_min) / spacing_rad)) + 1, 2)
        lat = lat_min + spacing_rad * np.arange(nla)
        lon = lon_min + spacing_rad * np.arange(nlo)
        h = np.asarray(height_fn(lat[:, None], lon[None, :]), dtype=float)
        return cls(float(lat_min), float(lon_min), float(spacing_rad), float(spacing_rad), h)

    def height(self, lat, lon):
        """Interpolated height(s), m, at (lat, lon) rad (scalars or arrays)."""
        lat_a, lon_a = np.broadcast_arrays(np.asarray(lat, dtype=float), np.asarray(lon, dtype=float))
        out = np.empty(lat_a.shape)
        flat_out, la, lo = out.reshape(-1), lat_a.reshape(-1), lon_a.reshape(-1)
        for i in range(la.size):
            flat_out[i] = grid_height(self.lat0, self.lon0, self.dlat, self.dlon, self.height_m, la[i], lo[i])
        return out if out.ndim else float(out)

    __call__ = height
