"""Recorded IMU logs in, :class:`~micronav.core.types.ImuSamples` out
(docs/io.md is the user's page).

Two formats:

* ``kf-gins``: the text format of the open KF-GINS / OB_GINS programs, one row per sample,
  ``t_gps_sow dtheta_x dtheta_y dtheta_z dv_x dv_y dv_z`` (GPS seconds of week; angular
  increments in rad, velocity increments in m/s), axes front-right-down, whitespace or commas.
  Row k holds the increments over ``(t[k-1], t[k]]``; the first row's interval is taken to be
  the second row's (the log does not say where it started).
* ``csv``: micronav's documented CSV. A header row names the columns, each with its unit:
  ``t_gps_s`` (GPS seconds, of week or continuous), then either increments
  ``dtheta_{x,y,z}_{rad|deg}`` and ``dvel_{x,y,z}_mps`` (row k covers ``(t[k-1], t[k]]`` as
  above) or rates ``gyro_{x,y,z}_{radps|dps}`` and ``accel_{x,y,z}_{mps2|g}`` (samples at the
  times; increment k is the trapezoid over ``[t[k], t[k+1]]``). Lines starting with ``#``
  are comments; ``# axes: frd`` declares the axes (default ``fur``, micronav's own).

Axes are three letters naming where the file's x, y and z point: ``f``/``b`` forward/back,
``u``/``d`` up/down, ``r``/``l`` right (starboard)/left. micronav's body axes are ``fur``
(x forward, y up, z starboard; docs/conventions.md); the triad must be right-handed.

Sanity checks that catch the usual mistakes with the units, from the magnitudes of gravity
and the Earth rate (:func:`check_magnitudes`): the median specific force must be about 1 g
(rates given as increments read ~1/dt times larger, increments given as rates ~dt times
smaller, g given as m/s^2 ~9.8 times smaller); at rest the median angular rate must be below
1e-3 rad/s (the Earth rate is 7.3e-5 rad/s; degrees read as radians are 57 times larger).
Gaps, duplicates, time-tag jumps and non-finite samples are not repaired here but reported as
the main filter's IMU sanitiser reports and repairs them (:func:`micronav.estimation.integrity.sanitize_imu`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from micronav.core.earth import OMEGA_E
from micronav.core.types import ImuSamples
from micronav.core.units import DEG, G0
from micronav.estimation.integrity import sanitize_imu

FORMATS = ("kf-gins", "csv")

#: unit vector of micronav's body axes (x forward, y up, z starboard) for each axis letter
_AXIS_LETTERS = {"f": (1, 0, 0), "b": (-1, 0, 0), "u": (0, 1, 0), "d": (0, -1, 0), "r": (0, 0, 1), "l": (0, 0, -1)}

#: column unit suffix -> factor to SI, per quantity
_ANGLE_UNITS = {"rad": 1.0, "deg": DEG}
_RATE_UNITS = {"radps": 1.0, "dps": DEG}
_ACCEL_UNITS = {"mps2": 1.0, "g": G0}


class ImuLogError(ValueError):
    """An IMU log that cannot be used: the message names the file (and line) and what was expected."""


@dataclass(frozen=True)
class ImuLog:
    """A read IMU log: ``imu`` the increments in micronav's body axes (SI), ``rate_hz`` the
    nominal rate, ``events`` what the sanitiser would repair (``(t, kind, detail)``: gaps,
    duplicates, time jumps, non-finite samples), ``axes`` the file's axes, ``source`` the path."""

    imu: ImuSamples
    rate_hz: float
    events: list
    axes: str
    source: str


def axes_matrix(axes: str) -> np.ndarray:
    """``C_b_f`` (3, 3): takes a vector in the file's axes ``axes`` into micronav's body axes."""
    a = str(axes).strip().lower()
    if len(a) != 3 or any(c not in _AXIS_LETTERS for c in a):
        raise ValueError(f"axes {axes!r}: expected three letters of f, b, u, d, r, l (e.g. 'frd', 'fur')")
    C = np.array([_AXIS_LETTERS[c] for c in a], dtype=float).T  # column j: file axis j in body axes
    if abs(np.linalg.det(C) - 1.0) > 1e-12:
        raise ValueError(f"axes {axes!r}: not a right-handed triad of distinct axes")
    return C


