"""Tolerant RINEX 2 readers (issue 16): files as other writers make them.

* The gLAB files of issue 16 (``demo.10o``, ``rinex2onesat.10o``; tests/data/rinex_wild/README.md)
  read with the same values as georinex gives (an independent reader).
* Each deviation kind, made as a small variant of a real file, is accepted, gives the same
  values as the original, and is recorded (file, line, what was assumed) and said in one line.
* What is really broken -- a truncated epoch, a count that does not match -- is still refused
  with a one-line error naming the line.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from _rinex_testing import GPS0, assert_same_data, georinex_load, write_lines
from micronav.gnss.rinex import RinexError, gps_seconds, read_nav, read_obs, read_obs_mixed

WILD = Path(__file__).resolve().parent / "data" / "rinex_wild"  # see the README there

def _same_asgeorinex_load(obs, ds):
    """Every observable of every satellite equal to georinex's (the same decimal text parsed
    to the same double: equality, NaN where blank), the epochs to the nanosecond (these files
    have whole-second epochs, which georinex's ms truncation keeps exact)."""
    sv = [str(s) for s in ds["sv"].values]
    assert list(obs.sv) == sorted(sv)
    cols = [obs.sv.index(s) for s in sv]
    for code in ds.data_vars:
        np.testing.assert_array_equal(obs.obs[code][:, cols], ds[code].values, err_msg=code)
    t_g = (ds["time"].values.astype("datetime64[ns]") - GPS0) / np.timedelta64(1, "ns") * 1e-9
    np.testing.assert_array_equal(gps_seconds(obs.week, obs.sow), t_g)


def _kinds(devs):
    return {d.kind for d in devs}


# ------------------------------------------------------------------ the files of issue 16


@pytest.mark.parametrize("name", ["demo.10o", "rinex2onesat.10o"])
def test_glab_files_read_with_georinex_values(name, caplog):
    path = WILD / name
    with caplog.at_level(logging.WARNING, logger="micronav.gnss.rinex"):
        obs = read_obs_mixed(path)
    ds = georinex_load(path)
    _same_asgeorinex_load(obs, ds)
    # header position: F14.4 values, so equal to georinex's to 0.1 mm (the last written digit)
    np.testing.assert_allclose(obs.approx_pos_e, ds.attrs["position"], rtol=0, atol=1e-4)
    np.testing.assert_allclose(obs.approx_pos_e, [4789028.4701, 176610.0133, 4195017.0310], rtol=0, atol=1e-4)
    # the deviation of issue 16: the numbers one column off the 3F14.4 grid, at line 13
    off = [d for d in obs.deviations if d.kind == "off-grid" and d.line == 13]
    assert len(off) == 1 and "APPROX POSITION XYZ" in off[0].assumed and off[0].file == str(path)
    # said once, in one line
    said = [r for r in caplog.records if r.name == "micronav.gnss.rinex"]
    assert len(said) == 1 and "\n" not in said[0].getMessage() and name in said[0].getMessage()
    # the GPS part is what SPP reads: the C1 of G13 at the first epoch, as written in the file
    gps = read_obs(path)
    j = list(gps.prn).index(13)
    assert gps.C1[0, j] == 23095483.463


def test_rinex2onesat_has_crlf_and_the_receiver_clock_field():
    obs = read_obs_mixed(WILD / "rinex2onesat.10o")
    crlf = [d for d in obs.deviations if d.kind == "crlf"]
    assert len(crlf) == 1 and crlf[0].line is None
    np.testing.assert_array_equal(obs.rx_clock_offset_s, [-0.12345, -0.12345])  # columns 69-80


NAV2 = [WILD / "demo.10n", WILD.parent / "gnss" / "07590920.05n", WILD.parent / "gnss" / "brdc1820.10n",
        WILD.parent / "gnss" / "slac" / "brdc1180.21n"]


@pytest.mark.parametrize("path", NAV2, ids=lambda p: p.name)
def test_rinex2_nav_values_asgeorinex_load(path):
    """Every field of every record equal to georinex's (the reader no longer goes through it)."""
    from micronav.gnss.rinex import _GEORINEX_NAME

    nav = read_nav(path)
    ds = georinex_load(path)
    e = nav.ephemeris
    sv = [str(s) for s in ds["sv"].values]
    it, js = np.nonzero(np.isfinite(ds["sqrtA"].values))
    assert len(it) == len(e) == len(nav.records)
    t_g = (ds["time"].values.astype("datetime64[ns]") - GPS0) / np.timedelta64(1, "s")
    for i, j in zip(it, js):
        (k,) = np.nonzero((e.prn == int(sv[j][1:])) & (e.toc_week * 604800.0 + e.toc == t_g[i]))[0]
        for name, gname in _GEORINEX_NAME.items():
            a, b = float(getattr(e, name)[k]), float(ds[gname].values[i, j])
            assert a == b or (np.isnan(a) and np.isnan(b)), (sv[j], name, a, b)


def test_glab_nav_file_header():
    nav = read_nav(WILD / "demo.10n")
    assert sorted(nav.ephemeris.prn.tolist()) == [6, 13]
    np.testing.assert_array_equal(nav.iono_alpha, [0.1676e-07, 0.2235e-07, -0.1192e-07, -0.1192e-07])
    assert nav.leap_seconds == 15 and nav.records[0][0] == "G06" and nav.deviations == ()


# ------------------------------------------------------------------ each deviation, from a real file


def _demo():
    return (WILD / "demo.10o").read_text().splitlines()


def _hdr_end(lines):
    return next(i for i, ln in enumerate(lines) if "END OF HEADER" in ln)


@pytest.fixture(scope="module")
def demo():
    return read_obs_mixed(WILD / "demo.10o")


def test_crlf_accepted_and_recorded(tmp_path, demo):
    got = read_obs_mixed(write_lines(tmp_path, "crlf.10o", _demo(), end="\r\n"))
    assert_same_data(got, demo)
    assert _kinds(got.deviations) - _kinds(demo.deviations) == {"crlf"}


def test_lower_case_codes_accepted_and_recorded(tmp_path, demo):
    src = _demo()
    h = _hdr_end(src)
    k = next(i for i, ln in enumerate(src) if "# / TYPES OF OBSERV" in ln)
    src[k] = src[k][:60].lower() + src[k][60:]  # '    L1    L2 ...' -> '    l1    l2 ...'
    src[h + 1] = src[h + 1][:32] + src[h + 1][32:68].lower() + src[h + 1][68:]  # 'G13R19' -> 'g13r19'
    src[0] = src[0][:20] + src[0][20].lower() + src[0][21:40] + src[0][40].lower() + src[0][41:]
    got = read_obs_mixed(write_lines(tmp_path, "lower.10o", src))
    assert_same_data(got, demo)
    low = [d for d in got.deviations if d.kind == "lower-case"]
    assert {d.line for d in low} == {1, k + 1, h + 2}


def test_off_grid_numbers_that_also_parse_on_the_grid(tmp_path):
    """A position shifted two columns still parses in the fixed F14.4 fields, to wrong values
    (4789028.4701 would read as 4789028.47); blank separation gives the written numbers."""
    src = _demo()
    k = next(i for i, ln in enumerate(src) if "APPROX POSITION XYZ" in ln)
    src[k] = "     4789028.4701  176610.0133   4195017.0310".ljust(60) + "APPROX POSITION XYZ"
    kk = next(i for i, ln in enumerate(src) if "INTERVAL" in ln)
    src[kk] = "  30.000".ljust(60) + "INTERVAL"  # F10.3 with the number two columns left: still 30
    got = read_obs_mixed(write_lines(tmp_path, "grid.10o", src))
    np.testing.assert_array_equal(got.approx_pos_e, [4789028.4701, 176610.0133, 4195017.0310])
    assert got.interval_s == 30.0
    assert any(d.kind == "off-grid" and d.line == k + 1 for d in got.deviations)


def test_trailing_and_inner_blank_lines_accepted_and_recorded(tmp_path, demo):
    src = _demo()
    first_epoch_end = _hdr_end(src) + 3 + 14 * 2  # epoch line, continuation, 14 x 2 lines
    src = src[:first_epoch_end] + [""] + src[first_epoch_end:] + ["", "   ", ""]
    got = read_obs_mixed(write_lines(tmp_path, "blank.10o", src))
    assert_same_data(got, demo)
    blanks = [d for d in got.deviations if d.kind == "blank-line"]
    assert [d.line for d in blanks] == [first_epoch_end + 1, len(src) - 2]
    assert "end of the file" in blanks[-1].assumed


def test_missing_header_records_accepted_and_recorded(tmp_path, demo):
    src = [ln for ln in _demo() if ln[60:].strip() not in ("MARKER NAME", "APPROX POSITION XYZ", "ANTENNA: DELTA H/E/N")]
    got = read_obs_mixed(write_lines(tmp_path, "nohdr.10o", src))
    assert_same_data(got, demo)
    assert np.isnan(got.approx_pos_e).all() and got.marker_name == "" and (got.antenna_delta_hen == 0).all()
    miss = [d.assumed for d in got.deviations if d.kind == "missing-header"]
    assert len(miss) == 3 and any("APPROX POSITION XYZ" in m for m in miss)


def _cycle_slip_epoch(src):
    """A flag-6 epoch: the second epoch's line and records, re-flagged."""
    h = _hdr_end(src)
    second = h + 3 + 14 * 2
    block = src[second : second + 1 + 8 * 2]
    return [block[0][:28] + "6" + block[0][29:]] + block[1:]


def test_cycle_slip_epoch_skipped_and_recorded(tmp_path, demo):
    src = _demo()
    second = _hdr_end(src) + 3 + 14 * 2
    src = src[:second] + _cycle_slip_epoch(src) + src[second:]
    got = read_obs_mixed(write_lines(tmp_path, "flag6.10o", src))
    assert_same_data(got, demo)
    (slip,) = [d for d in got.deviations if d.kind == "cycle-slip"]
    assert slip.line == second + 1


def test_event_epochs_with_header_records_skipped_or_applied(tmp_path, demo):
    """Flag 3 (new site) with a MARKER NAME and a position: skipped, recorded. Flag 4 with a
    new '# / TYPES OF OBSERV' (5 codes, S1 and S2 dropped): applied -- the second epoch is
    then written with 5 codes, one line per satellite, and reads as before less S1/S2."""
    src = _demo()
    second = _hdr_end(src) + 3 + 14 * 2
    ev3 = ["                            3  2",
           "MRKR2".ljust(60) + "MARKER NAME",
           "   4789028.4701    176610.0133   4195017.0310".ljust(60) + "APPROX POSITION XYZ"]
    ev4 = ["                            4  2",
           "NEW OBSERVATION TYPES".ljust(60) + "COMMENT",
           "     5    L1    L2    P1    P2    C1".ljust(60) + "# / TYPES OF OBSERV"]
    epoch2 = src[second : second + 17]
    epoch2_5 = [epoch2[0]] + epoch2[1::2]  # the first line of each satellite: L1 L2 P1 P2 C1
    lines = src[:second] + ev3 + ev4 + epoch2_5
    got = read_obs_mixed(write_lines(tmp_path, "events.10o", lines))
    assert got.sv == demo.sv and len(got) == 2
    for code in ("L1", "L2", "P1", "P2", "C1", "S1", "S2"):
        np.testing.assert_array_equal(got.obs[code][0], demo.obs[code][0])
    for code in ("L1", "L2", "P1", "P2", "C1"):
        np.testing.assert_array_equal(got.obs[code][1], demo.obs[code][1])
    assert np.isnan(got.obs["S1"][1]).all() and np.isnan(got.obs["S2"][1]).all()
    events = [d for d in got.deviations if d.kind == "event"]
    assert [d.line for d in events] == [second + 1, second + 4]
    assert "APPROX POSITION XYZ" in events[0].assumed and "applied" in events[1].assumed
    np.testing.assert_array_equal(got.approx_pos_e, demo.approx_pos_e)  # the first header's kept


def test_comment_only_event_is_not_a_deviation(tmp_path, demo):
    src = _demo()
    second = _hdr_end(src) + 3 + 14 * 2
    ev = ["                            4  1", "A COMMENT".ljust(60) + "COMMENT"]
    got = read_obs_mixed(write_lines(tmp_path, "comment.10o", src[:second] + ev + src[second:]))
    assert_same_data(got, demo)
    assert _kinds(got.deviations) == _kinds(demo.deviations)


def test_nav_crlf_lower_case_exponent_off_grid_and_duplicate(tmp_path):
    src = (WILD / "demo.10n").read_text().splitlines()
    h = _hdr_end(src)
    ref = read_nav(WILD / "demo.10n")
    lines = list(src)
    lines[h + 2] = lines[h + 2].replace("D", "d")  # lower-case exponents
    lines[h + 3] = " " + lines[h + 3].rstrip()  # one column right of 3X,4D19.12
    lines += src[h + 1 : h + 9]  # an identical second copy of PRN 6's record
    got = read_nav(write_lines(tmp_path, "dev.10n", lines, end="\r\n"))
    for name in ref.ephemeris.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(got.ephemeris, name), getattr(ref.ephemeris, name), err_msg=name)
    kinds = {d.kind: d.line for d in got.deviations}
    assert kinds == {"crlf": None, "lower-case": h + 3, "off-grid": h + 4, "duplicate": h + 18}
    # a second record with the same Toc and other values is ambiguous: refused
    bad = list(src) + src[h + 1 : h + 9]
    bad[-8] = bad[-8][:22] + " -.839701388032D-03" + bad[-8][41:]
    with pytest.raises(RinexError, match=rf"dup\.10n:{h + 18}: PRN 6 has a second record .*other values"):
        read_nav(write_lines(tmp_path, "dup.10n", bad))


