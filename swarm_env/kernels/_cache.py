"""Self-repairing numba disk caches for the kernels.

numba loads a kernel's cache (an index ``<kernel>-<line>.pyXY.nbi`` and data
files ``<kernel>-<line>.pyXY.<n>.nbc``) on the kernel's first call and lets any
error of the unpickling through: one corrupt file (a full disk, a killed
write, a copy gone wrong) would make every later start fail. Here a cache that
cannot be read is deleted with a warning naming its files, and numba compiles
the kernel again and writes a fresh cache.
"""

from __future__ import annotations

import glob
import os
import sys
import warnings

from numba.core.caching import FunctionCache
from numba.core.dispatcher import Dispatcher

__all__ = ["CorruptCacheWarning", "repair_corrupt_caches"]


class CorruptCacheWarning(RuntimeWarning):
    """A kernel's numba cache could not be read: deleted, the kernel recompiled."""


class _RepairingCache(FunctionCache):
    """numba's FunctionCache, treating a cache it cannot read as absent."""

    def _load_overload(self, sig, target_context):
        try:
            return super()._load_overload(sig, target_context)
        except Exception as exc:  # what unpickling garbage raises is open-ended
            removed = self._remove_files()
            warnings.warn(
                f"swarm_env: the numba cache of kernel {self._py_func.__qualname__} is corrupt "
                f"({type(exc).__name__}: {exc}); deleted {', '.join(map(repr, removed)) or 'nothing'} "
                "and compiling it again",
                CorruptCacheWarning, stacklevel=2)
            return None

    def _save_overload(self, sig, data):
        try:
            super()._save_overload(sig, data)
        except OSError:
            raise
        except Exception:
            # Saving reads the index first: one corrupted since the load (another
            # process) is deleted and the save done once more.
            self._remove_files()
            super()._save_overload(sig, data)

    def _remove_files(self) -> list[str]:
        """Delete this kernel's index and data files; returns the paths deleted."""
        base = os.path.join(self.cache_path, self._impl.filename_base)
        removed = []
        for path in [base + ".nbi", *sorted(glob.glob(glob.escape(base) + ".*.nbc"))]:
            try:
                os.unlink(path)
            except FileNotFoundError:
                continue
            removed.append(path)
        return removed


def repair_corrupt_caches(package: str) -> int:
    """Make the cached kernels of ``package``'s imported modules survive corrupt cache files.

    Parameters
    ----------
    package : str
        A package name; every ``@njit(cache=True)`` dispatcher in the modules
        imported under it gets the repairing cache.

    Returns
    -------
    n : int
        Dispatchers changed (0 where numba's cache internals differ from the
        ones this was written against: then numba's own behaviour stays).
    """
    n = 0
    for name, module in list(sys.modules.items()):
        if module is None or not (name == package or name.startswith(package + ".")):
            continue
        for obj in list(vars(module).values()):
            if isinstance(obj, Dispatcher) and type(getattr(obj, "_cache", None)) is FunctionCache:
                # Same slots and state, only the two methods above differ.
                obj._cache.__class__ = _RepairingCache
                n += 1
    return n
