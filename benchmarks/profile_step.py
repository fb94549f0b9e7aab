"""Where a step's time goes: each compiled kernel, timed inside the env loop.

Wraps every kernel of ``swarm_env._kernels`` with a timer, runs the
``random`` regime of ``bench_env.py`` (paper-sphere, uniform actions) and
prints the microseconds per step spent in each kernel, their sum, the whole
step, and the PettingZoo dict API alone (``bench_env.api_floor``); the rest is
Python between the kernels. The wrappers add about a microsecond per call.

Usage::

    python benchmarks/profile_step.py [--n-agents 100] [--steps 300] [--unfused]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

import swarm_env
from swarm_env import _kernels


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-agents", type=int, default=100)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--unfused", action="store_true",
                    help="take the call-by-call path, one timer per kernel (a plain swarm's step is "
                         "otherwise two calls: move_begin and move_refresh)")
    args = ap.parse_args(argv)
    if args.n_agents < 1 or args.steps < 1:
        print("error: --n-agents and --steps must be >= 1", file=sys.stderr)
        return 2
    spent: dict[str, float] = {}

    def timed(name, fn):
        def call(*a):
            t0 = time.perf_counter()
            out = fn(*a)
            spent[name] = spent.get(name, 0.0) + time.perf_counter() - t0
            return out
        return call

    # The modules call the kernels as attributes of _kernels: patch them there.
    for name in _kernels.__all__:
        setattr(_kernels, name, timed(name, getattr(_kernels, name)))
    n = args.n_agents
    env = swarm_env.parallel_env(scenario="paper-sphere", n_agents=n, max_steps=10**9,
                                 terminate_on_cover=False, init_extent=70.0 * (n / 100) ** (1 / 3))
    env.reset(seed=0)
    if args.unfused:
        env.unwrapped.core._fast = False
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1.0, 1.0, (args.steps + 20, env.n_slots, 5)).astype(np.float32)
    for a in acts[:20]:  # warm-up (and compilation, if the cache is cold)
        env.step(dict(zip(env.agents, a)))
    spent.clear()
    t0 = time.perf_counter()
    for a in acts[20:]:
        env.step(dict(zip(env.agents, a)))
    total = (time.perf_counter() - t0) / args.steps * 1e6
    print(f"N={n}, random regime, {args.steps} steps: {total:.1f} us/step")
    for name, s in sorted(spent.items(), key=lambda kv: -kv[1]):
        print(f"  {name:20s} {s / args.steps * 1e6:8.1f} us/step")
    kern = sum(spent.values()) / args.steps * 1e6
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from bench_env import api_floor

    floor = 1e6 / api_floor(n, steps=max(20, 200_000 // n), repeats=3)
    print(f"  kernels together    {kern:8.1f} us/step")
    print(f"  PettingZoo dict API {floor:8.1f} us/step (measured alone)")
    print(f"  the rest (Python)   {total - kern - floor:8.1f} us/step")
    return 0


if __name__ == "__main__":
    sys.exit(main())
