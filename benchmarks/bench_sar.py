"""SAR back-projection throughput (pixel-pulses per second on one core, median of runs) and a
whole session's point-target analysis (9 targets, true + estimated, PGA) with its memory
(docs/sar.md, "Speed and memory"). Target: >= 50 M pixel-pulses/s; a session <= 60 s.

    .venv/bin/python benchmarks/bench_sar.py                  # kernel + session
    .venv/bin/python benchmarks/bench_sar.py --only kernel --repeats 7

numba runs single-threaded here (the kernel is not parallel); the wall time is reported
beside the process CPU time because the machine may be shared.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import time
import tracemalloc

import numpy as np

from micronav import scenario
from micronav.sar import focus, session


def _pass(duration: float):
    radar = focus.Radar.from_config(scenario.SarConfig())
    t = np.arange(0.0, duration + 1e-9, 0.005)
    pos = np.c_[200.0 * (t - duration / 2), np.zeros_like(t), np.full_like(t, -12000.0)]
    vel = np.tile([200.0, 0.0, 0.0], (t.size, 1))
    tp = focus.pulse_times(0.0, duration, radar.prf)
    ap, av = focus.hermite(t, pos, vel, tp)
    return radar, t, pos, vel, ap, av


def bench_kernel(repeats: int) -> None:
    """The default 11 s aperture (5500 pulses) onto the default 128 x 128 patch."""
    radar, t, pos, vel, ap, av = _pass(11.0)
    target = np.zeros(3)
    patch = focus.patch_for(target, ap, av, radar)
    echo = focus.simulate_echo(ap, target, radar, (radar.patch_cells + session.ECHO_MARGIN_CELLS) * radar.range_cell)
    pix = patch.pixels_e()
    focus.backproject(echo, ap, target, pix, radar)  # compile / load the cache
    walls, cpus = [], []
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        focus.backproject(echo, ap, target, pix, radar)
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    n = pix.shape[0] * ap.shape[0]
    w, c = statistics.median(walls), statistics.median(cpus)
    print(f"cores={os.cpu_count()} backproject: {pix.shape[0]} pixels x {ap.shape[0]} pulses, median {w * 1e3:.0f} ms "
          f"wall ({c * 1e3:.0f} ms CPU) -> {n / w / 1e6:.1f} M pixel-pulses/s wall, {n / c / 1e6:.1f} M/s CPU; "
          f"echo {echo.nbytes / 2**20:.1f} MiB")


def bench_session(repeats: int) -> None:
    """image_targets on a 3 x 3 grid at 12 km over the 11 s session, with PGA (the estimated
    trajectory off by a 1 mm/s^2 quadratic)."""
    radar, t, pos, vel, ap, av = _pass(11.0)
    est = pos + np.c_[np.zeros_like(t), 1e-3 * (t - 5.5) ** 2, np.zeros_like(t)]
    est_v = vel + np.c_[np.zeros_like(t), 2e-3 * (t - 5.5), np.zeros_like(t)]
    # near, mid, far range x early, mid, late along track, 100 m apart (the plane y = 0)
    targets = np.array([[a, 0.0, r] for r in (-100.0, 0.0, 100.0) for a in (-100.0, 0.0, 100.0)])
    session.image_targets(t, pos, vel, est, est_v, targets[:1], radar, 0.0, 11.0, "pga")  # warm
    walls, cpus = [], []
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        out, _, count, echo_bytes = session.image_targets(t, pos, vel, est, est_v, targets, radar, 0.0, 11.0, "pga")
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    tracemalloc.start()
    session.image_targets(t, pos, vel, est, est_v, targets, radar, 0.0, 11.0, "pga")
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"session: 9 targets x (true + estimated) + PGA, {count / 1e9:.2f} G pixel-pulses, median "
          f"{statistics.median(walls):.1f} s wall ({statistics.median(cpus):.1f} s CPU); echo {echo_bytes / 2**20:.0f} "
          f"MiB per target; traced peak {peak / 2**20:.0f} MiB, process RSS peak {rss:.0f} MiB")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--only", default="kernel,session", help="comma list of: kernel, session")
    p.add_argument("--repeats", type=int, default=5)
    a = p.parse_args()
    parts = a.only.split(",")
    if "kernel" in parts:
        bench_kernel(a.repeats)
    if "session" in parts:
        bench_session(max(1, a.repeats // 3))


if __name__ == "__main__":
    main()
