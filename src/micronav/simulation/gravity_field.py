"""The gravity disturbance along the flight: anomaly and deflection of the vertical (docs/world.md).

Truth side only. The estimators use normal gravity (:mod:`micronav.core.earth`); the real
field differs from it by the gravity disturbance ``dg_n``. Its along-track model here is a
second-order (critically damped) Gauss-Markov process in the distance flown ``s``, with
covariance ``sigma^2 (1 + |d| / D) exp(-|d| / D)`` (the smooth along-track model of
inertial-navigation gravity studies, e.g. Jordan 1972; docs/world.md), one independent
process per component:

* the anomaly (disturbance) ``dg`` with RMS ``anomaly_rms``: ``dg > 0`` stronger gravity;
* the deflection components ``xi`` (north) and ``eta`` (east), RMS ``deflection_rms`` each.

In the normal frame (north, up, east) the disturbance of the gravity vector is
``dg_n = (-gamma xi, -dg, -gamma eta)``: the true plumb line points down by ``dg`` more and
leans by (xi, eta). The trajectory is kinematic, so the true specific force ``f = a - g``
changes by ``-dg``: :func:`add_gravity_disturbance` puts it into the ideal increments, which
are then what a perfect IMU in the true field measures.

Simplifications (stated in docs/world.md): the three components are independent (the real
deflection is the horizontal gradient of the potential whose vertical derivative is the
anomaly); the field is one process along the path, so a leg flown back over the same ground
does not see the same values.
"""

from __future__ import annotations

import math

import numpy as np

from micronav.core.types import ImuSamples

#: the standard normal gravity used to turn deflection angles into accelerations, m/s^2
_GAMMA = 9.80665


def gm2_discrete(sigma: float, corr_m: float, step_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation of the critically damped second-order Gauss-Markov process of
    correlation distance ``corr_m`` and standard deviation ``sigma`` at spacing ``step_m``:
    the state (value, derivative) has transition ``Phi`` and drive covariance ``Qd = P -
    Phi P Phi^T``, ``P = diag(sigma^2, sigma^2 / D^2)`` the stationary covariance."""
    b = 1.0 / corr_m
    e = math.exp(-b * step_m)
    phi = e * np.array([[1.0 + b * step_m, step_m], [-b * b * step_m, 1.0 - b * step_m]])
    P = np.diag([sigma**2, (sigma * b) ** 2])
    return phi, P - phi @ P @ phi.T


def gm2_path(n: int, sigma: float, corr_m: float, step_m: float, rng: np.random.Generator, k: int = 1) -> np.ndarray:
    """``k`` independent stationary paths (n, k) of the process at spacing ``step_m``. The
    draws are (n, k, 2) standard normals in order, so a longer path begins with a shorter one."""
    phi, Qd = gm2_discrete(sigma, corr_m, step_m)
    L0 = np.linalg.cholesky(np.diag([sigma**2, (sigma / corr_m) ** 2]))
    Lq = np.linalg.cholesky(Qd + 1e-30 * np.eye(2))
    z = rng.standard_normal((n, k, 2))
    out = np.empty((n, k))
    x = z[0] @ L0.T  # (k, 2) from the stationary distribution
    out[0] = x[:, 0]
    for i in range(1, n):
        x = x @ phi.T + z[i] @ Lq.T
        out[i] = x[:, 0]
    return out


def along_track_distance_m(t, vel_n) -> np.ndarray:
    """Horizontal distance flown (N,) at the samples ``t`` (N,), trapezoid of the ground speed."""
    speed = np.hypot(vel_n[:, 0], vel_n[:, 2])
    return np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t))])


def gravity_disturbance_n(dist_m, anomaly_rms: float, deflection_rms: float, corr_m: float,
                          rng: np.random.Generator) -> np.ndarray:
    """The disturbance ``dg_n`` (N, 3), m/s^2, at the along-track distances ``dist_m`` (N,,
    non-decreasing): the three processes on a grid of ``corr_m / 20`` (linear interpolation
    between its points: the variance lost there is below 0.1 %), anomaly ``anomaly_rms`` m/s^2,
    deflections ``deflection_rms`` rad."""
    dist_m = np.asarray(dist_m, dtype=float)
    step = corr_m / 20.0
    n = int(math.ceil(max(float(dist_m[-1]), 0.0) / step)) + 2
    unit = gm2_path(n, 1.0, corr_m, step, rng, k=3)
    grid = np.arange(n) * step
    comp = np.stack([np.interp(dist_m, grid, unit[:, j]) for j in range(3)], axis=1)
    return np.stack([-_GAMMA * deflection_rms * comp[:, 1], -anomaly_rms * comp[:, 0],
                     -_GAMMA * deflection_rms * comp[:, 2]], axis=1)


def add_gravity_disturbance(ideal: ImuSamples, C_n_b, dg_n) -> ImuSamples:
    """Ideal increments in the true gravity field: ``dvel_b[k] - C_b_n[k] dg_n[k] dt_k`` with
    the attitude and the disturbance at the interval's start (the disturbance changes over
    kilometres, the attitude's change within 5 ms is a 1e-4 relative error of a 1e-5 g term);
    the angular increments are unchanged."""
    t = np.asarray(ideal.t, dtype=float)
    dt = np.diff(t)
    n = len(dt)
    dg_b = np.einsum("kji,kj->ki", np.asarray(C_n_b)[:n], np.asarray(dg_n)[:n])
    return ImuSamples(t.copy(), np.asarray(ideal.dtheta_b), np.asarray(ideal.dvel_b) - dg_b * dt[:, None])
