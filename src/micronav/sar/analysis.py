"""Point-target analysis as SAR engineers do it (docs/sar.md, "Point-target analysis"):
from a focused patch, upsampled by zero-padding its spectrum, the cuts through the peak in
azimuth and in range give the -3 dB impulse response width (IRW), the peak sidelobe ratio
(PSLR), the integrated sidelobe ratio (ISLR), the peak's offset from the true target
position (geolocation) and the peak's phase."""

from __future__ import annotations

import numpy as np


def upsample(img: np.ndarray, factor: int) -> np.ndarray:
    """``img`` (n0, n1) interpolated by ``factor`` in both axes by zero-padding its centred
    spectrum (exact for a periodic band-limited image: a baseband patch, eq. S4). Sample
    (m0, m1) of the result lies at input index (m0 / factor, m1 / factor)."""
    n0, n1 = img.shape
    F = np.fft.fftshift(np.fft.fft2(img))
    out = np.zeros((n0 * factor, n1 * factor), dtype=complex)
    o0, o1 = (n0 * factor - n0) // 2, (n1 * factor - n1) // 2
    out[o0:o0 + n0, o1:o1 + n1] = F
    return np.fft.ifft2(np.fft.ifftshift(out)) * factor**2


def cut_metrics(cut: np.ndarray, spacing: float) -> dict:
    """IRW (-3 dB width by linear interpolation of |h|^2), PSLR (highest sidelobe outside the
    main lobe, between the first minima either side of the peak), ISLR (sidelobe over
    main-lobe energy over the whole cut) and the peak's sub-sample index (parabola through
    the three highest samples of |h|^2) of a finely sampled 1-D cut; ``spacing`` in m."""
    p = np.abs(cut) ** 2
    n = p.size
    k = int(np.argmax(p))
    if k == 0 or k == n - 1:
        raise ValueError("point-target cut: the peak lies on the cut's edge (the target is outside the patch)")
    half = p[k] / 2.0
    left = k
    while left > 0 and p[left] > half:
        left -= 1
    right = k
    while right < n - 1 and p[right] > half:
        right += 1
    if p[left] > half or p[right] > half:
        raise ValueError("point-target cut: the main lobe does not fall 3 dB inside the cut (the patch is too small)")
    xl = left + (half - p[left]) / (p[left + 1] - p[left])
    xr = right - (half - p[right]) / (p[right - 1] - p[right])
    lo = k
    while lo > 0 and p[lo - 1] < p[lo]:
        lo -= 1
    hi = k
    while hi < n - 1 and p[hi + 1] < p[hi]:
        hi += 1
    side = np.r_[p[:lo], p[hi + 1:]]
    main = p[lo:hi + 1].sum()
    pslr = 10.0 * np.log10(side.max() / p[k]) if side.size else -np.inf
    islr = 10.0 * np.log10(side.sum() / main) if side.size else -np.inf
    a, b, c = p[k - 1], p[k], p[k + 1]
    den = a - 2.0 * b + c
    sub = k + (0.5 * (a - c) / den if den != 0.0 else 0.0)
    return {"irw_m": (xr - xl) * spacing, "pslr_db": float(pslr), "islr_db": float(islr), "peak_index": float(sub)}


def point_target(img: np.ndarray, d_az: float, d_rg: float, factor: int = 8) -> dict:
    """Analysis of a baseband patch ``img`` (n_az, n_rg) with pixel spacings ``d_az``,
    ``d_rg`` (m) whose centre pixel (n // 2) is the true target position: IRW, PSLR, ISLR and
    shift in azimuth and range, peak amplitude and phase (rad), and the cuts (for the
    figures: offsets in m and complex values)."""
    img = np.asarray(img)
    up = upsample(img, factor)
    i, j = np.unravel_index(int(np.argmax(np.abs(up))), up.shape)
    cut_az, cut_rg = up[:, j].copy(), up[i, :].copy()  # copies: a view would keep all of `up` alive
    az = cut_metrics(cut_az, d_az / factor)
    rg = cut_metrics(cut_rg, d_rg / factor)
    n_az, n_rg = img.shape
    x_az = (np.arange(up.shape[0]) / factor - n_az // 2) * d_az
    x_rg = (np.arange(up.shape[1]) / factor - n_rg // 2) * d_rg
    peak = up[i, j]
    return {
        "irw_azimuth_m": az["irw_m"], "irw_range_m": rg["irw_m"],
        "pslr_azimuth_db": az["pslr_db"], "pslr_range_db": rg["pslr_db"],
        "islr_azimuth_db": az["islr_db"], "islr_range_db": rg["islr_db"],
        "shift_azimuth_m": float((az["peak_index"] / factor - n_az // 2) * d_az),
        "shift_range_m": float((rg["peak_index"] / factor - n_rg // 2) * d_rg),
        "peak_amplitude": float(np.abs(peak)), "peak_phase_rad": float(np.angle(peak)),
        "_cut_azimuth": (x_az, cut_az), "_cut_range": (x_rg, cut_rg),
    }


def theory_islr_db(window, cells: float, samples_per_cell: int = 64) -> float:
    """ISLR of the window's response (eq. W2) over a cut of +-``cells`` resolution cells, the
    extent :func:`point_target` integrates over (a finite cut sees less sidelobe energy than
    the infinite-extent textbook value)."""
    x = np.arange(-cells * samples_per_cell, cells * samples_per_cell + 1) / samples_per_cell
    return cut_metrics(window.response(x).astype(complex), 1.0)["islr_db"]
