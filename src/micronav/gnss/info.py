"""``micronav gnss info FILE [--json]``: what a user asks of a RINEX file before processing it
(docs/gnss.md, "Reading files").

Observation files: RINEX version and type, systems and signal codes, number of epochs, first
and last epoch and the interval (the median step between epochs; the header INTERVAL beside
it), satellites seen, header position, accepted deviations. Navigation files: the satellites,
the number of records per system, the first and last Toc. Times are ISO-8601 text in the
file's time scale (GPS for GPS and mixed files; for navigation records each system's own).
"""

from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path

import numpy as np

from micronav.gnss.rinex import (
    RinexError,
    gps_seconds,
    gps_to_iso,
    read_nav,
    read_obs_mixed,
    rinex_version,
)

__all__ = ["file_info", "info_text", "info_json"]


def _num(x):
    """A float for JSON: None for NaN."""
    x = float(x)
    return None if math.isnan(x) else x


def _deviations(devs):
    return [{"file": d.file, "line": d.line, "kind": d.kind, "assumed": d.assumed} for d in devs]


def file_info(path) -> dict:
    """The summary of one RINEX observation or navigation file as a JSON-ready dict.

    Raises :class:`~micronav.gnss.rinex.RinexError` (a ``ValueError``) on a malformed file or
    one that is neither an observation nor a navigation file.
    """
    path = Path(path)
    version, ftype, sysc = rinex_version(path)
    if ftype == "O":
        o = read_obs_mixed(path)
        t = gps_seconds(o.week, o.sow)
        steps = np.diff(t)
        steps = steps[steps > 0]
        interval = float(np.round(np.median(steps), 6)) if len(steps) else float("nan")
        return {
            "file": str(path),
            "version": o.version,
            "type": "observation",
            "file_system": o.file_system,
            "marker": o.marker_name,
            "systems": list(o.systems),
            "signals": {s: list(c) for s, c in o.obs_types.items()},
            "epochs": len(o),
            "first": gps_to_iso(int(o.week[0]), float(o.sow[0])),
            "last": gps_to_iso(int(o.week[-1]), float(o.sow[-1])),
            "time_system": o.time_system,
            "interval_s": _num(interval),
            "header_interval_s": _num(o.interval_s),
            "satellites": list(o.sv),
            "header_position_m": None if not np.all(np.isfinite(o.approx_pos_e)) else [float(v) for v in o.approx_pos_e],
            "deviations": _deviations(o.deviations),
        }
    if ftype == "N":
        nav = read_nav(path)
        recs = nav.records
        order = sorted(range(len(recs)), key=lambda k: recs[k][1] * 604800.0 + recs[k][2])
        first, last = recs[order[0]], recs[order[-1]]
        per = Counter(r[0][0] for r in recs)
        return {
            "file": str(path),
            "version": nav.version,
            "type": "navigation",
            "file_system": sysc.strip() or "G",
            "systems": sorted(per),
            "records": len(recs),
            "records_per_system": {s: per[s] for s in sorted(per)},
            "epochs": len({(r[1], r[2]) for r in recs}),
            "first": gps_to_iso(first[1], first[2]),
            "last": gps_to_iso(last[1], last[2]),
            "time_system": "per system (Toc as written)",
            "interval_s": None,
            "satellites": sorted({r[0] for r in recs}),
            "iono_alpha": [_num(v) for v in nav.iono_alpha],
            "iono_beta": [_num(v) for v in nav.iono_beta],
            "leap_seconds": nav.leap_seconds,
            "deviations": _deviations(nav.deviations),
        }
    raise RinexError(path, 1, f"file type {ftype!r} in column 21: expected 'O' (observation) or 'N' (navigation)")


def info_json(info: dict) -> str:
    """One JSON object (one line)."""
    return json.dumps(info, allow_nan=False)


def info_text(info: dict) -> str:
    """The summary as text for a terminal."""
    name = Path(info["file"]).name
    lines = [f"{name}: RINEX {info['version']:.2f} {info['type']}, systems {' '.join(info['systems']) or '-'}"]
    if info["type"] == "observation":
        if info["marker"]:
            lines.append(f"marker          {info['marker']}")
        p = info["header_position_m"]
        lines.append("header position " + (f"{p[0]:.4f} {p[1]:.4f} {p[2]:.4f} m (ECEF)" if p else "none"))
        iv = info["interval_s"]
        hv = info["header_interval_s"]
        lines.append(f"epochs          {info['epochs']}, {info['first']} .. {info['last']} ({info['time_system']})")
        lines.append("interval        " + (f"{iv:g} s" if iv is not None else "-")
                     + (f" (header {hv:g} s)" if hv is not None else ""))
        for s, codes in info["signals"].items():
            lines.append(f"signals {s}       {' '.join(codes)}")
    else:
        per = ", ".join(f"{s} {n}" for s, n in info["records_per_system"].items())
        lines.append(f"records         {info['records']} ({per})")
        lines.append(f"Toc             {info['first']} .. {info['last']} (each system's time scale)")
    sats = info["satellites"]
    lines.append(f"satellites      {len(sats)}: {' '.join(sats)}")
    devs = info["deviations"]
    lines.append(f"deviations      {len(devs)}" + (" (accepted; the file was read as below)" if devs else ""))
    for d in devs:
        where = f"line {d['line']}" if d["line"] is not None else "file"
        lines.append(f"  {where}: {d['kind']}: {d['assumed']}")
    return "\n".join(lines)
