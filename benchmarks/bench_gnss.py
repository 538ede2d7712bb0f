"""GNSS receiver simulation: wall time per flight hour at several flight lengths (linearity).

    .venv/bin/python benchmarks/bench_gnss.py                          # 1, 2, 4 h; median of 3
    .venv/bin/python benchmarks/bench_gnss.py --durations 3600 --repeats 5
    .venv/bin/python benchmarks/bench_gnss.py --cache /tmp/gnss_flights  # keep the flights

For each flight length the ``paper-1h`` scenario is loaded with ``flight.duration_s`` set,
the flight simulated by ``pipeline.simulate_flight`` and the antenna trajectory formed as
``main_run.run_main_algorithm`` does; then ``simulate_gnss`` is called exactly as there, once
to warm up (numba compiles or loads its cache) and ``--repeats`` times timed. Printed: the
median wall time (what is reported) and CPU time of the process, both per flight hour, and
the mean number of satellites tracked (finite pseudoranges per epoch: the work per epoch
grows with it, so the time per tracked-satellite hour is printed too). ``--cache DIR`` stores
the antenna trajectories (``.npz``) so that a second run, e.g. of another source tree
(``PYTHONPATH=/other/src``), times the same inputs without simulating the flights again.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np


def _setup(duration: float, cache: Path | None):
    from micronav import pipeline, scenario, world
    from micronav.core.units import DEG
    from micronav.gnss.constellation import NominalConstellation, default_broadcast
    from micronav.simulation import gnss_receiver as gnss_sim
    from micronav.simulation import trajectory as traj_sim
    from micronav.simulation.gnss_errors import oscillator_preset

    scn = scenario.load("paper-1h", [f"flight.duration_s={duration}"])
    g = scn.gnss
    path = None if cache is None else cache / f"paper-1h_{int(duration)}.npz"
    if path is not None and path.exists():
        f = np.load(path)
        ant_pos_e, ant_vel_e, t = f["pos"], f["vel"], f["t"]
    else:
        _, truth, *_ = pipeline.simulate_flight(scn)
        lever_gnss_b = np.array(g.antenna_lever_m) - np.array(scn.geometry.imu_lever_m)
        ant_pos_e, ant_vel_e = traj_sim.lever_point(truth, lever_gnss_b)
        t = truth.t
        del truth
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            np.savez(path, pos=ant_pos_e, vel=ant_vel_e, t=t)
    constellation = default_broadcast() if g.constellation == "broadcast" else NominalConstellation()
    rcfg = gnss_sim.GnssReceiverConfig(rate_hz=g.rate_hz, elevation_mask_rad=g.mask_deg * DEG,
                                       dual_frequency=g.dual_frequency, oscillator=oscillator_preset(g.oscillator))

    def run():
        return gnss_sim.simulate_gnss(ant_pos_e, ant_vel_e, t, (g.gps_week, g.gps_sow_s), constellation, rcfg,
                                      world.rng(scn.seed, 0, world.Stream.GNSS), None)

    return run


def bench(durations=(3600.0, 7200.0, 14400.0), repeats: int = 3, cache: Path | None = None) -> dict:
    """Median wall and CPU seconds of simulate_gnss per duration (and per flight hour)."""
    out = {}
    for d in durations:
        run = _setup(float(d), cache)
        obs = run()  # warm-up: numba's compilation or cache load
        walls, cpus = [], []
        for _ in range(repeats):
            c0, w0 = time.process_time(), time.perf_counter()
            obs = run()
            walls.append(time.perf_counter() - w0)
            cpus.append(time.process_time() - c0)
        hours = d / 3600.0
        wall, cpu = statistics.median(walls), statistics.median(cpus)
        n_sat = float(np.mean(np.sum(np.isfinite(obs.pseudorange_m), axis=1)))
        print(f"  simulate_gnss, {hours:4.1f} h at {1.0 / np.median(np.diff(obs.t)):.0f} Hz: "
              f"{wall:7.3f} s wall ({wall / hours:6.3f} s per flight hour), {cpu:7.3f} s cpu "
              f"({cpu / hours:6.3f} s/h); {n_sat:5.2f} satellites tracked "
              f"({wall / hours / n_sat * 1e3:5.1f} ms per tracked-satellite hour); "
              f"walls {', '.join(f'{w:.3f}' for w in walls)}", flush=True)
        out[str(int(d))] = {"wall_s": wall, "cpu_s": cpu, "wall_per_h": wall / hours, "cpu_per_h": cpu / hours,
                            "satellites": n_sat, "walls": walls}
        del run, obs
    if len(durations) > 1:
        per_h = [out[str(int(d))]["wall_per_h"] for d in durations]
        print(f"  linearity: wall per flight hour {', '.join(f'{x:.3f}' for x in per_h)} s "
              f"({', '.join(f'{x / per_h[0]:.3f}' for x in per_h)} of the first)", flush=True)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--durations", default="3600,7200,14400", help="flight lengths, s")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--cache", type=Path, help="directory for the antenna trajectories (.npz)")
    ap.add_argument("--json", help="also write the figures to this file")
    args = ap.parse_args(argv)
    import micronav

    load = os.getloadavg()
    print(f"micronav at {Path(micronav.__file__).parent}; cores={os.cpu_count()}, load average {load[0]:.1f}; "
          f"python {sys.version.split()[0]}, numpy {np.__version__}", flush=True)
    res = bench([float(x) for x in args.durations.split(",") if x], args.repeats, args.cache)
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
