#!/usr/bin/env python
"""Broadcast (brdc1820.10n) minus IGS final (igs15904.sp3/.clk): the error rates beside the
simulator's smooth errors, and the precise clocks' Allan deviation at 300 s (docs/world.md, "GNSS").
Run from the repository root: PYTHONPATH=src python scripts/broadcast_error_rates.py"""
import numpy as np
from micronav.gnss.constellation import default_broadcast
from micronav.gnss.precise import read_sp3, read_rinex_clock, compare_broadcast
from micronav.core.units import C_LIGHT
D = "tests/data/gnss/"
eph = default_broadcast()
sp3, clk = read_sp3(D + "igs15904.sp3"), read_rinex_clock(D + "igs15904.clk")
c = compare_broadcast(eph, sp3)
dt = np.diff(c.t_gps_s)[0]
drac = np.diff(c.d_rac, axis=0) / dt
dclk = np.diff(c.d_clk_s, axis=0) / dt
rms = lambda a, ax=None: np.sqrt(np.nanmean(a**2, axis=ax))
print("dt", dt, "epochs", len(c.t_gps_s))
print("real broadcast-precise RAC RMS (m):", rms(c.d_rac, (0, 1)).round(3), " clock RMS ns:", round(rms(c.d_clk_s) * 1e9, 3))
print("real RAC rate RMS over 5 min (mm/s):", (rms(drac, (0, 1)) * 1e3).round(4))
print("real clock rate RMS over 5 min (s/s):", rms(dclk), " as range mm/s:", rms(dclk) * C_LIGHT * 1e3)
# 1 h differences (the smooth part)
k = 12
drac_h = (c.d_rac[k:] - c.d_rac[:-k]) / (k * dt)
dclk_h = (c.d_clk_s[k:] - c.d_clk_s[:-k]) / (k * dt)
print("real RAC rate RMS over 1 h (mm/s):", (rms(drac_h, (0, 1)) * 1e3).round(4), " clock over 1 h (mm/s):", rms(dclk_h) * C_LIGHT * 1e3)
# the simulated smooth processes: rate RMS sigma / tau (Gaussian correlation); differences over T: sqrt(2 (1 - exp(-T^2/2tau^2))) sigma / T
for T in (300.0, 3600.0):
    f = lambda s, tau: np.sqrt(2 * (1 - np.exp(-T**2 / (2 * tau**2)))) * s / T
    print(f"sim over {T:.0f} s: RAC (mm/s)", [round(f(s, 7200.0) * 1e3, 4) for s in (0.3, 0.8, 0.5)], " clock (mm/s)", round(f(1.5e-9, 3600.0) * C_LIGHT * 1e3, 4))
# the precise clocks' Allan deviation at 300 s (igs15904.clk, 00:00-00:55, 5 min): overlapping ADEV of the phase
t = clk.t_gps_s
prns = clk.prn
from micronav.gnss.ephemeris import split_time
w, s = split_time(t)
x = clk.clock(prns[None, :], s[:, None], w[:, None])
d2 = x[2:] - 2 * x[1:-1] + x[:-2]
tau = 300.0
adev = np.sqrt(np.nanmean(d2**2, axis=0) / (2 * tau**2))
print("precise clocks ADEV(300 s): median", np.nanmedian(adev), "min", np.nanmin(adev), "max", np.nanmax(adev), "n", np.sum(np.isfinite(adev)))
print("white FM 1e-12 at 300 s:", 1e-12 / np.sqrt(300))
print(sorted(zip(np.round(adev * 1e14, 2), prns)))
mad = lambda a, ax=None: 1.4826 * np.nanmedian(np.abs(a), axis=ax)
print("robust (1.4826 MAD) 5-min rates: RAC mm/s", (mad(drac, (0, 1)) * 1e3).round(4), " clock mm/s", round(mad(dclk) * C_LIGHT * 1e3, 4))
