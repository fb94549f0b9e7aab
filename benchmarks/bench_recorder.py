"""The cost of the metric recorder per step, beside the env step it wraps.

``MetricsRecorder(env, record_positions=True)`` around paper-sphere (N = 100,
every AR still): the seconds per step spent outside the inner ``env.step``
(timed separately in the same loop, so its own noise cancels), with and
without the recorder; the difference is the recorder's own work. Prints the
median of ``--repeats`` runs of ``--steps`` steps, and the inner step's time.

Usage::

    python benchmarks/bench_recorder.py [--steps 150] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import swarm_env
from swarm_env.wrappers import MetricsRecorder


def outside_step_time(wrap: bool, n: int) -> tuple[float, float]:
    """(seconds per step outside the inner env.step, seconds per inner step) over ``n`` steps."""
    env = swarm_env.parallel_env(scenario="paper-sphere", missing_actions="zero")
    inner_time = [0.0]
    inner_step = env.step

    def timed_step(actions):
        t0 = time.perf_counter()
        out = inner_step(actions)
        inner_time[0] += time.perf_counter() - t0
        return out

    env.step = timed_step
    outer = MetricsRecorder(env, record_positions=True) if wrap else env
    outer.reset(seed=0)
    t0 = time.perf_counter()
    for _ in range(n):
        outer.step({})  # freeing the returned observations costs the same in both loops
    return (time.perf_counter() - t0 - inner_time[0]) / n, inner_time[0] / n


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    if args.steps < 1 or args.repeats < 1:
        print("error: --steps and --repeats must be >= 1", file=sys.stderr)
        return 2
    overhead, inner = [], []
    for _ in range(args.repeats):  # interleaved, so load hits both alike
        with_rec, step = outside_step_time(True, args.steps)
        without, _ = outside_step_time(False, args.steps)
        overhead.append(with_rec - without)
        inner.append(step)
    print(f"recorder: {statistics.median(overhead) * 1e6:.0f} us per step (median of {args.repeats}), "
          f"beside an env step of {statistics.median(inner) * 1e6:.0f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
