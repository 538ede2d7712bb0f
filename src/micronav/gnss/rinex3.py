"""RINEX 3.02-3.05 observation and navigation files, mixed systems -> the dataclasses of
:mod:`micronav.gnss.rinex` (which dispatches here on the version in the first line).

* Observations: ``SYS / # / OBS TYPES`` per system (A1,2X,I3,13(1X,A3), continuation lines),
  epoch lines ``> yyyy mm dd hh mm ss.sssssss  f nnn`` (A1,1X,I4,4(1X,I2.2),F11.7,2X,I1,I3,6X,
  F15.12), one line per satellite (A3 then F14.3,I1,I1 per code) -> :class:`MixedObs`.
* Navigation: records ``Snn yyyy mm dd hh mm ss`` + 3 D19.12, continuation lines 4X,4D19.12;
  8 lines for GPS, Galileo, BeiDou, QZSS and NavIC, 4 for SBAS, 4 for GLONASS (5 from 3.05).
  The GPS records become the :class:`EphemerisTable` (the field order is the RINEX 2 one);
  every record is listed in ``NavData.records``. ``IONOSPHERIC CORR`` GPSA / GPSB give the
  Klobuchar coefficients.

The same tolerance and the same one-line errors as the RINEX 2 readers (module doc of
:mod:`micronav.gnss.rinex`, docs/gnss.md "Reading files"). georinex is the reference in the
tests, not the reader: it has no error naming a line, and georinex 1.16 leaves every value of
the Galileo records of ``tests/data/rinex3/BRDM00DLR_S_20230730000_01D_MN.rnx`` NaN.
"""

from __future__ import annotations

import types
from pathlib import Path

import numpy as np

from micronav.gnss._rinex_text import (
    RinexError,
    _Deviations,
    _dfloat,
    _expect_type,
    _header_end,
    _header_numbers,
    _header_records,
    _obs_fields,
    _record_numbers,
    _skip_blank,
)
from micronav.gnss.signals import CODE_FORM, code_ok
from micronav.gnss._rinex3_fast import read_obs3_fast
from micronav.gnss._rinex_records import (
    _NAV_FIELDS,
    _NAV_OPTIONAL,
    MixedObs,
    NavData,
    _assemble,
    _drop_duplicates,
    _glonass_slots,
    _obs_header,
    _kepler_table,
    calendar_to_gps,
)

#: system letters of RINEX 3 (GPS, GLONASS, Galileo, BeiDou, QZSS, NavIC/IRNSS, SBAS)
SYSTEMS = "GRECJIS"
#: the time scale of the epochs of a single-system file when TIME OF FIRST OBS is absent
_FILE_TIME = {"G": "GPS", "R": "GLO", "E": "GAL", "C": "BDT", "J": "QZS", "I": "IRN"}
#: lines per navigation record, by system (GLONASS: 5 lines from RINEX 3.05)
_NAV_LINES = {"G": (8,), "E": (8,), "C": (8,), "J": (8,), "I": (8,), "S": (4,), "R": (4, 5)}


def _sys_letter(path, dev, lineno, c: str, what: str) -> str:
    if c.islower():
        dev.add(lineno, "lower-case", f"{what} system letter {c!r} read as {c.upper()!r}")
        c = c.upper()
    if c not in SYSTEMS:
        raise RinexError(path, lineno, f"{what}: system letter {c!r}: expected one of {SYSTEMS}")
    return c


def _obs3_types(path, dev, recs) -> dict[str, tuple[str, ...]]:
    """``SYS / # / OBS TYPES`` records ``[(line, body)]`` -> {system: codes}. The codes are read
    by blank separation (``off-grid`` where that differs from 13(1X,A3)), upper-cased."""
    out: dict[str, list[str]] = {}
    need: dict[str, tuple[int, int]] = {}
    cur = None
    for lineno, body in recs:
        if body[:1].strip():
            cur = _sys_letter(path, dev, lineno, body[:1], "SYS / # / OBS TYPES")
            try:
                n = int(body[3:6])
            except ValueError:
                raise RinexError(path, lineno, f"SYS / # / OBS TYPES: expected the number of codes in columns "
                                 f"4-6 (I3), got {body[3:6]!r}") from None
            out[cur] = []
            need[cur] = (n, lineno)
        elif cur is None:
            raise RinexError(path, lineno, "SYS / # / OBS TYPES: a continuation line before the first system line")
        text = body[6:60]
        grid = [text[c : c + 4].strip() for c in range(0, 52, 4) if text[c : c + 4].strip()]
        split = text.split()
        if split != grid:
            dev.add(lineno, "off-grid", "SYS / # / OBS TYPES: codes off the 13(1X,A3) grid, read by blank separation")
        if any(t != t.upper() for t in split):
            dev.add(lineno, "lower-case", f"observation codes {' '.join(split)!r} read as upper case")
        for t in split:
            if not code_ok(t.upper(), 3.0):
                raise RinexError(path, lineno, f"SYS / # / OBS TYPES of {cur}: unknown observation code {t!r}: "
                                 f"expected {CODE_FORM[3]}")
        out[cur] += [t.upper() for t in split]
    for s, (n, lineno) in need.items():
        if len(out[s]) != n:
            raise RinexError(path, lineno, f"SYS / # / OBS TYPES of {s}: header says {n} codes, lists {len(out[s])}")
    return {s: tuple(v) for s, v in out.items()}


