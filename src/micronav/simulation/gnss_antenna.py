"""The GNSS antenna on the aircraft, truth side (docs/model.md §5.7, (M-67)-(M-71); docs/world.md).

The kind receiver (:mod:`micronav.simulation.gnss_receiver`) has an antenna that always
points up. On an aircraft it is fixed to the fuselage: its boresight is the body's up axis
(body axes x forward, y up, z starboard, docs/conventions.md), tilted with roll and pitch.
This module holds the pieces that follow from that, each behind its own ``[world]`` switch
(:mod:`micronav.world` builds them, the receiver calls them through small hooks):

* **attitude** (``gnss_antenna_attitude``, (M-67)): the line of sight in body axes
  ``u_b = C_b_e u_e``; the antenna's elevation ``el_b = asin(u_b,y)`` and body azimuth
  ``az_b = atan2(u_b,z, u_b,x)`` (from forward toward starboard). The gain pattern
  (:class:`~micronav.simulation.jamming.AntennaPattern`) is evaluated at ``el_b``; below the
  antenna horizon (``el_b < mask``) and behind a wing (``az_min <= |az_b| <= az_max`` and
  ``el_b < wing_el``) the signal is attenuated by ``shadow_db`` (diffraction over the metal
  fuselage and wing), so the channel loses lock and re-acquires after the turn with the
  receiver's own delays and a new ambiguity.
* **phase wind-up** (``gnss_phase_windup``, (M-68)): Wu et al. (1993, Manuscripta
  Geodaetica 18, 91-98), written as RTKLIB's ``windupcorr``: with ``k`` the unit vector from
  the satellite to the receiver, ``D_s = x_s - k (k.x_s) - k x y_s``, ``D_r = x_r - k (k.x_r)
  + k x y_r``, the wind-up is ``sign(k . (D_s x D_r)) acos(D_s.D_r / |D_s||D_r|) / 2 pi``
  cycles, unwrapped along each satellite's track; it enters the carrier phase as
  ``lambda w`` (and so the carrier-derived rate). Receiver dipoles: ``x_r`` the body's
  forward axis, ``y_r`` its port axis (RTKLIB's north and west when flying north, level);
  satellite: a nominal yaw attitude, ``z_s`` to the Earth's centre, ``y_s = z_s x v_s``
  normalised (the orbit normal, not the Sun-steered yaw), ``x_s = y_s x z_s``.
* **phase-centre offset and variation** (``gnss_antenna_pcv``, (M-69)): the offset is a
  lever arm added to the antenna's true position by :mod:`micronav.world` (the estimators
  keep the surveyed reference point); the variation ``PCV(z) + a_az sin z cos az_b`` (zenith
  angle ``z = pi/2 - el_b``, the table interpolated linearly every 5 deg as ANTEX's NOAZI
  row, held below the antenna horizon) is added to the carrier range (RTKLIB's sign: the
  measured range is the geometric range to the offset phase centre plus the PCV).
* **airframe multipath** (``gnss_airframe_multipath``, (M-70)): reflections off a few
  points ``d_i`` of the airframe (body axes, below the antenna), each with an excess path
  ``Delta_i = |d_i| - d_i . u_b`` and relative amplitude ``alpha(el_b) = floor + amp
  exp(-max(el_b, 0) / el0)``; one weak reflection shifts the carrier by ``(lambda / 2 pi)
  atan2(alpha sin psi, 1 + alpha cos psi)`` and the code (0.5-chip DLL, ``Delta`` well inside
  a chip) by ``alpha Delta cos psi / (1 + alpha cos psi)``, ``psi = 2 pi Delta / lambda +
  phi_i``. The error is a function of the direction in body axes: it changes as the
  attitude changes (in a turn within a second, in straight flight over minutes).
* **undetected and half-cycle slips** (``gnss_undetected_slips``, (M-71)): applied to the
  receiver's output block by block (:class:`SlipState`): a fraction of the slips keeps the
  lock count running (the receiver did not see them); a fraction of the slips is of a half
  cycle (a Costas loop's phase ambiguity is pi); the receiver raises its half-cycle flag
  (RINEX LLI bit 1, "half-cycle ambiguity possible") for ``resolve_s`` after every carrier
  acquisition and every slip it detected, except that it misses a fraction of them. The
  lock count is the LLI bit 0 (0: lock lost or a slip detected).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from micronav.core.earth import C_n_e
from micronav.gnss.ephemeris import OMEGA_E_GPS

__all__ = [
    "PCV_ZENITH_STEP_DEG",
    "PCV_L1_M",
    "AntennaTruth",
    "SlipModel",
    "body_elevation_azimuth",
    "shadow_loss_db",
    "windup_raw_cycles",
    "pcv_m",
    "airframe_multipath_m",
    "draw_reflectors",
]

#: zenith-angle step of the PCV table, deg (as ANTEX's DZEN)
PCV_ZENITH_STEP_DEG = 5.0
#: L1 phase-centre variation against the zenith angle 0, 5, ..., 90 deg, m: the shape and
#: magnitude of the L1 NOAZI rows of patch antennas in the IGS ANTEX files (igs14.atx): zero
#: at zenith, a few mm negative at mid zenith angles, rising toward the horizon; not the
#: calibration of a particular antenna
PCV_L1_M = tuple(1e-3 * v for v in (0.0, -0.3, -1.0, -2.0, -3.1, -4.2, -5.1, -5.7, -5.9, -5.7, -5.0, -3.9, -2.4,
                                    -0.6, 1.3, 3.1, 4.6, 5.6, 6.0))


@dataclass(frozen=True)
class AntennaTruth:
    """The antenna's true installation for the receiver simulation (module docstring).

    ``C_n_b`` (N, 3, 3) the body attitude at the receiver's input times (the truth's);
    ``attitude``, ``windup``, ``pcv``, ``airframe`` the switches; the mask ``mask_rad`` (the
    antenna horizon), ``wing_az_rad`` (min, max) of ``|az_b|``, ``wing_el_rad``,
    ``shadow_db``; ``pcv_table_m`` (zenith 0..90 deg every 5), ``pcv_az_m``; the reflectors
    ``refl_b`` (R, 3) m, ``refl_phase`` (R,) rad, ``alpha_floor``, ``alpha_amp``, ``alpha_el0_rad``.
    """

    C_n_b: np.ndarray
    attitude: bool = False
    windup: bool = False
    pcv: bool = False
    airframe: bool = False
    mask_rad: float = 0.0
    wing_az_rad: tuple[float, float] = (math.radians(50.0), math.radians(130.0))
    wing_el_rad: float = math.radians(5.0)
    shadow_db: float = 30.0
    pcv_table_m: tuple = PCV_L1_M
    pcv_az_m: float = 1e-3
    refl_b: np.ndarray | None = None
    refl_phase: np.ndarray | None = None
    alpha_floor: float = 0.03
    alpha_amp: float = 0.12
    alpha_el0_rad: float = math.radians(10.0)

    def __post_init__(self) -> None:
        C = np.asarray(self.C_n_b)
        if C.ndim != 3 or C.shape[1:] != (3, 3):
            raise ValueError(f"antenna C_n_b must be (N, 3, 3), got {C.shape}")
        if self.airframe and (self.refl_b is None or np.asarray(self.refl_b).shape[-1:] != (3,)):
            raise ValueError("antenna airframe multipath needs refl_b (R, 3), the reflectors in body axes")
        if len(self.pcv_table_m) < 2:
            raise ValueError(f"antenna pcv_table_m needs at least 2 values (zenith 0, 5, ... deg), "
                             f"got {len(self.pcv_table_m)}")

    def start(self, k_ep, lat, lon) -> "AntennaBlocks":
        """The per-block state over the receiver's epochs ``k_ep`` (indices of the input)."""
        if np.asarray(self.C_n_b).shape[0] <= int(np.max(k_ep)):
            raise ValueError(f"antenna C_n_b has {np.asarray(self.C_n_b).shape[0]} attitudes: it must have one per "
                             f"receiver input time (at least {int(np.max(k_ep)) + 1})")
        C_n_b = np.asarray(self.C_n_b, dtype=float)[k_ep]
        C_e_b = np.einsum("kji,kjl->kil", C_n_e(lat, lon), C_n_b)
        return AntennaBlocks(self, np.ascontiguousarray(C_e_b))


