"""The hard world's GNSS sources (issue 10; docs/world.md "GNSS"; docs/model.md (M-72)-(M-76)):
closed forms of the epoch-mean rate, the daytime ionosphere's wave, the troposphere's column,
the satellite clocks' Allan deviation; the estimator's epoch-mean model against the receiver;
the switches off leave the receiver unchanged; bad input in one line."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from micronav import scenario, world
from micronav.core import earth
from micronav.core.units import DEG
from micronav.estimation.main_filter.rate_model import epoch_mean_correction, epoch_mean_offset
from micronav.gnss.constellation import default_broadcast
from micronav.gnss.models import tropo_zenith_m
from micronav.gnss.rinex import calendar_to_gps
from micronav.simulation import gnss_atmosphere as ga
from micronav.simulation.gnss_receiver import GnssReceiverConfig, simulate_gnss_with_truth

GPS0 = calendar_to_gps(2010, 7, 1, 2, 10)


# --------------------------------------------------------------------------- (M-72) epoch mean
def test_epoch_mean_of_a_quadratic_range_is_the_midpoint_rate():
    dt = 0.1
    t = np.arange(0.0, 2.0, dt)[:, None]
    a, b, c = 2.2e7, -350.0, 0.07  # m, m/s, m/s^2
    rho = a + b * t + c * t**2
    rho_dot = b + 2.0 * c * t
    same = np.ones_like(rho, dtype=bool)
    same[0] = False  # a new satellite at the first epoch: the next epoch's difference
    got = ga.epoch_mean_rate(rho, rho_dot, same, dt)
    np.testing.assert_allclose(got[1:], b + 2.0 * c * (t[1:] - dt / 2.0), atol=1e-7)
    np.testing.assert_allclose(got[0], b + 2.0 * c * (t[0] + dt / 2.0), atol=1e-7)
    # the previous block's last range continues the difference across blocks
    got2 = ga.epoch_mean_rate(rho[5:], rho_dot[5:], same[5:], dt, rho_prev=rho[4])
    np.testing.assert_allclose(got2, got[5:], atol=1e-7)


def test_epoch_mean_offset_is_the_exact_mean_for_a_constant_acceleration():
    """Receiver accelerating at 4.6 m/s^2 (a 25 deg bank) past a satellite at rest: the
    offset (M-72) against the exact (rho(t) - rho(t - D)) / D - rho_dot(t)."""
    D = 0.1
    r0, v0, a = np.array([6.38e6, 1000.0, 0.0]), np.array([10.0, 200.0, -30.0]), np.array([0.0, 1.5, 4.35])
    sat = np.array([[2.0e7, 1.5e7, 0.7e7]])
    r = lambda t: r0 + v0 * t + 0.5 * a * t**2  # noqa: E731
    rho = lambda t: np.linalg.norm(r(t) - sat[0])  # noqa: E731
    t = 3.0
    u = (r(t) - sat[0]) / rho(t)
    exact = (rho(t) - rho(t - D)) / D - u @ (v0 + a * t)
    mean_v = v0 + a * (t - D / 2.0)
    off = epoch_mean_offset(r(t), v0 + a * t, mean_v, sat, np.zeros((1, 3)), np.zeros((1, 3)), D)
    assert abs(exact) > 0.1  # what the instantaneous model errs by: -u . a D / 2
    assert abs(off[0] - exact) < 1e-6


def test_the_epoch_mean_model_removes_the_receivers_rate_bias():
    """The receiver with ``gnss_rate_from_phase`` on a path of constant acceleration (3 m/s^2):
    its rates differ from the instantaneous receiver's (same seed) by the epoch-mean offset,
    cm/s; the estimator's correction (M-72), given the path, takes them back to micrometres/s."""
    eph = default_broadcast()
    t = np.arange(0.0, 20.0, 0.1)
    p0 = earth.geodetic_to_ecef(55.0 * DEG, 37.0 * DEG, 6000.0)
    a, v0 = np.array([0.0, 3.0, 0.0]), np.array([0.0, 100.0, 150.0])
    pos = p0 + v0 * t[:, None] + 0.5 * a * t[:, None] ** 2
    vel = v0 + a * t[:, None]
    cfg = GnssReceiverConfig()
    inst = simulate_gnss_with_truth(pos, vel, t, GPS0, eph, cfg, np.random.default_rng(1)).obs
    mean = simulate_gnss_with_truth(pos, vel, t, GPS0, eph, cfg, np.random.default_rng(1),
                                    hard=ga.GnssHardWorld(rate_from_phase=True)).obs
    for k in ("pseudorange_m", "carrier_phase_cyc", "sat_pos_e"):
        np.testing.assert_array_equal(getattr(inst, k), getattr(mean, k))
    bias = mean.pseudorange_rate_mps - inst.pseudorange_rate_mps
    assert np.sqrt(np.nanmean(bias**2)) > 0.05
    fixed = epoch_mean_correction(mean, SimpleNamespace(t=t, pos_e=pos, vel_e=vel))
    err = fixed.pseudorange_rate_mps[1:] - inst.pseudorange_rate_mps[1:]
    assert np.nanmax(np.abs(err)) < 2e-5


