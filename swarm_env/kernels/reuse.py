"""Which observation rows changed since the last step, per key (only their row views are rebuilt)."""

from __future__ import annotations

import numpy as np

from ._cache import njit

__all__ = ["rows_to_refresh"]


@njit(cache=True, nogil=True)
def rows_to_refresh(prev, new, bounds, born, step, max_age, counts, out):
    """Per key of a block, the rows whose bytes changed or whose views are ``max_age`` steps old.

    Parameters
    ----------
    prev, new : (m, w) uint32
        The block of the last step and of this one, as raw bits (a float32
        block viewed as uint32, so that -0.0 and 0.0 differ and a reused row
        holds the very bytes of the new one).
    bounds : (n_keys + 1,) int64
        Key ``k`` occupies columns ``bounds[k]:bounds[k + 1]`` of a row.
    born : (n_keys, m) int64, in/out
        The step each key's row view was taken at; set to ``step`` for the rows returned.
    step, max_age : int
    counts : (n_keys,) int64, out
    out : (n_keys, m) int64, out
        Key ``k``'s rows to take again, ascending, in ``out[k, :counts[k]]``.
    """
    m = new.shape[0]
    ns = len(bounds) - 1
    counts[:] = 0
    for r in range(m):
        rn = new[r]
        ro = prev[r]
        for k in range(ns):
            # Branch-free, over row views, with an unsigned range (no
            # negative-index wraparound): the loop vectorises.
            x = 0
            for j in range(np.uint64(bounds[k]), np.uint64(bounds[k + 1])):
                x |= rn[j] ^ ro[j]
            if x != 0 or step - born[k, r] >= max_age:
                born[k, r] = step
                out[k, counts[k]] = r
                counts[k] += 1
