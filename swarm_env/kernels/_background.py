"""The fused step compiled in a child process on a cold cache, while the episode goes on.

The fused kernels of :mod:`swarm_env.kernels.step` are a speed-up, not a
different result: the call-by-call path gives the same numbers bit for bit
(``tests/test_fused_step.py``). Compiling one of them from nothing costs
seconds, because numba optimises the whole step again in it; a first run
without a cache would wait that long before its first step. So the first
time a fused kernel is wanted and neither this process nor the disk cache
has it, a child process compiles it into the disk cache, and the swarm takes
the call-by-call path until the child is done (the child starts at the swarm's
second step: the first compiles the call-by-call kernels, which the child then
loads from the cache instead of compiling them a second time); then the kernel is loaded from
the cache, and every later run finds it there at once.

Where no cache can be written (the child's work would be lost), or the child
fails, the kernel is compiled in this process at its next use, as numba
would have done anyway; so it is with ``SWARM_ENV_BACKGROUND_COMPILE=0`` in
the environment (a run that must take the fused path from its first step,
such as a recording of the engine's kernel calls).
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import threading
from collections.abc import Callable

from numba.core.compiler_lock import global_compiler_lock
from numba.core.dispatcher import Dispatcher

__all__ = ["FusedKernel"]

# The child's whole program: the parent's import path, then the kernel compiled for
# the signature (numba's ``cache=True`` writes it to the disk cache).
_CHILD = """# swarm_env background compile
import pickle, sys
path, module, name, sig = pickle.loads(sys.stdin.buffer.read())
sys.path[:] = path
import importlib
getattr(importlib.import_module(module), name).compile(sig)
"""


class FusedKernel:
    """Whether a fused kernel can be called now without compiling it here.

    Parameters
    ----------
    dispatcher : numba Dispatcher
        A ``cache=True`` kernel.

    Notes
    -----
    :meth:`ready` is called before each fused step until it first returns
    True; from then on it is one attribute read. Thread-safe (the vector
    env's threads share one instance).
    """

    def __init__(self, dispatcher: Dispatcher):
        self.dispatcher = dispatcher
        # (Under NUMBA_DISABLE_JIT a kernel is its Python function: nothing to compile.
        # SWARM_ENV_BACKGROUND_COMPILE=0: compiled here at its first call, as numba would,
        # for runs that must take the fused path from their first step.)
        self._ok = (not isinstance(dispatcher, Dispatcher)
                    or os.environ.get("SWARM_ENV_BACKGROUND_COMPILE", "1") == "0")
        self._child: subprocess.Popen | None = None
        self._sig: tuple | None = None
        self._lock = threading.Lock()

    def ready(self, make_args: Callable[[], tuple], start: bool = True) -> bool:
        """True if ``dispatcher(*make_args())`` runs compiled code without compiling it here.

        ``make_args`` returns the call's arguments, or stand-ins of the same numba
        types (their values are not read); it is called only until the answer is
        True. On the first False with ``start`` a child process starts compiling the
        kernel into the disk cache; ``start=False`` answers without starting one
        (the caller has not compiled its call-by-call kernels yet: a child started
        now would compile them again beside it, on the other core, and the first
        step would wait longer; started once they are in the cache, it loads them).
        """
        if self._ok:
            return True
        with self._lock:
            if self._ok:
                return True
            d = self.dispatcher
            if self._sig is None:
                self._sig = tuple(d.typeof_pyval(a) for a in make_args())
            if tuple(self._sig) in d.overloads or self._load():
                self._ok = True
            elif self._child is None:
                if not start:
                    return False
                if not _cache_writable(d) or not self._start():
                    self._ok = True  # compiled here at its next call, as numba would
            elif self._child.poll() is not None:
                # Done (or failed): what the child cached is loaded; if nothing, the
                # next call compiles it here.
                self._load()
                self._ok = True
            return self._ok

    def wait(self) -> None:
        """Wait for the child compiling the kernel, if one was started (the warm-up: a cache with
        the fused kernels, which its next step then loads and runs)."""
        child = self._child
        if child is not None:
            child.wait()

    def _load(self) -> bool:
        """Load the kernel for ``_sig`` from the disk cache if it is there."""
        d = self.dispatcher
        cache = getattr(d, "_cache", None)
        if cache is None:
            return False
        try:
            with global_compiler_lock:
                # (What Dispatcher.compile does on a cache hit, without its compiling on a miss.)
                cres = cache.load_overload(self._sig, d.targetctx)
                if cres is None:
                    return False
                d.targetctx.insert_user_function(cres.entry_point, cres.fndesc, [cres.library])
                d.add_overload(cres)
        except Exception:  # a numba whose internals differ: let it compile as usual
            return False
        return True

    def _start(self) -> bool:
        payload = pickle.dumps((list(sys.path), self.dispatcher.py_func.__module__,
                                self.dispatcher.py_func.__name__, self._sig))
        try:
            child = subprocess.Popen([sys.executable, "-c", _CHILD], stdin=subprocess.PIPE,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            assert child.stdin is not None
            child.stdin.write(payload)
            child.stdin.close()
        except (OSError, ValueError, pickle.PicklingError):
            return False
        self._child = child
        return True


def _cache_writable(d: Dispatcher) -> bool:
    """Whether the kernel's disk cache directory can be written (the child's work is kept)."""
    cache = getattr(d, "_cache", None)
    path = getattr(cache, "cache_path", None)
    return bool(path) and os.access(path, os.W_OK)
