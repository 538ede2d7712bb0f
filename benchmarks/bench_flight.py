"""The truth side of a run: ``pipeline.simulate_flight`` and its stages (issue 5).

    .venv/bin/python benchmarks/bench_flight.py                        # paper-1h, median of 7
    .venv/bin/python benchmarks/bench_flight.py --repeats 11 --scenario paper-fig6
    .venv/bin/python benchmarks/bench_flight.py --reference /other/checkout/src --rounds 5

Times, after a warm-up call (numba loads its caches), ``--repeats`` calls of each of
``generate_trajectory`` (as ``simulate_flight`` calls it, and with every field stored),
``simulate_imu``, ``plan_sessions`` and the whole ``simulate_flight``, and prints the median
wall time (what is reported) and the median CPU time of the process (less noisy on a shared
machine). With ``--reference SRC`` this tree and the tree whose ``src`` is SRC are timed in
turn, ``--rounds`` times each, every round in a fresh process (``PYTHONPATH``), so that the
load of the machine falls on both alike; printed are the medians over all calls.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

_CHILD = r"""
import inspect, json, sys, time
import numpy as np
from micronav import pipeline, scenario, world
from micronav.core.units import DEG
from micronav.simulation import imu as imu_sim, sessions as sess_sim, trajectory as traj_sim

name, repeats = sys.argv[1], int(sys.argv[2])
scn = scenario.load(name)
f = scenario.si_flight(scn.flight)
plan = traj_sim.mapping_flight(lat=f["lat"], lon=f["lon"], h=f["h"], speed=f["speed"], chi0=f["heading"],
                               leg_length=f["leg"] * f["speed"], bank=f["bank"], duration=f["duration"],
                               angle_of_attack=f["aoa"])
lazy = "lazy" in inspect.signature(traj_sim.generate_trajectory).parameters
kw = {"lazy": True} if lazy else {}
truth, ideal = traj_sim.generate_trajectory(plan, rate_hz=scn.imu.rate_hz, **kw)
spec = scenario.build_imu_spec(scn.imu)
rng0 = world.rng(scn.seed, 0, world.Stream.IMU)
errors = imu_sim.worst_case_imu_errors(spec) if scn.imu.worst_case else imu_sim.draw_imu_errors(spec, rng0)
g, s = scn.geometry, scn.sessions
antenna = sess_sim.AntennaMotion(np.array(g.apc_lever_m), np.array(g.scan_amplitude_m), g.scan_frequency_hz)

def sessions():
    return sess_sim.plan_sessions(truth, plan, duration=s.duration_s, depression=s.depression_deg * DEG,
                                  squint=s.squint_deg * DEG, side=s.side, antenna=antenna,
                                  lever_imu_b=np.array(g.imu_lever_m), terrain_height=scn.altimeter.terrain_height_m)

stages = {
    "generate_trajectory (as simulate_flight)":
        lambda: traj_sim.generate_trajectory(plan, rate_hz=scn.imu.rate_hz, **kw),
    "generate_trajectory (every field stored)": lambda: traj_sim.generate_trajectory(plan, rate_hz=scn.imu.rate_hz),
    "simulate_imu": lambda: imu_sim.simulate_imu(ideal, errors, spec, world.rng(scn.seed, 0, world.Stream.IMU)),
    "plan_sessions": sessions,
    "simulate_flight": lambda: pipeline.simulate_flight(scn, 0),
}
out = {}
for label, fn in stages.items():
    fn()
    rows = []
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        fn()
        rows.append((time.perf_counter() - w0, time.process_time() - c0))
    out[label] = rows
print(json.dumps(out))
"""


def _run(src: Path, scenario: str, repeats: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(src), OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    r = subprocess.run([sys.executable, "-c", _CHILD, scenario, str(repeats)], env=env, capture_output=True,
                       text=True)
    if r.returncode:
        raise SystemExit(f"the run with {src} failed:\n{r.stderr[-4000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="paper-1h")
    ap.add_argument("--repeats", type=int, default=7, help="timed calls per process")
    ap.add_argument("--rounds", type=int, default=1, help="processes per tree (alternating with --reference)")
    ap.add_argument("--reference", type=Path, help="the src folder of another tree to time in turn")
    args = ap.parse_args(argv)
    here = Path(__file__).resolve().parents[1] / "src"
    trees = {"this tree": here}
    if args.reference is not None:
        trees["reference"] = args.reference.resolve()
    rows: dict[str, dict[str, list]] = {t: {} for t in trees}
    for _ in range(args.rounds):
        for tree, src in trees.items():
            for label, r in _run(src, args.scenario, args.repeats).items():
                rows[tree].setdefault(label, []).extend(r)
    print(f"{args.scenario}: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}; "
          f"median of {args.rounds} x {args.repeats} calls, wall (CPU) s")
    labels = list(next(iter(rows.values())))
    head = "".join(f"{t:>22}" for t in trees)
    print(f"{'':44}{head}")
    for label in labels:
        cells = ""
        for tree in trees:
            r = rows[tree].get(label, [])
            cells += f"{statistics.median(x[0] for x in r):>12.3f} ({statistics.median(x[1] for x in r):.3f})"
        print(f"{label:44}{cells}")


if __name__ == "__main__":
    main()
