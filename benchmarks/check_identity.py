"""Compare every output of a pipeline run between two source trees, bit for bit.

    git worktree add /tmp/ref <commit>        # the reference tree (any checkout of src/)
    .venv/bin/python benchmarks/check_identity.py --reference /tmp/ref/src
    .venv/bin/python benchmarks/check_identity.py --reference /tmp/ref/src --scenario paper-fig6

Each tree runs ``pipeline.execute`` of the scenario in its own process (``PYTHONPATH`` set
to the tree's ``src``) and dumps the truth, the IMU, the GNSS observations, the main filter's
result and every session's solution and errors; the arrays are then compared. Printed: the
number of arrays, how many are not bit-identical, and for those the largest difference
relative to the array's largest magnitude (``-0.0`` and ``0.0`` count as equal, NaN as equal
to NaN).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

_DUMP = r"""
import dataclasses, sys
import numpy as np
from micronav import pipeline, scenario
scn = scenario.load(sys.argv[2], sys.argv[3:])
import inspect
res = pipeline.execute(scn, keep_solutions=True) if "keep_solutions" in inspect.signature(pipeline.execute).parameters else pipeline.execute(scn)
out = {}
def put(prefix, obj):
    if obj is None:
        return
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if isinstance(v, np.ndarray):
            out[prefix + f.name] = v
put("truth.", res.truth)
if res.main is not None:
    put("gnss.", res.main.gnss)
    put("main.", res.main)
    put("filter.", res.main.filter)
for i, r in enumerate(res.records):
    put(f"s{i}.err.", r.errors)
    s = r.solution
    for name in ("pos_apc_ksk", "vel_apc_ksk", "pos_apc_ksk_corr", "vel_apc_ksk_corr", "C_ksk_b_corr", "dX", "P0"):
        out[f"s{i}.{name}"] = getattr(s, name)
    out[f"s{i}.nav.pos_f"], out[f"s{i}.nav.C_f_b"] = s.nav.pos_f, s.nav.C_f_b
    out[f"s{i}.Phi"], out[f"s{i}.Qd"] = s.propagation.Phi, s.propagation.Qd
    out[f"s{i}.true_pos_apc_e"] = r.true_pos_apc_e
out["requirements"] = np.array([[q["value"], q["rms"]] for q in res.requirements])
np.savez(sys.argv[1], **out)
"""


def _dump(src: Path, path: Path, scenario: str, sets: list[str]) -> None:
    env = dict(os.environ, PYTHONPATH=str(src))
    r = subprocess.run([sys.executable, "-c", _DUMP, str(path), scenario, *sets], env=env, capture_output=True,
                       text=True)
    if r.returncode:
        raise SystemExit(f"the run with {src} failed:\n{r.stderr[-4000:]}")


def compare(a_path: Path, b_path: Path, show: int = 25) -> int:
    a, b = np.load(a_path), np.load(b_path)
    keys = sorted(set(a.files) | set(b.files))
    missing = [k for k in keys if k not in a.files or k not in b.files]
    diff = []
    for k in keys:
        if k in missing:
            continue
        x, y = a[k], b[k]
        if x.shape != y.shape:
            diff.append((float("inf"), k, f"shape {x.shape} vs {y.shape}"))
        elif not np.array_equal(x, y, equal_nan=x.dtype.kind == "f"):
            if x.dtype.kind in "biu":
                diff.append((float("inf"), k, f"{int(np.sum(x != y))} integers differ"))
            else:
                scale = float(np.nanmax(np.abs(y))) if y.size else 0.0
                d = float(np.nanmax(np.abs(x - y)))
                diff.append((d / scale if scale else d, k, f"max |diff| {d:.3g} (of {scale:.3g})"))
    print(f"{len(keys)} arrays: {len(keys) - len(diff) - len(missing)} bit-identical, {len(diff)} differ, "
          f"{len(missing)} in one run only")
    for rel, k, txt in sorted(diff, reverse=True)[:show]:
        print(f"  {k:40s} relative {rel:9.3g}  {txt}")
    for k in missing[:show]:
        print(f"  {k:40s} only in {'the first' if k in a.files else 'the second'} run")
    return 0 if not diff and not missing else 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reference", required=True, type=Path, help="the src/ directory of the reference tree")
    ap.add_argument("--current", type=Path, default=Path(__file__).resolve().parents[1] / "src")
    ap.add_argument("--scenario", default="paper-1h")
    ap.add_argument("--set", action="append", default=[], help="scenario overrides, as for micronav run")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        cur, ref = Path(tmp) / "current.npz", Path(tmp) / "reference.npz"
        _dump(args.current, cur, args.scenario, args.set)
        _dump(args.reference, ref, args.scenario, args.set)
        return compare(cur, ref)


if __name__ == "__main__":
    sys.exit(main())