# ------------------------------------------------------------------ still refused


def test_truncated_epoch_refused_naming_the_line(tmp_path):
    src = _demo()
    h = _hdr_end(src)
    with pytest.raises(RinexError, match=rf"cut\.10o:{h + 2}: epoch data end early: expected 14 satellites x 2 lines"):
        read_obs(write_lines(tmp_path, "cut.10o", src[: h + 10]))


def test_count_mismatch_refused_naming_the_line(tmp_path):
    src = _demo()
    h = _hdr_end(src)
    second = h + 3 + 14 * 2
    # the first epoch announces 14 satellites, one record is missing: the next epoch line
    # stands where the 14th satellite's record was expected
    fewer = src[: second - 2] + src[second:]
    with pytest.raises(RinexError, match=rf"fewer\.10o:{second - 1}: an epoch line where satellite S24 .*announces 14"):
        read_obs(write_lines(tmp_path, "fewer.10o", fewer))
    # the second epoch announces 7 of its 8 satellites: the 8th record stands where the
    # next epoch line was expected
    more = list(src)
    more[second] = more[second][:29] + "  7" + more[second][32:]
    with pytest.raises(RinexError, match=rf"more\.10o:{second + 16}: epoch line: expected .*satellite count of the "
                                         rf"epoch at line {second + 1} does not match"):
        read_obs(write_lines(tmp_path, "more.10o", more))
    # a header that says 7 observation types and lists 6
    k = next(i for i, ln in enumerate(src) if "# / TYPES OF OBSERV" in ln)
    bad = list(src)
    bad[k] = bad[k][:6] + bad[k][6:42] + " " * 18 + bad[k][60:]
    with pytest.raises(RinexError, match=rf"types\.10o:{k + 1}: '# / TYPES OF OBSERV': header says 7 types, lists 6"):
        read_obs(write_lines(tmp_path, "types.10o", bad))


