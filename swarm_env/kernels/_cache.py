"""The kernels' numba disk caches: self-repairing, read-only-aware, optional.

numba keeps a kernel compiled with ``cache=True`` in an index
``<kernel>-<line>.pyXY.nbi`` and data files ``<kernel>-<line>.pyXY.<n>.nbc``,
in the first of ``NUMBA_CACHE_DIR``, the module's ``__pycache__`` and the
user's cache directory that it can write. The kernels are decorated with this
module's :func:`njit`, whose cache differs from numba's in four cases:

* A cache file that cannot be read (a full disk, a killed write, a copy gone
  wrong): numba lets the unpickling error through on the kernel's first call,
  so every later start would fail. Here it is deleted with a
  :class:`CorruptCacheWarning` naming its files, and the kernel compiled and
  cached again.
* A directory that holds the kernel's cache but cannot be written (a cache
  shipped in a read-only install or container image, or a read-only
  ``NUMBA_CACHE_DIR``): numba considers only writable directories and would
  compile again. Here it is read, after the writable candidates of the same
  rank (``NUMBA_CACHE_DIR`` first).
* A kernel of one module that calls kernels of others holds their compiled
  code, but numba checks a cache against the kernel's own file only. Here
  the check covers every module of the package (:class:`_PackageStamp`):
  an edit of any kernel module recompiles them all.
* No cache location at all (read-only site-packages and home, as on clusters
  and in containers): numba raises ``RuntimeError: cannot cache function``
  when the kernel module is imported. Here the kernel is compiled in memory,
  at each start, and one :class:`UncachedKernelWarning` per process says so
  when the first such kernel is compiled; also when a kernel missing from a
  read-only cache cannot be saved to it.
* A kernel that none of these locations holds is loaded from the portable
  tier a wheel ships (:mod:`swarm_env.kernels.portable`: the kernels compiled
  for a baseline CPU) where that tier fits this process, before numba would
  compile it.
"""

from __future__ import annotations

import glob
import hashlib
import os
import sys
import warnings
from collections.abc import Callable
from typing import Any

import numba
from numba.core import config
from numba.core.caching import (
    CompileResultCacheImpl,
    FunctionCache,
    InTreeCacheLocator,
    NullCache,
    UserProvidedCacheLocator,
    UserWideCacheLocator,
    _hash_source_file,
)
from numba.core.dispatcher import Dispatcher

__all__ = ["CorruptCacheWarning", "UncachedKernelWarning", "njit"]


class CorruptCacheWarning(RuntimeWarning):
    """A kernel's numba cache could not be read: deleted, the kernel recompiled."""


class UncachedKernelWarning(RuntimeWarning):
    """No numba cache can be written: kernels are compiled in memory at each start."""


def _index_name(py_func: Callable, py_file: str) -> str:
    """The name numba gives the kernel's index file (``CacheImpl.get_filename_base`` + ``.nbi``)."""
    modname = os.path.splitext(os.path.basename(py_file))[0]
    fullname = f"{modname}.{py_func.__qualname__}".replace("<", "").replace(">", "")
    major, minor = sys.version_info[:2]
    return (f"{fullname}-{py_func.__code__.co_firstlineno}.py{major}{minor}"
            f"{getattr(sys, 'abiflags', '')}.nbi")


class _PackageStamp:
    """A locator whose source stamp covers every module of the kernel's package, not its file alone.

    numba invalidates a cached kernel when its own file changes, but a kernel
    that calls kernels of other modules holds their compiled code too: the
    fused step (``step.py``) would go on running the old coverage kernel after
    an edit of ``coverage.py``. A stamp over all of the package's sources
    (their contents' hashes, as numba stamps one file) makes an edit anywhere
    recompile every kernel; an installed package never changes, so it costs
    nothing there.
    """

    def get_source_stamp(self):
        if getattr(sys, "frozen", False):
            return super().get_source_stamp()
        folder = os.path.dirname(os.path.abspath(self._py_file))
        digest = hashlib.sha256()
        for path in sorted(glob.glob(os.path.join(folder, "*.py"))):
            st = os.stat(path)
            digest.update(os.path.basename(path).encode())
            digest.update(_hash_source_file(path, st.st_mtime, st.st_size))
        return digest.digest()


