"""Session metrics against the SAR requirements (docs/model.md §1, R1–R5); defined in docs/metrics.md.

All errors are *estimated minus true*, in the axes of the estimated session frame KSK
(the frame the output is given in; the truth is rotated into it exactly).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from micronav.core.rotations import small_angle_error
from micronav.core.units import DEG
from micronav.evaluation import _metrics_kernels as _mk

#: The requirements of docs/model.md §1 (R1–R5): (name, limit, unit of the limit, SI factor).
REQUIREMENTS = (
    ("apc_position", 0.016, "m"),
    ("apc_position_los", 0.016, "m"),
    ("velocity", 7.3e-4, "m/s"),
    ("acceleration", 1.3e-4, "m/s^2"),
    ("attitude", 0.1 * DEG, "rad"),
    ("velocity_sar", 7.3e-4, "m/s"),
    ("acceleration_sar", 1.3e-4, "m/s^2"),
)


@dataclass(frozen=True)
class SessionErrors:
    """Error time series of one session at the 200 Hz samples ``t`` (N+1,), s from t0.

    ``apc_pos_ksk`` (N+1, 3) APC displacement error since t0, m; ``apc_pos_los`` (N+1,) its
    component along the true line of sight; ``vel_ksk`` (N+1, 3) APC velocity error, m/s;
    ``acc_ksk`` (N+1, 3) APC acceleration error, m/s^2; ``att_ksk`` (N+1, 3) attitude error
    (C_hat = (I - [phi x]) C), rad.
    """

    t: np.ndarray
    apc_pos_ksk: np.ndarray
    apc_pos_los: np.ndarray
    vel_ksk: np.ndarray
    acc_ksk: np.ndarray
    att_ksk: np.ndarray

    @cached_property
    def sar_band(self) -> tuple[float, float, float]:
        """``(v, a, residual)``: the LOS displacement error fitted over the session by
        ``v t + a t^2 / 2`` (least squares; it is zero at t0 by definition), v in m/s and a in
        m/s^2, and the largest |residual| after the fit, m (docs/metrics.md, "the SAR band").

        The linear term of the LOS phase error shifts the image in azimuth, the quadratic one
        defocuses it; what is left is the residual phase error. Unlike the full-bandwidth
        ``velocity`` and ``acceleration`` rows, these see the sensor noise only through its
        effect over the aperture, which is what the requirements lambda/(4T) and
        lambda/(2T^2) are about."""
        t = self.t
        d = self.apc_pos_los
        A = np.column_stack([t, 0.5 * t * t])
        coef, *_ = np.linalg.lstsq(A, d, rcond=None)
        resid = d - A @ coef
        return float(coef[0]), float(coef[1]), float(np.max(np.abs(resid)))

    def worst(self) -> dict[str, float]:
        """Max |error| over the session and the axes, per requirement name (the SAR-band
        rows: the session's |fitted term|)."""
        v, a, _ = self.sar_band
        return {
            "apc_position": float(np.max(np.abs(self.apc_pos_ksk))),
            "apc_position_los": float(np.max(np.abs(self.apc_pos_los))),
            "velocity": float(np.max(np.abs(self.vel_ksk))),
            "acceleration": float(np.max(np.abs(self.acc_ksk))),
            "attitude": float(np.max(np.abs(self.att_ksk))),
            "velocity_sar": abs(v),
            "acceleration_sar": abs(a),
        }


def session_errors(t, C_ksk_e, pos_apc_ksk, vel_apc_ksk, C_ksk_b, true_pos_apc_e, true_vel_apc_e,
                   true_C_e_b, scene_e) -> SessionErrors:
    """Errors of one session's APC solution against the truth (docs/metrics.md).

    A numba kernel (:mod:`._metrics_kernels`); its numpy oracle is in
    tests/reference/evaluation.py."""
    t = np.asarray(t, dtype=float)
    c = np.ascontiguousarray
    arrs = [c(x, dtype=float) for x in (C_ksk_e, pos_apc_ksk, vel_apc_ksk, C_ksk_b, true_pos_apc_e, true_vel_apc_e,
                                        true_C_e_b, scene_e)]
    C, pos, vel, Cb, tpos, tvel, tC, scene = arrs
    n = t.shape[0]
    if t.ndim != 1 or n < 2:
        raise ValueError(f"t must be 1-D with at least 2 samples, got shape {t.shape}")
    if C.shape != (3, 3) or scene.shape != (3,):
        raise ValueError(f"C_ksk_e must be (3, 3) and scene_e (3,), got {C.shape} and {scene.shape}")
    bad = [name for name, x, want in (("pos_apc_ksk", pos, (n, 3)), ("vel_apc_ksk", vel, (n, 3)),
                                      ("C_ksk_b", Cb, (n, 3, 3)), ("true_pos_apc_e", tpos, (n, 3)),
                                      ("true_vel_apc_e", tvel, (n, 3)), ("true_C_e_b", tC, (n, 3, 3)))
           if x.shape != want]
    if bad:
        raise ValueError(f"{', '.join(bad)}: expected one row per sample of t ({n}) of shape (3,) or (3, 3)")
    dpos, dvel, dacc = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    dpos_los = np.empty(n)
    C_true = np.empty((n, 3, 3))
    _mk.session_errors(c(t), C, pos, vel, tpos, tvel, tC, scene, dpos, dpos_los, dvel, dacc, C_true)
    att = small_angle_error(Cb, C_true)
    return SessionErrors(t - t[0], dpos, dpos_los, dvel, dacc, att)


def requirement_table(per_session: list[SessionErrors]) -> list[dict]:
    """The requirements table: value = worst over sessions, axes and time; also the ensemble
    RMS over sessions (max over time and axes) as ``rms``."""
    rows = []
    for name, limit, unit in REQUIREMENTS:
        worst = max(s.worst()[name] for s in per_session) if per_session else float("nan")
        if name in ("velocity_sar", "acceleration_sar"):  # one number per session: RMS over sessions
            j = 0 if name == "velocity_sar" else 1
            vals = np.array([s.sar_band[j] for s in per_session])
            rms = float(np.sqrt(np.mean(vals**2))) if vals.size else float("nan")
            rows.append({"name": name, "limit": limit, "value": worst, "rms": rms, "unit": unit,
                         "met": bool(worst <= limit)})
            continue
        series = {
            "apc_position": [s.apc_pos_ksk for s in per_session],
            "apc_position_los": [s.apc_pos_los[:, None] for s in per_session],
            "velocity": [s.vel_ksk for s in per_session],
            "acceleration": [s.acc_ksk for s in per_session],
            "attitude": [s.att_ksk for s in per_session],
        }[name]
        n = min(len(x) for x in series) if series else 0
        rms = float(np.sqrt(np.mean(np.stack([x[:n] for x in series]) ** 2, axis=0)).max()) if n else float("nan")
        rows.append({"name": name, "limit": limit, "value": worst, "rms": rms, "unit": unit,
                     "met": bool(worst <= limit)})
    return rows


def format_table(rows: list[dict]) -> str:
    """A plain-text requirements table in engineering units (mm, mm/s, deg)."""
    show = {"m": (1e3, "mm"), "m/s": (1e3, "mm/s"), "m/s^2": (1e3, "mm/s^2"), "rad": (1 / DEG, "deg")}
    out = [f"{'requirement':<18}{'limit':>12}{'worst':>12}{'RMS':>12}  {'unit':<7}{'met':>5}"]
    for r in rows:
        f, u = show[r["unit"]]
        out.append(f"{r['name']:<18}{r['limit'] * f:>12.4g}{r['value'] * f:>12.4g}{r['rms'] * f:>12.4g}  "
                   f"{u:<7}{'yes' if r['met'] else 'NO':>5}")
    return "\n".join(out)
