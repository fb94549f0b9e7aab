"""Score controllers on the swarm env and reproduce the paper's Section 6.

Examples
--------
::

    python evaluate.py --policy paper                      # paper-sphere, paper's figures beside ours
    python evaluate.py --policy paper --scenario all --episodes 5 --json out.json
    python evaluate.py --policy all --scenario all --markdown table.md --plot runs/fig.png
    python evaluate.py --policy paper --shape my_part.stl --rsc 20 --plot part.png
    python evaluate.py --policy paper --baseline tests/data/paper_baseline.json   # CI guard
    python evaluate.py --policy paper --replay runs/sphere.html   # interactive 3D replay (browser)
    python evaluate.py --policy paper --video runs/sphere.mp4 --video-fps 20 --video-duration 15

Every episode runs through :func:`run_episode` (reusable from tests and
benchmarks, like SB3's ``evaluate_policy``): the env is wrapped in
:class:`swarm_env.wrappers.MetricsRecorder`, the policy acts only through
``env.step``, and one JSON-ready record comes back.

Scenarios are the registered ``swarm_env.Scenario`` s (``--scenario NAME``)
or a user's own (``--scenario module:Class``); a scenario's timeline of world
events runs inside the env (:mod:`swarm_env.scenario`). Two presets are
multi-phase, their next event applied once the formation is complete (no
frontierPt left, some shapePt or coverage):

* ``shape-change``: sphere -> box -> two boxes (Sections 6.1.2-6.1.3); after
  each formation the next shape is given (``set_shape``);
* ``failures``: after the sphere is formed, 20 % of the deployed ARs (never
  the leader) are destroyed at random (seeded), then Algorithm 3 covers the
  holes with the ARs still waiting at the leader. The random draw is repeated
  (seeded) until the survivors stay one network, as Section 5 assumes (the
  ``N_h`` ARs left in the shape form a tree T); ``failure_partitioned`` in the
  phase record says when no such draw was found.

Exit status: 0 on success, 1 when ``--baseline`` found a regression, 2 for a
usage or input error (unknown policy/scenario, bad mesh file, bad numbers).
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import inspect
import json
import math
import os
import sys
import time
from collections.abc import Callable, Container, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from swarm_env.scenario import (
    EVENT_SCENARIOS,
    PAPER_SCENARIOS,
    Event,
    Scenario,
    choose_failures,
    formed,
    get_scenario,
    scenario_names,
)

__all__ = [
    "PAPER_SCENARIOS",
    "EVENT_SCENARIOS",
    "PAPER_FIGURES",
    "Event",
    "Scenario",
    "choose_failures",
    "EpisodeOutcome",
    "InputError",
    "make_scenario",
    "scenario_choices",
    "resolve_policy",
    "run_episode",
    "play_episode",
    "evaluate",
    "compare_to_baseline",
    "results_table",
    "plot_formation",
    "plot_coverage",
    "write_replays",
    "write_videos",
    "main",
]


# Section 6 of the paper (its Table 1 of parameters was lost): ARs that maneuvered
# to cover the shape, simulated time to cover it, MATLAB wall time, figures.
PAPER_FIGURES: dict[str, dict[str, Any]] = {
    "paper-sphere": {"ars_moved": 66, "completion_time_s": 4115.0, "matlab_wall_s": 42.0,
                     "figures": "2-3"},
    "paper-sphere-rsc70": {"ars_moved": 34, "completion_time_s": 2323.0, "matlab_wall_s": 17.0,
                           "figures": "4-5"},
    "paper-box": {"ars_moved": 32, "completion_time_s": 1689.0, "matlab_wall_s": 16.0,
                  "figures": "6-7"},
    "paper-two-boxes": {"ars_moved": 46, "completion_time_s": 3116.0, "matlab_wall_s": 26.0,
                        "figures": "8-9"},
}

# Regressions are judged with this relative tolerance unless --tolerance says otherwise.
DEFAULT_TOLERANCE = 0.02
_PROGRESS_EVERY = 200  # steps between progress-bar postfix updates

# Metrics the baseline comparison guards: (key, direction that is worse).
_GUARDED = (("coverage", "lower"), ("min_connected_fraction", "lower"),
            ("connected_all_steps", "false"), ("completion_time_s", "higher"),
            ("ars_moved", "higher"))


class InputError(ValueError):
    """A problem with what the user asked for (reported in one line, exit status 2)."""


# ------------------------------------------------------------------ scenarios
def scenario_choices() -> list[str]:
    """Every name ``--scenario`` accepts (besides ``all`` and ``module:Class``), paper ones first."""
    return list(dict.fromkeys([*PAPER_SCENARIOS, *EVENT_SCENARIOS, *scenario_names()]))


def make_scenario(name: str) -> Scenario:
    """The :class:`~swarm_env.Scenario` of a registered name or ``module:Class``."""
    if ":" not in name and name not in scenario_names():
        raise InputError(f"unknown scenario {name!r}; allowed: {', '.join(scenario_choices())}, "
                         "module:Class or all")
    try:
        return get_scenario(name)
    except (ValueError, TypeError) as exc:
        raise InputError(str(exc)) from None


def _as_scenario(spec: Any) -> Scenario:
    from swarm_env.config import SwarmConfig

    if isinstance(spec, (Scenario, type)):
        return get_scenario(spec)
    if isinstance(spec, str):
        return make_scenario(spec)
    if isinstance(spec, SwarmConfig):
        cfg = {f.name: getattr(spec, f.name) for f in dataclasses.fields(spec) if f.name != "scenario"}
        return Scenario(spec.scenario.name if spec.scenario is not None else "custom", cfg,
                        spec.scenario.events if spec.scenario is not None else ())
    if isinstance(spec, Mapping):
        cfg = dict(spec)
        base = cfg.pop("scenario", None)
        if base is None:
            return Scenario("custom", cfg)
        return make_scenario(base).with_overrides(**cfg) if isinstance(base, str) else \
            get_scenario(base).with_overrides(**cfg)
    raise TypeError(f"scenario must be a name, Scenario, SwarmConfig or dict of config keys, got "
                    f"{type(spec).__name__}")


# ------------------------------------------------------------------- policies
def _policy_class(name: str) -> type:
    """Import the class behind a registry name or a ``module:Class`` spec."""
    from policies import POLICIES

    spec = POLICIES.get(name, name)
    if ":" not in spec:
        raise InputError(f"unknown policy {name!r}; allowed: {', '.join(POLICIES)}, all, or "
                         "module:Class")
    module, _, cls = spec.partition(":")
    try:
        mod = importlib.import_module(module)
    except ImportError as exc:
        raise InputError(f"policy {name!r} could not be loaded ({module}): {exc}") from None
    try:
        return getattr(mod, cls)
    except AttributeError:
        raise InputError(f"policy {name!r}: module {module} has no {cls}") from None


def resolve_policy(name: str, model: str | None = None) -> Any:
    """Construct a policy by registry name (or ``module:Class``), passing ``model`` if it takes one."""
    cls = _policy_class(name)
    kwargs: dict[str, Any] = {}
    if model is not None:
        try:
            params = inspect.signature(cls).parameters
        except (TypeError, ValueError):
            params = {}
        key = next((k for k in ("model", "model_path", "path") if k in params), None)
        if key is None:
            raise InputError(f"policy {name!r} takes no model file; drop --model")
        kwargs[key] = model
    try:
        return cls(**kwargs)
    except (ValueError, OSError) as exc:
        raise InputError(f"policy {name!r}: {exc}") from None
    except TypeError as exc:
        if model is None and "model" in str(exc):
            raise InputError(f"policy {name!r} needs --model PATH ({exc})") from None
        raise


def _policy_label(policy: Any, name: str | None) -> str:
    if name is not None:
        return name
    label = getattr(policy, "name", None)
    return label if isinstance(label, str) and label != "policy" else type(policy).__name__


# ------------------------------------------------------------------- episodes
@dataclass
class EpisodeOutcome:
    """A finished episode: the JSON record and the recorder (series, positions, env)."""

    record: dict
    recorder: Any = field(repr=False)


def play_episode(policy: Any, scenario: Any = "paper-sphere", seed: int = 0, *,
                 overrides: Mapping[str, Any] | None = None, policy_name: str | None = None,
                 record_positions: bool = False, positions_every: int = 1,
                 progress: Callable[[dict, bool], None] | None = None,
                 replay: bool = False) -> EpisodeOutcome:
    """Run one episode and keep the recorder (for plots); see :func:`run_episode`.

    ``progress(info, final)`` is called every few hundred steps with the team
    info (``final`` False) and once at the episode's end (``final`` True).
    With ``replay`` the env is also wrapped in :class:`swarm_env.wrappers.RecordReplay`
    (``outcome.recorder.env``), for :func:`write_replays`.
    """
    import swarm_env
    from swarm_env.wrappers import MetricsRecorder, RecordReplay

    if isinstance(policy, str):
        policy_name = policy_name or policy
        policy = resolve_policy(policy)
    sc = _as_scenario(scenario).with_overrides(**(overrides or {}))
    t0 = time.perf_counter()
    try:
        # The scenario's timeline (shape changes, failures) runs inside the env.
        env = swarm_env.parallel_env(scenario=sc)
        rec = MetricsRecorder(RecordReplay(env) if replay else env, record_positions=record_positions,
                              positions_every=positions_every)
        obs, _ = rec.reset(seed=seed)
        policy.reset(env, seed=seed)
    except ValueError as exc:
        # Configuration problems (bad numbers, an undeployable swarm) surface here.
        raise InputError(str(exc)) from None
    from policies import run_episode as run_loop

    def report(_: Any) -> None:
        info = rec.last_info
        if progress is not None and info is not None and info["step"] % _PROGRESS_EVERY == 0:
            progress(info, False)

    seen = run_loop(rec, policy, on_step=report if progress is not None else None, observations=obs)
    info = seen[-1] if seen else None
    summary = rec.summary()
    if env.agents:
        outcome = "running"
    elif summary["truncated"]:
        outcome = "truncated"
    else:
        outcome = "formed" if info is not None and formed(info) else "terminated"
    if progress is not None and info is not None:
        progress(info, True)  # the episode's last state, whatever the redraw rate
    wall = time.perf_counter() - t0
    cfg = env.config
    record = {
        "scenario": sc.name,
        "policy": _policy_label(policy, policy_name),
        "seed": int(seed),
        "n_agents": int(cfg.n_agents),
        "r_sc": float(cfg.r_sc),
        "noise": float(cfg.noise),
        "dt": float(cfg.dt),
        "max_speed": cfg.max_speed if isinstance(cfg.max_speed, float) else list(cfg.max_speed),
        "outcome": outcome,
        **summary,
        "wall_time_s": wall,
    }
    if sc.name in PAPER_FIGURES:
        record["paper"] = {k: v for k, v in PAPER_FIGURES[sc.name].items() if k != "figures"}
    return EpisodeOutcome(_json_ready(record), rec)


def run_episode(policy: Any, scenario: Any = "paper-sphere", seed: int = 0, **kwargs: Any) -> dict:
    """Run one episode of ``policy`` and return its metrics record.

    Parameters
    ----------
    policy : Policy or str
        A policy object (``reset(env, seed)``, ``act(obs)``) or a registry name.
    scenario : str, Scenario, SwarmConfig or dict
        A name from :func:`scenario_choices` (``shape-change`` and ``failures``
        included), or env config keywords.
    seed : int
        Seeds the env (deployment, noise, coverage sample), the policy and the
        failure draw.
    **kwargs
        ``overrides`` (config keys on top of the scenario), ``policy_name``,
        ``record_positions``, ``positions_every``, ``progress`` (called with the
        team info every few hundred steps), ``replay``.

    Returns
    -------
    dict
        JSON-ready: scenario, policy, seed, n_agents, r_sc, noise, dt,
        max_speed, outcome (``"formed"``: no frontierPt left, in the last phase;
        ``"truncated"``: max_steps reached; ``"terminated"``: every AR gone),
        the :meth:`MetricsRecorder.summary` keys (coverage, coverage_stderr,
        connected_all_steps, min_connected_fraction, completion_time_s,
        rendezvous_time_s, ars_moved, total_path_m, steps, phases, ...),
        wall_time_s, and ``paper`` (its figures) for the paper's scenarios.
    """
    return play_episode(policy, scenario, seed, **kwargs).record


def evaluate(policies: Mapping[str, Any], scenarios: Sequence[Scenario], seeds: Sequence[int], *,
             plot_groups: bool = False, positions_every: int = 1, show_progress: bool = True,
             replay: bool = False, skip: Container[tuple] = (),
             on_outcome: Callable[[EpisodeOutcome], None] | None = None) -> list[EpisodeOutcome]:
    """Run every policy on every scenario for every seed (policy-major order).

    With ``plot_groups`` the first episode of each (policy, scenario) keeps its
    positions for :func:`plot_formation`; the others keep only their series.
    With ``replay`` every episode is recorded for :func:`write_replays`.
    Episodes whose :func:`episode_key` is in ``skip`` are not run (``--resume``);
    ``on_outcome`` is called with each outcome as soon as its episode ends.
    """
    from tqdm import tqdm

    runs = [(p, s, seed) for p in policies for s in scenarios for seed in seeds
            if episode_key(p, s.name, seed) not in skip]
    out: list[EpisodeOutcome] = []
    with tqdm(total=len(runs), unit="episode", delay=1.0, file=sys.stderr, dynamic_ncols=True,
              disable=not show_progress) as bar:
        for name, sc, seed in runs:
            bar.set_description(f"{name} {sc.name} seed {seed}", refresh=False)

            last = [time.monotonic()]

            def progress(info: dict, final: bool = False, bar=bar, last=last) -> None:
                # At most one redraw a second (a log file gets a line per
                # redraw), and the episode's end.
                now = time.monotonic()
                if final or now - last[0] >= 1.0:
                    last[0] = now
                    bar.set_postfix_str(f"t={info['t']:.0f}s cov={info['coverage']:.3f}")

            first = seeds.index(seed) == 0
            out.append(play_episode(policies[name], sc, seed, policy_name=name,
                                    record_positions=plot_groups and first,
                                    positions_every=positions_every, progress=progress,
                                    replay=replay))
            if on_outcome is not None:
                on_outcome(out[-1])
            bar.update(1)
    return out


# --------------------------------------------------------------------- sweeps
# Records of a sweep: --json PATH is written whole at the end; while the sweep
# runs, each finished episode is appended to PATH + _PART_SUFFIX (JSON lines:
# a header {"sweep": ...} then one record a line, flushed), which --resume reads
# back, so a killed sweep continues where it stopped.
_PART_SUFFIX = ".part"

# One policy object per (name, model) and worker process, as the serial loop
# reuses one per name: learned policies load their model once, not per episode.
_WORKER_POLICIES: dict[tuple[str, str | None], Any] = {}


def episode_key(policy: str, scenario: str, seed: int) -> tuple[str, str, int]:
    """The identity of one episode of a sweep: (scenario, policy, seed), as its record has them."""
    return scenario, policy, int(seed)


def sweep_episode(policy: str, model: str | None, scenario: Any, seed: int,
                  overrides: Mapping[str, Any] | None = None) -> dict:
    """One episode's record, for a worker process (Ray task); a top-level function so it pickles.

    Parameters
    ----------
    policy : str
        Registry name or ``module:Class`` (constructed here, by :func:`resolve_policy`).
    model : str or None
        Model file of a learned policy; it must exist on the worker's machine.
    scenario : str, Scenario or dict
        As :func:`run_episode` takes it (a Scenario pickles with its config).
    seed : int
        The episode's seed.
    overrides : mapping, optional
        Config keys on top of the scenario.

    Returns
    -------
    dict
        The :func:`run_episode` record, or ``{"input_error": message}`` for an
        :class:`InputError`: the driver may hold another copy of this module
        (``__main__``), whose InputError class would not match this one.
    """
    try:
        obj = _WORKER_POLICIES.get((policy, model))
        if obj is None:
            obj = _WORKER_POLICIES[(policy, model)] = resolve_policy(policy, model)
        return play_episode(obj, scenario, seed, overrides=overrides, policy_name=policy).record
    except InputError as exc:
        return {"input_error": str(exc)}


def parse_grid(items: Sequence[str]) -> dict[str, list[Any]]:
    """``--grid KEY=V1,V2,...`` items as {key: values}; values parsed as JSON, else strings.

    ``noise=0,0.5,1`` gives [0, 0.5, 1]; ``max_speed=[1,2,3],[2,4,6]`` two lists;
    ``shape=sphere,box`` two strings.
    """
    out: dict[str, list[Any]] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key or not raw.strip():
            raise InputError(f"--grid {item!r} is invalid: allowed KEY=V1,V2,...")
        if key in out:
            raise InputError(f"--grid {key} is given twice: give its values in one --grid")
        try:
            values = json.loads("[" + raw + "]")
        except json.JSONDecodeError:
            values = _split(raw)
        if len(values) != len({json.dumps(v, sort_keys=True) for v in values}):
            raise InputError(f"--grid {item!r} repeats a value")
        out[key] = values
    return out


def expand_grid(scenarios: Sequence[Scenario], grid: Mapping[str, Sequence[Any]]) -> list[Scenario]:
    """One scenario per (scenario, grid cell), cells the cartesian product of ``grid`` in its order.

    A cell's scenario is named ``NAME[k1=v1,k2=v2]`` (the name records, tables,
    baselines and ``--resume`` go by) and has the cell's keys on top of its config.
    """
    import itertools

    if not grid:
        return list(scenarios)
    keys = list(grid)
    out = []
    for sc in scenarios:
        for values in itertools.product(*(grid[k] for k in keys)):
            cell = dict(zip(keys, values))
            label = ",".join(f"{k}={v if isinstance(v, str) else json.dumps(v)}" for k, v in cell.items())
            variant = sc.with_config({**sc.config, **cell})
            variant.name = f"{sc.name}[{label}]"
            out.append(variant)
    return out


def run_parallel(runs: Sequence[tuple[str, str | None, Scenario, int]], workers: int, *,
                 address: str | None = None, show_progress: bool = True,
                 on_record: Callable[[dict], None] | None = None) -> list[dict]:
    """Run episodes on Ray, at most ``2 * workers`` in flight; records in the order of ``runs``.

    Parameters
    ----------
    runs : sequence of (policy name, model, scenario, seed)
        The episodes, each run by :func:`sweep_episode` in a Ray task of one CPU.
    workers : int
        A local Ray instance of this many CPUs is started (``ray.init(num_cpus=workers)``)
        unless ``address`` names a running cluster, whose CPUs then share the tasks.
    address : str, optional
        ``ray.init(address=...)``: ``auto``, ``HOST:PORT`` of ``ray start --head``,
        or ``ray://HOST:10001``.
    show_progress : bool
        A progress bar over the episodes (stderr).
    on_record : callable, optional
        Called with each record as soon as its episode ends (in completion order).

    Returns
    -------
    list of dict
        The records, ``runs[k]``'s at ``k`` whatever order they finished in.
    """
    import logging

    from tqdm import tqdm

    ray = _import_ray(workers)
    import evaluate as this  # by its import name, not __main__: Ray pickles the task by reference

    started = not ray.is_initialized()
    if started:
        kwargs: dict[str, Any] = {"address": address} if address else {"num_cpus": workers}
        try:
            ray.init(include_dashboard=False, logging_level=logging.WARNING, **kwargs)
        except (ConnectionError, ValueError, RuntimeError) as exc:
            raise InputError(f"Ray could not start ({'--ray-address ' + address if address else 'local'}):"
                             f" {' '.join(str(exc).split())}") from None
    task = ray.remote(num_cpus=1)(this.sweep_episode)
    records: list[dict | None] = [None] * len(runs)
    pending: dict[Any, int] = {}
    queue = iter(enumerate(runs))
    try:
        with tqdm(total=len(runs), unit="episode", delay=1.0, file=sys.stderr, dynamic_ncols=True,
                  disable=not show_progress) as bar:
            while True:
                while len(pending) < 2 * workers:
                    nxt = next(queue, None)
                    if nxt is None:
                        break
                    k, (name, model, sc, seed) = nxt
                    pending[task.remote(name, model, sc, seed)] = k
                if not pending:
                    break
                ready, _ = ray.wait(list(pending), num_returns=1)
                for ref in ready:
                    k = pending.pop(ref)
                    rec = ray.get(ref)
                    if "input_error" in rec:
                        raise InputError(rec["input_error"])
                    records[k] = rec
                    if on_record is not None:
                        on_record(rec)
                    bar.set_description(f"{rec['policy']} {rec['scenario']} seed {rec['seed']}",
                                        refresh=False)
                    bar.update(1)
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
        if started:
            ray.shutdown()
    return records  # type: ignore[return-value]


def _import_ray(workers: int) -> Any:
    try:
        import ray
    except ImportError:
        raise InputError(f"--workers {workers} needs Ray, which is not installed: "
                         "pip install -e '.[ray]'") from None
    return ray


def _settings(config: Mapping[str, Any]) -> dict[str, Any]:
    """A scenario's config as JSON (objects such as meshes by their type): what ``--resume`` compares."""
    def plain(v: Any) -> Any:
        if v is None or isinstance(v, (str, bool, int, float, np.integer, np.floating)):
            return _json_ready(v)
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        if isinstance(v, Mapping):
            return {str(k): plain(x) for k, x in v.items()}
        return f"<{type(v).__name__}>"

    return {str(k): plain(v) for k, v in sorted(config.items())}


