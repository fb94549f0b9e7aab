"""Step cost of each ``dynamics`` at N = 100, in one run: the double integrator against Eq. (10).

Two regimes, each on ``paper-sphere`` (N = 100, seed 0):

- ``paper``: the paper policy's episode (one AR moves at a time), its first
  ``--steps`` steps; the actions are recorded once under Eq. (10) and replayed,
  so every dynamics steps the same commands and only ``env.step`` is timed;
- ``random``: uniform random actions (every AR moves every step).

Each dynamics is timed ``--repeats`` times, interleaved (kinematic, then each
other, then again), and the median per step reported with its ratio to the
kinematic median of the same run. ``double-integrator`` uses the underwater
medium (uniform current); ``double-integrator+gusts`` the aerial one (a field
evaluated in numpy every step); ``mujoco`` the underwater medium's vehicles in
MuJoCo at the default ``physics_timestep`` (20 MuJoCo steps per sample time).

Usage::

    python benchmarks/bench_dynamics.py --steps 1000 --repeats 5 --out docs/bench_dynamics.json
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

VARIANTS = {
    "kinematic": {},
    "double-integrator": {"dynamics": "double-integrator", "max_accel": 0.3, "drag": 0.2,
                          "current": (0.2, 0.0, 0.0)},
    "double-integrator+gusts": "aerial",
    "mujoco": {"dynamics": "mujoco", "max_accel": 0.3, "current": (0.2, 0.0, 0.0), "medium": "water",
               "body_radius": 0.5},
}


def _config(name: str) -> dict:
    from swarm_env.scenario import MEDIA

    v = VARIANTS[name]
    return dict(MEDIA[v]) if isinstance(v, str) else dict(v)


def record_paper_actions(steps: int) -> list[dict]:
    from swarm_env.policies import make_policy

    import swarm_env

    env = swarm_env.parallel_env(scenario="paper-sphere", terminate_on_cover=False)
    obs, _ = env.reset(seed=0)
    pol = make_policy("paper")
    pol.reset(env, seed=0)
    acts = []
    for _ in range(steps):
        a = pol.act(obs)
        acts.append(a)
        obs, *_ = env.step(a)
    return acts


def time_steps(name: str, acts: list[dict]) -> float:
    """Seconds per env.step over ``acts`` (a dict per step) under dynamics ``name``."""
    import swarm_env

    env = swarm_env.parallel_env(scenario="paper-sphere", terminate_on_cover=False,
                                 missing_actions="zero", **_config(name))
    env.reset(seed=0)
    t = 0.0
    for a in acts:
        t0 = time.perf_counter()
        env.step(a)
        t += time.perf_counter() - t0
    return t / len(acts)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    if a.steps < 1 or a.repeats < 1:
        print("bench_dynamics.py: --steps and --repeats are integers >= 1", file=sys.stderr)
        return 2
    paper = record_paper_actions(a.steps)
    rng = np.random.default_rng(0)
    agents = [f"u_{i + 1}" for i in range(100)]
    rand = [dict(zip(agents, rng.uniform(-1, 1, (100, 5)).astype(np.float32))) for _ in range(a.steps)]
    out: dict = {"n_agents": 100, "steps": a.steps, "repeats": a.repeats,
                 "machine": f"{platform.machine()}, {platform.python_version()}", "regimes": {}}
    for regime, acts in (("paper", paper), ("random", rand)):
        for name in VARIANTS:  # warm every path (compilation, caches) before timing
            time_steps(name, acts[:20])
        times: dict[str, list[float]] = {name: [] for name in VARIANTS}
        for _ in range(a.repeats):
            for name in VARIANTS:
                times[name].append(time_steps(name, acts))
        med = {name: statistics.median(ts) for name, ts in times.items()}
        out["regimes"][regime] = {
            name: {"median_us": med[name] * 1e6, "all_us": [t * 1e6 for t in times[name]],
                   "ratio": med[name] / med["kinematic"]} for name in VARIANTS}
        for name in VARIANTS:
            print(f"{regime:7s} {name:24s} {med[name] * 1e6:8.1f} us/step  "
                  f"x{med[name] / med['kinematic']:.3f}")
    if a.out:
        Path(a.out).write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
