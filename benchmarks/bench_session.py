"""One 11 s session: micronavigation + radar correction (estimation.micronav.run_session) and
its metrics (evaluation.metrics.session_errors), per session, median over sessions and
repeats. Run: python benchmarks/bench_session.py [--scenario paper-fig6] [--repeats 5]

Both functions are timed inside pipeline.run_one_session (wrapped), so they get exactly the
pipeline's inputs and configuration; the error-model propagation (error_model.propagate,
called by run_session) is reported on its own too. Wall time is what is reported, the CPU
time of the thread beside it (the machine may be shared).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from micronav import pipeline, scenario, world
from micronav.estimation import micronav as mn
from micronav.evaluation import metrics


def _timed(fn, log):
    def wrapper(*a, **kw):
        c0, w0 = time.thread_time(), time.perf_counter()
        out = fn(*a, **kw)
        log.append((time.perf_counter() - w0, time.thread_time() - c0))
        return out

    return wrapper


def main(name: str = "paper-fig6", repeats: int = 5, n_sessions: int = 12) -> dict:
    scn = scenario.load(name)
    plan, truth, ideal, measured, spec, antenna, sessions = pipeline.simulate_flight(scn)
    chosen = sessions[:: max(1, len(sessions) // n_sessions)][:n_sessions]
    hands = [pipeline.make_handover(scn, truth, ideal, measured, s.k0, world.rng(scn.seed, 0, world.Stream.HANDOVER, s.index))
             for s in chosen]
    logs = {"run_session": [], "session_errors": [], "propagate": []}
    originals = (pipeline.run_session, pipeline.metrics.session_errors, mn.propagate)
    for s, h in zip(chosen[:2], hands[:2]):  # numba: compile or load the caches
        pipeline.run_one_session(scn, truth, ideal, measured, spec, antenna, s, 0, h)
    pipeline.run_session = _timed(originals[0], logs["run_session"])
    pipeline.metrics.session_errors = _timed(originals[1], logs["session_errors"])
    mn.propagate = _timed(originals[2], logs["propagate"])
    try:
        for _ in range(repeats):
            for s, h in zip(chosen, hands):
                pipeline.run_one_session(scn, truth, ideal, measured, spec, antenna, s, 0, h)
    finally:
        pipeline.run_session, pipeline.metrics.session_errors, mn.propagate = originals
    both = [(a[0] + b[0], a[1] + b[1]) for a, b in zip(logs["run_session"], logs["session_errors"])]
    print(f"cores={os.cpu_count()} load={os.getloadavg()[0]:.2f} scenario={name} sessions={len(chosen)} "
          f"repeats={repeats}")
    out = {}
    for label, log in (("run_session + session_errors", both), ("run_session", logs["run_session"]),
                       ("  of which error_model.propagate", logs["propagate"]),
                       ("session_errors", logs["session_errors"])):
        w, c = statistics.median(x[0] for x in log), statistics.median(x[1] for x in log)
        print(f"  {label:<34s} median {w * 1e3:7.3f} ms wall {c * 1e3:7.3f} ms cpu  ({len(log)} calls)")
        out[label.strip()] = w
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper-fig6")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--sessions", type=int, default=12)
    a = ap.parse_args()
    main(a.scenario, a.repeats, a.sessions)