def test_truncated_nav_record_refused(tmp_path):
    src = (WILD / "demo.10n").read_text().splitlines()
    with pytest.raises(RinexError, match=r"cut\.10n:20: record of PRN 13 is truncated: expected 8 lines"):
        read_nav(write_lines(tmp_path, "cut.10n", src[:-2]))


def test_version_4_and_wrong_type_refused(tmp_path):
    src = _demo()
    v4 = ["     4.01" + src[0][9:]] + src[1:]
    with pytest.raises(RinexError, match=r"v4\.10o:1: RINEX version 4.01: expected a RINEX 2.xx or 3.0x file"):
        read_obs(write_lines(tmp_path, "v4.10o", v4))
    with pytest.raises(RinexError, match=r"file type 'O' in column 21: expected 'N'"):
        read_nav(WILD / "demo.10o")


def test_gps_reader_refuses_a_file_without_gps(tmp_path):
    src = _demo()
    h = _hdr_end(src)
    # the second epoch's GLONASS satellites only: R19 R23 R11 (records 2, 5 and 8)
    ep = " 10  3  5  0  0 30.0000000  0  3R19R23R11"
    second = h + 3 + 14 * 2
    recs = src[second + 1 :]
    body = [ln for k in (1, 4, 7) for ln in recs[2 * k : 2 * k + 2]]
    p = write_lines(tmp_path, "glo.10o", src[:second] + [ep] + body)
    assert read_obs_mixed(p).systems == ("G", "R", "S")  # the first epoch still has GPS
    p = write_lines(tmp_path, "glo_only.10o", src[: h + 1] + [ep] + body)
    assert read_obs_mixed(p).sv == ("R11", "R19", "R23")
    with pytest.raises(RinexError, match=r"glo_only\.10o: no GPS satellites \(systems R\)"):
        read_obs(p)
