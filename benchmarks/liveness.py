"""Liveness acceptance: do ``paper`` and ``concurrent`` always end with a documented outcome?

Runs every policy on every scenario for each seed -- the presets ``failures``,
``shape-change`` and ``paper-two-boxes``, and two meshes built here (``torus``:
a torus of major radius 70 m and minor radius 30 m; ``hollow-box``: a 160 m
cube with a closed 80 m cubic cavity, both centred on the leader's start, with
the paper's swarm: 100 ARs, r_sc 50 m, noise 1) -- through
:func:`swarm_env.evaluate.run_episode` (its end rule and reach bound
included), and tabulates the outcomes (:data:`swarm_env.evaluate.OUTCOMES`).
Each record is appended to ``--jsonl`` as its episode ends, so an interrupted
run keeps what it ran (and ``--resume`` skips those). Exits 1 when any episode
ended by the step limit (``truncated``) or was cut short (``running``).

Usage::

    python benchmarks/liveness.py [--seeds 50] [--policies concurrent,paper]
        [--scenarios failures,shape-change,paper-two-boxes,torus,hollow-box]
        [--workers 1] [--jsonl PATH] [--resume] [--markdown PATH] [--summary PATH]

``--summary docs/liveness.json`` writes the outcome counts per (policy,
scenario) that the benchmarks page shows. ``--gaps`` instead measures, for
``paper`` at seed 0 on the paper's six scenarios, the longest time without
progress in the end rule's sense (what its window must exceed for the paper
table's records not to change), and adds it to ``--summary``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

SCENARIOS = ("failures", "shape-change", "paper-two-boxes", "torus", "hollow-box")
POLICIES = ("concurrent", "paper")
PAPER_SWARM = dict(r_sc=50.0, n_agents=100, noise=1.0)
KEEP = ("policy", "scenario", "seed", "outcome", "ended_by", "unreachable", "steps", "t_end_s",
        "coverage", "completion_time_s", "connected_all_steps", "ars_moved", "n_alive", "wall_time_s")


def mesh_scenario(name: str) -> Any:
    """The ``torus`` or ``hollow-box`` scenario (the paper's swarm on a mesh)."""
    import trimesh

    from swarm_env.evaluate import Scenario

    if name == "torus":
        mesh = trimesh.creation.torus(major_radius=70.0, minor_radius=30.0, major_sections=64,
                                      minor_sections=32)
    elif name == "hollow-box":
        outer = trimesh.creation.box((160.0, 160.0, 160.0))
        inner = trimesh.creation.box((80.0, 80.0, 80.0))
        inner.invert()  # the cavity: a closed inner shell facing inwards
        mesh = trimesh.util.concatenate([outer, inner])
    else:
        raise ValueError(f"no mesh scenario {name!r}")
    return Scenario(name, dict(shape=mesh, **PAPER_SWARM))


def one(job: tuple[str, str, int]) -> dict:
    """One episode's record (the :data:`KEEP` keys)."""
    from swarm_env.evaluate import run_episode

    policy, scenario, seed = job
    sc = mesh_scenario(scenario) if scenario in ("torus", "hollow-box") else scenario
    rec = run_episode(policy, sc, seed)
    return {k: rec.get(k) for k in KEEP}


def longest_gap(policy: str, scenario: str, seed: int) -> float:
    """Simulated seconds of the longest stretch without progress (:class:`Progress`) in one episode."""
    import swarm_env
    from swarm_env.evaluate.outcomes import EndRule, Progress
    from swarm_env.evaluate.specs import resolve_policy

    env = swarm_env.parallel_env(scenario=scenario)
    pol = resolve_policy(policy)
    obs, infos = env.reset(seed=seed)
    pol.reset(env, seed=seed)
    watch = Progress(EndRule(window_s=1e18), env.config.coverage_target, next(iter(infos.values())))
    gap = 0.0
    while env.agents:
        obs, _, _, _, infos = env.step(pol.act(obs))
        info = next(iter(infos.values()))
        gap = max(gap, info["t"] - watch.since)
        watch.update(info, env.view.events_left)
    return gap


def table(records: list[dict], outcomes: tuple[str, ...]) -> str:
    """Markdown: episodes per outcome, one row per (policy, scenario)."""
    seen = [o for o in outcomes if any(r["outcome"] == o for r in records)]
    lines = ["| policy | scenario | episodes | " + " | ".join(seen) + " | median t_end (s) |",
             "|---" * (4 + len(seen)) + "|"]
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in records:
        groups.setdefault((r["policy"], r["scenario"]), []).append(r)
    for (pol, sc), rs in sorted(groups.items()):
        count = Counter(r["outcome"] for r in rs)
        ends = sorted(r["t_end_s"] for r in rs)
        lines.append(f"| {pol} | {sc} | {len(rs)} | " + " | ".join(str(count.get(o, 0)) for o in seen)
                     + f" | {ends[len(ends) // 2]:.0f} |")
    return "\n".join(lines)


def summary(records: list[dict], seeds: int, wall_s: float) -> dict:
    """The counts the benchmarks page shows: outcomes, end times, per (policy, scenario)."""
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in records:
        groups.setdefault((r["policy"], r["scenario"]), []).append(r)
    rows = []
    for (pol, sc), rs in sorted(groups.items()):
        ends = sorted(r["t_end_s"] for r in rs)
        rows.append({"policy": pol, "scenario": sc, "episodes": len(rs),
                     "seeds": sorted(r["seed"] for r in rs),
                     "outcomes": dict(Counter(r["outcome"] for r in rs)),
                     "ended_by_rule": sum(r.get("ended_by") is not None for r in rs),
                     "t_end_median_s": ends[len(ends) // 2], "t_end_max_s": ends[-1],
                     "connected_all_steps": sum(bool(r["connected_all_steps"]) for r in rs)})
    return {"command": f"python benchmarks/liveness.py --seeds {seeds}", "episodes": len(records),
            "wall_s": wall_s, "rows": rows}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=50, help="seeds 0 .. SEEDS-1")
    ap.add_argument("--policies", default=",".join(POLICIES))
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--jsonl", default="liveness.jsonl")
    ap.add_argument("--resume", action="store_true", help="skip the episodes already in --jsonl")
    ap.add_argument("--markdown", default=None, help="also write the table here")
    ap.add_argument("--summary", default=None, help="write the counts as JSON here")
    ap.add_argument("--gaps", action="store_true",
                    help="measure paper's longest gap without progress on its scenarios instead")
    args = ap.parse_args(argv)
    policies = [p for p in args.policies.split(",") if p]
    scenarios = [s for s in args.scenarios.split(",") if s]
    from swarm_env.evaluate import OUTCOMES, scenario_choices

    known = set(scenario_choices()) | {"torus", "hollow-box"}
    bad = [s for s in scenarios if s not in known]
    if bad or args.seeds < 1 or args.workers < 1 or not policies:
        print(f"error: --scenarios {bad} unknown, or --seeds/--workers < 1, or no --policies",
              file=sys.stderr)
        return 2
    if args.gaps:
        from swarm_env.scenario import EVENT_SCENARIOS, PAPER_SCENARIOS

        gaps = {sc: longest_gap("paper", sc, 0) for sc in (*PAPER_SCENARIOS, *EVENT_SCENARIOS)}
        for sc, g in gaps.items():
            print(f"paper {sc} seed 0: longest gap without progress {g:.0f} s")
        if args.summary:
            path = Path(args.summary)
            data = json.loads(path.read_text()) if path.exists() else {}
            data["paper_gaps_s"] = gaps
            path.write_text(json.dumps(data, indent=1) + "\n")
        return 0
    out = Path(args.jsonl)
    done: list[dict] = []
    if args.resume and out.exists():
        done = [json.loads(line) for line in out.read_text().splitlines() if line.strip()]
    elif out.exists():
        out.unlink()
    have = {(r["policy"], r["scenario"], r["seed"]) for r in done}
    # Seed-major: an interrupted run has every (policy, scenario) for the seeds it reached.
    jobs = [(p, s, seed) for seed in range(args.seeds) for s in scenarios for p in policies
            if (p, s, seed) not in have]
    t0 = time.perf_counter()
    with out.open("a") as fh:
        def keep(rec: dict) -> None:
            done.append(rec)
            fh.write(json.dumps(rec) + "\n")
            fh.flush()
            print(f"{rec['policy']} {rec['scenario']} seed {rec['seed']}: {rec['outcome']} at "
                  f"t = {rec['t_end_s']:.0f} s ({rec['wall_time_s']:.1f} s wall)", flush=True)

        if args.workers == 1:
            for job in jobs:
                keep(one(job))
        else:
            with ProcessPoolExecutor(args.workers) as pool:
                for rec in pool.map(one, jobs):
                    keep(rec)
    md = table(done, OUTCOMES)
    print(md)
    print(f"{len(done)} episodes, {time.perf_counter() - t0:.0f} s wall")
    if args.markdown:
        Path(args.markdown).write_text(md + "\n")
    if args.summary:
        # The episodes' wall times summed: the run may have been resumed, or had workers.
        wall = sum(r["wall_time_s"] for r in done)
        Path(args.summary).write_text(json.dumps(summary(done, args.seeds, wall), indent=1) + "\n")
    return 1 if any(r["outcome"] in ("truncated", "running") for r in done) else 0


if __name__ == "__main__":
    sys.exit(main())
