"""The compiled event loop of the main filter (:mod:`micronav.estimation.main_filter.loop_kernel`)
against the per-node oracle it replaces (``tests/reference/estimation.walk_per_node`` over the
same :class:`~micronav.estimation.main_filter.MainFilter`): bit-identical results (every output
array and every logged event), in clear sky and through every fault the filter handles. Bit
identity is the right check here, on any CPU: both paths run the same compiled kernels on the
same numbers in the same order (each hand-back to Python runs the ordinary per-node code);
only the walk over the nodes differs. Also the DEM terrain grid."""

from __future__ import annotations

import dataclasses
import math
import pickle

import numpy as np
import pytest

from micronav.estimation import main_filter as mf
from micronav.estimation.terrain_grid import TerrainGrid, grid_height
from micronav.simulation import faults

from reference import estimation as oracle
from test_faults import P0_NAV, _run, case  # noqa: F401  (the synthetic 120 s case and its runner)


def _per_node(case, obs=None, imu=None, cfg=None, hand=None, terrain=None, alt=None, P0=P0_NAV):
    """:func:`test_faults._run` through the per-node oracle (the same kernels, node by node)."""
    return oracle.run_main_filter_reference(case["imu"] if imu is None else imu, case["obs"] if obs is None else obs,
                                         alt, case["nav0"], P0, case["cfg"] if cfg is None else cfg,
                                         clock=(3.0e4, 2.0), handover_times=hand, terrain=terrain,
                                         filter_cls=mf.MainFilter)


def _both(case, **kw):
    return _run(case, **kw), _per_node(case, **kw)


def _assert_identical(a: mf.MainFilterResult, b: mf.MainFilterResult):
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.shape == y.shape, f.name
            assert np.array_equal(x, y, equal_nan=True), f"{f.name}: max diff {np.nanmax(np.abs(x - y))}"
    assert pickle.dumps(a.events) == pickle.dumps(b.events)


FAULTS = {
    "clean": lambda c: {},
    "outage": lambda c: {"obs": faults.gnss_outage(c["obs"], 30.0, 60.0)[0]},
    "outage_dropped": lambda c: {"obs": faults.gnss_outage(c["obs"], 30.0, 60.0, drop_epochs=True)[0]},
    "partial_sky": lambda c: {"obs": faults.partial_sky(c["obs"], 30.0, 40.0, keep=3)[0]},
    "step": lambda c: {"obs": faults.pseudorange_step(c["obs"], 6, 20.0, 30.0, duration_s=5.0)[0]},
    "ramp": lambda c: {"obs": faults.pseudorange_ramp(c["obs"], 4, 40.0, 0.5)[0]},
    "cycle_slip": lambda c: {"obs": faults.cycle_slip(c["obs"], 2, 60.0, cycles=-2)[0]},
    "imu_nan": lambda c: {"imu": faults.imu_nan(c["imu"], 50.0, 10)[0]},
    "imu_drop": lambda c: {"imu": faults.imu_drop(c["imu"], 50.0, 40)[0]},
    "imu_jump_back": lambda c: {"imu": faults.imu_time_jump(c["imu"], 50.0, -0.25)[0]},
    "gnss_time_jump": lambda c: {"obs": faults.gnss_time_glitch(c["obs"], 60.0, "jump", 0.5)[0]},
}


@pytest.mark.parametrize("name", sorted(FAULTS))
def test_fused_loop_is_bit_identical_to_the_python_loop(case, name):  # noqa: F811
    kw = FAULTS[name](case)
    fused, plain = _both(case, hand=[10.0, 55.55, 100.0], **kw)
    _assert_identical(fused, plain)
    assert len(fused.handover_t) == 3 and np.all(np.isfinite(fused.pos_e))


def test_fused_loop_undoes_a_nonfinite_correction_like_the_python_loop(case):  # noqa: F811
    drift = case["obs"].sat_clk_drift.copy()
    drift[500, 3] = 1e308
    obs = dataclasses.replace(case["obs"], sat_clk_drift=drift)
    fused, plain = _both(case, obs=obs)
    _assert_identical(fused, plain)


def test_fused_loop_with_altimeter_on_a_grid_terrain(case):  # noqa: F811
    """Altimeter samples at every other GNSS epoch and alone at nodes between them."""
    t = np.arange(0.05, 118.0, 0.2)
    rng = np.random.default_rng(5)
    k = np.clip(np.rint(t * 200.0).astype(int), 0, len(case["t"]) - 1)
    from micronav.core import earth

    lat, lon, h = earth.ecef_to_geodetic(case["pos"][k])
    alt = (t, np.asarray(h) - 120.0 + rng.normal(0.0, 0.5, len(t)), np.full(len(t), 0.5))
    terrain = TerrainGrid.constant(120.0)
    P0 = np.diag([1.0] * 3 + [0.01] * 3 + [1e-6] * 3)
    res = {True: mf.run_main_filter(case["imu"], case["obs"], alt, case["nav0"], P0, case["cfg"], clock=(3.0e4, 2.0),
                                    terrain=terrain),
           False: _per_node(case, alt=alt, terrain=terrain, P0=P0)}
    _assert_identical(res[True], res[False])
    assert res[True].alt_used.sum() > 500


def test_terrain_grid_bilinear_constant_and_outside():
    g = TerrainGrid(0.1, 0.2, 0.01, 0.02, np.array([[0.0, 10.0], [20.0, 40.0]]))
    # corners, edges, centre: bilinear of the four nodes
    assert g.height(0.1, 0.2) == 0.0 and g.height(0.11, 0.22) == pytest.approx(40.0)
    assert g.height(0.105, 0.2) == pytest.approx(10.0)
    assert g.height(0.105, 0.21) == pytest.approx(0.25 * (0 + 10 + 20 + 40))
    assert math.isnan(g.height(0.2, 0.2)) and math.isnan(g.height(0.1, 0.0))
    assert TerrainGrid.constant(123.5).height(1.0, -2.0) == 123.5
    np.testing.assert_array_equal(TerrainGrid.constant(7.0).height(np.zeros(4), np.ones(4)), np.full(4, 7.0))
    with pytest.raises(ValueError, match="height_m"):
        TerrainGrid(0.0, 0.0, 1.0, 1.0, np.array([[np.nan]]))
    with pytest.raises(ValueError, match="dlat"):
        TerrainGrid(0.0, 0.0, 0.0, 1.0, np.ones((2, 2)))


def test_terrain_grid_sampled_from_a_plane_reproduces_it():
    """Bilinear interpolation is exact for a function linear in lat and lon."""
    fn = lambda la, lo: 100.0 + 3.0e3 * la - 2.0e3 * lo  # noqa: E731
    g = TerrainGrid.sample(fn, 0.5, 0.51, 0.1, 0.12, 1e-3)
    rng = np.random.default_rng(1)
    la = rng.uniform(0.5, 0.51, 50)
    lo = rng.uniform(0.1, 0.12, 50)
    np.testing.assert_allclose(g.height(la, lo), fn(la, lo), rtol=0, atol=1e-9)
    assert grid_height(g.lat0, g.lon0, g.dlat, g.dlon, g.height_m, la[0], lo[0]) == pytest.approx(fn(la[0], lo[0]))
