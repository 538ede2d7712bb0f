"""Terrain with relief, the installation's DEM and the altimeter's leading edge (issue 10;
docs/world.md, switches ``terrain_dem`` and ``altimeter_footprint``; docs/model.md (M-83)-(M-85))."""

from __future__ import annotations

import math

import numpy as np
import pytest

from micronav import scenario
from micronav.core.earth import radii_of_curvature
from micronav.simulation import altimeter as alt_sim
from micronav.simulation import dem
from micronav.simulation.terrain import FlatTerrain

LAT0, LON0 = math.radians(55.4), math.radians(38.5)


def _plane(slope_n: float, slope_e: float, base_m: float = 100.0, half_m: float = 4000.0, step_m: float = 500.0):
    """A tilted plane as a grid (bilinear interpolation of a plane is the plane)."""
    x = np.arange(-half_m, half_m + 1.0, step_m)
    return dem.GridTerrain(LAT0, LON0, -half_m, -half_m, step_m, base_m + slope_n * x[:, None] + slope_e * x[None, :])


@pytest.mark.parametrize("slope_n, slope_e", [(0.0, 0.0), (0.05, 0.0), (0.0, -0.2), (0.1, 0.1)])
def test_leading_edge_over_a_plane_is_the_perpendicular_distance(slope_n, slope_e):
    # the nearest point of a plane z = s . x from a point at height A above its foot at x = 0:
    # the perpendicular distance A / sqrt(1 + |s|^2), when its foot lies inside the beam
    height = 6000.0
    r = dem.leading_edge_range(LAT0, LON0, 100.0 + height, _plane(slope_n, slope_e), math.radians(20.0),
                               curvature=False)
    s2 = slope_n**2 + slope_e**2
    assert r == pytest.approx(height / math.sqrt(1.0 + s2), abs=1e-6)


def test_leading_edge_beyond_the_beam_is_at_its_edge():
    # slope 0.5 = 26.6 deg > the 20 deg half-angle: the foot x* = A s / (1 + s^2) = 0.4 A lies
    # outside the footprint radius R = A tan 20 deg = 0.364 A, so the nearest point in the beam
    # is on its edge, uphill: r = sqrt(R^2 + (A - s R)^2)
    height, s = 6000.0, 0.5
    R = height * math.tan(math.radians(20.0))
    r = dem.leading_edge_range(LAT0, LON0, 100.0 + height, _plane(s, 0.0), math.radians(20.0), curvature=False)
    assert r == pytest.approx(math.sqrt(R**2 + (height - s * R) ** 2), abs=1e-3)


def test_leading_edge_over_flat_ground_is_the_nadir_height_with_or_without_curvature():
    g = _plane(0.0, 0.0)
    for curv in (True, False):
        assert dem.leading_edge_range(LAT0, LON0, 6100.0, g, math.radians(25.0), curvature=curv) == pytest.approx(
            6000.0, abs=1e-9)
    # a flat terrain model: the nadir itself
    assert dem.leading_edge_range(LAT0, LON0, 6100.0, FlatTerrain(100.0), 0.3) == pytest.approx(6000.0, abs=1e-9)


def test_leading_edge_finds_the_global_nearest_point_of_a_rough_terrain():
    # against a brute-force search of the footprint on a 20 m lattice (an independent reference)
    rng = np.random.default_rng(5)
    g = dem.fractal_terrain(rng, LAT0, LON0, (-6000.0, 6000.0), (-6000.0, 6000.0), spacing_m=45.0, mean_m=150.0,
                            rms_m=60.0, hurst=0.8, outer_scale_m=20000.0)
    m0, n0 = radii_of_curvature(LAT0)
    north = rng.uniform(-1500.0, 1500.0, 12)
    east = rng.uniform(-1500.0, 1500.0, 12)
    lat, lon = LAT0 + north / m0, LON0 + east / (n0 * math.cos(LAT0))
    alt = np.full(12, 2500.0)
    theta = math.radians(15.0)
    r = dem.leading_edge_range(lat, lon, alt, g, theta, curvature=False)
    grid = np.arange(-1000.0, 1000.1, 20.0)
    dn, de = np.meshgrid(grid, grid, indexing="ij")
    misses = 0
    for k in range(12):
        nn, ee = g.local_ne(lat[k], lon[k])
        rad = (alt[k] - g.height_local(nn, ee)) * math.tan(theta)
        inside = dn**2 + de**2 <= rad**2
        rr = np.sqrt(dn**2 + de**2 + (alt[k] - g.height_local(nn + dn, ee + de)) ** 2)[inside]
        brute = rr.min()
        # the search is never worse than the lattice by more than the lattice's own error
        # (a 10 m miss of the true nearest point costs at most ~10^2 / (2 r) + slope x 10 m)
        assert r[k] <= brute + 1e-6, (k, r[k], brute)
        misses += r[k] < brute - 5.0
    assert misses == 0


