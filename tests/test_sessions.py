"""Mapping sessions: placement on the legs, scene geometry, LOS and eq. (1), docs/model.md (M-30)."""

import numpy as np
import pytest

from micronav.core import earth
from micronav.core.units import DEG
from micronav.simulation.sessions import (
    AntennaMotion,
    Session,
    apc_trajectory,
    los_angles,
    los_b,
    los_from_angles,
    los_velocity,
    plan_sessions,
    scene_centre,
)
from micronav.simulation.trajectory import (
    breakpoints,
    generate_trajectory,
    leg_intervals,
    lever_point,
    mapping_flight,
    trajectory_at,
)

RATE = 50.0
T_START = 1000.0
LEVER_IMU = np.array([1.5, -0.4, 0.2])  # l: IMU from O
ANTENNA = AntennaMotion(lever_b=[4.0, -0.8, 0.3], scan_amplitude_b=[0.0, 0.0, 0.05], scan_frequency_hz=0.2)


@pytest.fixture(scope="module")
def flight():
    plan = mapping_flight(leg_length=20e3, duration=700.0)  # 100 s legs, 180-deg turns
    traj, imu = generate_trajectory(plan, RATE, t_start=T_START)
    return plan, traj, imu


def _apc_and_track(traj, k, antenna=ANTENNA, lever_imu=LEVER_IMU):
    at = trajectory_at(traj, k)
    apc, _ = apc_trajectory(at, antenna, lever_imu)
    return apc, np.arctan2(at.vel_n[2], at.vel_n[0])


def _look_angles(apc_e, scene_e, track):
    lat, lon, _ = earth.ecef_to_geodetic(apc_e)
    u = earth.C_n_e(lat, lon) @ (scene_e - apc_e)
    u = u / np.linalg.norm(u)
    depression = -np.arcsin(u[1])
    az = np.arctan2(u[2], u[0])
    rel = (az - track + np.pi) % (2 * np.pi) - np.pi  # +pi/2 is broadside right
    return depression, rel


def test_sessions_lie_on_legs_back_to_back(flight):
    plan, traj, imu = flight
    sessions = plan_sessions(traj, plan, antenna=ANTENNA, lever_imu_b=LEVER_IMU)
    legs = leg_intervals(plan, t_start=T_START)
    assert len(legs) == 3 and len(sessions) == 9 + 9 + 19  # 100 s, 100 s, 215.2 s legs
    bp = breakpoints(plan, T_START)
    for i, s in enumerate(sessions):
        assert isinstance(s, Session) and s.index == i
        assert abs(s.duration - 11.0) < 1e-9 and s.k1 - s.k0 == 550
        assert traj.t[s.k0] == s.t0 and traj.t[s.k1] == s.T
        ta, tb = legs[s.leg]
        assert ta - 1e-9 <= s.t0 and s.T <= tb + 1e-9
        # no transition inside: no breakpoint strictly inside, body fixed in n
        assert not np.any((bp > s.t0 + 1e-9) & (bp < s.T - 1e-9))
        np.testing.assert_array_equal(traj.omega_nb_b[s.k0 : s.k1 + 1], 0.0)
        assert imu.slice(s.k0, s.k1).t[0] == s.t0 and len(imu.slice(s.k0, s.k1)) == 550
    for a, b in zip(sessions[:-1], sessions[1:]):
        assert b.k0 >= a.k1  # no overlap
        if a.leg == b.leg:
            assert b.k0 == a.k1  # back to back
    # as many sessions as fit on each leg
    for j, (ta, tb) in enumerate(legs):
        n_leg = sum(s.leg == j for s in sessions)
        assert n_leg == int(np.floor((tb - ta) / 11.0 + 1e-9)) or n_leg == int(np.floor((tb - ta) / 11.0)) - 1


def test_sessions_from_explicit_intervals_and_margin(flight):
    plan, traj, _ = flight
    legs = leg_intervals(plan, t_start=T_START)
    s1 = plan_sessions(traj, legs[:2], margin=5.0)
    assert {s.leg for s in s1} == {0, 1}
    for s in s1:
        ta, tb = legs[s.leg]
        assert s.t0 >= ta + 5.0 - 1e-9 and s.T <= tb - 5.0 + 1e-9
    assert sum(s.leg == 0 for s in s1) == 8  # (100 - 10) / 11


