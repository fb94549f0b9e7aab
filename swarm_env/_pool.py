"""Worker threads for splitting one large swarm's kernels (they release the GIL).

Only a call from the main thread is split: the vector env already steps its
swarms in threads of its own, one swarm per thread, and splitting inside them
would only make the two compete for the same cores.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

__all__ = ["parts", "run", "chunks", "SPLIT_MIN"]

# From this many alive (or sensing) ARs a swarm's grid search and frontier are split.
SPLIT_MIN = 2048

_POOL: ThreadPoolExecutor | None = None
_LOCK = threading.Lock()
# More parts than this buys little: the rest of a large swarm's step is serial.
MAX_PARTS = 4


def parts() -> int:
    """How many parts a kernel split here should have: 1 off the main thread or on one core."""
    if threading.current_thread() is not threading.main_thread():
        return 1
    return max(1, min(MAX_PARTS, os.cpu_count() or 1))


def chunks(n: int, parts: int) -> list:
    """Index ranges splitting ``n`` rows into ``parts`` (one ``slice(None)`` for one part)."""
    return np.array_split(np.arange(n), parts) if parts > 1 else [slice(None)]


def run(fn: Callable[..., Any], args: Sequence[tuple]) -> list[Any]:
    """``[fn(*a) for a in args]``, the first in this thread and the others in the pool."""
    global _POOL
    if len(args) == 1:
        return [fn(*args[0])]
    with _LOCK:
        if _POOL is None:
            _POOL = ThreadPoolExecutor(MAX_PARTS - 1, thread_name_prefix="swarm-part")
    futures = [_POOL.submit(fn, *a) for a in args[1:]]
    first = fn(*args[0])
    return [first, *(f.result() for f in futures)]
