"""Milliseconds per ``env.render()`` frame (render_mode="rgb_array", 640 x 480), before and after.

The state drawn is mid-episode of the paper policy on ``paper-sphere`` with N
ARs (deployment at the paper's N = 100 density, cube side 70 (N/100)^(1/3) m):
``--steps`` steps in, so there are paths, deployed ARs and the network's links.
Each renderer draws that same state ``--repeats`` times; the median is
reported (the first frame, which builds the figure, is timed separately).

"before" is the renderer of git revision ``--before`` (default: the last
commit before the rewrite, one ``Axes3D.plot`` call per link and per path),
loaded from ``git show`` into a temporary module; "after" is the working
tree's :mod:`swarm_env.rendering`.

Usage::

    python benchmarks/bench_render.py [--sizes 30,100,1000] [--repeats 7] [--before-repeats 2]
                                      [--steps 1500] [--json docs/bench_render.json]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from typing import Any

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from swarm_env.policies.paper import PaperPolicy  # noqa: E402

import swarm_env  # noqa: E402
from swarm_env import rendering  # noqa: E402

BEFORE_REV = "30e07b6"  # last commit with the per-line renderer


def old_renderer_module(rev: str) -> Any:
    """The ``swarm_env/rendering.py`` of git revision ``rev``, imported as a temporary module."""
    src = subprocess.run(["git", "-C", ROOT, "show", f"{rev}:swarm_env/rendering.py"], check=True,
                         capture_output=True, text=True).stdout
    with tempfile.NamedTemporaryFile("w", suffix="_old_rendering.py", delete=False) as fh:
        fh.write(src)
    spec = importlib.util.spec_from_file_location("_old_rendering", fh.name)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    os.unlink(fh.name)
    return mod


def mid_episode_env(n: int, steps: int, seed: int = 0) -> Any:
    """paper-sphere with ``n`` ARs after ``steps`` steps of the paper policy (trails recorded)."""
    env = swarm_env.parallel_env(scenario="paper-sphere", n_agents=n, render_mode="rgb_array",
                                 init_extent=70.0 * (n / 100.0) ** (1.0 / 3.0), max_steps=10**9,
                                 terminate_on_cover=False)
    obs, _ = env.reset(seed=seed)
    policy = PaperPolicy()
    policy.reset(env, seed=seed)
    for _ in range(steps):
        if not env.agents:
            break
        obs, *_ = env.step(policy.act(obs))
    return env


def time_frames(renderer: Any, swarm: Any, repeats: int) -> tuple[float, float]:
    """(first frame ms, median ms of ``repeats`` further frames) of ``renderer.draw(swarm)``.

    ``swarm``: the env's view for this renderer; the old renderer read the swarm's core.
    """
    t0 = time.perf_counter()
    renderer.draw(swarm)
    first = (time.perf_counter() - t0) * 1e3
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        renderer.draw(swarm)
        times.append((time.perf_counter() - t0) * 1e3)
    return first, statistics.median(times)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="30,100,1000")
    ap.add_argument("--repeats", type=int, default=7, help="timed frames of the new renderer")
    ap.add_argument("--before-repeats", type=int, default=2,
                    help="timed frames of the old renderer (seconds each); 0 skips it")
    ap.add_argument("--before", default=BEFORE_REV, help="git revision of the old renderer")
    ap.add_argument("--steps", type=int, default=1500, help="paper-policy steps before the frames")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    old = None
    if args.before_repeats > 0:
        try:
            old = old_renderer_module(args.before)
        except (subprocess.CalledProcessError, FileNotFoundError) as exc:
            # A shallow clone (CI) lacks the old revision: time the new renderer alone.
            err = getattr(exc, "stderr", "") or exc
            print(f"note: git revision {args.before!r} not available ({str(err).strip()}); "
                  "timing the new renderer only", file=sys.stderr)
    rows = []
    for n in [int(s) for s in args.sizes.split(",")]:
        env = mid_episode_env(n, args.steps)
        w = env.unwrapped.core.world
        row = {"n_agents": n, "steps": env.core.step_count, "links": int(len(env.core.network.edges)),
               "moved": int((w.moved & w.alive).sum()), "sensing": int(w.sensing.sum()),
               "size": list(env.config.render_size)}
        new = rendering.Renderer(env.config.render_size)
        row["after_first_ms"], row["after_ms"] = time_frames(new, env.view, args.repeats)
        new.close()
        if old is not None:
            r = old.Renderer(env.config.render_size)
            row["before_first_ms"], row["before_ms"] = time_frames(r, env.core, args.before_repeats)
            r.close()
            row["speedup"] = row["before_ms"] / row["after_ms"]
        rows.append(row)
        before = f"before {row['before_ms']:9.1f} ms  " if old is not None else ""
        print(f"N = {n:5d}  ({row['links']:5d} links, {row['moved']:4d} paths, step {row['steps']}): "
              f"{before}after {row['after_ms']:7.1f} ms/frame (first frame {row['after_first_ms']:.0f} ms)"
              + (f"  x{row['speedup']:.0f}" if old is not None else ""), flush=True)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"before_rev": args.before if old is not None else None, "repeats": args.repeats,
                       "before_repeats": args.before_repeats, "results": rows}, fh, indent=1)
            fh.write("\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
