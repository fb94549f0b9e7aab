"""The CPU features numba compiles the kernels for: what gates their vector paths."""

from __future__ import annotations

import functools

from llvmlite import binding as ll
from numba.core import config

__all__ = ["target_features"]


@functools.cache
def target_features() -> frozenset[str]:
    """The features numba's code generator targets, as numba picks them: ``NUMBA_CPU_FEATURES``
    where set, else the host's (``NUMBA_CPU_NAME`` alone changes the CPU model, not the
    features). Names without the ``+``, e.g. ``"avx512f"``."""
    try:
        feats = config.CPU_FEATURES if config.CPU_FEATURES is not None else (
            ll.get_host_cpu_features().flatten())
    except RuntimeError:  # (features unknown on this platform: no vector path)
        return frozenset()
    return frozenset(f[1:] for f in feats.split(",") if f.startswith("+"))