@pytest.mark.parametrize("side", ["right", "left"])
@pytest.mark.parametrize("depression_deg, squint_deg, terrain", [(30.0, 0.0, 0.0), (45.0, 10.0, 150.0), (15.0, -20.0, 0.0)])
def test_scene_centre_at_requested_geometry(flight, side, depression_deg, squint_deg, terrain):
    plan, traj, _ = flight
    sessions = plan_sessions(
        traj, plan, depression=depression_deg * DEG, squint=squint_deg * DEG, side=side,
        terrain_height=terrain, antenna=ANTENNA, lever_imu_b=LEVER_IMU,
    )  # fmt: skip
    for s in sessions[::7]:
        k_mid = (s.k0 + s.k1) // 2
        apc, track = _apc_and_track(traj, k_mid)
        assert abs(earth.ecef_to_geodetic(s.scene_e)[2] - terrain) < 1e-5  # m
        dep, rel = _look_angles(apc, s.scene_e, track)
        assert abs(dep - depression_deg * DEG) < 1e-9
        sgn = 1.0 if side == "right" else -1.0
        assert abs(rel - sgn * (np.pi / 2 - squint_deg * DEG)) < 1e-9
        # slant range close to the flat-Earth value (curvature adds < 1 %)
        rng = np.linalg.norm(s.scene_e - apc)
        flat = (earth.ecef_to_geodetic(apc)[2] - terrain) / np.sin(depression_deg * DEG)
        assert flat < rng < 1.01 * flat
        # the scene is on the requested side of the body, below it
        u_b = los_b(trajectory_at(traj, k_mid), apc, s.scene_e)
        assert sgn * u_b[2] > 0.0 and u_b[1] < 0.0


def test_reference_epoch_start(flight):
    plan, traj, _ = flight
    s = plan_sessions(traj, plan, reference="start")[3]
    apc, track = _apc_and_track(traj, s.k0, AntennaMotion(), np.zeros(3))
    dep, rel = _look_angles(apc, s.scene_e, track)
    assert abs(dep - 30.0 * DEG) < 1e-9 and abs(rel - np.pi / 2) < 1e-9


def test_apc_is_at_a_minus_l_from_the_imu(flight):
    _, traj, _ = flight
    sub = trajectory_at(traj, slice(0, 2000))
    apc, vel = apc_trajectory(sub, ANTENNA, LEVER_IMU)
    d_b = np.einsum("nji,nj->ni", sub.C_e_b, apc - sub.pos_e)
    np.testing.assert_allclose(d_b, ANTENNA.a(sub.t) - LEVER_IMU, atol=1e-8)
    # velocity includes the scan rate: finite differences of the APC position
    h = 1.0 / RATE
    fd = (apc[:-4] - 8 * apc[1:-3] + 8 * apc[3:-1] - apc[4:]) / (12 * h)
    assert np.max(np.abs(fd - vel[2:-2])) < 1e-5  # m/s
    # the same through lever_point
    p2, v2 = lever_point(sub, ANTENNA.a(sub.t) - LEVER_IMU, ANTENNA.a_dot(sub.t))
    np.testing.assert_allclose(p2, apc)
    np.testing.assert_allclose(v2, vel)


def test_antenna_motion_derivative():
    ant = AntennaMotion([1.0, 2.0, 3.0], [0.01, 0.0, -0.02], 3.0, 0.4)
    t = np.linspace(0.0, 2.0, 2001)
    a = ant.a(t)
    assert a.shape == (2001, 3) and ant.a(0.5).shape == (3,)
    h = t[1] - t[0]
    fd = (a[2:] - a[:-2]) / (2 * h)
    np.testing.assert_allclose(fd, ant.a_dot(t)[1:-1], atol=(2 * np.pi * 3.0) ** 3 * 0.02 * h**2 / 6 * 1.01)
    np.testing.assert_allclose(ant.a(t).mean(axis=0), [1.0, 2.0, 3.0], atol=1e-4)
    with pytest.raises(ValueError, match="lever_b"):
        AntennaMotion([1.0, 2.0])
    with pytest.raises(ValueError, match="scan_frequency_hz"):
        AntennaMotion(scan_frequency_hz=-1.0)


