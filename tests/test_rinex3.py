"""RINEX 3 observation and navigation reading (issue 16 item 2).

* Real RINEX 3 files of three writers (Septentrio sbf2rin, DLR's BCEmerge, gLAB; see the
  READMEs in tests/data/rinex3/ and tests/data/rinex_wild/) read with the values georinex
  gives, for every system and code.
* A round trip: the RINEX 2 station hour of tests/data/gnss/ written as RINEX 3.03 (a small
  writer here) reads back to the same GPS observations and ephemerides, and GPS SPP on the
  RINEX 3 files gives the same positions as on the RINEX 2 ones.
* RINEX 3 deviations are accepted and recorded; truncation and count mismatch are refused
  with a one-line error naming the line.
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np
import pytest

from _rinex_testing import GPS0, assert_same_data, georinex_load, write_lines
from micronav.gnss.rinex import (
    _GEORINEX_NAME,
    _NAV_FIELDS,
    GPS_EPOCH,
    RinexError,
    gps_seconds,
    read_nav,
    read_obs,
    read_obs_mixed,
)

HERE = Path(__file__).resolve().parent / "data"
R3 = HERE / "rinex3"  # see the README there
WILD = HERE / "rinex_wild"
GNSS = HERE / "gnss"  # tests/data/README.md
TWTF = R3 / "TWTF_20230906_2epochs.rnx"
BRDM = R3 / "BRDM00DLR_S_20230730000_01D_MN.rnx"

@pytest.mark.parametrize("path", [TWTF, WILD / "demo3.10o", WILD / "hatanaka_sample.rnx"], ids=lambda p: p.name)
def test_rinex3_obs_values_asgeorinex_load(path):
    obs = read_obs_mixed(path)
    ds = georinex_load(path)
    sv = [str(s) for s in ds["sv"].values]
    assert list(obs.sv) == sorted(sv)
    cols = [obs.sv.index(s) for s in sv]
    for code in ds.data_vars:
        # the same decimal text parsed to the same double: equality, NaN where blank
        np.testing.assert_array_equal(obs.obs[code][:, cols], ds[code].values, err_msg=code)
    # epochs: whole seconds in these files, so georinex's datetime64 is exact
    t_g = (ds["time"].values.astype("datetime64[ns]") - GPS0) / np.timedelta64(1, "ns") * 1e-9
    np.testing.assert_array_equal(gps_seconds(obs.week, obs.sow), t_g)
    if "position" in ds.attrs:  # F14.4: equal to 0.1 mm, the last written digit
        np.testing.assert_allclose(obs.approx_pos_e, ds.attrs["position"], rtol=0, atol=1e-4)
    else:
        assert np.isnan(obs.approx_pos_e).all()


def test_twtf_systems_codes_and_clock_field():
    obs = read_obs_mixed(TWTF)
    assert obs.version == 3.04 and obs.time_system == "GPS" and obs.marker_name == "TWTF"
    assert obs.systems == ("C", "E", "G", "J", "R", "S") and len(obs.sv) == 45 and len(obs) == 2
    assert len(obs.obs_types["G"]) == 18 and obs.obs_types["G"][-1] == "S5Q"  # continuation line read
    assert obs.obs_types["C"] == ("C2I", "L2I", "D2I", "S2I", "C7I", "L7I", "D7I", "S7I")
    assert {d.kind for d in obs.deviations} == {"crlf"}  # this Septentrio file has CRLF line ends
    # first record of the first epoch, as written: 'C01  36675141.169 7 190977074.18307'
    j = obs.sv.index("C01")
    assert obs.obs["C2I"][0, j] == 36675141.169 and obs.ssi["C2I"][0, j] == 7
    assert obs.obs["L2I"][0, j] == 190977074.183 and obs.ssi["L2I"][0, j] == 7
    # the GPS view: RINEX 3 codes plus the RINEX 2 names of the same signals
    gps = read_obs(TWTF)
    g = obs.gps()
    np.testing.assert_array_equal(gps.C1, obs.obs["C1C"][:, [obs.sv.index(f"G{p:02d}") for p in gps.prn]])
    for old, new in (("P1", "C1W"), ("P2", "C2W"), ("L2", "L2W"), ("L1", "L1C"), ("S1", "S1C")):
        np.testing.assert_array_equal(gps.get(old), g.obs[new], err_msg=old)
    assert np.isfinite(gps.P2).sum() > 10  # the aliases carry data, not NaN


def test_rinex3_nav_values_asgeorinex_load():
    nav = read_nav(BRDM)
    ds = georinex_load(BRDM)
    # every satellite georinex lists (georinex 1.16 leaves Galileo's values NaN, so counts
    # are compared for the other systems and E01's first clock bias against the file's text)
    assert sorted({s for s, _, _ in nav.records}) == sorted(str(s) for s in ds["sv"].values)
    sv = [str(s) for s in ds["sv"].values]
    it, js = np.nonzero(np.isfinite(ds["SVclockBias"].values))
    for sysc in "GRSCJ":
        assert sum(sv[j][0] == sysc for j in js) == sum(s[0] == sysc for s, _, _ in nav.records), sysc
    assert sum(s[0] == "E" for s, _, _ in nav.records) == 6
    # the GPS records into the ephemeris table, every field equal to georinex's
    e = nav.ephemeris
    gps = [(i, j) for i, j in zip(it, js) if sv[j][0] == "G"]
    assert len(e) == len(gps) == 6
    for i, j in gps:
        t = (ds["time"].values[i].astype("datetime64[ns]") - GPS0) / np.timedelta64(1, "s")
        (k,) = np.nonzero((e.prn == int(sv[j][1:])) & (e.toc_week * 604800.0 + e.toc == t))[0]
        for name, gname in _GEORINEX_NAME.items():
            a, b = float(getattr(e, name)[k]), float(ds[gname].values[i, j])
            assert a == b or (np.isnan(a) and np.isnan(b)), (sv[j], name, a, b)
    np.testing.assert_array_equal(nav.iono_alpha, [2.6077e-08, 7.4506e-09, -1.1921e-07, 0.0])
    np.testing.assert_array_equal(nav.iono_beta, [1.2902e05, 0.0, -2.6214e05, 1.3107e05])
    assert nav.leap_seconds == 18 and nav.deviations == ()
    first_e = next(r for r in nav.records if r[0] == "E01")
    assert first_e[1:] == (2253, 2 * 86400.0)  # 2023-03-14 00:00:00 is Tuesday of week 2253


def test_sbas_only_nav_with_a_minimal_header():
    nav = read_nav(WILD / "minimal3.10n")
    assert nav.records == (("S22",) + nav.records[0][1:],) and len(nav.ephemeris) == 0
    assert np.isnan(nav.iono_alpha).all()


# ------------------------------------------------------------------ round trip through RINEX 3


def _f14(v, lli, ssi):
    if not np.isfinite(v):
        return " " * 16
    return f"{v:14.3f}" + (str(lli) if lli else " ") + (str(ssi) if ssi else " ")


def _write_obs3(path, obs, codes):
    """RINEX 3.03 of an ObsData: ``codes`` maps RINEX 3 codes to the ObsData observables."""
    hdr = [
        "     3.03           OBSERVATION DATA    G                   RINEX VERSION / TYPE",
        f"{obs.marker_name:<60}MARKER NAME",
        "".join(f"{v:14.4f}" for v in obs.approx_pos_e).ljust(60) + "APPROX POSITION XYZ",
        "".join(f"{v:14.4f}" for v in obs.antenna_delta_hen).ljust(60) + "ANTENNA: DELTA H/E/N",
        (f"G   {len(codes):2d} " + " ".join(codes)).ljust(60) + "SYS / # / OBS TYPES",
        f"{obs.interval_s:10.3f}".ljust(60) + "INTERVAL",
    ]
    t0 = GPS_EPOCH + dt.timedelta(weeks=int(obs.week[0]), seconds=float(obs.sow[0]))
    hdr.append(f"{t0.year:6d}{t0.month:6d}{t0.day:6d}{t0.hour:6d}{t0.minute:6d}{t0.second:13.7f}     GPS".ljust(60)
               + "TIME OF FIRST OBS")
    hdr.append(" " * 60 + "END OF HEADER")
    out = list(hdr)
    for k in range(len(obs)):
        whole = int(obs.sow[k])
        t = GPS_EPOCH + dt.timedelta(weeks=int(obs.week[k]), seconds=whole)
        sec = t.second + (obs.sow[k] - whole)
        have = [j for j in range(len(obs.prn)) if any(np.isfinite(obs.obs[c][k, j]) for c in codes.values())]
        out.append(f"> {t.year:4d} {t.month:02d} {t.day:02d} {t.hour:02d} {t.minute:02d}{sec:11.7f}  0{len(have):3d}")
        for j in have:
            out.append(f"G{obs.prn[j]:02d}" + "".join(
                _f14(obs.obs[c][k, j], obs.lli[c][k, j], obs.ssi[c][k, j]) for c in codes.values()).rstrip())
    path.write_text("\n".join(out) + "\n")
    return path


def _d19(v):
    return " " * 19 if not np.isfinite(v) else f"{v:19.12E}"


def _write_nav3(path, nav):
    e = nav.ephemeris
    a, b = nav.iono_alpha, nav.iono_beta
    out = [
        "     3.03           N: GNSS NAV DATA    G: GPS              RINEX VERSION / TYPE",
        ("GPSA " + "".join(f"{v:12.4E}" for v in a)).ljust(60) + "IONOSPHERIC CORR",
        ("GPSB " + "".join(f"{v:12.4E}" for v in b)).ljust(60) + "IONOSPHERIC CORR",
        f"{nav.leap_seconds:6d}".ljust(60) + "LEAP SECONDS",
        " " * 60 + "END OF HEADER",
    ]
    for k in range(len(e)):
        t = GPS_EPOCH + dt.timedelta(weeks=int(e.toc_week[k]), seconds=float(e.toc[k]))
        vals = [getattr(e, n)[k] for n in _NAV_FIELDS]
        out.append(f"G{e.prn[k]:02d} {t:%Y %m %d %H %M %S}" + "".join(_d19(v) for v in vals[:3]))
        for m in range(3, len(vals), 4):
            out.append("    " + "".join(_d19(v) for v in vals[m : m + 4]))
    path.write_text("\n".join(out) + "\n")
    return path


def test_rinex2_station_hour_through_rinex3_round_trip_and_spp(tmp_path):
    from micronav.gnss.spp import run_spp

    obs2, nav2 = GNSS / "07590920.05o", GNSS / "07590920.05n"
    o2 = read_obs(obs2)
    codes = {"C1C": "C1", "L1C": "L1", "L2W": "L2", "C2W": "P2"}
    o3 = read_obs(_write_obs3(tmp_path / "0759.rnx", o2, codes))
    assert o3.version == 3.03 and o3.deviations == ()
    np.testing.assert_array_equal(o3.prn, o2.prn)
    np.testing.assert_array_equal(o3.sow, o2.sow)  # 1e-7 s ticks kept exactly (00:59:30.005)
    for new, old in codes.items():
        np.testing.assert_array_equal(o3.obs[new], o2.obs[old], err_msg=new)
        np.testing.assert_array_equal(o3.get(old), o2.obs[old], err_msg=old)  # the RINEX 2 alias
        np.testing.assert_array_equal(o3.lli[old], o2.lli[old], err_msg=old)
    n2 = read_nav(nav2)
    n3 = read_nav(_write_nav3(tmp_path / "0759n.rnx", n2))
    for name in n2.ephemeris.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(n3.ephemeris, name), getattr(n2.ephemeris, name), err_msg=name)
    np.testing.assert_array_equal(n3.iono_alpha, n2.iono_alpha)
    # GPS SPP on the RINEX 3 files: the same inputs, so the same positions to the last bit
    r2 = run_spp(obs2, nav2)
    r3 = run_spp(tmp_path / "0759.rnx", tmp_path / "0759n.rnx")
    np.testing.assert_array_equal(r3.pos_e, r2.pos_e)
    assert np.sum(np.isfinite(r3.pos_e[:, 0])) > 100


# ------------------------------------------------------------------ deviations and errors


def _demo3():
    return (WILD / "demo3.10o").read_text().splitlines()


@pytest.fixture(scope="module")
def demo3():
    return read_obs_mixed(WILD / "demo3.10o")


def _first_epoch(src):
    return next(i for i, ln in enumerate(src) if ln.startswith(">"))


def test_rinex3_deviations_accepted_and_recorded(tmp_path, demo3):
    src = _demo3()
    e1 = _first_epoch(src)
    k = next(i for i, ln in enumerate(src) if ln.startswith("R    3"))
    lines = list(src)
    lines[k] = lines[k][:60].lower() + lines[k][60:]  # 'r    3 l1c c1c s1c'
    lines[e1 + 1] = "g" + lines[e1 + 1][1:]  # 'g13 ...'
    e2 = e1 + 15
    slip = ["> 2010 03 05 00 00 30.0000000  6  1", lines[e2 + 1]]  # a cycle-slip record
    event = ["> 2010 03 05 00 00 30.0000000  3  1", "NEW SITE".ljust(60) + "MARKER NAME"]
    lines = lines[:e2] + slip + event + lines[e2:] + ["", ""]
    got = read_obs_mixed(write_lines(tmp_path, "dev.rnx", lines, end="\r\n"))
    assert_same_data(got, demo3)
    by = {}
    for d in got.deviations:
        by.setdefault(d.kind, []).append(d.line)
    assert by["crlf"] == [None] and by["cycle-slip"] == [e2 + 1] and by["event"] == [e2 + 3]
    assert set(by["lower-case"]) == {k + 1, e1 + 2}
    assert by["satellite-id"] == [e1 + 5, e2 + 9]  # "G 7" of both epochs (the second moved by 4 lines)
    assert by["blank-line"] == [len(src) + 4]


def test_rinex3_event_with_new_obs_types_applied(tmp_path, demo3):
    src = _demo3()
    e2 = _first_epoch(src) + 15
    event = ["> 2010 03 05 00 00 30.0000000  4  1", "R    2 L1C C1C".ljust(60) + "SYS / # / OBS TYPES"]
    ep2 = [src[e2]] + [ln if not ln.startswith("R") else ln[:35].rstrip() for ln in src[e2 + 1 : e2 + 9]]
    got = read_obs_mixed(write_lines(tmp_path, "ev.rnx", src[:e2] + event + ep2))
    assert got.obs_types["R"] == ("L1C", "C1C")
    r = [j for j, s in enumerate(got.sv) if s[0] == "R"]
    np.testing.assert_array_equal(got.obs["C1C"][:, r], demo3.obs["C1C"][:, r])
    assert np.isnan(got.obs["S1C"][1, r]).all() and np.isfinite(got.obs["S1C"][0, r]).all()
    assert [d.kind for d in got.deviations if d.line == e2 + 1] == ["event"]


def test_rinex3_truncation_and_count_mismatch_refused(tmp_path):
    src = _demo3()
    e1 = _first_epoch(src)
    with pytest.raises(RinexError, match=rf"cut\.rnx:{e1 + 1}: epoch data end early: the epoch announces 14 records"):
        read_obs(write_lines(tmp_path, "cut.rnx", src[: e1 + 6]))
    more = list(src)
    more[e1] = more[e1].replace("  0 14", "  0 15")
    with pytest.raises(RinexError, match=rf"more\.rnx:{e1 + 16}: an epoch line where record 15 of the 15 announced"):
        read_obs(write_lines(tmp_path, "more.rnx", more))
    fewer = list(src)
    fewer[e1] = fewer[e1].replace("  0 14", "  0 13")
    with pytest.raises(RinexError, match=rf"fewer\.rnx:{e1 + 15}: epoch line: expected '> yyyy.*satellite count of "
                                          rf"the epoch at line {e1 + 1} does not match"):
        read_obs(write_lines(tmp_path, "fewer.rnx", fewer))
    k = next(i for i, ln in enumerate(src) if ln.startswith("G    7"))
    bad = list(src)
    bad[k] = "G    8" + bad[k][6:]
    with pytest.raises(RinexError, match=rf"types\.rnx:{k + 1}: SYS / # / OBS TYPES of G: header says 8 codes, lists 7"):
        read_obs(write_lines(tmp_path, "types.rnx", bad))
    long = list(src)
    long[e1 + 2] = long[e1 + 2] + "  12345678.123 7"  # R19: 3 codes declared, 4 written
    with pytest.raises(RinexError, match=rf"long\.rnx:{e1 + 3}: satellite R19: more observations than the 3 codes"):
        read_obs(write_lines(tmp_path, "long.rnx", long))


def test_rinex3_nav_truncated_record_refused(tmp_path):
    src = BRDM.read_text().splitlines()
    with pytest.raises(RinexError, match=rf"cut\.rnx:{len(src) - 7}: record of I03 is truncated: expected 8 lines, found 5"):
        read_nav(write_lines(tmp_path, "cut.rnx", src[:-3]))
    bad = list(src)
    k = next(i for i, ln in enumerate(src) if ln.startswith("G01"))
    bad[k + 1] = bad[k + 1][:4] + "  1.2000000ZZ000e+01" + bad[k + 1][23:]
    with pytest.raises(RinexError, match=rf"bad\.rnx:{k + 2}: G01 field iode \(columns 5-23\): expected a number"):
        read_nav(write_lines(tmp_path, "bad.rnx", bad))
