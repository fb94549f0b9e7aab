"""Output files of a run: one writer per path (a lock), distinct paths, files replaced whole.

Two runs writing the same ``--json`` would lose records (the second's
``.part`` replaces the first's, whose final write then misses them), so each
run holds a lock on every output path it will write, from before its first
episode to its exit; a second run on a held path is refused in one line
(exit 2). The lock is ``PATH.lock`` held with ``flock``: the kernel releases
it when its process dies, so a killed run never leaves a stale lock behind.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from collections.abc import Iterable, Sequence
from typing import Any

from ._util import InputError, ensure_dir

__all__ = ["LOCK_SUFFIX", "OutputLocks", "check_distinct", "write_atomic", "json_text"]

LOCK_SUFFIX = ".lock"


def _same(a: str, b: str) -> bool:
    return os.path.realpath(a) == os.path.realpath(b)


def check_distinct(outputs: Sequence[tuple[str, str | None]]) -> None:
    """Raise :class:`InputError` when two outputs (``(flag, path)``) name the same file.

    ``--json PATH --markdown PATH`` would leave only the table, so it is refused
    before anything runs. Paths are compared after resolving links and ``..``.
    """
    given = [(flag, path) for flag, path in outputs if path]
    for i, (flag_a, a) in enumerate(given):
        for flag_b, b in given[i + 1:]:
            if _same(a, b):
                raise InputError(f"{flag_a} and {flag_b} name the same file {a!r}: give each its own path")


class OutputLocks:
    """Locks (``PATH.lock``, ``flock``-ed) on the output paths of one run; a context manager.

    Parameters
    ----------
    outputs : iterable of (flag, path)
        The paths this run writes, with the option that gave each (for the message).

    Raises
    ------
    InputError
        On entry, when another process holds the lock of one of them (naming
        the path and that process).
    """

    def __init__(self, outputs: Iterable[tuple[str, str | None]]):
        self.outputs = [(flag, path) for flag, path in outputs if path]
        self._held: list[tuple[str, int]] = []

    def __enter__(self) -> OutputLocks:
        try:
            for flag, path in self.outputs:
                self._acquire(flag, path)
        except BaseException:
            self.release()
            raise
        return self

    def __exit__(self, *exc: Any) -> None:
        self.release()

    def _acquire(self, flag: str, path: str) -> None:
        lock = os.path.realpath(path) + LOCK_SUFFIX  # one lock whatever link or relative path names it
        ensure_dir(lock)
        while True:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                _try_lock(fd)
            except BlockingIOError:
                try:
                    holder = os.read(fd, 64).decode(errors="replace").strip() or "?"
                finally:
                    os.close(fd)
                raise InputError(f"{flag} {path!r} is being written by another run (pid {holder}, lock "
                                 f"{lock!r}): wait for it to end, or give another path") from None
            except OSError as exc:  # a file system without locks (some network mounts)
                os.close(fd)
                print(f"evaluate.py: note: {flag} {path!r} cannot be locked ({exc.strerror or exc}): "
                      "nothing stops a second run from writing it too", file=sys.stderr)
                return
            # The file may have been unlinked by its last holder between open and flock: retry on
            # the one now at that path, so two runs never hold locks on two different files.
            try:
                same = os.path.samestat(os.fstat(fd), os.stat(lock))
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        self._held.append((lock, fd))

    def release(self) -> None:
        """Remove the lock files and release them (idempotent)."""
        while self._held:
            lock, fd = self._held.pop()
            try:
                os.unlink(lock)  # while still held: a waiting run then retries on a fresh file
            except FileNotFoundError:
                pass
            os.close(fd)


def _try_lock(fd: int) -> None:
    """Lock ``fd`` exclusively without waiting; ``BlockingIOError`` when another process holds it."""
    try:
        import fcntl
    except ImportError:  # Windows: a lock on the file's first byte, released with its handle
        import msvcrt

        try:
            msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
        except OSError:
            raise BlockingIOError(f"lock held (fd {fd})") from None
        return
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)


def write_atomic(path: str, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in its folder, replaced at once.

    A reader (or a crash) never sees half a file; the old file stays until the
    new one is complete.
    """
    path = os.path.realpath(path)  # through a symbolic link, as open(path, "w") would write
    ensure_dir(path)
    folder = os.path.dirname(path)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix="." + os.path.basename(path) + ".", suffix=".tmp")
    try:
        if os.path.exists(path):
            mode = os.stat(path).st_mode & 0o777
        else:
            umask = os.umask(0)
            os.umask(umask)
            mode = 0o666 & ~umask
        os.chmod(tmp, mode)  # mkstemp's 0600 would make the result private
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def json_text(data: Any) -> str:
    """``data`` as the indented JSON ``--json`` writes (NaN refused), with a final newline."""
    return json.dumps(data, indent=1, allow_nan=False) + "\n"
