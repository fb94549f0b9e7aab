"""Results: the Markdown table, and the comparison with a baseline run (``--baseline``)."""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from ._util import InputError, record_key
from .episodes import PAPER_FIGURES

__all__ = ["DEFAULT_TOLERANCE", "GUARDED", "CONFIG_FIELDS", "load_results", "load_baseline",
           "record_problem", "config_difference", "compare_to_baseline", "results_table"]

# Regressions are judged with this relative tolerance unless --tolerance says otherwise.
DEFAULT_TOLERANCE = 0.02

# Metrics the baseline comparison guards: (key, direction that is worse).
GUARDED = (("coverage", "lower"), ("min_connected_fraction", "lower"),
            ("connected_all_steps", "false"), ("completion_time_s", "higher"),
            ("ars_moved", "higher"))


# The config a record states itself (every record has them): two records of
# one (scenario, policy, seed) are the same run only when these agree too.
# (model_sha256: the --model file of a learned policy, by content.)
CONFIG_FIELDS = ("n_agents", "r_sc", "noise", "dt", "max_speed", "model_sha256")

# What a full record (one episode of run_episode) must hold for the table: key and type.
_RECORD_FIELDS: tuple[tuple[str, tuple[type, ...]], ...] = (
    ("scenario", (str,)), ("policy", (str,)), ("seed", (int,)), ("coverage", (int, float)),
    ("connected_all_steps", (bool,)), ("ars_moved", (int,)), ("total_path_m", (int, float)),
    ("wall_time_s", (int, float)))


def record_problem(rec: Any) -> str | None:
    """What keeps ``rec`` from being one episode's record (a missing or mistyped field), or None.

    ``--resume`` checks each record it keeps with this before any episode runs:
    the table and the final JSON need these fields.
    """
    if not isinstance(rec, dict):
        return f"is {type(rec).__name__}: allowed an object (one episode's record)"
    missing = [k for k, _ in _RECORD_FIELDS if k not in rec]
    if missing:
        return f"lacks {', '.join(missing)} (not a record of evaluate.py?)"
    for key, kinds in _RECORD_FIELDS:
        value = rec[key]
        if not isinstance(value, kinds) or (isinstance(value, bool) and bool not in kinds):
            return f"{key}={_short(value)} is invalid"
    return None


def load_results(path: str) -> list[dict]:
    """The records of a ``--json`` file (``{"results": [...]}``)."""
    return load_baseline(path)[0]


def load_baseline(path: str) -> tuple[list[dict], dict[str, Any] | None]:
    """The records of a ``--json`` file and its ``sweep`` settings (None in files written without them)."""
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
    sweep = data.get("sweep")
    return data["results"], sweep if isinstance(sweep, dict) else None


def config_difference(rec: Mapping[str, Any], old: Mapping[str, Any],
                      settings: Mapping[str, Any] | None = None,
                      old_settings: Mapping[str, Any] | None = None) -> list[str]:
    """The config keys in which two records of the same (scenario, policy, seed) differ.

    The records' own :data:`CONFIG_FIELDS` (when both have one), and, when both
    runs wrote their scenario's full settings (:func:`~swarm_env.evaluate.sweep.sweep_settings`,
    the ``sweep`` of a ``--json`` file), every key of those. Empty: the same config.
    """
    keys = [k for k in CONFIG_FIELDS if k in rec and k in old and rec[k] != old[k]]
    if settings is not None and old_settings is not None:
        keys += [k for k in sorted(settings.keys() | old_settings.keys())
                 if settings.get(k) != old_settings.get(k) and k not in keys]
    return keys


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
    for metric, worse in GUARDED:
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


def compare_to_baseline(records: Iterable[Mapping[str, Any]], baseline: Iterable[Mapping[str, Any]],
                        tolerance: float = DEFAULT_TOLERANCE, *,
                        settings: Mapping[str, Any] | None = None,
                        baseline_settings: Mapping[str, Any] | None = None,
                        other_config: list[str] | None = None) -> tuple[list[str], int]:
    """Regressions of ``records`` against ``baseline`` (matched by scenario/policy/seed and config).

    A baseline record is the counterpart of a record only when their config
    agrees too (:func:`config_difference`: the records' n_agents, r_sc, noise,
    dt, max_speed and model_sha256; with ``settings`` and ``baseline_settings``, scenario
    name -> full settings of each run, every config key, meshes by content).
    Records of another config are not compared; each is named in
    ``other_config`` (a list the caller passes), with the keys that differ.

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
    base = {record_key(r): r for r in baseline}
    lines: list[str] = []
    matched = 0
    for rec in records:
        old = base.get(record_key(rec))
        if old is None:
            continue
        name = rec.get("scenario")
        diff = config_difference(rec, old, (settings or {}).get(name), (baseline_settings or {}).get(name))
        if diff:
            if other_config is not None:
                other_config.append("scenario={} policy={} seed={}".format(*record_key(rec))
                                    + f" ({', '.join(diff)})")
            continue
        matched += 1
        where = "scenario={} policy={} seed={}".format(*record_key(rec))
        for metric, worse in GUARDED:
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