def _read_previous(path: str, sweep: Mapping[str, Any]) -> tuple[dict[tuple, dict], dict[str, Any]]:
    """The records of ``path`` and of its ``.part`` file, by :func:`episode_key` (``--resume``).

    Either may be missing; a record of the ``.part`` file wins over the same
    episode's in ``path``; a last ``.part`` line cut short by a kill is ignored.
    A scenario both sweeps ran must have the same config in both (``sweep``:
    scenario name -> :func:`_settings`). Returns the records and the earlier
    sweep's settings.
    """
    found: dict[tuple, dict] = {}
    written: dict[str, Any] = {}
    if os.path.exists(path):
        try:
            with open(path, encoding="utf-8") as fh:
                data = json.load(fh)
        except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise InputError(f"--resume: {path!r} is not readable JSON: "
                             f"{' '.join(str(exc).split())}") from None
        if not isinstance(data, dict) or not isinstance(data.get("results"), list):
            raise InputError(f"--resume: {path!r} has no \"results\" list")
        written.update(_check_sweep(path, data.get("sweep"), sweep))
        found.update((_key(r), r) for r in data["results"] if isinstance(r, dict))
    part = path + _PART_SUFFIX
    if os.path.exists(part):
        with open(part, encoding="utf-8") as fh:
            lines = fh.read().split("\n")
        rows = []
        for k, line in enumerate(lines):
            if not line.strip():
                continue
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                if k < len(lines) - 1 and any(rest.strip() for rest in lines[k + 1:]):
                    raise InputError(f"--resume: {part!r} line {k + 1} is not JSON") from None
        if rows:
            written.update(_check_sweep(part, rows[0].get("sweep") if isinstance(rows[0], dict)
                                        else None, sweep))
            found.update((_key(r), r) for r in rows[1:] if isinstance(r, dict))
    return found, written


