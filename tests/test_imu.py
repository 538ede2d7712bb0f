"""IMU error model: shared spec (core.sensor_spec) and truth side (simulation.imu).

Tiers: closed forms (bias, scale factor / misalignment matrix, g-sensitivity), identities
(ideal preset bit-for-bit, reproducibility, unit round trips, worst case at exactly 3 sigma),
linear error propagation vs a small nonlinear strapdown integration (the worst-case score), and
statistics with fixed seeds (Gauss-Markov variance and autocorrelation, random walks).
"""

import ast
import dataclasses
import math
import pathlib
import time

import numpy as np
import pytest

from micronav.core.rotations import R_y, rotvec_to_dcm
from micronav.core.sensor_spec import (
    ENGINEERING_KEYS,
    IMU_PRESETS,
    AccelSpec,
    GyroSpec,
    ImuSpec,
    gauss_markov_discrete,
    imu_noise_model,
    imu_preset,
    spec_from_engineering,
    spec_to_engineering,
)
from micronav.core.types import ImuSamples
from micronav.core.units import ARCSEC, DEG, DEG_PER_H, DEG_PER_SQRT_H, G0, M_PER_S_PER_SQRT_H, PPM
from micronav.simulation import imu
from micronav.simulation.imu import (
    ImuErrors,
    ImuErrorSigns,
    apply_imu_errors,
    draw_imu_errors,
    session_position_error_n,
    simulate_imu,
    worst_case_imu_errors,
    worst_case_signs,
)

SRC = pathlib.Path(__file__).resolve().parents[1] / "src" / "micronav"
DT = 1.0 / 200.0


def level_flight_samples(n, dt=DT, seed=None):
    """Increments of a level IMU at rest-ish: f_b = (0, g, 0) plus a little motion."""
    t = np.arange(n + 1) * dt
    dvel = np.tile([0.0, G0 * dt, 0.0], (n, 1))
    dtheta = np.zeros((n, 3))
    if seed is not None:
        r = np.random.default_rng(seed)
        dvel = dvel + 0.01 * dt * r.standard_normal((n, 3))
        dtheta = 1e-3 * dt * r.standard_normal((n, 3))
    return ImuSamples(t, dtheta, dvel)


def errors_with(**values):
    """ImuErrors that are zero except for the given fields."""
    base = ImuErrors.zeros()
    return ImuErrors(**{f: values.get(f, getattr(base, f)) for f, _, _ in imu._LAYOUT})


def test_ideal_preset_leaves_samples_bit_for_bit_unchanged():
    ideal = level_flight_samples(2000, seed=1)
    # signed zeros too: -0.0 + 0.0 would turn into +0.0
    dtheta = ideal.dtheta_b.copy()
    dtheta[::7] = -0.0
    ideal = ImuSamples(ideal.t, dtheta, ideal.dvel_b)
    spec = imu_preset("ideal")
    assert spec.is_ideal
    rng = np.random.default_rng(5)
    out = apply_imu_errors(ideal, draw_imu_errors(spec, rng), spec, rng)
    for a, b in ((out.t, ideal.t), (out.dtheta_b, ideal.dtheta_b), (out.dvel_b, ideal.dvel_b)):
        assert a.tobytes() == b.tobytes()
    worst = worst_case_imu_errors(spec)
    out = apply_imu_errors(ideal, worst, spec, np.random.default_rng(0))
    assert out.dvel_b.tobytes() == ideal.dvel_b.tobytes()


def test_pure_bias_gives_bias_times_dt():
    n = 1000
    t = np.concatenate([[0.0], np.cumsum(np.full(n, DT) * (1.0 + 0.3 * np.sin(np.arange(n))))])  # non-uniform
    zero = ImuSamples(t, np.zeros((n, 3)), np.zeros((n, 3)))
    b_a = np.array([1e-3, -2e-3, 3e-3])
    b_g = np.array([1e-6, 2e-6, -5e-7])
    err = errors_with(bias_accel_b=b_a, bias_gyro_b=b_g)
    out = apply_imu_errors(zero, err, ImuSpec(), np.random.default_rng(0))
    dt = np.diff(t)
    assert np.array_equal(out.dvel_b, b_a[None, :] * dt[:, None])
    assert np.array_equal(out.dtheta_b, b_g[None, :] * dt[:, None])


