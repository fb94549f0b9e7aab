"""The compiled kernels replayed on recorded inputs: per-phase time and byte identity.

A recording runs a paper-sphere env for ``--steps`` steps and keeps every
kernel call the engine makes (the attributes of ``swarm_env._kernels``):
its arguments before the call, its arguments after it and its results, each
array copied. Two regimes, at each N of ``--sizes``:

* ``random``: every action component uniform in [-1, 1] (every AR moves, about
  a quarter switch their sensor on and a quarter off at each step);
* ``paper``: the paper's Algorithm 1 (``swarm_env.policies.paper.PaperPolicy``).

Each is recorded in two modes (the engine keeps its routes bit-identical):

* ``engine``: the calls the engine makes, which for a plain swarm that the dense
  proximity pass serves (N <= 512) are the fused step, ``move_begin`` and
  ``step_swarm``, the whole step in one compiled call;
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
and a phase's figure is the median over the replays of its microseconds per
swarm-step. ``--against DIR`` also replays through the ``swarm_env`` package
found in ``DIR`` (a worktree of an earlier commit whose kernels take the same
arguments), alternating subprocess rounds of both on the same recordings, so
that load from other processes hits both alike; the recordings are then made
with ``DIR``'s kernels, the reference both replays must reproduce.

Usage::

    python benchmarks/bench_kernels.py [--sizes 100,1000] [--regimes random,paper]
        [--modes split,engine] [--steps 100] [--skip 0] [--repeats 5] [--against DIR] [--rounds 3]
        [--cache DIR] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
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


def _flatten(x: Any, arrays: dict[str, np.ndarray], ids: dict[int, str], prefix: str) -> Any:
    """A JSON description of ``x``; its arrays go to ``arrays`` under fresh keys."""
    if isinstance(x, np.ndarray):
        if id(x) not in ids:
            ids[id(x)] = f"{prefix}{len(arrays)}"
            arrays[ids[id(x)]] = x
        return {"a": ids[id(x)]}
    if isinstance(x, tuple):
        return {"t": [_flatten(v, arrays, ids, prefix) for v in x]}
    if x is None:
        return {"n": 0}
    if isinstance(x, (bool, np.bool_)):
        return {"b": bool(x)}
    if isinstance(x, (int, np.integer)):
        return {"i": int(x)}
    if isinstance(x, (float, np.floating)):
        return {"f": float(x).hex()}
    raise TypeError(f"cannot record a kernel argument of type {type(x).__name__}")


def _unflatten(d: dict, arrays: Any, cache: dict[str, np.ndarray]) -> Any:
    (kind, v), = d.items()
    if kind == "a":
        if v not in cache:
            cache[v] = arrays[v]
        return cache[v]
    if kind == "t":
        return tuple(_unflatten(e, arrays, cache) for e in v)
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

    env = swarm_env.parallel_env(scenario="paper-sphere", n_agents=n, max_steps=10**9,
                                 terminate_on_cover=False)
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

    def recorder(name: str, fn: Any) -> Any:
        def call(*args: Any) -> Any:
            if state["step"] < 0:
                return fn(*args)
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
    arrays: dict[str, np.ndarray] = {}
    meta = []
    for c, (name, before, after, out) in enumerate(calls):
        meta.append({"name": name, "step": step_of[c],
                     "before": _flatten(before, arrays, {}, f"c{c}b"),
                     "after": _flatten(after, arrays, {}, f"c{c}a"),
                     "out": _flatten(out, arrays, {}, f"c{c}o")})
    n_steps = step_of[-1] + 1 if step_of else 0
    head = {"regime": regime, "n": n, "mode": mode, "steps": n_steps, "calls": meta}
    np.savez(path, __meta__=np.frombuffer(json.dumps(head).encode(), np.uint8), **arrays)
    env.close()
    return len(calls)


class Recording:
    """A recording read back: ``calls`` of (name, before, after, out), and ``steps``."""

    def __init__(self, path: Path):
        data = np.load(path)
        head = json.loads(bytes(data["__meta__"]).decode())
        self.regime, self.n, self.mode, self.steps = (head["regime"], head["n"], head["mode"],
                                                      head["steps"])
        self.calls = []
        for c in head["calls"]:
            cache: dict[str, np.ndarray] = {}
            self.calls.append((c["name"], _unflatten(c["before"], data, cache),
                               _unflatten(c["after"], data, {}), _unflatten(c["out"], data, {})))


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


def replay(rec: Recording, repeats: int) -> tuple[dict[str, list[float]], list[str]]:
    """Replay ``rec`` ``repeats`` times (at least once, untimed, to check it).

    Returns
    -------
    phases : dict of list of float
        Per kernel name (and ``total``), the µs per swarm-step of each timed replay.
    problems : list of str
        Each call whose results or arguments after it differ from the recording.
    """
    from swarm_env import _kernels

    problems: list[str] = []
    phases: dict[str, list[float]] = {}
    for r in range(repeats + 1):
        spent: dict[str, int] = {}
        for c, (name, before, after, out) in enumerate(rec.calls):
            args = _copy(before, {})
            fn = getattr(_kernels, name)
            t0 = time.perf_counter_ns()
            got = fn(*args)
            spent[name] = spent.get(name, 0) + time.perf_counter_ns() - t0
            if r == 0:
                bad = ([f"result{p}" for p in mismatches(got, out)]
                       + [f"argument{p}" for p in mismatches(args, after)])
                if bad:
                    problems.append(f"call {c} ({name}): {', '.join(bad)}")
        if r == 0:
            continue  # the first replay compiles and checks; the others are timed
        per = max(rec.steps, 1) * 1e3
        for name, ns in spent.items():
            phases.setdefault(name, []).append(ns / per)
        phases.setdefault("total", []).append(sum(spent.values()) / per)
    return phases, problems


# ------------------------------------------------------------------ driver
def _child(paths: list[str], repeats: int) -> dict:
    out = {}
    for p in paths:
        phases, problems = replay(Recording(Path(p)), repeats)
        out[p] = {"phases": phases, "problems": problems}
    return out


def _run(impl: str | None, args: list[str]) -> dict:
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join(p for p in (impl, root, env.get("PYTHONPATH")) if p)
    res = subprocess.run([sys.executable, __file__, *args], env=env, capture_output=True,
                         text=True)
    if res.returncode != 0:
        raise RuntimeError(f"bench_kernels child failed:\n{res.stderr[-3000:]}")
    return json.loads(res.stdout)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="100,1000", help="ARs per swarm, comma separated")
    ap.add_argument("--regimes", default="random,paper")
    ap.add_argument("--modes", default="split,engine")
    ap.add_argument("--steps", type=int, default=100, help="steps recorded per recording")
    ap.add_argument("--skip", type=int, default=0,
                    help="steps run before the recording starts (the paper regime deploys later)")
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
    except ValueError:
        print(f"error: --sizes must be integers, got {args.sizes!r}", file=sys.stderr)
        return 2
    regimes = [r.strip() for r in args.regimes.split(",") if r.strip()]
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    if (not sizes or min(sizes) < 2 or not regimes or not set(regimes) <= set(REGIMES)
            or not modes or not set(modes) <= set(MODES) or args.steps < 1 or args.repeats < 1
            or args.rounds < 1 or args.skip < 0):
        print(f"error: --sizes >= 2, --regimes from {REGIMES}, --modes from {MODES}, "
              "--steps, --repeats and --rounds >= 1, --skip >= 0", file=sys.stderr)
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
    paths = []
    for n in sizes:
        for regime in regimes:
            for mode in modes:
                p = cache / f"{regime}-n{n}-{mode}-{args.skip}+{args.steps}.npz"
                if not p.exists():
                    # Made by the reference implementation: the outputs both replays must match.
                    ncalls = _run(against, ["--record", regime, str(n), str(args.steps), mode, str(p),
                                            str(args.skip)])
                    print(f"recorded {p.name}: {ncalls} kernel calls", file=sys.stderr, flush=True)
                paths.append(str(p))
    impls = {"current": None} if against is None else {"against": against, "current": None}
    results: dict[str, dict[str, dict]] = {k: {} for k in impls}
    for _ in range(args.rounds if against else 1):
        for name, impl in impls.items():
            for p, res in _run(impl, ["--replay", *paths, "--repeats", str(args.repeats)]).items():
                slot = results[name].setdefault(p, {"phases": {}, "problems": []})
                for ph, vals in res["phases"].items():
                    slot["phases"].setdefault(ph, []).extend(vals)
                slot["problems"] = sorted(set(slot["problems"]) | set(res["problems"]))
    failed = False
    report = []
    for p in paths:
        name = Path(p).stem
        print(f"\n{name}  (µs per swarm-step, median of the replays)")
        cur = results["current"][p]
        old = results["against"][p] if against else None
        for impl, r in results.items():
            if r[p]["problems"]:
                failed = True
                print(f"  NOT BYTE-IDENTICAL ({impl}): {len(r[p]['problems'])} calls, first: "
                      f"{r[p]['problems'][0]}")
        rows = sorted(cur["phases"], key=lambda ph: (ph == "total", -statistics.median(cur["phases"][ph])))
        for ph in rows:
            new = statistics.median(cur["phases"][ph])
            if old is not None and ph in old["phases"]:
                was = statistics.median(old["phases"][ph])
                print(f"  {ph:22s} {was:10.1f} -> {new:10.1f}  {was / new if new else float('nan'):5.2f}x")
            else:
                print(f"  {ph:22s} {new:10.1f}")
        report.append({"recording": name,
                       "current": {ph: statistics.median(v) for ph, v in cur["phases"].items()},
                       "against": None if old is None else
                       {ph: statistics.median(v) for ph, v in old["phases"].items()},
                       "identical": not any(r[p]["problems"] for r in results.values())})
    print("\nbyte identity: " + ("FAILED" if failed else
                                 "every result and argument after every call identical"))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=2)
    if tmp is not None:
        tmp.cleanup()
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