def _check_sweep(path: str, written: Any, sweep: Mapping[str, Any]) -> dict[str, Any]:
    if not isinstance(written, dict):
        raise InputError(f"--resume: {path!r} has no sweep settings (written before --resume "
                         "existed?): drop --resume or give another --json")
    for name in written.keys() & sweep.keys():
        if written[name] != sweep[name]:
            old = written[name] if isinstance(written[name], dict) else {}
            changed = sorted(k for k in old.keys() | sweep[name].keys() if old.get(k) != sweep[name].get(k))
            raise InputError(f"--resume: {path!r} ran scenario {name!r} with other settings "
                             f"({', '.join(changed)}): drop --resume or give another --json")
    return written


class _PartFile:
    """The ``.part`` JSON-lines file of a running sweep (see ``_PART_SUFFIX``)."""

    def __init__(self, path: str, sweep: Mapping[str, Any], resume: bool):
        self.path = path
        _ensure_dir(path)
        keep = 0
        if resume and os.path.exists(path):
            # Up to the last whole line: a record cut short by a kill is dropped (and run again).
            with open(path, "rb") as fh:
                keep = fh.read().rfind(b"\n") + 1
        self.fh = open(path, "r+b" if keep else "wb")
        if keep:
            self.fh.truncate(keep)
            self.fh.seek(keep)
        else:
            self.write({"sweep": dict(sweep)})

    def write(self, record: Mapping[str, Any]) -> None:
        self.fh.write((json.dumps(record, allow_nan=False) + "\n").encode())
        self.fh.flush()

    def close(self, remove: bool) -> None:
        self.fh.close()
        if remove:
            os.unlink(self.path)


