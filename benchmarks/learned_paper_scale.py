"""Score controllers on a paper scenario as issue 11 asks: held-out seeds, coverage, connectivity,
time to 0.95 coverage.

For each ``--policies`` entry (a registered name, ``module:Class``, or
``ppo=PATH`` for a model.zip written by ``train.py``), runs ``--episodes``
episodes of ``--scenario`` from seed ``--seed`` on (1000-1009 by default:
never used in training), each to the scenario's end or ``--max-steps``, and
reports per policy: the mean final coverage, the episodes connected at every
step, the coverage with connectivity (the mean final coverage, an episode
that lost the network at any step counting 0), and the mean simulated time
at which coverage first reached ``--target`` (episodes that never did are
counted apart). Every figure comes from this run.

Usage::

    python benchmarks/learned_paper_scale.py --policies ppo=paper-sphere-bc,concurrent
        [--scenario paper-sphere] [--seed 1000] [--episodes 10] [--max-steps 1000] [--json PATH]
        [--markdown PATH] [--n-agents N]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def _policy(spec: str, stochastic: bool = False):
    from swarm_env.registry import policy_class

    name, _, model = spec.partition("=")
    cls = policy_class(name)
    kwargs = {"deterministic": False} if stochastic else {}
    return cls(model, **kwargs) if model else cls()


def score(spec: str, scenario: str, seeds: list[int], max_steps: int | None, target: float,
          n_agents: int | None = None, stochastic: bool = False) -> dict:
    """One policy's figures over ``seeds`` (``n_agents`` overrides the scenario's N;
    ``stochastic`` samples a learned policy's actions, from its own seeded generator)."""
    from swarm_env.policies import run_episode

    import swarm_env

    rows = []
    for seed in seeds:
        env = swarm_env.parallel_env(scenario=scenario,
                                     **({"n_agents": n_agents} if n_agents else {}))
        pol = _policy(spec, stochastic)
        t0 = time.perf_counter()
        infos = run_episode(env, pol, seed=seed, max_steps=max_steps)
        cov = np.array([i["coverage"] for i in infos])
        t = np.array([i["t"] for i in infos])
        hit = np.flatnonzero(cov >= target)
        rows.append({"seed": seed, "coverage": float(cov[-1]), "max_coverage": float(cov.max()),
                     "connected_all_steps": bool(all(i["connected"] for i in infos)),
                     "min_connected_fraction": float(min(i["connected_fraction"] for i in infos)),
                     f"time_to_{target:g}_s": float(t[hit[0]]) if len(hit) else None,
                     "steps": len(infos) - 1, "wall_s": round(time.perf_counter() - t0, 2)})
    times = [r[f"time_to_{target:g}_s"] for r in rows if r[f"time_to_{target:g}_s"] is not None]
    return {"policy": spec + (" (sampled)" if stochastic else ""), "scenario": scenario,
            "n_agents": n_agents, "seeds": seeds,
            "max_steps": max_steps,
            "coverage_mean": float(np.mean([r["coverage"] for r in rows])),
            "connected_episodes": int(sum(r["connected_all_steps"] for r in rows)),
            # Coverage with connectivity: an episode that lost the network at any step counts 0.
            "coverage_connected_mean": float(np.mean([r["coverage"] * r["connected_all_steps"]
                                                      for r in rows])),
            "reached_target": len(times),
            f"time_to_{target:g}_mean_s": float(np.mean(times)) if times else None,
            "episodes": rows}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policies", required=True, help="comma-separated: name, module:Class, ppo=PATH")
    ap.add_argument("--scenario", default="paper-sphere")
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--max-steps", type=int, default=1000,
                    help="cap of each episode (0: the scenario's own)")
    ap.add_argument("--target", type=float, default=0.95)
    ap.add_argument("--n-agents", type=int, default=0, help="N instead of the scenario's (0: keep)")
    ap.add_argument("--stochastic", action="store_true",
                    help="learned policies (ppo=PATH) sample their actions instead of the mean")
    ap.add_argument("--json", default=None)
    ap.add_argument("--markdown", default=None)
    args = ap.parse_args(argv)
    if args.episodes < 1 or args.max_steps < 0 or not 0 < args.target <= 1:
        print("error: --episodes >= 1, --max-steps >= 0 and --target in (0, 1] are required",
              file=sys.stderr)
        return 2
    seeds = list(range(args.seed, args.seed + args.episodes))
    results = []
    for spec in args.policies.split(","):
        try:
            res = score(spec, args.scenario, seeds, args.max_steps or None, args.target,
                        args.n_agents or None, args.stochastic and "=" in spec)
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        results.append(res)
        key = f"time_to_{args.target:g}_mean_s"
        print(f"{spec}: coverage {res['coverage_mean']:.3f}, connected {res['connected_episodes']}/"
              f"{len(seeds)}, coverage with connectivity {res['coverage_connected_mean']:.3f}, "
              f"reached {args.target:g} in {res['reached_target']}/{len(seeds)}"
              + (f" (mean {res[key]:.0f} s)" if res[key] is not None else ""), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps({"results": results}, indent=2) + "\n")
    if args.markdown:
        key = f"time_to_{args.target:g}_mean_s"
        lines = [f"| policy | scenario | mean coverage | connected at every step | coverage with "
                 f"connectivity | reached {args.target:g} | mean time to {args.target:g} (s) |",
                 "|---|---|---|---|---|---|---|"]
        for r in results:
            t = "—" if r[key] is None else f"{r[key]:.0f}"
            where = r["scenario"] + (f", N = {r['n_agents']}" if r["n_agents"] else "")
            lines.append(f"| `{r['policy']}` | {where} | {r['coverage_mean']:.3f} | "
                         f"{r['connected_episodes']}/"
                         f"{len(seeds)} | {r['coverage_connected_mean']:.3f} | "
                         f"{r['reached_target']}/{len(seeds)} | {t} |")
        Path(args.markdown).write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
