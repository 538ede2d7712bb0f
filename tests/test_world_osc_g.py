"""The receiver oscillator's acceleration sensitivity (issue 10; docs/world.md "GNSS";
docs/model.md (M-86)-(M-87)): a constant extra 1 g along the sensitivity axis changes the
clock's rate by exactly c |Gamma| in every channel's code, carrier and rate; a step of force
is a ramp of bias; the switch off hands the receiver nothing; bad input in one line."""

from __future__ import annotations

import numpy as np
import pytest

from micronav import scenario, world
from micronav.core import earth
from micronav.core.units import C_LIGHT, DEG, G0
from micronav.gnss.constellation import default_broadcast
from micronav.gnss.rinex import calendar_to_gps
from micronav.simulation import gnss_atmosphere as ga
from micronav.simulation.gnss_receiver import GnssReceiverConfig, simulate_gnss_with_truth

GPS0 = calendar_to_gps(2010, 7, 1, 2, 10)
GAMMA = 1e-9  # per g


def test_a_step_of_force_is_a_ramp_of_bias_along_the_axis_only():
    dt, k1 = 0.01, 300
    t = np.arange(0.0, 6.0, dt)
    axis = np.array([0.6, 0.0, -0.8])
    f_b = np.zeros((t.size, 3))
    f_b[k1:] = 0.5 * G0 * axis  # half a g along the axis from t[k1]
    x, y = ga.oscillator_g_shift(t, f_b, GAMMA * axis)
    np.testing.assert_allclose(y[k1:], 0.5 * GAMMA, rtol=1e-12)
    assert np.all(y[:k1] == 0.0) and np.all(x[:k1] == 0.0)
    # the trapezoid puts the step at the midpoint of its interval: x = Gamma a (t - t_k1 + dt/2)
    np.testing.assert_allclose(x[k1:], 0.5 * GAMMA * (t[k1:] - t[k1] + dt / 2.0), rtol=1e-9, atol=1e-24)
    # a force across the axis does nothing
    x2, y2 = ga.oscillator_g_shift(t, np.tile(G0 * np.array([0.8, 3.0, 0.6]), (t.size, 1)), GAMMA * axis)
    assert np.max(np.abs(y2)) < 1e-24 and np.max(np.abs(x2)) < 1e-22


def test_one_extra_g_along_the_axis_changes_every_channels_rate_by_c_gamma():
    eph = default_broadcast()
    t = np.arange(0.0, 10.0, 0.05)  # the receiver at 10 Hz takes every second sample
    p0 = earth.geodetic_to_ecef(40.0 * DEG, 37.6 * DEG, 6000.0)
    pos, vel = p0 + np.outer(t, [0.0, 200.0, 0.0]), np.tile([0.0, 200.0, 0.0], (t.size, 1))
    axis = np.array([0.0, 0.0, 1.0])
    f_b = np.tile(G0 * axis, (t.size, 1))
    cfg = GnssReceiverConfig()
    a = simulate_gnss_with_truth(pos, vel, t, GPS0, eph, cfg, np.random.default_rng(7), hard=ga.GnssHardWorld())
    hard = ga.GnssHardWorld(osc_g=ga.oscillator_g_shift(t, f_b, GAMMA * axis))
    b = simulate_gnss_with_truth(pos, vel, t, GPS0, eph, cfg, np.random.default_rng(7), hard=hard)
    t_ep = a.obs.t
    assert t_ep[0] == t[0] and t_ep.size == t.size // 2
    ramp = C_LIGHT * GAMMA * (t_ep - t[0])  # m: the bias c Gamma (t - t0), the same in every channel
    np.testing.assert_allclose(b.truth.rcv_clock_bias_s - a.truth.rcv_clock_bias_s, GAMMA * (t_ep - t[0]),
                               rtol=1e-9, atol=1e-21)
    np.testing.assert_allclose(b.truth.rcv_clock_drift - a.truth.rcv_clock_drift, GAMMA, rtol=1e-9)
    ok = np.isfinite(a.obs.pseudorange_m) & np.isfinite(b.obs.pseudorange_m)
    assert ok.sum() > 500  # 8 satellites x 100 epochs
    d_pr = (b.obs.pseudorange_m - a.obs.pseudorange_m)[ok]
    np.testing.assert_allclose(d_pr, np.broadcast_to(ramp[:, None], ok.shape)[ok], atol=2e-7)
    d_prr = (b.obs.pseudorange_rate_mps - a.obs.pseudorange_rate_mps)[ok]
    np.testing.assert_allclose(d_prr, C_LIGHT * GAMMA, atol=1e-7)  # 0.2998 m/s per g at 1e-9
    okc = ok & np.isfinite(a.obs.carrier_phase_cyc) & np.isfinite(b.obs.carrier_phase_cyc)
    lam = C_LIGHT / 1575.42e6
    d_cp = lam * (b.obs.carrier_phase_cyc - a.obs.carrier_phase_cyc)[okc]
    np.testing.assert_allclose(d_cp, np.broadcast_to(ramp[:, None], okc.shape)[okc], atol=2e-6)


def test_the_world_draws_a_unit_axis_per_run_and_takes_a_fixed_one():
    scn = scenario.load("paper-1h", ["flight.duration_s=60"])
    assert world.gnss_hard_world(scn, (0.0, 0.0)) is None  # off: the kind receiver
    on = scenario.load("paper-1h", ["flight.duration_s=60", "world.gnss_oscillator_g_sensitivity=true"])
    assert world.gnss_hard_world(on, (0.0, 0.0)).osc_g is None  # no truth (a station at rest): nothing
    t = np.arange(0.0, 2.0, 0.005)
    f_b = np.column_stack([np.sin(t), 0.3 * np.cos(3 * t), -G0 + 0.0 * t])
    truth = type("T", (), {"t": t, "f_b": f_b})()
    ys = [world.gnss_hard_world(on, (0.0, 0.0), run, truth).osc_g[1] for run in (0, 0, 1)]
    np.testing.assert_array_equal(ys[0], ys[1])
    assert np.max(np.abs(ys[0] - ys[2])) > 1e-11  # another run, another axis
    gam = np.linalg.lstsq(f_b / G0, ys[0], rcond=None)[0]  # the drawn Gamma, back from y = Gamma . f / g0
    assert abs(np.linalg.norm(gam) / 1e-9 - 1.0) < 1e-9
    fixed = scenario.load("paper-1h", ["flight.duration_s=60", "world.gnss_oscillator_g_sensitivity=true",
                                       "world.oscillator_g_axis_b=[0,0,2]",
                                       "world.oscillator_g_sensitivity_per_g=3e-10"])
    np.testing.assert_allclose(world.gnss_hard_world(fixed, (0.0, 0.0), 0, truth).osc_g[1], -3e-10, rtol=1e-12)


@pytest.mark.parametrize("item,key", [
    ("world.oscillator_g_sensitivity_per_g=-1", "world.oscillator_g_sensitivity_per_g"),
    ("world.oscillator_g_axis_b=[0,0,0]", "world.oscillator_g_axis_b"),
    ("world.oscillator_g_axis_b=[0,1]", "world.oscillator_g_axis_b")])
def test_bad_input_is_one_line_naming_the_field(item, key):
    with pytest.raises(scenario.ScenarioError) as e:
        scenario.load("paper-1h", [item])
    msg = str(e.value)
    assert "\n" not in msg and key in msg
