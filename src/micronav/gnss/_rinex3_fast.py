"""The fast path of the RINEX 3 observation reader (:func:`micronav.gnss.rinex3.read_obs3`).

A 1 h receiver file at 10 Hz holds ~36 000 epoch lines, ~260 000 satellite lines and a
million F14.3 fields; the line-by-line Python parser takes ~5 s for them. Here the data
section is joined into one byte buffer and one numba kernel (:func:`_scan`) walks it: the
epoch lines (flag, count, date, seconds, clock offset) and every satellite line (system,
number, the F14.3,I1,I1 fields of its system's codes), with the slow path's checks.

Identical results: a decimal field of at most 15 digits with one point is the integer ``m``
of its digits over ``10^d`` (``d`` digits after the point); both are exact in float64 and
IEEE division rounds correctly, so ``m / 10^d`` is the correctly rounded value of the
decimal, which is what Python's ``float`` returns. The integers are read as ``int`` reads
them (blanks around, an optional sign), the LLI and signal-strength digits as the slow path
reads them (blank: 0), the epoch's week and seconds by the same
:func:`~micronav.gnss._rinex_records.calendar_to_gps` and the same ``1e-7 s`` ticks.

Anything the kernel does not take exactly as the slow path would (a deviation from the
format that the slow path accepts and records, blank lines, an event or cycle-slip epoch, a
number with an exponent, a malformed line that the slow path must name, a satellite twice in
an epoch) makes :func:`read_obs3_fast` return None, and the file is read again by the slow
path: the same numbers, the same deviations, the same one-line errors
(tests/test_rinex3.py compares the two on every RINEX 3 file of tests/data).
"""

from __future__ import annotations

import types

import numpy as np
from numba import njit

__all__ = ["read_obs3_fast"]

#: digits of the decimal numbers the kernel takes (m < 10^15 < 2^53: exact in float64)
_MAX_DIGITS = 15
_POW10 = np.array([10.0**k for k in range(23)])


@njit(cache=True)
def _ch(buf, start, ln, col):
    return buf[start + col] if col < ln else 32


@njit(cache=True)
def _decimal(buf, start, ln, c0, c1, pow10):
    """The decimal number in columns ``[c0, c1)`` (blanks around, optional sign, digits, at
    most one point): ``(value, status)`` with status 0 a number, 1 blank, 2 not taken."""
    j = c0
    while j < c1 and _ch(buf, start, ln, j) == 32:
        j += 1
    if j == c1:
        return np.nan, 1
    neg = False
    ch = _ch(buf, start, ln, j)
    if ch == 45 or ch == 43:
        neg = ch == 45
        j += 1
    m = 0
    nd = 0
    frac = -1
    while j < c1:
        ch = _ch(buf, start, ln, j)
        if 48 <= ch <= 57:
            m = m * 10 + (ch - 48)
            nd += 1
            if frac >= 0:
                frac += 1
        elif ch == 46 and frac < 0:
            frac = 0
        else:
            break
        j += 1
    while j < c1 and _ch(buf, start, ln, j) == 32:
        j += 1
    if j != c1 or nd == 0 or nd > _MAX_DIGITS:
        return np.nan, 2
    v = float(m) if frac <= 0 else m / pow10[frac]
    return (-v if neg else v), 0


@njit(cache=True)
def _integer(buf, start, ln, c0, c1):
    """``int`` of columns ``[c0, c1)``: ``(value, ok)``."""
    j = c0
    while j < c1 and _ch(buf, start, ln, j) == 32:
        j += 1
    neg = False
    if j < c1:
        ch = _ch(buf, start, ln, j)
        if ch == 45 or ch == 43:
            neg = ch == 45
            j += 1
    v = 0
    nd = 0
    while j < c1 and 48 <= _ch(buf, start, ln, j) <= 57:
        v = v * 10 + (_ch(buf, start, ln, j) - 48)
        nd += 1
        j += 1
    while j < c1 and _ch(buf, start, ln, j) == 32:
        j += 1
    if j != c1 or nd == 0:
        return 0, False
    return (-v if neg else v), True


