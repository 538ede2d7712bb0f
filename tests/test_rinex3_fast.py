"""The fast path of the RINEX 3 observation reader (micronav.gnss._rinex3_fast; docs/gnss.md,
"Reading files"): the same arrays, deviations and errors as the line-by-line reader, on the
RINEX 3 files of tests/data (multi-GNSS, Hatanaka + gzip, files from other writers), on a file
micronav writes, and on damaged copies, where it must hand the file to the slow path."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from micronav.core.units import C_LIGHT
from micronav.gnss import _rinex3_fast, rinex3
from micronav.gnss.models import F_L1
from micronav.gnss.rinex import RinexError, read_obs_mixed
from micronav.gnss.rinex_writer import ObsHeader, receiver_observables, write_obs

HERE = Path(__file__).resolve().parent / "data"
TWTF = HERE / "rinex3" / "TWTF_20230906_2epochs.rnx"  # multi-GNSS, 45 satellites, CRLF
FILES = [TWTF, HERE / "compressed" / "TWTF_20230906_2epochs.crx.gz", HERE / "rinex_wild" / "demo3.10o",
         HERE / "rinex_wild" / "hatanaka_sample.rnx"]


def _slow(monkeypatch, path):
    with monkeypatch.context() as m:
        m.setattr(rinex3, "read_obs3_fast", lambda *a, **k: None)
        return read_obs_mixed(path)


def _assert_same(a, b):
    assert a.sv == b.sv and a.obs_types == b.obs_types and a.deviations == b.deviations
    for name in ("week", "sow", "epoch_flag", "rx_clock_offset_s"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype
        np.testing.assert_array_equal(x, y, err_msg=name)
    assert list(a.obs) == list(b.obs)
    for c in a.obs:  # bit for bit, NaN where blank
        for d in ("obs", "lli", "ssi"):
            x, y = getattr(a, d)[c], getattr(b, d)[c]
            assert x.dtype == y.dtype and x.shape == y.shape
            np.testing.assert_array_equal(x, y, err_msg=f"{d} {c}")


def _taken(monkeypatch, path) -> bool:
    """Whether the fast path read ``path`` (rather than handing it to the slow path)."""
    got = []
    real = _rinex3_fast.read_obs3_fast

    def spy(*a, **k):
        out = real(*a, **k)
        got.append(out is not None)
        return out

    with monkeypatch.context() as m:
        m.setattr(rinex3, "read_obs3_fast", spy)
        read_obs_mixed(path)
    return got == [True]


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_same_as_the_slow_path_on_the_test_files(monkeypatch, path):
    _assert_same(read_obs_mixed(path), _slow(monkeypatch, path))


def test_fast_path_taken_on_clean_files_only(monkeypatch):
    assert _taken(monkeypatch, FILES[0]) and _taken(monkeypatch, FILES[1])
    # off-grid codes, blank-padded satellite numbers, a blank line: the slow path records them
    assert not _taken(monkeypatch, FILES[2]) and not _taken(monkeypatch, FILES[3])


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """A file as micronav writes it: negative values, blank fields, LLI digits, 0.1 s epochs."""
    r = np.random.default_rng(7)
    m = 50
    prn = np.tile(np.array([3, 8, 14, 22, 31]), (m, 1))
    prn[20:, 4] = 6
    pr = 2.0e7 + r.uniform(0, 5e6, prn.shape)
    phase = pr / (C_LIGHT / F_L1) + r.integers(-10**6, 10**6, prn.shape)
    phase[5:9, 1] = np.nan
    lock = np.tile(np.arange(m)[:, None], (1, 5)) + 3
    lock[30:, 2] = np.arange(m - 30)
    import types as _t

    rcv = _t.SimpleNamespace(t=np.arange(m) * 0.1, prn=prn, pseudorange_m=pr, carrier_phase_cyc=phase,
                             pseudorange_rate_mps=r.normal(0, 500, prn.shape), cn0_dbhz=r.uniform(30, 50, prn.shape),
                             lock_count=lock)
    grid = receiver_observables(1590, 352799.9998, rcv)
    return write_obs(tmp_path_factory.mktemp("fast") / "o.rnx", grid, ObsHeader(marker_name="T"))


def test_same_on_a_written_file(monkeypatch, written):
    assert _taken(monkeypatch, written)
    a = read_obs_mixed(written)
    _assert_same(a, _slow(monkeypatch, written))
    assert np.isnan(a.obs["L1C"][5:9, 1]).all() and (a.obs["D1C"] < 0).any() and a.lli["L1C"].sum() > 0


def _edit(path, tmp_path, fn):
    lines = Path(path).read_text().splitlines()
    fn(lines)
    out = tmp_path / "edited.rnx"
    out.write_text("\n".join(lines) + "\n")
    return out


def _sat_line(lines, k=0):
    """Index of the first satellite line of the ``k``-th epoch."""
    return [i for i, ln in enumerate(lines) if ln.startswith(">")][k] + 1


def _exponent(lines):
    i = _sat_line(lines, 1)
    lines[i] = lines[i][:3] + f"{'2.1E+07':>14s}" + lines[i][17:]


def _bad_field(lines):
    i = _sat_line(lines, 1)
    lines[i] = lines[i][:3] + f"{'2.1x07':>14s}" + lines[i][17:]


def _twice(lines):
    i = _sat_line(lines, 1)
    lines[i + 1] = lines[i]


def _lower(lines):
    i = _sat_line(lines, 1)
    lines[i] = lines[i][0].lower() + lines[i][1:]


def _extra(lines):
    i = _sat_line(lines, 0)
    lines[i] = lines[i].ljust(3 + 16 * 4) + "  99.000"


def _event(lines):
    i = _sat_line(lines, 1) - 1
    lines[i:i] = [">" + " " * 30 + "4  1", "a comment".ljust(60) + "COMMENT"]  # flag 4, one header record


def _blank(lines):
    lines.insert(_sat_line(lines, 1) - 1, "")


@pytest.mark.parametrize("edit", [_exponent, _bad_field, _twice, _lower, _extra, _event, _blank],
                         ids=lambda f: f.__name__.strip("_"))
def test_damaged_copies_read_or_refused_as_by_the_slow_path(monkeypatch, tmp_path, written, edit):
    path = _edit(written, tmp_path, edit)
    try:
        fast = read_obs_mixed(path)
    except RinexError as e:
        with pytest.raises(RinexError) as slow_err:
            _slow(monkeypatch, path)
        assert str(e) == str(slow_err.value)
        return
    assert not _taken(monkeypatch, path)  # every one of these is the slow path's to read
    _assert_same(fast, _slow(monkeypatch, path))