class _UserProvided(_PackageStamp, UserProvidedCacheLocator):
    pass


class _InTree(_PackageStamp, InTreeCacheLocator):
    pass


class _UserWide(_PackageStamp, UserWideCacheLocator):
    pass


class _ReadOnly:
    """A locator variant that takes its directory when it holds the kernel's index.

    Only reached after the writable variant refused the same directory, so a
    save there fails in ``ensure_cache_path`` with an ``OSError``, which
    :class:`_KernelCache` turns into the one warning.
    """

    @classmethod
    def from_function(cls, py_func, py_file):
        if not os.path.isfile(py_file):
            return None
        self = cls(py_func, py_file)
        index = os.path.join(self.get_cache_path(), _index_name(py_func, py_file))
        return self if os.access(index, os.R_OK) else None


class _ReadOnlyUserProvided(_ReadOnly, _UserProvided):
    @classmethod
    def from_function(cls, py_func, py_file):
        # Without NUMBA_CACHE_DIR the path would be relative to the working directory.
        return super().from_function(py_func, py_file) if config.CACHE_DIR else None


class _ReadOnlyInTree(_ReadOnly, _InTree):
    pass


class _ReadOnlyUserWide(_ReadOnly, _UserWide):
    pass


class _Portable(_ReadOnly, _InTree):
    """The portable tier's directory (one flat, read-only directory for every kernel)."""

    def __init__(self, py_func, py_file):
        super().__init__(py_func, py_file)
        from . import portable  # (here: ``python -m swarm_env.kernels.portable`` runs it as __main__)

        self._cache_path = str(portable.tier_dir())


class _PortableImpl(CompileResultCacheImpl):
    _locator_classes = [_Portable]


class _PortableCache(FunctionCache):
    """A kernel's entry in the portable tier, looked up under the tier's code-generator key.

    numba keys a cached kernel by the host's CPU name and features; the tier's
    kernels were compiled for the baseline CPU, so they are found under the key
    of their manifest (:func:`~swarm_env.kernels.portable.tier_magic`). Never saved to.
    """

    _impl_class = _PortableImpl

    def __init__(self, py_func, magic: tuple):
        self._magic = magic
        super().__init__(py_func)

    def _index_key(self, sig, codegen):
        sig, _host, code = super()._index_key(sig, codegen)
        return sig, self._magic, code

    def _save_overload(self, sig, data):
        pass


def _portable_cache(py_func) -> _PortableCache | None:
    """The kernel's portable-tier cache, or None where the tier does not fit or lacks it."""
    from . import portable

    magic = portable.tier_magic()
    if magic is None or config.CACHE_LOCATOR_CLASSES:  # (locators replaced: not ours to extend)
        return None
    try:
        return _PortableCache(py_func, magic)
    except RuntimeError:  # numba: no locator available (the tier lacks this kernel)
        return None


class _KernelCacheImpl(CompileResultCacheImpl):
    # numba's order, each writable location followed by its read-only variant
    # (NUMBA_CACHE_LOCATOR_CLASSES, where set, still replaces the list).
    _locator_classes = [_UserProvided, _ReadOnlyUserProvided, _InTree, _ReadOnlyInTree,
                        _UserWide, _ReadOnlyUserWide]


# One warning per process, not one per kernel (there are tens of them).
_uncached_warned = False


def _warn_uncached(reason: str) -> None:
    global _uncached_warned
    if _uncached_warned:
        return
    _uncached_warned = True
    warnings.warn(
        f"swarm_env: the numba kernels are compiled in memory, again at every start ({reason}); "
        "set NUMBA_CACHE_DIR to a writable directory, or to one holding a complete cache "
        "(python -m swarm_env.kernels.warmup writes one), to load them instead",
        UncachedKernelWarning, stacklevel=2)


