"""Structural flexure of the lever arms (docs/model.md (M-66), docs/world.md ``world.flexure``):
the bending mode's variance against its closed form, its turbulence-driven quasi-static
limit, the thermal strain, where the flexed arms enter the world, and the input checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, signal

from micronav import scenario, world
from micronav.simulation import flexure as flex_sim
from micronav.simulation import sessions as sess_sim
from micronav.simulation import trajectory as traj_sim
from micronav.simulation import turbulence as turb_sim

F_N, ZETA, SIGMA = 4.0, 0.03, 1e-4


def _draw(seed=0, **kw):
    args = dict(frequency_hz=F_N, damping=ZETA, floor_rms_m=SIGMA, gnss_ratio=0.5, thermal_strain_sigma=2.3e-4,
                thermal_tau_s=1800.0, lever_apc_b=[2.0, -0.8, 0.4], lever_gnss_b=[-1.0, 1.2, 0.0])
    args.update(kw)
    return flex_sim.draw_flexure(np.random.default_rng(seed), 3600.0, **args)


def test_floor_variance_closed_form_against_the_integral_of_the_transfer():
    """W w_n / (8 zeta) is the integral of W |H(2 pi f)|^2 over f from 0 to infinity."""
    W = 3.7e-9
    num = integrate.quad(lambda f: W * abs(complex(flex_sim.mode_transfer(2 * math.pi * f, F_N, ZETA))) ** 2, 0.0,
                         np.inf, limit=400, points=None)[0]
    assert flex_sim.floor_variance(W, F_N, ZETA) == pytest.approx(num, rel=1e-6)


def test_floor_variance_closed_form_against_a_time_domain_oscillator():
    """The oscillator eta'' + 2 zeta w_n eta' + w_n^2 eta = w_n^2 u driven by white u of
    one-sided PSD W (sample variance W fs / 2 at rate fs), discretised exactly (zero-order
    hold at 1 kHz, the input's band far above the mode), over 20 000 s with a fixed seed:
    its variance is W w_n / (8 zeta) within 5 sigma of the estimate (about 1 % here)."""
    W, fs = 1e-8, 1000.0
    wn = 2 * math.pi * F_N
    sysd = signal.cont2discrete(([wn * wn], [1.0, 2 * ZETA * wn, wn * wn]), 1.0 / fs, method="zoh")
    u = np.random.default_rng(7).normal(0.0, math.sqrt(W * fs / 2.0), int(20000 * fs))
    y = signal.lfilter(sysd[0].ravel(), sysd[1], u)[int(100 * fs):]
    expect = flex_sim.floor_variance(W, F_N, ZETA)
    # effective independent samples: record length over the correlation time 1/(zeta w_n) (x 2)
    n_eff = (len(y) / fs) * ZETA * wn / 2.0
    assert abs(y.var() / expect - 1.0) < 5 * math.sqrt(2.0 / n_eff)


def test_drawn_mode_has_the_floor_rms():
    """The drawn bins' variances add up to sigma^2 (the band w_n/30 to 30 w_n leaves 4 zeta /
    (30 pi) = 0.13 % below it), and the mean over draws of the realised variance is sigma^2."""
    fl = _draw()
    wt = np.asarray(fl.omega_radps)
    assert wt.size == 60 and wt.min() > 2 * math.pi * F_N / 30 and wt.max() < 2 * math.pi * F_N * 30
    ms = np.array([0.5 * np.sum(np.abs(_draw(s, thermal_strain_sigma=0.0).amp) ** 2) for s in range(200)])
    # per draw a chi-square of few degrees of freedom (the resonance fills one or two bins)
    sd = ms.std() / math.sqrt(ms.size)
    assert abs(ms.mean() / SIGMA**2 - 1.0) < 5 * sd / SIGMA**2 and sd / SIGMA**2 < 0.1


def test_mode_value_and_rate():
    """mode() is the sum of its sinusoids (its time variance the sum of |amp|^2 / 2) and its
    rate the derivative of its value (central difference)."""
    fl = _draw(3)
    t = np.linspace(0.0, 3000.0, 300001)
    eta, rate = fl.mode(t)
    assert eta.var() == pytest.approx(0.5 * np.sum(np.abs(fl.amp) ** 2), rel=0.05)
    h = 1e-6
    fd = (fl.mode(t[:50] + h)[0] - fl.mode(t[:50] - h)[0]) / (2 * h)
    np.testing.assert_allclose(rate[:50], fd, rtol=0, atol=1e-6 * np.abs(rate).max())  # (w h)^2 / 6 at 120 Hz


def test_turbulence_load_quasi_static_limit():
    """A stiff mode (50 Hz) under the turbulence's vertical load (components below 3 Hz)
    follows it quasi-statically: eta = -s a_z with a_z = V d(dfpa)/dt of the turbulence,
    to (3/50)^2."""
    turb = turb_sim.draw_turbulence(200.0, 6000.0, np.random.default_rng(2))
    s = 5e-4 / 9.80665
    fl = _draw(1, frequency_hz=50.0, floor_rms_m=0.0, load_m_per_mps2=s, turbulence=turb)
    t = np.linspace(0.0, 600.0, 6001)
    _, xd, _ = turb.evaluate(t)
    a_z = 200.0 * xd[:, 2]
    eta = fl.mode(t)[0]
    assert np.std(a_z) > 0.1  # light turbulence: some 0.06 g
    np.testing.assert_allclose(eta, -s * a_z, rtol=0, atol=0.01 * s * np.abs(a_z).max())


def test_thermal_strain_and_deflection():
    """The thermal part moves each point along its own arm, eps(t) lever, with eps a
    Gauss-Markov path (linearly interpolated: its rate the slope); the mode moves the APC
    up by eta and the GNSS antenna by rho eta."""
    fl = _draw(5)
    t = np.array([0.0, 45.0, 90.0, 1000.0, 3599.0])
    eps, eps_dot = fl.thermal(t)
    np.testing.assert_allclose(eps[[0, 2]], fl.strain[[0, 1]])
    assert eps[1] == pytest.approx(0.5 * (fl.strain[0] + fl.strain[1]))
    assert eps_dot[1] == pytest.approx((fl.strain[1] - fl.strain[0]) / 90.0)
    eta, eta_dot = fl.mode(t)
    apc, apc_rate = fl.deflection(t, "apc")
    gnss, _ = fl.deflection(t, "gnss")
    np.testing.assert_allclose(apc, eta[:, None] * [0, 1, 0] + eps[:, None] * [2.0, -0.8, 0.4], rtol=1e-13)
    np.testing.assert_allclose(gnss, 0.5 * eta[:, None] * [0, 1, 0] + eps[:, None] * [-1.0, 1.2, 0.0], rtol=1e-13)
    np.testing.assert_allclose(apc_rate[:, 1], eta_dot - 0.8 * eps_dot, rtol=1e-12)
    with pytest.raises(ValueError, match="'apc' or 'gnss'"):
        fl.deflection(t, "imu")
    long = _draw(6, thermal_tau_s=60.0)
    assert np.std(long.strain) == pytest.approx(2.3e-4, rel=0.15)  # 1200 grid points, tau / 20 apart


def _short(*more):
    base = ["flight.duration_s=150", "sessions.start_s=0", "handover.source=scenario", "sessions.max_sessions=2"]
    return scenario.resolve_scenario("paper-1h", base + list(more))


def test_flexure_moves_the_true_apc_only():
    """world.flexure: the truth's APC (Flight.true_antenna) is the surveyed one plus the
    deflection; the estimators' antenna, the truth of the IMU and the IMU's increments are
    unchanged; the session errors are taken against the flexed APC."""
    scn = _short("world.flexure=true")
    on = world.simulate_flight(scn)
    off = world.simulate_flight(_short())
    np.testing.assert_array_equal(on.measured.dvel_b, off.measured.dvel_b)
    np.testing.assert_array_equal(on.antenna.lever_b, off.antenna.lever_b)
    assert off.true_antenna is off.antenna
    t = on.truth.t[:2001]
    d, d_dot = world.flexure_of(scn).deflection(t, "apc")
    np.testing.assert_allclose(on.true_antenna.a(t) - on.antenna.a(t), d, rtol=0, atol=1e-15)
    np.testing.assert_allclose(on.true_antenna.a_dot(t) - on.antenna.a_dot(t), d_dot, rtol=0, atol=1e-15)
    assert 1e-5 < np.abs(d).max() < 5e-3  # 0.1 mm mode and a 0.5 mm-scale thermal strain
    from micronav import pipeline

    s = on.sessions[0]
    rec = pipeline.run_one_session(scn, on.truth, on.ideal, on.measured, on.spec, on.antenna, s, 0,
                                   antenna_truth=on.antenna_truth)
    true_k = traj_sim.trajectory_at(on.truth, slice(s.k0, s.k1 + 1))
    expect, _ = sess_sim.apc_trajectory(true_k, on.true_antenna, np.array(scn.geometry.imu_lever_m))
    np.testing.assert_array_equal(rec.true_pos_apc_e, expect)


def test_flexure_moves_the_gnss_antenna():
    """The receiver sees the flexed GNSS antenna: the simulated observations change with the
    switch, by the size of the deflection (pseudoranges within a few mm, the noise stream
    the same)."""
    on_scn = _short("world.flexure=true", "world.flexure_thermal_strain_sigma=0.0", "world.flexure_floor_rms_m=0.005")
    truth = world.simulate_flight(_short()).truth
    on = world.simulate_main_sensors(on_scn, truth, altimeter=False)
    off = world.simulate_main_sensors(_short(), truth, altimeter=False)
    diff = np.abs(on.gnss.pseudorange_m - off.gnss.pseudorange_m)
    ok = np.isfinite(diff)
    assert 1e-4 < np.nanmax(diff[ok]) < 0.05
    np.testing.assert_array_equal(on.lever_gnss_b, off.lever_gnss_b)  # the filter's arm: the survey


@pytest.mark.parametrize("item, key", [
    ("world.flexure_damping=1.5", "world.flexure_damping"),
    ("world.flexure_frequency_hz=0", "world.flexure_frequency_hz"),
    ("world.flexure_floor_rms_m=-1e-3", "world.flexure_floor_rms_m"),
    ("world.flexure_thermal_tau_s=0", "world.flexure_thermal_tau_s"),
])
def test_bad_flexure_input_one_line(item, key):
    with pytest.raises(scenario.ScenarioError) as e:
        _short(item)
    msg = str(e.value)
    assert "\n" not in msg and key in msg
