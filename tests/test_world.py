"""The simulated world of a run (micronav.world): one run path, one set of random streams."""

from __future__ import annotations

import numpy as np
import pytest

from micronav import scenario, world
from micronav.core import earth
from micronav.core.rotations import small_angle_error


@pytest.fixture(scope="module")
def short_flight():
    scn = scenario.load("paper-1h", ["flight.duration_s=60", "sessions.max_sessions=1", "sessions.start_s=0",
                                     "flight.leg_s=40"])
    return scn, world.simulate_flight(scn, 0)


def test_streams_are_distinct_and_repeatable():
    assert len({int(s) for s in world.Stream}) == len(world.Stream)
    draws = {s: world.rng(7, 3, s).standard_normal(4) for s in world.Stream}
    for s in world.Stream:
        np.testing.assert_array_equal(draws[s], world.rng(7, 3, s).standard_normal(4))  # same key, same draws
    vals = np.array([d for d in draws.values()])
    assert len({tuple(v) for v in vals}) == len(world.Stream)  # no two purposes share a stream
    assert not np.array_equal(world.rng(7, 3, world.Stream.RADAR, 0).standard_normal(4),
                              world.rng(7, 3, world.Stream.RADAR, 1).standard_normal(4))  # per session


def test_flight_unpacks_as_the_tuple_and_is_repeatable(short_flight):
    scn, fl = short_flight
    plan, truth, ideal, measured, spec, antenna, sessions = fl
    assert sessions and measured.t[0] == truth.t[0]
    again = world.simulate_flight(scn, 0)
    np.testing.assert_array_equal(again.measured.dvel_b, measured.dvel_b)
    other = world.simulate_flight(scn, 1)  # another Monte Carlo run: another unit
    assert not np.array_equal(other.measured.dvel_b, measured.dvel_b)


def test_main_sensors_follow_the_overrides(short_flight):
    scn, fl = short_flight
    low = world.simulate_main_sensors(scn, fl.truth, 0, mask_deg=5.0)
    high = world.simulate_main_sensors(scn, fl.truth, 0, mask_deg=40.0)
    n_low = np.isfinite(low.gnss.pseudorange_m).sum(axis=1)
    n_high = np.isfinite(high.gnss.pseudorange_m).sum(axis=1)
    assert low.mask_rad == pytest.approx(np.radians(5.0)) and high.mask_rad == pytest.approx(np.radians(40.0))
    assert np.all(n_high <= n_low) and n_high.mean() < n_low.mean()
    assert low.altimeter is not None  # paper-1h has its altimeter on
    none = world.simulate_main_sensors(scn, fl.truth, 0, altimeter=False)
    assert none.altimeter is None
    np.testing.assert_array_equal(none.gnss.pseudorange_m, world.simulate_main_sensors(scn, fl.truth, 0).gnss.pseudorange_m)
    np.testing.assert_allclose(low.lever_gnss_b, np.array(scn.gnss.antenna_lever_m) - np.array(scn.geometry.imu_lever_m))


def test_initial_state_errors_have_the_scenario_sigmas(short_flight):
    """Over 400 runs the external system's initial errors have the stated sigmas (chi-square
    bound on the sample variance, 3 axes x 400 draws: +-12 % is beyond 4 sigma)."""
    scn, fl = short_flight
    m = scn.main_filter
    tr = fl.truth
    C_n_e = earth.C_n_e(tr.lat[0], tr.lon[0])
    C_e_b = world.traj_sim.trajectory_at(tr, 0).C_e_b
    dp, dv, da = [], [], []
    for run in range(400):
        pos, vel, C, P0 = world.initial_state(scn, tr, run)
        dp.append(C_n_e @ (pos - tr.pos_e[0]))
        dv.append(C_n_e @ (vel - tr.vel_e[0]))
        da.append(small_angle_error(C, C_e_b))
    for err, sigma in ((dp, m.initial_position_sigma_m), (dv, m.initial_velocity_sigma_mps),
                       (da, np.radians(m.alignment_sigma_deg))):
        ratio = np.std(np.array(err)) / sigma
        assert 0.88 < ratio < 1.12, ratio
    np.testing.assert_allclose(np.sqrt(np.diag(P0)), np.r_[np.full(3, m.initial_position_sigma_m),
                                                            np.full(3, m.initial_velocity_sigma_mps),
                                                            np.full(3, np.radians(m.alignment_sigma_deg))])
