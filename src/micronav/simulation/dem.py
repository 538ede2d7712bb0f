"""Terrain with relief, the DEM an installation holds of it, and what a radar altimeter's beam
sees of it: truth side (docs/world.md, switches ``terrain_dem`` and ``altimeter_footprint``;
docs/model.md (M-83)-(M-85)).

* :func:`fractal_terrain` draws the true ground: a fractional-Brownian (self-affine) surface
  of Hurst exponent ``H`` with an outer scale ``L0`` (the relief stops growing beyond it),
  synthesised by FFT on a regular grid of local north/east metres (:class:`GridTerrain`,
  bilinear between the nodes)::

      S(k) ~ (k^2 + k0^2)^-(1 + H),    k0 = 2 pi / L0                                  (M-83)

  normalised to the requested RMS relief about the surveyed mean height. numpy's FFT does the
  synthesis (no library draws self-affine surfaces; the spectral method is a dozen lines).
* :func:`dem_product` is the installation's digital elevation model: the true ground sampled
  at the nodes of a regular latitude/longitude grid (SRTM's 3 arc-seconds by default) plus its
  errors, a long-wavelength correlated part (Gaussian correlation ``exp(-d^2 / D^2)``) and a
  white part per node::

      h_DEM(node) = h_true(node) + e_long(node) + e_white(node)                        (M-84)

  Between the nodes the filter interpolates bilinearly, so the relief finer than the DEM's
  spacing is a further, honest, error. The product states its accuracy as its datasheet does
  (``stated_sigma_m``, from the LE90 of the product's specification), and that is what the
  estimators are told.
* :func:`leading_edge_range` is what a radar altimeter tracks: the leading edge of the echo,
  i.e. the shortest range from the antenna to the ground inside its beam (half-angle
  ``theta`` about the local vertical)::

      r = min over ground points g with |d_h(g)| <= (h - T_nadir) tan(theta) of |p - g|   (M-85)

  with the ground's drop below the tangent plane ``d_h^2 / (2 R)`` (Earth curvature). Over
  flat ground it is the nadir height; over a slope ``s`` it is ``H cos(atan s)``; near a ridge
  the ridge. Evaluated by a polar pattern of the footprint followed by a pattern search
  refined to millimetres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from micronav.core.earth import radii_of_curvature

__all__ = ["GridTerrain", "DemProduct", "fractal_terrain", "dem_product", "leading_edge_range"]

_ARCSEC = math.pi / (180.0 * 3600.0)
#: mean Earth radius for the ground's drop below the tangent plane at nadir, m
_R_EARTH_M = 6371000.0


def _fast_len(n: int) -> int:
    """The smallest 5-smooth integer >= n (an FFT length numpy transforms fast)."""
    best = 1 << max(int(n - 1).bit_length(), 0)
    p5 = 1
    while p5 < 2 * n:
        p35 = p5
        while p35 < 2 * n:
            m = p35
            while m < n:
                m *= 2
            best = min(best, m)
            p35 *= 3
        p5 *= 5
    return best


@dataclass(frozen=True)
class GridTerrain:
    """The true ground on a regular grid of local metres about ``(lat0, lon0)`` (rad): node
    ``(i, j)`` at ``north = north0_m + i spacing_m``, ``east = east0_m + j spacing_m``, heights
    ``height_m`` (m above the ellipsoid); bilinear in between, the edge value outside.
    Local metres as :class:`micronav.simulation.terrain.SinusoidTerrain` (tangent plane)."""

    lat0: float
    lon0: float
    north0_m: float
    east0_m: float
    spacing_m: float
    height_m: np.ndarray

    def local_ne(self, lat, lon) -> tuple[np.ndarray, np.ndarray]:
        m0, n0 = radii_of_curvature(self.lat0)
        dlon = np.angle(np.exp(1j * (np.asarray(lon, dtype=float) - self.lon0)))
        return (np.asarray(lat, dtype=float) - self.lat0) * m0, dlon * n0 * math.cos(self.lat0)

    def height_local(self, north_m, east_m) -> np.ndarray:
        """Bilinear height at local metres (any shape), m."""
        h = np.asarray(self.height_m)
        u = np.clip((np.asarray(north_m, dtype=float) - self.north0_m) / self.spacing_m, 0.0, h.shape[0] - 1.0)
        v = np.clip((np.asarray(east_m, dtype=float) - self.east0_m) / self.spacing_m, 0.0, h.shape[1] - 1.0)
        i = np.minimum(u.astype(np.intp), h.shape[0] - 2)
        j = np.minimum(v.astype(np.intp), h.shape[1] - 2)
        fu, fv = u - i, v - j
        a = h[i, j] + (h[i, j + 1] - h[i, j]) * fv
        b = h[i + 1, j] + (h[i + 1, j + 1] - h[i + 1, j]) * fv
        return a + (b - a) * fu

    def height(self, lat, lon) -> np.ndarray:
        """Terrain height above the ellipsoid at geodetic (lat, lon) rad, m."""
        return self.height_local(*self.local_ne(lat, lon))


def _spectral_field(rng: np.random.Generator, shape: tuple[int, int], spacing_m: float, amplitude) -> np.ndarray:
    """A zero-mean Gaussian field on ``shape`` nodes whose spectral amplitude is
    ``amplitude(k)`` (k the wave number, rad/m), normalised to unit RMS."""
    nn, ne = _fast_len(shape[0] + 1), _fast_len(shape[1] + 1)
    kn = 2.0 * math.pi * np.fft.fftfreq(nn, d=spacing_m)
    ke = 2.0 * math.pi * np.fft.rfftfreq(ne, d=spacing_m)
    spec = np.fft.rfft2(rng.standard_normal((nn, ne)))
    a = amplitude(np.sqrt(kn[:, None] ** 2 + ke[None, :] ** 2))
    a[0, 0] = 0.0
    f = np.fft.irfft2(spec * a, s=(nn, ne))[: shape[0], : shape[1]]
    f -= f.mean()
    return f / f.std()


def fractal_terrain(rng: np.random.Generator, lat0: float, lon0: float, north_range_m, east_range_m, *,
                    spacing_m: float, mean_m: float, rms_m: float, hurst: float,
                    outer_scale_m: float) -> GridTerrain:
    """Draw the true ground (M-83) over the local box ``north_range_m`` x ``east_range_m``
    (m about ``(lat0, lon0)``, rad) at ``spacing_m``: RMS relief ``rms_m`` about ``mean_m``."""
    if not (0.0 < hurst <= 1.0):
        raise ValueError(f"fractal_terrain: hurst must be in (0, 1], got {hurst}")
    n0, n1 = float(north_range_m[0]), float(north_range_m[1])
    e0, e1 = float(east_range_m[0]), float(east_range_m[1])
    shape = (int(math.ceil((n1 - n0) / spacing_m)) + 2, int(math.ceil((e1 - e0) / spacing_m)) + 2)
    k0 = 2.0 * math.pi / outer_scale_m
    f = _spectral_field(rng, shape, spacing_m, lambda k: (k * k + k0 * k0) ** (-(1.0 + hurst) / 2.0))
    return GridTerrain(lat0, lon0, n0, e0, spacing_m, mean_m + rms_m * f)


@dataclass(frozen=True)
class DemProduct:
    """A digital elevation model as delivered: heights ``height_m`` (nlat, nlon), m above the
    ellipsoid, at latitudes ``lat0 + i dlat`` and longitudes ``lon0 + j dlon`` (rad), and the
    accuracy its specification states, ``stated_sigma_m`` (1 sigma, m). Plain arrays: the
    estimators build their own grid from it."""

    lat0: float
    lon0: float
    dlat: float
    dlon: float
    height_m: np.ndarray
    stated_sigma_m: float


def dem_product(terrain, rng: np.random.Generator, lat_range, lon_range, *, spacing_arcsec: float,
                error_white_m: float, error_long_m: float, error_correlation_m: float,
                stated_le90_m: float) -> DemProduct:
    """The installation's DEM of ``terrain`` over the geodetic box (rad) (M-84)."""
    d = spacing_arcsec * _ARCSEC
    la0 = math.floor(float(lat_range[0]) / d) * d
    lo0 = math.floor(float(lon_range[0]) / d) * d
    nla = int(math.ceil((float(lat_range[1]) - la0) / d)) + 2
    nlo = int(math.ceil((float(lon_range[1]) - lo0) / d)) + 2
    lat = la0 + d * np.arange(nla)
    lon = lo0 + d * np.arange(nlo)
    h = terrain.height(lat[:, None], lon[None, :])
    lat_c = 0.5 * (lat[0] + lat[-1])
    m0, n0 = radii_of_curvature(lat_c)
    if error_long_m > 0.0:
        # the correlated part on a grid of a quarter of its correlation distance, bilinear to the nodes
        step = error_correlation_m / 4.0
        ext_n, ext_e = (lat[-1] - lat[0]) * m0, (lon[-1] - lon[0]) * n0 * math.cos(lat_c)
        shape = (int(math.ceil(ext_n / step)) + 2, int(math.ceil(ext_e / step)) + 2)
        D = error_correlation_m
        # exp(-d^2 / D^2) correlation <=> spectral amplitude exp(-k^2 D^2 / 8)
        g = _spectral_field(rng, shape, step, lambda k: np.exp(-(k * D) ** 2 / 8.0))
        long = GridTerrain(lat[0], lon[0], 0.0, 0.0, step, error_long_m * g)
        h = h + long.height_local(((lat - lat[0]) * m0)[:, None],
                                  ((lon - lon[0]) * n0 * math.cos(lat_c))[None, :])
    if error_white_m > 0.0:
        h = h + rng.normal(0.0, error_white_m, h.shape)
    return DemProduct(float(la0), float(lo0), d, d, np.ascontiguousarray(h), stated_le90_m / 1.6448536269514722)


