"""Helpers shared by the command-line scripts (``evaluate.py``, ``train.py``).

Both scripts report a bad command line in one line on stderr and exit with
status 2, and check that every output path can be written before any episode
runs (a typo in ``--json`` must not cost a whole evaluation).
"""

from __future__ import annotations

import argparse
import os
import tempfile
from typing import NoReturn

__all__ = ["OneLineParser", "check_output_file", "check_output_dir", "plot_formats", "main"]


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line, ``prog: error: message``, exit status 2.

    argparse's default prints the whole usage first, which buries the message
    (and is several lines for a log to parse).
    """

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())}\n")


def _nearest_existing(path: str) -> str:
    parent = os.path.dirname(path)
    while parent and not os.path.exists(parent):
        up = os.path.dirname(parent)
        if up == parent:
            break
        parent = up
    return parent


def _check_writable_dir(directory: str, flag: str, path: str) -> None:
    # os.access says yes to root everywhere, /proc included: try a real file.
    try:
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=".swarm-write-test-")
    except OSError as exc:
        raise ValueError(f"{flag} {path!r} cannot be written: {exc.strerror or exc} "
                         f"(in {directory!r})") from None
    os.close(fd)
    os.unlink(tmp)


def check_output_file(path: str, flag: str) -> None:
    """Raise ``ValueError`` (one line naming ``flag`` and ``path``) unless ``path`` can be written.

    Missing parent directories are fine (the scripts create them) as long as
    the nearest existing one is a writable directory. Nothing is left behind.

    Parameters
    ----------
    path : str
        The output file.
    flag : str
        The option that gave it, e.g. ``"--json"``, for the message.
    """
    full = os.path.abspath(path)
    if os.path.isdir(full):
        raise ValueError(f"{flag} {path!r} is a directory: allowed a file path")
    if os.path.lexists(full):
        if os.path.islink(full) and not os.path.exists(full):
            raise ValueError(f"{flag} {path!r} is a symbolic link to {os.readlink(full)!r}, which "
                             "does not exist")
        if not os.path.isfile(full):
            raise ValueError(f"{flag} {path!r} is not a regular file")
        try:
            open(full, "ab").close()  # append mode: the file is not changed
        except OSError as exc:
            raise ValueError(f"{flag} {path!r} cannot be written: {exc.strerror or exc}") from None
        return
    parent = _nearest_existing(full)
    if not os.path.isdir(parent):
        raise ValueError(f"{flag} {path!r} lies under {parent!r}, which is not a directory")
    _check_writable_dir(parent, flag, path)


def check_output_dir(path: str, flag: str) -> None:
    """Raise ``ValueError`` naming ``flag`` unless ``path`` is, or can be created as, a writable directory."""
    full = os.path.abspath(path)
    if os.path.lexists(full):
        if not os.path.isdir(full):
            raise ValueError(f"{flag} {path!r} exists and is not a directory")
        _check_writable_dir(full, flag, path)
        return
    parent = _nearest_existing(full)
    if not os.path.isdir(parent):
        raise ValueError(f"{flag} {path!r} lies under {parent!r}, which is not a directory")
    _check_writable_dir(parent, flag, path)


def plot_formats() -> list[str]:
    """File extensions matplotlib can save figures as (``png``, ``pdf``, ``svg``, ...)."""
    from matplotlib.backend_bases import FigureCanvasBase

    return sorted(FigureCanvasBase.get_supported_filetypes())


# Each command's module (evaluate.py and train.py run the same) and its help line. Training
# lives beside the learned controllers it trains, above the env.
_COMMANDS = {"evaluate": ("swarm_env.evaluate", "score controllers on scenarios (evaluate.py)"),
             "train": ("swarm_env.baselines.train", "train a learned controller (train.py)")}


def main(argv: list[str] | None = None) -> int:
    """``swarm-env evaluate ...`` / ``swarm-env train ...``: the two scripts as one command."""
    import importlib
    import sys

    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        lines = [f"  {name:9s} {doc}" for name, (_, doc) in _COMMANDS.items()]
        print("usage: swarm-env {evaluate,train} [options]\n\n" + "\n".join(lines))
        return 0 if args else 2
    command, rest = args[0], args[1:]
    if command not in _COMMANDS:
        print(f"swarm-env: error: unknown command {command!r}; allowed: {', '.join(_COMMANDS)}",
              file=sys.stderr)
        return 2
    return importlib.import_module(_COMMANDS[command][0]).main(rest)
