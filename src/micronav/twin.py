"""``micronav gnss twin OBS NAV --out DIR``: the simulator's twin of a real static recording and
the SPP and TDCP statistics of both (issue 10, item 4; docs/world.md, "The simulator against
real stations").

Orchestration: the twin comes from the truth side (:func:`micronav.simulation.gnss_twin.simulate_twin`),
both files go through the same GNSS processing (:func:`micronav.gnss.spp.solve_spp`,
:func:`micronav.gnss.tdcp.solve_tdcp`, GPS L1, broadcast, mask 15 deg). Written to DIR:
``twin_obs.rnx`` (RINEX 3.04), ``twin_nav.rnx`` (the broadcast records the twin flew, RINEX
3.04) and ``twin_stats.json``: per file (``real``, ``twin``) and quantity the per-axis (east,
north, up) mean and RMS over the epochs flagged 'ok': the SPP position error against the
header position (m) and the TDCP velocity (m/s, truly zero), and the ratio twin / real of the
RMS.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

import numpy as np

from micronav.core.earth import C_n_e, ecef_to_geodetic
from micronav.core.units import DEG
from micronav.gnss.rinex import read_nav, read_obs
from micronav.gnss.rinex_writer import ObsHeader, write_nav, write_obs
from micronav.gnss.spp import solve_spp
from micronav.gnss.tdcp import enu_statistics, solve_tdcp
from micronav.simulation.gnss_twin import simulate_twin

__all__ = ["run_twin", "statistics", "format_table"]

MASK_DEG = 15.0


def statistics(obs, nav) -> dict:
    """SPP and TDCP per-axis (east, north, up) mean and RMS over the 'ok' epochs of ``obs``."""
    ref = np.asarray(obs.approx_pos_e, dtype=float)
    spp = solve_spp(obs, nav, MASK_DEG * DEG)
    ok = spp.flag == "ok"
    lat, lon, _ = ecef_to_geodetic(ref)
    nue = (spp.pos_e[ok] - ref) @ C_n_e(lat, lon).T
    enu = nue[:, [2, 0, 1]]
    td = solve_tdcp(obs, nav, MASK_DEG * DEG, spp=spp)
    st = enu_statistics(td)
    return {
        "spp_position_error_m": {"n": int(ok.sum()), "mean": enu.mean(axis=0).tolist(),
                                 "rms": np.sqrt(np.mean(enu**2, axis=0)).tolist()},
        "tdcp_velocity_mps": {"n": st["n"], "mean": np.asarray(st["mean_mps"]).tolist(),
                              "rms": np.asarray(st["rms_mps"]).tolist()},
    }


def format_table(stats: dict, name: str = "") -> str:
    """The per-axis table of :func:`run_twin`'s statistics (mm/s for TDCP, m for SPP)."""
    lines = [f"{name}: per axis east / north / up, mean and RMS over the 'ok' epochs" if name else
             "per axis east / north / up, mean and RMS over the 'ok' epochs"]
    for q, unit, scale in (("spp_position_error_m", "m", 1.0), ("tdcp_velocity_mps", "mm/s", 1e3)):
        for f in ("real", "twin"):
            s = stats[f][q]
            lines.append(f"  {q.split('_')[0].upper():<4} {f:<4} mean " + " ".join(f"{scale * x:7.3f}" for x in s["mean"])
                         + f"  RMS " + " ".join(f"{scale * x:7.3f}" for x in s["rms"]) + f" {unit} (n={s['n']})")
        r = stats["ratio_rms_twin_over_real"][q]
        lines.append(f"  {q.split('_')[0].upper():<4} RMS ratio twin/real " + " ".join(f"{x:6.2f}" for x in r))
    return "\n".join(lines)


def run_twin(obs_path, nav_path, out_dir, seed: int = 0, force: bool = False,
             world_scenario: str | None = None) -> tuple[dict, Path]:
    """Simulate the twin of the recording ``obs_path`` (with ``nav_path``), write it and its
    statistics to ``out_dir`` (a new directory, written under a temporary name and renamed).
    ``world_scenario``: a scenario whose ``[world]`` GNSS sources the twin takes (e.g.
    ``paper-1h-hard``: the daytime ionosphere, the troposphere, the satellite clocks), drawn
    for run ``seed``; None: the receiver's default sources only."""
    out = Path(out_dir)
    if out.exists() and not force:
        raise FileExistsError(f"output directory {out} exists; choose another --out or pass --force")
    obs, nav = read_obs(obs_path), read_nav(nav_path)
    hard = None
    if world_scenario is not None:
        from micronav import scenario, world

        lat, lon, _ = ecef_to_geodetic(np.asarray(obs.approx_pos_e, dtype=float)[None, :])
        hard = world.gnss_hard_world(scenario.load(world_scenario), (float(lat[0]), float(lon[0])), seed)
    grid = simulate_twin(obs, nav, np.random.default_rng(seed), hard=hard)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        hdr = ObsHeader(marker_name=f"{obs.marker_name or 'STATION'} TWIN"[:60], marker_type="GEODETIC",
                        approx_pos_e=tuple(float(x) for x in obs.approx_pos_e),
                        antenna_delta_hen=tuple(float(x) for x in obs.antenna_delta_hen),
                        comments=(f"micronav's twin of {Path(obs_path).name}, seed {seed}",
                                  "L2 is the simulator's L2C-like signal written under the real file's codes"))
        write_obs(tmp / "twin_obs.rnx", grid, hdr)
        eph = nav.ephemeris
        write_nav(tmp / "twin_nav.rnx", eph, nav.iono_alpha, nav.iono_beta, nav.leap_seconds)
        twin_obs = read_obs(tmp / "twin_obs.rnx")
        stats = {"real": statistics(obs, nav), "twin": statistics(twin_obs, nav)}
        stats["ratio_rms_twin_over_real"] = {
            q: (np.asarray(stats["twin"][q]["rms"]) / np.asarray(stats["real"][q]["rms"])).tolist()
            for q in ("spp_position_error_m", "tdcp_velocity_mps")}
        stats["files"] = {"real_obs": str(obs_path), "nav": str(nav_path), "seed": seed, "mask_deg": MASK_DEG,
                          "world_scenario": world_scenario}
        (tmp / "twin_stats.json").write_text(json.dumps(stats, indent=2) + "\n")
        if out.exists():
            shutil.rmtree(out)
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return stats, out
