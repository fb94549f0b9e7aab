"""Sweeps: ``--grid`` cells, ``--resume`` of a killed sweep, ``--workers N`` on Ray."""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from swarm_env.scenario import Scenario

from ._util import InputError, UserCodeError, ensure_dir, json_ready, record_key, split_list, user_traceback
from .episodes import play_episode
from .specs import resolve_policy

__all__ = ["PART_SUFFIX", "RAY_INIT_TIMEOUT_S", "sweep_episode",
           "parse_grid", "expand_grid", "run_parallel", "import_ray",
           "sweep_settings", "read_previous", "PartFile", "model_digest", "check_models"]

# Records of a sweep: --json PATH is written whole at the end; while the sweep
# runs, each finished episode is appended to PATH + PART_SUFFIX (JSON lines:
# a header {"sweep": ...} then one record a line, flushed), which --resume reads
# back, so a killed sweep continues where it stopped.
PART_SUFFIX = ".part"

# One policy object per (name, model) and worker process, as the serial loop
# reuses one per name: learned policies load their model once, not per episode.
_WORKER_POLICIES: dict[tuple[str, str | None], Any] = {}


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
        The :func:`run_episode` record, ``{"input_error": message}`` for an
        :class:`InputError`, or ``{"user_error": message, "brief": traceback}``
        when the user's own code raised: a plain dict crosses back to the
        driver whatever copy of this package the worker imported.
    """
    try:
        obj = _WORKER_POLICIES.get((policy, model))
        if obj is None:
            obj = _WORKER_POLICIES[(policy, model)] = resolve_policy(policy, model)
        return play_episode(obj, scenario, seed, overrides=overrides, policy_name=policy).record
    except InputError as exc:
        return {"input_error": str(exc)}
    except UserCodeError as exc:
        return {"user_error": str(exc), "brief": exc.brief}
    except Exception as exc:
        brief = user_traceback(exc)
        if brief is None:
            raise
        return {"user_error": f"user code raised {type(exc).__name__}: {' '.join(str(exc).split())}",
                "brief": brief}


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
            values = split_list(raw)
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

    ray = import_ray(workers)

    started = not ray.is_initialized()
    if started:
        kwargs: dict[str, Any] = {"address": address} if address else {"num_cpus": workers}
        where = "--ray-address " + address if address else "local"
        try:
            _init_within(ray, RAY_INIT_TIMEOUT_S if address else None, where,
                         include_dashboard=False, logging_level=logging.WARNING, **kwargs)
        except InputError:
            raise
        except (ConnectionError, ValueError, RuntimeError) as exc:
            raise InputError(f"Ray could not start ({where}): {' '.join(str(exc).split())}") from None
    task = ray.remote(num_cpus=1)(sweep_episode)  # pickled by reference (module name)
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
                    if "user_error" in rec:
                        raise UserCodeError(rec["user_error"], rec.get("brief", ""))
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


# Seconds ray.init may take to join the cluster of --ray-address (Ray itself retries for minutes
# when something that is not a Ray head answers there).
RAY_INIT_TIMEOUT_S = 30.0


def _init_within(ray: Any, timeout: float | None, where: str, **kwargs: Any) -> None:
    """``ray.init(**kwargs)``, given up (:class:`InputError`) after ``timeout`` seconds (None: no bound)."""
    if timeout is None:
        ray.init(**kwargs)
        return
    import threading

    failure: list[BaseException] = []

    def connect() -> None:
        try:
            ray.init(**kwargs)
        except BaseException as exc:  # noqa: BLE001 - handed to the caller's thread
            failure.append(exc)

    thread = threading.Thread(target=connect, name="ray-init", daemon=True)
    thread.start()
    thread.join(timeout)
    if thread.is_alive():
        raise InputError(f"Ray could not start ({where}): no Ray cluster joined within {timeout:g} s "
                         "(is a Ray head running there? `ray start --head` prints its address)")
    if failure:
        raise failure[0]


def import_ray(workers: int) -> Any:
    """The ``ray`` module; :class:`InputError` naming ``--workers`` and the extra when it is missing."""
    try:
        import ray
    except ImportError:
        raise InputError(f"--workers {workers} needs Ray, which is not installed: "
                         "pip install -e '.[ray]'") from None
    return ray


def _digest(value: Any) -> str:
    """A short SHA-256 of an object's content (arrays by bytes, meshes by vertices and faces)."""
    import hashlib

    h = hashlib.sha256()

    def feed(v: Any, depth: int = 0) -> None:
        if depth > 20:
            h.update(b"<deep>")
        elif isinstance(v, np.ndarray):
            h.update(f"{v.dtype.str}{v.shape}".encode())
            h.update(np.ascontiguousarray(v).tobytes())
        elif v is None or isinstance(v, (str, bool, int, float, np.integer, np.floating)):
            h.update(repr(json_ready(v)).encode())
        elif isinstance(v, (list, tuple)):
            h.update(b"[")
            for x in v:
                feed(x, depth + 1)
            h.update(b"]")
        elif isinstance(v, Mapping):
            h.update(b"{")
            for k in sorted(v, key=str):
                h.update(str(k).encode())
                feed(v[k], depth + 1)
            h.update(b"}")
        elif hasattr(v, "vertices") and hasattr(v, "faces"):  # a trimesh.Trimesh
            feed(np.asarray(v.vertices, dtype=np.float64), depth + 1)
            feed(np.asarray(v.faces, dtype=np.int64), depth + 1)
        elif callable(v) and hasattr(v, "__qualname__"):  # a function or class: by name and bytecode
            h.update(f"{getattr(v, '__module__', '')}.{v.__qualname__}".encode())
            code = getattr(v, "__code__", None)
            if code is not None:
                h.update(code.co_code)
        elif hasattr(v, "__dict__"):
            h.update(type(v).__qualname__.encode())
            # Public state only (caches are private); a mesh's source file name is not its content.
            feed({k: x for k, x in vars(v).items() if not k.startswith("_") and k != "source"}, depth + 1)
        else:
            h.update(repr(v).encode())

    feed(value)
    return h.hexdigest()[:16]


