"""The figures of docs/real-data.md, "Multi-GNSS through the whole filter" (issue 13 item 3):
CORS SLAC's real mixed RINEX (tests/data/gnss/slac) with a static IMU log synthesised at the
monument (scripts/static_imu_log.py: the IMU is the only simulated part) through
``micronav process``'s main filter (:func:`micronav.processing.run.prepare` and
``run_filter``), GPS L1 against the multi-GNSS ionosphere-free observations, broadcast against
precise products; errors against the UNAVCO monument per axis after the alignment.

    .venv/bin/python scripts/real_data_multi.py [--align 300]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import static_imu_log  # noqa: E402

from micronav.core import earth  # noqa: E402
from micronav.core.units import DEG  # noqa: E402
from micronav.gnss import rinex  # noqa: E402
from micronav.io.imu_log import write_kf_gins  # noqa: E402
from micronav.processing import run  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
D = ROOT / "tests/data/gnss/slac"
OBS, NAV = D / "slac1180_1900-2000.21o", D / "brdc1180.21n"
SP3, CLK = D / "COD0MGXFIN_20211180000_01D_05M_ORB.SP3", D / "COD0MGXFIN_20211180000_01D_30S_CLK.CLK"
#: the UNAVCO monument of the file's comments plus the 0.008 m antenna height (docs/real-data.md)
MONUMENT_GEO = (37.416517 * DEG, -122.204262 * DEG, 63.6962 + 0.008)
#: the clock file begins at 19:30:00; the first epoch whose transmissions it covers is 19:30:30
T0_SOW = 3 * 86400.0 + 19.5 * 3600.0 + 30.0
#: (label, [gnss] systems, iono_free, precise products)
RUNS = (
    ("GPS L1 C/A, broadcast", "G", False, False),
    ("GPS L1 C/A, precise", "G", False, True),
    ("GPS L1/L2 ionosphere-free, broadcast", "G", True, False),
    ("GPS L1/L2 ionosphere-free, precise", "G", True, True),
    ("GPS + GLONASS + Galileo L1, precise", "GRE", False, True),
    ("GPS + GLONASS + Galileo ionosphere-free, precise", "GRE", True, True),
)


def gnss_lines(systems: str, iono_free: bool) -> str:
    return f"systems = '{systems}'\niono_free = {'true' if iono_free else 'false'}\n"


def spp_errors(systems: str, iono_free: bool, precise: bool, t_from_sow: float, t_to_sow: float):
    """Mean and RMS (north, up, east) of the multi-GNSS SPP (the same signals and products,
    10 deg mask, 'ok' epochs) against the monument over [t_from, t_to] (s of week)."""
    from micronav.gnss import precise as P
    from micronav.gnss import spp_multi as SM
    from micronav.gnss.broadcast import MultiBroadcast

    obs = rinex.read_obs_mixed(OBS)
    orbit = P.read_sp3(SP3, systems) if precise else None
    clock = P.read_rinex_clock(CLK, systems) if precise else None
    r = SM.solve_spp_multi(obs, MultiBroadcast(rinex.read_nav(NAV)), systems=systems, iono_free=iono_free,
                           orbit=orbit, clock=clock, mask_rad=10.0 * DEG)
    ref = earth.geodetic_to_ecef(*MONUMENT_GEO)
    C = earth.C_n_e(*earth.ecef_to_geodetic(ref)[:2])
    ok = (r.flag == "ok") & (r.sow >= t_from_sow - 1e-6) & (r.sow <= t_to_sow + 1e-6)
    d = (r.pos_e[ok] - ref) @ C.T
    return d.mean(axis=0), np.sqrt(np.mean(d**2, axis=0)), int(ok.sum())


def slac_run(work: Path, gnss_lines: str, precise: bool, duration_s: float, align_s: float,
             t0_sow: float = T0_SOW):
    """The main filter over SLAC from ``t0_sow`` for ``duration_s`` with the ``[gnss]`` lines;
    errors (north, up, east) against the monument after ``align_s``."""
    ref = earth.geodetic_to_ecef(*MONUMENT_GEO)
    measured, _ = static_imu_log.static_imu(ref, t0_sow, duration_s)
    imu_path = work / "static.imu"
    write_kf_gins(imu_path, measured)
    cfg = work / "config.toml"
    cfg.write_text(f"[gnss]\nprr_floor_mps = 0.005\n{gnss_lines}\n[alignment]\nduration_s = {align_s}\n")
    kw = dict(sp3_path=SP3, clk_path=CLK) if precise else {}
    inp = run.prepare(imu_path, "kf-gins", OBS, NAV, config=cfg, **kw)
    r = run.run_filter(inp)
    lat, lon, _ = earth.ecef_to_geodetic(ref)
    C = earth.C_n_e(lat, lon)
    after = (r.t - r.t[0]) >= align_s
    dp = (r.pos_e[after] - ref) @ C.T
    dv = r.vel_e[after] @ C.T
    rms = lambda a: np.sqrt(np.mean(a**2, axis=0))  # noqa: E731
    isb = {k: float(np.nanmean(r.isb_m[-10:, i])) for i, k in enumerate(r.isb_systems)}
    return {"mean_m": dp.mean(axis=0), "rms_m": rms(dp), "vel_rms_mps": rms(dv), "vel_mean_mps": dv.mean(axis=0),
            "epochs": len(r.epoch_t), "pr_used": float(np.mean(r.pr_used)), "isb_m": isb,
            "events": r.events.kinds(), "inputs": inp, "result": r}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--align", type=float, default=300.0)
    p.add_argument("--duration", type=float, default=1740.0)
    a = p.parse_args(argv)
    obs = rinex.read_obs(OBS)
    assert abs(float(obs.sow[0]) - (T0_SOW - 1830.0)) < 1.0, obs.sow[0]
    neu = lambda v, s=1.0: " / ".join(f"{x * s:+.2f}" for x in (v[2], v[0], v[1]))  # noqa: E731  E / N / U
    print(f"SLAC {a.duration:g} s from 19:30:30, errors after the {a.align:g} s alignment, E / N / U")
    print("| solution | epochs | pseudoranges per epoch | filter mean E / N / U (m) | filter RMS | SPP mean | "
          "SPP RMS (epochs) | velocity RMS E / N / U (mm/s) | ISB (m) |")
    for label, systems, iono_free, precise in RUNS:
        with tempfile.TemporaryDirectory() as d:
            f = slac_run(Path(d), gnss_lines(systems, iono_free), precise, a.duration, a.align)
        sm, sr, sn = spp_errors(systems, iono_free, precise, T0_SOW + a.align, T0_SOW + a.duration)
        names = {1: "R", 2: "E", 3: "C", 4: "J"}
        print(f"| {label} | {f['epochs']} | {f['pr_used']:.1f} | {neu(f['mean_m'])} | {neu(f['rms_m'])} | "
              f"{neu(sm)} | {neu(sr)} ({sn}) | {neu(f['vel_rms_mps'], 1e3)} | "
              f"{' '.join(f'{names[k]} {v:.2f}' for k, v in f['isb_m'].items())} | {f['events']}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