def _epoch3(path, lineno, ln, prev_epoch):
    """An epoch line -> (week, sow or None, flag, n, clock offset s or NaN)."""
    hint = (f" (or the satellite count of the epoch at line {prev_epoch} does not match its records)"
            if prev_epoch is not None else "")
    if not ln.startswith(">"):
        raise RinexError(path, lineno, f"epoch line: expected '> yyyy mm dd hh mm ss.sssssss  f nnn', got {ln[:35]!r}{hint}")
    try:
        flag = int(ln[31:32])
        nsat = int(ln[32:35])
    except ValueError:
        raise RinexError(path, lineno, f"epoch line: expected the flag (column 32) and the count (I3, columns 33-35), "
                         f"got {ln[29:35]!r}{hint}") from None
    if not 0 <= flag <= 6:
        raise RinexError(path, lineno, f"epoch flag {flag} (column 32): expected 0..6")
    if nsat < 0:
        raise RinexError(path, lineno, f"number of satellites {nsat} (columns 33-35): expected >= 0")
    if 2 <= flag <= 5 and not ln[2:29].strip():
        return None, None, flag, nsat, np.nan
    try:
        yyyy = int(ln[2:6])
        mo, dd, hh, mi = (int(ln[c : c + 2]) for c in (7, 10, 13, 16))
        sec_text = ln[18:29]
        sec = float(sec_text)
    except ValueError:
        raise RinexError(path, lineno, "epoch line: expected '> yyyy mm dd hh mm ss.sssssss  f nnn' "
                         f"(A1,1X,I4,4(1X,I2.2),F11.7,2X,I1,I3), got {ln[:35]!r}") from None
    if not 0.0 <= sec < 61.0:
        raise RinexError(path, lineno, f"epoch seconds {sec_text.strip()!r}: expected 0 <= s < 61")
    try:
        week, sow = calendar_to_gps(yyyy, mo, dd, hh, mi, 0.0)
    except (ValueError, OverflowError) as e:
        raise RinexError(path, lineno, f"epoch date: {e}") from None
    clk_text = ln[41:56]
    try:
        clk = float(clk_text) if clk_text.strip() else np.nan
    except ValueError:
        raise RinexError(path, lineno, f"receiver clock offset (columns 42-56): expected F15.12, got {clk_text!r}") from None
    # integer 1e-7 s ticks: the field is F11.7, so this is exact
    return week, sow + int(round(sec * 1e7)) * 1e-7, flag, nsat, clk


def _sat3(path, dev, lineno, raw):
    sysc = _sys_letter(path, dev, lineno, raw[:1], f"satellite {raw!r}")
    num = raw[1:3]
    try:
        if not num.strip():
            raise ValueError
        prn = int(num)
    except ValueError:
        raise RinexError(path, lineno, f"satellite {raw!r}: expected a system letter and a 2-digit number (A1,I2.2)") from None
    if num[0] == " ":
        dev.add(lineno, "satellite-id", f"satellite {raw!r} read as {sysc}{prn:02d}")
    return f"{sysc}{prn:02d}"


