"""The files of ``micronav process`` (docs/real-data.md, "Outputs"): ``trajectory.nc`` and
``trajectory.csv`` (the main filter's solution at the IMU rate or a chosen rate, with its
1-sigma), ``apc_sessions.nc`` and ``apc_sessions.csv`` (per session the corrected APC
trajectory in KSK and ECEF with its 1-sigma), ``summary.json`` and the plots that need no
truth (``gnss.png``: innovations with their bounds, satellites used, FDE actions and receiver
modes; ``sigma.png``: the filter's 1-sigma). Everything is written into a temporary directory
beside ``out_dir`` that is renamed when complete: an existing directory is replaced only with
``force`` and only after the new one is whole.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from micronav.core import earth
from micronav.core.rotations import C_b_n_to_euler, rotvec_to_dcm
from micronav.core.units import DEG
from micronav.estimation.main_filter import LAYOUT as MF

__all__ = ["check_out_dir", "write_all", "interpolate_solution", "fixed_point_csv", "TRAJECTORY_COLUMNS"]

#: trajectory.csv: (column, decimals)
TRAJECTORY_COLUMNS = (
    ("t_gps_s", 6), ("x_ecef_m", 4), ("y_ecef_m", 4), ("z_ecef_m", 4),
    ("vx_ecef_mps", 6), ("vy_ecef_mps", 6), ("vz_ecef_mps", 6),
    ("lat_deg", 10), ("lon_deg", 10), ("h_m", 4),
    ("v_north_mps", 6), ("v_up_mps", 6), ("v_east_mps", 6),
    ("psi_deg", 7), ("theta_deg", 7), ("gamma_deg", 7),
    ("sigma_x_ecef_m", 5), ("sigma_y_ecef_m", 5), ("sigma_z_ecef_m", 5),
    ("sigma_vx_ecef_mps", 7), ("sigma_vy_ecef_mps", 7), ("sigma_vz_ecef_mps", 7),
    ("sigma_att_x_ecef_deg", 7), ("sigma_att_y_ecef_deg", 7), ("sigma_att_z_ecef_deg", 7),
)

#: apc_sessions.csv: (column, decimals)
SESSION_COLUMNS = (
    ("session", 0), ("t_gps_s", 6),
    ("x_apc_ksk_m", 6), ("y_apc_ksk_m", 6), ("z_apc_ksk_m", 6),
    ("vx_apc_ksk_mps", 7), ("vy_apc_ksk_mps", 7), ("vz_apc_ksk_mps", 7),
    ("x_apc_ecef_m", 5), ("y_apc_ecef_m", 5), ("z_apc_ecef_m", 5),
    ("vx_apc_ecef_mps", 7), ("vy_apc_ecef_mps", 7), ("vz_apc_ecef_mps", 7),
    ("sigma_x_apc_ksk_m", 6), ("sigma_y_apc_ksk_m", 6), ("sigma_z_apc_ksk_m", 6),
    ("sigma_vx_apc_ksk_mps", 7), ("sigma_vy_apc_ksk_mps", 7), ("sigma_vz_apc_ksk_mps", 7),
)


def check_out_dir(out_dir: Path, force: bool) -> None:
    """Refuse an existing ``out_dir`` unless ``force`` (before any work is done)."""
    if out_dir.exists() and not force:
        raise FileExistsError(f"{out_dir} exists; give --force to replace it")


# ---------------------------------------------------------------------------------- the solution
def interpolate_solution(t_nodes, pos_e, vel_e, C_e_b, t_out):
    """The filter's node solution at ``t_out`` (inside the nodes): position by the cubic
    Hermite of the node positions and velocities, velocity linearly, attitude along the
    rotation between the nodes (``C_j exp(s log(C_j^T C_j+1))``)."""
    t_nodes = np.asarray(t_nodes, dtype=float)
    t_out = np.asarray(t_out, dtype=float)
    K = len(t_nodes)
    if K < 2:
        n = len(t_out)
        return (np.broadcast_to(pos_e[0], (n, 3)).copy(), np.broadcast_to(vel_e[0], (n, 3)).copy(),
                np.broadcast_to(C_e_b[0], (n, 3, 3)).copy())
    j = np.clip(np.searchsorted(t_nodes, t_out, side="right") - 1, 0, K - 2)
    h = t_nodes[j + 1] - t_nodes[j]
    s = np.clip((t_out - t_nodes[j]) / h, 0.0, 1.0)[:, None]
    p0, p1, v0, v1 = pos_e[j], pos_e[j + 1], vel_e[j], vel_e[j + 1]
    s2, s3 = s * s, s * s * s
    hh = h[:, None]
    pos = (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * hh * v0 + (-2 * s3 + 3 * s2) * p1 + (s3 - s2) * hh * v1
    vel = (1 - s) * v0 + s * v1
    rot_seg = _log_rotation(np.einsum("kji,kjl->kil", C_e_b[:-1], C_e_b[1:]))  # log(C_j^T C_j+1), per segment
    C = np.einsum("kij,kjl->kil", C_e_b[j], rotvec_to_dcm(rot_seg[j] * s))
    return pos, vel, C


def _log_rotation(R):
    """Rotation vectors (K, 3) of rotations ``R`` (K, 3, 3) below pi: ``theta / (2 sin theta)
    vee(R - R^T)`` with ``theta = atan2(|vee(R - R^T)| / 2, (tr R - 1) / 2)`` (a fifth of the
    cost of the general :func:`~micronav.core.rotations.dcm_to_rotvec` on the 360 000 node
    pairs of an hour; equal to it for these small angles, tests/test_process.py)."""
    v = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1)
    s2 = np.linalg.norm(v, axis=1)  # 2 sin theta
    theta = np.arctan2(0.5 * s2, 0.5 * (np.trace(R, axis1=1, axis2=2) - 1.0))
    f = np.where(s2 > 1e-12, theta / np.where(s2 > 1e-12, s2, 1.0), 0.5)
    return v * f[:, None]


def _trajectory_table(res, rate_hz):
    """(columns dict name -> (n,) array, gps week) of the trajectory at the output times."""
    r = res.filter
    inp = res.inputs
    t_imu = np.asarray(inp.imu.t, dtype=float)
    if rate_hz is None:
        t_out = t_imu
    else:
        if not rate_hz > 0:
            raise ValueError(f"--rate {rate_hz!r}: expected a positive rate in Hz")
        step = 1.0 / rate_hz
        t_out = np.arange(np.ceil(r.t[0] / step) * step, r.t[-1] + 1e-9, step)
    t_out = t_out[(t_out >= r.t[0] - 1e-9) & (t_out <= r.t[-1] + 1e-9)]
    pos, vel, C_e_b = interpolate_solution(r.t, r.pos_e, r.vel_e, r.C_e_b, t_out)
    lat, lon, h = earth.ecef_to_geodetic(pos)
    C_n_e = earth.C_n_e(lat, lon)
    vel_n = np.einsum("kij,kj->ki", C_n_e, vel)
    C_n_b = np.einsum("kij,kjl->kil", C_n_e, C_e_b)
    psi, theta, gamma = C_b_n_to_euler(np.swapaxes(C_n_b, 1, 2))
    sig = np.column_stack([np.interp(t_out, r.epoch_t, r.sigma[:, i]) for i in range(9)]) if len(r.epoch_t) else \
        np.full((len(t_out), 9), np.nan)
    cols = {"t_gps_s": t_out - inp.imu_time_offset_s}
    for i, a in enumerate("xyz"):
        cols[f"{a}_ecef_m"] = pos[:, i]
    for i, a in enumerate("xyz"):
        cols[f"v{a}_ecef_mps"] = vel[:, i]
    cols.update({"lat_deg": lat / DEG, "lon_deg": lon / DEG, "h_m": h, "v_north_mps": vel_n[:, 0],
                 "v_up_mps": vel_n[:, 1], "v_east_mps": vel_n[:, 2], "psi_deg": psi / DEG, "theta_deg": theta / DEG,
                 "gamma_deg": gamma / DEG})
    for i, a in enumerate("xyz"):
        cols[f"sigma_{a}_ecef_m"] = sig[:, MF.pos.start + i]
    for i, a in enumerate("xyz"):
        cols[f"sigma_v{a}_ecef_mps"] = sig[:, MF.vel.start + i]
    for i, a in enumerate("xyz"):
        cols[f"sigma_att_{a}_ecef_deg"] = sig[:, MF.att.start + i] / DEG
    return cols, C_e_b


# ---------------------------------------------------------------------------------- CSV
def fixed_point_csv(path: Path, header_lines: list[str], names: list[str], columns: list[np.ndarray],
                    decimals: list[int], chunk: int = 50_000) -> None:
    """Write ``columns`` as CSV with ``decimals`` fixed decimals each (NaN: an empty field).

    Written by hand because ``numpy.savetxt`` takes ~19 s for the 720 000 rows of an hour at
    200 Hz (25 columns) and pandas' writer twice that: the rows are formed as bytes by a
    numba kernel (:func:`micronav.io._fixed_csv.format_rows`: the digits of the rounded,
    scaled integers), a chunk of rows at a time, ~0.1 us a field. Values must satisfy
    ``|x| 10^decimals < 9e18``."""
    from micronav.io._fixed_csv import format_rows

    n = len(columns[0]) if columns else 0
    with open(path, "wb") as fh:
        for line in header_lines:
            fh.write(("# " + line + "\n").encode())
        fh.write((",".join(names) + "\n").encode())
        for a in range(0, n, chunk):
            b = min(n, a + chunk)
            fh.write(format_rows([col[a:b] for col in columns], decimals))


# ---------------------------------------------------------------------------------- netCDF
def _write_netcdf(path: Path, dims: dict, variables: dict, attrs: dict) -> None:
    """netCDF-4 via the netCDF4 library (as io.results does): ``variables`` name -> (dims,
    array, attrs)."""
    import netCDF4

    with netCDF4.Dataset(path, "w", format="NETCDF4") as ds:
        for k, v in attrs.items():
            ds.setncattr(k, v)
        for name, size in dims.items():
            ds.createDimension(name, size)
        for name, (vd, arr, va) in variables.items():
            arr = np.asarray(arr)
            if arr.dtype.kind in "US":
                var = ds.createVariable(name, str, vd)
                var[:] = arr.astype(object)
            else:
                var = ds.createVariable(name, arr.dtype, vd)
                var[:] = arr
            for k, val in va.items():
                var.setncattr(k, val)


def _trajectory_files(res, tmp: Path, rate_hz) -> dict:
    cols, C_e_b = _trajectory_table(res, rate_hz)
    week = res.inputs.week0
    names = [c for c, _ in TRAJECTORY_COLUMNS]
    header = ["micronav process: main-filter trajectory of the IMU point, ECEF (WGS-84) and geodetic",
              f"gps_week: {week}", "t_gps_s: seconds of that GPS week, the IMU log's time scale",
              "velocity Earth-relative; psi, theta, gamma the paper's angles (docs/model.md (M-1)), NUE frame",
              "sigma_*: the filter's 1-sigma at the GNSS epochs, linear between them; attitude sigma about ECEF axes"]
    fixed_point_csv(tmp / "trajectory.csv", header, names, [cols[c] for c in names], [d for _, d in TRAJECTORY_COLUMNS])
    n = len(cols["t_gps_s"])
    units = {"_m": "m", "_mps": "m/s", "_deg": "deg", "_s": "s"}
    variables = {}
    for c in names:
        u = next((v for k, v in units.items() if c.endswith(k)), "1")
        variables[c] = (("time",), cols[c], {"units": u})
    variables["C_e_b"] = (("time", "row", "col"), C_e_b, {"units": "1", "long_name": "body (fur) to ECEF DCM"})
    _write_netcdf(tmp / "trajectory.nc", {"time": n, "row": 3, "col": 3}, variables,
                  {"gps_week": int(week), "title": "micronav process: main-filter trajectory",
                   "conventions": "docs/conventions.md; docs/real-data.md"})
    return {"rows": n}


def _session_files(res, tmp: Path) -> dict:
    rows = {c: [] for c, _ in SESSION_COLUMNS}
    off = res.inputs.imu_time_offset_s
    origins, C_ksk_e, used, index = [], [], [], []
    for s in res.sessions:
        sol = s.solution
        n = len(sol.t)
        pos_e = sol.frame.to_e(sol.pos_apc_ksk_corr)
        vel_e = sol.frame.vec_to_e(sol.vel_apc_ksk_corr)
        rows["session"].append(np.full(n, s.index, dtype=float))
        rows["t_gps_s"].append(sol.t - off)
        for i, a in enumerate("xyz"):
            rows[f"{a}_apc_ksk_m"].append(sol.pos_apc_ksk_corr[:, i])
            rows[f"v{a}_apc_ksk_mps"].append(sol.vel_apc_ksk_corr[:, i])
            rows[f"{a}_apc_ecef_m"].append(pos_e[:, i])
            rows[f"v{a}_apc_ecef_mps"].append(vel_e[:, i])
            rows[f"sigma_{a}_apc_ksk_m"].append(s.sigma_pos_ksk[:, i])
            rows[f"sigma_v{a}_apc_ksk_mps"].append(s.sigma_vel_ksk[:, i])
        origins.append(sol.frame.origin_e)
        C_ksk_e.append(sol.frame.C_f_e)
        used.append(int(s.radar_used))
        index.append(s.index)
    cols = {k: np.concatenate(v) for k, v in rows.items()}
    names = [c for c, _ in SESSION_COLUMNS]
    header = ["micronav process: corrected APC trajectory per session (docs/real-data.md)",
              f"gps_week: {res.inputs.week0}",
              "KSK: north, up, east at the IMU point at the session start (origin and axes in apc_sessions.nc)"]
    fixed_point_csv(tmp / "apc_sessions.csv", header, names, [cols[c] for c in names], [d for _, d in SESSION_COLUMNS])
    # netCDF: (session, time) padded with NaN to the longest session
    S = len(res.sessions)
    T = max(len(s.solution.t) for s in res.sessions)
    pad = lambda f, shape=(): np.stack([np.pad(np.asarray(f(s), dtype=float),  # noqa: E731
                                               [(0, T - len(s.solution.t))] + [(0, 0)] * len(shape),
                                               constant_values=np.nan) for s in res.sessions])
    ax = ("session", "time", "axis")
    variables = {
        "t_gps_s": (("session", "time"), pad(lambda s: s.solution.t - off), {"units": "s"}),
        "apc_pos_ksk": (ax, pad(lambda s: s.solution.pos_apc_ksk_corr, (3,)),
                        {"units": "m", "frame": "KSK (north, up, east at the IMU point at t0)"}),
        "apc_vel_ksk": (ax, pad(lambda s: s.solution.vel_apc_ksk_corr, (3,)), {"units": "m/s", "frame": "KSK"}),
        "apc_pos_ecef": (ax, pad(lambda s: s.solution.frame.to_e(s.solution.pos_apc_ksk_corr), (3,)), {"units": "m"}),
        "apc_vel_ecef": (ax, pad(lambda s: s.solution.frame.vec_to_e(s.solution.vel_apc_ksk_corr), (3,)),
                         {"units": "m/s"}),
        "sigma_apc_pos_ksk": (ax, pad(lambda s: s.sigma_pos_ksk, (3,)), {"units": "m"}),
        "sigma_apc_vel_ksk": (ax, pad(lambda s: s.sigma_vel_ksk, (3,)), {"units": "m/s"}),
        "C_ksk_b": (("session", "time", "row", "col"), pad(lambda s: s.solution.C_ksk_b_corr, (3, 3)), {"units": "1"}),
        "ksk_origin_ecef": (("session", "axis"), np.stack(origins), {"units": "m"}),
        "C_ksk_e": (("session", "row", "col"), np.stack(C_ksk_e), {"units": "1"}),
        "radar_used": (("session",), np.array(used, dtype=np.int64), {}),
        "session": (("session",), np.array(index, dtype=np.int64), {}),
    }
    _write_netcdf(tmp / "apc_sessions.nc", {"session": S, "time": T, "axis": 3, "row": 3, "col": 3}, variables,
                  {"gps_week": int(res.inputs.week0), "title": "micronav process: APC trajectory per session"})
    return {"sessions": S}


# ---------------------------------------------------------------------------------- summary, plots
def _summary(res, extra: dict) -> dict:
    r = res.filter
    inp = res.inputs
    ev = r.events.kinds() if hasattr(r.events, "kinds") else {}
    modes, counts = np.unique(inp.gnss.mode, return_counts=True)
    last = {"pos_ecef_m": r.pos_e[-1].tolist(), "vel_ecef_mps": r.vel_e[-1].tolist()}
    return {
        "gps_week": int(inp.week0),
        "imu": {"increments": int(len(inp.imu)), "rate_hz": inp.imu_rate_hz, "faults_reported": len(inp.imu_events)},
        "gnss": {"epochs": int(len(inp.gnss.t)), "channels": int(inp.gnss.prn.shape[1]),
                 "epochs_per_mode": {str(int(m)): int(c) for m, c in zip(modes, counts)}},
        "spp": inp.spp,
        "alignment": inp.alignment,
        "main_filter": {"duration_s": float(r.t[-1] - r.t[0]), "pseudoranges_used": int(r.pr_used.sum()),
                        "rates_used": int(r.prr_used.sum()), "rejected": int(r.rejected_total),
                        "excluded_by_fde": int(np.sum(r.pr_excluded)), "rates_discarded": int(np.sum(r.prr_discarded)),
                        "events": ev, "final": last},
        "sessions": [{"session": s.index, "radar_used": s.radar_used} for s in res.sessions],
        "timings_s": res.timings_s,
        **extra,
    }


def _plots(res, tmp: Path) -> None:
    from micronav.evaluation import plots

    plt = plots.pyplot()
    r = res.filter
    g = res.inputs.gnss
    off = res.inputs.imu_time_offset_s
    te = r.epoch_t - r.t[0]
    fig, axs = plt.subplots(4, 1, figsize=(11, 11), sharex=True)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.05, top=0.96, hspace=0.2)
    # at most ~4000 epochs drawn per series (a 10 Hz hour has 36 000): every n-th, and every
    # epoch whose innovation leaves the 3-sigma band
    n = max(1, len(te) // 4000)
    keep = np.zeros(len(te), dtype=bool)
    keep[::n] = True
    ax = axs[0]
    if r.pr_z.size:
        for c in range(r.pr_z.shape[1]):
            z = r.pr_z[:, c]
            k = keep | (np.abs(np.nan_to_num(z)) > 3)
            ax.plot(te[k], z[k], ".", ms=2)
    ax.axhline(3, color="k", lw=0.8, ls="--")
    ax.axhline(-3, color="k", lw=0.8, ls="--", label="±3σ (innovation's own)")
    ax.set_ylabel("pseudorange innovation / σ")
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title(f"main filter on recorded data (start {r.t[0] - off:.1f} s of GPS week {res.inputs.week0})",
                 fontsize=9)
    ax = axs[1]
    dof = np.maximum(r.nis_dof, 1)
    ax.semilogy(te[keep], np.maximum(r.nis / dof, 1e-6)[keep], ".", ms=2, label="NIS / dof")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_ylabel("NIS / dof")
    ax.legend(fontsize=7, loc="upper right")
    ax = axs[2]
    ax.step(te, r.pr_used, where="post", label="pseudoranges used")
    ax.step(te, r.prr_used, where="post", label="rates used")
    ax.step(g.t - r.t[0], (g.prn >= 0).sum(axis=1), where="post", color="0.6", lw=0.8, label="satellites tracked")
    ax.set_ylabel("count")
    ax.legend(fontsize=7, loc="lower right")
    ax = axs[3]
    ax.plot(te, r.pr_excluded, "v", ms=3, label="pseudoranges excluded (FDE)")
    ax.plot(te, r.pr_rejected, "x", ms=3, label="pseudoranges gated")
    ax.plot(te, r.prr_discarded, "o", ms=2, mfc="none", label="rates discarded (slips)")
    ax.step(g.t - r.t[0], g.mode, where="post", color="k", lw=0.8, label="receiver mode (0 full, 1 code, 2 none)")
    ax.set_ylabel("FDE actions / mode")
    ax.set_xlabel("time since the start, s")
    ax.legend(fontsize=7, loc="upper right")
    fig.savefig(tmp / "gnss.png", dpi=90)
    plt.close(fig)
    fig, axs = plt.subplots(3, 1, figsize=(11, 8), sharex=True)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.07, top=0.96, hspace=0.15)
    for ax, blk, sc, label in ((axs[0], MF.pos, 1.0, "position σ, m"), (axs[1], MF.vel, 1.0, "velocity σ, m/s"),
                               (axs[2], MF.att, 1 / DEG, "attitude σ, deg")):
        for i, a in enumerate(("x", "y", "z")):
            ax.semilogy(te, r.sigma[:, blk.start + i] * sc, lw=0.8, label=f"ECEF {a}")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    axs[-1].set_xlabel("time since the start, s")
    fig.savefig(tmp / "sigma.png", dpi=90)
    plt.close(fig)


def write_all(res, out_dir: Path, rate_hz=None, force: bool = False, plots: bool = True) -> None:
    """Every file of the run into ``out_dir`` (module docstring)."""
    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", suffix=".tmp", dir=out_dir.parent))
    try:
        extra = {"trajectory": _trajectory_files(res, tmp, rate_hz)}
        if res.sessions:
            extra["apc_sessions"] = _session_files(res, tmp)
        if plots:
            _plots(res, tmp)
        (tmp / "summary.json").write_text(json.dumps(_summary(res, extra), indent=2, default=float) + "\n")
        if out_dir.exists():
            if not force:
                raise FileExistsError(f"{out_dir} exists; give --force to replace it")
            old = out_dir.with_name(f".{out_dir.name}.old")
            if old.exists():
                shutil.rmtree(old)
            os.replace(out_dir, old)
            os.replace(tmp, out_dir)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
