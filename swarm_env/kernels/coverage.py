"""Coverage of the shape by the sensing balls, on a fixed interior sample."""

from __future__ import annotations

import numpy as np

from ._cache import njit
from .records import CoverageState

__all__ = ["ball_bits", "coverage_update", "union_count", "unique_counts"]


@njit(cache=True, nogil=True)
def ball_bits(centres, rows, r2, sx, sy, sz, cell_start, lo, h, dims, bits):
    """Membership bitsets of coverage balls over the samples.

    A ball's candidates are the samples of the grid cells it meets: per
    column of cells under its bounding square (those the ball reaches that
    hold samples), the run of cells within the ball's chord through the
    column. Each sample of the runs is tested; the others' bits are 0.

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
    n_words = bits.shape[1]
    n_samples = sx.shape[0]
    # Per column a ball reaches: r2 less its squared distance to the column,
    # the column's first cell, and the ball's range of cells in it.
    ey2 = np.empty(ny, np.float64)
    rem = np.empty(nx * ny, np.float64)
    col = np.empty(nx * ny, np.int64)
    k_lo = np.empty(nx * ny, np.int64)
    k_hi = np.empty(nx * ny, np.int64)
    one = np.uint64(1)
    # (Indices unsigned where numba would test them for a negative index.)
    for a in range(rows.shape[0]):
        i = np.uint64(rows[a])
        for w in range(np.uint64(n_words)):
            bits[i, w] = 0
        cx, cy, cz = centres[i, 0], centres[i, 1], centres[i, 2]
        i0 = max(int(np.floor((cx - r - lo[0]) / h)), 0)
        i1 = min(int(np.floor((cx + r - lo[0]) / h)), nx - 1)
        j0 = max(int(np.floor((cy - r - lo[1]) / h)), 0)
        j1 = min(int(np.floor((cy + r - lo[1]) / h)), ny - 1)
        for jj in range(j0, j1 + 1):
            y0 = lo[1] + jj * h
            ey = max(y0 - cy, cy - (y0 + h), 0.0)
            ey2[np.uint64(jj)] = ey * ey
        # The columns within r of the centre (the distance to the column's x
        # and y ranges: the ball's chord through the column then bounds its z
        # range) that hold samples, listed without a branch.
        nc = np.uint64(0)
        unz = np.uint64(nz)
        for ii in range(i0, i1 + 1):
            x0 = lo[0] + ii * h
            ex = max(x0 - cx, cx - (x0 + h), 0.0)
            rx = r2 - ex * ex
            base = np.uint64((ii * ny + j0) * nz)
            for jj in range(np.uint64(j0), np.uint64(j1 + 1)):
                rc = rx - ey2[jj]
                rem[nc] = rc
                col[nc] = base
                nc += np.uint64((not rc < 0.0) & (cell_start[base + unz] > cell_start[base]))
                base += unz
        # Their z ranges, all at once (a loop the compiler vectorises).
        for c in range(nc):
            hz = np.sqrt(rem[c])
            k_lo[c] = max(int(np.floor((cz - hz - lo[2]) / h)), 0)
            k_hi[c] = min(int(np.floor((cz + hz - lo[2]) / h)), nz - 1)
        for c in range(nc):
            if k_hi[c] < k_lo[c]:
                continue
            s = cell_start[np.uint64(col[c] + k_lo[c])]
            s1 = cell_start[np.uint64(col[c] + k_hi[c] + 1)]
            # The run 64 samples at a time, each word of bits from bit s % 64 of word
            # s // 64 into the next word. Its samples are tested in whole groups of 8
            # (the vector width: no scalar remainder), those past the run masked off.
            while s < s1:
                m = np.uint64(0)
                t0 = np.uint64(s)
                n_in = min(s1 - s, 64)
                for q in range(min((n_in + 7) & ~7, n_samples - s)):
                    t = t0 + np.uint64(q)
                    dx = sx[t] - cx
                    dy = sy[t] - cy
                    dz = sz[t] - cz
                    m |= np.uint64((dx * dx + dy * dy) + dz * dz <= r2) << np.uint64(q)
                if n_in < 64:
                    m &= (one << np.uint64(n_in)) - one
                w = np.uint64(s >> 6)
                o = s & 63
                bits[i, w] |= m << np.uint64(o)
                if o + n_in > 64:
                    bits[i, w + one] |= m >> np.uint64(64 - o)
                s += 64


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
