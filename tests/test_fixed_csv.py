"""The fixed-point CSV kernel (micronav.io._fixed_csv, behind processing.outputs.fixed_point_csv):
the text Python's formatting gives, at the edges too (signs of values that round to zero,
non-finite values, no decimals, 16-digit numbers)."""

from __future__ import annotations

import numpy as np

from micronav.io._fixed_csv import format_rows


def _python(x, d):
    if not np.isfinite(x):
        return ""
    if abs(x) * 10.0**d >= 1e12:  # beyond 12 digits the scaled product's rounding may move the last one
        digits = str(int(np.rint(abs(x) * 10.0**d))).rjust(d + 1, "0")
        return ("-" if x < 0 else "") + digits[: len(digits) - d] + ("." + digits[len(digits) - d:] if d else "")
    s = f"{x:.{d}f}"
    return s[1:] if s.startswith("-") and float(s) == 0.0 else s  # no "-0.000"


def test_rows_as_python_formats_them():
    rng = np.random.default_rng(11)
    edge = [np.nan, np.inf, -np.inf, 0.0, -0.0, -4e-8, 4e-8, 0.5e-3 + 1e-9, -1.0, 1.0, 123456789.25, -9.87654321e7]
    cols = [np.r_[edge, rng.normal(0, s, 300)] for s in (1e-6, 1.0, 1e3, 6e6, 1e10)]
    decimals = [10, 0, 3, 4, 6]
    lines = format_rows(cols, decimals).decode().splitlines()
    assert len(lines) == len(cols[0])
    for i, line in enumerate(lines):
        assert line == ",".join(_python(c[i], d) for c, d in zip(cols, decimals)), i


def test_empty_and_single_column():
    assert format_rows([np.array([])], [3]) == b""
    assert format_rows([np.array([2.5, np.nan, -0.25])], [1]) == b"2.5\n\n-0.2\n"  # half to even: -0.25 -> -0.2