@dataclass(frozen=True)
class SlipModel:
    """Undetected and half-cycle slips (M-71): ``p_undetected`` the fraction of slips the
    receiver does not detect, ``p_half`` the fraction of half-cycle slips, ``p_flag_miss`` the
    fraction of flag raisings it misses, ``resolve_s`` how long the half-cycle flag stays up,
    ``rng`` their own random generator."""

    p_undetected: float
    p_half: float
    p_flag_miss: float
    resolve_s: float
    rng: np.random.Generator

    def __post_init__(self) -> None:
        for key in ("p_undetected", "p_half", "p_flag_miss"):
            v = getattr(self, key)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"slips {key} must be within [0, 1], got {v!r}")
        if not (math.isfinite(self.resolve_s) and self.resolve_s >= 0.0):
            raise ValueError(f"slips resolve_s must be finite and >= 0, got {self.resolve_s!r}")

    def start(self, n_ch: int, dt: float) -> "SlipState":
        return SlipState(self, n_ch, int(round(self.resolve_s / dt)))


# --------------------------------------------------------------------------------------------
# pure functions
# --------------------------------------------------------------------------------------------


def body_elevation_azimuth(u_b):
    """Elevation above the antenna horizon and body azimuth (from forward toward starboard) of
    the unit line of sight ``u_b`` (..., 3) in body axes (x forward, y up, z starboard), rad (M-67)."""
    u = np.asarray(u_b, dtype=float)
    return np.arcsin(np.clip(u[..., 1], -1.0, 1.0)), np.arctan2(u[..., 2], u[..., 0])


