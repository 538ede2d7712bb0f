"""Strapdown inertial navigation in an Earth-fixed frame (eq. 2-5, docs/model.md §10.2, (M-41)–(M-43)).

One mechanisation serves both algorithms: the frame ``f`` is any frame fixed to the Earth,
given by its origin (ECEF, m) and the constant DCM ``C_f_e``. With ``C_f_e = I`` and a zero
origin it is ECEF (the main algorithm); with ``C_f_e = C_n_e(lat0, lon0)`` and the origin at
O(t0) it is the session frame KSK (micronavigation, docs/model.md §10.1, §10.2). In an Earth-fixed frame
the paper's equations read

    (2)  dR/dt = V,   dV/dt = N*_f + g*(R) - 2 U x V
    (3)  N*_f = M^T N_b
    (4)  dM/dt = -[Y x] M,  Y = omega - U_b          (M = C_b_f, eq. 5 for [Y x]; (M-41)–(M-43))

with g* the normal gravity (gravitation plus centrifugal) at the current position, so the
centripetal term of the rotating frame is inside g*.

Discretisation (increment k spans [t_k, t_k+1]): attitude by the rotation vector with the
two-sample coning term; velocity from the specific-force increment rotated with the
rotation and sculling terms and the frame's own rotation over half a step; gravity and
Coriolis at the predicted mid-step; position by the trapezoid. The kernel is numba
compiled; its plain numpy oracle is in ``tests/reference/estimation.py``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from micronav.core import earth
from micronav.core._kernels import gravity_e_one, rotvec_to_dcm_rodrigues
from micronav.core.types import ImuSamples


@dataclass(frozen=True)
class EarthFixedFrame:
    """An Earth-fixed Cartesian frame f: ``pos_e = origin_e + C_f_e.T @ pos_f``."""

    origin_e: np.ndarray
    C_f_e: np.ndarray

    @staticmethod
    def ecef() -> "EarthFixedFrame":
        return EarthFixedFrame(np.zeros(3), np.eye(3))

    @staticmethod
    def ksk(lat0: float, lon0: float, h0: float) -> "EarthFixedFrame":
        """The session frame KSK: the normal frame (north, up, east) at (lat0, lon0, h0),
        origin there, frozen (fixed to ECEF) for the whole session (docs/model.md §2.1)."""
        return EarthFixedFrame(earth.geodetic_to_ecef(lat0, lon0, h0), earth.C_n_e(lat0, lon0))

    @property
    def omega_ie_f(self) -> np.ndarray:
        """Earth rate U in f (docs/model.md §2.3, (M-3): Omega_E (cos phi_k, sin phi_k, 0) in KSK)."""
        return self.C_f_e @ earth.OMEGA_IE_E

    def to_e(self, pos_f):
        return self.origin_e + np.asarray(pos_f) @ self.C_f_e

    def from_e(self, pos_e):
        return (np.asarray(pos_e) - self.origin_e) @ self.C_f_e.T

    def vec_to_e(self, vec_f):
        return np.asarray(vec_f) @ self.C_f_e

    def vec_from_e(self, vec_e):
        return np.asarray(vec_e) @ self.C_f_e.T

    def gravity_f(self, pos_f):
        """g* of eq. (2), (M-41) with (M-5), at ``pos_f``, in f."""
        return self.vec_from_e(earth.gravity_e(self.to_e(pos_f)))


@dataclass(frozen=True)
class NavState:
    """One navigation state in frame f: IMU point position, Earth-relative velocity, attitude."""

    pos_f: np.ndarray
    vel_f: np.ndarray
    C_f_b: np.ndarray


@dataclass(frozen=True)
class NavSolution:
    """Strapdown output at the increment boundaries ``t`` (N+1,): ``pos_f`` (N+1, 3),
    ``vel_f`` (N+1, 3), ``C_f_b`` (N+1, 3, 3), and the mean specific force in f over each
    increment ``fsf_f`` (N, 3) (needed by the error model, eq. 8, (M-46))."""

    t: np.ndarray
    pos_f: np.ndarray
    vel_f: np.ndarray
    C_f_b: np.ndarray
    fsf_f: np.ndarray

    def state(self, k: int) -> NavState:
        return NavState(self.pos_f[k].copy(), self.vel_f[k].copy(), self.C_f_b[k].copy())


def compensate(imu: ImuSamples, accel_bias_b=None, gyro_bias_b=None) -> ImuSamples:
    """Remove estimated sensor biases (m/s^2, rad/s; constant or (N, 3)) from the increments."""
    dt = imu.dt[:, None]
    dtheta = imu.dtheta_b if gyro_bias_b is None else imu.dtheta_b - np.asarray(gyro_bias_b) * dt
    dvel = imu.dvel_b if accel_bias_b is None else imu.dvel_b - np.asarray(accel_bias_b) * dt
    return ImuSamples(imu.t, dtheta, dvel)


# ----------------------------------------------------------------------------- numba kernel
@njit(cache=True)
def _cross(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(cache=True)
def _strapdown_kernel(pos0, vel0, C0, dtheta, dvel, t, origin_e, C_f_e, dth_prev0, dv_prev0,
                      pos, vel, C, fsf):
    n = dtheta.shape[0]
    U = np.empty(3)
    for i in range(3):
        U[i] = C_f_e[i, 2] * earth.OMEGA_E
    pos[0] = pos0
    vel[0] = vel0
    C[0] = C0
    dth_p = dth_prev0.copy()
    dv_p = dv_prev0.copy()
    tmp = np.empty(3)
    tmp2 = np.empty(3)
    phi = np.empty(3)
    dvb = np.empty(3)
    dvf = np.empty(3)
    g_e = np.empty(3)
    g_f = np.empty(3)
    cor = np.empty(3)
    rot = np.empty((3, 3))
    earth_rot = np.empty((3, 3))
    last_dt = -1.0
    for k in range(n):
        dt = t[k + 1] - t[k]  # = np.diff(t)[k]
        dth = dtheta[k]
        dv = dvel[k]
        # coning: phi = dth + (1/12) dth_prev x dth
        _cross(dth_p, dth, tmp)
        for i in range(3):
            phi[i] = dth[i] + tmp[i] / 12.0
        # rotation + sculling: dv + 1/2 dth x dv + 1/12 (dth_p x dv + dv_p x dth)
        _cross(dth, dv, tmp)
        _cross(dth_p, dv, tmp2)
        for i in range(3):
            dvb[i] = dv[i] + 0.5 * tmp[i] + tmp2[i] / 12.0
        _cross(dv_p, dth, tmp2)
        for i in range(3):
            dvb[i] += tmp2[i] / 12.0
        # into f with the attitude at t_k, then the frame's half-step rotation (I - 1/2 [U x] dt)
        Ck = C[k]
        for i in range(3):
            dvf[i] = Ck[i, 0] * dvb[0] + Ck[i, 1] * dvb[1] + Ck[i, 2] * dvb[2]
        _cross(U, dvf, tmp)
        for i in range(3):
            dvf[i] -= 0.5 * dt * tmp[i]
        # gravity and Coriolis at the predicted mid-step
        _cross(U, vel[k], cor)
        for i in range(3):
            tmp2[i] = pos[k, i] + 0.5 * dt * vel[k, i]
        for i in range(3):
            tmp[i] = origin_e[i] + C_f_e[0, i] * tmp2[0] + C_f_e[1, i] * tmp2[1] + C_f_e[2, i] * tmp2[2]
        gravity_e_one(tmp[0], tmp[1], tmp[2], g_e)
        for i in range(3):
            g_f[i] = C_f_e[i, 0] * g_e[0] + C_f_e[i, 1] * g_e[1] + C_f_e[i, 2] * g_e[2]
        for i in range(3):
            tmp2[i] = vel[k, i] + 0.5 * (dvf[i] + (g_f[i] - 2.0 * cor[i]) * dt)
        _cross(U, tmp2, cor)
        for i in range(3):
            vel[k + 1, i] = vel[k, i] + dvf[i] + (g_f[i] - 2.0 * cor[i]) * dt
            pos[k + 1, i] = pos[k, i] + 0.5 * dt * (vel[k, i] + vel[k + 1, i])
            fsf[k, i] = dvf[i] / dt
        # attitude: C_{k+1} = exp(-[U x] dt) C_k exp([phi x])
        rotvec_to_dcm_rodrigues(phi[0], phi[1], phi[2], rot)
        if dt != last_dt:  # the Earth-rotation DCM depends on dt only
            for i in range(3):
                tmp[i] = -U[i] * dt
            rotvec_to_dcm_rodrigues(tmp[0], tmp[1], tmp[2], earth_rot)
            last_dt = dt
        Cn = C[k + 1]
        for i in range(3):
            for j in range(3):
                s = 0.0
                for m in range(3):
                    s += Ck[i, m] * rot[m, j]
                Cn[i, j] = s
        for j in range(3):
            a0, a1, a2 = Cn[0, j], Cn[1, j], Cn[2, j]
            for i in range(3):
                Cn[i, j] = earth_rot[i, 0] * a0 + earth_rot[i, 1] * a1 + earth_rot[i, 2] * a2
        for i in range(3):
            dth_p[i] = dth[i]
            dv_p[i] = dv[i]


def integrate(frame: EarthFixedFrame, state0: NavState, imu: ImuSamples,
              prev_increments=None) -> NavSolution:
    """Integrate eq. (2)-(4), (M-41)–(M-44), over the increments of ``imu`` from ``state0`` at ``imu.t[0]``.

    ``prev_increments``: (dtheta_b, dvel_b) of the increment before the first one, for the
    coning and sculling terms of the first step (zeros when not given).
    """
    c = np.ascontiguousarray
    dtheta = c(imu.dtheta_b, dtype=float)
    n = len(dtheta)
    t = c(imu.t, dtype=float)
    if t.shape != (n + 1,):
        raise ValueError(f"imu.t must hold the {n + 1} boundaries of the {n} increments, got shape {t.shape}")
    pos = np.empty((n + 1, 3))
    vel = np.empty((n + 1, 3))
    C = np.empty((n + 1, 3, 3))
    fsf = np.empty((n, 3))
    if prev_increments is None:
        dth_p = dv_p = _ZERO3
    else:
        dth_p = c(prev_increments[0], dtype=float)
        dv_p = c(prev_increments[1], dtype=float)
    _strapdown_kernel(
        c(state0.pos_f, dtype=float), c(state0.vel_f, dtype=float), c(state0.C_f_b, dtype=float), dtheta,
        c(imu.dvel_b, dtype=float), t, c(frame.origin_e, dtype=float), c(frame.C_f_e, dtype=float),
        dth_p, dv_p, pos, vel, C, fsf,
    )
    return NavSolution(np.asarray(imu.t, dtype=float), pos, vel, C, fsf)


_ZERO3 = np.zeros(3)
_ZERO3.setflags(write=False)
