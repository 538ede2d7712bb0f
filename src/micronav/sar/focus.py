"""Echo simulation and back-projection focusing of point targets (docs/sar.md).

Equations (docs/sar.md): S1 the cubic Hermite APC at the pulse times, S2 the
range-compressed echo, S3 the back-projection sum, S4 the baseband patch, S5/S6 the
theoretical resolutions. Positions are ECEF, m; the wrappers subtract the target's position
before the kernels so that ranges are formed from differences of metres, not of 6e6 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from micronav.sar import _kernels as _k
from micronav.sar.windows import Window, window

C_LIGHT = 299_792_458.0  #: speed of light, m/s


@dataclass(frozen=True)
class Radar:
    """The radar of a scenario's ``[sar]`` section in SI units."""

    wavelength: float
    bandwidth: float
    prf: float
    antenna_length: float
    window: Window
    aperture: float | None
    range_oversampling: int
    patch_cells: int
    pixels_per_cell: int

    @classmethod
    def from_config(cls, cfg) -> "Radar":
        return cls(cfg.wavelength_m, cfg.bandwidth_hz, cfg.prf_hz, cfg.antenna_length_m, window(cfg.window),
                   cfg.aperture_s, cfg.range_oversampling, cfg.patch_cells, cfg.pixels_per_cell)

    @property
    def range_cell(self) -> float:
        """c / (2 B), m: the range resolution cell (eq. S6 without the window factor)."""
        return C_LIGHT / (2.0 * self.bandwidth)

    @property
    def range_bin(self) -> float:
        return self.range_cell / self.range_oversampling


def pulse_times(t0: float, duration: float, prf: float) -> np.ndarray:
    """Pulse times t0 + (p + 1/2) / PRF, p = 0 .. floor(duration PRF) - 1 (s)."""
    n = int(math.floor(duration * prf + 1e-9))
    if n < 2:
        raise ValueError(f"sar aperture of {duration} s at sar.prf_hz = {prf}: fewer than 2 pulses")
    return t0 + (np.arange(n) + 0.5) / prf


