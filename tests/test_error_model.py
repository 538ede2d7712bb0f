"""Tier 4: the linearised error model (eq. 6-8, docs/model.md (M-45), (M-46)) against the nonlinear strapdown
(eq. 2-5, (M-41)–(M-44)), and the correction (eq. 9-10, (M-49), (M-31)) against closed-form least squares."""

import numpy as np
import pytest

from micronav.core import _kernels as ck
from micronav.core import earth, rotations
from micronav.core.types import ImuSamples
from micronav.estimation import correction, error_model, strapdown
from micronav.estimation.state_layout import MICRONAV15 as L
from micronav.estimation.measurements.base import Linearized

from reference import estimation as oracle


def _session_imu(duration=11.0, rate=200.0):
    """Level flight at 200 m/s heading north-east in KSK with a gentle manoeuvre: the
    increments are those of a body at rest plus a small sinusoidal specific force and rate,
    which is enough to exercise every coupling of F (exactness is not needed here)."""
    lat, lon, h = 0.95, 0.65, 6000.0
    frame = strapdown.EarthFixedFrame.ksk(lat, lon, h)
    C_f_b = rotations.euler_to_C_b_n(-0.8, 0.03, 0.01).T
    n = int(duration * rate)
    t = np.arange(n + 1) / rate
    tm = 0.5 * (t[1:] + t[:-1])
    g_f = frame.gravity_f(np.zeros(3))
    f_b = C_f_b.T @ (-g_f) + 0.3 * np.sin(0.5 * tm)[:, None] * np.array([1.0, 0.2, -0.5])
    w_b = C_f_b.T @ frame.omega_ie_f + 0.01 * np.cos(0.3 * tm)[:, None] * np.array([0.1, 1.0, 0.05])
    imu = ImuSamples(t, w_b / rate, f_b / rate)
    vel0 = C_f_b @ np.array([200.0, 0.0, 0.0])
    return frame, strapdown.NavState(np.zeros(3), vel0, C_f_b), imu


def test_strapdown_kernel_matches_numpy_reference():
    frame, s0, imu = _session_imu(duration=2.0)
    a = strapdown.integrate(frame, s0, imu)
    b = oracle.integrate(frame, s0, imu)
    np.testing.assert_allclose(a.pos_f, b.pos_f, atol=1e-9)
    np.testing.assert_allclose(a.vel_f, b.vel_f, atol=1e-11)
    np.testing.assert_allclose(a.C_f_b, b.C_f_b, atol=1e-13)


def test_numba_gravity_matches_core():
    pos = earth.geodetic_to_ecef(0.7, -1.2, 9000.0)
    out = np.empty(3)
    ck.gravity_e_one(*pos, out)  # the compiled gravity the strapdown calls
    np.testing.assert_allclose(out, earth.gravity_e(pos), rtol=1e-15, atol=1e-14)


def test_linear_error_model_matches_nonlinear_strapdown():
    frame, s0, imu = _session_imu()
    nominal = strapdown.integrate(frame, s0, imu)
    dx0 = np.zeros(L.n)
    dx0[L.pos] = [5.0, -3.0, 2.0]
    dx0[L.vel] = [0.1, -0.05, 0.08]
    dx0[L.att] = [1e-4, -2e-4, 1.5e-4]
    dx0[L.ba] = [1e-3, -5e-4, 8e-4]
    dx0[L.bg] = [2e-6, -1e-6, 3e-6]
    s1 = strapdown.NavState(
        s0.pos_f + dx0[L.pos], s0.vel_f + dx0[L.vel], rotations.rotvec_to_dcm(-dx0[L.att]) @ s0.C_f_b
    )
    imu1 = ImuSamples(imu.t, imu.dtheta_b + dx0[L.bg] * imu.dt[:, None], imu.dvel_b + dx0[L.ba] * imu.dt[:, None])
    perturbed = strapdown.integrate(frame, s1, imu1)
    prop = error_model.propagate(frame, nominal, np.zeros((6, 6)), step=10)
    pred = correction.propagate_errors(prop.Phi, dx0)
    idx = np.searchsorted(nominal.t, prop.t)
    d_pos = perturbed.pos_f[idx] - nominal.pos_f[idx]
    d_vel = perturbed.vel_f[idx] - nominal.vel_f[idx]
    d_att = rotations.small_angle_error(perturbed.C_f_b[idx], nominal.C_f_b[idx])
    for actual, block in [(d_pos, L.pos), (d_vel, L.vel), (d_att, L.att)]:
        err = np.linalg.norm(actual - pred[:, block], axis=1)
        scale = np.linalg.norm(actual, axis=1)
        assert np.all(err <= 0.02 * scale + 1e-9), (block, (err / scale).max())
    # the error at T is dominated by the modelled terms, far above the mismatch
    assert np.linalg.norm(d_pos[-1]) > 5.0


