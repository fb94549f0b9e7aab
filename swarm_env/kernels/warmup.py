"""Compile every kernel ahead of time, so that no episode waits for numba.

``python -m swarm_env.kernels.warmup`` runs a few short episodes that between
them call every kernel with the argument types the env uses (primitive and
mesh shapes, obstacles, the grid search of a large swarm, the vector env),
in ``--jobs`` processes at once. numba caches each compiled kernel on disk
(``cache=True``), so later processes load them instead of compiling. The
Makefile's set-up runs it once after installing. It compiles for this CPU
even where the portable tier (:mod:`swarm_env.kernels.portable`) could serve:
the host's kernels are found first from then on.

Usage::

    python -m swarm_env.kernels.warmup [--jobs 2]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from collections.abc import Callable

import numpy as np

__all__ = ["TASKS", "run_task", "main"]


def _episode(steps: int = 4, **config) -> None:
    import swarm_env
    from swarm_env.engine.core import _FUSED

    env = swarm_env.parallel_env(terminate_on_cover=False, **config)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for k in range(steps + 2):
        if k == steps:
            # On a cold cache the steps so far took the call-by-call path while a child
            # compiled the fused step: once it is cached, two more steps run it, and the
            # kernels only it calls (move_begin) are compiled and cached too.
            for kernel in _FUSED.values():
                kernel.wait()
        acts = rng.uniform(-1.0, 1.0, (len(env.agents), 5)).astype(np.float32)
        env.step(dict(zip(env.agents, acts)))
    env.destroy([env.agents[-1]])
    env.state()


def _paper() -> None:
    import swarm_env

    _episode(scenario="paper-sphere", n_agents=30, coverage_samples=2000)
    _episode(scenario="paper-box", n_agents=20, coverage_samples=2000, init="rendezvoused")
    # Sensing errors and the distributed BFS (their kernels run only when switched on).
    _episode(scenario="small-sphere", n_agents=12, coverage_samples=500, sense_noise=0.5,
             sense_noise_bearing=0.01, message_loss=0.1, message_delay=1, broadcast_loss=0.1)
    # The double integrator's kernels and the contact metrics (MetricsRecorder).
    from swarm_env.wrappers import MetricsRecorder

    env = MetricsRecorder(swarm_env.parallel_env(scenario="small-sphere", n_agents=8,
                                                 coverage_samples=500, dynamics="double-integrator",
                                                 drag=0.2, current=(0.1, 0.0, 0.0)))
    env.reset(seed=0)
    env.step({a: np.ones(5, np.float32) for a in env.agents})


def _mesh_and_obstacles() -> None:
    import trimesh

    from swarm_env.geometry import MeshShape, Sphere

    mesh = MeshShape(trimesh.creation.icosphere(subdivisions=2, radius=40.0))
    _episode(shape=mesh, n_agents=15, coverage_samples=1000)
    _episode(scenario="small-sphere", n_agents=15, coverage_samples=1000,
             obstacles=(Sphere(5.0, (60.0, 60.0, 60.0)),))


def _large_and_vector() -> None:
    import swarm_env

    _episode(steps=2, scenario="paper-sphere", n_agents=600, coverage_samples=2000,
             init_extent=70.0 * 6.0 ** (1.0 / 3.0))
    from swarm_env.engine.core import _FUSED

    venv = swarm_env.vector_env(num_envs=2, n_agents=10, coverage_samples=500)
    venv.reset(seed=0)
    for k in range(3):
        if k == 2:
            # The fused step with the observation rows, compiled by the child that the
            # second step started, then run once from the cache (as in _episode).
            for kernel in _FUSED.values():
                kernel.wait()
        venv.step(np.zeros(venv.action_space.shape, np.float32))
    venv.close()
    venv = swarm_env.vector_env(num_envs=2, n_agents=10, coverage_samples=500, sense_noise=0.5)
    venv.reset(seed=0)
    venv.close()


TASKS: dict[str, Callable[[], None]] = {
    "paper": _paper,
    "mesh-and-obstacles": _mesh_and_obstacles,
    "large-and-vector": _large_and_vector,
}


def run_task(name: str) -> None:
    """Run one warm-up task (in this process)."""
    TASKS[name]()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1),
                    help="processes compiling at once (default: 2, or 1 on one core)")
    ap.add_argument("--task", choices=sorted(TASKS), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.task:
        run_task(args.task)
        return 0
    if args.jobs < 1:
        print(f"error: --jobs={args.jobs} is invalid: allowed an integer >= 1", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    pending = list(TASKS)
    # (The tasks compile for this CPU: the portable tier would be loaded instead.)
    env = dict(os.environ, SWARM_ENV_PORTABLE_KERNELS="0")
    running: list[tuple[str, subprocess.Popen]] = []
    failed = []
    while pending or running:
        while pending and len(running) < args.jobs:
            name = pending.pop(0)
            cmd = [sys.executable, "-m", "swarm_env.kernels.warmup", "--task", name]
            running.append((name, subprocess.Popen(cmd, env=env)))
        name, proc = running.pop(0)
        if proc.wait() != 0:
            failed.append(name)
    if failed:
        print(f"error: warm-up tasks failed: {failed}", file=sys.stderr)
        return 1
    print(f"swarm_env kernels compiled and cached in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
