"""Helpers shared by tests/test_rinex_tolerant.py, tests/test_rinex3.py and
tests/test_gnss_info.py: georinex as the independent reference, file variants, comparisons."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

#: the GPS time origin as datetime64 (georinex's time coordinate is datetime64 in the file's scale)
GPS0 = np.datetime64("1980-01-06T00:00:00", "ns")


def georinex_load(path, **kw):
    """georinex.load, quietly (xarray FutureWarnings inside georinex)."""
    georinex = pytest.importorskip("georinex")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return georinex.load(path, **kw)


def write_lines(tmp_path, name, lines, end="\n"):
    """A variant file from a list of lines, with the line end ``end``."""
    p = tmp_path / name
    p.write_bytes((end.join(lines) + end).encode("ascii"))
    return p


def assert_same_data(a, b):
    """Two MixedObs with the same satellites, epochs, values and LLI (NaN where blank)."""
    assert a.sv == b.sv and len(a) == len(b)
    np.testing.assert_array_equal(a.sow, b.sow)
    for code in b.obs:
        np.testing.assert_array_equal(a.obs[code], b.obs[code], err_msg=code)
        np.testing.assert_array_equal(a.lli[code], b.lli[code], err_msg=code)
