"""Truth trajectory and ideal IMU: kinematic identities against independent finite differences.

Tiers (style.md, practice 10): closed-form geometry of turns and climbs; identities between
position, velocity, attitude and their rates by finite differences on the generated grid;
IMU increments against independent quadrature on a finer grid.
"""

import numpy as np
import pytest
from scipy.integrate import cumulative_simpson

from micronav.core import earth
from micronav.core.rotations import C_b_n_to_euler
from micronav.core.units import DEG
from micronav.simulation.trajectory import (
    Climb,
    FlightPlan,
    SpeedChange,
    Straight,
    TrueTrajectory,
    Turn,
    breakpoints,
    generate_trajectory,
    leg_intervals,
    lever_point,
    mapping_flight,
    plan_duration,
    segment_bounds,
    trajectory_at,
)

LAT, LON, H = 55.75 * DEG, 37.6 * DEG, 6000.0
RATE = 200.0
DT = 1.0 / RATE


def _plan():
    return FlightPlan(
        LAT, LON, H, 200.0, 30.0 * DEG,
        [
            Straight(20.0),
            Turn(np.pi, 30.0 * DEG, 5.0),  # right 180
            Straight(10.0),
            Climb(300.0, 15.0, 8.0),
            Straight(10.0),
            SpeedChange(-20.0, 1.5, 3.0),
            Straight(10.0),
            Turn(-np.pi / 2, 25.0 * DEG, 5.0),  # left 90 at 180 m/s
            Straight(30.0),
        ],
    )  # fmt: skip


@pytest.fixture(scope="module")
def flight():
    plan = _plan()
    traj, imu = generate_trajectory(plan, RATE, t_start=100.0)
    return plan, traj, imu


def _d5(x, h):
    """Five-point central derivative along axis 0 (error h^4/30 x^(5) on smooth stretches)."""
    return (x[:-4] - 8.0 * x[1:-3] + 8.0 * x[3:-1] - x[4:]) / (12.0 * h)


def _far_from_breakpoints(t, bp, half_width):
    return np.min(np.abs(t[:, None] - bp[None, :]), axis=1) > half_width


def _rate_from_dcm(C, h):
    """omega with dC/dt = C [omega x] (C = C_x_b, omega of b relative to x, in b)."""
    W = np.swapaxes(C[2:-2], -1, -2) @ _d5(C, h)
    return 0.5 * np.stack([W[:, 2, 1] - W[:, 1, 2], W[:, 0, 2] - W[:, 2, 0], W[:, 1, 0] - W[:, 0, 1]], axis=-1)


def _segment_index_range(traj, plan, i, t_start=100.0):
    b = segment_bounds(plan) + t_start
    k0 = int(np.searchsorted(traj.t, b[i] - 1e-9))
    k1 = int(np.searchsorted(traj.t, b[i + 1] + 1e-9)) - 1
    return k0, k1


# ----------------------------------------------------------------------------------------


def test_grid_shapes_and_attitude_consistency(flight):
    plan, traj, imu = flight
    n = int(np.floor(plan_duration(plan) * RATE + 1e-6))
    assert isinstance(traj, TrueTrajectory)
    assert len(traj) == n + 1 and len(imu) == n
    np.testing.assert_array_equal(imu.t, traj.t)
    np.testing.assert_allclose(np.diff(traj.t), DT, rtol=0, atol=1e-12)
    assert traj.t[0] == 100.0
    for name in ("pos_e", "vel_e", "vel_n", "euler", "omega_ib_b", "f_b", "acc_n"):
        assert getattr(traj, name).shape == (n + 1, 3), name
    C = traj.C_n_b
    np.testing.assert_allclose(np.swapaxes(C, 1, 2) @ C, np.broadcast_to(np.eye(3), C.shape), atol=1e-14)
    psi, theta, gamma = C_b_n_to_euler(np.swapaxes(C, 1, 2))
    np.testing.assert_allclose(np.stack([psi, theta, gamma], -1), traj.euler, atol=1e-13)
    # geodetic and ECEF agree; vel_e is vel_n rotated
    np.testing.assert_allclose(earth.geodetic_to_ecef(traj.lat, traj.lon, traj.h), traj.pos_e, atol=1e-8)
    C_n_e = earth.C_n_e(traj.lat, traj.lon)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", C_n_e, traj.vel_e), traj.vel_n, atol=1e-11)
    # start state is the plan's
    assert abs(traj.lat[0] - LAT) < 1e-15 and abs(traj.h[0] - H) < 1e-12
    assert abs(np.linalg.norm(traj.vel_n[0]) - 200.0) < 1e-12