# -------------------------------------------------------------- JSON and tables
def _json_ready(obj: Any) -> Any:
    """Plain JSON types; NaN and inf become None."""
    if isinstance(obj, Mapping):
        return {str(k): _json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_ready(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.ndarray):
        return _json_ready(obj.tolist())
    return obj


def load_results(path: str) -> list[dict]:
    """The records of a ``--json`` file (``{"results": [...]}``)."""
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except FileNotFoundError:
        raise InputError(f"baseline file {path!r} does not exist") from None
    except (OSError, json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise InputError(f"baseline file {path!r} is not readable JSON: "
                         f"{' '.join(str(exc).split())}") from None
    if not isinstance(data, dict) or not isinstance(data.get("results"), list):
        raise InputError(f"baseline file {path!r} has no \"results\" list")
    for k, rec in enumerate(data["results"]):
        problem = _baseline_record_problem(rec)
        if problem:
            raise InputError(f"baseline file {path!r}: results[{k}] {problem}")
    return data["results"]


def _baseline_record_problem(rec: Any) -> str | None:
    """What is wrong with one baseline record, or None.

    The comparison trusts these types: a NaN coverage would never compare as
    lower (no regression), a string would raise TypeError mid-report.
    """
    if not isinstance(rec, dict):
        return f"is {type(rec).__name__}: allowed an object (one run's record)"
    for key, kind in (("scenario", str), ("policy", str), ("seed", int)):
        value = rec.get(key)
        if not isinstance(value, kind) or isinstance(value, bool):
            return f"{key}={_short(value)} is invalid: allowed {'an integer' if kind is int else 'a string'}"
    for metric, worse in _GUARDED:
        value = rec.get(metric)
        if value is None:
            continue
        if worse == "false":
            if not isinstance(value, bool):
                return f"{metric}={_short(value)} is invalid: allowed true, false or null"
        elif isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            return f"{metric}={_short(value)} is invalid: allowed a finite number or null"
    return None


def _short(value: Any) -> str:
    text = json.dumps(value) if isinstance(value, (str, list, dict, bool)) or value is None \
        else repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _key(rec: Mapping[str, Any]) -> tuple:
    return rec.get("scenario"), rec.get("policy"), rec.get("seed")


def compare_to_baseline(records: Iterable[Mapping[str, Any]], baseline: Iterable[Mapping[str, Any]],
                        tolerance: float = DEFAULT_TOLERANCE) -> tuple[list[str], int]:
    """Regressions of ``records`` against ``baseline`` (matched by scenario/policy/seed).

    A metric regressed when coverage or min_connected_fraction fell below
    ``old * (1 - tolerance)``, connected_all_steps went from true to false,
    completion_time_s grew above ``old * (1 + tolerance)`` (or is now None),
    or ars_moved grew above ``old * (1 + tolerance)``.

    Returns
    -------
    regressions : list of str
        One line per regressed metric, naming it.
    matched : int
        Records that had a baseline counterpart.
    """
    if not (np.isfinite(tolerance) and tolerance >= 0):
        raise InputError(f"tolerance={tolerance!r} is invalid: allowed a number >= 0")
    base = {_key(r): r for r in baseline}
    lines: list[str] = []
    matched = 0
    for rec in records:
        old = base.get(_key(rec))
        if old is None:
            continue
        matched += 1
        where = "scenario={} policy={} seed={}".format(*_key(rec))
        for metric, worse in _GUARDED:
            if metric not in old or metric not in rec or old[metric] is None:
                continue
            a, b = old[metric], rec[metric]
            if worse == "false":
                if a and not b:
                    lines.append(f"{where}: {metric} became false (baseline: true)")
            elif b is None:
                lines.append(f"{where}: {metric} is now None (baseline: {a:g})")
            elif worse == "lower" and b < a * (1.0 - tolerance):
                lines.append(f"{where}: {metric} dropped {a:.6g} -> {b:.6g} "
                             f"(more than {tolerance:.0%})")
            elif worse == "higher" and b > a * (1.0 + tolerance):
                lines.append(f"{where}: {metric} grew {a:.6g} -> {b:.6g} "
                             f"(more than {tolerance:.0%})")
    return lines, matched


def _fmt_mean(vals: list[float], fmt: str) -> str:
    return format(float(np.mean(vals)), fmt) if vals else "—"


def results_table(records: Sequence[Mapping[str, Any]]) -> str:
    """A Markdown table, one row per (policy, scenario), means over the episodes.

    Paper columns show the paper's figures where the scenario is one of its four.
    """
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for r in records:
        groups.setdefault((r["policy"], r["scenario"]), []).append(r)
    head = ["policy", "scenario", "episodes", "coverage", "connected every step",
            "min connected frac.", "completion time (s)", "paper time (s)", "ARs moved",
            "paper ARs moved", "path (m)", "wall (s)"]
    rows = [head, ["---"] * len(head)]
    for (pol, scen), rs in groups.items():
        e = len(rs)
        cov = [r["coverage"] for r in rs]
        done = [r["completion_time_s"] for r in rs if r.get("completion_time_s") is not None]
        comp = _fmt_mean(done, ".0f") + (f" ({len(done)}/{e} done)" if 0 < len(done) < e else "")
        if not done:
            comp = "never"
        moved = [r["ars_moved"] for r in rs]
        paper = PAPER_FIGURES.get(scen, {})
        rows.append([
            pol, scen, str(e),
            f"{np.mean(cov):.4f}" + (f" (min {min(cov):.4f})" if e > 1 else ""),
            f"{sum(bool(r['connected_all_steps']) for r in rs)}/{e}",
            _fmt_mean([r["min_connected_fraction"] for r in rs
                       if r.get("min_connected_fraction") is not None], ".3f"),
            comp,
            f"{paper['completion_time_s']:.0f}" if paper else "—",
            (f"{np.mean(moved):.1f} (max {max(moved)})" if e > 1 else str(moved[0])),
            str(paper["ars_moved"]) if paper else "—",
            _fmt_mean([r["total_path_m"] for r in rs], ".0f"),
            _fmt_mean([r["wall_time_s"] for r in rs], ".2f"),
        ])
    widths = [max(len(row[c]) for row in rows) for c in range(len(head))]
    rows[1] = ["-" * w for w in widths]
    return "\n".join("| " + " | ".join(c.ljust(w) for c, w in zip(row, widths)) + " |" for row in rows)


# ---------------------------------------------------------------------- plots
def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_formation(outcomes: Sequence[EpisodeOutcome], path: str) -> str:
    """Figures 2-9 of the paper: each maneuvering AR's path and the final positions, with the shape.

    One 3D panel per outcome (rows: policies, columns: scenarios). Paths are
    drawn from the last phase's rendezvous (or start) on, for the ARs that
    maneuvered in that phase; deployed ARs are blue diamonds, the leader a star.
    """
    from swarm_env.rendering import draw_swarm

    plt = _pyplot()
    pols = list(dict.fromkeys(o.record["policy"] for o in outcomes))
    scens = list(dict.fromkeys(o.record["scenario"] for o in outcomes))
    # Rows are policies; a single policy's scenarios wrap after three panels.
    ncol = len(scens) if len(pols) > 1 else min(3, len(scens))
    nrow = len(pols) * -(-len(scens) // ncol)
    fig = plt.figure(figsize=(4.6 * ncol, 4.4 * nrow), dpi=100)
    for o in outcomes:
        rec, r = o.record, o.recorder
        env = r.unwrapped
        w = env.world
        panel = pols.index(rec["policy"]) * len(scens) + scens.index(rec["scenario"])
        ax = fig.add_subplot(nrow, ncol, panel + 1, projection="3d")
        trails = moved = None
        if r.record_positions:
            idx, pos = r.positions()
            last = r.phases[-1]
            first = last["rdv_index"] if last["rdv_index"] is not None else last["start"]
            keep = idx >= first
            trails = pos[keep].astype(np.float64) if keep.sum() > 1 else None
            moved = last["moved"] & w.alive
        done = rec["completion_time_s"]
        when = f"covered at {done:.0f} s" if done is not None else f"not covered ({rec['t_end_s']:.0f} s)"
        title = (f"{rec['policy']} / {rec['scenario']} (seed {rec['seed']})\n"
                 f"coverage {rec['coverage']:.3f}, {rec['ars_moved']} ARs moved, {when}")
        draw_swarm(ax, env.shape, w.pos, w.alive, w.sensing, None, trails, moved, title=title)
    fig.tight_layout()
    _ensure_dir(path)
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_coverage(outcomes: Sequence[EpisodeOutcome], path: str) -> str:
    """Coverage over simulated time, one panel per scenario, one line per policy (first seed)."""
    plt = _pyplot()
    scens = list(dict.fromkeys(o.record["scenario"] for o in outcomes))
    ncol = min(3, len(scens))
    nrow = -(-len(scens) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.0 * ncol, 3.6 * nrow), squeeze=False, dpi=100)
    seen: set[tuple[str, str]] = set()
    targets = {o.record["scenario"]: o.recorder.coverage_target for o in outcomes}
    for o in outcomes:
        key = (o.record["policy"], o.record["scenario"])
        if key in seen:
            continue
        seen.add(key)
        s = o.recorder.series()
        ax = axes.flat[scens.index(key[1])]
        ax.plot(s["t"], s["coverage"], label=key[0], linewidth=1.2)
    for k, ax in enumerate(axes.flat):
        if k >= len(scens):
            ax.axis("off")
            continue
        ax.axhline(targets.get(scens[k], 0.99), color="0.5", linestyle=":", linewidth=0.8)
        ax.set_title(scens[k], fontsize=10)
        ax.set_xlabel("simulated time [s]")
        ax.set_ylabel("coverage")
        ax.set_ylim(-0.02, 1.02)
        ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    _ensure_dir(path)
    fig.savefig(path)
    plt.close(fig)
    return path


def write_replays(outcomes: Sequence[EpisodeOutcome], path: str) -> list[str]:
    """Write each recorded episode as a self-contained HTML replay (see ``RecordReplay``).

    One outcome goes to ``path``; several to ``<stem>-<policy>-<scenario>-s<seed><ext>``.

    Returns
    -------
    list of str
        The files written.
    """
    out = []
    for o, target, replay in _recorded(outcomes, path, ".html"):
        rec = o.record
        done = rec["completion_time_s"]
        when = f"covered at {done:.0f} s" if done is not None else f"not covered ({rec['t_end_s']:.0f} s)"
        title = (f"{rec['policy']} / {rec['scenario']} (seed {rec['seed']}, N = {rec['n_agents']}): "
                 f"coverage {rec['coverage']:.3f}, {rec['ars_moved']} ARs moved, {when}")
        # The chart shows the recorder's coverage (the record's figure), not the env's cheaper estimate.
        replay.write_html(target, title=title, series=o.recorder.series())
        out.append(target)
    return out


def write_videos(outcomes: Sequence[EpisodeOutcome], path: str, fps: float = 15.0,
                 duration: float = 10.0) -> list[str]:
    """Write each recorded episode as a GIF or MP4 animation (see :func:`swarm_env.video.write_video`).

    Names as :func:`write_replays`; ``fps`` frames per second, ``duration`` seconds each.

    Returns
    -------
    list of str
        The files written.
    """
    from swarm_env.video import write_video

    out = []
    for o, target, replay in _recorded(outcomes, path, ".mp4"):
        rec = o.record
        write_video(replay, target, fps=fps, duration=duration,
                    title=f"{rec['policy']} / {rec['scenario']} (seed {rec['seed']})")
        out.append(target)
    return out


def _recorded(outcomes: Sequence[EpisodeOutcome], path: str, default_ext: str):
    """(outcome, file name, its RecordReplay) of each outcome: ``path`` for one, else numbered."""
    from swarm_env.wrappers import RecordReplay

    stem, ext = os.path.splitext(path)
    for o in outcomes:
        env = o.recorder
        while not isinstance(env, RecordReplay):
            env = getattr(env, "env", None)
            if env is None:
                raise ValueError("an outcome was not recorded: run it with replay=True")
        rec = o.record
        target = path if len(outcomes) == 1 else (
            f"{stem}-{rec['policy']}-{rec['scenario']}-s{rec['seed']}{ext or default_ext}".replace(":", "_"))
        yield o, target, env


def _ensure_dir(path: str) -> None:
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)


# ------------------------------------------------------------------------ CLI
@dataclass
class Args:
    """Command-line arguments of ``evaluate.py`` (each field's help is its metadata)."""

    policy: str = field(default="paper", metadata={"help": (
        "registry name (see policies.POLICIES), a comma-separated list, 'all' (every policy that "
        "can be constructed; ppo only with --model, rllib never: name it), or module:Class for your "
        "own controller")})
    scenario: str | None = field(default=None, metadata={"help": (
        "scenario name, comma-separated list, or 'all' (the four paper scenarios, shape-change "
        "and failures); default paper-sphere")})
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
    model: str | None = field(default=None, metadata={"help": "model file for learned policies (ppo)"})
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


_METAVARS = {"shape": "MESH_FILE", "json": "PATH", "markdown": "PATH", "plot": "PATH", "replay": "PATH",
             "video": "PATH", "video_fps": "FPS", "video_duration": "SECONDS",
             "baseline": "PATH", "model": "PATH", "n_agents": "N", "rsc": "R", "noise": "SIGMA",
             "seed": "S", "episodes": "E", "tolerance": "T", "max_steps": "STEPS", "policy": "NAME",
             "scenario": "NAME", "workers": "N", "ray_address": "ADDR"}


def build_parser() -> argparse.ArgumentParser:
    """The CLI parser, one option per field of :class:`Args`; its errors are one line, exit 2."""
    from swarm_env._cli import OneLineParser

    doc = __doc__ or ""  # empty under python -OO
    examples = ""
    if "Examples" in doc and "Every episode" in doc:
        examples = doc[doc.index("Examples"):doc.index("Every episode")].replace("::\n", "")
    parser = OneLineParser(
        prog="evaluate.py", description=doc.split("\n\n")[0] or None,
        epilog=examples + "Exit status: 0 ok, 1 regression against --baseline, 2 input error.",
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
                            metavar=_METAVARS.get(f.name, f.name.upper()))
    return parser


def _split(value: str) -> list[str]:
    return [v.strip() for v in value.split(",") if v.strip()]


def _policies_from_args(args: argparse.Namespace) -> dict[str, Any]:
    from policies import POLICIES

    names = _split(args.policy)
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
        if len(names) > 1 and model is not None and not _takes_model(name):
            model = None
        out[name] = resolve_policy(name, model)
    return out


def _takes_model(name: str) -> bool:
    try:
        cls = _policy_class(name)
    except InputError:
        return False
    params = inspect.signature(cls).parameters
    return any(k in params for k in ("model", "model_path", "path"))


def _config_pairs(items: Sequence[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise InputError(f"--config {item!r} is invalid: allowed KEY=VALUE")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        out[key.strip()] = value
    return out


def _scenarios_from_args(args: argparse.Namespace) -> list[Scenario]:
    from swarm_env.geometry import as_shape

    overrides = _config_pairs(args.config or [])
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
        names = _split("paper-sphere" if args.scenario is None else args.scenario)
        if not names:
            raise InputError(f"--scenario {args.scenario!r} names no scenario; allowed: "
                             f"{', '.join(scenario_choices())} or all (comma-separated)")
        if names == ["all"]:
            names = [*PAPER_SCENARIOS, *EVENT_SCENARIOS]
        scenarios = [make_scenario(n) for n in names]
    # Not with_overrides: it drops None values, and --config KEY=null must be kept.
    out = [s.with_config({**s.config, **overrides}) for s in scenarios]
    grid = parse_grid(args.grid or [])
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


def _validate(args: argparse.Namespace) -> None:
    if args.episodes < 1:
        raise InputError(f"--episodes={args.episodes} is invalid: allowed an integer >= 1")
    if args.seed < 0:
        raise InputError(f"--seed={args.seed} is invalid: allowed an integer >= 0")
    if not (math.isfinite(args.tolerance) and args.tolerance >= 0):
        raise InputError(f"--tolerance={args.tolerance} is invalid: allowed a number >= 0")
    if args.model is not None and not os.path.exists(args.model):
        raise InputError(f"model file {args.model!r} does not exist")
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
        _import_ray(args.workers)
    _check_outputs(args)


def _check_outputs(args: argparse.Namespace) -> None:
    """Every output path writable, checked before the first episode (nothing is written)."""
    from swarm_env._cli import check_output_file, plot_formats

    outputs = [("--json", args.json), ("--markdown", args.markdown), ("--plot", args.plot)]
    if args.plot:
        stem, ext = os.path.splitext(args.plot)
        formats = plot_formats()
        if ext and ext[1:].lower() not in formats:
            raise InputError(f"--plot {args.plot!r} has an unknown image format {ext!r}: allowed "
                             f"{', '.join('.' + f for f in formats)} (or no extension for .png)")
        outputs.append(("--plot", stem + "-coverage" + (ext or ".png")))
    for flag, path in outputs:
        if path:
            try:
                check_output_file(path, flag)
            except ValueError as exc:
                raise InputError(str(exc)) from None


def _run(args: argparse.Namespace) -> int:
    _validate(args)
    baseline = load_results(args.baseline) if args.baseline else None
    scenarios = _scenarios_from_args(args)
    policies = _policies_from_args(args)
    seeds = list(range(args.seed, args.seed + args.episodes))
    if args.video:
        from swarm_env.video import check_video_options

        try:  # before the episodes: a bad --video would otherwise fail only after them
            check_video_options(args.video, args.video_fps, args.video_duration)
        except (ValueError, ImportError) as exc:
            raise InputError(f"--video: {exc}") from None
    many = len(policies) * len(scenarios) > 1
    sweep = {s.name: _settings(s.config) for s in scenarios}
    done, old_sweep = _read_previous(args.json, sweep) if args.resume else ({}, {})
    part = _PartFile(args.json + _PART_SUFFIX, sweep, args.resume) if args.json else None
    keys = [episode_key(p, s.name, seed) for p in policies for s in scenarios for seed in seeds]
    try:
        if args.workers > 1:
            models = {name: args.model if _takes_model(name) else None for name in policies}
            runs = [(p, models[p], s, seed) for p in policies for s in scenarios for seed in seeds
                    if episode_key(p, s.name, seed) not in done]
            fresh = run_parallel(runs, args.workers, address=args.ray_address,
                                 show_progress=not args.no_progress,
                                 on_record=part.write if part is not None else None)
            outcomes = []
        else:
            outcomes = evaluate(policies, scenarios, seeds, plot_groups=args.plot is not None,
                                positions_every=10 if many else 1, show_progress=not args.no_progress,
                                replay=args.replay is not None or args.video is not None, skip=done,
                                on_outcome=(lambda o: part.write(o.record)) if part is not None else None)
            fresh = [o.record for o in outcomes]
    except BaseException:
        if part is not None:
            part.close(remove=False)  # kept for --resume
        raise
    by_key = {**done, **{_key(r): r for r in fresh}}
    # This sweep's records in its (policy, scenario, seed) order, then those of
    # an earlier sweep into the same file that this one did not ask for.
    wanted = set(keys)
    records = [by_key[k] for k in keys] + [r for k, r in done.items() if k not in wanted]
    table = results_table(records)
    print(table)
    if args.json:
        _ensure_dir(args.json)
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"results": records, "argv": sys.argv[1:] if args.argv is None else args.argv,
                       "sweep": {**old_sweep, **sweep}},
                      fh, indent=1, allow_nan=False)
            fh.write("\n")
        part.close(remove=True)
        print(f"wrote {args.json}")
    if args.markdown:
        _ensure_dir(args.markdown)
        with open(args.markdown, "w", encoding="utf-8") as fh:
            fh.write(table + "\n")
        print(f"wrote {args.markdown}")
    if args.plot:
        firsts = [o for o in outcomes if o.recorder.record_positions]
        print(f"wrote {plot_formation(firsts, args.plot)}")
        if many:
            stem, ext = os.path.splitext(args.plot)
            print(f"wrote {plot_coverage(outcomes, stem + '-coverage' + (ext or '.png'))}")
    if args.replay:
        for written in write_replays(outcomes, args.replay):
            print(f"wrote {written} ({os.path.getsize(written) / 1e6:.2f} MB)")
    if args.video:
        for written in write_videos(outcomes, args.video, args.video_fps, args.video_duration):
            print(f"wrote {written} ({os.path.getsize(written) / 1e6:.2f} MB)")
    if baseline is not None:
        lines, matched = compare_to_baseline(records, baseline, args.tolerance)
        if matched == 0:
            raise InputError(f"no record of this run matches the baseline {args.baseline!r} "
                             "by scenario/policy/seed")
        if lines:
            print(f"REGRESSION against {args.baseline} ({len(lines)} metric(s)):", file=sys.stderr)
            for line in lines:
                print("  " + line, file=sys.stderr)
            return 1
        print(f"baseline {args.baseline}: {matched} record(s) matched, no regression")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit status (0 ok, 1 regression, 2 input error)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = None if argv is None else list(argv)
    try:
        return _run(args)
    except InputError as exc:
        print(f"evaluate.py: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