def test_process_noise_matches_monte_carlo_of_noise_only():
    """Qd of the velocity block against the closed form vrw^2 t for white accelerometer noise."""
    frame, s0, imu = _session_imu(duration=5.0)
    nominal = strapdown.integrate(frame, s0, imu)
    vrw = 1e-4
    prop = error_model.propagate(frame, nominal, error_model.noise_density(vrw, 0.0), step=50)
    t = prop.t - prop.t[0]
    var_v = np.einsum("kii->ki", prop.Qd[:, L.vel, L.vel]).sum(axis=1)
    np.testing.assert_allclose(var_v[1:], 3 * vrw**2 * t[1:], rtol=1e-3)
    var_p = np.einsum("kii->ki", prop.Qd[:, L.pos, L.pos]).sum(axis=1)
    np.testing.assert_allclose(var_p[1:], 3 * vrw**2 * t[1:] ** 3 / 3, rtol=2e-3)


def test_rls_single_measurement_closed_form():
    rng = np.random.default_rng(5)
    n = 4
    A = rng.normal(size=(n, n))
    P0 = A @ A.T + np.eye(n)
    Phi = np.eye(n) + 0.1 * rng.normal(size=(n, n))
    Qd = 0.01 * np.eye(n)
    H = rng.normal(size=n)
    y, r = 0.7, 0.04
    res = correction.rls_initial_error(P0, [(Linearized("m", y, H, r), Phi, Qd)], inflation=2.0)
    h0 = H @ Phi
    P = 4.0 * P0
    s = h0 @ P @ h0 + r + H @ Qd @ H
    np.testing.assert_allclose(res.dx0, P @ h0 * y / s, rtol=1e-12)
    np.testing.assert_allclose(res.P0_post, P - np.outer(P @ h0, P @ h0) / s, rtol=1e-10, atol=1e-12)


def test_rls_sequential_equals_batch_least_squares():
    rng = np.random.default_rng(6)
    n, m = 5, 8
    P0 = np.diag(rng.uniform(0.5, 2.0, n))
    Hs = rng.normal(size=(m, n))
    ys = rng.normal(size=m)
    rs = rng.uniform(0.1, 0.3, m)
    meas = [(Linearized("m", ys[i], Hs[i], rs[i]), np.eye(n), np.zeros((n, n))) for i in range(m)]
    res = correction.rls_initial_error(P0, meas)
    info = np.linalg.inv(P0) + Hs.T @ np.diag(1 / rs) @ Hs
    x_batch = np.linalg.solve(info, Hs.T @ (ys / rs))
    np.testing.assert_allclose(res.dx0, x_batch, rtol=1e-10)
    np.testing.assert_allclose(res.P0_post, np.linalg.inv(info), rtol=1e-9)


def test_scalar_update_rejects_nonpositive_variance():
    with pytest.raises(ValueError, match="innovation variance"):
        correction.scalar_update(np.zeros(2), np.zeros((2, 2)), np.ones(2), 1.0, 0.0)


def test_series_discretisation_matches_van_loan():
    frame, s0, imu = _session_imu(duration=1.0)
    nav = strapdown.integrate(frame, s0, imu)
    Gam = frame.C_f_e @ earth.gravity_gradient_e(frame.to_e(nav.pos_f[0])) @ frame.C_f_e.T
    F, G = error_model.system_matrices(nav.fsf_f[0], nav.C_f_b[0], frame.omega_ie_f, Gam)
    Qc = error_model.noise_density(1e-4, 1e-6)
    for dt in (0.005, 0.1, 0.5):
        P1, Q1 = error_model.van_loan(F, G, Qc, dt)
        P2, Q2 = error_model.discretize(F, G, Qc, dt)
        np.testing.assert_allclose(P2, P1, rtol=1e-8, atol=1e-11)
        np.testing.assert_allclose(Q2, Q1, rtol=1e-6, atol=1e-22)
