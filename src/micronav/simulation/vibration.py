"""Airframe vibration at the IMU mount: its motion, and the exact increments of a vibrating IMU (docs/model.md (M-62)–(M-65); docs/world.md, ``world.vibration``).

Truth side only. The IMU (sensor axes S, point S) vibrates about its rest point B on the
airframe (the truth's body axes and point): a small rotation vector ``phi(t)`` (S relative to
B, ``C_B_S = exp([phi x])``) and a small displacement ``d_B(t)``. Both are sums of sinusoids
(M-62)::

    phi(t) = Re sum_j P_j exp(i w_j t),   d_B(t) = Re sum_j D_j exp(i w_j t)      (P_j, D_j complex 3-vectors)

one frequency per component, shared by the angular and the linear motion (so angular and
linear vibration of the same line or band are in a random phase relation: coning and sculling).
The components are engine lines (a deterministic RMS per axis, random phase) and a
broadband floor on log-spaced bins (a complex Gaussian amplitude whose variance is the PSD
over the bin, the frequency uniform in the bin), as :mod:`micronav.simulation.turbulence` does.
The angular vibration is the linear one divided by an effective rocking radius of the mount
(its own random amplitudes): ``PSD_alpha = PSD_a / r^2``.

Increments of the vibrating IMU over ``[t_k, t_k+1]`` of length T (M-63), from the airframe's
ideal ones ``dtheta_B``, ``dvel_B`` (rate ``w = dtheta_B / T``, force ``f = dvel_B / T`` taken
constant over the 5 ms)::

    dtheta_S = dtheta_B + [phi]_k^k+1 - (int phi) x w - 1/2 int phi x phi_dot
               + 1/2 int phi x (phi x w)
    dvel_S   = dvel_B + [d_dot]_k^k+1 + 2 w x [d]_k^k+1 - (int phi) x f - int phi x d_ddot
               + 1/2 int phi x (phi x f)

(``omega_S = C_S_B omega_B + J_r(phi) phi_dot``, ``J_r = I - [phi x] / 2 + ...``, and ``f_S = C_S_B (f_B + d_ddot + 2 omega x
d_dot)`` to second order in the vibration; the third order is (phi^3 w), 1e-12 rad/s at the
world's values). The first-order terms are closed-form integrals of the sinusoids; the
second-order ones (the coning term ``phi x phi_dot``, the sculling term ``phi x d_ddot``) by
Gauss-Legendre inside each interval (16 points per 350 Hz of the highest component at 200 Hz;
the tests compare 16 against 96 points up to 300 Hz). The increments are therefore
the exact integrals of the rate and specific force the IMU's sensors see: the non-commuting
part of the rotation is in them, and a strapdown with a coning and sculling correction
follows the true (bounded) attitude and velocity, while one without them drifts by the
closed-form rates (M-64) (tests/test_vibration.py).

The accelerometers' vibration rectification (M-65): ``K_i int d_ddot_i^2 dt`` per axis,
``K_i`` in (m/s^2)^-1, a sensor error (``world.imu_vibration_rectification``), from the
same kernel's ``int d_ddot^2``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from micronav.core.types import ImuSamples
from micronav.core.units import G0

__all__ = ["Vibration", "draw_vibration", "vibrate_increments", "rectification_increments"]

#: Gauss-Legendre nodes of the second-order terms, per 200 Hz interval
GL_NODES = 16


@dataclass(frozen=True)
class Vibration:
    """The drawn vibration: ``omega_radps`` (M,) the component frequencies; ``phi_amp`` (M, 3)
    the complex amplitudes of the rotation vector phi (S relative to B), rad; ``d_amp`` (M, 3)
    those of the displacement d_B, m (M-62)."""

    omega_radps: np.ndarray
    phi_amp: np.ndarray
    d_amp: np.ndarray

    def __post_init__(self):
        w = np.asarray(self.omega_radps, dtype=float)
        p = np.asarray(self.phi_amp, dtype=complex)
        d = np.asarray(self.d_amp, dtype=complex)
        if w.ndim != 1 or p.shape != (w.size, 3) or d.shape != (w.size, 3) or not np.all(w > 0.0):
            raise ValueError(f"Vibration: omega_radps (M,) > 0 and phi_amp, d_amp (M, 3) expected, got {w.shape}, "
                             f"{p.shape}, {d.shape}")
        for name, v in (("omega_radps", w), ("phi_amp", p), ("d_amp", d)):
            v.setflags(write=False)
            object.__setattr__(self, name, v)

    def evaluate(self, t, deriv: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """(phi, d) (N, 3), or their ``deriv``-th time derivatives, at times ``t`` (N,)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        iw = (1j * self.omega_radps) ** deriv
        E = np.exp(1j * np.multiply.outer(t, self.omega_radps))
        return (E @ (iw[:, None] * self.phi_amp)).real, (E @ (iw[:, None] * self.d_amp)).real

    def rms(self) -> dict:
        """The RMS per axis of the angle (rad), angular rate (rad/s), displacement (m),
        velocity (m/s) and acceleration (m/s^2) of the vibration (sum of |amp|^2 / 2)."""
        w = self.omega_radps[:, None]
        ms = lambda a: np.sqrt(0.5 * np.sum(np.abs(a) ** 2, axis=0))  # noqa: E731
        return {"angle_rad": ms(self.phi_amp), "rate_radps": ms(w * self.phi_amp), "displacement_m": ms(self.d_amp),
                "velocity_mps": ms(w * self.d_amp), "acceleration_mps2": ms(w * w * self.d_amp)}


