"""Throughput of the swarm ParallelEnv, with PettingZoo MPE2 simple_spread as the peer.

Prints env steps/s and agent-steps/s (median of repeats) with random actions
and full observations at N = 10, 100, 1,000, the reset time, peak memory at
N = 1,000, the cost of the PettingZoo dict API alone (:func:`api_floor`), and
MPE2's ``simple_spread`` at N = 100 measured in the same run (``simple_spread_v4``,
``_v3`` before mpe2 1.2). A peer that cannot be timed is reported on stderr and
as ``peer_missing`` in the JSON (``"--no-peer"`` when skipped on purpose).

Deployment (Eq. 9) keeps the paper's N = 100 density at every N (cube side
70 (N/100)^(1/3) m); for N > 100 the literal 70 m cube is timed too.
Two action regimes are timed for the swarm env:

* ``random``: every component uniform in [-1, 1], as ``action_space.sample()``
  draws it. About a quarter of the ARs switch their sensor on and a quarter off
  at every step, so coverage (the env's ``coverage_samples``) and frontierPts
  are recomputed at every step.
* ``motion``: random velocities, sensor component 0 (keep): the regime of a
  controller that moves ARs and deploys them now and then.

Usage::

    python benchmarks/bench_env.py [--repeats 5] [--steps 200] [--no-peer] [--json PATH]
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import json
import resource
import statistics
import sys
import time
import tracemalloc

import numpy as np

import swarm_env


def peak_rss_mib() -> float:
    """This process's peak resident memory in MiB: ``VmHWM`` of ``/proc/self/status`` where
    there is one, else ``ru_maxrss``.

    On Linux ``ru_maxrss`` carries the high-water mark over ``exec``: a child started by a
    process holding 600 MiB reports at least 600 MiB, whatever it uses itself. ``VmHWM``
    belongs to the process's own memory map.
    """
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def steps_per_s(env, acts: np.ndarray) -> float:
    """Env steps/s over ``len(acts)`` timed steps; ``acts[k, j]`` is agent ``env.agents[j]``'s action.

    The action dict is built inside the timed loop, as a user's loop builds it.
    """
    t0 = time.perf_counter()
    for step_acts in acts:
        agents = env.agents
        env.step(dict(zip(agents, step_acts[: len(agents)])))
    return len(acts) / (time.perf_counter() - t0)


def _extent(n: int, density: str) -> float:
    # "constant": the paper's N = 100 deployment density (70 m cube) at every N;
    # "paper": the literal 70 m cube of Eq. (9), which at N = 1,000 gives ~300 neighbours per AR.
    return 70.0 * (n / 100.0) ** (1.0 / 3.0) if density == "constant" else 70.0


def _time_env(n: int, steps: int, repeats: int, regime: str, seed: int = 0,
              density: str = "constant") -> dict:
    env = swarm_env.parallel_env(scenario="paper-sphere", n_agents=n, max_steps=10**9,
                                 terminate_on_cover=False, init_extent=_extent(n, density))
    t0 = time.perf_counter()
    env.reset(seed=seed)
    reset_s = time.perf_counter() - t0
    resets = []
    for r in range(3):
        t0 = time.perf_counter()
        env.reset(seed=seed + r)
        resets.append(time.perf_counter() - t0)
    rng = np.random.default_rng(seed)
    # Warm-up: the first call of each kernel specialisation loads it from numba's cache.
    warm = rng.uniform(-1.0, 1.0, (20, env.n_slots, 5)).astype(np.float32)
    steps_per_s(env, warm)
    rates = []
    for _ in range(repeats):
        env.reset(seed=seed)
        acts = rng.uniform(-1.0, 1.0, (steps, env.n_slots, 5)).astype(np.float32)
        if regime == "motion":
            acts[:, :, 3] = 0.0
        rates.append(steps_per_s(env, acts))
    env.close()
    med = statistics.median(rates)
    return {"n": n, "regime": regime, "density": density, "init_extent_m": _extent(n, density),
            "env_steps_per_s": med, "agent_steps_per_s": med * n,
            "first_reset_s": reset_s, "reset_s": statistics.median(resets)}


def _peak_memory_mib(n: int, steps: int) -> float:
    tracemalloc.start()
    env = swarm_env.parallel_env(scenario="paper-sphere", n_agents=n, max_steps=10**9,
                                 init_extent=_extent(n, "constant"))
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(steps):
        a = rng.uniform(-1, 1, (len(env.agents), 5)).astype(np.float32)
        env.step(dict(zip(env.agents, a)))
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak / 2**20


def api_floor(n: int = 100, steps: int = 2000, repeats: int = 5) -> float:
    """Env steps/s of the PettingZoo dict API alone, for the swarm env's observation layout.

    Per step: the user's action dict, reading it into one array, ``n``
    observation dicts of the 12 keys built as the env builds them (row views
    of the close and self keys; broadcast, global_pos and -- as for an AR
    without frontierPts -- the frontier keys shared), and the reward,
    termination, truncation and info dicts. No simulation: an upper bound on
    any env with this interface on this machine.
    """
    import swarm_env
    from swarm_env.env import _agent_dicts
    from swarm_env.schema import OBS_KEYS

    env = swarm_env.parallel_env(scenario="paper-sphere", n_agents=n)
    space = env.observation_space(env.possible_agents[0])
    stacked = {k: np.zeros((n,) + space[k].shape, np.float32) for k in OBS_KEYS}
    names = list(env.possible_agents[:n])
    acts = np.zeros((n, 5), np.float32)
    shared = {"broadcast", "global_pos", "frontier_rel", "frontier_mask"}
    info: dict = {}

    def one_step():
        a = dict(zip(names, acts))
        np.array(list(a.values()))
        cols = [[stacked[k][0]] * n if k in shared else list(stacked[k]) for k in OBS_KEYS]
        obs = dict(zip(names, _agent_dicts(*cols)))
        return (obs, dict.fromkeys(names, 0.0), dict.fromkeys(names, False),
                dict.fromkeys(names, False), dict.fromkeys(names, info))

    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            one_step()
        rates.append(steps / (time.perf_counter() - t0))
    return statistics.median(rates)


# The peer's module: mpe2 1.2 renamed simple_spread_v3 to simple_spread_v4 (same API).
PEER_MODULES = ("simple_spread_v4", "simple_spread_v3")


def _mpe_spread() -> tuple[object | None, str]:
    """MPE2's simple_spread module and its name, or None and why it is missing."""
    try:
        import mpe2
    except ImportError as exc:
        return None, f"mpe2 is not installed ({exc}); pip install -e '.[dev]'"
    for name in PEER_MODULES:
        try:
            return importlib.import_module(f"mpe2.{name}"), f"mpe2.{name}"
        except ImportError as exc:
            if getattr(exc, "name", None) == f"mpe2.{name}":
                continue  # not in this mpe2 version
            return None, f"mpe2.{name} failed to import ({type(exc).__name__}: {exc})"
    version = getattr(mpe2, "__version__", None)
    if version is None:
        try:
            version = importlib.metadata.version("mpe2")
        except importlib.metadata.PackageNotFoundError:
            version = "(unknown version)"
    return None, f"mpe2 {version} has none of {', '.join(PEER_MODULES)}"