def shadow_loss_db(el_b, az_b, mask_rad, wing_az_rad, wing_el_rad, shadow_db):
    """The attenuation of the fuselage below the antenna horizon and of the wings (M-67), dB."""
    el = np.asarray(el_b, dtype=float)
    a = np.abs(np.asarray(az_b, dtype=float))
    shadow = (el < mask_rad) | ((a >= wing_az_rad[0]) & (a <= wing_az_rad[1]) & (el < wing_el_rad))
    return np.where(shadow, float(shadow_db), 0.0)


def windup_raw_cycles(k_e, x_r, y_r, x_s, y_s):
    """Wu et al. (1993) wind-up in (-0.5, 0.5] cycles (M-68): ``k_e`` (..., 3) the unit vector
    from the satellite to the receiver, ``x_r``, ``y_r`` the receiver's dipole axes,
    ``x_s``, ``y_s`` the satellite's, all ECEF (..., 3)."""
    k = np.asarray(k_e, dtype=float)

    def dot(a, b):
        return np.sum(a * b, axis=-1)

    d_s = x_s - k * dot(k, x_s)[..., None] - np.cross(k, y_s)
    d_r = x_r - k * dot(k, x_r)[..., None] + np.cross(k, y_r)
    cosp = np.clip(dot(d_s, d_r) / (np.linalg.norm(d_s, axis=-1) * np.linalg.norm(d_r, axis=-1)), -1.0, 1.0)
    ph = np.arccos(cosp) / (2.0 * math.pi)
    return np.where(dot(k, np.cross(d_s, d_r)) < 0.0, -ph, ph)


def satellite_axes(pos_e, vel_e):
    """The nominal-yaw dipole axes ``x_s``, ``y_s`` (..., 3) of a satellite at ``pos_e``
    moving at ``vel_e`` (ECEF): ``z_s`` to the Earth's centre, ``y_s`` along ``z_s x v``."""
    p = np.asarray(pos_e, dtype=float)
    z = -p / np.linalg.norm(p, axis=-1, keepdims=True)
    y = np.cross(z, np.asarray(vel_e, dtype=float))
    y = y / np.linalg.norm(y, axis=-1, keepdims=True)
    return np.cross(y, z), y


def pcv_m(el_b, az_b, table_m=PCV_L1_M, az_m=0.0):
    """Phase-centre variation (M-69), m: the table against the zenith angle (every
    :data:`PCV_ZENITH_STEP_DEG`, linear, held beyond its last value) plus ``az_m sin z cos az``."""
    z = 0.5 * math.pi - np.asarray(el_b, dtype=float)
    zen = np.radians(PCV_ZENITH_STEP_DEG) * np.arange(len(table_m))
    return np.interp(z, zen, np.asarray(table_m, dtype=float)) + az_m * np.sin(np.clip(z, 0.0, math.pi)) * np.cos(az_b)


def reflector_alpha(el_b, floor, amp, el0_rad):
    """Relative amplitude of an airframe reflection at antenna elevation ``el_b`` (M-70)."""
    return floor + amp * np.exp(-np.maximum(np.asarray(el_b, dtype=float), 0.0) / el0_rad)