def check_magnitudes(imu: ImuSamples, source: str, what: str) -> None:
    """Refuse a log whose magnitudes say its units are not the declared ones (module docstring).

    ``what``: how the log declared its samples (increments or rates, units), for the message."""
    dt = np.diff(imu.t)
    ok = np.isfinite(dt) & (dt > 0) & np.isfinite(imu.dvel_b).all(axis=1) & np.isfinite(imu.dtheta_b).all(axis=1)
    if ok.sum() < 2:
        raise ImuLogError(f"{source}: fewer than two usable IMU samples")
    f = np.linalg.norm(imu.dvel_b[ok], axis=1) / dt[ok]
    w = np.linalg.norm(imu.dtheta_b[ok], axis=1) / dt[ok]
    f_med = float(np.median(f))
    dt0 = float(np.median(dt[ok]))
    if not 0.3 * G0 <= f_med <= 3.0 * G0:
        hint = ""
        if 0.3 * G0 <= f_med * dt0 <= 3.0 * G0:
            hint = " (rates given as increments?)"
        elif 0.3 * G0 <= f_med / dt0 <= 3.0 * G0:
            hint = " (increments given as rates?)"
        elif 0.3 * G0 <= f_med * G0 <= 3.0 * G0:
            hint = " (specific force in g given as m/s^2?)"
        elif 0.3 * G0 <= f_med / G0 <= 3.0 * G0:
            hint = " (specific force in m/s^2 given as g?)"
        raise ImuLogError(f"{source}: median specific force {f_med:.4g} m/s^2 from {what}; expected about "
                          f"1 g = {G0} m/s^2{hint}")
    static = float(np.std(f)) < 0.05 * G0
    w_med = float(np.median(w))
    if static and w_med > 1e-3:
        hint = " (degrees given as radians?)" if 0.2 < w_med * DEG / OMEGA_E < 5.0 else ""
        raise ImuLogError(f"{source}: median angular rate {w_med:.3g} rad/s at rest from {what}; the Earth rate "
                          f"is {OMEGA_E:.3g} rad/s{hint}")


def _read_table(path: Path, sep: str | None, names, skip_header: bool, header_line: int = 0) -> np.ndarray:
    """The numeric table of a text log, with a one-line error naming the first bad line.

    pandas' C reader first (a 1 h log at 200 Hz in about a second); when it refuses the
    file, a line-by-line scan finds the line and says what is wrong with it."""
    import pandas as pd  # deferred: only reading a recording needs it (~0.3 s of import)

    try:
        df = pd.read_csv(path, sep=r"\s+" if sep is None else ",", skipinitialspace=True, header=None,
                         comment="#", skiprows=header_line, engine="c", dtype=float)
        tab = df.to_numpy()
        # pandas fills a short row with NaN: a table with any NaN is read again line by line,
        # which tells a "nan" in the file from a missing field
        if tab.ndim == 2 and tab.shape[1] == len(names) and tab.shape[0] >= 2 and not np.isnan(tab).any():
            return tab
    except (ValueError, pd.errors.ParserError, pd.errors.EmptyDataError):
        pass
    text = path.read_text(errors="replace")
    rows = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#") or s.startswith("%"):
            continue
        if skip_header:
            skip_header = False
            continue
        fields = [x for x in re.split(r"[,\s]+" if sep is None else r"\s*,\s*", s) if x != ""]
        if len(fields) != len(names):
            raise ImuLogError(f"{path}:{lineno}: expected {len(names)} fields ({' '.join(names)}), got {len(fields)}")
        try:
            rows.append([float(x) for x in fields])
        except ValueError:
            bad = next(x for x in fields if not _is_float(x))
            raise ImuLogError(f"{path}:{lineno}: {bad!r} is not a number") from None
    if len(rows) < 2:
        raise ImuLogError(f"{path}: fewer than two IMU samples")
    return np.array(rows, dtype=float)