def read_obs3(path: Path, lines: list[str], version: float, sysc: str, dev: _Deviations) -> MixedObs:
    """RINEX 3.0x observations, every system (see module doc)."""
    h_end = _header_end(path, lines, dev)
    marker, approx, delta, interval, tsys, type_recs = _obs_header(path, lines, h_end, dev, "SYS / # / OBS TYPES",
                                                                   _FILE_TIME.get(sysc, "GPS"))
    types_ = _obs3_types(path, dev, type_recs)
    glo = _glonass_slots(path, lines, h_end, dev)

    all_codes: list[str] = []
    for codes in types_.values():
        all_codes += [c for c in codes if c not in all_codes]
    fast = read_obs3_fast(lines, h_end, types_, all_codes)
    if fast is not None:
        weeks, sows, flags, clks, svs, obs, lli, ssi = fast
        return _mixed(path, version, sysc, marker, approx, delta, interval, tsys, types_, weeks, sows, flags, clks,
                      svs, obs, lli, ssi, dev, glo)
    weeks, sows, flags, clks, rows = [], [], [], [], []
    i, n, prev_epoch = h_end + 1, len(lines), None
    while True:
        i = _skip_blank(lines, i, dev, "epoch")
        if i >= n:
            break
        ln, lineno = lines[i], i + 1
        week, sow, flag, nsat, clk = _epoch3(path, lineno, ln, prev_epoch)
        prev_epoch = lineno
        if i + 1 + nsat > n:
            raise RinexError(path, lineno, f"epoch data end early: the epoch announces {nsat} records, "
                             f"the file ends after {n - i - 1}")
        block = lines[i + 1 : i + 1 + nsat]
        for j, b in enumerate(block):
            if b.startswith(">"):
                raise RinexError(path, i + 2 + j, f"an epoch line where record {j + 1} of the {nsat} announced by "
                                 f"the epoch at line {lineno} was expected: fewer records follow")
        if flag == 6:
            dev.add(lineno, "cycle-slip", f"epoch flag 6 with {nsat} cycle-slip record(s): skipped")
            i += 1 + nsat
            continue
        if flag >= 2:
            recs = _header_records(block + ["END"], len(block), dev)
            new = [(i + 1 + ln_, body) for ln_, lab, body in recs if lab == "SYS / # / OBS TYPES"]
            labels = sorted({lab for _, lab, _ in recs if lab}) or ["none"]
            applied = ""
            if new:
                types_.update(_obs3_types(path, dev, new))
                for codes in types_.values():
                    all_codes += [c for c in codes if c not in all_codes]
                applied = "; new observation codes applied"
            if not (flag == 4 and labels in (["COMMENT"], ["none"])):  # comments only: nothing lost
                dev.add(lineno, "event", f"event flag {flag} with {nsat} header record(s) ({', '.join(labels)}): "
                        f"skipped{applied}")
            i += 1 + nsat
            continue
        epoch_obs = {}
        for j, body in enumerate(block):
            bl = i + 2 + j
            raw = body[:3]
            sv = _sat3(path, dev, bl, raw)
            codes = types_.get(sv[0])
            if codes is None:
                raise RinexError(path, bl, f"satellite {sv}: its system has no SYS / # / OBS TYPES record in the header")
            if body[3 + 16 * len(codes) :].strip():
                raise RinexError(path, bl, f"satellite {sv}: more observations than the {len(codes)} codes "
                                 f"that SYS / # / OBS TYPES declares for {sv[0]}")
            vals, llis, ssis = [], [], []
            _obs_fields(path, bl, raw, codes, body, 3, vals, llis, ssis)
            if sv in epoch_obs:
                raise RinexError(path, bl, f"satellite {sv} twice in the epoch at line {lineno}")
            epoch_obs[sv] = (codes, vals, llis, ssis)
        weeks.append(week)
        sows.append(sow)
        flags.append(flag)
        clks.append(clk)
        rows.append(epoch_obs)
        i += 1 + nsat
    if not rows:
        raise RinexError(path, h_end + 2, "no observation epochs after the header")
    svs, obs, lli, ssi = _assemble(rows, all_codes)
    return _mixed(path, version, sysc, marker, approx, delta, interval, tsys, types_, weeks, sows, flags, clks,
                  svs, obs, lli, ssi, dev, glo)


def _mixed(path, version, sysc, marker, approx, delta, interval, tsys, types_, weeks, sows, flags, clks, svs, obs,
           lli, ssi, dev, glo) -> MixedObs:
    return MixedObs(
        path=str(path), version=version, file_system=sysc.strip() or "G", marker_name=marker,
        approx_pos_e=approx, antenna_delta_hen=delta,
        interval_s=interval, time_system=tsys, obs_types=types.MappingProxyType(dict(types_)),
        week=np.array(weeks, dtype=np.int64), sow=np.array(sows, dtype=float),
        epoch_flag=np.array(flags, dtype=np.int8), rx_clock_offset_s=np.array(clks, dtype=float),
        sv=svs, obs=obs, lli=lli, ssi=ssi, deviations=dev.result(), glonass_channels=glo,
    )


