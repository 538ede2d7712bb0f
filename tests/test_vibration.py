"""Vibration at the IMU mount (docs/model.md (M-62)–(M-65), docs/world.md ``world.vibration``):
the increments against closed forms and the exact kinematics, coning and sculling against
the textbook rates, the accelerometers' rectification, and the switches' input checks."""

from __future__ import annotations

import numpy as np
import pytest

from micronav import scenario, world
from micronav.core.rotations import rotvec_to_dcm
from micronav.core.types import ImuSamples
from micronav.core.units import G0
from micronav.estimation import strapdown
from micronav.simulation import vibration as vib_sim

RATE = 200.0
T = 1.0 / RATE


def _skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _log(C):
    """Rotation vector of a DCM (small angles suffice here, but exact)."""
    c = np.clip(0.5 * (np.trace(C) - 1.0), -1.0, 1.0)
    th = np.arccos(c)
    v = np.array([C[2, 1] - C[1, 2], C[0, 2] - C[2, 0], C[1, 0] - C[0, 1]])
    return 0.5 * v if th < 1e-12 else th / (2.0 * np.sin(th)) * v


def _still(n, dtheta=(0.0, 0.0, 0.0), dvel=(0.0, 0.0, 0.0)):
    t = np.arange(n + 1) * T
    return ImuSamples(t, np.tile(np.asarray(dtheta, float) * T, (n, 1)), np.tile(np.asarray(dvel, float) * T, (n, 1)))


def _one(omega, phi=(0, 0, 0), d=(0, 0, 0)):
    return vib_sim.Vibration(np.array([omega]), np.array([phi], dtype=complex), np.array([d], dtype=complex))


# ------------------------------------------------------------------------------------------
# The increments: closed forms and the exact kinematics (M-63)
# ------------------------------------------------------------------------------------------


def test_increments_of_a_single_axis_sinusoid_closed_form():
    """phi = (a sin wt, 0, 0), d_ddot = (A cos wt, 0, 0), the airframe at rest under a constant
    specific force f = (0, g, 0): dtheta_x = [a sin wt], dvel_x = f's 0 + [A/w sin wt],
    dvel_z = -(int phi_x) f_y and dvel_y = f_y T - 1/2 f_y int phi_x^2, all closed form."""
    a, A, w = 3e-5, 0.7, 2 * np.pi * 37.3
    vib = _one(w, phi=(-1j * a, 0, 0), d=(-A / w**2, 0, 0))  # d = -A/w^2 cos wt: d_ddot = A cos wt
    ideal = _still(400, dvel=(0.0, G0, 0.0))
    out, sq = vib_sim.vibrate_increments(ideal, vib)
    t0, t1 = ideal.t[:-1], ideal.t[1:]
    np.testing.assert_allclose(out.dtheta_b[:, 0], a * (np.sin(w * t1) - np.sin(w * t0)), rtol=0, atol=1e-19)
    np.testing.assert_array_equal(out.dtheta_b[:, 1:], 0.0)
    np.testing.assert_allclose(out.dvel_b[:, 0], A / w * (np.sin(w * t1) - np.sin(w * t0)), rtol=0, atol=1e-16)
    int_phi = -a / w * (np.cos(w * t1) - np.cos(w * t0))
    np.testing.assert_allclose(out.dvel_b[:, 2], -int_phi * G0, rtol=0, atol=1e-18)
    int_phi2 = a * a * (0.5 * T - (np.sin(2 * w * t1) - np.sin(2 * w * t0)) / (4 * w))
    np.testing.assert_allclose(out.dvel_b[:, 1] - G0 * T, -0.5 * G0 * int_phi2, rtol=0, atol=2e-17)  # rounding of G0 T
    int_a2 = A * A * (0.5 * T + (np.sin(2 * w * t1) - np.sin(2 * w * t0)) / (4 * w))
    np.testing.assert_allclose(sq[:, 0], int_a2, rtol=1e-12)


