"""How the step scales with N at the paper's density: N = 1,000 against N = 10,000.

For each N of ``--sizes`` (default 1,000 and 10,000), paper-sphere with the
deployment cube grown to keep the paper's N = 100 density (70 (N/100)^(1/3) m),
random actions (every component uniform in [-1, 1]), prints the median env
steps/s and ms per step of

* the PettingZoo ``parallel_env`` (per-agent dicts), and
* ``vector_env(num_envs=1)`` (the same swarm, observations as arrays),

the ratio of the time per step at the largest N to the smallest, and each
run's peak resident memory, measured in a fresh subprocess per (API, N).

Usage::

    python benchmarks/bench_scale.py [--sizes 1000,10000] [--steps 20] [--repeats 3] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

CHILD = """
import json, statistics, sys, time
import numpy as np
import swarm_env
api, n, steps, repeats = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
sys.path.insert(0, sys.argv[5])
from bench_env import peak_rss_mib
kw = dict(scenario="paper-sphere", n_agents=n, max_steps=10**9, terminate_on_cover=False,
          init_extent=70.0 * (n / 100.0) ** (1.0 / 3.0))
rng = np.random.default_rng(0)
if api == "parallel":
    env = swarm_env.parallel_env(**kw)
    env.reset(seed=0)
    def step():
        a = rng.uniform(-1.0, 1.0, (len(env.agents), 5)).astype(np.float32)
        env.step(dict(zip(env.agents, a)))
else:
    env = swarm_env.vector_env(1, **kw)
    env.reset(seed=0)
    def step():
        env.step(rng.uniform(-1.0, 1.0, env.action_space.shape).astype(np.float32))
for _ in range(3):  # warm-up
    step()
rates = []
for _ in range(repeats):
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    rates.append(steps / (time.perf_counter() - t0))
print(json.dumps({"api": api, "n": n, "env_steps_per_s": statistics.median(rates),
                  "max_rss_mib": peak_rss_mib()}))
"""


def run(api: str, n: int, steps: int, repeats: int) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, api, str(n), str(steps), str(repeats),
                          os.path.dirname(os.path.abspath(__file__))],
                         capture_output=True, text=True, check=True)
    row = json.loads(out.stdout.strip().splitlines()[-1])
    row["ms_per_step"] = 1e3 / row["env_steps_per_s"]
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1000,10000", help="comma-separated N values")
    ap.add_argument("--steps", type=int, default=20, help="steps per repeat at the largest N")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", default=None, help="write the figures to this file")
    args = ap.parse_args(argv)
    try:
        sizes = sorted(int(x) for x in args.sizes.split(","))
    except ValueError:
        print(f"error: --sizes must be comma-separated integers, got {args.sizes!r}", file=sys.stderr)
        return 2
    if not sizes or sizes[0] < 1 or args.steps < 1 or args.repeats < 1:
        print("error: --sizes, --steps and --repeats must be >= 1", file=sys.stderr)
        return 2
    rows = []
    for api in ("parallel", "vector"):
        for n in sizes:
            steps = max(args.steps, args.steps * sizes[-1] // n)
            row = run(api, n, steps, args.repeats)
            rows.append(row)
            print(f"{api:8s} N={n:6d}: {row['env_steps_per_s']:8.1f} env steps/s "
                  f"{row['ms_per_step']:8.2f} ms/step   max RSS {row['max_rss_mib']:6.0f} MiB", flush=True)
        if len(sizes) > 1:
            small = next(r for r in rows if r["api"] == api and r["n"] == sizes[0])
            big = next(r for r in rows if r["api"] == api and r["n"] == sizes[-1])
            print(f"{api:8s} time per step at N={sizes[-1]} / N={sizes[0]}: "
                  f"{big['ms_per_step'] / small['ms_per_step']:.1f}x")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"rows": rows, "median_of": args.repeats}, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