def _is_float(x: str) -> bool:
    try:
        float(x)
    except ValueError:
        return False
    return True


def _increment_rows_to_samples(t, dth_f, dv_f, C_b_f) -> ImuSamples:
    """Rows whose increments cover ``(t[k-1], t[k]]`` -> boundaries ``t`` (N+1,)."""
    dt_first = t[1] - t[0]
    tb = np.concatenate([[t[0] - dt_first], t])
    return ImuSamples(tb, dth_f @ C_b_f.T, dv_f @ C_b_f.T)


def _rate_rows_to_samples(t, w_f, a_f, C_b_f) -> ImuSamples:
    """Rate samples at ``t`` -> trapezoidal increments over ``[t[k], t[k+1]]``."""
    dt = np.diff(t)[:, None]
    dth = 0.5 * (w_f[1:] + w_f[:-1]) * dt
    dv = 0.5 * (a_f[1:] + a_f[:-1]) * dt
    return ImuSamples(t.copy(), dth @ C_b_f.T, dv @ C_b_f.T)


def read_kf_gins(path, axes: str = "frd", *, check: bool = True) -> ImuLog:
    """A KF-GINS text IMU log (module docstring); ``axes`` the file's axes (KF-GINS: ``frd``)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"IMU log {path} not found")
    C = axes_matrix(axes)
    with path.open(errors="replace") as fh:
        sample = fh.read(4096)
    sep = "," if "," in sample.split("\n", 1)[0] or sample.count(",") > sample.count("\n") else None
    tab = _read_table(path, sep, ("t_gps_sow", "dtheta_x", "dtheta_y", "dtheta_z", "dv_x", "dv_y", "dv_z"), False)
    imu = _increment_rows_to_samples(tab[:, 0], tab[:, 1:4], tab[:, 4:7], C)
    return _finish(imu, path, axes, "increments in rad and m/s (kf-gins)", check)


_CSV_INC = re.compile(r"^(dtheta|dvel)_([xyz])_([a-z0-9]+)$")
_CSV_RATE = re.compile(r"^(gyro|accel)_([xyz])_([a-z0-9]+)$")


def read_csv(path, axes: str | None = None, *, check: bool = True) -> ImuLog:
    """micronav's IMU CSV (module docstring); ``axes`` overrides the file's ``# axes:`` line."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"IMU log {path} not found")
    header, header_line, file_axes = None, 0, None
    with path.open(errors="replace") as fh:
        for lineno, line in enumerate(fh, start=1):
            s = line.strip()
            if not s:
                continue
            if s.startswith("#"):
                m = re.match(r"#\s*axes\s*[:=]\s*(\w+)", s, re.IGNORECASE)
                if m:
                    file_axes = m.group(1)
                continue
            header, header_line = [c.strip().lower() for c in s.split(",")], lineno
            break
    if header is None:
        raise ImuLogError(f"{path}: no header row (expected e.g. t_gps_s,dtheta_x_rad,...,dvel_z_mps)")
    axes = axes or file_axes or "fur"
    C = axes_matrix(axes)
    if len(header) != 7 or header[0] != "t_gps_s":
        raise ImuLogError(f"{path}:{header_line}: header {','.join(header)!r}: expected t_gps_s and six columns "
                          "dtheta_{x,y,z}_{rad|deg},dvel_{x,y,z}_mps or gyro_{x,y,z}_{radps|dps},accel_{x,y,z}_{mps2|g}")
    kinds, scales = [], []
    for j, name in enumerate(header[1:], start=1):
        m = _CSV_INC.match(name) or _CSV_RATE.match(name)
        want = "xyz"[(j - 1) % 3]
        units = {"dtheta": _ANGLE_UNITS, "dvel": {"mps": 1.0}, "gyro": _RATE_UNITS, "accel": _ACCEL_UNITS}
        if m is None or m.group(2) != want or m.group(3) not in units[m.group(1)]:
            raise ImuLogError(f"{path}:{header_line}: column {j + 1} {name!r}: expected "
                              f"dtheta_{want}_{{rad|deg}}, dvel_{want}_mps, gyro_{want}_{{radps|dps}} or "
                              f"accel_{want}_{{mps2|g}}")
        kinds.append(m.group(1))
        scales.append(units[m.group(1)][m.group(3)])
    if kinds not in (["dtheta"] * 3 + ["dvel"] * 3, ["gyro"] * 3 + ["accel"] * 3):
        raise ImuLogError(f"{path}:{header_line}: columns must be three angular then three specific-force "
                          "columns, all increments (dtheta, dvel) or all rates (gyro, accel)")
    tab = _read_table(path, ",", header, True, header_line)
    tab[:, 1:] *= np.array(scales)
    if kinds[0] == "dtheta":
        imu = _increment_rows_to_samples(tab[:, 0], tab[:, 1:4], tab[:, 4:7], C)
        what = "increments (" + ", ".join(header[1:]) + ")"
    else:
        imu = _rate_rows_to_samples(tab[:, 0], tab[:, 1:4], tab[:, 4:7], C)
        what = "rates (" + ", ".join(header[1:]) + ")"
    return _finish(imu, path, axes, what, check)