def _exact_rates(vib, t, omega_B, f_B):
    """omega_S = C_S_B omega_B + J_r(phi) phi_dot, f_S = C_S_B (f_B + d_ddot + 2 omega_B x d_dot),
    with the exact rotation (Rodrigues) and the exact right Jacobian."""
    phi, _ = vib.evaluate(t)
    phid, dd = vib.evaluate(t, 1)
    _, ddd = vib.evaluate(t, 2)
    om, fs = np.empty_like(phi), np.empty_like(phi)
    for i in range(len(t)):
        p = phi[i]
        th = np.linalg.norm(p)
        K = _skew(p)
        Jr = np.eye(3) - (1 - np.cos(th)) / th**2 * K + (th - np.sin(th)) / th**3 * K @ K
        C_S_B = rotvec_to_dcm(p).T
        om[i] = C_S_B @ omega_B + Jr @ phid[i]
        fs[i] = C_S_B @ (f_B + ddd[i] + 2 * np.cross(omega_B, dd[i]))
    return om, fs


def test_increments_match_the_exact_kinematics_to_the_third_order():
    """A three-axis, five-line vibration of five times the world's angles, on a rotating and
    accelerating airframe: the kernel's increments equal the 96-point Gauss-Legendre integral
    of the exact sensed rate and force (Rodrigues rotation, exact right Jacobian) up to the
    terms that (M-63) leaves out, |phi|^2 (|phi_dot| + |w|) T and (|phi|^2 |d_ddot| +
    |phi|^3 |f| + 2 |phi| |w| |d_dot| + |w|^2 |d|) T; the second-order terms (coning,
    sculling, the airframe's cross terms) are 200 times larger and must be right."""
    rng = np.random.default_rng(4)
    m = 5
    w = 2 * np.pi * rng.uniform(20, 300, m)
    phi = 2e-5 * (rng.standard_normal((m, 3)) + 1j * rng.standard_normal((m, 3)))
    d = 1e-7 * (rng.standard_normal((m, 3)) + 1j * rng.standard_normal((m, 3)))
    vib = vib_sim.Vibration(w, phi, d)
    omega_B, f_B = np.array([0.01, -0.02, 0.005]), np.array([0.3, 9.8, -0.2])
    n = 40
    ideal = _still(n, omega_B, f_B)
    out, _ = vib_sim.vibrate_increments(ideal, vib)
    first, _ = vib_sim.vibrate_increments(ideal, vib_sim.Vibration(w, phi * 1e-6, d * 1e-6))  # first order only
    x, wq = np.polynomial.legendre.leggauss(96)
    tk = ideal.t[:, None] + 0.5 * T * (1 + x)[None, :]
    p, dd = (np.abs(v).max() for v in vib.evaluate(tk.ravel()))
    pd, ddot = (np.abs(v).max() for v in vib.evaluate(tk.ravel(), 1))
    dddot = np.abs(vib.evaluate(tk.ravel(), 2)[1]).max()
    wn, fn = np.linalg.norm(omega_B), np.linalg.norm(f_B)
    tol_th = p * p * (pd + wn) * T
    tol_v = (p * p * dddot + p**3 * fn + 2 * p * wn * ddot + wn * wn * dd) * T
    big_th, big_v = 0.0, 0.0
    for k in range(n):
        om, fs = _exact_rates(vib, tk[k], omega_B, f_B)
        ref_th, ref_v = 0.5 * T * wq @ om, 0.5 * T * wq @ fs
        np.testing.assert_allclose(out.dtheta_b[k], ref_th, rtol=0, atol=tol_th)
        np.testing.assert_allclose(out.dvel_b[k], ref_v, rtol=0, atol=tol_v)
        # the second order: what the kernel adds beyond the first-order terms (scaled back)
        lin_th = ideal.dtheta_b[k] + (first.dtheta_b[k] - ideal.dtheta_b[k]) * 1e6
        lin_v = ideal.dvel_b[k] + (first.dvel_b[k] - ideal.dvel_b[k]) * 1e6
        big_th = max(big_th, np.abs(ref_th - lin_th).max())
        big_v = max(big_v, np.abs(ref_v - lin_v).max())
    assert big_th > 200 * tol_th and big_v > 200 * tol_v
    # the kernel's 16 nodes against 96
    out96, _ = vib_sim.vibrate_increments(ideal, vib, nodes=96)
    np.testing.assert_allclose(out.dtheta_b, out96.dtheta_b, rtol=0, atol=1e-18)
    np.testing.assert_allclose(out.dvel_b, out96.dvel_b, rtol=0, atol=1e-16)


# ------------------------------------------------------------------------------------------
# Coning and sculling (M-64)
# ------------------------------------------------------------------------------------------