def _time_mpe(n: int, steps: int, repeats: int) -> tuple[dict | None, str]:
    """MPE2 simple_spread's throughput at N = ``n``, or None and why it could not be timed."""
    spread, name = _mpe_spread()
    if spread is None:
        return None, name
    env = spread.parallel_env(N=n, max_cycles=10**9, continuous_actions=True)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    space = env.action_space(env.agents[0])
    rates = []
    for _ in range(repeats):
        env.reset(seed=0)
        acts = rng.uniform(space.low, space.high, (steps, n) + space.shape).astype(np.float32)
        t0 = time.perf_counter()
        for k in range(steps):
            env.step(dict(zip(env.agents, acts[k])))
        rates.append(steps / (time.perf_counter() - t0))
    med = statistics.median(rates)
    return {"n": n, "env_steps_per_s": med, "agent_steps_per_s": med * n, "module": name}, ""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--steps", type=int, default=200, help="steps per repeat at N = 100")
    ap.add_argument("--no-peer", action="store_true", help="skip MPE2 simple_spread")
    ap.add_argument("--json", default=None, help="write the figures to this file")
    ap.add_argument("--sizes", default="10,100,1000", help="comma-separated N values")
    args = ap.parse_args(argv)
    if args.repeats < 1 or args.steps < 1:
        print("error: --repeats and --steps must be >= 1", file=sys.stderr)
        return 2

    rows = []
    try:
        sizes = [int(x) for x in args.sizes.split(",")]
    except ValueError:
        print(f"error: --sizes must be comma-separated integers, got {args.sizes!r}", file=sys.stderr)
        return 2
    runs = [(n, d) for n in sizes for d in ("constant",)] + [(n, "paper") for n in sizes if n > 100]
    for n, density in runs:
        steps = max(20, args.steps * 100 // max(n, 100)) if n >= 100 else args.steps
        for regime in ("random", "motion"):
            row = _time_env(n, steps, args.repeats, regime, density=density)
            rows.append(row)
            print(f"swarm N={n:5d} {regime:6s} {density:8s} (cube {row['init_extent_m']:5.1f} m): "
                  f"{row['env_steps_per_s']:9.1f} env steps/s {row['agent_steps_per_s']:11.0f} "
                  f"agent-steps/s   reset {row['reset_s'] * 1e3:7.1f} ms", flush=True)
    floor = api_floor(100, repeats=args.repeats)
    print(f"PettingZoo dict API alone at N=100 (no simulation): {floor:.0f} env steps/s")
    mem = _peak_memory_mib(1000, 20)
    print(f"swarm N= 1000 peak traced memory over 20 random steps: {mem:.1f} MiB")
    maxrss = peak_rss_mib()
    print(f"process max RSS: {maxrss:.0f} MiB")
    peer, missing = None, "--no-peer"
    if not args.no_peer:
        peer, missing = _time_mpe(100, max(5, args.steps // 20), args.repeats)
        if peer is None:
            # Loud: a silently absent peer once hid the mpe2 1.2 rename.
            print(f"warning: the MPE2 simple_spread peer was not timed: {missing} "
                  "(pass --no-peer to skip it on purpose)", file=sys.stderr)
    if peer:
        ours = next((r for r in rows if r["n"] == 100 and r["regime"] == "random"), rows[0])
        print(f"MPE2 simple_spread N=100: {peer['env_steps_per_s']:.1f} env steps/s; "
              f"swarm/MPE2 ratio (random regime): {ours['env_steps_per_s'] / peer['env_steps_per_s']:.0f}x")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"swarm": rows, "mpe2_simple_spread": peer, "peer_missing": missing or None,
                       "peak_traced_mib_n1000": mem,
                       "max_rss_mib": maxrss, "api_floor_steps_per_s_n100": floor}, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