def draw_vibration(rng: np.random.Generator, *, floor_g2_per_hz: float, floor_low_hz: float, floor_high_hz: float,
                   lines_hz=(), lines_rms_g=(), rocking_radius_m: float, bins_per_decade: int = 12) -> Vibration:
    """The vibration of one run (M-62): the broadband floor, a one-sided linear-acceleration
    PSD ``floor_g2_per_hz`` (g^2/Hz per axis) flat over [floor_low_hz, floor_high_hz] on
    ``bins_per_decade`` log-spaced bins, and the lines ``lines_hz`` with ``lines_rms_g`` (g RMS
    per axis) each; the angular acceleration is the linear one over ``rocking_radius_m`` (own
    amplitudes). Draw order: the bin frequencies (uniform), (bins, 2, 3, 2) normals (linear,
    angular; axis; real, imaginary), (lines, 2, 3) uniform phases."""
    lines_hz = np.atleast_1d(np.asarray(lines_hz, dtype=float))
    lines_rms = np.atleast_1d(np.asarray(lines_rms_g, dtype=float))
    if lines_hz.shape != lines_rms.shape:
        raise ValueError(f"draw_vibration: {lines_hz.size} line frequencies but {lines_rms.size} line levels")
    if not (0.0 < floor_low_hz < floor_high_hz and floor_g2_per_hz >= 0.0 and rocking_radius_m > 0.0
            and np.all(lines_hz > 0.0) and np.all(lines_rms >= 0.0)):
        raise ValueError(f"draw_vibration: need 0 < floor_low_hz < floor_high_hz, floor >= 0, radius > 0, lines > 0; "
                         f"got {floor_low_hz!r}, {floor_high_hz!r}, {floor_g2_per_hz!r}, {rocking_radius_m!r}")
    n = max(1, int(math.ceil(bins_per_decade * math.log10(floor_high_hz / floor_low_hz))))
    edges = np.geomspace(floor_low_hz, floor_high_hz, n + 1)
    f = edges[:-1] + np.diff(edges) * rng.random(n)
    var = floor_g2_per_hz * G0**2 * np.diff(edges)  # (m/s^2)^2 per bin and axis
    z = rng.standard_normal((n, 2, 3, 2))
    acc = np.sqrt(var)[:, None, None] * (z[..., 0] + 1j * z[..., 1])  # (n, 2, 3)
    ph = rng.random((lines_hz.size, 2, 3)) * 2.0 * math.pi
    acc_lines = (math.sqrt(2.0) * lines_rms * G0)[:, None, None] * np.exp(1j * ph)
    acc = np.concatenate([acc, acc_lines])
    omega = 2.0 * math.pi * np.concatenate([f, lines_hz])
    acc[:, 1] /= rocking_radius_m  # angular acceleration, rad/s^2
    amp = -acc / (omega**2)[:, None, None]  # the displacement of a sinusoidal acceleration
    return Vibration(omega, amp[:, 1], amp[:, 0])


