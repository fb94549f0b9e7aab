"""Helpers shared by the modules of :mod:`swarm_env.evaluate`: its error, JSON records, paths."""

from __future__ import annotations

import math
import os
import sys
import traceback
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["InputError", "UserCodeError", "user_traceback", "is_user_object", "json_ready",
           "ensure_dir", "split_list", "record_key"]

# Exit statuses of evaluate.py (its --help epilog and the package docstring list them).
EXIT_OK, EXIT_REGRESSION, EXIT_INPUT, EXIT_USER_CODE, EXIT_INTERRUPTED = 0, 1, 2, 3, 130


class InputError(ValueError):
    """A problem with what the user asked for (reported in one line, exit status 2)."""


class UserCodeError(ValueError):
    """A user's policy or scenario (their own module) raised or misbehaved (exit status 3).

    Parameters
    ----------
    message : str
        One line: what raised, e.g. ``policy 'my_file:P' returned bad actions at step 3: ...``.
    brief : str
        The user's frames of the traceback (may be empty), already formatted:
        it crosses from a Ray worker as text.
    """

    def __init__(self, message: str, brief: str = ""):
        super().__init__(message)
        self.brief = brief

    def __reduce__(self) -> tuple:
        return type(self), (str(self), self.brief)


def _our_dirs() -> tuple[str, ...]:
    """Folders whose code is not the user's: this package (and its providers), stdlib, site-packages."""
    import sysconfig

    import swarm_env

    dirs = {os.path.dirname(os.path.abspath(swarm_env.__file__)), os.path.dirname(os.__file__)}
    for name in ("swarm_env.policies", "swarm_env.baselines"):
        mod = sys.modules.get(name)
        if mod is not None and getattr(mod, "__file__", None):
            dirs.add(os.path.dirname(os.path.abspath(mod.__file__)))
    paths = sysconfig.get_paths()
    dirs.update(os.path.abspath(paths[k]) for k in ("stdlib", "platstdlib", "purelib", "platlib")
                if k in paths)
    return tuple(d.rstrip(os.sep) + os.sep for d in dirs)


def _is_users(filename: str) -> bool:
    if not filename or filename.startswith("<"):
        return False
    return not os.path.abspath(filename).startswith(_our_dirs())


def is_user_object(obj: Any) -> bool:
    """Whether ``obj``'s class was defined outside swarm_env (a user's policy or scenario)."""
    return type(obj).__module__.partition(".")[0] != "swarm_env"


def user_traceback(exc: BaseException) -> str | None:
    """The frames of ``exc``'s traceback in a user's own files, formatted; None when there are none.

    A ``SyntaxError`` in a user's file counts (its location is the file). The
    frames of this package, of the standard library and of installed packages
    are left out: what remains is the part of the traceback a user can act on.
    """
    frames = [f for f in traceback.extract_tb(exc.__traceback__) if _is_users(f.filename)]
    if isinstance(exc, SyntaxError) and exc.filename and _is_users(exc.filename):
        return "".join(traceback.format_exception_only(type(exc), exc)).rstrip()
    if not frames:
        return None
    # (The exception itself is the error line the CLI prints above these frames.)
    return ("Traceback (the user's code, most recent call last):\n"
            + "".join(traceback.format_list(frames)).rstrip())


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
