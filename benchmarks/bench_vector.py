"""Throughput of the batched core (``swarm_env.vector_env``) against the single env and VMAS.

Every figure is agent-steps/s (env steps/s times ARs per env), the median of
``--repeats`` timed runs, random actions (every component uniform in [-1, 1],
so about a quarter of the ARs switch their sensor on and a quarter off at each
step: the costliest regime), paper-sphere, N = 100 ARs per env, all measured in
this one run:

* ``vector_env(num_envs=B)`` for each B of ``--batches`` (default 1, 8, 64,
  256), observations as (B, n_slots, ...) arrays;
* the single PettingZoo ``parallel_env`` (per-agent dicts), the reference of
  the ">= 4x" target;
* VMAS ``dispersion`` (64 envs, 100 agents, CPU, ``torch.set_num_threads(2)``),
  the ">= 100x" target; skipped with a message when ``vmas`` is not installed
  (``pip install -e '.[bench]'``).

The resident memory of a B = 64 vector env is measured in a fresh subprocess
(``--no-rss`` skips it).

``--ceiling`` also times the compiled kernels alone at B = 64 (the largest B
given if 64 is not one of them; every swarm of this regime takes the fused
step, so a swarm-step is the two calls ``move_begin`` and ``step_swarm``):
their microseconds per swarm-step on one core, then in two worker processes
of B/2 swarms each, one thread each, timed at the same moment (both cores
busy, as a batched call would keep them), and the rate a vector env would
reach if nothing but those kernels ran, ``cores * N / kernel time``. That
bounds from above any rewrite of the Python around the kernels (a single
batched call over every swarm included) that keeps the kernels as they are.

Usage::

    python benchmarks/bench_vector.py [--repeats 5] [--steps 20] [--batches 1,8,64,256]
        [--no-peer] [--no-rss] [--ceiling] [--rounds R] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time

import numpy as np

N_AGENTS = 100


def _vector_runs(b: int, steps: int, repeats: int, threads: int | None = None, barrier=None,
                 before=None, after=None) -> list[float]:
    """Agent-steps/s of ``repeats`` runs of ``steps`` random steps of one B-swarm vector env.

    Three warm-up steps (and compilation, if the cache is cold) come first,
    then ``barrier()``; ``before()`` and ``after()`` (optional) are called
    around each timed run.
    """
    import swarm_env

    venv = swarm_env.vector_env(num_envs=b, num_threads=threads, scenario="paper-sphere",
                                n_agents=N_AGENTS, max_steps=10**9, terminate_on_cover=False)
    venv.reset(seed=0)
    rng = np.random.default_rng(0)
    shape = venv.action_space.shape
    for _ in range(3):
        venv.step(rng.uniform(-1.0, 1.0, shape).astype(np.float32))
    if barrier is not None:
        barrier()
    rates = []
    for _ in range(repeats):
        acts = rng.uniform(-1.0, 1.0, (steps,) + shape).astype(np.float32)
        if before is not None:
            before()
        t0 = time.perf_counter()
        for a in acts:
            venv.step(a)
        rates.append(steps * b * N_AGENTS / (time.perf_counter() - t0))
        if after is not None:
            after()
    venv.close()
    return rates


def _vector_rate(b: int, steps: int, repeats: int, threads: int | None = None) -> float:
    return statistics.median(_vector_runs(b, steps, repeats, threads))


def _kernel_times(b: int, steps: int, repeats: int, barrier=None) -> float:
    """Median microseconds of the compiled kernels per swarm-step, one thread, B swarms.

    Wraps the fused step's two kernels where the core calls them
    (``swarm_env._kernels``). With one thread nothing else holds the GIL, so
    the timer sees the kernel and its dispatch only. ``barrier`` (optional) is
    called after the warm-up, before the timed steps.
    """
    from swarm_env import _kernels

    spent = [0.0, 0]
    kernel_us: list[float] = []
    originals = {name: getattr(_kernels, name) for name in ("move_begin", "step_swarm")}

    def timed(fn, count):
        def call(*a):
            t0 = time.perf_counter()
            out = fn(*a)
            spent[0] += time.perf_counter() - t0
            spent[1] += count
            return out
        return call

    def before() -> None:
        spent[:] = [0.0, 0]

    def after() -> None:
        if spent[1] != steps * b:
            raise RuntimeError(f"{spent[1]} fused steps in {steps * b} swarm-steps: "
                               "the regime left the fused path")
        kernel_us.append(spent[0] / spent[1] * 1e6)

    for name, fn in originals.items():
        setattr(_kernels, name, timed(fn, int(name == "step_swarm")))
    try:
        _vector_runs(b, steps, repeats, threads=1, barrier=barrier, before=before, after=after)
    finally:
        for name, fn in originals.items():
            setattr(_kernels, name, fn)
    return statistics.median(kernel_us)


def _kernel_worker(spec: str) -> int:
    """``--kernel-worker B,STEPS,REPEATS``: :func:`_kernel_times` after a go line on stdin."""
    b, steps, repeats = (int(x) for x in spec.split(","))

    def barrier() -> None:
        print("ready", flush=True)
        sys.stdin.readline()

    print(json.dumps({"kernel_us": _kernel_times(b, steps, repeats, barrier)}), flush=True)
    return 0


def _kernel_ceiling(b: int, steps: int, repeats: int) -> dict[str, float]:
    """The kernels' time per swarm-step, alone and with every core busy, and the rate they allow.

    The B swarms are split over ``min(2, cpu_count)`` worker processes (one
    thread each, so no GIL between them) that start their timed steps
    together; their kernel time per swarm-step includes what the cores'
    shared memory costs. ``cores * N / that time`` is the rate of a vector
    env that ran nothing but these kernels on every core.
    """
    procs = max(1, min(2, os.cpu_count() or 1, b))
    alone = _kernel_times(b, steps, repeats)
    spec = f"{max(1, b // procs)},{steps},{repeats}"
    workers = [subprocess.Popen([sys.executable, __file__, "--kernel-worker", spec],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
               for _ in range(procs)]
    busy = []
    try:
        for w in workers:
            if w.stdout.readline().strip() != "ready":
                raise RuntimeError("a kernel worker failed before its timed steps")
        for w in workers:
            w.stdin.write("go\n")
            w.stdin.flush()
        for w in workers:
            out, _ = w.communicate()
            if w.returncode:
                raise RuntimeError(f"a kernel worker exited with {w.returncode}")
            busy.append(json.loads(out.strip().splitlines()[-1])["kernel_us"])
    finally:
        for w in workers:
            if w.poll() is None:  # (a failure above: the others would wait for their go)
                w.kill()
                w.wait()
    k_us = statistics.median(busy)
    return {"num_envs": b, "cores": procs, "kernel_us_alone": alone, "kernel_us_all_cores": k_us,
            "kernels_only_agent_steps_per_s": procs * N_AGENTS / (k_us * 1e-6)}


def _single_rate(steps: int, repeats: int) -> float:
    from bench_env import steps_per_s  # same directory

    import swarm_env

    env = swarm_env.parallel_env(scenario="paper-sphere", n_agents=N_AGENTS, max_steps=10**9,
                                 terminate_on_cover=False)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    steps_per_s(env, rng.uniform(-1.0, 1.0, (20, env.n_slots, 5)).astype(np.float32))
    rates = [steps_per_s(env, rng.uniform(-1.0, 1.0, (steps, env.n_slots, 5)).astype(np.float32))
             for _ in range(repeats)]
    return statistics.median(rates) * N_AGENTS


def _vmas_rate(steps: int, repeats: int, num_envs: int = 64) -> float | None:
    try:
        import torch
        import vmas
    except ImportError:
        return None
    torch.set_num_threads(2)
    env = vmas.make_env("dispersion", num_envs=num_envs, device="cpu", continuous_actions=True,
                        n_agents=N_AGENTS, seed=0)
    env.reset()
    gen = torch.Generator().manual_seed(0)

    def actions():
        return [2.0 * torch.rand((num_envs, 2), generator=gen) - 1.0 for _ in env.agents]

    env.step(actions())
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            env.step(actions())
        rates.append(steps * num_envs * N_AGENTS / (time.perf_counter() - t0))
    return statistics.median(rates)


def _rss_mib(b: int) -> float:
    """Max RSS (MiB) of a fresh process that builds a B-env vector env and steps it."""
    code = (f"import sys\nsys.path.insert(0, {os.path.dirname(os.path.abspath(__file__))!r})\n"
            "import numpy as np, swarm_env\nfrom bench_env import peak_rss_mib\n"
            f"v = swarm_env.vector_env(num_envs={b}, scenario='paper-sphere', n_agents={N_AGENTS}, "
            "max_steps=10**9, terminate_on_cover=False)\n"
            "v.reset(seed=0)\nrng = np.random.default_rng(0)\n"
            "for _ in range(10): v.step(rng.uniform(-1, 1, v.action_space.shape).astype(np.float32))\n"
            "print(peak_rss_mib())\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def _round(args: argparse.Namespace, batches: list[int], r: int, rounds: int) -> dict:
    """One round of every measurement, printed as it goes: the single env, each B, one thread,
    VMAS and the kernels alone. Rounds alternate the measurements, so that a slower or faster
    spell of a shared machine touches the figures of one round alike."""
    if rounds > 1:
        print(f"round {r + 1} of {rounds}", flush=True)
    single = _single_rate(max(10, args.steps * 10), args.repeats)
    print(f"single parallel_env N={N_AGENTS}: {single:11.0f} agent-steps/s", flush=True)
    vector = {}
    for b in batches:
        vector[b] = rate = _vector_rate(b, max(3, args.steps * 64 // b), args.repeats)
        print(f"vector_env B={b:4d}:          {rate:11.0f} agent-steps/s  {rate / single:5.2f}x single",
              flush=True)
    one_thread = _vector_rate(64, args.steps, args.repeats, threads=1) if 64 in batches else None
    if one_thread is not None:
        print(f"vector_env B=  64, 1 thread: {one_thread:11.0f} agent-steps/s")
    vmas_rate = None
    if not args.no_peer:
        vmas_rate = _vmas_rate(max(3, args.steps // 4), args.repeats)
        if vmas_rate is None:
            print("VMAS not installed: pip install -e '.[bench]' to time the peer", file=sys.stderr)
        else:
            ours = vector.get(64)
            ratio = f"; vector_env B=64 / VMAS = {ours / vmas_rate:.0f}x" if ours else ""
            print(f"VMAS dispersion 64 envs x {N_AGENTS} agents (CPU, 2 threads): "
                  f"{vmas_rate:9.0f} agent-steps/s{ratio}")
    ceiling = None
    if args.ceiling:
        cb = 64 if 64 in batches else max(batches)
        ceiling = _kernel_ceiling(cb, max(3, args.steps * 64 // cb), args.repeats)
        top = ceiling["kernels_only_agent_steps_per_s"]
        vs_vmas = f", {top / vmas_rate:.0f}x VMAS" if vmas_rate else ""
        print(f"kernels alone at B={cb}: {ceiling['kernel_us_alone']:.0f} us per swarm-step on one "
              f"core, {ceiling['kernel_us_all_cores']:.0f} us with {ceiling['cores']} cores busy -> "
              f"at most {top:.0f} agent-steps/s = {top / single:.2f}x single{vs_vmas}", flush=True)
    return {"single": single, "vector": vector, "one_thread": one_thread, "vmas": vmas_rate,
            "ceiling": ceiling}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--steps", type=int, default=20, help="vector steps per repeat at B = 64")
    ap.add_argument("--batches", default="1,8,64,256", help="comma-separated B values")
    ap.add_argument("--no-peer", action="store_true", help="skip VMAS dispersion")
    ap.add_argument("--no-rss", action="store_true", help="skip the B = 64 memory subprocess")
    ap.add_argument("--ceiling", action="store_true",
                    help="time the kernels alone at B = 64, on one core and on both at once: the rate "
                         "no rewrite of the Python around them can beat")
    ap.add_argument("--rounds", type=int, default=1,
                    help="measure everything this many times in turn; report the medians, and each "
                         "ratio as the median of the rounds' own ratios")
    ap.add_argument("--json", default=None, help="write the figures to this file")
    ap.add_argument("--kernel-worker", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.kernel_worker:
        return _kernel_worker(args.kernel_worker)
    if args.repeats < 1 or args.steps < 1 or args.rounds < 1:
        print("error: --repeats, --steps and --rounds must be >= 1", file=sys.stderr)
        return 2
    try:
        batches = [int(x) for x in args.batches.split(",")]
    except ValueError:
        print(f"error: --batches must be comma-separated integers, got {args.batches!r}", file=sys.stderr)
        return 2
    if not batches or min(batches) < 1:
        print("error: --batches must be integers >= 1", file=sys.stderr)
        return 2
    rounds = [_round(args, batches, r, args.rounds) for r in range(args.rounds)]
    single = statistics.median(r["single"] for r in rounds)
    rows = []
    for b in batches:
        rate = statistics.median(r["vector"][b] for r in rounds)
        rows.append({"num_envs": b, "agent_steps_per_s": rate,
                     "vs_single": statistics.median(r["vector"][b] / r["single"] for r in rounds)})
    one_thread = (statistics.median(r["one_thread"] for r in rounds)
                  if rounds[0]["one_thread"] is not None else None)
    vmas_rate = (statistics.median(r["vmas"] for r in rounds)
                 if rounds[0]["vmas"] is not None else None)
    ceiling = None
    of_bound = vs_vmas = None
    if rounds[0]["ceiling"] is not None:
        cs = [r["ceiling"] for r in rounds]
        ceiling = {**cs[0], **{key: statistics.median(c[key] for c in cs) for key in
                               ("kernel_us_alone", "kernel_us_all_cores",
                                "kernels_only_agent_steps_per_s")}}
        cb = ceiling["num_envs"]  # (one of the batches: _round times the bound at one of them)
        of_bound = statistics.median(r["vector"][cb] / r["ceiling"]["kernels_only_agent_steps_per_s"]
                                     for r in rounds)
    if vmas_rate is not None and 64 in batches:
        vs_vmas = statistics.median(r["vector"][64] / r["vmas"] for r in rounds)
    if args.rounds > 1:
        print(f"\nmedians of {args.rounds} rounds (ratios: the median of the rounds' own ratios):")
        print(f"single parallel_env N={N_AGENTS}: {single:11.0f} agent-steps/s")
        for row in rows:
            print(f"vector_env B={row['num_envs']:4d}:          {row['agent_steps_per_s']:11.0f} "
                  f"agent-steps/s  {row['vs_single']:5.2f}x single")
    if vs_vmas is not None:
        print(f"vector_env B=64 / VMAS dispersion: {vs_vmas:.0f}x")
    if of_bound is not None:
        print(f"vector_env B={ceiling['num_envs']} / the kernels alone: {100 * of_bound:.0f}% of the bound")
    rss = None if args.no_rss else _rss_mib(64)
    if rss is not None:
        print(f"vector_env B=64 max RSS: {rss:.0f} MiB")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"single_agent_steps_per_s": single, "vector": rows,
                       "vector_b64_one_thread": one_thread, "vmas_dispersion_b64": vmas_rate,
                       "rss_mib_b64": rss, "kernels_only": ceiling, "rounds": args.rounds,
                       "vector_of_bound": of_bound, "b64_vs_vmas": vs_vmas,
                       "this_process_max_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024},
                      fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