def test_position_is_the_integral_of_velocity(flight):
    plan, traj, _ = flight
    # over the whole 307 s flight, to micrometres (Simpson on the 200 Hz samples)
    disp = cumulative_simpson(traj.vel_e, x=traj.t, axis=0, initial=0.0)
    assert np.max(np.abs(traj.pos_e - traj.pos_e[0] - disp)) < 1e-6  # m
    # locally: 5-point derivative of position; the bound is set by rounding of |pos_e| ~ 6.4e6 m
    err = _d5(traj.pos_e, DT) - traj.vel_e[2:-2]
    assert np.max(np.abs(err)) < 2e-6  # m/s
    # height rate is the up velocity
    assert np.max(np.abs(_d5(traj.h, DT) - traj.vel_n[2:-2, 1])) < 2e-6


def test_attitude_derivative_matches_body_rates(flight):
    plan, traj, _ = flight
    far = _far_from_breakpoints(traj.t[2:-2], breakpoints(plan, 100.0), 2.5 * DT)
    assert far.sum() > 0.99 * far.size
    # relative to n
    w = _rate_from_dcm(traj.C_n_b, DT)
    assert np.max(np.abs(w - traj.omega_nb_b[2:-2])[far]) < 1e-10  # rad/s
    # relative to the Earth: tests the transport rate (sign and size, ~3e-5 rad/s here)
    w = _rate_from_dcm(traj.C_e_b, DT)
    assert np.max(np.abs(w - traj.omega_eb_b[2:-2])[far]) < 1e-10
    # relative to inertial space, C_i_e = R_z(-Omega t) as an active rotation
    a = earth.OMEGA_E * traj.t
    c, s, z, o = np.cos(a), np.sin(a), np.zeros_like(a), np.ones_like(a)
    C_i_e = np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)
    w = _rate_from_dcm(C_i_e @ traj.C_e_b, DT)
    assert np.max(np.abs(w - traj.omega_ib_b[2:-2])[far]) < 1e-10
    # near the breakpoints the stencil sees the kink in omega, still bounded
    assert np.max(np.abs(w - traj.omega_ib_b[2:-2])) < 3e-4


def test_specific_force_matches_ecef_finite_difference(flight):
    plan, traj, _ = flight
    far = _far_from_breakpoints(traj.t[2:-2], breakpoints(plan, 100.0), 2.5 * DT)
    a_e = _d5(traj.vel_e, DT) + 2.0 * np.cross(earth.OMEGA_IE_E, traj.vel_e[2:-2])
    f_e = a_e - earth.gravity_e(traj.pos_e[2:-2])
    f_b_e = np.einsum("nij,nj->ni", traj.C_e_b[2:-2], traj.f_b[2:-2])
    assert np.max(np.abs(f_e - f_b_e)[far]) < 1e-9  # m/s^2
    assert np.max(np.abs(f_e - f_b_e)) < 1e-5
    # n-frame components: acc_n is the derivative of vel_n
    assert np.max(np.abs(_d5(traj.vel_n, DT) - traj.acc_n[2:-2])[far]) < 1e-9


