"""Training throughput: PPO agent-steps/s including learning, on the batched core.

Runs ``train.py``'s SB3 path (parameter-shared PPO, one sub-env per AR slot of
``--n-copies`` swarms stepped by :func:`swarm_env.vector_env`) for
``--timesteps`` agent-steps per repeat and prints the median agent-steps/s
of the whole loop -- env steps, policy inference, PPO updates -- for each
features extractor of ``--extractors``, and the env alone (random actions
through the same SB3 ``VecEnv``) for scale. Every figure is from this run.

Usage::

    python benchmarks/bench_train.py [--scenario paper-sphere] [--n-copies 8] [--timesteps 40000]
        [--repeats 3] [--threads 1] [--net-arch 64,64] [--n-epochs 3] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _env_rate(scenario: str, n_copies: int, steps: int) -> float:
    from swarm_env.baselines.vec_env import SwarmVecEnv

    venv = SwarmVecEnv.from_config(n_copies, scenario=scenario, reward="difference")
    venv.reset()
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (steps, venv.num_envs, 5)).astype(np.float32)
    venv.step(acts[0])
    t0 = time.perf_counter()
    for a in acts[1:]:
        venv.step(a)
    rate = (steps - 1) * venv.num_envs / (time.perf_counter() - t0)
    venv.close()
    return rate


def _train_rate(scenario: str, extractor: str, n_copies: int, timesteps: int, n_steps: int,
                threads: int, seed: int, net_arch: str, n_epochs: int) -> float:
    from swarm_env.baselines import train

    with tempfile.TemporaryDirectory() as out:
        args = train.Args(scenario=scenario, extractor=extractor, n_copies=n_copies,
                          timesteps=timesteps, n_steps=n_steps, batch_size=4096, n_epochs=n_epochs,
                          net_arch=net_arch, threads=threads, seed=seed, out=out)
        train.validate(args)
        summary = train.train(args)
    return summary["timesteps"] / summary["wall_s"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper-sphere")
    ap.add_argument("--n-copies", type=int, default=8)
    ap.add_argument("--n-steps", type=int, default=32, help="PPO rollout length per sub-env")
    ap.add_argument("--timesteps", type=int, default=40_000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads (2 on two shared cores stalls when another process runs)")
    ap.add_argument("--net-arch", default="64,64")
    ap.add_argument("--n-epochs", type=int, default=3)
    ap.add_argument("--extractors", default="mlp,deepsets")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    for name in ("n_copies", "n_steps", "timesteps", "repeats", "threads", "n_epochs"):
        if getattr(args, name) < 1:
            print(f"error: --{name.replace('_', '-')} must be >= 1", file=sys.stderr)
            return 2
    import torch

    torch.set_num_threads(args.threads)
    out: dict = {"scenario": args.scenario, "n_copies": args.n_copies, "n_steps": args.n_steps,
                 "timesteps": args.timesteps, "threads": args.threads, "net_arch": args.net_arch,
                 "n_epochs": args.n_epochs}
    out["env_only"] = statistics.median(_env_rate(args.scenario, args.n_copies, 30)
                                        for _ in range(args.repeats))
    print(f"env alone (SB3 VecEnv, random actions): {out['env_only']:,.0f} agent-steps/s", flush=True)
    for ex in args.extractors.split(","):
        rates = [_train_rate(args.scenario, ex, args.n_copies, args.timesteps, args.n_steps,
                             args.threads, seed, args.net_arch, args.n_epochs)
                 for seed in range(args.repeats)]
        out[f"train_{ex}"] = statistics.median(rates)
        out[f"train_{ex}_all"] = rates
        print(f"PPO with {ex}: {out[f'train_{ex}']:,.0f} agent-steps/s including learning "
              f"(runs: {', '.join(f'{r:,.0f}' for r in rates)})", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