A_CONE, B_CONE, P_CONE = 1e-4, 1.3e-4, 1.1
W_CONE = 2 * np.pi * 50.0  # a quarter cycle per increment: the algorithms' errors are large enough to see
X = W_CONE * T


def _coning_vibration():
    # phi = (a sin wt, b sin(wt + p), 0)
    return _one(W_CONE, phi=(-1j * A_CONE, -1j * B_CONE * np.exp(1j * P_CONE), 0))


def _cone_rate():
    return 0.5 * A_CONE * B_CONE * W_CONE * np.sin(P_CONE)


def test_coning_gyros_sense_the_closed_form_rate():
    """Pure coning: the attitude is bounded, yet the z gyro's mean rate is 1/2 a b w sin p
    (Savage, Strapdown Analytics §7.1.1; Titterton & Weston §11.2.2)."""
    out, _ = vib_sim.vibrate_increments(_still(200), _coning_vibration())  # 1 s: 50 whole cycles
    assert out.dtheta_b[:, 2].sum() / 1.0 == pytest.approx(_cone_rate(), rel=1e-6)
    assert abs(out.dtheta_b[:, 0].sum()) < 1e-15 and abs(out.dtheta_b[:, 1].sum()) < 1e-15


def _attitude_drift(dtheta, coning: bool):
    """An inertial strapdown's attitude error rate (rad/s) over whole cycles, from the true
    attitude at t = T (increment 0 serves as the previous one only): C <- C exp(phi), phi =
    dth (+ dth_prev x dth / 12, the project's two-sample term, estimation/strapdown.py)."""
    vib = _coning_vibration()
    C = rotvec_to_dcm(vib.evaluate([T])[0][0])
    prev = dtheta[0]
    for d in dtheta[1:]:
        C = C @ rotvec_to_dcm(d + (np.cross(prev, d) / 12.0 if coning else 0.0))
        prev = d
    n = len(dtheta) - 1
    C_true = rotvec_to_dcm(vib.evaluate([(n + 1) * T])[0][0])
    return _log(C_true.T @ C) / (n * T)


def test_coning_simple_algorithm_drifts_by_the_closed_form_and_two_sample_by_its_residual():
    """Composing exp(dtheta) without a coning term drifts about z at 1/2 a b w sin p
    (1 - sin x / x), x = w T; the two-sample correction leaves 1/2 a b w sin p ((1 - sin x / x)
    - (1 - cos x) sin x / (3 x)) (the classical algorithm errors of a coning environment)."""
    out, _ = vib_sim.vibrate_increments(_still(401), _coning_vibration())
    simple = _attitude_drift(out.dtheta_b, coning=False)
    two = _attitude_drift(out.dtheta_b, coning=True)
    r = _cone_rate()
    assert simple[2] == pytest.approx(r * (1 - np.sin(X) / X), rel=1e-3)
    assert two[2] == pytest.approx(r * ((1 - np.sin(X) / X) - (1 - np.cos(X)) * np.sin(X) / (3 * X)), rel=1e-3)
    assert np.all(np.abs(simple[:2]) < 1e-3 * r) and np.all(np.abs(two[:2]) < 1e-3 * r)


def test_coning_project_strapdown_follows_the_true_attitude_to_its_residual():
    """The project's strapdown (estimation.strapdown, KSK frame, an IMU at rest on the Earth)
    on the vibrating increments: its attitude departs from the one it computes without the
    vibration by the bounded vibration angle plus the two-sample residual rate only."""
    lat, lon, h = 0.9, 0.6, 100.0
    frame = strapdown.EarthFixedFrame.ksk(lat, lon, h)
    from micronav.core import _kernels as ck

    g_e = np.empty(3)
    o = frame.origin_e
    ck.gravity_e_one(o[0], o[1], o[2], g_e)
    n = 400
    ideal = _still(n + 1, frame.omega_ie_f, -(frame.C_f_e @ g_e))  # body = KSK axes, at rest
    vib = _coning_vibration()
    shaken = vib_sim.vibrate_increments(ideal, vib)[0]
    s0 = strapdown.NavState(np.zeros(3), np.zeros(3), np.eye(3))
    prev = (ideal.dtheta_b[0], ideal.dvel_b[0])
    ref = strapdown.integrate(frame, s0, ideal.slice(1, n + 1), prev)
    s0v = strapdown.NavState(np.zeros(3), np.zeros(3), rotvec_to_dcm(vib.evaluate([T])[0][0]))
    got = strapdown.integrate(frame, s0v, shaken.slice(1, n + 1), (shaken.dtheta_b[0], shaken.dvel_b[0]))
    # error of the vibrating solution against its own truth: C_ref exp(phi(t))
    C_true_end = ref.C_f_b[-1] @ rotvec_to_dcm(vib.evaluate([(n + 1) * T])[0][0])
    err = _log(C_true_end.T @ got.C_f_b[-1]) / (n * T)
    r = _cone_rate()
    assert err[2] == pytest.approx(r * ((1 - np.sin(X) / X) - (1 - np.cos(X)) * np.sin(X) / (3 * X)), rel=2e-3)