@njit(cache=True)
def _vibration_kernel(t, omega, P, D, dth_B, dv_B, node_x, node_w, dth_out, dv_out, sq_out):
    n = dth_B.shape[0]
    m = omega.shape[0]
    q = node_x.shape[0]
    T = t[1] - t[0]
    # node phasors relative to the interval start: exp(i w (T/2)(1 + x))
    Rr = np.empty((q, m))
    Ri = np.empty((q, m))
    for a in range(q):
        for j in range(m):
            ph = omega[j] * 0.5 * T * (1.0 + node_x[a])
            Rr[a, j] = math.cos(ph)
            Ri[a, j] = math.sin(ph)
    # amplitudes: phi, phi_dot = i w P, int phi = P / (i w), d, d_dot = i w D, d_ddot = -w^2 D
    phi = np.empty((q, 3))
    phid = np.empty((q, 3))
    acc = np.empty((q, 3))
    e0r = np.empty(m)
    e0i = np.empty(m)
    for j in range(m):
        e0r[j] = math.cos(omega[j] * t[0])
        e0i[j] = math.sin(omega[j] * t[0])
    dphi = np.empty(3)
    iphi = np.empty(3)
    dd = np.empty(3)
    ddot = np.empty(3)
    con = np.empty(3)
    scu = np.empty(3)
    sq = np.empty(3)
    for k in range(n):
        h = 0.5 * (t[k + 1] - t[k])
        dphi[:] = 0.0
        iphi[:] = 0.0
        dd[:] = 0.0
        ddot[:] = 0.0
        con[:] = 0.0
        scu[:] = 0.0
        sq[:] = 0.0
        phi[:] = 0.0
        phid[:] = 0.0
        acc[:] = 0.0
        for j in range(m):
            w = omega[j]
            e1r = math.cos(w * t[k + 1])
            e1i = math.sin(w * t[k + 1])
            dr = e1r - e0r[j]
            di = e1i - e0i[j]
            for i in range(3):
                pr, pi_ = P[j, i].real, P[j, i].imag
                qr, qi = D[j, i].real, D[j, i].imag
                dphi[i] += pr * dr - pi_ * di
                # Re(P / (i w) (E1 - E0)) = (Im(P) dr + Re(P) di) / w ... with P/(i w) = (pi - i pr)/w
                iphi[i] += (pi_ * dr + pr * di) / w
                dd[i] += qr * dr - qi * di
                # Re(i w D (E1 - E0)) = -w (qi dr + qr di)
                ddot[i] += -w * (qi * dr + qr * di)
            for a in range(q):
                er = e0r[j] * Rr[a, j] - e0i[j] * Ri[a, j]
                ei = e0r[j] * Ri[a, j] + e0i[j] * Rr[a, j]
                for i in range(3):
                    pr, pi_ = P[j, i].real, P[j, i].imag
                    qr, qi = D[j, i].real, D[j, i].imag
                    phi[a, i] += pr * er - pi_ * ei
                    phid[a, i] += -w * (pi_ * er + pr * ei)
                    acc[a, i] += -w * w * (qr * er - qi * ei)
            e0r[j] = e1r
            e0i[j] = e1i
        wb0 = dth_B[k, 0] / (2.0 * h)
        wb1 = dth_B[k, 1] / (2.0 * h)
        wb2 = dth_B[k, 2] / (2.0 * h)
        fb0 = dv_B[k, 0] / (2.0 * h)
        fb1 = dv_B[k, 1] / (2.0 * h)
        fb2 = dv_B[k, 2] / (2.0 * h)
        for a in range(q):
            wa = node_w[a] * h
            p0, p1, p2 = phi[a, 0], phi[a, 1], phi[a, 2]
            v0, v1, v2 = phid[a, 0], phid[a, 1], phid[a, 2]
            a0, a1, a2 = acc[a, 0], acc[a, 1], acc[a, 2]
            # phi x phi_dot - phi x (phi x w) = phi x (phi_dot - phi x w)
            v0 -= p1 * wb2 - p2 * wb1
            v1 -= p2 * wb0 - p0 * wb2
            v2 -= p0 * wb1 - p1 * wb0
            con[0] += wa * (p1 * v2 - p2 * v1)
            con[1] += wa * (p2 * v0 - p0 * v2)
            con[2] += wa * (p0 * v1 - p1 * v0)
            # phi x d_ddot - 1/2 phi x (phi x f) = phi x (d_ddot - 1/2 phi x f)
            c0 = a0 - 0.5 * (p1 * fb2 - p2 * fb1)
            c1 = a1 - 0.5 * (p2 * fb0 - p0 * fb2)
            c2 = a2 - 0.5 * (p0 * fb1 - p1 * fb0)
            scu[0] += wa * (p1 * c2 - p2 * c1)
            scu[1] += wa * (p2 * c0 - p0 * c2)
            scu[2] += wa * (p0 * c1 - p1 * c0)
            sq[0] += wa * a0 * a0
            sq[1] += wa * a1 * a1
            sq[2] += wa * a2 * a2
        # (int phi) x w, (int phi) x f, w x [d]
        xw0 = iphi[1] * wb2 - iphi[2] * wb1
        xw1 = iphi[2] * wb0 - iphi[0] * wb2
        xw2 = iphi[0] * wb1 - iphi[1] * wb0
        xf0 = iphi[1] * fb2 - iphi[2] * fb1
        xf1 = iphi[2] * fb0 - iphi[0] * fb2
        xf2 = iphi[0] * fb1 - iphi[1] * fb0
        wd0 = wb1 * dd[2] - wb2 * dd[1]
        wd1 = wb2 * dd[0] - wb0 * dd[2]
        wd2 = wb0 * dd[1] - wb1 * dd[0]
        dth_out[k, 0] = dth_B[k, 0] + dphi[0] - xw0 - 0.5 * con[0]
        dth_out[k, 1] = dth_B[k, 1] + dphi[1] - xw1 - 0.5 * con[1]
        dth_out[k, 2] = dth_B[k, 2] + dphi[2] - xw2 - 0.5 * con[2]
        dv_out[k, 0] = dv_B[k, 0] + ddot[0] + 2.0 * wd0 - xf0 - scu[0]
        dv_out[k, 1] = dv_B[k, 1] + ddot[1] + 2.0 * wd1 - xf1 - scu[1]
        dv_out[k, 2] = dv_B[k, 2] + ddot[2] + 2.0 * wd2 - xf2 - scu[2]
        sq_out[k, 0] = sq[0]
        sq_out[k, 1] = sq[1]
        sq_out[k, 2] = sq[2]