def test_fractal_terrain_has_the_hurst_exponent_it_is_drawn_with():
    # (M-83): on scales well below the outer scale the structure function grows as d^(2H)
    rng = np.random.default_rng(11)
    for hurst in (0.5, 0.8):
        g = dem.fractal_terrain(rng, LAT0, LON0, (0.0, 45000.0), (0.0, 45000.0), spacing_m=45.0, mean_m=0.0,
                                rms_m=100.0, hurst=hurst, outer_scale_m=1e6)
        h = g.height_m
        lags = np.array([2, 4, 8, 16, 32])
        sf = [np.mean((h[:, lag:] - h[:, :-lag]) ** 2) + np.mean((h[lag:, :] - h[:-lag, :]) ** 2) for lag in lags]
        slope = np.polyfit(np.log(lags), np.log(sf), 1)[0]
        assert slope == pytest.approx(2.0 * hurst, abs=0.15)
        assert h.std() == pytest.approx(100.0, rel=1e-9)


def test_dem_errors_have_the_drawn_statistics():
    rng = np.random.default_rng(3)
    g = dem.fractal_terrain(rng, LAT0, LON0, (-30000.0, 30000.0), (-30000.0, 30000.0), spacing_m=45.0, mean_m=200.0,
                            rms_m=50.0, hurst=0.8, outer_scale_m=20000.0)
    box = 20000.0
    m0, n0 = radii_of_curvature(LAT0)
    d = dem.dem_product(g, np.random.default_rng(4), (LAT0 - box / m0, LAT0 + box / m0),
                        (LON0 - box / (n0 * math.cos(LAT0)), LON0 + box / (n0 * math.cos(LAT0))),
                        spacing_arcsec=3.0, error_white_m=2.5, error_long_m=3.5, error_correlation_m=10000.0,
                        stated_le90_m=16.0)
    lat = d.lat0 + d.dlat * np.arange(d.height_m.shape[0])
    lon = d.lon0 + d.dlon * np.arange(d.height_m.shape[1])
    err = d.height_m - g.height(lat[:, None], lon[None, :])
    # the white part from the difference of neighbours (the long part is smooth over 53 m)
    white = np.std(np.diff(err, axis=1)) / math.sqrt(2.0)
    assert white == pytest.approx(2.5, rel=0.05)
    # the long part: a 40 km box holds only ~16 independent 10 km patches, hence the wide bound
    assert np.sqrt(max(err.var() - white**2, 0.0)) == pytest.approx(3.5, rel=0.5)
    assert d.stated_sigma_m == pytest.approx(16.0 / 1.6449, rel=1e-4)  # LE90 -> 1 sigma


def test_altimeter_with_a_beam_over_flat_ground_measures_the_nadir_height():
    t = np.linspace(0.0, 2.0, 401)
    pos = np.array([[3.6e6, 2.9e6, 5.2e6]]) * np.ones((401, 1))
    vel = np.zeros((401, 3))
    base = alt_sim.AltimeterConfig(noise_m=0.0, noise_rel=0.0)
    a = alt_sim.simulate_altimeter(pos, vel, t, base, np.random.default_rng(0), FlatTerrain(50.0))
    b = alt_sim.simulate_altimeter(pos, vel, t, alt_sim.AltimeterConfig(noise_m=0.0, noise_rel=0.0,
                                                                        beam_half_angle_rad=0.35),
                                   np.random.default_rng(0), FlatTerrain(50.0))
    np.testing.assert_allclose(b.height_m, a.height_m, rtol=0, atol=1e-9)


def test_world_switches_off_give_flat_terrain_and_no_dem():
    from micronav import world

    scn = scenario.load("paper-1h", ["flight.duration_s=200", "sessions.start_s=0"])
    f = world.simulate_flight(scn)
    ground, product = world.terrain_and_dem(scn, f.truth)
    assert isinstance(ground, FlatTerrain) and product is None


def test_the_estimators_get_the_dem_not_the_truth():
    from micronav import world

    scn = scenario.load("paper-1h", ["flight.duration_s=200", "sessions.start_s=0", "world.terrain_dem=true"])
    f = world.simulate_flight(scn)
    ground, product = world.terrain_and_dem(scn, f.truth)
    lat = product.lat0 + product.dlat * np.arange(product.height_m.shape[0])
    lon = product.lon0 + product.dlon * np.arange(product.height_m.shape[1])
    err = product.height_m - ground.height(lat[:, None], lon[None, :])
    assert 2.0 < err.std() < 8.0  # the DEM's errors, not zero
    # the DEM covers the flight with the footprint's margin
    assert product.lat0 < f.truth.lat.min() and lat[-1] > f.truth.lat.max()
    assert product.lon0 < f.truth.lon.min() and lon[-1] > f.truth.lon.max()


@pytest.mark.parametrize("key, value", [("world.terrain_hurst", "1.5"), ("world.altimeter_beam_half_angle_deg", "0"),
                                        ("world.dem_error_white_m", "-1")])
def test_bad_terrain_values_are_one_line_errors(key, value):
    with pytest.raises(Exception) as exc:
        scenario.load("paper-1h", [f"{key}={value}"])
    msg = str(exc.value)
    assert key.split(".")[1] in msg and "\n" not in msg.strip()
