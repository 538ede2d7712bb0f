"""Phase gradient autofocus (PGA; Wahl, Eichel, Ghiglia & Jakowatz 1994), the autofocus SAR
processors use when the navigation is not good enough (docs/sar.md, "Autofocus").

It works on focused baseband images (eq. S4) whose axis 0 is azimuth: each range line's
azimuth spectrum is the target's phase history, so a phase error of the aperture, common to
the scene, multiplies every line's spectrum by the same ``exp(j phi(k))``. Per iteration:

1. circularly shift each range line's brightest pixel to the centre;
2. window the shifted lines around the centre (width twice the -10 dB width of their mean
   intensity, never wider than the previous iteration's);
3. the phase-difference estimate of the gradient over the support of the spectrum:
   ``dphi(k) = arg sum_lines G(k + 1) conj(G(k))`` (eq. P1);
4. integrate, remove the constant and the linear trend (a linear phase only moves the
   image: PGA cannot see a shift, so it cannot correct geolocation), and correct every line.

It stops when the RMS of an iteration's correction is below ``tol`` rad.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PgaResult:
    """``image`` the corrected image; ``phase`` (n_az,) the total correction removed, rad,
    on the centred spectrum bins (``np.fft.fftshift`` order); ``iterations`` done."""

    image: np.ndarray
    phase: np.ndarray
    iterations: int


def _support(power: np.ndarray, floor_db: float) -> np.ndarray:
    return power > power.max() * 10.0 ** (floor_db / 10.0)


def estimate_phase(img: np.ndarray, window_px: int, floor_db: float = -20.0) -> np.ndarray:
    """One PGA estimate (steps 1-4) on ``img`` (n_az, lines): the phase error on the centred
    spectrum bins, zero mean and no linear trend over the spectrum's support (bins within
    ``floor_db`` of the strongest)."""
    n = img.shape[0]
    c = n // 2
    shifted = np.empty_like(img)
    peaks = np.argmax(np.abs(img), axis=0)
    for j in range(img.shape[1]):
        shifted[:, j] = np.roll(img[:, j], c - peaks[j])
    win = np.zeros(n)
    lo, hi = max(0, c - window_px // 2), min(n, c + window_px // 2 + 1)
    win[lo:hi] = 1.0
    G = np.fft.fftshift(np.fft.fft(np.fft.ifftshift(shifted * win[:, None], axes=0), axis=0), axes=0)
    power = np.sum(np.abs(G) ** 2, axis=1)
    sup = _support(power, floor_db)
    prod = np.sum(G[1:] * np.conj(G[:-1]), axis=1)
    dphi = np.where(sup[1:] & sup[:-1], np.angle(prod), 0.0)
    phi = np.r_[0.0, np.cumsum(dphi)]
    k = np.arange(n, dtype=float)
    w = np.where(sup, power, 0.0)
    A = np.c_[np.ones(n), k] * np.sqrt(w)[:, None]
    coef = np.linalg.lstsq(A, phi * np.sqrt(w), rcond=None)[0]
    return np.where(sup, phi - coef[0] - coef[1] * k, 0.0)


def _mean_width_px(img: np.ndarray, level_db: float) -> int:
    """Width of the centre-shifted mean intensity above ``level_db`` of its peak, px."""
    n = img.shape[0]
    c = n // 2
    peaks = np.argmax(np.abs(img), axis=0)
    mean = np.zeros(n)
    for j in range(img.shape[1]):
        mean += np.roll(np.abs(img[:, j]) ** 2, c - peaks[j])
    above = np.nonzero(mean >= mean[c] * 10.0 ** (level_db / 10.0))[0]
    return int(above.max() - above.min() + 1)


def apply_phase(img: np.ndarray, phase: np.ndarray) -> np.ndarray:
    """``img`` with ``exp(-j phase)`` applied to every line's centred azimuth spectrum."""
    G = np.fft.fftshift(np.fft.fft(img, axis=0), axes=0)
    G = G * np.exp(-1j * phase)[:, None]
    return np.fft.ifft(np.fft.ifftshift(G, axes=0), axis=0)


def pga(img: np.ndarray, iterations: int = 10, tol: float = 0.005, min_window_px: int = 16,
        lines: int | None = None, floor_db: float = -20.0) -> PgaResult:
    """Phase gradient autofocus of ``img`` (n_az, n_lines) complex; ``lines``: use only the
    that many strongest range lines for the estimate (default all); ``floor_db`` the spectrum's
    support (bins within that of the strongest). The window never shrinks below
    ``min_window_px`` (16 px = 4 resolution cells at the default 4 px per cell: narrower, the
    estimate is smoothed over n / window bins and misses the errors of higher order; on
    paper-fig5's sessions 0, 10, 20 a floor of -20 dB and 16 px leave the PSLR within 0.06 dB
    of the ideal, 8 px and -30 dB up to 0.8 dB, docs/sar.md)."""
    img = np.asarray(img, dtype=complex)
    if img.ndim != 2 or img.shape[0] < 8:
        raise ValueError(f"pga: a 2-D image with at least 8 azimuth samples expected, got shape {img.shape}")
    if iterations < 1:
        raise ValueError(f"pga: iterations = {iterations}: expected >= 1")
    total = np.zeros(img.shape[0])
    width = img.shape[0]
    out = img
    done = 0
    for done in range(1, iterations + 1):
        use = out
        if lines is not None and lines < out.shape[1]:
            strongest = np.argsort(np.max(np.abs(out), axis=0))[::-1][:lines]
            use = out[:, strongest]
        width = max(min_window_px, min(width, 2 * _mean_width_px(use, -10.0)))
        phi = estimate_phase(use, width, floor_db)
        out = apply_phase(out, phi)
        total += phi
        if np.sqrt(np.mean(phi[phi != 0.0] ** 2)) < tol if np.any(phi != 0.0) else True:
            break
    return PgaResult(out, total, done)