def test_los_angles_and_eq1(flight):
    plan, traj, _ = flight
    s = plan_sessions(traj, plan, depression=30.0 * DEG, antenna=ANTENNA, lever_imu_b=LEVER_IMU)[5]
    sub = trajectory_at(traj, slice(s.k0, s.k1 + 1))
    apc, vel_apc_e = apc_trajectory(sub, ANTENNA, LEVER_IMU)
    u_b = los_b(sub, apc, s.scene_e)
    assert u_b.shape == (551, 3)
    np.testing.assert_allclose(np.linalg.norm(u_b, axis=1), 1.0, atol=1e-15)
    # single epoch and C_e_b array forms agree with the vectorised one
    np.testing.assert_allclose(los_b(trajectory_at(sub, 100), apc[100], s.scene_e), u_b[100], atol=1e-15)
    np.testing.assert_allclose(los_b(sub.C_e_b, apc, s.scene_e), u_b, atol=1e-15)
    alpha, delta = los_angles(u_b)
    np.testing.assert_allclose(los_from_angles(alpha, delta), u_b, atol=1e-15)
    # broadside right at 30 deg depression, body pitched by the angle of attack (2 deg):
    # eq. (1) literally puts alpha in the forward-up plane, delta towards starboard
    k = 275
    assert abs(delta[k] - 60.0 * DEG) < 0.5 * DEG
    assert abs(alpha[k] + 90.0 * DEG) < 5.0 * DEG
    # eq. (1): V_RLS = V_b . u_b, the APC velocity projected on the LOS; closing speed is the
    # negative range rate
    vel_b = np.einsum("nji,nj->ni", sub.C_e_b, vel_apc_e)
    v_rls = los_velocity(vel_b, alpha, delta)
    np.testing.assert_allclose(v_rls, np.sum(vel_b * u_b, axis=1), atol=1e-12)
    rng = np.linalg.norm(s.scene_e - apc, axis=1)
    range_rate = (rng[2:] - rng[:-2]) * RATE / 2
    np.testing.assert_allclose(v_rls[1:-1], -range_rate, atol=1e-4)
    # at mid-session (broadside) the aircraft part vanishes; only the scan velocity remains
    scan_b = ANTENNA.a_dot(sub.t[k])
    assert abs(v_rls[k] - scan_b @ u_b[k]) < 2e-3


def test_scene_centre_errors():
    apc = earth.geodetic_to_ecef(0.9, 0.6, 6000.0)
    with pytest.raises(ValueError, match="side"):
        scene_centre(apc, 0.0, 30.0 * DEG, side="up")
    with pytest.raises(ValueError, match="does not reach the ground"):
        scene_centre(apc, 0.0, 1.0 * DEG)  # horizon dip at 6 km is ~2.5 deg
    with pytest.raises(ValueError, match="depression"):
        scene_centre(apc, 0.0, -0.1)
    with pytest.raises(ValueError, match="terrain_height"):
        scene_centre(apc, 0.0, 30.0 * DEG, terrain_height=7000.0)
    # a shallow but valid look: 3 deg hits the ground beyond 100 km
    sc = scene_centre(apc, 0.0, 3.0 * DEG)
    assert abs(earth.ecef_to_geodetic(sc)[2]) < 1e-5
    assert np.linalg.norm(sc - apc) > 1e5


def test_plan_sessions_errors(flight):
    plan, traj, _ = flight
    with pytest.raises(ValueError, match="reference"):
        plan_sessions(traj, plan, reference="end")
    with pytest.raises(ValueError, match="duration"):
        plan_sessions(traj, plan, duration=0.0)


@pytest.mark.parametrize("reference", ["mid", "start"])
def test_all_sessions_at_once_equal_one_scene_centre_each(flight, reference):
    """plan_sessions places every scene in one pass (vectorised geodesy, brentq for all
    sessions at once): the same scene centres, bit for bit, as scene_centre per session."""
    plan, traj, _ = flight
    kw = dict(depression=40.0 * DEG, squint=5.0 * DEG, side="left", terrain_height=120.0)
    sessions = plan_sessions(traj, plan, antenna=ANTENNA, lever_imu_b=LEVER_IMU, reference=reference, **kw)
    lazy, _ = generate_trajectory(plan, RATE, t_start=T_START, lazy=True)
    again = plan_sessions(lazy, plan, antenna=ANTENNA, lever_imu_b=LEVER_IMU, reference=reference, **kw)
    for s, r in zip(sessions, again, strict=True):
        k = (s.k0 + s.k1) // 2 if reference == "mid" else s.k0
        apc, track = _apc_and_track(traj, k)
        one = scene_centre(apc, float(track), kw["depression"], kw["squint"], kw["side"], kw["terrain_height"])
        np.testing.assert_array_equal(s.scene_e, one)
        np.testing.assert_array_equal(r.scene_e, s.scene_e)
        assert (r.index, r.t0, r.T, r.k0, r.k1, r.leg) == (s.index, s.t0, s.T, s.k0, s.k1, s.leg)
    assert plan_sessions(traj, [(T_START, T_START + 5.0)]) == []  # a leg shorter than a session
    with pytest.raises(ValueError, match="terrain_height"):
        plan_sessions(traj, plan, terrain_height=1e5)