def test_switches_off_leave_the_receiver_bit_identical():
    eph = default_broadcast()
    t = np.arange(0.0, 8.0, 0.1)
    p0 = earth.geodetic_to_ecef(40.0 * DEG, 37.6 * DEG, 6000.0)
    pos, vel = p0 + np.outer(t, [0.0, 200.0, 0.0]), np.tile([0.0, 200.0, 0.0], (t.size, 1))
    cfg = GnssReceiverConfig()
    a = simulate_gnss_with_truth(pos, vel, t, GPS0, eph, cfg, np.random.default_rng(4)).obs
    b = simulate_gnss_with_truth(pos, vel, t, GPS0, eph, cfg, np.random.default_rng(4), hard=ga.GnssHardWorld()).obs
    for k in ("pseudorange_m", "carrier_phase_cyc", "pseudorange_rate_mps", "sigma_prr_mps"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    scn = scenario.load("paper-1h", ["flight.duration_s=60"])
    assert world.gnss_hard_world(scn, (0.0, 0.0)) is None  # the kind world hands the receiver nothing


# ------------------------------------------------------------------------------- (M-73) iono
def test_tid_has_its_period_and_wavelength():
    lam, v, amp = 200e3, 150.0, 0.5
    k = (math.sin(0.3), -math.cos(0.3))
    d_e, d_n, t = 12e3, -40e3, 100.0
    f = lambda de, dn, tt: ga.tid_tecu(de, dn, tt, amp, lam, v, k, 0.7)  # noqa: E731
    base = f(d_e, d_n, t)
    np.testing.assert_allclose(f(d_e, d_n, t + lam / v), base, atol=1e-12)  # period lambda / v = 22.2 min
    np.testing.assert_allclose(f(d_e + lam * k[0], d_n + lam * k[1], t), base, atol=1e-12)
    np.testing.assert_allclose(f(d_e + 0.5 * lam * k[0], d_n + 0.5 * lam * k[1], t), -base, atol=1e-12)
    # across the front nothing changes; the crest is the amplitude
    np.testing.assert_allclose(f(d_e + 5e4 * k[1], d_n - 5e4 * k[0], t), base, atol=1e-12)
    x = np.linspace(0.0, lam, 2001)
    assert abs(np.max(f(x * k[0], x * k[1], 0.0)) - amp) < 1e-5


def test_daytime_vtec_shape_and_the_l1_delay_of_a_tecu():
    assert abs(ga.TECU_L1_M - 0.16237) < 1e-4  # 40.3e16 / f1^2
    v = ga.vtec_daytime_tecu(np.array([50400.0, 7200.0, 50400.0 + 100800.0 / 6.0]), 40.0, 8.0, 100800.0)
    np.testing.assert_allclose(v, [40.0, 8.0, 8.0 + 32.0 * 0.5], atol=1e-9)
    # a satellite at the zenith pierces above the receiver, with no slant
    lat_i, lon_i = ga.pierce_point(0.6, 0.65, 0.5 * math.pi, 1.0)
    assert abs(lat_i - 0.6) < 1e-12 and abs(lon_i - 0.65) < 1e-12
    assert abs(ga.thin_shell_mapping(0.5 * math.pi) - 1.0) < 1e-12
    assert 2.5 < ga.thin_shell_mapping(10.0 * DEG) < 3.2


# ------------------------------------------------------------------------------ (M-74) tropo
def test_hydrostatic_column_against_an_integrated_atmosphere():
    lat = 37.0 * DEG
    zhd_model, _ = tropo_zenith_m(lat, 6000.0)
    np.testing.assert_allclose(ga.hydrostatic_zenith_m(lat, 6000.0), zhd_model, atol=5e-4)
    # ISA + 10 K: integrate dP/dh = -P g / (R T(h)) by hand (trapezoid in ln P)
    h = np.linspace(0.0, 6000.0, 60001)
    temp = 298.15 - 0.0065 * h
    dlnp = -9.80665 / (287.054 * temp)
    lnp = math.log(1013.25 + 3.0) + np.r_[0.0, np.cumsum(0.5 * (dlnp[1:] + dlnp[:-1]) * np.diff(h))]
    p6 = math.exp(lnp[-1])
    ref = 0.0022768 * p6 / (1.0 - 0.00266 * math.cos(2.0 * lat) - 0.00028 * 6.0)
    got = ga.hydrostatic_zenith_m(lat, 6000.0, 10.0, 3.0)
    assert abs(got - ref) < 1e-5
    assert 0.02 < got - zhd_model < 0.04  # a warm column: 2-4 cm more at 6 km than the model says


def test_tropo_residual_scales_with_the_wet_profile():
    p = ga.TropoAltitudeParams(0.0, 0.0, 0.0, 2000.0, (0.0, 0.0))
    lat = 0.7
    zero = ga.tropo_zenith_residual_m(p, lat, np.array([0.0]), np.array([0.0]))
    field = ga.tropo_zenith_residual_m(p, lat, np.array([0.0, 2000.0 * math.log(2.0)]), np.array([0.03, 0.03]))
    f_part = field - ga.tropo_zenith_residual_m(p, lat, np.array([0.0, 2000.0 * math.log(2.0)]), np.zeros(2))
    np.testing.assert_allclose(f_part, [0.03, 0.015], atol=1e-12)
    assert abs(zero[0]) < 1e-12  # at sea level the wet model and truth agree when wet_rel = 0
    # the Chen & Herring gradient mapping: ~1/sin^2 at high elevation, finite at the horizon
    assert abs(ga.gradient_mapping(60.0 * DEG) * math.sin(60 * DEG) * math.tan(60 * DEG) - 1.0) < 0.01
    assert ga.gradient_mapping(1e-6) == pytest.approx(1.0 / 0.0032, rel=1e-3)


# -------------------------------------------------------------------------- (M-76) sat clocks
def test_white_fm_satellite_clock_has_its_allan_deviation():
    dt, adev1 = 0.1, 1e-12
    x = ga.sat_clock_white_fm(np.random.default_rng(7), 20001, 4, dt, adev1)
    assert np.all(x[0] == 0.0)
    for tau in (1.0, 10.0):
        m = int(round(tau / dt))
        d2 = x[2 * m:] - 2.0 * x[m:-m] + x[: -2 * m]
        adev = np.sqrt(np.mean(d2**2) / (2.0 * tau**2))
        n_eff = 4 * x.shape[0] / m  # independent second differences, roughly
        assert abs(adev / (adev1 / math.sqrt(tau)) - 1.0) < 4.0 / math.sqrt(n_eff) + 0.02, (tau, adev)


# ------------------------------------------------------------------------------ bad input
@pytest.mark.parametrize("item,key", [("world.ionosphere_tid_speed_mps=-1", "world.ionosphere_tid_speed_mps"),
                                      ("main_filter.rate_model=midpoint", "main_filter.rate_model"),
                                      ("world.gnss_sat_clock_adev_1s=1e-3", "world.gnss_sat_clock_adev_1s")])
def test_bad_input_is_one_line_naming_the_field(item, key):
    with pytest.raises(scenario.ScenarioError) as e:
        scenario.load("paper-1h", [item])
    msg = str(e.value)
    assert "\n" not in msg and key in msg


def test_the_hard_scenarios_pair_the_receiver_with_the_matching_model():
    for name in ("paper-1h-hard", "paper-1h-hard-jammed"):
        scn = scenario.load(name)
        assert scn.world.gnss_rate_from_phase and scn.main_filter.rate_model == "epoch_mean"
    assert scenario.load("paper-1h").main_filter.rate_model == "instantaneous"


def test_the_budget_removes_the_epoch_mean_receiver_with_its_model():
    from micronav import budget

    scn = scenario.load("paper-1h-hard")
    off = budget.without(scn, ["gnss_rate_from_phase"])
    assert off.world.gnss_rate_from_phase is False and off.main_filter.rate_model == "instantaneous"
    other = budget.without(scn, ["ionosphere_daytime"])
    assert other.world.ionosphere_daytime is False and other.main_filter.rate_model == "epoch_mean"
