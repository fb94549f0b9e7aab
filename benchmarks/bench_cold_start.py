"""The wait of a first run from a freshly installed wheel: no numba cache, another directory.

For each source tree (this checkout, and ``--against PATH`` if given), builds
the wheel as ``make wheel`` does (a tree with ``swarm_env/kernels/portable.py``
gets its portable kernel tier first, built in a copy of its sources; the
tier's build time is printed; ``--no-portable`` builds the wheel without it),
installs it into a fresh virtual environment (``--no-deps``: the
dependencies are read from the environment running this script, through a
``.pth`` line, so nothing is downloaded), and runs, from an empty directory,
``swarm-env evaluate --policy paper --max-steps 1 --no-progress``: import,
set-up, the paper-sphere reset, one episode step and the report. Its wall
time bounds from above the wait before the first step; the moment that step
begins is also taken (the bench's own launcher script wraps the env's
``step`` to note it), from the launch of the process. Before each repeat the
installed package's numba cache (its ``__pycache__`` folders; the shipped
tier stays) is deleted, and the child processes that a previous run left
compiling are waited for, so every repeat starts as a fresh install does.

Prints the median time until the first episode step, the wall time and the
CPU time of ``--repeats`` runs per tree.

Usage::

    python benchmarks/bench_cold_start.py [--repeats 3] [--against PATH] [--no-portable] [--json PATH]
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import sysconfig
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


# What a wheel is built from (as tests/test_packaging.py copies them).
SOURCES = ("pyproject.toml", "README.md", "LICENSE", "swarm_env", "policies", "baselines")


def _with_tier(tree: str, work: str) -> tuple[str, float]:
    """A copy of ``tree``'s sources under ``work`` with its portable kernel tier built in;
    returns (the copy, the tier's build time in s)."""
    src = os.path.join(work, "src")
    os.makedirs(src)
    for name in SOURCES:
        path = os.path.join(tree, name)
        if os.path.isdir(path):
            shutil.copytree(path, os.path.join(src, name),
                            ignore=shutil.ignore_patterns("__pycache__", "*.egg-info", "_portable"))
        elif os.path.exists(path):
            shutil.copy2(path, os.path.join(src, name))
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["PYTHONPATH"] = src
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "swarm_env.kernels.portable"], cwd=src, env=env, check=True,
                   capture_output=True)
    return src, time.perf_counter() - t0


def _install(tree: str, work: str, portable: bool = True) -> tuple[str, str, float | None]:
    """The wheel of ``tree`` (with its portable tier, where it has one and ``portable``) in a fresh
    venv under ``work``; returns (swarm-env script, package dir, the tier's build time or None)."""
    wheels = os.path.join(work, "wheel")
    built = None
    if portable and os.path.isfile(os.path.join(tree, "swarm_env", "kernels", "portable.py")):
        tree, built = _with_tier(tree, work)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", wheels, tree],
                   check=True, capture_output=True)
    venv = os.path.join(work, "venv")
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", venv], check=True)
    py = os.path.join(venv, "bin", "python")
    site = subprocess.run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          check=True, capture_output=True, text=True).stdout.strip()
    (wheel,) = glob.glob(os.path.join(wheels, "*.whl"))
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", site, wheel],
                   check=True, capture_output=True)
    with open(os.path.join(site, "zz_deps.pth"), "w") as f:
        f.write(sysconfig.get_paths()["purelib"] + "\n")
    script = os.path.join(venv, "bin", "swarm-env")
    with open(script, "w") as f:
        f.write(f"#!{py}\n{_LAUNCHER}")
    os.chmod(script, 0o755)
    return script, os.path.join(site, "swarm_env"), built


# The console script, plus a note of the moment the first episode step begins: the env's
# step is wrapped (by this launcher only, not the package) to write time.time() to $COLD_MARK.
_LAUNCHER = """import importlib, os, sys, time
_env = importlib.import_module("swarm_env.env")  # (the package's `env` is a function)
_step = _env.SwarmEnv.step
def _first_step(self, actions):
    _env.SwarmEnv.step = _step
    with open(os.environ["COLD_MARK"], "w") as f:
        f.write(repr(time.time()))
    return _step(self, actions)
_env.SwarmEnv.step = _first_step
from swarm_env._cli import main
sys.exit(main())
"""


