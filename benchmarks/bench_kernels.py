"""The compiled kernels replayed on recorded inputs: per-phase time and byte identity.

A recording runs a paper-sphere env (its deployment cube grown to keep the
paper's N = 100 density, 70 (N/100)^(1/3) m, as ``bench_scale.py`` does) for
``--steps`` steps (one figure, or one per N) and keeps every
kernel call the engine makes (the attributes of ``swarm_env._kernels``):
its arguments before the call, its arguments after it and its results, each
array copied. Two regimes, at each N of ``--sizes``:

* ``random``: every action component uniform in [-1, 1] (every AR moves, about
  a quarter switch their sensor on and a quarter off at each step);
* ``paper``: the paper's Algorithm 1 (``swarm_env.policies.paper.PaperPolicy``),
  recorded from step ``--paper-from`` on (it deploys the ARs one by one, so
  its first steps exercise little).

Each is recorded in two modes (the engine keeps its routes bit-identical):

* ``engine``: the calls the engine makes, which for a plain swarm that the dense
  proximity pass serves (N <= 512) are the fused step, ``move_begin`` and
  ``move_refresh``, the whole step in one compiled call;
* ``split``: every kernel its own call and phase: the fused step off, and the
  frontier update in its four kernels (``frontier_affected``,
  ``sense_in_shape``, ``frontier_rows``, ``frontier_stats``), as the engine
  runs it for a swarm it splits over threads (here in one part).

Recordings go to ``--cache`` (a temporary directory by default), one ``.npz``
each, never into the repository.

A replay calls every recorded kernel again, in order, on fresh copies of its
recorded arguments, and checks that its results and the arguments after the
call equal the recorded ones byte for byte; ``--repeats`` replays are timed,
each call on its own (``time.perf_counter_ns``, the Python call included),
and a phase's figure is the sum over its calls of each call's median time,
per swarm-step (a median per call: a call preempted by another process in one
replay does not count). ``--against DIR`` also replays through the ``swarm_env`` package
found in ``DIR`` (a worktree of an earlier commit whose kernels take the same
arguments), alternating subprocess rounds of both on the same recordings, so
that load from other processes hits both alike; the recordings are then made
with ``DIR``'s kernels, the reference both replays must reproduce. Each
package compiles its kernels into a numba cache of the run's own (numba checks
a cached kernel against its own source file only, not the modules it inlines).

Usage::

    python benchmarks/bench_kernels.py [--sizes 100,1000] [--regimes random,paper]
        [--modes split,engine] [--steps 100,40] [--paper-from 150] [--repeats 5]
        [--against DIR] [--rounds 3]
        [--cache DIR] [--json PATH]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

REGIMES = ("random", "paper")
MODES = ("split", "engine")


# ------------------------------------------------------------------ copies and storage
def _copy(x: Any, memo: dict[int, Any]) -> Any:
    """``x`` with every array copied (an array passed twice stays one array)."""
    if isinstance(x, np.ndarray):
        if id(x) not in memo:
            memo[id(x)] = x.copy()
        return memo[id(x)]
    if isinstance(x, tuple):
        return tuple(_copy(v, memo) for v in x)
    return x


class _Store:
    """The arrays of a recording, each content stored once (most arguments repeat unchanged
    from call to call)."""

    def __init__(self) -> None:
        self.arrays: dict[str, np.ndarray] = {}
        self._keys: dict[tuple, str] = {}

    def key(self, x: np.ndarray) -> str:
        x = np.ascontiguousarray(x)
        digest = (x.dtype.str, x.shape, hashlib.blake2b(x.tobytes(), digest_size=16).digest())
        if digest not in self._keys:
            self._keys[digest] = f"x{len(self.arrays)}"
            self.arrays[self._keys[digest]] = x
        return self._keys[digest]


def _flatten(x: Any, store: _Store, ids: dict[int, int]) -> Any:
    """A JSON description of ``x``; its arrays go to ``store``, each with the number of the
    object it was in this call (an array passed twice, the same number)."""
    if isinstance(x, np.ndarray):
        return {"a": [store.key(x), ids.setdefault(id(x), len(ids))]}
    if isinstance(x, tuple):
        return {"t": [_flatten(v, store, ids) for v in x]}
    if x is None:
        return {"n": 0}
    if isinstance(x, (bool, np.bool_)):
        return {"b": bool(x)}
    if isinstance(x, (int, np.integer)):
        return {"i": int(x)}
    if isinstance(x, (float, np.floating)):
        return {"f": float(x).hex()}
    raise TypeError(f"cannot record a kernel argument of type {type(x).__name__}")


def _unflatten(d: dict, arrays: dict[str, np.ndarray], objs: dict[int, np.ndarray]) -> Any:
    """``x`` again from :func:`_flatten`'s description: one array per object number, and
    distinct objects distinct arrays even where their contents are equal."""
    (kind, v), = d.items()
    if kind == "a":
        key, obj = v
        if obj not in objs:
            taken = any(a is arrays[key] for a in objs.values())
            objs[obj] = arrays[key].copy() if taken else arrays[key]
        return objs[obj]
    if kind == "t":
        return tuple(_unflatten(e, arrays, objs) for e in v)
    if kind == "n":
        return None
    if kind == "b":
        return bool(v)
    if kind == "i":
        return int(v)
    return float.fromhex(v)


# ------------------------------------------------------------------ recording
def _policy_actions(env: Any, regime: str, rng: np.random.Generator, policy: Any,
                    obs: Any) -> dict:
    if regime == "paper":
        return policy.act(obs)
    acts = rng.uniform(-1.0, 1.0, (len(env.agents), 5)).astype(np.float32)
    return dict(zip(env.agents, acts))


def record(regime: str, n: int, steps: int, mode: str, path: Path, skip: int = 0,
           seed: int = 0) -> int:
    """Record ``steps`` env steps of ``regime`` at ``n`` ARs in ``mode`` to ``path`` (.npz),
    after ``skip`` steps not recorded.

    Returns the number of kernel calls recorded.
    """
    from swarm_env.policies.paper import PaperPolicy

    import swarm_env
    from swarm_env import _kernels, _pool
    from swarm_env.engine import frontier as engine_frontier

    # The paper's N = 100 density at every N (as bench_scale.py): the deployment cube grows.
    env = swarm_env.parallel_env(scenario="paper-sphere", n_agents=n, max_steps=10**9,
                                 terminate_on_cover=False,
                                 init_extent=70.0 * (n / 100.0) ** (1.0 / 3.0))
    policy = PaperPolicy() if regime == "paper" else None
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    if policy is not None:
        policy.reset(env, seed=seed)
    patched = {}
    if mode == "split":
        env.core._fast = False  # the call-by-call route
        # The frontier step by step, in one part.
        patched = {(engine_frontier, "SPLIT_MIN"): 0, (engine_frontier, "SPLIT_ROWS"): 10**18,
                   (_pool, "parts"): lambda: 2}
    saved = {key: getattr(*key) for key in patched}
    calls: list[tuple[str, Any, Any, Any]] = []
    step_of: list[int] = []
    state = {"step": -1}
    originals = {name: getattr(_kernels, name) for name in _kernels.__all__
                 if hasattr(getattr(_kernels, name), "py_func")}

    # One recorded call at a time: parts of a step that run at once write disjoint rows of
    # one buffer, and a copy taken while another part writes would hold half its rows.
    serial = threading.Lock()

    def recorder(name: str, fn: Any) -> Any:
        def call(*args: Any) -> Any:
            if state["step"] < 0:
                return fn(*args)
            with serial:
                before = _copy(args, {})
                out = fn(*args)
                calls.append((name, before, _copy(args, {}), _copy(out, {})))
                step_of.append(state["step"])
            return out
        return call

    for name, fn in originals.items():
        setattr(_kernels, name, recorder(name, fn))
    for (mod, attr), value in patched.items():
        setattr(mod, attr, value)
    try:
        for t in range(skip + steps):
            if not env.agents:
                break
            actions = _policy_actions(env, regime, rng, policy, obs)
            state["step"] = t - skip
            obs, *_ = env.step(actions)
            state["step"] = -1
    finally:
        for name, fn in originals.items():
            setattr(_kernels, name, fn)
        for (mod, attr), value in saved.items():
            setattr(mod, attr, value)
    store = _Store()
    meta = []
    for c, (name, before, after, out) in enumerate(calls):
        meta.append({"name": name, "step": step_of[c], "before": _flatten(before, store, {}),
                     "after": _flatten(after, store, {}), "out": _flatten(out, store, {})})
    n_steps = step_of[-1] + 1 if step_of else 0
    head = {"regime": regime, "n": n, "mode": mode, "steps": n_steps, "calls": meta}
    np.savez(path, __meta__=np.frombuffer(json.dumps(head).encode(), np.uint8), **store.arrays)
    env.close()
    return len(calls)


class Recording:
    """A recording read back: ``calls`` of (name, before, after, out), and ``steps``."""

    def __init__(self, path: Path):
        with np.load(path) as data:
            arrays = {k: data[k] for k in data.files}
        head = json.loads(bytes(arrays.pop("__meta__")).decode())
        self.regime, self.n, self.mode, self.steps = (head["regime"], head["n"], head["mode"],
                                                      head["steps"])
        self.calls = []
        for c in head["calls"]:
            self.calls.append((c["name"], _unflatten(c["before"], arrays, {}),
                               _unflatten(c["after"], arrays, {}), _unflatten(c["out"], arrays, {})))


# ------------------------------------------------------------------ replay
def _leaves(x: Any, path: str = "") -> Iterator[tuple[str, Any]]:
    if isinstance(x, tuple):
        for i, v in enumerate(x):
            yield from _leaves(v, f"{path}[{i}]")
    else:
        yield path, x


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    if isinstance(a, float) or isinstance(b, float):
        return type(a) is type(b) and float(a).hex() == float(b).hex()
    return type(a) is type(b) and a == b


def mismatches(got: Any, want: Any) -> list[str]:
    """Where ``got`` and ``want`` (nested tuples of arrays and scalars) differ byte for byte."""
    g, w = list(_leaves(got)), list(_leaves(want))
    if [p for p, _ in g] != [p for p, _ in w]:
        return ["structure"]
    return [p for (p, a), (_, b) in zip(g, w) if not _same(a, b)]


def replay(rec: Recording, repeats: int) -> tuple[list[list[int]], list[str]]:
    """Replay ``rec`` ``repeats`` times (after one untimed replay that checks it).

    Returns
    -------
    times : list of list of int
        Per recorded call, the nanoseconds of each timed replay.
    problems : list of str
        Each call whose results or arguments after it differ from the recording.
    """
    from swarm_env import _kernels

    problems: list[str] = []
    times: list[list[int]] = [[] for _ in rec.calls]
    for r in range(repeats + 1):
        for c, (name, before, after, out) in enumerate(rec.calls):
            args = _copy(before, {})
            fn = getattr(_kernels, name)
            t0 = time.perf_counter_ns()
            got = fn(*args)
            dt = time.perf_counter_ns() - t0
            if r == 0:  # the first replay compiles and checks; the others are timed
                bad = ([f"result{p}" for p in mismatches(got, out)]
                       + [f"argument{p}" for p in mismatches(args, after)])
                if bad:
                    problems.append(f"call {c} ({name}): {', '.join(bad)}")
            else:
                times[c].append(dt)
    return times, problems


def phases(rec: Recording, times: list[list[int]]) -> dict[str, float]:
    """µs per swarm-step of each kernel (and ``total``): the sum over its calls of each call's
    median time (a median per call, so that a call preempted in one replay does not count)."""
    out: dict[str, float] = {}
    for (name, *_), t in zip(rec.calls, times):
        if t:
            out[name] = out.get(name, 0.0) + statistics.median(t) / 1e3
    out = {k: v / max(rec.steps, 1) for k, v in out.items()}
    out["total"] = sum(out.values())
    return out


# ------------------------------------------------------------------ driver
def _child(paths: list[str], repeats: int) -> dict:
    out = {}
    for p in paths:
        times, problems = replay(Recording(Path(p)), repeats)
        out[p] = {"times": times, "problems": problems}
    return out


def _run(impl: str | None, args: list[str], numba_cache: Path) -> dict:
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join(p for p in (impl, root, env.get("PYTHONPATH")) if p)
    # A numba cache of this run's own: numba checks a cached kernel against its own source
    # file only, so a kernel that inlines another module's (step_swarm) could otherwise come
    # from a cache older than that module.
    env["NUMBA_CACHE_DIR"] = str(numba_cache)
    # The engine's route from the first step: the fused kernels compiled in this process
    # on their cold cache, not in a child while the steps go the call-by-call way.
    env["SWARM_ENV_BACKGROUND_COMPILE"] = "0"
    res = subprocess.run([sys.executable, __file__, *args], env=env, capture_output=True,
                         text=True)
    if res.returncode != 0:
        raise RuntimeError(f"bench_kernels child failed:\n{res.stderr[-3000:]}")
    return json.loads(res.stdout)


def _describe(path: str) -> str:
    """The commit a checkout is at (its path if it is not a git checkout)."""
    res = subprocess.run(["git", "-C", path, "rev-parse", "--short", "HEAD"], capture_output=True,
                         text=True)
    return res.stdout.strip() if res.returncode == 0 else path


def _cpu() -> dict[str, Any]:
    """The CPU the kernels were compiled for, and which of their 8-lane vector paths it takes
    (:mod:`swarm_env.kernels._target`: the current tree's gates)."""
    from llvmlite import binding

    from swarm_env.kernels import _lanes, _simd

    return {"name": os.environ.get("NUMBA_CPU_NAME") or binding.get_host_cpu_name(),
            "compress_stores": bool(_simd.HAS_COMPRESS), "gathers": bool(_lanes.WIDE)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="100,1000", help="ARs per swarm, comma separated")
    ap.add_argument("--regimes", default="random,paper")
    ap.add_argument("--modes", default="split,engine")
    ap.add_argument("--steps", default="100,40",
                    help="steps recorded per recording: one figure, or one per size")
    ap.add_argument("--paper-from", type=int, default=150,
                    help="steps of the paper regime run before its recording starts")
    ap.add_argument("--repeats", type=int, default=5, help="timed replays per round")
    ap.add_argument("--against", default=None,
                    help="directory holding another swarm_env package to replay alongside")
    ap.add_argument("--rounds", type=int, default=3,
                    help="with --against: alternating subprocess rounds per implementation")
    ap.add_argument("--cache", default=None, help="directory for the recordings (default: a temp dir)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--record", nargs=6, metavar=("REGIME", "N", "STEPS", "MODE", "PATH", "SKIP"),
                    help=argparse.SUPPRESS)
    ap.add_argument("--replay", nargs="+", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.record:
        regime, n, steps, mode, path, skip = args.record
        print(json.dumps(record(regime, int(n), int(steps), mode, Path(path), int(skip))))
        return 0
    if args.replay:
        print(json.dumps(_child(args.replay, args.repeats)))
        return 0
    try:
        sizes = [int(s) for s in args.sizes.split(",") if s.strip()]
        steps = [int(s) for s in args.steps.split(",") if s.strip()]
    except ValueError:
        print(f"error: --sizes and --steps must be integers, got {args.sizes!r}, {args.steps!r}",
              file=sys.stderr)
        return 2
    if len(steps) == 1:
        steps = steps * len(sizes)
    regimes = [r.strip() for r in args.regimes.split(",") if r.strip()]
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    if (not sizes or min(sizes) < 2 or not regimes or not set(regimes) <= set(REGIMES)
            or not modes or not set(modes) <= set(MODES) or len(steps) != len(sizes)
            or min(steps) < 1 or args.repeats < 1 or args.rounds < 1 or args.paper_from < 0):
        print(f"error: --sizes >= 2, --regimes from {REGIMES}, --modes from {MODES}, --steps >= 1 "
              "(one, or one per size), --repeats and --rounds >= 1, --paper-from >= 0",
              file=sys.stderr)
        return 2
    if args.against is not None and not (Path(args.against) / "swarm_env" / "__init__.py").is_file():
        print(f"error: --against {args.against!r} holds no swarm_env package", file=sys.stderr)
        return 2
    against = None if args.against is None else str(Path(args.against).resolve())
    tmp = None
    if args.cache is None:
        tmp = tempfile.TemporaryDirectory(prefix="bench_kernels_")
        cache = Path(tmp.name)
    else:
        cache = Path(args.cache)
        cache.mkdir(parents=True, exist_ok=True)
    numba_tmp = tempfile.TemporaryDirectory(prefix="bench_kernels_numba_")
    caches = {"current": Path(numba_tmp.name) / "current", "against": Path(numba_tmp.name) / "against"}
    paths = []
    for n, n_steps in zip(sizes, steps):
        for regime in regimes:
            skip = args.paper_from if regime == "paper" else 0
            for mode in modes:
                p = cache / f"{regime}-n{n}-{mode}-{skip}+{n_steps}.npz"
                if not p.exists():
                    # Made by the reference implementation: the outputs both replays must match.
                    ncalls = _run(against, ["--record", regime, str(n), str(n_steps), mode, str(p),
                                            str(skip)], caches["against" if against else "current"])
                    print(f"recorded {p.name}: {ncalls} kernel calls", file=sys.stderr, flush=True)
                paths.append(str(p))
    impls = {"current": None} if against is None else {"against": against, "current": None}
    results: dict[str, dict[str, dict]] = {k: {} for k in impls}
    for _ in range(args.rounds if against else 1):
        for name, impl in impls.items():
            replays = _run(impl, ["--replay", *paths, "--repeats", str(args.repeats)], caches[name])
            for p, res in replays.items():
                slot = results[name].setdefault(p, {"times": None, "problems": []})
                slot["times"] = (res["times"] if slot["times"] is None else
                                 [a + b for a, b in zip(slot["times"], res["times"])])
                slot["problems"] = sorted(set(slot["problems"]) | set(res["problems"]))
    failed = False
    report = []
    for p in paths:
        name = Path(p).stem
        rec = Recording(Path(p))
        print(f"\n{name}  (µs per swarm-step: per call the median of the replays, summed)")
        cur = phases(rec, results["current"][p]["times"])
        old = phases(rec, results["against"][p]["times"]) if against else None
        for impl, r in results.items():
            if r[p]["problems"]:
                failed = True
                print(f"  NOT BYTE-IDENTICAL ({impl}): {len(r[p]['problems'])} calls, first: "
                      f"{r[p]['problems'][0]}")
        for ph in sorted(cur, key=lambda ph: (ph == "total", -cur[ph])):
            if old is not None:
                print(f"  {ph:22s} {old[ph]:10.1f} -> {cur[ph]:10.1f}  "
                      f"{old[ph] / cur[ph] if cur[ph] else float('nan'):5.2f}x")
            else:
                print(f"  {ph:22s} {cur[ph]:10.1f}")
        report.append({"recording": name, "current": cur, "against": old,
                       "identical": not any(r[p]["problems"] for r in results.values())})
    print("\nbyte identity: " + ("FAILED" if failed else
                                 "every result and argument after every call identical"))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"against": None if against is None else _describe(against),
                       "current": _describe(str(Path(__file__).resolve().parents[1])),
                       "repeats": args.repeats * (args.rounds if against else 1),
                       "cpu": _cpu(),
                       "recordings": report}, fh, indent=2)
    if tmp is not None:
        tmp.cleanup()
    numba_tmp.cleanup()
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