def _run_kernel(ideal: ImuSamples, vib: Vibration, nodes: int):
    t = np.ascontiguousarray(ideal.t, dtype=float)
    dt = np.diff(t)
    if t.ndim != 1 or t.size < 2 or np.any(np.abs(dt - dt[0]) > 1e-9 * dt[0]) or not dt[0] > 0.0:
        raise ValueError("vibrate_increments: ideal.t must be a uniform, increasing grid of at least one interval")
    dth = np.ascontiguousarray(ideal.dtheta_b, dtype=float)
    dv = np.ascontiguousarray(ideal.dvel_b, dtype=float)
    x, w = np.polynomial.legendre.leggauss(int(nodes))
    outs = [np.empty_like(dth) for _ in range(3)]
    _vibration_kernel(t, np.ascontiguousarray(vib.omega_radps), np.ascontiguousarray(vib.phi_amp),
                      np.ascontiguousarray(vib.d_amp), dth, dv, x, w, *outs)
    return outs


def vibrate_increments(ideal: ImuSamples, vib: Vibration, nodes: int | None = None) -> tuple[ImuSamples, np.ndarray]:
    """The increments of the IMU vibrating by ``vib`` on the airframe whose ideal increments
    are ``ideal`` (M-63), and ``int d_ddot^2 dt`` (N, 3) per interval ((m/s^2)^2 s, the input
    of the rectification (M-65)). ``ideal.t`` must be uniform. ``nodes``: the Gauss-Legendre
    nodes per interval of the second-order terms (default :data:`GL_NODES` per 350 Hz of the
    highest component at 200 Hz, at least :data:`GL_NODES`)."""
    if nodes is None:
        dt = float(ideal.t[1] - ideal.t[0]) if len(ideal.t) > 1 else 0.005
        f_max = float(np.max(vib.omega_radps)) / (2.0 * math.pi)
        nodes = max(GL_NODES, int(math.ceil(GL_NODES * f_max * dt / (350.0 / 200.0))))
    dth, dv, sq = _run_kernel(ideal, vib, nodes)
    return ImuSamples(np.asarray(ideal.t, dtype=float).copy(), dth, dv), sq


def rectification_increments(sq: np.ndarray, vre_per_mps2: np.ndarray) -> np.ndarray:
    """The accelerometers' vibration-rectification increments (M-65): ``K_i int a_i^2 dt``,
    ``vre_per_mps2`` (3,) the coefficients K in (m/s^2) per (m/s^2)^2."""
    return np.asarray(sq, dtype=float) * np.asarray(vre_per_mps2, dtype=float)[None, :]