def test_straight_level_flight_closed_form(flight):
    plan, traj, _ = flight
    k0, k1 = _segment_index_range(traj, plan, 0)
    sl = slice(k0, k1 + 1)
    np.testing.assert_array_equal(traj.omega_nb_b[sl], 0.0)
    np.testing.assert_allclose(traj.euler[sl, 0], -30.0 * DEG, atol=1e-15)
    np.testing.assert_allclose(traj.euler[sl, 1], 2.0 * DEG, atol=1e-15)  # angle of attack
    np.testing.assert_allclose(traj.euler[sl, 2], 0.0, atol=1e-15)
    # f_b ~ g (sin aoa, cos aoa, 0) up to Coriolis/transport terms (< 0.05 m/s^2)
    g = np.linalg.norm(earth.gravity_n(traj.lat[k0], traj.lon[k0], traj.h[k0]))
    f_ref = g * np.array([np.sin(2.0 * DEG), np.cos(2.0 * DEG), 0.0])
    assert np.max(np.abs(traj.f_b[sl] - f_ref)) < 0.05
    # the gyro sees the Earth and transport rates only
    w_in = earth.earth_rate_n(traj.lat[sl]) + earth.transport_rate_n(traj.lat[sl], traj.h[sl], traj.vel_n[sl])
    w_b = np.einsum("nji,nj->ni", traj.C_n_b[sl], w_in)
    np.testing.assert_allclose(traj.omega_ib_b[sl], w_b, atol=1e-18)


def _track(traj):
    return np.unwrap(np.arctan2(traj.vel_n[:, 2], traj.vel_n[:, 0]))


