"""Per-step cost of the swarm env at N = 100 (paper-sphere) in three action regimes.

* ``random``: every action component uniform in [-1, 1] (``action_space.sample()``):
  about a quarter of the ARs switch their sensor on and a quarter off at every
  step, so coverage and frontierPts change at every step.
* ``motion``: random velocities, sensor component 0 (keep).
* ``one-mover``: the regime of the paper's Algorithm 1. Sixty ARs are deployed
  (sensor on) at spread positions covering part of the sphere, the other ARs rest
  near the leader, and at every step only one resting AR moves, slowly (0.3 S_i,
  reversing every 50 steps so that it stays in range); every other AR is sent a
  zero action. The action dict holds all agents, as ``policies.make_actions``
  builds it.

Prints env steps/s (median over repeats) per regime. ``--against DIR`` also
times the ``swarm_env`` package found in ``DIR`` (e.g. a copy of the code before
an optimisation), alternating subprocess runs of both so that load from other
processes hits both alike.

Usage::

    python benchmarks/bench_step_regimes.py [--repeats 5] [--steps 300] [--against DIR]
        [--coverage-samples N]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

import numpy as np
from bench_env import steps_per_s  # same directory; the child sees its PYTHONPATH copy first

REGIMES = ("random", "motion", "one-mover")
N_AGENTS = 100
N_DEPLOYED = 60
MOVER_SPEED = 0.3  # fraction of S_i
MOVER_FLIP = 50  # steps between reversals of the mover's heading


def spread_positions(n: int, n_deployed: int, r_sc: float, radius: float, seed: int = 0) -> np.ndarray:
    """Leader at the origin, ``n_deployed`` ARs spread by random tree growth, the rest near the leader.

    Each spread AR sits 0.75-0.9 r_sc from an earlier one (so the network is
    connected, as Algorithm 1 leaves it), inside ``radius`` and at least
    0.55 r_sc from every other spread AR. Positions are jittered, so no two
    distances tie.

    Returns
    -------
    pos : (n, 3) float
    """
    rng = np.random.default_rng(seed)
    spread = [np.zeros(3)]
    while len(spread) < n_deployed + 1:
        base = spread[rng.integers(len(spread))]
        d = rng.normal(size=3)
        cand = base + rng.uniform(0.75, 0.9) * r_sc * d / np.linalg.norm(d)
        if np.linalg.norm(cand) <= radius and min(np.linalg.norm(cand - p) for p in spread) >= 0.55 * r_sc:
            spread.append(cand)
    rest = rng.uniform(-2.0, 2.0, (n - len(spread), 3))
    return np.concatenate([np.array(spread), rest])


def _make_env(regime: str, coverage_samples: int | None = None):
    import swarm_env

    kw = dict(scenario="paper-sphere", n_agents=N_AGENTS, max_steps=10**9, terminate_on_cover=False)
    if coverage_samples is not None:
        kw["coverage_samples"] = coverage_samples
    if regime == "one-mover":
        kw.update(init="given", init_positions=spread_positions(N_AGENTS, N_DEPLOYED, 50.0, 100.0))
    return swarm_env.parallel_env(**kw)


def _actions(regime: str, steps: int, n: int, rng: np.random.Generator) -> np.ndarray:
    """(steps, n, 5) float32 actions; row k of a step is agent ``agents[k]``."""
    if regime != "one-mover":
        acts = rng.uniform(-1.0, 1.0, (steps, n, 5)).astype(np.float32)
        if regime == "motion":
            acts[:, :, 3] = 0.0
        return acts
    acts = np.zeros((steps, n, 5), np.float32)
    heading = np.array([1.0, 0.4, -0.2]) / np.linalg.norm([1.0, 0.4, -0.2])
    sign = np.where((np.arange(steps) // MOVER_FLIP) % 2 == 0, 1.0, -1.0)
    acts[:, n - 1, :3] = MOVER_SPEED * sign[:, None] * heading
    return acts


def time_regime(regime: str, steps: int, repeats: int, seed: int = 0,
                coverage_samples: int | None = None) -> list[float]:
    """Env steps/s of each repeat (a fresh reset each, then ``steps`` timed steps)."""
    env = _make_env(regime, coverage_samples)
    rng = np.random.default_rng(seed)
    rates = []
    for _ in range(repeats):
        env.reset(seed=seed)
        acts = _actions(regime, steps, env.n_slots, rng)
        if regime == "one-mover":
            # Deploy the spread ARs (sensor on) in one untimed step.
            deploy = np.zeros((len(env.agents), 5), np.float32)
            deploy[1:N_DEPLOYED + 1, 3] = 1.0
            env.step(dict(zip(env.agents, deploy)))
        rates.append(steps_per_s(env, acts))
    env.close()
    return rates


def _run_child(path: str | None, steps: int, repeats: int,
               coverage_samples: int | None) -> dict[str, list[float]]:
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join(p for p in (path, root, env.get("PYTHONPATH")) if p)
    extra = [] if coverage_samples is None else ["--coverage-samples", str(coverage_samples)]
    out = subprocess.run([sys.executable, __file__, "--child", "--steps", str(steps),
                          "--repeats", str(repeats), *extra], env=env, check=True,
                         capture_output=True, text=True)
    return json.loads(out.stdout)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--steps", type=int, default=300, help="timed steps per repeat")
    ap.add_argument("--against", default=None,
                    help="directory holding another swarm_env package to time alongside")
    ap.add_argument("--rounds", type=int, default=3,
                    help="with --against: alternating subprocess rounds per implementation")
    ap.add_argument("--coverage-samples", type=int, default=None,
                    help="coverage_samples of the env in every run (default: the env's own)")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.repeats < 1 or args.steps < 1 or args.rounds < 1:
        print("error: --repeats, --steps and --rounds must be >= 1", file=sys.stderr)
        return 2
    if args.coverage_samples is not None and args.coverage_samples < 100:
        print("error: --coverage-samples must be >= 100", file=sys.stderr)
        return 2
    cs = args.coverage_samples
    if args.child:
        print(json.dumps({r: time_regime(r, args.steps, args.repeats, coverage_samples=cs)
                          for r in REGIMES}))
        return 0
    if args.against is None:
        for regime in REGIMES:
            rates = time_regime(regime, args.steps, args.repeats, coverage_samples=cs)
            print(f"{regime:10s} N={N_AGENTS}: {statistics.median(rates):8.1f} env steps/s "
                  f"({1e3 / statistics.median(rates):.3f} ms/step)", flush=True)
        return 0
    if not (Path(args.against) / "swarm_env" / "__init__.py").is_file():
        print(f"error: --against {args.against!r} holds no swarm_env package", file=sys.stderr)
        return 2
    impls = {"current": None, "against": str(Path(args.against).resolve())}
    rates: dict[str, dict[str, list[float]]] = {k: {r: [] for r in REGIMES} for k in impls}
    for _ in range(args.rounds):
        for name, path in impls.items():
            for regime, vals in _run_child(path, args.steps, args.repeats, cs).items():
                rates[name][regime] += vals
    print(f"{'regime':10s} {'against':>12s} {'current':>12s}  speed-up   (env steps/s, median, N={N_AGENTS})")
    for regime in REGIMES:
        old = statistics.median(rates["against"][regime])
        new = statistics.median(rates["current"][regime])
        print(f"{regime:10s} {old:12.1f} {new:12.1f}  {new / old:6.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
