"""Accuracy of the coverage estimate against its sample count.

For each paper shape, random swarms of sensing ARs (5-80 balls of radius
r_sc, centres uniform in the shape's bounding box) are scored with the env's
``CoverageTracker`` at several sample counts and against a 200,000-point
reference; prints the mean and the largest absolute error per count.

Usage::

    python benchmarks/coverage_accuracy.py [--trials 200] [--counts 1024,4096,20000] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from swarm_env.config import SCENARIOS
from swarm_env.engine.frontier import CoverageTracker
from swarm_env.geometry import as_shape

REFERENCE = 200_000
SHAPES = ("paper-sphere", "paper-box", "paper-two-boxes")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--counts", default="1024,4096,20000")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    try:
        counts = [int(c) for c in args.counts.split(",")]
    except ValueError:
        print(f"error: --counts must be comma-separated integers, got {args.counts!r}", file=sys.stderr)
        return 2
    if args.trials < 1 or min(counts) < 100:
        print("error: --trials must be >= 1 and every count >= 100", file=sys.stderr)
        return 2
    rows = []
    for name in SHAPES:
        scen = SCENARIOS[name]
        make = scen["shape"]
        shape = as_shape(make() if callable(make) else make, "shape")
        r_sc = float(scen.get("r_sc", 50.0))
        m_max = 80
        ref = CoverageTracker(shape, r_sc, REFERENCE, np.random.default_rng(0), m_max)
        trackers = {c: CoverageTracker(shape, r_sc, c, np.random.default_rng(1), m_max) for c in counts}
        rng = np.random.default_rng(2)
        lo, hi = shape.bounds
        errs = {c: [] for c in counts}
        for _ in range(args.trials):
            pos = rng.uniform(lo, hi, (m_max, 3))
            sensing = np.zeros(m_max, bool)
            sensing[: rng.integers(5, m_max + 1)] = True
            want = ref.update(pos, sensing)
            for c, t in trackers.items():
                errs[c].append(abs(t.update(pos, sensing) - want))
        for c in counts:
            e = np.array(errs[c])
            rows.append({"shape": name, "samples": c, "mean_abs_error": float(e.mean()),
                         "max_abs_error": float(e.max()), "trials": args.trials})
            print(f"{name:16s} {c:6d} samples: mean |error| {e.mean():.5f}, max {e.max():.5f} "
                  f"(vs {REFERENCE:,} samples, {args.trials} swarms)")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
