"""Discrete "1 - cos" gusts in the truth (issue 10, docs/world.md ``world.gusts``, (M-88),
(M-89)): the response's polynomial form against the turbulence's frequency response, one gust's
closed-form response against a numerical integration of the transfer function, the gusty truth
kinematically exact (finite differences, position against the integral of velocity, increments
against an independent quadrature), the switch off bit for bit and bad values as one-line errors."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import cumulative_simpson
from scipy.signal import lsim

from micronav import scenario, world
from micronav.core import earth
from micronav.core.units import DEG
from micronav.simulation import gusts as G
from micronav.simulation import trajectory as tj
from micronav.simulation import turbulence as T

V, H = 200.0, 6000.0
RHO = T.isa_density_kgpm3(H)
RATE = 200.0
DT = 1.0 / RATE


def _d5(x, h):
    return (x[:-4] - 8.0 * x[1:-3] + 8.0 * x[3:-1] - x[4:]) / (12.0 * h)


def _rate_from_dcm(C, h):
    W = np.swapaxes(C[2:-2], -1, -2) @ _d5(C, h)
    return 0.5 * np.stack([W[:, 2, 1] - W[:, 1, 2], W[:, 0, 2] - W[:, 2, 0], W[:, 1, 0] - W[:, 0, 1]], axis=-1)


@pytest.mark.parametrize("axis, col", [("vertical", 2), ("lateral", 1)])
def test_polynomial_response_is_the_turbulence_frequency_response(axis, col):
    w = np.geomspace(1e-3, 30.0, 40)
    num, den = G.axis_transfer(axis, V, RHO)
    Hp = np.array([[np.polyval(c, 1j * wk) for c in num] for wk in w]) / np.polyval(den, 1j * w)[:, None]
    np.testing.assert_allclose(Hp, T.response_matrix(w, V, RHO)[:, :, col], rtol=1e-12, atol=1e-15)


@pytest.mark.filterwarnings("ignore::scipy.signal.BadCoefficients")  # lsim of a numerator with a zero lead
@pytest.mark.parametrize("axis, d_m", [("vertical", 30.0), ("vertical", 400.0), ("lateral", 120.0)])
def test_one_gust_response_against_numerical_integration(axis, d_m):
    vm, t0 = 5.0, 2.0
    ax = G._axis(axis, V, RHO, T.AircraftResponse())
    g = G.Gusts(*G.gust_terms(t0, ax, vm, d_m, V), np.array([[t0, G.AXES.index(axis), vm, d_m]]))
    t = np.arange(0.0, 120.0, 1e-3)
    x = t - t0
    u = np.where((x >= 0) & (V * x <= 2 * d_m), 0.5 * vm * (1.0 - np.cos(np.pi * V * x / d_m)), 0.0)  # (M-88)
    y, yd, ydd = g.evaluate(t)
    num, den = G.axis_transfer(axis, V, RHO)
    for k in np.flatnonzero(np.any(num != 0.0, axis=1)):
        _, ref, _ = lsim((num[k], den), u, t)
        peak = np.abs(ref).max()
        assert peak > 0.0
        assert abs(np.abs(y[:, k]).max() - peak) < 2e-4 * peak  # the peak response
        assert np.max(np.abs(y[:, k] - ref)) < 2e-4 * peak  # lsim's first-order-hold error at 1 ms
    # rates consistent (closed form) within the stencil's truncation h^4 Omega^4 / 30 (Omega = pi
    # V / d_m) away from the gust's edges, where the third derivative jumps
    tr = 1e-12 * (np.pi * V / d_m) ** 4 / 30.0
    far = np.min(np.abs(t[2:-2, None] - np.array([t0, t0 + 2 * d_m / V])[None, :]), axis=1) > 2.5e-3
    assert np.max(np.abs(_d5(y, 1e-3) - yd[2:-2])[far]) < (1e-8 + 3.0 * tr) * np.abs(yd).max()
    assert np.max(np.abs(_d5(yd, 1e-3) - ydd[2:-2])[far]) < (1e-6 + 3.0 * tr) * np.abs(ydd).max()
    # and continuous across them: every step of x and x_dot is the trapezoid of its rate to
    # O((h Omega)^2) (a jump at an edge would be O(1))
    for a, ad in ((y, yd), (yd, ydd)):
        trap = np.diff(a, axis=0) - 0.5e-3 * (ad[1:] + ad[:-1])
        assert np.max(np.abs(trap)) < 1e-3 * (1e-3 * np.pi * V / d_m) ** 2 * np.abs(ad).max()
    assert np.max(np.abs(y[t > 119.0])) < 0.05 * np.abs(y).max()  # the holds bring it back


def _gusty(seed=5):
    turb = T.draw_turbulence(V, H, np.random.default_rng(11), intensity="moderate")
    g = G.draw_gusts(60.0, V, RHO, T.dryden_sigma_mps(H, "moderate"), np.random.default_rng(seed),
                     rate_per_h=300.0, half_length_min_m=30.0, half_length_max_m=100.0, vertical_fraction=0.5)
    assert g.events.shape[0] >= 3 and len(set(g.events[:, 1])) == 2
    import dataclasses
    return dataclasses.replace(turb, gusts=g)


@pytest.fixture(scope="module")
def flight():
    plan = tj.FlightPlan(55.0 * DEG, 37.0 * DEG, H, V, 30.0 * DEG,
                         [tj.Straight(15.0), tj.Turn(np.pi / 3, 25.0 * DEG), tj.Straight(15.0)])
    turb = _gusty()
    traj, imu = tj.generate_trajectory(plan, RATE, t_start=0.0, turbulence=turb)
    return plan, turb, traj, imu


def test_gusts_move_the_truth_by_their_response(flight):
    plan, turb, traj, _ = flight
    import dataclasses
    calm, _ = tj.generate_trajectory(plan, RATE, t_start=0.0, turbulence=dataclasses.replace(turb, gusts=None))
    gx = turb.gusts.evaluate(traj.t)[0]
    np.testing.assert_allclose(traj.euler[:, 1] - calm.euler[:, 1], gx[:, 4], atol=1e-13)  # pitch
    assert np.abs(gx[:, 2]).max() > 1e-3  # rad of flight-path angle


def test_gusty_position_is_the_integral_of_velocity(flight):
    _, turb, traj, _ = flight
    disp = cumulative_simpson(traj.vel_e, x=traj.t, axis=0, initial=0.0)
    assert np.max(np.abs(traj.pos_e - traj.pos_e[0] - disp)) < 1e-6  # m, over 60 s
    assert np.max(np.abs(_d5(traj.h, DT) - traj.vel_n[2:-2, 1])) < 2e-5  # m/s


def test_gusty_body_rates_and_specific_force_match_finite_differences(flight):
    plan, turb, traj, _ = flight
    bp = np.concatenate([tj.breakpoints(plan), turb.breakpoints()])  # the gusts' edges: x_ddot's rate jumps
    far = np.min(np.abs(traj.t[2:-2, None] - bp[None, :]), axis=1) > 2.5 * DT
    assert np.max(np.abs(_rate_from_dcm(traj.C_n_b, DT) - traj.omega_nb_b[2:-2])[far]) < 1e-7  # rad/s
    a_e = _d5(traj.vel_e, DT) + 2.0 * np.cross(earth.OMEGA_IE_E, traj.vel_e[2:-2])
    f_e = a_e - earth.gravity_e(traj.pos_e[2:-2])
    f_b_e = np.einsum("nij,nj->ni", traj.C_e_b[2:-2], traj.f_b[2:-2])
    assert np.max(np.abs(f_e - f_b_e)[far]) < 2e-5  # m/s^2: gust loads ~1 m/s^2 at up to 21 rad/s (d_m = 30 m), truncation h^4 w^4 / 30


def test_gusty_increments_against_an_independent_fine_quadrature(flight):
    plan, turb, traj, imu = flight
    sched = tj._schedule(plan)
    pos = tj._Position(sched, plan, tj.plan_duration(plan), turb)
    edges = turb.breakpoints()
    at_edge = np.searchsorted(traj.t, edges, side="right") - 1
    k = np.unique(np.concatenate([np.arange(0, len(imu), 7), at_edge, at_edge - 1, at_edge + 1]))
    k = k[(k >= 0) & (k < len(imu))]
    k = k[np.min(np.abs(traj.t[k, None] - tj.breakpoints(plan)[None, :]), axis=1) > 2 * DT]  # as test_turbulence
    x, wts = np.polynomial.legendre.leggauss(8)
    dth, dv = np.zeros((k.size, 3)), np.zeros((k.size, 3))
    for j, i in enumerate(k):  # 8-point Gauss-Legendre on each piece between the gusts' edges
        cuts = np.concatenate([[traj.t[i]], edges[(edges > traj.t[i]) & (edges < traj.t[i + 1])], [traj.t[i + 1]]])
        for a, b in zip(cuts[:-1], cuts[1:]):
            st = tj._state(sched, pos, plan, 0.5 * (a + b) + 0.5 * (b - a) * x, turb)
            dth[j] += 0.5 * (b - a) * wts @ st["omega_ib_b"]
            dv[j] += 0.5 * (b - a) * wts @ st["f_b"]
    assert np.max(np.abs(dth - imu.dtheta_b[k])) < 1e-14
    assert np.max(np.abs(dv - imu.dvel_b[k])) < 1e-12


SHORT = ["flight.duration_s=60", "sessions.start_s=0", "handover.source=scenario", "sessions.max_sessions=1",
         "sessions.duration_s=11"]


def test_switch_off_and_no_encounter_are_bit_for_bit():
    base = SHORT + ["world.turbulence=true"]
    a = world.simulate_flight(scenario.resolve_scenario("paper-1h", base), 0)
    b = world.simulate_flight(scenario.resolve_scenario("paper-1h", base + [
        "world.gusts_rate_per_h=100", "world.gusts_magnitude_factor=5"]), 0)
    c = world.simulate_flight(scenario.resolve_scenario("paper-1h", base + ["world.gusts=true",
                                                                            "world.gusts_rate_per_h=0"]), 0)
    for f in (b, c):
        assert np.array_equal(a.ideal.dvel_b, f.ideal.dvel_b) and np.array_equal(a.ideal.dtheta_b, f.ideal.dtheta_b)
        assert np.array_equal(a.truth.pos_e, f.truth.pos_e)
    d = world.simulate_flight(scenario.resolve_scenario("paper-1h", base + ["world.gusts=true",
                                                                            "world.gusts_rate_per_h=200"]), 0)
    assert np.abs(d.truth.h - a.truth.h).max() > 0.01  # m: gusts met, the truth moves


def test_gusts_without_turbulence():
    scn = scenario.resolve_scenario("paper-1h", SHORT + ["world.gusts=true", "world.gusts_rate_per_h=200"])
    turb = world.turbulence_of(scn, 0)
    assert turb.gusts.events.shape[0] > 0 and not np.any(turb.amp)
    f = world.simulate_flight(scn, 0)
    kind = world.simulate_flight(scenario.resolve_scenario("paper-1h", SHORT), 0)
    dh = f.truth.h - kind.truth.h
    assert np.abs(dh).max() > 0.01


@pytest.mark.parametrize("item, key", [("world.gusts_vertical_fraction=2", "world.gusts_vertical_fraction"),
                                       ("world.gusts_rate_per_h=-1", "world.gusts_rate_per_h"),
                                       ("world.gusts_half_length_min_m=0", "world.gusts_half_length_min_m")])
def test_bad_values_are_one_line_errors(item, key):
    with pytest.raises(scenario.ScenarioError) as e:
        scenario.resolve_scenario("paper-1h", [item])
    assert "\n" not in str(e.value) and key in str(e.value)


def test_crossed_half_lengths_are_a_one_line_error():
    scn = scenario.resolve_scenario("paper-1h", SHORT + ["world.gusts=true", "world.gusts_half_length_min_m=500",
                                                         "world.gusts_half_length_max_m=100"])
    with pytest.raises(ValueError) as e:
        world.turbulence_of(scn, 0)
    assert "\n" not in str(e.value) and "world.gusts_half_length_max_m" in str(e.value)
