"""Robustness of the controllers to vehicle dynamics: the paper's four tasks in each medium.

Runs every policy on every paper scenario under Eq. (10) (``kinematic``), the
double-integrator media of :data:`swarm_env.scenario.MEDIA` (``underwater``,
``aerial``: the ``<scenario>-<medium>`` presets) and the underwater preset in
MuJoCo (``underwater-mujoco``: ``dynamics="mujoco"``), for each seed, through
:class:`~swarm_env.wrappers.MetricsRecorder`, and writes one record per
episode (coverage, connected every step, minimum connected fraction, contacts,
completion time, energy, wall time) to a JSON file; ``--markdown`` also writes
the table of the docs page (docs/dynamics.md).

Usage::

    python benchmarks/robustness.py --policies paper,concurrent --seeds 0,1,2 --jobs 2 \\
        --out docs/robustness.json --markdown docs/robustness.md
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import platform
import sys
import time
from pathlib import Path

MEDIA = ("kinematic", "underwater", "aerial", "underwater-mujoco")
# A medium's preset suffix and config keys on top of it.
_MEDIUM_PRESET = {"kinematic": ("", {}), "underwater": ("-underwater", {}), "aerial": ("-aerial", {}),
                  "underwater-mujoco": ("-underwater", {"dynamics": "mujoco"})}
KEYS = ("coverage", "connected_all_steps", "min_connected_fraction", "ar_collisions", "ars_collided",
        "min_separation_m", "completion_time_s", "energy_mps", "tracking_error_mean_mps", "steps",
        "terminated", "truncated")


def run_one(job: tuple[str, str, str, int]) -> dict:
    """One episode: ``(policy, scenario, medium, seed)`` to its record."""
    import swarm_env.baselines  # noqa: F401  (registers concurrent and the others)
    from swarm_env.policies import make_policy, run_episode

    import swarm_env
    from swarm_env.wrappers import MetricsRecorder

    policy, scenario, medium, seed = job
    suffix, keys = _MEDIUM_PRESET[medium]
    env = MetricsRecorder(swarm_env.parallel_env(scenario=scenario + suffix, **keys))
    t0 = time.perf_counter()
    run_episode(env, make_policy(policy), seed=seed)
    wall = time.perf_counter() - t0
    s = env.summary()
    return {"policy": policy, "scenario": scenario, "medium": medium, "seed": seed,
            **{k: s[k] for k in KEYS}, "wall_s": wall}


def _fmt(x: object, digits: int = 3) -> str:
    if x is None:
        return "—"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    return str(x)


def _mean(rs: list[dict], key: str) -> float | None:
    """The mean of ``key`` over ``rs``, None unless every record has a value."""
    vals = [r[key] for r in rs if r[key] is not None]
    return sum(vals) / len(vals) if vals and len(vals) == len(rs) else None


def markdown(records: list[dict]) -> str:
    """One row per (policy, scenario, medium): seeds summarised (means; 'connected' as k/n)."""
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        groups.setdefault((r["policy"], r["scenario"], r["medium"]), []).append(r)
    head = ["policy", "scenario", "medium", "seeds", "coverage", "connected every step",
            "min connected fraction", "AR collisions", "min separation (m)", "completion (s)",
            "energy (m/s)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for (policy, scenario, medium), rs in groups.items():
        n = len(rs)
        done = [r["completion_time_s"] for r in rs if r["completion_time_s"] is not None]
        formed = "" if len(done) == n else f" ({len(done)}/{n} formed)"
        completion = f"{sum(done) / len(done):.0f}{formed}" if done else f"— (0/{n} formed)"
        row = [f"`{policy}`", f"`{scenario}`", medium, ",".join(str(r["seed"]) for r in rs),
               _fmt(_mean(rs, "coverage"), 4), f"{sum(r['connected_all_steps'] for r in rs)}/{n}",
               _fmt(min(r["min_connected_fraction"] for r in rs), 3),
               _fmt(_mean(rs, "ar_collisions"), 4), _fmt(min(r["min_separation_m"] for r in rs), 2),
               completion, _fmt(_mean(rs, "energy_mps"), 4)]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    from swarm_env.scenario import PAPER_SCENARIOS

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policies", default="paper,concurrent")
    p.add_argument("--scenarios", default=",".join(PAPER_SCENARIOS))
    p.add_argument("--media", default=",".join(MEDIA))
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--out", default="docs/robustness.json")
    p.add_argument("--markdown", default=None)
    a = p.parse_args(argv)
    try:
        seeds = [int(s) for s in a.seeds.split(",")]
    except ValueError:
        print(f"robustness.py: --seeds {a.seeds!r} is invalid: allowed comma-separated integers",
              file=sys.stderr)
        return 2
    media = a.media.split(",")
    if any(m not in MEDIA for m in media) or a.jobs < 1:
        print(f"robustness.py: --media allowed from {','.join(MEDIA)}; --jobs >= 1", file=sys.stderr)
        return 2
    jobs = [(pol, sc, m, s) for pol in a.policies.split(",") for sc in a.scenarios.split(",")
            for m in media for s in seeds]
    t0 = time.perf_counter()
    with multiprocessing.get_context("spawn").Pool(a.jobs) as pool:
        records = []
        for rec in pool.imap(run_one, jobs):
            records.append(rec)
            print(json.dumps(rec), flush=True)
    out = {"records": records, "jobs": a.jobs, "wall_s": time.perf_counter() - t0,
           "machine": f"{platform.machine()}, {multiprocessing.cpu_count()} CPUs"}
    Path(a.out).write_text(json.dumps(out, indent=1) + "\n")
    if a.markdown:
        Path(a.markdown).write_text(markdown(records))
    return 0


if __name__ == "__main__":
    sys.exit(main())