def test_scale_factor_and_misalignment_act_as_documented_matrix():
    ideal = level_flight_samples(500, seed=2)
    s = np.array([1e-4, -2e-4, 3e-4])
    M = np.array([[0.0, 1e-5, -2e-5], [3e-5, 0.0, 4e-5], [-5e-5, 6e-5, 0.0]])
    err = errors_with(scale_accel=s, misalign_accel=M, scale_gyro=-s, misalign_gyro=M.T)
    out = apply_imu_errors(ideal, err, ImuSpec(), np.random.default_rng(0))
    A = np.eye(3) + np.diag(s) + M
    B = np.eye(3) + np.diag(-s) + M.T
    np.testing.assert_allclose(out.dvel_b, ideal.dvel_b @ A.T, rtol=1e-15, atol=1e-18)
    np.testing.assert_allclose(out.dtheta_b, ideal.dtheta_b @ B.T, rtol=1e-15, atol=1e-20)
    # M[i, j]: sensor i sees an input along body axis j
    unit_y = ImuSamples(np.array([0.0, 1.0]), np.zeros((1, 3)), np.array([[0.0, 1.0, 0.0]]))
    out = apply_imu_errors(unit_y, errors_with(misalign_accel=M), ImuSpec(), np.random.default_rng(0))
    np.testing.assert_allclose(out.dvel_b[0], [M[0, 1], 1.0, M[2, 1]], rtol=0, atol=1e-18)
    with pytest.raises(ValueError, match="misalign_accel must have a zero diagonal"):
        errors_with(misalign_accel=np.eye(3) * 1e-5)


def test_g_sensitivity_is_proportional_to_specific_force():
    G = np.arange(9.0).reshape(3, 3) * 1e-9
    err = errors_with(g_sens_gyro=G)
    for scale in (1.0, 2.0, -3.0):
        ideal = level_flight_samples(100)
        ideal = ImuSamples(ideal.t, ideal.dtheta_b, scale * ideal.dvel_b)
        out = apply_imu_errors(ideal, err, ImuSpec(), np.random.default_rng(0))
        expected = (G @ np.array([0.0, scale * G0, 0.0])) * DT
        np.testing.assert_allclose(out.dtheta_b, np.tile(expected, (100, 1)), rtol=1e-13, atol=0)
        np.testing.assert_array_equal(out.dvel_b, ideal.dvel_b)  # accelerometers untouched


def test_gauss_markov_variance_and_autocorrelation():
    sigma, tau, n = 2e-4, 0.05, 500_000  # tau = 10 steps, T / tau = 5e4, 3 axes
    spec = ImuSpec(
        accel=AccelSpec(bias_instability_mps2=sigma, bias_tau_s=tau),
        gyro=GyroSpec(bias_instability_radps=1e-6, bias_tau_s=tau),
    )
    rng = np.random.default_rng(11)
    errors = draw_imu_errors(spec, rng)  # stationary initial states
    ideal = level_flight_samples(n)
    out, hist = simulate_imu(ideal, errors, spec, rng)
    x = hist.gm_accel_b
    assert np.array_equal(x[0], errors.gm_accel0_b)
    assert abs(np.mean(x**2) / sigma**2 - 1.0) < 0.03
    lag = round(tau / DT)
    rho = np.mean(x[:-lag] * x[lag:]) / np.mean(x**2)
    assert abs(rho / math.exp(-1.0) - 1.0) < 0.03
    assert abs(np.mean(hist.gm_gyro_b**2) / 1e-12 - 1.0) < 0.03
    # the increments carry the trapezoid integral of the process over each interval
    trapezoid = 0.5 * (x[:-1] + x[1:]) * ideal.dt[:, None]
    np.testing.assert_allclose(out.dvel_b - ideal.dvel_b, trapezoid, rtol=0, atol=1e-15 * G0 * DT)
    np.testing.assert_allclose(hist.bias_accel_b, errors.bias_accel_b + x)