def airframe_multipath_m(u_b, lam_m, refl_b, refl_phase, alpha):
    """Code and carrier multipath (M-70), m: the sum over the reflectors ``refl_b`` (R, 3) of
    one weak reflection each, at the body line of sight ``u_b`` (..., 3), wavelength
    ``lam_m``, amplitude ``alpha`` (...,)."""
    u = np.asarray(u_b, dtype=float)
    code = np.zeros(u.shape[:-1])
    carr = np.zeros(u.shape[:-1])
    for d, ph in zip(np.asarray(refl_b, dtype=float), np.asarray(refl_phase, dtype=float)):
        delta = np.linalg.norm(d) - u @ d
        psi = 2.0 * math.pi * delta / lam_m + ph
        c, s = np.cos(psi), np.sin(psi)
        den = 1.0 + alpha * c
        code += alpha * delta * c / den
        carr += lam_m / (2.0 * math.pi) * np.arctan2(alpha * s, den)
    return code, carr


def draw_reflectors(rng: np.random.Generator, n: int, dist_min_m: float, dist_max_m: float):
    """``n`` airframe reflection points (body axes, below the antenna horizon: directions
    uniform over the lower hemisphere, distances uniform in [min, max]) and their reflection
    phases (uniform), for (M-70)."""
    v = rng.standard_normal((n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    v[:, 1] = -np.abs(v[:, 1])
    r = rng.uniform(dist_min_m, dist_max_m, n)
    return v * r[:, None], rng.uniform(0.0, 2.0 * math.pi, n)


# --------------------------------------------------------------------------------------------
# the receiver's hooks (state carried from block to block)
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def _unwrap_block(raw, pb, n_out, prev_raw, prev_w, prev_p, first, out):
    """Unwrap the wind-up along each channel's satellite (a new satellite starts at its raw
    value); the carries are left at row ``n_out - 1``."""
    n_rows, n_ch = raw.shape
    for c in range(n_ch):
        r0, w0, p0 = prev_raw[c], prev_w[c], prev_p[c]
        if first:
            p0 = -1
        for m in range(n_rows):
            if pb[m, c] < 0:
                out[m, c] = 0.0
                p = -1
                r = 0.0
                w = 0.0
            elif pb[m, c] == p0:
                d = raw[m, c] - r0
                d -= math.floor(d + 0.5)
                w = w0 + d
                r = raw[m, c]
                p = p0
            else:
                w = raw[m, c]
                r = raw[m, c]
                p = pb[m, c]
            out[m, c] = w
            r0, w0, p0 = r, w, p
            if m == n_out - 1:
                prev_raw[c], prev_w[c], prev_p[c] = r, w, p


class AntennaBlocks:
    """The antenna's contribution to one block of the receiver's epochs (the hooks in
    :func:`micronav.simulation.gnss_receiver._simulate`)."""

    def __init__(self, truth: AntennaTruth, C_e_b: np.ndarray):
        self.t = truth
        self.C_e_b = C_e_b
        self._carry = None

    def block(self, k0, n_out, occ, pb, ps_t, vs_t, pos_rx, first):
        """The block's geometry in body axes (rows ``k0 ..``, ``ps_t``/``vs_t`` the true
        satellite states, ``pos_rx`` the antenna's)."""
        r_n, n_ch = occ.shape
        C = self.C_e_b[k0:k0 + r_n]
        los = ps_t - pos_rx[:, None, :]
        u_e = los / np.maximum(np.linalg.norm(los, axis=-1, keepdims=True), 1.0)
        self.u_b = np.einsum("kji,ksj->ksi", C, u_e)
        self.el_b, self.az_b = body_elevation_azimuth(self.u_b)
        self.windup_cyc = None
        if self.t.windup:
            if self._carry is None or first:
                self._carry = (np.zeros(n_ch), np.zeros(n_ch), np.full(n_ch, -1, dtype=np.int64))
            x_r = np.broadcast_to(C[:, None, :, 0], u_e.shape)
            y_r = np.broadcast_to(-C[:, None, :, 2], u_e.shape)
            p_s = np.where(occ[..., None], ps_t, np.array([1.0, 0.0, 0.0]))
            v_s = np.where(occ[..., None], vs_t, np.array([0.0, 1.0, 0.0]))
            x_s, y_s = satellite_axes(p_s, v_s + np.cross(np.array([0.0, 0.0, OMEGA_E_GPS]), p_s))
            raw = np.where(occ, windup_raw_cycles(-u_e, x_r, y_r, x_s, y_s), 0.0)
            out = np.empty((r_n, n_ch))
            _unwrap_block(np.ascontiguousarray(raw), np.ascontiguousarray(np.where(occ, pb, -1)), n_out,
                          *self._carry, first, out)
            self.windup_cyc = out

    def link(self, gain, cn0_clear, pattern):
        """In place: the gain toward each satellite at its antenna elevation and the shadow."""
        if not self.t.attitude:
            return
        t = self.t
        g = pattern.gain_db(self.el_b) - shadow_loss_db(self.el_b, self.az_b, t.mask_rad, t.wing_az_rad,
                                                         t.wing_el_rad, t.shadow_db)
        cn0_clear += g - gain
        gain[...] = g

    def fold(self, slow, iono, lam):
        """The carrier's extra range ``x`` and the code's ``y`` folded into the receiver's
        ``slow`` (code and carrier) and ``iono`` (code +, carrier -) terms: returns new
        ``slow + (x + y) / 2`` and ``iono + (y - x) / 2``."""
        t = self.t
        x = np.zeros(slow.shape)
        y = np.zeros(slow.shape)
        if self.windup_cyc is not None:
            x += lam * self.windup_cyc
        if t.pcv:
            x += pcv_m(self.el_b, self.az_b, t.pcv_table_m, t.pcv_az_m)
        if t.airframe:
            alpha = reflector_alpha(self.el_b, t.alpha_floor, t.alpha_amp, t.alpha_el0_rad)
            code, carr = airframe_multipath_m(self.u_b, lam, t.refl_b, t.refl_phase, alpha)
            x += carr
            y += code
        return slow + 0.5 * (x + y), iono + 0.5 * (y - x)


@njit(cache=True)
def _slips_block(n_out, mode, slip, lock, phase, amb, rnd, p_und, p_half, p_miss, n_res, k0, first,
                 prev_full, prev_amb, prev_lock, half_off, lock_off, flag_until, flag):
    """(M-71) on the receiver's output rows of one block, in place (module docstring)."""
    n_ch = mode.shape[1]
    for c in range(n_ch):
        if first:
            prev_full[c] = 0
            prev_amb[c] = np.nan
            prev_lock[c] = 0
            half_off[c] = 0.0
            lock_off[c] = 0
            flag_until[c] = -1
        for m in range(n_out):
            k = k0 + m
            full = mode[m, c] == 0
            a = amb[m, c]
            if full and prev_full[c] == 0:  # (re)acquired: a new ambiguity, the half cycle unresolved
                half_off[c] = 0.0
                lock_off[c] = 0
                if rnd[m, c, 2] >= p_miss:
                    flag_until[c] = k + n_res
            if slip[m, c]:
                d_n = a - prev_amb[c]
                if rnd[m, c, 1] < p_half:
                    half_off[c] += (0.5 if d_n > 0 else -0.5) - d_n
                if rnd[m, c, 0] < p_und:
                    lock_off[c] = prev_lock[c] + 1
                else:
                    lock_off[c] = 0
                    if rnd[m, c, 2] >= p_miss:
                        flag_until[c] = k + n_res
            if full:
                lock[m, c] += lock_off[c]
                phase[m, c] += half_off[c]
            if not math.isnan(a):
                amb[m, c] = a + half_off[c]
            flag[m, c] = full and k < flag_until[c]
            prev_amb[c] = a
            prev_lock[c] = lock[m, c]
            prev_full[c] = 1 if full else 0


class SlipState:
    """The carries of (M-71) from block to block, one per frequency."""

    def __init__(self, model: SlipModel, n_ch: int, n_resolve: int):
        self.m = model
        self.n_res = n_resolve
        self.carry = (np.zeros(n_ch, dtype=np.int64), np.full(n_ch, np.nan), np.zeros(n_ch, dtype=np.int64),
                      np.zeros(n_ch), np.zeros(n_ch, dtype=np.int64), np.full(n_ch, -1, dtype=np.int64))

    def apply(self, k0, n_out, first, mode, slip, lock, phase, amb, flag):
        """In place on one block's rows (``amb`` the truth's ambiguity, ``flag`` the receiver's
        half-cycle flag)."""
        m = self.m
        rnd = m.rng.random((n_out, mode.shape[1], 3))
        _slips_block(n_out, mode, slip, lock, phase, amb, rnd, float(m.p_undetected), float(m.p_half),
                     float(m.p_flag_miss), self.n_res, k0, first, *self.carry, flag)