def _wait_for_children() -> None:
    """Wait for background compiles (swarm_env.kernels._background) a run left behind."""
    while subprocess.run(["pgrep", "-f", "swarm_env background compile"],
                         capture_output=True).returncode == 0:
        time.sleep(0.5)


def _cold_run(script: str, package: str, cwd: str) -> tuple[float, float, float]:
    """(wall s, CPU s, s until the first episode step begins) of one evaluate run on an empty
    cache."""
    _wait_for_children()
    for path in glob.glob(os.path.join(package, "**", "__pycache__", "*.nb[ic]"), recursive=True):
        os.unlink(path)
    mark = os.path.join(cwd, "first-step")
    if os.path.exists(mark):
        os.unlink(mark)
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "PYTHONPATH")}
    env["COLD_MARK"] = mark
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.time()
    t0 = time.perf_counter()
    res = subprocess.run([script, "evaluate", "--policy", "paper", "--max-steps", "1", "--no-progress"],
                         cwd=cwd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if res.returncode != 0:
        raise RuntimeError(f"evaluate failed ({res.returncode}): {res.stderr[-2000:]}")
    with open(mark) as f:
        first = float(f.read()) - start
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime), first


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--against", metavar="PATH", help="another source tree (e.g. a git worktree of "
                    "the previous release), measured in the same run")
    ap.add_argument("--no-portable", action="store_true",
                    help="build the wheels without the portable kernel tier")
    ap.add_argument("--json", metavar="PATH", help="write the results here")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        print("error: --repeats must be >= 1", file=sys.stderr)
        return 2
    if args.against and not os.path.isfile(os.path.join(args.against, "pyproject.toml")):
        print(f"error: --against {args.against!r} is not a source tree (no pyproject.toml)",
              file=sys.stderr)
        return 2
    trees = {"this tree": ROOT}
    if args.against:
        trees["against"] = os.path.abspath(args.against)
    results = {}
    with tempfile.TemporaryDirectory(prefix="swarm-cold-") as tmp:
        installs, tiers = {}, {}
        for label, tree in trees.items():
            work = os.path.join(tmp, label.replace(" ", "-"))
            os.makedirs(work)
            *installs[label], tiers[label] = _install(tree, work, not args.no_portable)
            if tiers[label] is not None:
                print(f"{label}: portable kernel tier built in {tiers[label]:.0f} s", flush=True)
        cwd = os.path.join(tmp, "elsewhere")
        os.makedirs(cwd)
        runs: dict[str, list[tuple[float, float, float]]] = {label: [] for label in trees}
        for _ in range(args.repeats):
            for label in trees:  # interleaved: the machine's load hits both alike
                runs[label].append(_cold_run(*installs[label], cwd))
        _wait_for_children()
        shutil.rmtree(tmp, ignore_errors=True)
    for label, rs in runs.items():
        wall = statistics.median(r[0] for r in rs)
        cpu = statistics.median(r[1] for r in rs)
        first = statistics.median(r[2] for r in rs)
        results[label] = {"wall_s": wall, "cpu_s": cpu, "first_step_s": first,
                          "walls": [r[0] for r in rs], "first_steps": [r[2] for r in rs],
                          "portable_tier": tiers[label] is not None, "tier_build_s": tiers[label]}
        print(f"{label}: first run of `swarm-env evaluate --policy paper --max-steps 1` from a fresh "
              f"wheel: first episode step after {first:.1f} s, done after {wall:.1f} s wall, "
              f"{cpu:.1f} s CPU (median of {len(rs)}; "
              f"{'with' if tiers[label] is not None else 'without'} the portable kernel tier)")
    if args.against:
        r = results["this tree"]["wall_s"] / results["against"]["wall_s"]
        f = results["this tree"]["first_step_s"] / results["against"]["first_step_s"]
        print(f"this tree / against: {r:.2f}x wall, {f:.2f}x until the first step")
    out = {"repeats": args.repeats, "cores": os.cpu_count(), "results": results}
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
