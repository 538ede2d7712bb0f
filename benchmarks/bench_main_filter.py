"""Throughput of the main filter (docs/model.md §8, §9) over a simulated flight: median over repeats
of the wall and CPU time of ``run_main_filter``, flight seconds per wall second, satellites.

Run (about 1 min for the default 1 h flight; the simulation is not timed)::

    .venv/bin/python benchmarks/bench_main_filter.py                       # 1 h, 3 repeats
    .venv/bin/python benchmarks/bench_main_filter.py --duration 600

``--mask-deg`` lowers the receiver's elevation mask (5 deg: about 10 satellites). (The numpy
reference path is a test oracle now, ``tests/reference/estimation.py``, and is not timed.)
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import robustness_common as rc  # noqa: E402


def _time(flight, cfg, repeats):
    walls, cpus = [], []
    res = None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        res = rc.run(flight, cfg, handover_every_s=None)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls), statistics.median(cpus), res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=3600.0, help="flight length, s (default 3600)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--mask-deg", type=float, default=5.0, help="receiver elevation mask, deg (default 5)")
    a = ap.parse_args(argv)
    flight = rc.simulate(a.duration, a.seed, mask_deg=a.mask_deg)
    n_sat = np.sum(flight.gnss.prn >= 0, axis=1)
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:  # not on every platform
        affinity = os.cpu_count()
    print(f"flight {a.duration:.0f} s simulated in {flight.sim_s:.1f} s; {len(flight.gnss.t)} receiver epochs, "
          f"satellites tracked {n_sat.mean():.1f} (min {n_sat.min()}, max {n_sat.max()}); "
          f"cores {os.cpu_count()} (usable {affinity}), load average {os.getloadavg()[0]:.2f}; one thread")
    # warm-up: compile (or load) the numba kernels on a short piece
    short = rc.Flight(**{**flight.__dict__, "imu": flight.imu.slice(0, 2000)})
    rc.run(short, rc.config(short, "new"), handover_every_s=None)
    rc.run(short, rc.config(short, "old"), handover_every_s=None)
    rows = [("new: range-bias states + FDE (numba)", rc.config(flight, "new"), a.repeats),
            ("old configuration (numba)", rc.config(flight, "old"), a.repeats)]
    print(f"{'variant':44s} {'wall s':>8s} {'cpu s':>8s} {'flight s / wall s':>18s} {'us / epoch':>11s} {'scalars':>9s}")
    for name, cfg, rep in rows:
        wall, cpu, res = _time(flight, cfg, rep)
        print(f"{name:44s} {wall:8.2f} {cpu:8.2f} {a.duration / wall:18.0f} {1e6 * wall / len(res.epoch_t):11.0f} "
              f"{res.used_total + res.rejected_total:9d}")


if __name__ == "__main__":
    main()
