"""Coverage of the shape by the sensing balls, on a fixed interior sample."""

from __future__ import annotations

import numpy as np

from ._cache import njit
from .records import CoverageState

__all__ = ["ball_bits", "coverage_update", "union_count", "unique_counts"]


@njit(cache=True, nogil=True)
def ball_bits(centres, rows, r2, sx, sy, sz, cell_start, lo, h, dims, bits):
    """Membership bitsets of coverage balls over the samples.

    Parameters
    ----------
    centres : (n, 3) float64
        Ball centres per slot.
    rows : (b,) int
        The slots whose bitset to compute.
    r2 : float
        Squared ball radius: a sample with ``d2 <= r2`` is inside.
    sx, sy, sz : (s,) float64
        Sample coordinates, sorted by grid cell.
    cell_start : (c + 1,) int
        Samples ``cell_start[c]:cell_start[c + 1]`` are those of cell c.
    lo : (3,) float64
        Grid origin; cell size ``h``; ``dims`` (3,) cells per axis.
    bits : (n, w) uint64, in/out
        Bit ``s % 64`` of word ``s // 64`` of row i: sample s is in ball i.
    """
    r = np.sqrt(r2)
    nx, ny, nz = dims[0], dims[1], dims[2]
    for a in range(rows.shape[0]):
        i = rows[a]
        for w in range(bits.shape[1]):
            bits[i, w] = 0
        cx, cy, cz = centres[i, 0], centres[i, 1], centres[i, 2]
        i0 = max(int(np.floor((cx - r - lo[0]) / h)), 0)
        i1 = min(int(np.floor((cx + r - lo[0]) / h)), nx - 1)
        j0 = max(int(np.floor((cy - r - lo[1]) / h)), 0)
        j1 = min(int(np.floor((cy + r - lo[1]) / h)), ny - 1)
        for ii in range(i0, i1 + 1):
            # Distance from the centre to the column's x and y ranges: the
            # ball's chord through the column bounds its z range.
            x0 = lo[0] + ii * h
            ex = max(x0 - cx, cx - (x0 + h), 0.0)
            for jj in range(j0, j1 + 1):
                y0 = lo[1] + jj * h
                ey = max(y0 - cy, cy - (y0 + h), 0.0)
                rem = r2 - ex * ex - ey * ey
                if rem < 0.0:
                    continue
                hz = np.sqrt(rem)
                k0 = max(int(np.floor((cz - hz - lo[2]) / h)), 0)
                k1 = min(int(np.floor((cz + hz - lo[2]) / h)), nz - 1)
                if k1 < k0:
                    continue
                base = (ii * ny + jj) * nz
                s = cell_start[base + k0]
                s1 = cell_start[base + k1 + 1]
                # Word by word: the bits of one 64-sample word gather in a
                # register, stored once.
                while s < s1:
                    w = s >> 6
                    e = min(s1, (w + 1) << 6)
                    m = np.uint64(0)
                    # An unsigned range: without numba's negative-index
                    # test the loop vectorises.
                    for t in range(np.uint64(s), np.uint64(e)):
                        dx = sx[t] - cx
                        dy = sy[t] - cy
                        dz = sz[t] - cz
                        inside = np.uint64((dx * dx + dy * dy) + dz * dz <= r2)
                        m |= inside << (t & np.uint64(63))
                    bits[i, w] |= m
                    s = e


@njit(cache=True, nogil=True)
def coverage_update(pos, s_idx, cv):
    """Renew the ball bitsets of the sensing ARs ``s_idx`` that moved, then count their union.

    ``cv``: a :class:`~swarm_env.kernels.records.CoverageState`, or the plain
    tuple of its fields (a call from Python). A slot's bitset is recomputed
    (:func:`ball_bits`) only where ``cv.bits_at`` (n, 3), the centre it was
    computed for, differs from ``pos``; ``cv.bits_at`` is updated. Writes the
    union of the rows ``s_idx`` to ``cv.union`` (w,).

    Returns
    -------
    count : int
        Samples inside at least one ball of ``s_idx``.
    """
    cv = CoverageState(*cv)
    bits_at = cv.bits_at
    stale = np.empty(s_idx.shape[0], np.int64)
    ns = 0
    for a in range(s_idx.shape[0]):
        i = s_idx[a]
        if pos[i, 0] != bits_at[i, 0] or pos[i, 1] != bits_at[i, 1] or pos[i, 2] != bits_at[i, 2]:
            stale[ns] = i
            ns += 1
            bits_at[i, 0] = pos[i, 0]
            bits_at[i, 1] = pos[i, 1]
            bits_at[i, 2] = pos[i, 2]
    if ns:
        ball_bits(pos, stale[:ns], cv.r2, cv.sx, cv.sy, cv.sz, cv.cell_start, cv.lo, cv.h, cv.dims,
                  cv.bits)
    return union_count(cv.bits, s_idx, cv.union)


@njit(cache=True, nogil=True)
def _popcount64(x):
    x = x - ((x >> np.uint64(1)) & np.uint64(0x5555555555555555))
    x = (x & np.uint64(0x3333333333333333)) + ((x >> np.uint64(2)) & np.uint64(0x3333333333333333))
    x = (x + (x >> np.uint64(4))) & np.uint64(0x0F0F0F0F0F0F0F0F)
    return (x * np.uint64(0x0101010101010101)) >> np.uint64(56)


@njit(cache=True, nogil=True)
def union_count(bits, rows, out):
    """Samples inside at least one ball of ``rows``: writes the union to ``out`` (w,), returns its size."""
    w = bits.shape[1]
    for k in range(w):
        out[k] = 0
    for a in range(rows.shape[0]):
        i = rows[a]
        for k in range(w):
            out[k] |= bits[i, k]
    total = 0
    for k in range(w):
        total += _popcount64(out[k])
    return total


@njit(cache=True, nogil=True)
def unique_counts(bits, rows, out):
    """Per AR of ``rows``, the samples inside its ball and no other ball of ``rows``.

    Parameters
    ----------
    bits : (n, w) uint64
        Ball bitsets (:func:`ball_bits`).
    rows : (r,) int
    out : (n,) int64, out
        The counts in the slots ``rows``, zeros elsewhere.
    """
    w = bits.shape[1]
    once = np.zeros(w, np.uint64)
    twice = np.zeros(w, np.uint64)
    for a in range(rows.shape[0]):
        i = rows[a]
        for k in range(w):
            b = bits[i, k]
            twice[k] |= once[k] & b
            once[k] |= b
    for i in range(out.shape[0]):
        out[i] = 0
    for a in range(rows.shape[0]):
        i = rows[a]
        c = 0
        for k in range(w):
            c += _popcount64(bits[i, k] & once[k] & ~twice[k])
        out[i] = c
