"""Wall time of whole paper-policy episodes, metrics included (issue target: <= 3 s on paper-sphere).

Runs ``evaluate.run_episode(PaperPolicy(), scenario, seed)`` -- the env, the
reference policy and the MetricsRecorder wrapper, exactly what
``evaluate.py --policy paper`` does -- and prints the median and maximum wall
time per episode over the seeds, with the simulated completion time beside it.
The paper's MATLAB needed 16-42 s per scenario.

Usage::

    python benchmarks/bench_paper_episode.py [--scenarios paper-sphere,...] [--seeds 0-4] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from swarm_env.policies.paper import PaperPolicy  # noqa: E402

from swarm_env import evaluate  # noqa: E402

PAPER_WALL_S = {"paper-sphere": 42, "paper-sphere-rsc70": 17, "paper-box": 16, "paper-two-boxes": 26}


def _seeds(text: str) -> list[int]:
    if "-" in text:
        lo, hi = text.split("-", 1)
        return list(range(int(lo), int(hi) + 1))
    return [int(s) for s in text.split(",")]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", default="paper-sphere,paper-sphere-rsc70,paper-box,paper-two-boxes")
    ap.add_argument("--seeds", default="0-4", help="e.g. 0-4 or 0,3,7")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    try:
        seeds = _seeds(args.seeds)
    except ValueError:
        print(f"error: --seeds must look like 0-4 or 0,3,7, got {args.seeds!r}", file=sys.stderr)
        return 2
    out = []
    for scenario in [s.strip() for s in args.scenarios.split(",") if s.strip()]:
        if scenario not in evaluate.scenario_choices():
            print(f"error: unknown scenario {scenario!r}; allowed: {evaluate.scenario_choices()}",
                  file=sys.stderr)
            return 2
        walls, sims = [], []
        for seed in seeds:
            rec = evaluate.run_episode(PaperPolicy(), scenario, seed)
            walls.append(rec["wall_time_s"])
            sims.append(rec["completion_time_s"])
        row = {"scenario": scenario, "seeds": seeds, "wall_median_s": statistics.median(walls),
               "wall_max_s": max(walls), "wall_s": walls, "completion_time_s": sims,
               "paper_matlab_wall_s": PAPER_WALL_S.get(scenario)}
        out.append(row)
        print(f"{scenario:20s} wall per episode: median {row['wall_median_s']:.2f} s, "
              f"max {row['wall_max_s']:.2f} s over {len(seeds)} seeds "
              f"(paper's MATLAB: {row['paper_matlab_wall_s']} s); simulated completion "
              f"{statistics.median([s for s in sims if s is not None] or [float('nan')]):.0f} s",
              flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
