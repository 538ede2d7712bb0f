"""The numba kernel of :func:`micronav.processing.outputs.fixed_point_csv`: rows of
fixed-decimal numbers formed as ASCII bytes straight into one buffer (the digits of the
rounded, scaled integers; ~10 times faster than the numpy column formatting it replaced,
byte for byte the same text)."""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["format_rows"]


@njit(cache=True)
def _format(scaled, neg, finite, decimals, out):
    tmp = np.empty(24, dtype=np.int64)
    n, C = scaled.shape
    p = 0
    for i in range(n):
        for c in range(C):
            if finite[i, c]:
                if neg[i, c]:
                    out[p] = 45  # '-'
                    p += 1
                v = scaled[i, c]
                d = decimals[c]
                k = 0
                while True:  # the digits, least significant first; at least one before the point
                    tmp[k] = v % 10
                    v //= 10
                    k += 1
                    if v == 0 and k > d:
                        break
                for q in range(k - 1, -1, -1):
                    out[p] = 48 + tmp[q]
                    p += 1
                    if q == d and d > 0:
                        out[p] = 46  # '.'
                        p += 1
            out[p] = 10 if c == C - 1 else 44  # '\n' or ','
            p += 1
    return p


def format_rows(columns: list[np.ndarray], decimals: list[int]) -> bytes:
    """The CSV rows of ``columns`` (each (n,), float) with ``decimals`` fixed decimals each:
    ``x`` rounded to ``rint(|x| 10^d)`` (half to even), a ``-`` where that is not zero and
    ``x < 0``, an empty field where ``x`` is not finite. ``|x| 10^d`` must stay below 9e18."""
    x = np.column_stack([np.asarray(c, dtype=float) for c in columns])
    d = np.asarray(decimals, dtype=np.int64)
    finite = np.isfinite(x)
    xs = np.where(finite, x, 0.0)
    scaled = np.rint(np.abs(xs) * (10.0 ** d.astype(float))[None, :]).astype(np.int64)
    neg = (xs < 0) & (scaled > 0)
    out = np.empty(x.shape[0] * x.shape[1] * 22 + 1, dtype=np.uint8)
    p = _format(scaled, neg, finite, d, out)
    return out[:p].tobytes()