@njit(cache=True)
def _scan(buf, starts, lens, n_codes_of, pow10, ep_line, ep_flag, ep_date, ep_sec, ep_clk, row_epoch, row_sys,
          row_prn, vals, lli, ssi):
    """Walk the data lines (module docstring). ``n_codes_of`` (256,) the number of codes of
    each system letter (-1: none). Returns ``(epochs, rows, status)``: status 0 read, else the
    slow path must read the file."""
    n = len(starts)
    i = 0
    e = 0
    r = 0
    while i < n:
        s, ln = starts[i], lens[i]
        if _ch(buf, s, ln, 0) != 62:  # '>' (a blank line too: the slow path records it)
            return e, r, 1
        fl = _ch(buf, s, ln, 31)
        if not 48 <= fl <= 49:  # flags 0 and 1 only
            return e, r, 2
        nsat, ok = _integer(buf, s, ln, 32, 35)
        if not ok or nsat < 0 or i + 1 + nsat > n:
            return e, r, 3
        for q in range(5):  # yyyy mm dd hh mm: columns [2, 6), [7, 9), [10, 12), [13, 15), [16, 18)
            c0 = 2 if q == 0 else 4 + 3 * q
            v, ok = _integer(buf, s, ln, c0, 6 if q == 0 else c0 + 2)
            if not ok:
                return e, r, 4
            ep_date[e, q] = v
        sec, st = _decimal(buf, s, ln, 18, 29, pow10)
        if st != 0 or not (0.0 <= sec < 61.0):
            return e, r, 5
        clk, st = _decimal(buf, s, ln, 41, 56, pow10)
        if st == 2:
            return e, r, 6
        ep_line[e] = i
        ep_flag[e] = fl - 48
        ep_sec[e] = sec
        ep_clk[e] = clk
        for q in range(nsat):
            j = i + 1 + q
            s2, ln2 = starts[j], lens[j]
            letter = _ch(buf, s2, ln2, 0)
            nc = n_codes_of[letter]
            d1, d2 = _ch(buf, s2, ln2, 1), _ch(buf, s2, ln2, 2)
            if nc < 0 or not (48 <= d1 <= 57 and 48 <= d2 <= 57):
                return e, r, 7
            prn = (d1 - 48) * 10 + (d2 - 48)
            for p in range(r - q, r):  # the same satellite twice in the epoch
                if row_sys[p] == letter and row_prn[p] == prn:
                    return e, r, 8
            for k in range(nc):
                c = 3 + 16 * k
                v, st = _decimal(buf, s2, ln2, c, c + 14, pow10)
                if st == 2:
                    return e, r, 9
                vals[r, k] = v
                a, b = _ch(buf, s2, ln2, c + 14), _ch(buf, s2, ln2, c + 15)
                if a == 32:
                    lli[r, k] = 0
                elif 48 <= a <= 57:
                    lli[r, k] = a - 48
                else:
                    return e, r, 10
                if b == 32:
                    ssi[r, k] = 0
                elif 48 <= b <= 57:
                    ssi[r, k] = b - 48
                else:
                    return e, r, 11
            for c in range(3 + 16 * nc, ln2):  # nothing after the last code
                if buf[s2 + c] != 32:
                    return e, r, 12
            row_epoch[r] = e
            row_sys[r] = letter
            row_prn[r] = prn
            r += 1
        e += 1
        i += 1 + nsat
    return e, r, 0