def _finish(imu: ImuSamples, path: Path, axes: str, what: str, check: bool) -> ImuLog:
    if check:
        check_magnitudes(imu, str(path), what)
    d = np.diff(imu.t)
    good = d[np.isfinite(d) & (d > 0.0)]
    if good.size == 0:
        raise ImuLogError(f"{path}: no increasing time tags")
    dt0 = float(np.median(good))
    events = sanitize_imu(imu, dt0).events
    return ImuLog(imu, 1.0 / dt0, events, axes, str(path))


def read_imu_log(path, fmt: str, axes: str | None = None, *, check: bool = True) -> ImuLog:
    """Read an IMU log of format ``fmt`` (one of :data:`FORMATS`)."""
    if fmt == "kf-gins":
        return read_kf_gins(path, axes or "frd", check=check)
    if fmt == "csv":
        return read_csv(path, axes, check=check)
    raise ValueError(f"IMU format {fmt!r}: expected one of {', '.join(FORMATS)}")


# ------------------------------------------------------------------------------------ writers
def write_kf_gins(path, imu: ImuSamples, axes: str = "frd") -> None:
    """Write ``imu`` as a KF-GINS text log in ``axes`` (row k: increments over ``(t[k], t[k+1]]``
    tagged ``t[k+1]``); %.17g keeps every bit, so a read gives back the same increments."""
    C_f_b = axes_matrix(axes).T
    tab = np.column_stack([imu.t[1:], imu.dtheta_b @ C_f_b.T, imu.dvel_b @ C_f_b.T])
    _atomic_savetxt(Path(path), tab, None)


def write_csv(path, imu: ImuSamples, axes: str = "fur") -> None:
    """Write ``imu`` as micronav's increment CSV in ``axes`` (the ``# axes:`` line says which)."""
    C_f_b = axes_matrix(axes).T
    tab = np.column_stack([imu.t[1:], imu.dtheta_b @ C_f_b.T, imu.dvel_b @ C_f_b.T])
    header = f"# axes: {axes}\nt_gps_s,dtheta_x_rad,dtheta_y_rad,dtheta_z_rad,dvel_x_mps,dvel_y_mps,dvel_z_mps"
    _atomic_savetxt(Path(path), tab, header, ",")


def _atomic_savetxt(path: Path, tab: np.ndarray, header: str | None, sep: str = " ") -> None:
    """Write to a temporary file beside ``path`` and rename: an existing file is never half-written."""
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("w") as fh:
        if header:
            fh.write(header + "\n")
        np.savetxt(fh, tab, fmt="%.17g", delimiter=sep)
    tmp.replace(path)
