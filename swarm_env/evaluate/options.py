"""The command line of ``evaluate.py``: its arguments, and their checks before any episode runs."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from swarm_env.scenario import EVENT_SCENARIOS, PAPER_SCENARIOS, Scenario

from ._util import InputError, split_list
from .report import DEFAULT_TOLERANCE
from .specs import make_scenario, resolve_policy, scenario_choices, takes_model
from .sweep import expand_grid, import_ray, parse_grid

__all__ = ["Args", "build_parser", "validate", "scenarios_from_args", "policies_from_args", "print_lists",
           "output_paths", "check_ray_address", "EXIT_STATUS"]

EXIT_STATUS = """Exit status:
  0    ok
  1    a regression against --baseline
  2    a usage or input error (one line on stderr)
  3    your own code (--policy/--scenario module:Class) raised, or returned bad actions
       (one line, then its frames of the traceback)
  130  interrupted (Ctrl-C): the finished episodes are kept; rerun with --resume
"""

# Seconds the --ray-address check waits for a TCP connection to the cluster.
RAY_CONNECT_TIMEOUT_S = 5.0


@dataclass
class Args:
    """Command-line arguments of ``evaluate.py`` (each field's help is its metadata)."""

    policy: str = field(default="paper", metadata={"help": (
        "registry name (see swarm_env.registry.POLICIES), a comma-separated list, 'all' (every policy that "
        "can be constructed; ppo only with --model, rllib never: name it), 'list' (print the names), "
        "or module:Class (module looked for in the current directory first) or path/to/file.py:Class "
        "for your own controller")})
    scenario: str | None = field(default=None, metadata={"help": (
        "scenario name, comma-separated list, 'all' (the four paper scenarios, shape-change "
        "and failures), 'list' (print the names), module:Class or path/to/file.py:Class; "
        "default paper-sphere")})
    shape: str | None = field(default=None, metadata={"help": (
        "a watertight mesh file (STL, OBJ, PLY, ...) to cover instead of a scenario's shape")})
    n_agents: int | None = field(default=None, metadata={"help": "N, number of ARs"})
    rsc: float | None = field(default=None, metadata={"help": "r_sc, sensing/communication range (m)"})
    noise: float | None = field(default=None, metadata={"help": "process-noise strength N of Eq. (10) (m)"})
    max_steps: int | None = field(default=None, metadata={"help": "truncate episodes after this many steps"})
    seed: int = field(default=0, metadata={"help": "first seed; episodes use seed, seed+1, ..."})
    episodes: int = field(default=1, metadata={"help": "episodes (seeds) per policy and scenario"})
    json: str | None = field(default=None, metadata={"help": "write {\"results\": [...]} here"})
    markdown: str | None = field(default=None, metadata={"help": "write the results table here"})
    plot: str | None = field(default=None, metadata={"help": (
        "PNG of the paths and final positions (the paper's Figures 2-9); with several policies or "
        "scenarios also <stem>-coverage.png, coverage over time per policy")})
    replay: str | None = field(default=None, metadata={"help": (
        "write each episode as one self-contained interactive 3D replay (HTML, opens offline in a "
        "browser); with several episodes <stem>-<policy>-<scenario>-s<seed>.html")})
    video: str | None = field(default=None, metadata={"help": (
        "write each episode as an animation, .gif (Pillow) or .mp4 (needs imageio-ffmpeg: pip install "
        "'swarm-env[video]'); named as --replay")})
    video_fps: float = field(default=15.0, metadata={"help": "frames per second of --video"})
    video_duration: float = field(default=10.0, metadata={"help": (
        "length of each --video in seconds (the episode is spread over fps x duration frames)")})
    baseline: str | None = field(default=None, metadata={"help": (
        "JSON of an earlier run: exit 1 naming each metric that regressed")})
    tolerance: float = field(default=DEFAULT_TOLERANCE, metadata={"help": (
        "relative tolerance of the baseline comparison")})
    model: str | None = field(default=None, metadata={"help": (
        "model file for learned policies (ppo, ppo-residual; rllib: a checkpoint folder), or the name "
        "of a shipped model (swarm_env.models: curriculum-ppo, paper-sphere-bc, paper-residual-lloyd)")})
    config: list | None = field(default=None, metadata={"help": (
        "any other SwarmConfig key, as KEY=VALUE (VALUE parsed as JSON, else a string); "
        "repeatable, e.g. --config init_extent=20 --config coverage_samples=5000")})
    no_progress: bool = field(default=False, metadata={"help": "no progress bar"})
    grid: list | None = field(default=None, metadata={"help": (
        "sweep a SwarmConfig key over values, as KEY=V1,V2,... (values parsed as JSON, else strings): "
        "one cell per value, named SCENARIO[KEY=V]; repeatable, cells the cartesian product, e.g. "
        "--grid noise=0,0.5,1 --grid r_sc=20,30")})
    workers: int = field(default=1, metadata={"help": (
        "episodes run at once: 1 runs them here, one after another; N > 1 runs them on Ray "
        "(a local instance of N CPUs, or the cluster of --ray-address); needs pip install -e '.[ray]'")})
    ray_address: str | None = field(default=None, metadata={"help": (
        "with --workers N, the Ray cluster to run on (ray.init(address=...): auto, HOST:6379 of "
        "`ray start --head`, or ray://HOST:10001)")})
    resume: bool = field(default=False, metadata={"help": (
        "skip the episodes already in --json PATH or in PATH.part (the JSON lines a killed sweep "
        "left), run the others, and write PATH with all of them")})


METAVARS = {"shape": "MESH_FILE", "json": "PATH", "markdown": "PATH", "plot": "PATH", "replay": "PATH",
             "video": "PATH", "video_fps": "FPS", "video_duration": "SECONDS",
             "baseline": "PATH", "model": "PATH", "n_agents": "N", "rsc": "R", "noise": "SIGMA",
             "seed": "S", "episodes": "E", "tolerance": "T", "max_steps": "STEPS", "policy": "NAME",
             "scenario": "NAME", "workers": "N", "ray_address": "ADDR"}


def build_parser() -> argparse.ArgumentParser:
    """The CLI parser, one option per field of :class:`Args`; its errors are one line, exit 2."""
    from swarm_env._cli import OneLineParser

    doc = sys.modules[__package__].__doc__ or ""  # the package's (its examples); empty under python -OO
    examples = ""
    if "Examples" in doc and "Every episode" in doc:
        examples = doc[doc.index("Examples"):doc.index("Every episode")].replace("::\n", "")
    parser = OneLineParser(
        prog="evaluate.py", description=doc.split("\n\n")[0] or None,
        epilog=examples + EXIT_STATUS,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    for f in dataclasses.fields(Args):
        flag = "--" + f.name.replace("_", "-")
        text = f.metadata["help"]
        if f.type in ("bool", bool):
            parser.add_argument(flag, action="store_true", help=text)
            continue
        if f.type == "list | None":
            parser.add_argument(flag, action="append", default=None, help=text, metavar="KEY=VALUE")
            continue
        kind = {"int | None": int, "int": int, "float | None": float, "float": float}.get(str(f.type), str)
        if f.default is not None:
            text += f" (default: {f.default})"
        parser.add_argument(flag, type=kind, default=f.default, help=text,
                            metavar=METAVARS.get(f.name, f.name.upper()))
    return parser


def policies_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """The policies of ``--policy`` (a list, ``all`` or ``module:Class``), constructed, by name."""
    from swarm_env.registry import POLICIES

    names = split_list(args.policy)
    if not names:
        raise InputError("--policy is empty")
    out: dict[str, Any] = {}
    if names == ["all"]:
        for name in POLICIES:
            if name == "ppo" and args.model is None:
                print("evaluate.py: note: skipping policy 'ppo' (needs --model PATH)", file=sys.stderr)
                continue
            if name == "rllib":  # its model is a checkpoint folder, never the SB3 zip --model gives ppo
                print("evaluate.py: note: skipping policy 'rllib' (score it with --policy rllib --model "
                      "CHECKPOINT_DIR)", file=sys.stderr)
                continue
            try:
                out[name] = resolve_policy(name, args.model if name == "ppo" else None)
            except InputError as exc:
                print(f"evaluate.py: note: skipping: {exc}", file=sys.stderr)
        if not out:
            raise InputError("no registered policy could be constructed")
        return out
    # With several policies, --model goes to the learned ones only (those taking a model).
    for name in names:
        model = args.model
        if len(names) > 1 and model is not None and not takes_model(name):
            model = None
        out[name] = resolve_policy(name, model)
    return out


# Keys users try with --config/--grid that are options of their own.
_NOT_CONFIG = {"scenario": "give the scenarios as --scenario A,B",
               "seed": "give the seeds as --seed S --episodes E (seeds S, S+1, ...)"}

# At most this many episodes per policy and scenario (a typo such as 1e9 would exhaust memory).
MAX_EPISODES = 1_000_000


def print_lists(args: argparse.Namespace) -> bool:
    """``--policy list`` / ``--scenario list``: print the names (one a line); True when it did."""
    from swarm_env.registry import POLICIES

    asked = False
    if args.policy == "list":
        print("\n".join(POLICIES))
        asked = True
    if args.scenario == "list":
        print("\n".join(scenario_choices()))
        asked = True
    return asked


def config_pairs(items: Sequence[str]) -> dict[str, Any]:
    """``--config KEY=VALUE`` items as {key: value}; values parsed as JSON, else strings."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise InputError(f"--config {item!r} is invalid: allowed KEY=VALUE")
        name = key.strip()
        if name in _NOT_CONFIG:
            raise InputError(f"--config {item!r}: {name} is not a config key: {_NOT_CONFIG[name]}")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        out[key.strip()] = value
    return out


def scenarios_from_args(args: argparse.Namespace) -> list[Scenario]:
    """The scenarios (and grid cells) the arguments ask for, each with its config checked."""
    from swarm_env.geometry import as_shape

    overrides = config_pairs(args.config or [])
    # The dedicated flags override the same key given with --config only when
    # set (None means unset); set both ways to different values is an error.
    for flag, key, value in (("--n-agents", "n_agents", args.n_agents), ("--rsc", "r_sc", args.rsc),
                             ("--noise", "noise", args.noise),
                             ("--max-steps", "max_steps", args.max_steps)):
        if value is None:
            continue
        if key in overrides and overrides[key] != value:
            raise InputError(f"{flag} {value} and --config {key}={overrides[key]!r} disagree: "
                             "give one")
        overrides[key] = value
    if args.shape is not None:
        if args.scenario is not None:
            raise InputError("give either --scenario or --shape, not both")
        try:
            shape = as_shape(args.shape, "--shape")
        except ValueError as exc:
            raise InputError(str(exc)) from None
        name = "mesh:" + os.path.basename(args.shape)
        scenarios = [Scenario(name, {"shape": shape})]
    else:
        names = split_list("paper-sphere" if args.scenario is None else args.scenario)
        if not names:
            raise InputError(f"--scenario {args.scenario!r} names no scenario; allowed: "
                             f"{', '.join(scenario_choices())} or all (comma-separated)")
        if names == ["all"]:
            names = [*PAPER_SCENARIOS, *EVENT_SCENARIOS]
        scenarios = [make_scenario(n) for n in names]
    # Not with_overrides: it drops None values, and --config KEY=null must be kept.
    out = [s.with_config({**s.config, **overrides}) for s in scenarios]
    grid = parse_grid(args.grid or [])
    bad = sorted(grid.keys() & _NOT_CONFIG.keys())
    if bad:
        raise InputError(f"--grid {bad[0]}=...: {bad[0]} is not a config key: {_NOT_CONFIG[bad[0]]} "
                         "(crossed with the --grid keys)")
    for key in grid:
        if key in overrides:
            raise InputError(f"--grid {key} and a fixed {key} (--config or its own flag) both given: "
                             "give one")
    out = expand_grid(out, grid)
    from swarm_env.config import SwarmConfig

    for s in out:
        try:  # bad numbers: SwarmConfig's message names the parameter and its range
            SwarmConfig.from_kwargs(scenario=s)
        except ValueError as exc:
            raise InputError(str(exc)) from None
    return out


def validate(args: argparse.Namespace) -> None:
    """Raise :class:`InputError` for a bad number, a missing companion flag or an unwritable output."""
    for flag in ("--json", "--markdown", "--plot", "--replay", "--video", "--baseline", "--model",
                 "--shape"):
        if getattr(args, flag[2:]) == "":
            # An empty path reads as no path: the run would go on without writing (or reading) it.
            raise InputError(f"{flag} '' is an empty path: allowed a file path")
    if not 1 <= args.episodes <= MAX_EPISODES:
        raise InputError(f"--episodes={args.episodes} is invalid: allowed an integer in [1, {MAX_EPISODES}]")
    if args.seed < 0:
        raise InputError(f"--seed={args.seed} is invalid: allowed an integer >= 0")
    if not (math.isfinite(args.tolerance) and args.tolerance >= 0):
        raise InputError(f"--tolerance={args.tolerance} is invalid: allowed a number >= 0")
    if args.model is not None and not os.path.exists(args.model):
        from swarm_env.models import model_names

        if args.model not in model_names():
            raise InputError(f"model file {args.model!r} does not exist (nor is it a shipped model: "
                             f"{', '.join(model_names())})")
    if args.baseline is None and args.tolerance != DEFAULT_TOLERANCE:
        raise InputError("--tolerance needs --baseline PATH")
    if args.workers < 1:
        raise InputError(f"--workers={args.workers} is invalid: allowed an integer >= 1")
    if args.ray_address is not None and args.workers == 1:
        raise InputError("--ray-address needs --workers N (N > 1)")
    if args.resume and not args.json:
        raise InputError("--resume needs --json PATH (the file the sweep writes)")
    for flag, value in (("--plot", args.plot), ("--replay", args.replay), ("--video", args.video)):
        # Their pictures come from the recorders of episodes run in this process.
        if value and (args.workers > 1 or args.resume):
            raise InputError(f"{flag} needs every episode run here: not with --workers > 1 or --resume")
    if args.workers > 1:
        import_ray(args.workers)
        if args.ray_address is not None:
            check_ray_address(args.ray_address)
    check_outputs(args)


def check_ray_address(address: str, timeout: float = RAY_CONNECT_TIMEOUT_S) -> None:
    """Raise :class:`InputError` unless something answers at ``--ray-address`` within ``timeout`` s.

    ``ray.init`` retries an address nobody listens on for many minutes; a TCP
    connection tells at once. ``auto`` (Ray's own look-up) is left to Ray.
    """
    import socket

    if address == "auto" or address.startswith("local"):
        return
    hostport = address.split("://", 1)[1] if "://" in address else address
    hostport = hostport.split("/", 1)[0]
    host, sep, port = hostport.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise InputError(f"--ray-address {address!r} is invalid: allowed auto, HOST:PORT or "
                         "ray://HOST:PORT")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            pass
    except OSError as exc:
        why = "timed out" if isinstance(exc, TimeoutError) else (exc.strerror or str(exc))
        raise InputError(f"--ray-address {address!r}: no Ray cluster answers there ({why}; waited at "
                         f"most {timeout:g} s): start one with `ray start --head` or fix the address"
                         ) from None


def output_paths(args: argparse.Namespace) -> list[tuple[str, str]]:
    """The files this run writes, as ``(flag, path)``: ``--json`` (and its ``.part``), ``--markdown``,
    ``--plot`` (and its ``-coverage`` figure), ``--replay`` and ``--video`` (their first name)."""
    from .sweep import PART_SUFFIX

    out = []
    if args.json:
        out += [("--json", args.json), ("--json", args.json + PART_SUFFIX)]
    if args.markdown:
        out.append(("--markdown", args.markdown))
    if args.plot:
        stem, ext = os.path.splitext(args.plot)
        out += [("--plot", args.plot), ("--plot", stem + "-coverage" + (ext or ".png"))]
    for flag, path in (("--replay", args.replay), ("--video", args.video)):
        if path:
            out.append((flag, path))
    return out


def check_outputs(args: argparse.Namespace) -> None:
    """Every output path writable and distinct, checked before the first episode (nothing is written)."""
    from swarm_env._cli import check_output_file, plot_formats

    from .outputs import check_distinct

    if args.plot:
        stem, ext = os.path.splitext(args.plot)
        formats = plot_formats()
        if ext and ext[1:].lower() not in formats:
            raise InputError(f"--plot {args.plot!r} has an unknown image format {ext!r}: allowed "
                             f"{', '.join('.' + f for f in formats)} (or no extension for .png)")
    from .outputs import LOCK_SUFFIX

    outputs = output_paths(args)
    # Each output's lock (OutputLocks) is truncated at the start and deleted at the end: a file
    # at that path, written or read by this run, would be lost.
    locks = [(f"the lock of {flag} {path!r}", os.path.realpath(path) + LOCK_SUFFIX)
             for flag, path in outputs if path]
    check_distinct([*outputs, ("--model", args.model), ("--shape", args.shape), *locks])
    for flag, path in outputs:
        if path:
            try:
                check_output_file(path, flag)
            except ValueError as exc:
                raise InputError(str(exc)) from None
