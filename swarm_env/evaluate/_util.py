"""Helpers shared by the modules of :mod:`swarm_env.evaluate`: its error, JSON records, paths."""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["InputError", "json_ready", "ensure_dir", "split_list", "record_key"]


class InputError(ValueError):
    """A problem with what the user asked for (reported in one line, exit status 2)."""


def json_ready(obj: Any) -> Any:
    """Plain JSON types; NaN and inf become None."""
    if isinstance(obj, Mapping):
        return {str(k): json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_ready(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.ndarray):
        return json_ready(obj.tolist())
    return obj


def ensure_dir(path: str) -> None:
    """Create the folder that will hold the file ``path`` (and its parents), if missing."""
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)


def split_list(value: str) -> list[str]:
    """The non-empty items of a comma-separated list, stripped."""
    return [v.strip() for v in value.split(",") if v.strip()]


def record_key(rec: Mapping[str, Any]) -> tuple:
    """(scenario, policy, seed) of a record: how records of two runs are matched."""
    return rec.get("scenario"), rec.get("policy"), rec.get("seed")