S_A, S_ACC, S_P = 1e-4, 0.8, 0.7  # phi_x amplitude (rad), d_ddot_y amplitude (m/s^2), phase


def _sculling():
    # phi = (a sin wt, 0, 0), d_ddot = (0, A sin(wt + p), 0): d = -A/w^2 sin(wt + p)
    return _one(W_CONE, phi=(-1j * S_A, 0, 0), d=(0, 1j * S_ACC / W_CONE**2 * np.exp(1j * S_P), 0))


def test_sculling_closed_forms():
    """Sculling (Savage §7.2; Titterton & Weston §11.2.3): the z accelerometer senses a mean
    -1/2 a A cos p while the true velocity (d_dot, bounded) does not drift. Rotating each
    increment with the true attitude at its start and no correction drifts by 1/2 a A
    (sinc(x/2) cos(p + x/2) - cos p); the project's rotation and sculling terms leave the
    closed-form residual below."""
    vib = _sculling()
    n = 400
    out, _ = vib_sim.vibrate_increments(_still(n + 1), vib)  # increment 0: the previous one only
    t_end = n * T
    assert out.dvel_b[1:, 2].sum() / t_end == pytest.approx(-0.5 * S_A * S_ACC * np.cos(S_P), rel=1e-6)
    phi_k = vib.evaluate(out.t[:-1])[0]
    v_simple, v_corr = vib.evaluate([T], 1)[1][0].copy(), vib.evaluate([T], 1)[1][0].copy()
    pth, pdv = out.dtheta_b[0], out.dvel_b[0]
    for k in range(1, n + 1):
        C = rotvec_to_dcm(phi_k[k])
        dth, dv = out.dtheta_b[k], out.dvel_b[k]
        v_simple += C @ dv
        v_corr += C @ (dv + 0.5 * np.cross(dth, dv) + (np.cross(pth, dv) + np.cross(pdv, dth)) / 12.0)
        pth, pdv = dth, dv
    v_true = vib.evaluate([(n + 1) * T], 1)[1][0]
    s2 = np.sin(X / 2) ** 2
    simple = 0.5 * S_A * S_ACC * (np.sinc(X / 2 / np.pi) * np.cos(S_P + X / 2) - np.cos(S_P))
    resid = simple + S_A * S_ACC * s2 * np.sin(S_P) / X + S_A * S_ACC * s2 * np.cos(S_P) * np.sin(X) / (3 * X)
    assert (v_simple - v_true)[2] / t_end == pytest.approx(simple, rel=1e-3)
    assert (v_corr - v_true)[2] / t_end == pytest.approx(resid, rel=2e-3)
    assert abs(resid) < 0.2 * abs(simple)


# ------------------------------------------------------------------------------------------
# The world: draws, rectification, switches
# ------------------------------------------------------------------------------------------


def test_drawn_floor_and_lines_have_their_psd_variance():
    """The drawn acceleration's mean square per axis, averaged over draws, is the floor PSD
    times its band plus the lines' squares (5 sigma of the draws' scatter)."""
    kw = dict(floor_g2_per_hz=1e-5, floor_low_hz=20.0, floor_high_hz=300.0, lines_hz=(160.0,), lines_rms_g=(0.01,),
              rocking_radius_m=0.3)
    ms = np.array([vib_sim.draw_vibration(np.random.default_rng(s), **kw).rms()["acceleration_mps2"] ** 2
                   for s in range(300)])
    expect = (1e-5 * 280.0 + 0.01**2) * G0**2
    # each draw: 15 bins of 2 degrees of freedom; the sample mean of 300 draws x 3 axes
    sd = np.std(ms) / np.sqrt(ms.size)
    assert abs(ms.mean() - expect) < 5 * sd and sd < 0.02 * expect
    ang = np.array([vib_sim.draw_vibration(np.random.default_rng(s), **kw).rms()["rate_radps"] for s in range(5)])
    assert np.all(ang > 0.0)


