"""paper-1h: the epoch-mean rate against the instantaneous one; paper-1h-hard's daytime ionosphere and troposphere."""
import sys, numpy as np
from micronav import scenario, world
dur = sys.argv[1] if len(sys.argv) > 1 else "900"
def sensors(name, sets):
    scn = scenario.load(name, [f"flight.duration_s={dur}"] + sets)
    fl = world.simulate_flight(scn, 0)
    return fl, world.simulate_main_sensors(scn, fl.truth, 0, gnss_truth=True)
fl, a = sensors("paper-1h", [])
_, b = sensors("paper-1h", ["world.gnss_rate_from_phase=true"])
d = b.gnss.pseudorange_rate_mps - a.gnss.pseudorange_rate_mps
d[:2] = np.nan
t = a.gnss.t
# turn epochs: the truth's horizontal acceleration
tr = fl.truth
k = np.searchsorted(tr.t, t - 1e-9)
acc = np.gradient(tr.vel_e[k], t, axis=0)
am = np.linalg.norm(acc, axis=1)
turn = am > 0.5
rms = lambda x: float(np.sqrt(np.nanmean(x**2)))
print(f"paper-1h {dur} s: epoch-mean minus instantaneous rate: all RMS {rms(d)*1e3:.2f} mm/s, max {np.nanmax(abs(d))*1e3:.1f} mm/s; "
      f"legs (|a|<0.5) RMS {rms(d[~turn])*1e3:.2f} max {np.nanmax(abs(d[~turn]))*1e3:.2f} mm/s; turns RMS {rms(d[turn])*1e3:.1f} max {np.nanmax(abs(d[turn]))*1e3:.1f} mm/s; turn epochs {turn.sum()}")
for name, sets in (("paper-1h-hard", []), ("paper-1h-hard", ["world.turbulence=false"])):
    fl, s = sensors(name, sets)
    tr_, o = s.gnss_truth, s.gnss
    ok = np.isfinite(o.iono_m) & np.isfinite(tr_.iono_m)
    removed = np.nansum(o.iono_m[ok]) / np.nansum(tr_.iono_m[ok])
    res = tr_.iono_m - o.iono_m
    tres = tr_.tropo_m - o.tropo_m
    print(f"{name} {sets}: iono truth mean {np.nanmean(tr_.iono_m):.2f} m, Klobuchar mean {np.nanmean(o.iono_m):.2f} m: removes {removed*100:.0f} %; residual RMS {rms(res):.2f} m;"
          f" tropo residual mean {np.nanmean(tres)*1e3:.1f} mm RMS {rms(tres)*1e3:.1f} mm")
    if not sets:
        b2 = world.simulate_main_sensors(scenario.load(name, [f"flight.duration_s={dur}", "world.gnss_rate_from_phase=false"]), fl.truth, 0)
        d = o.pseudorange_rate_mps - b2.gnss.pseudorange_rate_mps
        d[:2] = np.nan
        print(f"  hard (light turbulence): epoch-mean minus instantaneous: RMS {rms(d)*1e3:.2f} mm/s max {np.nanmax(abs(d))*1e3:.1f} mm/s")