def _footprint_pattern() -> np.ndarray:
    """Unit-disc points (x, y) of the footprint's first look: the centre and rings."""
    pts = [(0.0, 0.0)]
    for r, n in ((0.08, 6), (0.17, 8), (0.3, 10), (0.45, 12), (0.62, 14), (0.8, 16), (1.0, 18)):
        a = 2.0 * math.pi * (np.arange(n) + 0.5 * (n % 2)) / n
        pts.extend(zip(r * np.cos(a), r * np.sin(a)))
    return np.array(pts)


_FOOTPRINT = _footprint_pattern()
#: searches started from the nearest points of the first look (rough ground has local minima)
_N_STARTS = 4


@njit(cache=True)
def _bilinear(h, n0, e0, sp, north, east):
    u = min(max((north - n0) / sp, 0.0), h.shape[0] - 1.0)
    v = min(max((east - e0) / sp, 0.0), h.shape[1] - 1.0)
    i = min(int(u), h.shape[0] - 2)
    j = min(int(v), h.shape[1] - 2)
    fu, fv = u - i, v - j
    a = h[i, j] + (h[i, j + 1] - h[i, j]) * fv
    b = h[i + 1, j] + (h[i + 1, j + 1] - h[i + 1, j]) * fv
    return a + (b - a) * fu