def hermite(t_nav, pos, vel, t_out) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities at ``t_out`` from samples ``(t_nav, pos, vel)`` by cubic
    Hermite interpolation (eq. S1): error <= h^4 / 384 max|p''''| for sample step h."""
    t_nav = np.ascontiguousarray(t_nav, dtype=float)
    t_out = np.ascontiguousarray(t_out, dtype=float)
    pos = np.ascontiguousarray(pos, dtype=float)
    vel = np.ascontiguousarray(vel, dtype=float)
    n = t_nav.shape[0]
    if t_nav.ndim != 1 or n < 2 or pos.shape != (n, 3) or vel.shape != (n, 3):
        raise ValueError(f"hermite: t_nav (N,) with N >= 2 and pos, vel (N, 3) expected, got {t_nav.shape}, "
                         f"{pos.shape}, {vel.shape}")
    if np.any(np.diff(t_nav) <= 0):
        raise ValueError("hermite: t_nav must be strictly increasing")
    if t_out.size and (t_out.min() < t_nav[0] - 1e-9 or t_out.max() > t_nav[-1] + 1e-9):
        raise ValueError(f"hermite: t_out spans [{t_out.min()}, {t_out.max()}] s, outside the samples "
                         f"[{t_nav[0]}, {t_nav[-1]}] s")
    p_out, v_out = np.empty((t_out.size, 3)), np.empty((t_out.size, 3))
    _k.hermite(t_nav, pos, vel, t_out, p_out, v_out)
    return p_out, v_out


@dataclass(frozen=True)
class Patch:
    """A local image grid around a point target, in the slant plane of the aperture's
    middle: pixel (i, j) at ``centre_e + (i - n_az // 2) d_az az_e + (j - n_rg // 2) d_rg rg_e``.
    ``rg_e`` points from the mid-aperture APC to the centre (range grows), ``az_e`` is the
    mid velocity's part perpendicular to it. ``irw_*_theory`` eqs. S5, S6 for the window."""

    centre_e: np.ndarray
    az_e: np.ndarray
    rg_e: np.ndarray
    ref_apc_e: np.ndarray
    d_az: float
    d_rg: float
    n_az: int
    n_rg: int
    irw_az_theory: float
    irw_rg_theory: float
    range_m: float

    def offsets(self) -> tuple[np.ndarray, np.ndarray]:
        """Azimuth and range offsets of the pixel rows and columns from the centre, m."""
        return (np.arange(self.n_az) - self.n_az // 2) * self.d_az, (np.arange(self.n_rg) - self.n_rg // 2) * self.d_rg

    def pixels_e(self) -> np.ndarray:
        """(n_az * n_rg, 3) pixel positions, row-major (azimuth index slow)."""
        a, r = self.offsets()
        return (self.centre_e + a[:, None, None] * self.az_e + r[None, :, None] * self.rg_e).reshape(-1, 3)


def patch_for(target_e, apc_e, vel_e, radar: Radar) -> Patch:
    """The analysis patch of a target seen from the (true) APC at the pulses ``apc_e``
    with velocities ``vel_e`` (P, 3): axes at the aperture's middle pulse; the azimuth
    theory (eq. S5) from the spread of the line-of-sight directions over the aperture."""
    target_e = np.asarray(target_e, dtype=float)
    mid = apc_e.shape[0] // 2
    los = target_e - apc_e[mid]
    R = float(np.linalg.norm(los))
    rg = los / R
    v = vel_e[mid]
    az = v - (v @ rg) * rg
    az /= np.linalg.norm(az)
    e = apc_e - target_e
    sin_theta = (e @ az) / np.linalg.norm(e, axis=1)
    span = float(sin_theta.max() - sin_theta.min())  # spatial-frequency support 2 span / lambda
    w = radar.window
    cell_az = radar.wavelength / (2.0 * span)
    cell_rg = radar.range_cell
    n_az = 2 * radar.patch_cells * radar.pixels_per_cell
    return Patch(target_e, az, rg, apc_e[mid].copy(), cell_az / radar.pixels_per_cell,
                 cell_rg / radar.pixels_per_cell, n_az, n_az, w.irw_factor * cell_az, w.irw_factor * cell_rg, R)


@dataclass(frozen=True)
class Echo:
    """Range-compressed echoes of one target: per pulse, ``n`` bins from range ``r0[p]``
    (m) with spacing ``dr``; float32 real and imaginary parts (P, n)."""

    r0: np.ndarray
    dr: float
    re: np.ndarray
    im: np.ndarray

    @property
    def nbytes(self) -> int:
        return self.re.nbytes + self.im.nbytes + self.r0.nbytes


def simulate_echo(apc_true_e, target_e, radar: Radar, half_window_m: float) -> Echo:
    """Range-compressed echoes of a unit point target at ``target_e`` from the TRUE APC
    positions at the pulses (eq. S2), on bins ``half_window_m`` either side of the target's
    range at each pulse (the rest of the swath holds only this target's far sidelobes)."""
    apc = np.ascontiguousarray(apc_true_e - target_e, dtype=float)
    dr = radar.range_bin
    nr = int(math.ceil(2.0 * half_window_m / dr)) + 2
    r0 = np.empty(apc.shape[0])
    re = np.empty((apc.shape[0], nr), dtype=np.float32)
    im = np.empty_like(re)
    w = radar.window
    _k.simulate_echo(apc, np.zeros(3), half_window_m, dr, 1.0 / radar.range_cell, w.a0, w.a1,
                     2.0 / radar.wavelength, r0, re, im)
    return Echo(r0, dr, re, im)


def azimuth_weights(n_pulses: int, radar: Radar) -> np.ndarray:
    """The window over the pulses (uniform in time, ~ uniform in azimuth spatial frequency)."""
    u = (np.arange(n_pulses) + 0.5) / n_pulses - 0.5
    return radar.window.weights(u)


def backproject(echo: Echo, apc_e, origin_e, pixels_e, radar: Radar, weights=None) -> np.ndarray:
    """Back-projection (eq. S3) of ``echo`` with the APC positions ``apc_e`` (P, 3) (true or
    estimated) onto ``pixels_e`` (M, 3); ``origin_e`` the point the echo's ranges are
    relative to (the target, see :func:`simulate_echo`). Returns (M,) complex, normalised
    by the sum of the weights (a focused unit target peaks at 1)."""
    apc = np.ascontiguousarray(np.asarray(apc_e, dtype=float) - origin_e)
    pix = np.asarray(pixels_e, dtype=float) - origin_e
    if apc.shape != (echo.re.shape[0], 3):
        raise ValueError(f"backproject: apc_e must be ({echo.re.shape[0]}, 3), one row per pulse, got {apc.shape}")
    w = np.ones(apc.shape[0]) if weights is None else np.ascontiguousarray(weights, dtype=float)
    px, py, pz = (np.ascontiguousarray(pix[:, i]) for i in range(3))
    out_re, out_im = np.zeros(pix.shape[0]), np.zeros(pix.shape[0])
    _k.backproject(apc, w, echo.r0, 1.0 / echo.dr, echo.re, echo.im, 2.0 / radar.wavelength, px, py, pz,
                   out_re, out_im)
    return (out_re + 1j * out_im) / w.sum()


def focus_patch(echo: Echo, apc_e, patch: Patch, radar: Radar, weights=None) -> np.ndarray:
    """The back-projected patch (n_az, n_rg) in baseband (eq. S4): each pixel times
    ``exp(-j 4 pi (|x - A_mid| - |x0 - A_mid|) / lambda)`` with A_mid the true mid-aperture
    APC, so that the image spectrum is centred on zero in both axes (the carrier of the
    slant range removed) and a focused target has phase 0."""
    pix = patch.pixels_e()
    img = backproject(echo, apc_e, patch.centre_e, pix, radar, weights)
    dR = np.linalg.norm(pix - patch.ref_apc_e, axis=1) - np.linalg.norm(patch.centre_e - patch.ref_apc_e)
    img = img * np.exp(-2j * np.pi * (2.0 / radar.wavelength) * dR)
    return img.reshape(patch.n_az, patch.n_rg)