def test_turn_geometry(flight):
    plan, traj, _ = flight
    chi = _track(traj)
    k0, k1 = _segment_index_range(traj, plan, 1)  # right 180, bank 30 deg
    assert abs(chi[k1] - chi[k0] - np.pi) < 1e-9
    # left 90 deg
    j0, j1 = _segment_index_range(traj, plan, 7)
    assert abs(chi[j1] - chi[j0] + np.pi / 2) < 1e-9
    # bank follows tan(bank) = V chi_dot / g everywhere (chi_dot by finite differences)
    V = np.linalg.norm(traj.vel_n, axis=1)
    chi_dot = _d5(chi, DT)
    err = np.abs(traj.euler[2:-2, 2] - np.arctan(V[2:-2] * chi_dot / plan.g_turn))
    far = _far_from_breakpoints(traj.t[2:-2], breakpoints(plan, 100.0), 2.5 * DT)
    assert np.max(err[far]) < 1e-10  # rad
    assert np.max(err) < 1e-6  # stencils straddling a breakpoint see the jump of d3chi/dt3
    # in the hold the bank is the requested one: right turn banks right (gamma > 0)
    mid = (k0 + k1) // 2
    assert abs(traj.euler[mid, 2] - 30.0 * DEG) < 1e-12
    assert abs(traj.euler[(j0 + j1) // 2, 2] + 25.0 * DEG) < 1e-12
    # turn radius V / chi_dot = V^2 / (g tan bank): 180-deg turn displaces by the diameter
    R = 200.0**2 / (plan.g_turn * np.tan(30.0 * DEG))
    assert abs(traj.C_n_b[mid][1] @ traj.omega_nb_b[mid] + 200.0 / R) < 1e-12  # psi_dot = -chi_dot
    # velocities before and after are antiparallel
    v0, v1 = traj.vel_n[k0], traj.vel_n[k1]
    assert abs(v0 @ v1 / (v0 @ v0) + 1.0) < 1e-12


def test_climb_reaches_height_and_levels_off(flight):
    plan, traj, _ = flight
    k0, k1 = _segment_index_range(traj, plan, 3)
    b = segment_bounds(plan)
    # segment bounds are not on the grid: evaluate the end heights through the straight legs
    # around the climb, where the height is constant
    h_before = traj.h[k0 - 1]
    h_after = traj.h[k1 + 1]
    assert abs(h_after - h_before - 300.0) < 1e-6  # m
    assert abs(np.max(traj.vel_n[k0:k1, 1]) - 15.0) < 1e-9  # hold at the requested rate
    np.testing.assert_allclose(traj.vel_n[k1 + 1 : k1 + 100, 1], 0.0, atol=1e-12)
    fpa = np.arcsin(traj.vel_n[:, 1] / np.linalg.norm(traj.vel_n, axis=1))
    np.testing.assert_allclose(traj.euler[:, 1], fpa + plan.angle_of_attack, atol=1e-13)
    assert b[4] - b[3] > 16.0  # hold of (300 - transitions) / 15 m/s plus 2 x 8 s


def test_speed_change_and_small_manoeuvres():
    plan = FlightPlan(
        LAT, LON, H, 200.0, 0.0,
        [SpeedChange(0.5, 1.0, 2.0), Turn(1.0 * DEG, 30.0 * DEG, 3.0), Climb(-5.0, 10.0, 5.0), Straight(1.0)],
    )  # fmt: skip
    traj, _ = generate_trajectory(plan, 100.0)
    # reduced peaks (no hold) still give the exact changes
    assert abs(np.linalg.norm(traj.vel_n[-1]) - 200.5) < 1e-12
    chi = _track(traj)
    assert abs(chi[-1] - chi[0] - 1.0 * DEG) < 1e-12
    assert abs(traj.h[-1] - (H - 5.0)) < 1e-7
    assert np.max(np.abs(traj.euler[:, 2])) < 30.0 * DEG


def _short_plan():
    return FlightPlan(
        LAT, LON, H, 200.0, 30.0 * DEG,
        [
            Straight(1.0),
            Turn(10.0 * DEG, 30.0 * DEG, 2.0),
            Straight(0.5),
            Climb(40.0, 15.0, 2.0),
            SpeedChange(4.0, 2.0, 1.0),
            Turn(-5.0 * DEG, 20.0 * DEG, 1.5),
        ],
    )  # fmt: skip


def test_imu_increments_against_fine_grid_quadrature():
    plan = _short_plan()
    coarse_traj, coarse = generate_trajectory(plan, 200.0)
    m = 16
    fine_traj, fine = generate_trajectory(plan, 200.0 * m)
    n = len(coarse)
    assert len(fine) >= m * n
    np.testing.assert_array_equal(fine.t[: m * n + 1 : m], coarse.t)
    # breakpoints fall inside coarse intervals (they are off the grid): the split is exercised
    bp = breakpoints(plan)
    assert np.sum(np.abs(bp * 200.0 - np.round(bp * 200.0)) > 1e-6) >= 10
    k_bp = np.unique(np.searchsorted(coarse.t, bp, side="right") - 1)
    smooth = np.ones(n, dtype=bool)
    smooth[k_bp[k_bp < n]] = False
    wts = np.ones(m + 1)
    wts[1:-1:2], wts[2:-1:2] = 4.0, 2.0
    wts *= (1.0 / (200.0 * m)) / 3.0
    idx = np.arange(n)[:, None] * m + np.arange(m + 1)[None, :]
    for inc, rate in (("dtheta_b", "omega_ib_b"), ("dvel_b", "f_b")):
        c = getattr(coarse, inc)
        # 1) the fine increments sum to the coarse ones (Lobatto rule and breakpoint splits)
        s = getattr(fine, inc)[: m * n].reshape(n, m, 3).sum(axis=1)
        assert np.max(np.abs(s - c)) < 1e-15  # rad or m/s
        # 2) independent: composite Simpson (the Richardson-extrapolated trapezoid) of the
        #    rates sampled on the 16x grid. Without a breakpoint inside the interval its error
        #    is dt_f^4/180 |r^(4)| dt ~ 1e-15; where a breakpoint (a kink of the rate) falls
        #    inside, Simpson itself drops to O(dt_f^2 jump) ~ 4e-9.
        r = getattr(fine_traj, rate)[: m * n + 1]
        simpson = np.einsum("j,njk->nk", wts, r[idx])
        err = np.abs(simpson - c)
        assert np.max(err[smooth]) < 1e-13  # rad or m/s
        assert np.max(err) < 1e-8
        # the trapezoid alone agrees to its own truncation, dt_f^2/12 |r''| dt <~ 1e-8
        trap = (0.5 * (r[:-1] + r[1:]) / (200.0 * m)).reshape(n, m, 3).sum(axis=1)
        assert np.max(np.abs(trap - c)) < 2e-8


def test_lever_point_kinematics(flight):
    plan, traj, _ = flight
    sl = slice(6000, 10000)  # inside the hold of the 180-deg turn (no breakpoint)
    sub = trajectory_at(traj, sl)
    t = sub.t
    w = 2 * np.pi * 0.5
    lever = np.array([3.0, -1.0, 0.5]) + np.outer(np.sin(w * t), [0.0, 0.1, 0.2])
    lever_dot = np.outer(w * np.cos(w * t), [0.0, 0.1, 0.2])
    pos, vel = lever_point(sub, lever, lever_dot)
    assert np.max(np.abs(_d5(pos, DT) - vel[2:-2])) < 2e-6
    np.testing.assert_allclose(np.linalg.norm(pos - sub.pos_e, axis=1), np.linalg.norm(lever, axis=1), atol=1e-8)
    # a fixed lever: velocity differs from B's by the rotation only
    pos0, vel0 = lever_point(sub, [3.0, -1.0, 0.5])
    assert np.max(np.abs(_d5(pos0, DT) - vel0[2:-2])) < 2e-6
    assert np.max(np.linalg.norm(vel0 - sub.vel_e, axis=1)) > 0.01  # the turn rate is visible
    # single epoch
    p1, v1 = lever_point(trajectory_at(traj, 6100), [3.0, -1.0, 0.5])
    np.testing.assert_allclose(p1, pos0[100], atol=1e-9)
    np.testing.assert_allclose(v1, vel0[100], atol=1e-12)


def test_lever_point_needs_rates():
    from micronav.core.types import Trajectory

    plan = FlightPlan(LAT, LON, H, 200.0, 0.0, [Straight(1.0)])
    traj, _ = generate_trajectory(plan, 10.0)
    plain = Trajectory(traj.t, traj.pos_e, traj.vel_e, traj.vel_n, traj.lat, traj.lon, traj.h, traj.C_n_b, traj.euler)
    with pytest.raises(TypeError, match="omega_eb_b"):
        lever_point(plain, [1.0, 0.0, 0.0])
    p, _ = lever_point(plain, [1.0, 0.0, 0.0], omega_eb_b=traj.omega_eb_b)
    np.testing.assert_allclose(p, lever_point(traj, [1.0, 0.0, 0.0])[0])


def test_mapping_flight_plan():
    plan = mapping_flight()
    assert abs(plan_duration(plan) - 3600.0) < 1e-9
    legs = leg_intervals(plan, t_start=10.0)
    assert legs[0] == (10.0, 260.0)  # 50 km at 200 m/s
    assert all(abs((b - a) - 250.0) < 1e-9 for a, b in legs[:-1])
    turns = [s for s in plan.segments if isinstance(s, Turn)]
    assert [np.sign(s.heading_change) for s in turns[:4]] == [1, -1, 1, -1]  # lawnmower
    box = mapping_flight(turn_angle=np.pi / 2, duration=1800.0)
    assert abs(plan_duration(box) - 1800.0) < 1e-9
    assert all(s.heading_change == np.pi / 2 for s in box.segments if isinstance(s, Turn))


def test_mapping_flight_legs_are_parallel_and_offset_by_the_turn_diameter():
    plan = mapping_flight(leg_length=10e3, duration=400.0, h=6000.0)
    traj, _ = generate_trajectory(plan, 20.0)
    (a0, b0), (a1, b1) = leg_intervals(plan)[:2]
    k_end0 = int(np.searchsorted(traj.t, b0 + 1e-9)) - 1
    k_start1 = int(np.searchsorted(traj.t, a1 - 1e-9))
    v0, v1 = traj.vel_n[k_end0], traj.vel_n[k_start1]
    assert abs(v0 @ v1 / (v0 @ v0) + 1.0) < 1e-9
    # cross-track offset ~ 2 V^2 / (g tan bank) plus the roll-in/out drift (a few %)
    d_n = earth.C_n_e(traj.lat[k_end0], traj.lon[k_end0]) @ (traj.pos_e[k_start1] - traj.pos_e[k_end0])
    D = 2.0 * 200.0**2 / (plan.g_turn * np.tan(25.0 * DEG))
    assert abs(abs(d_n[2]) - D) < 0.05 * D


def test_validation_messages():
    with pytest.raises(ValueError, match="Straight.duration"):
        Straight(0.0)
    with pytest.raises(ValueError, match="Turn.bank"):
        Turn(np.pi, 85.0 * DEG)
    with pytest.raises(ValueError, match="Climb.rate"):
        Climb(100.0, -1.0)
    with pytest.raises(ValueError, match="segments"):
        FlightPlan(LAT, LON, H, 200.0, 0.0, [])
    with pytest.raises(ValueError, match=r"Climb.rate must be < V"):
        generate_trajectory(FlightPlan(LAT, LON, H, 50.0, 0.0, [Climb(100.0, 60.0)]))
    with pytest.raises(ValueError, match="non-positive"):
        generate_trajectory(FlightPlan(LAT, LON, H, 50.0, 0.0, [SpeedChange(-60.0)]))


# --------------------------------------------------------------------------------------
# the lazy truth (generate_trajectory(..., lazy=True), the pipeline's): the same values
# --------------------------------------------------------------------------------------


def test_lazy_truth_has_the_stored_truths_values_bit_for_bit():
    import dataclasses
    import pickle

    from micronav.simulation.trajectory import LAZY_FIELDS, is_deferred

    plan = _plan()
    full, imu = generate_trajectory(plan, 50.0, t_start=100.0)
    lazy, imu_l = generate_trajectory(plan, 50.0, t_start=100.0, lazy=True)
    np.testing.assert_array_equal(imu_l.dtheta_b, imu.dtheta_b)
    np.testing.assert_array_equal(imu_l.dvel_b, imu.dvel_b)
    assert all(is_deferred(lazy, f) for f in LAZY_FIELDS) and not any(is_deferred(full, f) for f in LAZY_FIELDS)
    for f in ("t", "pos_e", "vel_e", "vel_n", "lat", "lon", "h", "C_n_b", "omega_eb_b"):
        np.testing.assert_array_equal(getattr(lazy, f), getattr(full, f))
    np.testing.assert_array_equal(lazy.C_e_b, full.C_e_b)
    n = len(full.t)
    # restrictions stay deferred and evaluate to the restricted arrays
    for k in (7, -1, n - 1, slice(3, 400, 4), slice(None, None, -5), np.array([0, 5, 5, 2]), np.arange(n) % 3 == 0):
        sub = trajectory_at(lazy, k)
        assert all(is_deferred(sub, f) for f in LAZY_FIELDS)
        for f in dataclasses.fields(full):
            np.testing.assert_array_equal(getattr(sub, f.name), np.asarray(getattr(full, f.name))[k], err_msg=f.name)
    twice = trajectory_at(trajectory_at(lazy, slice(10, 300)), np.array([4, 0, 17]))
    np.testing.assert_array_equal(twice.f_b, full.f_b[10:300][[4, 0, 17]])
    # pickling keeps a deferral
    back = pickle.loads(pickle.dumps(lazy))
    assert is_deferred(back, "acc_n")
    np.testing.assert_array_equal(back.acc_n, full.acc_n)
    # the first read evaluates all of them and keeps them
    np.testing.assert_array_equal(lazy.omega_ib_b, full.omega_ib_b)
    assert not any(is_deferred(lazy, f) for f in LAZY_FIELDS)
    for f in LAZY_FIELDS:
        np.testing.assert_array_equal(getattr(lazy, f), getattr(full, f))
    assert -np.pi <= lazy.euler[:, 0].min() and lazy.euler[:, 0].max() < np.pi
    with pytest.raises(dataclasses.FrozenInstanceError):
        lazy.f_b = full.f_b


def test_truth_does_not_depend_on_the_chunk():
    plan = _plan()
    ref, imu = generate_trajectory(plan, 50.0)
    for chunk in (1, 37, 100000):
        traj, imu_c = generate_trajectory(plan, 50.0, chunk=chunk)
        for f in ("pos_e", "vel_e", "C_n_b", "euler", "omega_eb_b", "omega_ib_b", "f_b", "acc_n"):
            np.testing.assert_array_equal(getattr(traj, f), getattr(ref, f))
        np.testing.assert_array_equal(imu_c.dtheta_b, imu.dtheta_b)
        np.testing.assert_array_equal(imu_c.dvel_b, imu.dvel_b)
    with pytest.raises(ValueError, match="chunk"):
        generate_trajectory(plan, 50.0, chunk=0)