def test_gauss_markov_discretisation_and_paths_agree():
    phi, q = gauss_markov_discrete(3.0, 300.0, 0.005)
    assert phi == pytest.approx(math.exp(-0.005 / 300.0), rel=1e-15)
    assert q == pytest.approx(9.0 * (1.0 - math.exp(-0.01 / 300.0)), rel=1e-12)
    assert q / 9.0 == pytest.approx(1.0 - phi**2, rel=1e-9)  # stationary: var preserved
    # the lfilter path and the plain loop (used for non-uniform steps) give the same states
    dt = np.full(5000, DT)
    x0 = np.array([1.0, -2.0, 0.5])
    fast = imu._gauss_markov_path(x0, 1.5, 0.3, dt, np.random.default_rng(3))
    slow = imu._gauss_markov_loop(x0, 1.5, 0.3, dt, np.random.default_rng(3).standard_normal((5000, 3)))
    np.testing.assert_allclose(fast, slow, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("uniform", [True, False])
def test_random_walks_grow_as_sqrt_time(uniform):
    """std of the summed increments over T = ARW sqrt(T) (gyros), VRW sqrt(T) (accelerometers)."""
    T, segments = 1.0, 4000
    per = round(T / DT)
    n = per * segments
    if uniform:
        t = np.arange(n + 1) * DT
    else:  # jittered steps, each segment still exactly T long
        w = 1.0 + 0.5 * np.random.default_rng(4).uniform(-1, 1, (segments, per))
        dt = (w / w.sum(axis=1, keepdims=True) * T).ravel()
        t = np.concatenate([[0.0], np.cumsum(dt)])
    ideal = ImuSamples(t, np.zeros((n, 3)), np.zeros((n, 3)))
    arw, vrw = 0.1 * DEG_PER_SQRT_H, 0.05 * M_PER_S_PER_SQRT_H
    spec = ImuSpec(accel=AccelSpec(vrw_mps_rts=vrw), gyro=GyroSpec(arw_rad_rts=arw))
    out = apply_imu_errors(ideal, ImuErrors.zeros(), spec, np.random.default_rng(7))
    angle = out.dtheta_b.reshape(segments, per, 3).sum(axis=1)
    vel = out.dvel_b.reshape(segments, per, 3).sum(axis=1)
    assert abs(np.std(angle) / (arw * math.sqrt(T)) - 1.0) < 0.05
    assert abs(np.std(vel) / (vrw * math.sqrt(T)) - 1.0) < 0.05
    # white: neighbouring segments uncorrelated
    assert abs(np.corrcoef(angle[:-1, 0], angle[1:, 0])[0, 1]) < 0.06


def test_draw_is_reproducible_and_scaled_by_sigma():
    spec = imu_preset("paper")
    e1 = draw_imu_errors(spec, np.random.default_rng(42))
    e2 = draw_imu_errors(spec, np.random.default_rng(42))
    e3 = draw_imu_errors(spec, np.random.default_rng(43))
    for name, _, _ in imu._LAYOUT:
        assert np.array_equal(getattr(e1, name), getattr(e2, name))
    assert not np.array_equal(e1.bias_accel_b, e3.bias_accel_b)
    assert np.all(np.diag(e1.misalign_gyro) == 0.0)
    # same seed, other spec: the same realisation in units of sigma
    e4 = draw_imu_errors(imu_preset("tactical"), np.random.default_rng(42))
    np.testing.assert_allclose(
        e4.bias_gyro_b / imu_preset("tactical").gyro.bias_radps, e1.bias_gyro_b / spec.gyro.bias_radps, rtol=1e-12
    )
    # a draw over many IMUs has the spec's sigma
    draws = [draw_imu_errors(spec, np.random.default_rng(s)).bias_accel_b for s in range(2000)]
    assert abs(np.std(draws) / spec.accel.bias_mps2 - 1.0) < 0.05


def test_apply_is_reproducible_with_the_same_seed():
    spec = imu_preset("tactical")
    ideal = level_flight_samples(3000, seed=3)
    runs = []
    for seed in (9, 9, 10):
        rng = np.random.default_rng(seed)
        runs.append(apply_imu_errors(ideal, draw_imu_errors(spec, rng), spec, rng))
    assert np.array_equal(runs[0].dvel_b, runs[1].dvel_b)
    assert np.array_equal(runs[0].dtheta_b, runs[1].dtheta_b)
    assert not np.array_equal(runs[0].dvel_b, runs[2].dvel_b)


def test_worst_case_errors_are_at_exactly_three_sigma():
    spec = imu_preset("paper")
    signs = worst_case_signs(spec)
    worst = worst_case_imu_errors(spec, signs)
    off = ~np.eye(3, dtype=bool)
    for name, _, (triad, attr) in imu._LAYOUT:
        value, sign = getattr(worst, name), getattr(signs, name)
        sigma = getattr(getattr(spec, triad), attr)
        mask = off if name.startswith("misalign") else np.ones(value.shape, bool)
        assert np.array_equal(value[mask], 3.0 * sigma * sign[mask]), name
        assert np.all(value[~mask] == 0.0)
    no_gm = worst_case_imu_errors(spec, signs, include_gauss_markov=False)
    assert not np.any(no_gm.gm_accel0_b) and not np.any(no_gm.gm_gyro0_b)
    assert np.array_equal(no_gm.bias_accel_b, worst.bias_accel_b)
    pos = worst_case_imu_errors(spec, ImuErrorSigns.positive())
    assert np.all(pos.scale_gyro == 3.0 * spec.gyro.scale_factor)
    with pytest.raises(ValueError, match="only \\+1 and -1"):
        values = {f: np.ones(s) for f, s, _ in imu._LAYOUT}
        ImuErrorSigns(**{**values, "scale_gyro": np.array([1.0, 0.0, 1.0])})


def _score(spec, signs, C_n_b=None, los=None):
    e = session_position_error_n(worst_case_imu_errors(spec, signs), C_n_b)
    return float(e @ los) if los is not None else float(np.hypot(e[0], e[2]))


@pytest.mark.parametrize("heading_deg", [0.0, 37.0])
def test_worst_case_signs_maximise_the_horizontal_error(heading_deg):
    spec = imu_preset("tactical")  # gyro terms comparable with the accelerometer ones
    C_n_b = R_y(heading_deg * DEG).T
    signs = worst_case_signs(spec, C_n_b)
    best = _score(spec, signs, C_n_b)
    slots, c = imu._elementary_contributions(spec, C_n_b, 11.0, imu._DEFAULT_LAT, True)
    h = c[:, [0, 2]]
    # the exact optimum is max_u sum |u . h_p|: a fine grid of u gives a lower bound close to it
    ang = np.linspace(0.0, 2.0 * np.pi, 20001)
    grid = np.abs(h @ np.stack([np.cos(ang), np.sin(ang)])).sum(axis=0).max()
    assert grid <= best * (1 + 1e-12) and best <= grid * (1 + 1e-6)
    # no single flip and no random pattern does better
    s = np.array([getattr(signs, name)[idx] for name, idx in slots])
    for p in range(len(s)):
        flipped = s.copy()
        flipped[p] *= -1
        assert np.linalg.norm(flipped @ h) <= best * (1 + 1e-12)
    r = np.random.default_rng(0).choice([-1.0, 1.0], size=(3000, len(s)))
    assert np.linalg.norm(r @ h, axis=1).max() <= best * (1 + 1e-12)
    # documented tie-break: the first contributing error (accelerometer x bias here) is +1
    assert signs.bias_accel_b[0] == 1.0


def test_worst_case_signs_along_line_of_sight():
    spec = imu_preset("paper")
    los = np.array([0.3, -0.2, 0.9])
    los /= np.linalg.norm(los)
    signs = worst_case_signs(spec, los_n=los)
    slots, c = imu._elementary_contributions(spec, None, 11.0, imu._DEFAULT_LAT, True)
    assert _score(spec, signs, los=los) == pytest.approx(np.abs(c @ los).sum(), rel=1e-12)
    with pytest.raises(ValueError, match="los_n"):
        worst_case_signs(spec, los_n=[0.0, 0.0, 0.0])


def test_default_worst_case_for_paper_sensors():
    """Level flight heading north: accelerometer biases x (north) and z (east) add up."""
    spec = imu_preset("paper")
    worst = worst_case_imu_errors(spec)
    e = session_position_error_n(worst)
    # north and east each 0.5 * 3 * (5.8e-4 g + 5.8e-5 g + 5 arcsec * g) * (11 s)^2 = 1.18 m;
    # the gyro terms add ~1e-5 m
    a = 3.0 * (spec.accel.bias_mps2 + spec.accel.bias_instability_mps2 + spec.accel.misalignment_rad * G0)
    assert e[0] == pytest.approx(0.5 * a * 121.0, rel=1e-3)
    assert e[2] == pytest.approx(0.5 * a * 121.0, rel=1e-3)
    assert worst.bias_accel_b[0] > 0 and worst.bias_accel_b[2] > 0


def _strapdown_position_error(errors, C_n_b0, T=11.0, dt=0.01):
    """Nonlinear strapdown of an IMU at rest in a flat non-rotating frame with constant errors."""
    n = round(T / dt)
    dvel_b = np.tile(C_n_b0.T @ [0.0, G0, 0.0] * dt, (n, 1))
    ideal = ImuSamples(np.arange(n + 1) * dt, np.zeros((n, 3)), dvel_b)
    meas = apply_imu_errors(ideal, errors, ImuSpec(), np.random.default_rng(0))
    k = np.arange(n) + 0.5
    C_mid = C_n_b0 @ rotvec_to_dcm(k[:, None] * meas.dtheta_b[0])  # constant rate: exact attitude
    dv_n = np.einsum("kij,kj->ki", C_mid, meas.dvel_b) - np.array([0.0, G0, 0.0]) * dt
    v = np.vstack([np.zeros(3), np.cumsum(dv_n, axis=0)])
    return (0.5 * (v[:-1] + v[1:]) * dt).sum(axis=0)


@pytest.mark.parametrize(
    "field,value",
    [
        ("bias_accel_b", [1e-3 * G0, -2e-3 * G0, 0.5e-3 * G0]),
        ("misalign_accel", [[0, 2e-4, 0], [0, 0, 0], [0, -3e-4, 0]]),
        ("bias_gyro_b", [10 * DEG_PER_H, -5 * DEG_PER_H, 20 * DEG_PER_H]),
        ("g_sens_gyro", [[0, 5 * DEG_PER_H / G0, 0], [0, 0, 0], [0, -8 * DEG_PER_H / G0, 0]]),
    ],
)
def test_closed_form_session_error_matches_strapdown(field, value):
    """The worst-case score (linear propagation) against a nonlinear strapdown integration."""
    errors = errors_with(**{field: np.array(value, dtype=float)})
    C_n_b = R_y(-25.0 * DEG).T  # heading 25 deg east of north, level
    closed = session_position_error_n(errors, C_n_b, lat=0.0)
    # lat=0 and the IMU's true rate zero: only the Earth-rate scale terms differ (they are zero here)
    numeric = _strapdown_position_error(errors, C_n_b)
    np.testing.assert_allclose(numeric, closed, rtol=2e-3, atol=1e-3 * np.abs(closed).max())


def test_engineering_round_trip_and_units():
    for name in IMU_PRESETS:
        spec = imu_preset(name)
        eng = spec_to_engineering(spec)
        assert set(eng) == set(ENGINEERING_KEYS)
        back = spec_from_engineering(eng)
        for triad in ("accel", "gyro"):
            for f in dataclasses.fields(getattr(spec, triad)):
                value = getattr(getattr(spec, triad), f.name)
                assert getattr(getattr(back, triad), f.name) == pytest.approx(value, rel=1e-14)
        again = spec_to_engineering(back)
        for key in eng:
            assert again[key] == pytest.approx(eng[key], rel=1e-14, abs=0)
    eng = {
        "accel": {
            "bias_g": 5.8e-4,
            "vrw_mps_sqrth": 0.003,
            "scale_factor_ppm": 15.0,
            "misalignment_arcsec": 5.0,
        },
        "gyro.bias_deg_h": 0.0008,
        "gyro.arw_deg_sqrth": 0.0005,
        "gyro.g_sensitivity_deg_h_per_g": 1.0,
        "rate_hz": 400,
    }
    spec = spec_from_engineering(eng)
    assert spec.accel.bias_mps2 == pytest.approx(5.8e-4 * 9.80665, rel=1e-15)
    assert spec.accel.vrw_mps_rts == pytest.approx(0.003 / 60.0, rel=1e-15)
    assert spec.accel.scale_factor == pytest.approx(15e-6, rel=1e-15)
    assert spec.accel.misalignment_rad == pytest.approx(5.0 * math.pi / 180 / 3600, rel=1e-15)
    assert spec.gyro.bias_radps == pytest.approx(0.0008 * math.pi / 180 / 3600, rel=1e-15)
    assert spec.gyro.arw_rad_rts == pytest.approx(0.0005 * math.pi / 180 / 60, rel=1e-15)
    assert spec.gyro.g_sensitivity_radps_per_mps2 == pytest.approx(math.pi / 180 / 3600 / 9.80665, rel=1e-15)
    assert spec.rate_hz == 400.0 and spec.dt == 1.0 / 400.0
    back = spec_to_engineering(spec)  # engineering -> SI -> engineering
    flat = {"gyro.bias_deg_h": 0.0008, "gyro.arw_deg_sqrth": 0.0005, "gyro.g_sensitivity_deg_h_per_g": 1.0}
    flat.update({f"accel.{k}": v for k, v in eng["accel"].items()})
    for key, value in flat.items():
        assert back[key] == pytest.approx(value, rel=1e-14)
    assert back["gyro.bias_tau_s"] == 300.0 and back["accel.bias_instability_g"] == 0.0
    # a base preset, by argument or by key; left-out keys keep the base's values
    tuned = spec_from_engineering({"preset": "paper", "gyro": {"arw_deg_sqrth": 0.001}})
    assert tuned.gyro.arw_rad_rts == pytest.approx(0.001 * DEG_PER_SQRT_H)
    assert tuned.accel == imu_preset("paper").accel
    assert spec_from_engineering({"gyro.arw_deg_sqrth": 0.001}, base="paper") == tuned


def test_paper_preset_readings():
    p = imu_preset("paper")
    assert p.gyro.bias_instability_radps == pytest.approx(0.0008 * DEG_PER_H)
    assert p.gyro.bias_tau_s == 300.0 and p.accel.bias_tau_s == 300.0
    assert p.gyro.arw_rad_rts == pytest.approx(0.0005 * DEG_PER_SQRT_H)
    assert p.gyro.g_sensitivity_radps_per_mps2 * G0 == pytest.approx(1e-8)
    assert p.gyro.scale_factor == 1e-6
    assert p.accel.bias_mps2 == pytest.approx(5.8e-4 * G0)
    assert p.accel.bias_instability_mps2 == pytest.approx(5.8e-5 * G0)
    assert p.accel.scale_factor == pytest.approx(15 * PPM)
    # 1e-6 g sigma of the 200 Hz samples (mean specific force over 5 ms)
    assert p.accel.vrw_mps_rts / math.sqrt(p.dt) == pytest.approx(1e-6 * G0)
    assert p.accel.misalignment_rad == pytest.approx(5 * ARCSEC)


def test_spec_validation_messages():
    with pytest.raises(ValueError, match="unknown IMU preset 'strategic'"):
        imu_preset("strategic")
    with pytest.raises(ValueError, match=r"unknown IMU spec key\(s\) \['gyro.bias_dph'\]"):
        spec_from_engineering({"gyro.bias_dph": 1.0})
    with pytest.raises(ValueError, match="gyro.arw_rad_rts is a 1-sigma value and must be >= 0"):
        spec_from_engineering({"gyro.arw_deg_sqrth": -1.0})
    with pytest.raises(ValueError, match="accel.bias_tau_s must be > 0 s"):
        spec_from_engineering({"accel.bias_tau_s": 0.0})
    with pytest.raises(ValueError, match="accel.bias_g must be a number"):
        spec_from_engineering({"accel.bias_g": "big"})
    with pytest.raises(ValueError, match="rate_hz must be > 0"):
        ImuSpec(rate_hz=0.0)
    with pytest.raises(ValueError, match="ideal samples need"):
        bad = ImuSamples(np.arange(3.0), np.zeros((3, 3)), np.zeros((2, 3)))
        apply_imu_errors(bad, ImuErrors.zeros(), ImuSpec(), np.random.default_rng(0))


def test_noise_model_for_the_estimators():
    p = imu_preset("paper")
    m = imu_noise_model(p)
    assert m.gyro_arw_rad_rts == pytest.approx(p.gyro.arw_rad_rts) and m.accel_vrw_mps_rts == pytest.approx(p.accel.vrw_mps_rts)
    assert m.accel_gm_psd_m2ps5 == pytest.approx(2 * p.accel.bias_instability_mps2**2 / 300.0)
    assert m.gyro_gm_sigma_radps == p.gyro.bias_instability_radps and m.gyro_gm_tau_s == 300.0
    assert m.accel_bias_sigma_mps2 == p.accel.bias_mps2
    # exact discretisation reproduces the stationary variance from the continuous PSD
    phi, q = gauss_markov_discrete(m.accel_gm_sigma_mps2, m.accel_gm_tau_s, 0.005)
    assert q == pytest.approx(m.accel_gm_psd_m2ps5 * m.accel_gm_tau_s / 2 * (1 - phi**2), rel=1e-12)


def _imports(path):
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            names.add(node.module)
    return names


def test_import_boundaries():
    sim = _imports(SRC / "simulation" / "imu.py")
    assert not any(n.startswith("micronav.estimation") for n in sim)
    core = _imports(SRC / "core" / "sensor_spec.py")
    allowed = ("numpy", "micronav.core", "__future__", "math", "collections", "dataclasses", "typing")
    assert all(n.startswith(allowed) for n in core), core


def test_history_sums_are_formed_on_read_and_the_time_axis_is_shared():
    spec = imu_preset("paper")
    rng = np.random.default_rng(21)
    errors = draw_imu_errors(spec, rng)
    ideal = level_flight_samples(3000, seed=2)
    out, hist = simulate_imu(ideal, errors, spec, rng)
    assert type(hist.__dict__["bias_gyro_b"]) is imu._BiasPlusPath  # not formed yet
    np.testing.assert_array_equal(hist.bias_accel_b, errors.bias_accel_b[None, :] + hist.gm_accel_b)
    np.testing.assert_array_equal(hist.bias_gyro_b, errors.bias_gyro_b[None, :] + hist.gm_gyro_b)
    assert hist.bias_gyro_b is hist.bias_gyro_b  # kept once formed
    assert hist.t is out.t and out.t is not ideal.t
    np.testing.assert_array_equal(out.t, ideal.t)
    given = imu.ImuErrorHistory(hist.t, hist.gm_accel_b, hist.gm_gyro_b, hist.bias_accel_b, hist.bias_gyro_b)
    assert given.bias_accel_b is hist.bias_accel_b
    with pytest.raises(dataclasses.FrozenInstanceError):
        hist.bias_accel_b = None
    with pytest.raises(TypeError):
        imu.ImuErrorHistory(hist.t, hist.gm_accel_b, hist.gm_gyro_b)  # the sums stay required fields


def test_gauss_markov_path_takes_the_kernel_on_a_long_flights_time_grid(monkeypatch):
    # at 10 h the steps of t0 + k / 200 jitter by the tags' rounding (~2 ulp of 36 000 s):
    # uniform steps all the same, not the Python loop for non-uniform ones (issue 14, 10 h)
    t = 36000.0 + np.arange(4001) * DT
    dt = np.diff(t)
    assert np.ptp(dt) > 1e-9 * dt.mean()  # what the former bound took for non-uniform steps

    def no_loop(*args):
        raise AssertionError("the non-uniform loop ran on a uniform grid")

    monkeypatch.setattr(imu, "_gauss_markov_loop", no_loop)
    x0 = np.array([1.0, -2.0, 0.5])
    got = imu._gauss_markov_path(x0, 1.5, 0.3, dt, np.random.default_rng(3))
    ref = imu._gauss_markov_path(x0, 1.5, 0.3, np.full(4000, dt.mean()), np.random.default_rng(3))
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)
