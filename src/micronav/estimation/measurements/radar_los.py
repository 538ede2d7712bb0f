"""The radar's line-of-sight velocity as a measurement of the 15-state error (eq. 1, 10; docs/model.md §7, (M-30), (M-31))."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from micronav.core.types import RadarLosObservation
from micronav.estimation.state_layout import MICRONAV15, StateLayout
from micronav.estimation.measurements.base import Linearized, kernel_columns, require_columns


@dataclass(frozen=True)
class RadarLosContext:
    """What the model needs from the navigation at the measurement time: the IMU point's
    velocity ``vel_f`` and attitude ``C_f_b`` in the Earth-fixed frame f, the body rate
    relative to the Earth ``omega_eb_b`` (rad/s), the APC lever from the IMU ``lever_b``
    (a - l, m) and its rate ``lever_rate_b`` (m/s)."""

    vel_f: np.ndarray
    C_f_b: np.ndarray
    omega_eb_b: np.ndarray
    lever_b: np.ndarray
    lever_rate_b: np.ndarray


@dataclass(frozen=True)
class RadarLosVelocity:
    """Measurement model of eq. (1), (M-30): V_RLS = u_b . V_A,b with V_A the APC velocity.

    ``attitude_coupling``: the radar measures in its own (body) axes, so an attitude error
    phi rotates the estimated velocity before the projection: h(x_hat) - h(x) =
    u_f . dV + (V_f x u_f) . phi (V_f the IMU point's velocity). With ``False`` the model keeps only the velocity slots,
    as the paper's H of eq. (10) does ((M-31) and §13).
    """

    obs: RadarLosObservation
    attitude_coupling: bool = True
    layout: StateLayout = MICRONAV15
    name: str = "radar_los_velocity"

    def predict(self, ctx: RadarLosContext) -> float:
        """h(x_hat) = u_b . V_A,b, m/s."""
        vel_apc_b = ctx.C_f_b.T @ ctx.vel_f + np.cross(ctx.omega_eb_b, ctx.lever_b) + ctx.lever_rate_b
        return float(self.obs.los_b @ vel_apc_b)

    def linearize(self, ctx: RadarLosContext) -> Linearized | None:
        """The row of the observation (:func:`row_kernel`), or None for a NaN one."""
        if not np.isfinite(self.obs.v_los_mps):
            return None
        cols = kernel_columns(self.layout)
        require_columns(cols, ("vel",) + (("att",) if self.attitude_coupling else ()), self.name)
        H = np.zeros(self.layout.n)
        f64 = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
        y, R = row_kernel(f64(ctx.vel_f), f64(ctx.C_f_b), f64(ctx.omega_eb_b), f64(ctx.lever_b), f64(ctx.lever_rate_b),
                          f64(self.obs.los_b), float(self.obs.v_los_mps), float(self.obs.sigma_mps),
                          bool(self.attitude_coupling), cols, H)
        return Linearized(self.name, y, H, R)


@njit(cache=True)
def row_kernel(vel_f, C_f_b, omega_eb_b, lever_b, lever_rate_b, los_b, v_los_mps, sigma_mps, attitude_coupling, cols,
               h_row):
    """The row of one line-of-sight velocity (eq. 1, 10, (M-30), (M-31); :class:`RadarLosVelocity`): writes
    the non-zero entries of ``h_row`` (the rest must be zero) and returns ``(y, R)``.
    ``cols`` of :func:`~.base.kernel_columns`."""
    C, v, w, lv, ld, u = C_f_b, vel_f, omega_eb_b, lever_b, lever_rate_b, los_b
    # V_A,b = C^T v + omega x l + l_dot
    a0 = C[0, 0] * v[0] + C[1, 0] * v[1] + C[2, 0] * v[2] + (w[1] * lv[2] - w[2] * lv[1]) + ld[0]
    a1 = C[0, 1] * v[0] + C[1, 1] * v[1] + C[2, 1] * v[2] + (w[2] * lv[0] - w[0] * lv[2]) + ld[1]
    a2 = C[0, 2] * v[0] + C[1, 2] * v[1] + C[2, 2] * v[2] + (w[0] * lv[1] - w[1] * lv[0]) + ld[2]
    y = u[0] * a0 + u[1] * a1 + u[2] * a2 - v_los_mps
    # u_f = C u_b
    f0 = C[0, 0] * u[0] + C[0, 1] * u[1] + C[0, 2] * u[2]
    f1 = C[1, 0] * u[0] + C[1, 1] * u[1] + C[1, 2] * u[2]
    f2 = C[2, 0] * u[0] + C[2, 1] * u[1] + C[2, 2] * u[2]
    iv, ia = cols[1], cols[2]
    h_row[iv], h_row[iv + 1], h_row[iv + 2] = f0, f1, f2
    if attitude_coupling:
        # only the navigation velocity is rotated by the attitude error; the lever-arm
        # terms are computed in body axes and do not depend on it: H_att = (V_f x u_f)^T
        h_row[ia] = v[1] * f2 - v[2] * f1
        h_row[ia + 1] = v[2] * f0 - v[0] * f2
        h_row[ia + 2] = v[0] * f1 - v[1] * f0
    return y, sigma_mps * sigma_mps
