"""Weighting windows of range compression and azimuth focusing, their compressed
responses and their textbook point-target figures (docs/sar.md, "Windows").

Every window here is a generalised cosine over the normalised band ``u`` in [-1/2, 1/2]:
``w(u) = a0 + 2 a1 cos(2 pi u)`` (eq. W1), whose Fourier transform, the compressed response
in resolution cells ``x`` (range: ``x = 2 B (r - R) / c``), is

    h(x) = a0 sinc(x) + a1 (sinc(x - 1) + sinc(x + 1)),   sinc(x) = sin(pi x) / (pi x)   (W2)

normalised here to h(0) = 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Window:
    """A generalised-cosine window (eq. W1) and its textbook figures for a continuous band:
    ``irw_factor`` the -3 dB width in resolution cells (IRW = factor / band), ``pslr_db``
    and ``islr_db`` (infinite extent)."""

    name: str
    a0: float
    a1: float
    irw_factor: float
    pslr_db: float
    islr_db: float

    def weights(self, u: np.ndarray) -> np.ndarray:
        """w(u) of eq. W1 at normalised band positions u in [-1/2, 1/2]."""
        return self.a0 + 2.0 * self.a1 * np.cos(2.0 * np.pi * np.asarray(u, dtype=float))

    def response(self, x: np.ndarray) -> np.ndarray:
        """h(x) of eq. W2 (x in resolution cells), normalised to h(0) = 1."""
        x = np.asarray(x, dtype=float)
        return (self.a0 * np.sinc(x) + self.a1 * (np.sinc(x - 1.0) + np.sinc(x + 1.0))) / self.a0


# IRW and PSLR: textbook values (Harris 1978; Cumming & Wong 2005, sec. 2.6), as is the
# rect ISLR; the Hamming and Hann ISLR are eq. W2 integrated over +-1024 cells (main lobe
# between the first nulls). tests/test_sar.py measures all of them again on eq. W2.
WINDOWS = {
    "rect": Window("rect", 1.0, 0.0, 0.886, -13.26, -9.68),
    "hamming": Window("hamming", 0.54, 0.23, 1.30, -42.7, -34.4),
    "hann": Window("hann", 0.5, 0.25, 1.44, -31.5, -32.9),
}


def window(name: str) -> Window:
    try:
        return WINDOWS[name]
    except KeyError:
        raise ValueError(f"sar.window = {name!r}: expected one of {', '.join(WINDOWS)}") from None