def model_digest(path: str) -> str:
    """A short SHA-256 of a model file's bytes (of every file, by relative path, for a folder)."""
    import hashlib

    h = hashlib.sha256()
    files = [path] if not os.path.isdir(path) else sorted(
        os.path.join(root, f) for root, _, names in os.walk(path) for f in names)
    for name in files:
        if os.path.isdir(path):
            h.update(os.path.relpath(name, path).encode() + b"\0")
        with open(name, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()[:16]


def check_models(path: str, done: Mapping[tuple, Mapping[str, Any]], digests: Mapping[str, str]) -> None:
    """Raise :class:`InputError` when ``--resume`` would keep a record of a policy run with another model.

    ``digests``: policy name -> :func:`model_digest` of this run's ``--model``;
    each kept record of that policy must have been stamped with the same one.
    """
    for rec in done.values():
        want = digests.get(rec.get("policy"))
        if want is not None and rec.get("model_sha256") != want:
            had = rec.get("model_sha256") or "none recorded"
            raise InputError(f"--resume: {path!r} ran policy {rec['policy']!r} with another --model "
                             f"({had}, now {want}): drop --resume or give another --json")


def sweep_settings(scenario: Scenario | Mapping[str, Any]) -> dict[str, Any]:
    """A scenario's full config as JSON: what ``--resume`` and ``--baseline`` compare.

    Plain values as they are; objects (shapes, meshes, arrays) as their type and
    a hash of their content, so two meshes of the same file name differ and the
    same mesh read from two file names does not. A scenario's timeline of
    events is the key ``events`` (when it has any).

    Parameters
    ----------
    scenario : Scenario or mapping
        A scenario, or a bare config mapping.
    """
    config = scenario.config if isinstance(scenario, Scenario) else scenario
    events = tuple(scenario.events) if isinstance(scenario, Scenario) else ()

    def plain(v: Any) -> Any:
        if v is None or isinstance(v, (str, bool, int, float, np.integer, np.floating)):
            return json_ready(v)
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        if isinstance(v, Mapping):
            return {str(k): plain(x) for k, x in v.items()}
        return f"<{type(v).__name__} {_digest(v)}>"

    out = {str(k): plain(v) for k, v in sorted(config.items())}
    if events:
        out["events"] = f"<{len(events)} event(s) {_digest(list(events))}>"
    return out


def read_previous(path: str, sweep: Mapping[str, Any]) -> tuple[dict[tuple, dict], dict[str, Any]]:
    """The records of ``path`` and of its ``.part`` file, by :func:`episode_key` (``--resume``).

    Either may be missing; a record of the ``.part`` file wins over the same
    episode's in ``path``; a last ``.part`` line cut short by a kill is ignored.
    A scenario both sweeps ran must have the same config in both (``sweep``:
    scenario name -> :func:`sweep_settings`). Returns the records and the earlier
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
        for k, rec in enumerate(data["results"]):
            _check_record(path, f"results[{k}]", rec)
            found[record_key(rec)] = rec
    part = path + PART_SUFFIX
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
            for k, rec in enumerate(rows[1:]):
                _check_record(part, f"line {k + 2}", rec)
                found[record_key(rec)] = rec
    return found, written


def _check_record(path: str, where: str, rec: Any) -> None:
    from .report import record_problem

    problem = record_problem(rec)
    if problem is not None:
        raise InputError(f"--resume: {path!r} {where} {problem}: drop --resume or give another --json")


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


class PartFile:
    """The ``.part`` JSON-lines file of a running sweep (see ``PART_SUFFIX``)."""

    def __init__(self, path: str, sweep: Mapping[str, Any], resume: bool):
        self.path = path
        ensure_dir(path)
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