# --------------------------------------------------------------------------------------------
# navigation
# --------------------------------------------------------------------------------------------


def _nav3_records(path, lines, h_end, version, dev):
    """``(line, satellite, (week, sow) of Toc, values)`` of every record."""
    out = []
    i, n = h_end + 1, len(lines)
    while True:
        i = _skip_blank(lines, i, dev)
        if i >= n:
            break
        ln, lineno = lines[i], i + 1
        sv = _sat3(path, dev, lineno, ln[:3])
        try:
            yyyy = int(ln[4:8])
            mo, dd, hh, mi, ss = (int(ln[c : c + 2]) for c in (9, 12, 15, 18, 21))
            week, sow = calendar_to_gps(yyyy, mo, dd, hh, mi, float(ss))
        except (ValueError, OverflowError):
            raise RinexError(path, lineno, "record epoch line: expected 'Snn yyyy mm dd hh mm ss' "
                             f"(A1,I2.2,1X,I4,5(1X,I2.2)), got {ln[:23]!r}") from None
        # the record's lines: this one and the continuation lines (4X) after it
        j = i + 1
        while j < n and lines[j][:4] == "    " and lines[j].strip():
            j += 1
        got, allowed = j - i, _NAV_LINES[sv[0]]
        if sv[0] == "R" and version < 3.05:
            allowed = (4,)
        if got not in allowed:
            ends = "the file ends" if j >= n else f"line {j + 1} follows"
            raise RinexError(path, lineno, f"record of {sv} is truncated: expected {allowed[-1]} lines, "
                             f"found {got} ({ends})" if got < allowed[0] else
                             f"record of {sv}: expected {allowed[-1]} lines, found {got}")
        if sv[0] == "G":
            names, optional = _NAV_FIELDS, _NAV_OPTIONAL
        else:
            names = tuple(f"field {k + 1}" for k in range(3 + 4 * (got - 1)))
            optional = set(names)
        vals = _record_numbers(path, dev, lines, i, got, (23, 42, 61), (4, 23, 42, 61), names, optional, sv)
        out.append((lineno, sv, (week, sow), vals))
        i = j
    return out


def read_nav3(path: Path, lines: list[str], version: float, ftype: str, sysc: str, dev: _Deviations) -> NavData:
    """RINEX 3.0x navigation, every system listed, the GPS records as the ephemeris table."""
    _expect_type(path, ftype, "N")
    h_end = _header_end(path, lines, dev)
    alpha, beta, leap = np.full(4, np.nan), np.full(4, np.nan), None
    for lineno, label, body in _header_records(lines, h_end, dev):
        if label == "IONOSPHERIC CORR" and body[:4].upper() in ("GPSA", "GPSB"):
            vals = _header_numbers(path, dev, lineno, label, body[4:], 4, 12, "A4,1X,4D12.4", _dfloat, first=1)
            (alpha if body[:4].upper() == "GPSA" else beta)[:] = vals
        elif label == "LEAP SECONDS":
            leap = _header_numbers(path, dev, lineno, label, body, 1, 6, "I6", int, more_ok=True)[0]
    records = _nav3_records(path, lines, h_end, version, dev)
    if not records:
        raise RinexError(path, h_end + 2, "no navigation records after the header")
    records = _drop_duplicates(path, dev, records)
    gps = [(int(sv[1:]), w, s, vals) for _, sv, (w, s), vals in records if sv[0] == "G"]
    for lineno, sv, _, _ in records:
        if sv[0] == "G" and not 1 <= int(sv[1:]) <= 32:
            raise RinexError(path, lineno, f"{sv}: expected a GPS PRN 1..32")
    dev.warn()
    return NavData(
        path=str(path), version=version,
        ephemeris=_kepler_table(path, gps) if gps else _kepler_table(path, []),
        iono_alpha=alpha, iono_beta=beta, leap_seconds=leap,
        records=tuple((sv, w, s) for _, sv, (w, s), _ in records),
        deviations=dev.result(),
        values=tuple(tuple(float(v) for v in vals) for _, _, _, vals in records),
    )