def read_obs3_fast(lines, h_end, types_, all_codes):
    """The observation epochs of a RINEX 3 file after its header (``lines[h_end]``), or None
    where the slow path must read it (module docstring). ``types_`` {system: codes},
    ``all_codes`` their union in order. Returns ``(week, sow, flag, clock, sv, obs, lli,
    ssi)``: lists of the epochs, then as :func:`micronav.gnss._rinex_records._assemble`
    forms them."""
    from micronav.gnss._rinex_records import calendar_to_gps

    data = lines[h_end + 1:]
    n = len(data)
    if n == 0 or not types_:
        return None
    try:
        buf = np.frombuffer("\n".join(data).encode("ascii"), dtype=np.uint8)
    except UnicodeEncodeError:
        return None
    lens = np.fromiter(map(len, data), dtype=np.int64, count=n)
    starts = np.r_[0, np.cumsum(lens[:-1] + 1)].astype(np.int64)
    systems = sorted(types_)
    n_codes_of = np.full(256, -1, dtype=np.int64)
    for s in systems:
        n_codes_of[ord(s)] = len(types_[s])
    n_c = max(1, max(len(types_[s]) for s in systems))
    ep_line = np.empty(n, dtype=np.int64)
    ep_flag = np.empty(n, dtype=np.int64)
    ep_date = np.empty((n, 5), dtype=np.int64)
    ep_sec, ep_clk = np.empty(n), np.empty(n)
    row_epoch, row_sys, row_prn = (np.empty(n, dtype=np.int64) for _ in range(3))
    v = np.empty((n, n_c))
    la = np.zeros((n, n_c), dtype=np.int8)
    sa = np.zeros((n, n_c), dtype=np.int8)
    m, rows, status = _scan(buf, starts, lens, n_codes_of, _POW10, ep_line, ep_flag, ep_date, ep_sec, ep_clk,
                            row_epoch, row_sys, row_prn, v, la, sa)
    if status != 0 or m == 0:
        return None
    # the epochs' GPS week and seconds as the slow path forms them (_epoch3)
    date = ep_date[:m]
    uniq, inv = np.unique(date, axis=0, return_inverse=True)
    cal = []
    try:
        for y, mo, d, hh, mi in uniq.tolist():
            cal.append(calendar_to_gps(y, mo, d, hh, mi, 0.0))
    except (ValueError, OverflowError):
        return None
    inv = np.asarray(inv).reshape(-1)
    week = np.array([w for w, _ in cal], dtype=np.int64)[inv]
    sow0 = np.array([s for _, s in cal])[inv]
    sow = sow0 + np.rint(ep_sec[:m] * 1e7) * 1e-7
    # (M, S) per code, as _assemble does: satellites sorted by name
    sys_r, prn_r, ep_r = row_sys[:rows], row_prn[:rows], row_epoch[:rows]
    code = sys_r * 100 + prn_r
    present = np.flatnonzero(np.bincount(code, minlength=128 * 100))
    names = [f"{chr(c // 100)}{c % 100:02d}" for c in present.tolist()]  # sorted: letter then number
    col = np.searchsorted(present, code)
    kidx = {c: k for k, c in enumerate(all_codes)}
    S, C = len(names), len(all_codes)
    vals = np.full((m, S, C), np.nan)
    lli = np.zeros((m, S, C), dtype=np.int8)
    ssi = np.zeros((m, S, C), dtype=np.int8)
    for s in systems:
        sel = np.flatnonzero(sys_r == ord(s))
        if not len(sel):
            continue
        ks = np.array([kidx[c] for c in types_[s]], dtype=np.int64)[None, :]
        e, cc, nk = ep_r[sel][:, None], col[sel][:, None], ks.shape[1]
        vals[e, cc, ks] = v[sel, :nk]
        lli[e, cc, ks] = la[sel, :nk]
        ssi[e, cc, ks] = sa[sel, :nk]
    mp = types.MappingProxyType
    return (week.tolist(), sow.tolist(), ep_flag[:m].tolist(), ep_clk[:m].tolist(), tuple(names),
            mp({c: vals[:, :, k] for k, c in enumerate(all_codes)}),
            mp({c: lli[:, :, k] for k, c in enumerate(all_codes)}), mp({c: ssi[:, :, k] for k, c in enumerate(all_codes)}))