@njit(cache=True)
def _range_at(h, n0, e0, sp, north, east, alt, dn, de, inv_2r):
    d2 = dn * dn + de * de
    z = alt - _bilinear(h, n0, e0, sp, north + dn, east + de) + d2 * inv_2r
    return np.sqrt(d2 + z * z)


@njit(cache=True)
def _leading_edge_kernel(h, n0, e0, sp, north, east, alt, tan_theta, inv_2r, pattern, n_starts, tol, out):
    """(M-85) per antenna: the polar first look, then from each of its ``n_starts`` nearest
    points a pattern search (8 directions, the step halved when none improves) down to
    ``tol`` m, all in the grid's metres; the nearest point found."""
    n_p = pattern.shape[0]
    r0 = np.empty(n_p)
    for k in range(north.size):
        hn = alt[k] - _bilinear(h, n0, e0, sp, north[k], east[k])
        rad = max(hn, 0.0) * tan_theta
        r2max = rad * rad * (1.0 + 1e-12)
        r0[0] = abs(hn)
        for p in range(1, n_p):
            r0[p] = _range_at(h, n0, e0, sp, north[k], east[k], alt[k], rad * pattern[p, 0], rad * pattern[p, 1],
                              inv_2r)
        order = np.argsort(r0)
        best_all = r0[order[0]]
        for q in range(min(n_starts, n_p)):
            p = order[q]
            best, bn, be = r0[p], rad * pattern[p, 0], rad * pattern[p, 1]
            step = 0.08 * rad
            while step > tol:
                moved = False
                for a in range(-1, 2):
                    for b in range(-1, 2):
                        if a == 0 and b == 0:
                            continue
                        dn = bn + a * step
                        de = be + b * step
                        if dn * dn + de * de > r2max:
                            continue
                        r = _range_at(h, n0, e0, sp, north[k], east[k], alt[k], dn, de, inv_2r)
                        if r < best:
                            best, bn, be, moved = r, dn, de, True
                if not moved:
                    step *= 0.5
            best_all = min(best_all, best)
        out[k] = best_all


def leading_edge_range(lat, lon, h, terrain, half_angle_rad: float, *, tol_m: float = 1e-3,
                       curvature: bool = True) -> np.ndarray:
    """(M-85): the shortest range (m) from antennas at geodetic ``(lat, lon, h)`` (rad, rad, m;
    arrays of one shape) to the ground inside a beam of half-angle ``half_angle_rad`` about
    the local vertical. ``terrain``: a :class:`GridTerrain` (searched in its local metres; the
    pattern search stops when its step is below ``tol_m``) or a flat terrain (``height_m``:
    the nadir is the nearest point). ``curvature=False`` leaves out the ground's drop
    ``d^2 / 2R`` (a flat Earth: the closed forms of the tests)."""
    lat, lon, h = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (lat, lon, h)))
    if not isinstance(terrain, GridTerrain):
        return np.abs(h - terrain.height(lat, lon))
    north, east = terrain.local_ne(lat, lon)
    out = np.empty(h.size)
    _leading_edge_kernel(terrain.height_m, terrain.north0_m, terrain.east0_m, terrain.spacing_m,
                         np.ascontiguousarray(north).ravel(), np.ascontiguousarray(east).ravel(),
                         np.ascontiguousarray(h).ravel(), math.tan(half_angle_rad),
                         1.0 / (2.0 * _R_EARTH_M) if curvature else 0.0, _FOOTPRINT, _N_STARTS, float(tol_m), out)
    return out.reshape(h.shape)