def _short(*more):
    base = ["flight.duration_s=150", "sessions.start_s=0", "handover.source=scenario", "sessions.max_sessions=2"]
    return scenario.resolve_scenario("paper-1h", base + list(more))


def test_vibration_rectification_is_k_times_the_mean_square_acceleration():
    """world.imu_vibration_rectification: the measured velocity increments gain K_i a_i^2
    (K_i drawn per axis from its own stream), and nothing else changes."""
    on = world.simulate_flight(_short("world.vibration=true", "world.imu_vibration_rectification=true",
                                      "world.imu_vre_ug_per_g2=1000"))
    off = world.simulate_flight(_short("world.vibration=true"))
    np.testing.assert_array_equal(on.ideal.dvel_b, off.ideal.dvel_b)
    np.testing.assert_array_equal(on.measured.dtheta_b, off.measured.dtheta_b)
    scn = _short()
    k = world.rng(scn.seed, 0, world.Stream.VIBRATION, 1).normal(0.0, 1000e-6 / G0, 3)
    vib = world.vibration_of(scn)
    bias = (on.measured.dvel_b - off.measured.dvel_b).sum(axis=0) / (on.measured.t[-1] - on.measured.t[0])
    np.testing.assert_allclose(bias, k * vib.rms()["acceleration_mps2"] ** 2, rtol=0.02)


def test_vibration_enters_the_ideal_increments_only():
    on = world.simulate_flight(_short("world.vibration=true"))
    off = world.simulate_flight(_short())
    vib = world.vibration_of(_short())
    np.testing.assert_array_equal(on.truth.pos_e, off.truth.pos_e)
    expect, _ = vib_sim.vibrate_increments(off.ideal, vib)
    np.testing.assert_array_equal(on.ideal.dtheta_b, expect.dtheta_b)
    # measured - ideal: the same sensor errors (the IMU stream is untouched), up to the scale
    # factor and misalignment (1e-4) acting on the vibration's own increments
    shake = np.max(np.abs(on.ideal.dvel_b - off.ideal.dvel_b))
    assert np.max(np.abs((on.measured.dvel_b - on.ideal.dvel_b) - (off.measured.dvel_b - off.ideal.dvel_b))) < 1e-3 * shake


@pytest.mark.parametrize("item, key", [
    ("world.vibration_floor_low_hz=400", "vibration_floor_low_hz"),
    ("world.vibration_lines_hz=[100.0, 200.0]", "vibration_lines_hz"),
    ("world.vibration_lines_hz=[-5.0]", "vibration_lines_hz"),
    ("world.imu_vre_ug_per_g2=-1", "world.imu_vre_ug_per_g2"),
    ("world.vibration_rocking_radius_m=0", "world.vibration_rocking_radius_m"),
])
def test_bad_vibration_input_one_line(item, key):
    with pytest.raises(scenario.ScenarioError) as e:
        _short(item)
    msg = str(e.value)
    assert "\n" not in msg and key in msg


def test_nodes_follow_the_highest_frequency():
    """A 600 Hz line (a turbofan's N2): the default node count grows with the frequency, and
    the increments equal a 128-point rule's to rounding."""
    vib = vib_sim.Vibration(np.array([2 * np.pi * 600.0]), np.array([[1e-5, 2e-5j, 0.0]]),
                            np.array([[1e-7, 0.0, 1e-7j]]))
    ideal = _still(200, (0.01, 0.0, 0.0), (0.0, G0, 0.0))
    a, _ = vib_sim.vibrate_increments(ideal, vib)
    b, _ = vib_sim.vibrate_increments(ideal, vib, nodes=128)
    c, _ = vib_sim.vibrate_increments(ideal, vib, nodes=16)
    np.testing.assert_allclose(a.dtheta_b, b.dtheta_b, rtol=0, atol=1e-21)
    np.testing.assert_allclose(a.dvel_b, b.dvel_b, rtol=0, atol=1e-18)
    assert np.abs(c.dtheta_b - b.dtheta_b).max() > 100 * np.abs(a.dtheta_b - b.dtheta_b).max()
