"""Wall time of one evaluate.py sweep run serially and with ``--workers N`` on Ray, same run.

Both are whole ``evaluate.py`` commands in subprocesses, as a user runs them:
the parallel figure includes starting and stopping the local Ray instance and
each worker's imports (the issue's target: >= 1.7x with 2 workers on 2 cores).
The records of the two runs are compared (every metric but ``wall_time_s``);
a difference is an error (exit 1).

The default sweep is a reduced form of a 5-episode comparison of every policy
(``--policy all --scenario all --episodes 5``, about 50 minutes serially): its
time goes mostly to the policies that run to the step cap (``random``,
``lloyd``, ``ppo``) beside short formations (``paper``, ``concurrent``), so
the default mixes both: paper, concurrent and random on paper-sphere, 4 seeds,
capped at 8,000 steps as the comparison of docs/results.md is (about 3.5 minutes serially
here). Ray's fixed cost (start, the workers' imports and numba cache loads,
shutdown: about 9 s here) weighs more on a shorter sweep.

Usage::

    python benchmarks/bench_sweep.py [--policy paper,concurrent,random] [--scenario paper-sphere]
        [--episodes 4] [--max-steps 8000] [--workers 2] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _sweep(argv: list[str], path: str) -> tuple[float, list[dict]]:
    """Run ``evaluate.py argv --json path``; its wall time and records."""
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, os.path.join(ROOT, "evaluate.py"), "--no-progress", *argv,
                           "--json", path], cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"bench_sweep.py: evaluate.py {' '.join(argv)} failed "
                         f"(exit {proc.returncode}): {proc.stderr.strip().splitlines()[-1:]}")
    with open(path, encoding="utf-8") as fh:
        return wall, json.load(fh)["results"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--policy", default="paper,concurrent,random")
    ap.add_argument("--scenario", default="paper-sphere")
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--max-steps", type=int, default=8000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", help="write the figures here")
    args = ap.parse_args(argv)
    sweep = ["--policy", args.policy, "--scenario", args.scenario, "--episodes", str(args.episodes),
             "--max-steps", str(args.max_steps)]
    print(f"sweep: evaluate.py {' '.join(sweep)} ({os.cpu_count()} CPUs seen)", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        serial_s, serial = _sweep(sweep, os.path.join(tmp, "serial.json"))
        print(f"serial:              {serial_s:7.1f} s  ({len(serial)} episodes)", flush=True)
        parallel_s, parallel = _sweep([*sweep, "--workers", str(args.workers)],
                                      os.path.join(tmp, "parallel.json"))
        print(f"--workers {args.workers} (Ray):    {parallel_s:7.1f} s", flush=True)

    def strip(records: list[dict]) -> list[dict]:
        return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in records]

    same = strip(serial) == strip(parallel)
    speedup = serial_s / parallel_s
    episodes_s = sum(r["wall_time_s"] for r in serial)
    print(f"speed-up:            {speedup:7.2f}x  (episodes alone, serial: {episodes_s:.1f} s; "
          f"records {'identical' if same else 'DIFFER'} but wall times)")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"sweep": sweep, "workers": args.workers, "cpus": os.cpu_count(),
                       "serial_s": serial_s, "parallel_s": parallel_s, "speedup": speedup,
                       "serial_episodes_s": episodes_s, "records_identical": same}, fh, indent=1)
            fh.write("\n")
    if not same:
        print("bench_sweep.py: the --workers run's records differ from the serial run's", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