class _KernelCache(FunctionCache):
    """numba's FunctionCache, with the locators above and the repairs of the module doc."""

    _impl_class = _KernelCacheImpl
    _tier: _PortableCache | None | bool = False  # False: not looked up yet

    def load_overload(self, sig, target_context):
        cres = super().load_overload(sig, target_context)
        if cres is None and self._enabled:
            if self._tier is False:
                self._tier = _portable_cache(self._py_func)
            if self._tier is not None:
                try:
                    cres = self._tier.load_overload(sig, target_context)
                except Exception:  # a tier that cannot be read: compiled as without one
                    cres = None
        return cres

    def _load_overload(self, sig, target_context):
        try:
            return super()._load_overload(sig, target_context)
        except Exception as exc:  # what unpickling garbage raises is open-ended
            removed, kept = self._remove_files()
            done = [f"{verb} {', '.join(map(repr, paths))}" for verb, paths in
                    (("deleted", removed), ("could not delete", kept)) if paths]
            warnings.warn(
                f"swarm_env: the numba cache of kernel {self._py_func.__qualname__} is corrupt "
                f"({type(exc).__name__}: {exc}); {', '.join(done) or 'deleted nothing'} "
                "and compiling it again",
                CorruptCacheWarning, stacklevel=2)
            return None

    def _save_overload(self, sig, data):
        try:
            try:
                super()._save_overload(sig, data)
            except OSError:
                raise
            except Exception:
                # Saving reads the index first: one corrupted since the load (another
                # process) is deleted and the save done once more.
                self._remove_files()
                super()._save_overload(sig, data)
        except OSError as exc:
            # A read-only cache missing this kernel, or a full disk: the compiled
            # kernel is good, only its copy on disk is lost.
            _warn_uncached(f"kernel {self._py_func.__qualname__} cannot be saved to "
                           f"{self.cache_path}: {type(exc).__name__}: {exc}")

    def _remove_files(self) -> tuple[list[str], list[str]]:
        """Delete this kernel's index and data files; returns the paths deleted and those kept."""
        base = os.path.join(self.cache_path, self._impl.filename_base)
        removed, kept = [], []
        for path in [base + ".nbi", *sorted(glob.glob(glob.escape(base) + ".*.nbc"))]:
            try:
                os.unlink(path)
            except FileNotFoundError:
                continue
            except OSError:  # a read-only cache: loading fails again, harmlessly
                kept.append(path)
                continue
            removed.append(path)
        return removed, kept


class _UnsavedCache(NullCache):
    """No disk cache for the kernel: the warning comes when it is compiled.

    Not when it is decorated: helpers that numba inlines into their callers,
    and kernels a program never calls, are never compiled on their own.
    """

    def __init__(self, reason: str) -> None:
        self._reason = reason

    def save_overload(self, sig, data):
        _warn_uncached(self._reason)


def _candidates(py_func: Callable) -> list[str]:
    """The cache directories numba would try for ``py_func``, for the warning."""
    py_file = py_func.__code__.co_filename
    classes = ([UserProvidedCacheLocator] if config.CACHE_DIR else []) + [
        InTreeCacheLocator, UserWideCacheLocator]
    return [cls(py_func, py_file).get_cache_path() for cls in classes]


def njit(*, cache: bool = False, **options: Any) -> Callable[[Callable], Dispatcher]:
    """``numba.njit``, with this module's disk cache where ``cache=True``.

    Parameters
    ----------
    cache : bool
        Cache the compiled kernel on disk (see the module doc); where no
        location is readable with the kernel's cache nor writable, the kernel
        is compiled in memory, with one :class:`UncachedKernelWarning` per
        process.
    **options
        numba's ``njit`` options (``nogil``, ``inline``, ...).

    Returns
    -------
    decorate : callable
        Takes the Python function, returns its numba dispatcher.
    """

    def decorate(func: Callable) -> Dispatcher:
        dispatcher = numba.njit(**options)(func)
        if cache:
            try:
                # What numba's Dispatcher.enable_caching does, with the cache class above.
                dispatcher._cache = _KernelCache(func)
            except RuntimeError as exc:  # numba: "cannot cache function ...: no locator available"
                detail = "" if "no locator available" in str(exc) else f"; numba: {exc}"
                dispatcher._cache = _UnsavedCache(
                    f"no cache directory is writable or holds kernel {func.__qualname__}: "
                    f"tried {', '.join(_candidates(func))}{detail}")
        return dispatcher

    return decorate
