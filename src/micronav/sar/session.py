"""Point targets of a mapping session imaged with the true, the estimated and the
autofocused APC trajectory (docs/sar.md): the glue between a run's session records and the
radar simulation, with no file or figure (those are :mod:`micronav.sar.run`)."""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from micronav.core import earth
from micronav.sar import analysis, focus
from micronav.sar import pga as pga_mod
from micronav.sar.focus import Radar

#: Range-response margin kept around a patch in the simulated echo, resolution cells: the
#: response's sidelobes there are below -50 dB (rect window) and are left out.
ECHO_MARGIN_CELLS = 32


def session_trajectories(record) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(t, true_pos_e, true_vel_e, est_pos_e, est_vel_e)`` of a run's session record
    (:class:`micronav.pipeline.SessionRecord`), ECEF at the 200 Hz samples.

    The estimated trajectory is relative to the session start (the requirement is, see
    docs/metrics.md): its displacement in KSK, rotated to ECEF, added to the TRUE APC at
    t0, ``est_e(t) = true_e(t0) + C_ksk_e^T (R_ksk(t) - R_ksk(t0))`` (eq. S0); its error is
    then exactly the ``apc_position`` metric's error vector. The true velocity, which a
    record does not keep, is the estimated velocity minus the record's velocity error
    (``vel_ksk = V_est - C_ksk_e V_true``), exact to rounding."""
    sol = record.solution
    C = np.asarray(sol.frame.C_f_e, dtype=float)
    t = np.asarray(sol.t, dtype=float)
    true_pos = np.asarray(record.true_pos_apc_e, dtype=float)
    pos_ksk = np.asarray(sol.pos_apc_ksk_corr, dtype=float)
    vel_ksk = np.asarray(sol.vel_apc_ksk_corr, dtype=float)
    est_pos = true_pos[0] + (pos_ksk - pos_ksk[0]) @ C
    est_vel = vel_ksk @ C
    true_vel = (vel_ksk - np.asarray(record.errors.vel_ksk, dtype=float)) @ C
    return t, true_pos, true_vel, est_pos, est_vel


def parse_grid(text: str) -> tuple[int, int]:
    """``'3x3'`` -> (3, 3): targets in ground range (near .. far) x along track (early .. late)."""
    parts = str(text).lower().split("x")
    try:
        n_rg, n_az = (int(p) for p in parts)
    except ValueError:
        raise ValueError(f"--targets {text!r}: expected RANGExAZIMUTH, e.g. 3x3 or 1x1") from None
    if not (1 <= n_rg <= 9 and 1 <= n_az <= 9):
        raise ValueError(f"--targets {text!r}: each count must be 1 to 9")
    return n_rg, n_az


def target_grid(scene_e, apc_mid_e, vel_mid_e, n_rg: int, n_az: int, spacing: float):
    """Targets on the plane tangent to the (geocentric) sphere at the scene centre: offsets
    ``(i - (n - 1) / 2) spacing`` in ground range (away from the radar) and along track
    (along the flight). Returns ``(targets_e (K, 3), offsets (K, 2) ground range and along
    track, m)``, range index slow."""
    scene_e = np.asarray(scene_e, dtype=float)
    up = scene_e / np.linalg.norm(scene_e)
    los = scene_e - apc_mid_e
    g = los - (los @ up) * up
    g /= np.linalg.norm(g)
    a = np.cross(up, g)
    if a @ vel_mid_e < 0:
        a = -a
    off = [((i - (n_rg - 1) / 2) * spacing, (j - (n_az - 1) / 2) * spacing) for i in range(n_rg) for j in range(n_az)]
    off = np.array(off, dtype=float)
    return scene_e + off[:, :1] * g + off[:, 1:] * a, off


@dataclass
class TargetImage:
    """One target of a session: its position, patch geometry, the patches (``images``:
    trajectory name -> (n_az, n_rg) complex baseband image) and their analyses."""

    index: int
    offset_m: tuple[float, float]
    target_e: np.ndarray
    patch: focus.Patch
    images: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)


@dataclass
class SessionImages:
    """The point targets of one session (``session`` the run's Session) and, with
    autofocus, the scene-wide PGA correction (rad, per centred azimuth spectrum bin)."""

    session: object
    targets: list
    pga_phase: np.ndarray | None
    pixel_pulses: int
    echo_bytes: int
    seconds: float


def _aperture(t, t0, T, radar: Radar) -> tuple[float, float]:
    dur = T - t0 if radar.aperture is None else radar.aperture
    if dur > (T - t0) + 1e-9:
        raise ValueError(f"sar.aperture_s = {radar.aperture}: longer than the session ({T - t0:g} s)")
    return t0, dur


def image_targets(t, true_pos_e, true_vel_e, est_pos_e, est_vel_e, targets_e, radar: Radar, t0: float,
                  duration: float, autofocus: str | None = None, progress=None) -> tuple[list, np.ndarray | None, int, int]:
    """Simulate each target's echo from the TRUE trajectory and focus it with the true and
    the estimated one (and, with ``autofocus='pga'``, PGA of the estimated images with one
    phase error for the scene, as a processor does). Returns (TargetImage list, PGA phase or
    None, pixel-pulses back-projected, largest echo in bytes)."""
    if autofocus not in (None, "pga"):
        raise ValueError(f"--autofocus {autofocus!r}: expected 'pga'")
    tp = focus.pulse_times(t0, duration, radar.prf)
    ap_true, av_true = focus.hermite(t, true_pos_e, true_vel_e, tp)
    ap_est, _ = focus.hermite(t, est_pos_e, est_vel_e, tp)
    v_max = float(np.max(np.linalg.norm(av_true, axis=1)))
    b_dop = 2.0 * v_max / radar.antenna_length
    if radar.prf <= b_dop:
        raise ValueError(f"sar.prf_hz = {radar.prf:g}: not above the Doppler bandwidth 2 v / D = {b_dop:.0f} Hz "
                         f"(v = {v_max:.0f} m/s, sar.antenna_length_m = {radar.antenna_length:g})")
    weights = focus.azimuth_weights(tp.size, radar)
    err_max = float(np.max(np.linalg.norm(ap_est - ap_true, axis=1)))
    out, count, echo_bytes = [], 0, 0
    t_start = time.monotonic()
    for k, target in enumerate(targets_e):
        patch = focus.patch_for(target, ap_true, av_true, radar)
        half = (radar.patch_cells + ECHO_MARGIN_CELLS) * radar.range_cell + err_max
        echo = focus.simulate_echo(ap_true, target, radar, half)
        echo_bytes = max(echo_bytes, echo.nbytes)
        ti = TargetImage(k, (0.0, 0.0), np.asarray(target, dtype=float), patch)
        for name, ap in (("true", ap_true), ("estimated", ap_est)):
            ti.images[name] = focus.focus_patch(echo, ap, patch, radar, weights)
            count += patch.n_az * patch.n_rg * tp.size
        del echo
        out.append(ti)
        if progress is not None:
            progress(k + 1, len(targets_e), time.monotonic() - t_start)
    phase = None
    if autofocus == "pga":
        stack = np.concatenate([ti.images["estimated"] for ti in out], axis=1)
        res = pga_mod.pga(stack)
        phase = res.phase
        for ti in out:
            ti.images["autofocused"] = pga_mod.apply_phase(ti.images["estimated"], phase)
    for ti in out:
        for name, img in ti.images.items():
            ti.metrics[name] = analysis.point_target(img, ti.patch.d_az, ti.patch.d_rg)
    return out, phase, count, echo_bytes


def image_session(record, scn, grid: tuple[int, int] = (3, 3), autofocus: str | None = None,
                  progress: bool = False) -> SessionImages:
    """The point targets of one session record of a run of ``scn`` (see :func:`image_targets`)."""
    radar = Radar.from_config(scn.sar)
    t, tp, tv, ep, ev = session_trajectories(record)
    s = record.session
    t0, dur = _aperture(t, float(t[0]), float(t[-1]), radar)
    mid = int(np.argmin(np.abs(t - (t0 + dur / 2))))
    targets_e, off = target_grid(s.scene_e, tp[mid], tv[mid], grid[0], grid[1], scn.sar.target_spacing_m)

    def report(done, total, el):
        if progress:
            print(f"session {s.index}: target {done}/{total}  {el:5.1f} s", file=sys.stderr, flush=True)

    start = time.monotonic()
    targets, phase, count, echo_bytes = image_targets(t, tp, tv, ep, ev, targets_e, radar, t0, dur, autofocus, report)
    for ti, o in zip(targets, off):
        ti.offset_m = (float(o[0]), float(o[1]))
    return SessionImages(s, targets, phase, count, echo_bytes, time.monotonic() - start)


def target_rows(images: SessionImages, radar: Radar) -> list[dict]:
    """The flat rows of ``sar.json``'s ``targets``: one per target and trajectory."""
    w = radar.window
    rows = []
    for ti in images.targets:
        p = ti.patch
        islr_theory = analysis.theory_islr_db(w, radar.patch_cells)
        lat, lon, h = earth.ecef_to_geodetic(ti.target_e)
        for name, m in ti.metrics.items():
            row = {"session": int(images.session.index), "target": ti.index, "trajectory": name,
                   "offset_ground_range_m": ti.offset_m[0], "offset_along_track_m": ti.offset_m[1],
                   "lat_deg": math.degrees(float(lat)), "lon_deg": math.degrees(float(lon)), "h_m": float(h),
                   "slant_range_m": p.range_m,
                   "irw_azimuth_theory_m": p.irw_az_theory, "irw_range_theory_m": p.irw_rg_theory,
                   "pslr_theory_db": w.pslr_db, "islr_theory_db": islr_theory}
            row.update({k: float(v) for k, v in m.items() if not k.startswith("_")})
            ref = ti.metrics["true"]
            row["irw_azimuth_broadening"] = float(m["irw_azimuth_m"] / ref["irw_azimuth_m"] - 1.0)
            row["pslr_azimuth_change_db"] = float(m["pslr_azimuth_db"] - ref["pslr_azimuth_db"])
            row["islr_azimuth_change_db"] = float(m["islr_azimuth_db"] - ref["islr_azimuth_db"])
            rows.append(row)
    return rows
