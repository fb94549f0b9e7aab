"""closeARs and the neighbour graph (Section 4.1, A1): all pairs, or a uniform grid for large swarms."""

from __future__ import annotations

import numpy as np
from numba.cpython.unsafe.numbers import trailing_zeros

from ._bits import LOWEST_BIT
from ._cache import njit
from ._simd import HAS_COMPRESS, HAS_PERMD, PACK_LUT, compress_close8, compress_le8, pack_le8
from .records import GridCells, GridLists, GridRows, ProximityState

__all__ = ["proximity_all", "proximity_grid", "proximity_hashed", "grid_layout", "grid_begin",
           "grid_search", "grid_finish", "grid_degrees", "grid_rows",
           "proximity_changes", "record_changes", "proximity_dense", "proximity_few", "FEW_MAX"]


@njit(cache=True, nogil=True, inline="always")
def _insert(bd, bi, cnt, k, d2, j):
    """Insert (d2, j) into the first ``cnt`` entries of ``bd``/``bi``, sorted by
    (distance, index) and at most ``k`` long; returns the new count."""
    p = cnt if cnt < k else k - 1
    while p > 0 and (bd[p - 1] > d2 or (bd[p - 1] == d2 and bi[p - 1] > j)):
        bd[p] = bd[p - 1]
        bi[p] = bi[p - 1]
        p -= 1
    bd[p] = d2
    bi[p] = j
    return cnt + 1 if cnt < k else k


@njit(cache=True, nogil=True, inline="always")
def _consider(bd, bi, cnt, k, d2, j, thr, t_close):
    """Candidate ``j`` at squared distance ``d2`` for the ``cnt`` nearest so far (``bd``/``bi``,
    by (distance, index), at most ``k``) under the bound ``thr``; returns the new count and
    bound (the k-th distance once there are k)."""
    if d2 > thr:
        return cnt, thr
    if cnt == k:
        if d2 == thr and j > bi[k - 1]:
            return cnt, thr
    elif d2 >= t_close:
        return cnt, thr
    cnt = _insert(bd, bi, cnt, k, d2, j)
    if cnt == k:
        thr = bd[k - 1]
    return cnt, thr


@njit(cache=True, nogil=True, inline="always")
def _hint_gather(hint, n, local, me, me_id, xi, yi, zi, cx, cy, cz, k, t_close, sd, sj, seen,
                 tag):
    """The ARs of the previous closeAR list ``hint`` (k,) of the AR at ``xi, yi, zi``
    (candidate ``me``) still closer than ``t_close``, with their squared distances: they are
    most likely still the nearest, and bound the scan that follows.

    Candidate b is at ``cx[b], cy[b], cz[b]``; ``local[slot]`` is a slot's candidate index
    (``-1``: not a candidate). Each candidate tried is put in ``seen`` and tagged with the
    AR's ``me_id`` in ``tag`` (a candidate listed twice is tried once). The ones kept go to
    ``sd``/``sj`` (squared distance, slot), in the order of ``hint``.

    Returns
    -------
    cnt : int
        Entries of ``sd``/``sj`` written.
    ns : int
        Entries of ``seen`` written.
    thr : float
        The bound of the scan: the largest of the kept distances if ``k`` were kept
        (every one of the k nearest is then at most that far), else ``t_close``.
    """
    cnt = 0
    ns = 0
    thr = 0.0
    for c in range(k):
        j = hint[c]
        if j < 0 or j >= n:
            continue
        b = local[j]
        if b < 0:
            continue
        if tag[b] == me_id:
            continue  # (listed twice)
        tag[b] = me_id
        seen[ns] = b
        ns += 1
        if b == me:
            continue
        dx = xi - cx[b]
        dy = yi - cy[b]
        dz = zi - cz[b]
        d2 = (dx * dx + dy * dy) + dz * dz
        if d2 < t_close:
            sd[cnt] = d2
            sj[cnt] = j
            cnt += 1
            thr = max(thr, d2)
    return cnt, ns, thr if cnt == k else t_close


@njit(cache=True, nogil=True, inline="always")
def _distances(xi, yi, zi, cx, cy, cz, nq, me, thr, t_close, seen, ns, row, flag):
    """Squared distances ``row`` (nq,) from ``xi, yi, zi`` to the candidates (``inf`` for
    ``me`` itself and padding to whole words of 8), and ``flag`` (a 0/1 byte each, zero
    padded likewise): the candidates within ``thr`` and closer than ``t_close``, other
    than ``me`` and the ``seen`` ones.

    One branch-free pass (it vectorises): the scans over the candidates then
    take one well-predicted branch per candidate, or per 8 of them.
    """
    for b in range(nq):
        dx = xi - cx[b]
        dy = yi - cy[b]
        dz = zi - cz[b]
        d2 = (dx * dx + dy * dy) + dz * dz
        row[b] = d2
        flag[b] = (d2 <= thr) & (d2 < t_close)
    for b in range(nq, (nq + 7) // 8 * 8):
        row[b] = np.inf
        flag[b] = 0
    row[me] = np.inf
    flag[me] = 0
    for e in range(ns):
        flag[seen[e]] = 0


@njit(cache=True, nogil=True, inline="always")
def _row_distances(xi, yi, zi, cx, cy, cz, nq, me, row):
    """Squared distances ``row`` (nq,) from ``xi, yi, zi`` to the candidates (``inf`` for
    ``me`` itself and padding to whole groups of 8): :func:`_distances` without the flags."""
    for b in range(nq):
        dx = xi - cx[b]
        dy = yi - cy[b]
        dz = zi - cz[b]
        row[b] = (dx * dx + dy * dy) + dz * dz
    for b in range(nq, (nq + 7) // 8 * 8):
        row[b] = np.inf
    row[me] = np.inf


@njit(cache=True, nogil=True, inline="always")
def _hint_bound(hint, n, local, row, k, t_close):
    """The bound of the closeAR candidates of an AR from its previous list ``hint`` (k,): the
    largest squared distance ``row[local[slot]]`` of its ARs still closer than ``t_close`` if
    there are ``k`` of them, else ``t_close``.

    The candidates within the bound are then at least ``k`` (and the k nearest among them)
    unless the list named an AR twice: the caller checks that count.
    """
    cnt = 0
    thr = 0.0
    for c in range(k):
        j = hint[c]
        if j < 0 or j >= n:
            continue
        b = local[j]
        if b < 0:
            continue
        d2 = row[b]
        if d2 < t_close:
            cnt += 1
            thr = max(thr, d2)
    return thr if cnt == k else t_close


@njit(cache=True, nogil=True, inline="always")
def _mask8(words, w):
    """The flags of bytes ``8 w .. 8 w + 7`` of a 0/1 byte array (viewed as ``words``), as the
    bits of an 8-bit mask (byte e in bit e; the byte order of every CPU numba targets)."""
    return (words[w] * np.uint64(0x0102040810204080)) >> np.uint64(56)


@njit(cache=True, nogil=True, inline="always")
def _pop_lowest(w, bits):
    """The flagged candidate ``8 w + e`` of the lowest set bit e of ``bits``, and the rest."""
    return w * 8 + np.int64(LOWEST_BIT[bits]), bits & (bits - np.uint64(1))


# Candidate lists up to this long are ordered by bucket (:func:`_select`); longer ones (a
# first update, without previous lists) by insertion.
_BUCKET_MAX = 32
_BUCKETS = 64


@njit(cache=True, nogil=True, inline="always")
def _select(sd, sj, cnt, k, key, bd, bi, fill):
    """The ``k`` nearest of the ``cnt`` candidates ``sd``/``sj`` (squared distance, slot: all
    closer than ``t_close``, slots distinct), by (distance, index), into ``bd``/``bi``;
    returns how many (``min(cnt, k)``).

    A short list (the previous list and the few that came closer, the usual case) is
    spread over ``_BUCKETS`` buckets of distance (a counting sort, which does not depend on
    the order in which the candidates came) and then put in exact order by insertion: the
    buckets leave few out of place, so that pass takes few unpredictable branches.
    Longer lists are inserted one by one into the k nearest. ``key`` (>= cnt,) int and
    ``fill`` (_BUCKETS + 1,) int are scratch; ``bd``/``bi`` must hold ``cnt`` entries.
    """
    if cnt > _BUCKET_MAX:
        c2 = 0
        thr = np.inf
        for e in range(cnt):
            c2, thr = _consider(bd, bi, c2, k, sd[e], sj[e], thr, np.inf)
        return c2
    hi = 0.0
    for e in range(cnt):
        hi = max(hi, sd[e])
    # (A bucket index within 0 .. _BUCKETS - 1 whatever the distances: no overflow to inf.)
    scale = (_BUCKETS - 1) / hi if hi > 1e-300 else 0.0
    for q in range(_BUCKETS + 1):
        fill[q] = 0
    for e in range(cnt):
        q = min(np.int64(sd[e] * scale), _BUCKETS - 1)
        key[e] = q
        fill[q + 1] += 1
    for q in range(_BUCKETS):
        fill[q + 1] += fill[q]
    for e in range(cnt):
        q = key[e]
        p = fill[q]
        fill[q] = p + 1
        bd[p] = sd[e]
        bi[p] = sj[e]
    for e in range(1, cnt):
        d2 = bd[e]
        j = bi[e]
        p = e
        while p > 0 and (bd[p - 1] > d2 or (bd[p - 1] == d2 and bi[p - 1] > j)):
            bd[p] = bd[p - 1]
            bi[p] = bi[p - 1]
            p -= 1
        bd[p] = d2
        bi[p] = j
    return min(cnt, k)


@njit(cache=True, nogil=True, inline="always")
def _alive_coords(pos, alive_idx):
    """Each slot's index in ``alive_idx`` ((n,) int64, -1 where not alive) and the alive ARs'
    coordinates ((m,) float64 each)."""
    m = alive_idx.shape[0]
    local = np.full(pos.shape[0], -1, np.int64)
    px = np.empty(m)
    py = np.empty(m)
    pz = np.empty(m)
    for a in range(m):
        local[alive_idx[a]] = a
        px[a] = pos[alive_idx[a], 0]
        py[a] = pos[alive_idx[a], 1]
        pz[a] = pos[alive_idx[a], 2]
    return local, px, py, pz


@njit(cache=True, nogil=True, inline="always")
def _select_scratch(m, k):
    """The scratch of :func:`_select` for up to ``m + k`` candidates: kd, kj, key, bd, bi, fill."""
    return (np.empty(m + k), np.empty(m + k, np.int64), np.empty(m + k, np.int64),
            np.empty(m + k), np.empty(m + k, np.int64), np.empty(_BUCKETS + 1, np.int64))


@njit(cache=True, nogil=True, inline="always")
def _take_flagged(words, nw, row, ids, kd, kj, cnt):
    """Append the flagged candidates of the first ``nw`` words (distance ``row[b]``, slot
    ``ids[b]``) to ``kd`` / ``kj`` from ``cnt`` on, in order; the new count."""
    for w in range(nw):
        bits = _mask8(words, w)
        while bits:
            b, bits = _pop_lowest(w, bits)
            kd[cnt] = row[b]
            kj[cnt] = ids[b]
            cnt += 1
    return cnt


@njit(cache=True, nogil=True, inline="always")
def _edge_row_plain(out, ne, src, row, nq, bound, pk):
    """``out[ne:]`` = the entries of ``src[:nq]`` whose ``row[:nq] <= bound``, in order;
    returns ``ne`` plus their count. The entry past them is ``src[nq - 1]`` when that one
    is not kept (each entry is written, then counted); ``pk`` is unused."""
    for b in range(nq):
        out[np.uint64(ne)] = src[b]
        ne += row[b] <= bound
    return ne


@njit(cache=True, nogil=True, inline="always")
def _edge_row_packed(out, ne, src, row, nq, bound, pk):
    """:func:`_edge_row_plain` 8 at a time (:func:`~swarm_env.kernels._simd.pack_le8`) into
    the scratch ``pk`` (>= nq rounded up to 8, plus 8), then copied: ``out`` gets the same
    bytes, the entry past the row included. ``src`` and ``row`` hold ``nq`` rounded up to 8
    entries, the padding never within ``bound``."""
    c = 0
    for b in range(0, nq, 8):
        c = pack_le8(pk, c, src, row, b, bound, PACK_LUT)
    for e in range(c):
        out[np.uint64(ne + e)] = pk[e]
    ne += c
    if not row[nq - 1] <= bound:
        out[np.uint64(ne)] = src[nq - 1]
    return ne


# Chosen at import: only the chosen one is compiled (pack_le8 is an AVX2 instruction).
_edge_row = _edge_row_packed if HAS_PERMD else _edge_row_plain


@njit(cache=True, nogil=True, inline="always")
def _empty_rows(indptr, slot, i, ne):
    """Close the (empty) CSR rows of the dead slots ``slot .. i - 1``; returns ``i``."""
    while slot < i:
        indptr[slot + 1] = ne
        slot += 1
    return slot


@njit(cache=True, nogil=True, inline="always")
def _store_close(close_idx, close_d2, close_nb, i, cnt, bi, bd, t_nb):
    """Row ``i`` of the closeAR lists from the ``cnt`` nearest found (slots ``bi``, squared
    distances ``bd``); the rest of the row keeps its padding."""
    for c in range(cnt):
        close_idx[i, c] = bi[c]
        close_d2[i, c] = bd[c]
        close_nb[i, c] = bd[c] < t_nb


@njit(cache=True, nogil=True, inline="always")
def _cell_at(gx, gy, gz, dims):
    """Flat index of grid cell (gx, gy, gz), or -1 outside the ``dims`` grid."""
    if gx < 0 or gx >= dims[0] or gy < 0 or gy >= dims[1] or gz < 0 or gz >= dims[2]:
        return -1
    return (gx * dims[1] + gy) * dims[2] + gz


@njit(cache=True, nogil=True)
def proximity_all(pos, alive_idx, k, t_close, t_nb, t_edge, close_idx, close_d2, close_nb,
                  indptr, indices):
    """closeARs and neighbour lists of every alive AR, from all pairwise distances.

    Parameters
    ----------
    pos : (n, 3) float64
    alive_idx : (m,) int64
        Alive slots, increasing.
    k : int
        closeARs kept per AR.
    t_close, t_nb, t_edge : float
        Squared-distance bounds: closeAR ``d2 < t_close``, neighbour flag of a
        closeAR ``d2 < t_nb``, graph edge ``d2 <= t_edge``.
    close_idx : (n, k) int64, in/out
        In: the previous lists (a hint only: any content gives the same
        result). Out: closeARs by (distance, index), ``-1`` padding (and for
        dead rows).
    close_d2 : (n, k) float64, out
        Their squared distances, ``inf`` padding.
    close_nb : (n, k) bool, out
        closeAR is within ``r_sc``.
    indptr : (n + 1,) int32, out
    indices : (>= m * m,) int32, out
        Symmetric CSR adjacency over slots, each row in increasing index
        order, in the first ``indptr[n]`` entries.
    """
    n = pos.shape[0]
    m = alive_idx.shape[0]
    inf = np.inf
    close_idx_in = close_idx.copy()
    close_idx[:] = -1
    close_d2[:] = inf
    close_nb[:] = False
    local, px, py, pz = _alive_coords(pos, alive_idx)
    mw = (m + 7) // 8 * 8
    row = np.empty(mw)
    # alive_idx, padded for compress_le8 and compress_close8
    slots = np.zeros(mw, np.int32)
    slots64 = np.zeros(mw, np.int64)
    for a in range(m):
        slots[a] = alive_idx[a]
        slots64[a] = alive_idx[a]
    # Per AR of the row, whether it is a closeAR candidate (bytes read 8 at a time).
    flag = np.zeros(mw, np.uint8)
    words = flag.view(np.uint64)
    pk = np.empty(mw + 8, np.int32)  # a neighbour row, packed (_edge_row)
    seen = np.empty(k, np.int64)
    tag = np.full(m, -1, np.int64)
    # The candidates of a row (squared distance, slot) and their k nearest; scratch.
    kd, kj, key, bd, bi, fill = _select_scratch(m, k)
    ne = 0
    indptr[0] = 0
    slot = 0
    for a in range(m):
        i = alive_idx[a]
        slot = _empty_rows(indptr, slot, i, ne)
        xi, yi, zi = px[a], py[a], pz[a]
        if HAS_COMPRESS:
            # Every AR within the bound of the previous list, packed 8 at a time.
            _row_distances(xi, yi, zi, px, py, pz, m, a, row)
            for b in range(0, m, 8):
                ne = compress_le8(indices, ne, slots, row, b, t_edge)
            if not row[m - 1] <= t_edge:
                # The entry past the row: the last AR, as the loop below leaves it (the
                # scratch ``indices`` is then the same bytes either way).
                indices[np.uint64(ne)] = slots[m - 1]
            thr = _hint_bound(close_idx_in[i], n, local, row, k, t_close)
            cnt = 0
            for b in range(0, m, 8):
                cnt = compress_close8(kd, kj, cnt, row, slots64, b, thr, t_close)
            if cnt < k and thr < t_close:  # (the previous list named an AR twice)
                cnt = 0
                for b in range(0, m, 8):
                    cnt = compress_close8(kd, kj, cnt, row, slots64, b, t_close, t_close)
        else:
            # The previous list's ARs, then the flagged others (few), 8 at a time.
            cnt, ns, thr = _hint_gather(close_idx_in[i], n, local, a, a, xi, yi, zi, px, py,
                                        pz, k, t_close, kd, kj, seen, tag)
            _distances(xi, yi, zi, px, py, pz, m, a, thr, t_close, seen, ns, row, flag)
            ne = _edge_row(indices, ne, slots, row, m, t_edge, pk)
            cnt = _take_flagged(words, words.shape[0], row, alive_idx, kd, kj, cnt)
        indptr[i + 1] = ne
        slot = i + 1
        cnt = _select(kd, kj, cnt, k, key, bd, bi, fill)
        _store_close(close_idx, close_d2, close_nb, i, cnt, bi, bd, t_nb)
    _empty_rows(indptr, slot, n, ne)


@njit(cache=True, nogil=True, inline="always")
def _cell_hash(cx, cy, cz, mask):
    return ((cx * 73856093) ^ (cy * 19349663) ^ (cz * 83492791)) & mask


@njit(cache=True, nogil=True)
def proximity_hashed(pos, alive_idx, k, t_close, t_nb, t_edge, close_idx, close_d2, close_nb,
                      indptr, indices):
    """:func:`proximity_grid` for a sparse swarm: cells found through a hash table.

    Cells are ``h`` = half the closeAR range (a hair more): every AR closer
    than ``h`` -- every neighbour, and at the paper's densities every one of
    the k nearest -- lies in the 27 cells around an AR; the ring of cells
    beyond is searched only for an AR whose k-th nearest is farther than
    ``h``. Each candidate's own cell is compared with the scanned one, so a
    hash collision never counts an AR twice. The kept lists follow the same
    (distance, index) order and exact tests as :func:`proximity_all`, whatever
    the scan order, so both kernels give identical results.

    Parameters are those of :func:`proximity_all`, but ``indices`` may be any
    size: the returned array holds the adjacency (it is ``indices`` if that
    was large enough).
    """
    n = pos.shape[0]
    m = alive_idx.shape[0]
    inf = np.inf
    close_idx[:] = -1
    close_d2[:] = inf
    close_nb[:] = False
    h = 0.5 * np.sqrt(t_close) * (1.0 + 1e-9)
    # ARs closer than h are in adjacent cells; a margin for the rounding of the cell index.
    t_inner = (h * (1.0 - 1e-6)) ** 2
    lo = np.empty(3)
    for c in range(3):
        lo[c] = inf
    for a in range(m):
        i = alive_idx[a]
        for c in range(3):
            lo[c] = min(lo[c], pos[i, c])
    size = 1
    while size < 2 * m:
        size *= 2
    mask = size - 1
    cell = np.empty((m, 3), np.int64)
    bucket = np.empty(m, np.int64)
    start = np.zeros(size + 1, np.int64)
    for a in range(m):
        i = alive_idx[a]
        for c in range(3):
            # Clamped (a non-expanding map: close ARs stay in adjacent cells) so
            # that a swarm spread over 1e30 m cannot overflow the index.
            cell[a, c] = np.int64(min(np.floor((pos[i, c] - lo[c]) / h), 2.0 ** 40))
        bucket[a] = _cell_hash(cell[a, 0], cell[a, 1], cell[a, 2], mask)
        start[bucket[a] + 1] += 1
    for b in range(size):
        start[b + 1] += start[b]
    fill = start[:-1].copy()
    order = np.empty(m, np.int64)
    for a in range(m):
        order[fill[bucket[a]]] = a
        fill[bucket[a]] += 1
    nbrs = np.empty(m, np.int32)
    bd, bi = np.empty(k), np.empty(k, np.int64)  # the k nearest so far: squared distances, slots
    ne = slot = 0
    indptr[0] = 0
    for a in range(m):
        i = alive_idx[a]
        slot = _empty_rows(indptr, slot, i, ne)
        xi, yi, zi = pos[i, 0], pos[i, 1], pos[i, 2]
        cnt = 0
        nn = 0
        for ring in range(2):
            if ring == 1 and cnt == k and bd[k - 1] < t_inner:
                break  # the k nearest all lie within h: the outer ring cannot change them
            reach = ring + 1
            for dx in range(-reach, reach + 1):
                for dy in range(-reach, reach + 1):
                    for dz in range(-reach, reach + 1):
                        if ring == 1 and max(abs(dx), max(abs(dy), abs(dz))) < 2:
                            continue
                        cx, cy, cz = cell[a, 0] + dx, cell[a, 1] + dy, cell[a, 2] + dz
                        hb = _cell_hash(cx, cy, cz, mask)
                        for q in range(start[hb], start[hb + 1]):
                            b = order[q]
                            if b == a or cell[b, 0] != cx or cell[b, 1] != cy or cell[b, 2] != cz:
                                continue
                            j = alive_idx[b]
                            ex = xi - pos[j, 0]
                            ey = yi - pos[j, 1]
                            ez = zi - pos[j, 2]
                            d2 = (ex * ex + ey * ey) + ez * ez
                            if d2 <= t_edge:
                                nbrs[nn] = j
                                nn += 1
                            if d2 >= t_close:
                                continue
                            if cnt == k and (d2 > bd[k - 1] or (d2 == bd[k - 1] and j > bi[k - 1])):
                                continue
                            cnt = _insert(bd, bi, cnt, k, d2, j)
        if ne + nn > indices.shape[0]:
            # (Zeros: the returned array's unused tail is then the same bytes on every run.)
            grown = np.zeros(max(2 * indices.shape[0], ne + nn), np.int32)
            # (A loop, not a slice assignment: that compiles numba's shape-mismatch message,
            # about a second of a cold start.)
            for c in range(ne):
                grown[c] = indices[c]
            indices = grown
        row = np.sort(nbrs[:nn])
        for e in range(nn):
            indices[ne + e] = row[e]
        ne += nn
        indptr[i + 1] = ne
        slot = i + 1
        _store_close(close_idx, close_d2, close_nb, i, cnt, bi, bd, t_nb)
    _empty_rows(indptr, slot, n, ne)
    return indices


@njit(cache=True, nogil=True)
def proximity_grid(pos, alive_idx, k, t_close, t_nb, t_edge, close_idx, close_d2, close_nb,
                   indptr, indices):
    """:func:`proximity_all` through a uniform grid: the same outputs in O(m) expected time.

    Cells are ``h`` = half the closeAR range (a hair more), so every AR closer
    than ``h`` -- every neighbour, and at the paper's densities each of the k
    nearest -- lies in the 27 cells around an AR. The ARs are sorted by cell
    (:func:`grid_layout`); for each cell the ARs of its 27 cells are copied
    into contiguous arrays once, in slot order, and every AR of the cell scans
    them without branches, as :func:`proximity_all` scans all ARs
    (:func:`grid_search`). An AR whose k-th nearest is farther than ``h`` also
    searches the ring of cells beyond. Each neighbour row so comes out in index
    order, and the rows are copied into the CSR (:func:`grid_finish`).
    The kept lists follow the same (distance, index) order and exact tests as
    :func:`proximity_all`, whatever the scan order, so both give identical
    results. A swarm spread so thin that the grid would have many more cells
    than ARs is searched through a hash table (:func:`proximity_hashed`).

    Parameters are those of :func:`proximity_all`, but ``indices`` may be any
    size: the returned array holds the adjacency (``indices`` itself if it
    was large enough).
    """
    hashed, dims, start, sx, sy, sz, sj, where = grid_layout(pos, alive_idx, t_close)
    if hashed:
        return proximity_hashed(pos, alive_idx, k, t_close, t_nb, t_edge, close_idx, close_d2,
                                 close_nb, indptr, indices)
    m = alive_idx.shape[0]
    hint, raw_start, raw_end = grid_begin(close_idx, close_d2, close_nb, m)
    # The records as plain tuples, as the engine passes them: one signature.
    raw, _ = grid_search(0, dims[0] * dims[1] * dims[2], (dims, start, sx, sy, sz, sj),
                         (hint, k, t_close, t_nb, t_edge, close_idx, close_d2, close_nb),
                         (np.empty(max(indices.shape[0], 16 * m), np.int32), raw_start, raw_end))
    return grid_finish(alive_idx, where, raw, raw_start, raw_end, indptr, indices)


@njit(cache=True, nogil=True)
def grid_layout(pos, alive_idx, t_close):
    """The grid of :func:`proximity_grid`: the alive ARs sorted by cell.

    Returns
    -------
    hashed : bool
        The grid would have many more cells than ARs (search a hash table instead;
        the other results are then empty).
    dims : (3,) int64
        Cells per axis.
    start : (cells + 1,) int64
        Sorted ARs of cell f are ``start[f] .. start[f + 1] - 1``.
    sx, sy, sz : (m,) float64
        Their coordinates, sorted.
    sj : (m,) int64
        Their slots.
    where : (m,) int64
        The sorted position of alive AR ``a``.
    """
    m = alive_idx.shape[0]
    inf = np.inf
    h = 0.5 * np.sqrt(t_close) * (1.0 + 1e-9)
    lo = np.full(3, inf)
    hi = np.full(3, -inf)
    for a in range(m):
        i = alive_idx[a]
        for c in range(3):
            lo[c] = min(lo[c], pos[i, c])
            hi[c] = max(hi[c], pos[i, c])
    dims = np.ones(3, np.int64)
    cells = 1.0
    for c in range(3):
        span = (hi[c] - lo[c]) / h if m else 0.0
        cells *= span + 1.0
        if cells <= 4.0 * m + 64.0:
            dims[c] = np.int64(np.floor(span)) + 1
    empty = np.empty(0)
    none = np.empty(0, np.int64)
    if cells > 4.0 * m + 64.0:
        return True, dims, none, empty, empty, empty, none, none
    nc = dims[0] * dims[1] * dims[2]
    flat = np.empty(m, np.int64)
    start = np.zeros(nc + 1, np.int64)
    for a in range(m):
        i = alive_idx[a]
        f = 0
        for c in range(3):
            f = f * dims[c] + min(np.int64(np.floor((pos[i, c] - lo[c]) / h)), dims[c] - 1)
        flat[a] = f
        start[f + 1] += 1
    for f in range(nc):
        start[f + 1] += start[f]
    fill = start[:-1].copy()
    sx = np.empty(m)
    sy = np.empty(m)
    sz = np.empty(m)
    sj = np.empty(m, np.int64)
    where = np.empty(m, np.int64)
    for a in range(m):
        q = fill[flat[a]]
        fill[flat[a]] += 1
        i = alive_idx[a]
        sx[q], sy[q], sz[q], sj[q] = pos[i, 0], pos[i, 1], pos[i, 2], i
        where[a] = q
    return False, dims, start, sx, sy, sz, sj, where


@njit(cache=True, nogil=True)
def grid_begin(close_idx, close_d2, close_nb, m):
    """Clear the closeAR lists for :func:`grid_search` (-1, inf, False).

    Returns
    -------
    hint : (n, k) int64
        The previous lists (the searches' first guesses).
    raw_start, raw_end : (m,) int64
        Zeros, for the searches to fill.
    """
    hint = close_idx.copy()
    close_idx[:] = -1
    close_d2[:] = np.inf
    close_nb[:] = False
    # (Zeros, not uninitialised: the same bytes on every run, which a replay checks.)
    return hint, np.zeros(m, np.int64), np.zeros(m, np.int64)


@njit(cache=True, nogil=True)
def grid_search(f0, f1, cells, lists, rows):
    """The closeARs and neighbours of the ARs of cells ``f0 .. f1 - 1`` (:func:`grid_layout`).

    Parameters
    ----------
    f0, f1 : int
        The range of cells searched.
    cells : GridCells
        Or the plain tuple of its fields: the alive ARs sorted by cell (m of them).
    lists : GridLists
        Or the plain tuple of its fields: the previous lists ``hint`` (n, k), the
        bounds, and the rows of ``close_idx``, ``close_d2`` and ``close_nb``
        (cleared to -1, inf, False beforehand, :func:`grid_begin`) that the
        range's ARs write.
    rows : GridRows
        Or the plain tuple of its fields: the range's ARs' neighbours, in
        increasing index order, go to ``raw`` from its start: sorted AR ``q``'s are
        ``raw[raw_start[q]:raw_end[q]]``.

    Cell ranges that do not overlap touch disjoint rows, so they can run at
    once (each with its own ``raw``).

    Returns
    -------
    raw : (>= ne,) int32
        ``rows.raw``, or a larger copy if it was too small.
    ne : int
        Entries of ``raw`` used.
    """
    cells, lists, rows = GridCells(*cells), GridLists(*lists), GridRows(*rows)
    dims, start, sj = cells.dims, cells.start, cells.sj
    sx, sy, sz = cells.sx, cells.sy, cells.sz
    hint, k, t_close, t_nb = lists.hint, lists.k, lists.t_close, lists.t_nb
    t_edge, close_idx = lists.t_edge, lists.close_idx
    close_d2, close_nb = lists.close_d2, lists.close_nb
    raw, raw_start, raw_end = rows.raw, rows.raw_start, rows.raw_end
    n = hint.shape[0]
    h = 0.5 * np.sqrt(t_close) * (1.0 + 1e-9)
    t_inner = (h * (1.0 - 1e-6)) ** 2
    m = sx.shape[0]
    cx = np.empty(m)
    cy = np.empty(m)
    cz = np.empty(m)
    cj = np.empty(m, np.int64)
    cj32 = np.zeros((m + 7) // 8 * 8, np.int32)  # cj, padded for compress_le8
    row = np.empty((m + 7) // 8 * 8)
    flag = np.zeros((m + 7) // 8 * 8, np.uint8)
    words = flag.view(np.uint64)
    pk = np.empty((m + 7) // 8 * 8 + 8, np.int32)  # a neighbour row, packed (_edge_row)
    seen = np.empty(k, np.int64)
    tag = np.full(m, -1, np.int64)
    local = np.full(n, -1, np.int64)  # candidate index of a slot, for the current cell
    nw = (n + 63) // 64
    present = np.zeros(nw, np.uint64)  # the candidates' slots, for the current cell
    # Each slot's coordinates (the sorted ones, put back by slot: the same values), a row
    # each: one cache line per candidate gathered.
    at = np.empty((n, 4))
    for q in range(m):
        at[sj[q], 0], at[sj[q], 1], at[sj[q], 2] = sx[q], sy[q], sz[q]
    # The candidates of an AR (squared distance, slot) and its k nearest; scratch.
    kd, kj, key, bd, bi, fill = _select_scratch(m, k)
    ne = 0
    for f in range(f0, f1):
        if start[f] == start[f + 1]:
            continue
        fz = f % dims[2]
        fy = (f // dims[2]) % dims[1]
        fx = f // (dims[1] * dims[2])
        # The ARs of the 27 cells as a bitset of slots, read back in slot order: each
        # neighbour row then comes out sorted, and the CSR takes the rows as they are.
        w_lo = nw
        w_hi = 0
        for dx in range(-1, 2):
            for dy in range(-1, 2):
                for dz in range(-1, 2):
                    g = _cell_at(fx + dx, fy + dy, fz + dz, dims)
                    if g < 0:
                        continue
                    for q in range(start[g], start[g + 1]):
                        w = sj[q] >> 6
                        present[w] |= np.uint64(1) << np.uint64(sj[q] & 63)
                        w_lo = min(w_lo, w)
                        w_hi = max(w_hi, w + 1)
        nq = 0
        for w in range(w_lo, w_hi):
            bits = present[w]
            present[w] = 0
            while bits:
                j = w * 64 + np.int64(trailing_zeros(bits))
                bits &= bits - np.uint64(1)
                cx[nq], cy[nq], cz[nq], cj[nq] = at[j, 0], at[j, 1], at[j, 2], j
                cj32[nq] = j
                local[j] = nq
                nq += 1
        for q0 in range(start[f], start[f + 1]):
            xi, yi, zi = sx[q0], sy[q0], sz[q0]
            i = sj[q0]
            me = local[i]
            cnt, ns, thr = _hint_gather(hint[i], n, local, me, q0, xi, yi, zi, cx, cy, cz, k,
                                        t_close, kd, kj, seen, tag)
            _distances(xi, yi, zi, cx, cy, cz, nq, me, thr, t_close, seen, ns, row, flag)
            if ne + nq > raw.shape[0]:
                # (Zeros: the returned array's unused tail is then the same bytes on every run.)
                grown = np.zeros(2 * raw.shape[0] + nq, np.int32)
                for c in range(ne):  # (a loop: see proximity_hashed's)
                    grown[c] = raw[c]
                raw = grown
            raw_start[q0] = ne
            if HAS_COMPRESS:
                for b in range(0, nq, 8):
                    ne = compress_le8(raw, ne, cj32, row, b, t_edge)
                if not row[nq - 1] <= t_edge:
                    raw[np.uint64(ne)] = cj32[nq - 1]  # (the entry past the row: see proximity_all)
            else:
                ne = _edge_row(raw, ne, cj32, row, nq, t_edge, pk)
            raw_end[q0] = ne
            cnt = _take_flagged(words, (nq + 7) // 8, row, cj, kd, kj, cnt)
            cnt = _select(kd, kj, cnt, k, key, bd, bi, fill)
            if not (cnt == k and bd[k - 1] < t_inner):
                # The k-th nearest may lie beyond h: the ring of cells out to 2 h.
                for dx in range(-2, 3):
                    for dy in range(-2, 3):
                        for dz in range(-2, 3):
                            g = _cell_at(fx + dx, fy + dy, fz + dz, dims)
                            if g < 0 or max(abs(dx), max(abs(dy), abs(dz))) < 2:
                                continue  # (outside the grid, or an inner cell: searched already)
                            for q in range(start[g], start[g + 1]):
                                ex = xi - sx[q]
                                ey = yi - sy[q]
                                ez = zi - sz[q]
                                d2 = (ex * ex + ey * ey) + ez * ez
                                if d2 >= t_close:
                                    continue
                                j = sj[q]
                                if cnt == k and (d2 > bd[k - 1] or (d2 == bd[k - 1] and j > bi[k - 1])):
                                    continue
                                cnt = _insert(bd, bi, cnt, k, d2, j)
            _store_close(close_idx, close_d2, close_nb, i, cnt, bi, bd, t_nb)
        for b in range(nq):
            local[cj[b]] = -1
    return raw, ne


@njit(cache=True, nogil=True)
def grid_finish(alive_idx, where, raw, raw_start, raw_end, indptr, indices):
    """The CSR adjacency (``indptr`` filled, the indices returned: ``indices`` itself if large
    enough) from :func:`grid_search`'s neighbour rows, ``raw`` holding every range's:
    :func:`grid_degrees`, then :func:`grid_rows` of every row."""
    indices = grid_degrees(alive_idx, where, raw_start, raw_end, indptr, indices)
    grid_rows(alive_idx, where, raw, raw_start, raw_end, indptr, indices, 0, indptr.shape[0] - 1)
    return indices


@njit(cache=True, nogil=True)
def grid_degrees(alive_idx, where, raw_start, raw_end, indptr, indices):
    """Fill ``indptr`` from the rows' lengths; returns ``indices``, or a larger array if it is
    too small for the adjacency."""
    n = indptr.shape[0] - 1
    deg = np.zeros(n, np.int64)
    for a in range(alive_idx.shape[0]):
        deg[alive_idx[a]] = raw_end[where[a]] - raw_start[where[a]]
    indptr[0] = 0
    for i in range(n):
        indptr[i + 1] = indptr[i] + deg[i]
    if indices.shape[0] < indptr[n]:
        # (Zeros: the returned array's unused tail is then the same bytes on every run.)
        indices = np.zeros(max(2 * indices.shape[0], indptr[n]), np.int32)
    return indices


@njit(cache=True, nogil=True)
def grid_rows(alive_idx, where, raw, raw_start, raw_end, indptr, indices, j0, j1):
    """Rows ``j0 .. j1 - 1`` of the CSR indices: each alive slot's neighbour row, copied from
    ``raw`` (:func:`grid_search` writes every row in increasing index order).

    Ranges of rows that do not overlap write disjoint parts of ``indices``, so they can
    run at once.
    """
    for a in range(np.searchsorted(alive_idx, j0), np.searchsorted(alive_idx, j1)):
        q = where[a]
        p = np.int64(indptr[alive_idx[a]])
        for e in range(raw_start[q], raw_end[q]):
            indices[np.uint64(p)] = raw[e]
            p += 1


# A dense update with at most this many ARs moved (and the alive set as it was) takes
# proximity_few: Algorithm 1 moves one AR at a time.
FEW_MAX = 4


@njit(cache=True, nogil=True, inline="always")
def _pair_d2(pos, i, j):
    """Squared distance of slots i and j, as the row scans compute it (the same bytes either way
    round: the differences only change sign)."""
    dx = pos[i, 0] - pos[j, 0]
    dy = pos[i, 1] - pos[j, 1]
    dz = pos[i, 2] - pos[j, 2]
    return (dx * dx + dy * dy) + dz * dz


@njit(cache=True, nogil=True)
def proximity_few(pos, alive_idx, movers, k, t_close, t_nb, t_edge, close_idx, close_d2, close_nb,
                  indptr, indices, old_indptr, old_indices):
    """:func:`proximity_all`'s results, bit for bit, when only ``movers`` moved since the lists
    ``close_idx`` and the adjacency ``old_indptr`` / ``old_indices`` were computed, with the same
    alive set: the rows those moves can change are scanned again, the others kept.

    A row keeps its closeAR list unless a mover is on it or a mover came within it (closer
    than its k-th, by (distance, index), or than ``t_close`` while it holds fewer than k); its
    squared distances and neighbour flags are recomputed from the list. A row of the adjacency
    keeps its entries but the movers', which are merged in again in order.

    Parameters
    ----------
    pos : (n, 3) float64
    alive_idx : (m,) int64
        Alive slots, increasing, m >= 2.
    movers : (c,) int64
        The alive slots that moved, increasing.
    close_idx : (n, k) int64, in/out
        In: the lists of the last update (exact, not a hint). Out: as :func:`proximity_all`.
    close_d2, close_nb, indptr, indices
        Out, as :func:`proximity_all` leaves them (``indices`` past the adjacency included).
    old_indptr : (n + 1,) int32
    old_indices : int32
        The adjacency of the last update.
    """
    n = pos.shape[0]
    m = alive_idx.shape[0]
    inf = np.inf
    mover = np.zeros(n, np.bool_)
    for c in movers:
        mover[c] = True
    alive = np.zeros(n, np.bool_)
    for a in range(m):
        alive[alive_idx[a]] = True
    # Which rows to scan again: the movers', and those a move can change.
    redo = np.zeros(n, np.bool_)
    for i in range(n):
        if not alive[i]:
            for c in range(k):
                close_idx[i, c] = -1
                close_d2[i, c] = inf
                close_nb[i, c] = False
            continue
        if mover[i]:
            redo[i] = True
            continue
        cnt = 0
        for c in range(k):
            j = close_idx[i, c]
            if j >= 0:
                cnt += 1
                if mover[j]:
                    redo[i] = True
        if not redo[i]:
            last = close_idx[i, k - 1]
            d_last = _pair_d2(pos, i, last) if cnt == k else inf
            for c in movers:
                d2 = _pair_d2(pos, i, c)
                if d2 < t_close and (cnt < k or d2 < d_last or (d2 == d_last and c < last)):
                    redo[i] = True
                    break
        if not redo[i]:
            for c in range(k):
                j = close_idx[i, c]
                if j >= 0:
                    d2 = _pair_d2(pos, i, j)
                    close_d2[i, c] = d2
                    close_nb[i, c] = d2 < t_nb
                else:
                    close_d2[i, c] = inf
                    close_nb[i, c] = False
    # The rows to redo, scanned as proximity_all's plain loop scans them.
    local, px, py, pz = _alive_coords(pos, alive_idx)
    mw = (m + 7) // 8 * 8
    row = np.empty(mw)
    flag = np.zeros(mw, np.uint8)
    words = flag.view(np.uint64)
    seen = np.empty(k, np.int64)
    tag = np.full(m, -1, np.int64)
    kd, kj, key, bd, bi, fill = _select_scratch(m, k)
    hint = np.empty(k, np.int64)
    for a in range(m):
        i = alive_idx[a]
        if not redo[i]:
            continue
        for c in range(k):
            hint[c] = close_idx[i, c]
            close_idx[i, c] = -1
            close_d2[i, c] = inf
            close_nb[i, c] = False
        xi, yi, zi = px[a], py[a], pz[a]
        cnt, ns, thr = _hint_gather(hint, n, local, a, a, xi, yi, zi, px, py, pz, k, t_close, kd,
                                    kj, seen, tag)
        _distances(xi, yi, zi, px, py, pz, m, a, thr, t_close, seen, ns, row, flag)
        cnt = _take_flagged(words, words.shape[0], row, alive_idx, kd, kj, cnt)
        cnt = _select(kd, kj, cnt, k, key, bd, bi, fill)
        _store_close(close_idx, close_d2, close_nb, i, cnt, bi, bd, t_nb)
    # The adjacency: a mover's row from its distances, every other row merged with the movers.
    ne = 0
    indptr[0] = 0
    for i in range(n):
        if alive[i]:
            if mover[i]:
                for a in range(m):
                    j = alive_idx[a]
                    if j != i and _pair_d2(pos, i, j) <= t_edge:
                        indices[ne] = j
                        ne += 1
            else:
                e = old_indptr[i]
                end = old_indptr[i + 1]
                for c in movers:
                    # (The old entries before mover c, then c if it is now a neighbour.)
                    while e < end and old_indices[e] < c:
                        indices[ne] = old_indices[e]
                        ne += 1
                        e += 1
                    if e < end and old_indices[e] == c:
                        e += 1
                    if _pair_d2(pos, i, c) <= t_edge:
                        indices[ne] = c
                        ne += 1
                while e < end:
                    indices[ne] = old_indices[e]
                    ne += 1
                    e += 1
        indptr[i + 1] = ne
    # (The entry past the adjacency, as proximity_all's last row leaves it: its own AR.)
    indices[ne] = alive_idx[m - 1]


@njit(cache=True, nogil=True)
def proximity_changes(idx, old_idx, nb, old_nb, indptr, old_indptr, indices, old_indices):
    """Whether new closeAR lists / CSR adjacency differ from the old ones.

    Parameters
    ----------
    idx, old_idx : (n, k) int64
    nb, old_nb : (n, k) bool
    indptr, old_indptr : (n + 1,) int32
    indices : (>= indptr[n],) int32
        The new adjacency in its first ``indptr[n]`` entries.
    old_indices : (old_indptr[n],) int32

    Returns
    -------
    close_changed, csr_changed : bool
    """
    close_changed = False
    for i in range(idx.shape[0]):
        for c in range(idx.shape[1]):
            close_changed |= (idx[i, c] != old_idx[i, c]) | (nb[i, c] != old_nb[i, c])
        if close_changed:
            break
    csr_changed = False
    for i in range(indptr.shape[0]):
        if indptr[i] != old_indptr[i]:
            csr_changed = True
            break
    if not csr_changed:
        for e in range(indptr[indptr.shape[0] - 1]):
            if indices[e] != old_indices[e]:
                csr_changed = True
                break
    return close_changed, csr_changed


@njit(cache=True, nogil=True)
def record_changes(pos, alive, old_pos, old_alive):
    """Slots whose position or alive state differ from ``old_pos`` / ``old_alive``, which are updated.

    A NaN stored position always differs (a fresh record).

    Returns
    -------
    changed : (c,) int64
    """
    n = pos.shape[0]
    out = np.empty(n, np.int64)
    c = 0
    for i in range(n):
        if (pos[i, 0] != old_pos[i, 0] or pos[i, 1] != old_pos[i, 1] or pos[i, 2] != old_pos[i, 2]
                or alive[i] != old_alive[i]):
            out[c] = i
            c += 1
            old_pos[i, 0] = pos[i, 0]
            old_pos[i, 1] = pos[i, 1]
            old_pos[i, 2] = pos[i, 2]
            old_alive[i] = alive[i]
    return out[:c].copy()


@njit(cache=True, nogil=True)
def proximity_dense(pos, alive, px):
    """One dense proximity update without obstacles: :func:`record_changes`,
    :func:`proximity_all` and :func:`proximity_changes` in one call.

    (Large swarms take the same three steps with :func:`proximity_grid`,
    called one by one from Python: compiling the grid into this kernel would
    make every first start pay for it.)

    Parameters
    ----------
    pos : (n, 3) float64
    alive : (n,) bool
    px : ProximityState
        Or the plain tuple of its fields (a call from Python): the last
        update's state. ``px.p_pos`` / ``px.p_alive`` are updated in place;
        ``px.hint`` (n, k) holds the previous raw closeAR lists, ``px.buf``
        the adjacency scratch (replaced when too small).

    Returns
    -------
    tuple
        The fields of a :class:`~swarm_env.kernels.records.ProximityResult`, in order:

        changed : (c,) int64
            Slots that moved or died / were added (nothing else is computed if none).
        idx, near : (n, k)
            New closeAR lists and their neighbour flags.
        valid : (n, k) bool
            ``idx >= 0`` if the lists changed (else empty).
        indptr : (n + 1,) int32
        indices : (e,) int32
            The new adjacency if it changed (else empty).
        close_changed, csr_changed : bool
        buf : the scratch, possibly enlarged
    """
    px = ProximityState(*px)
    n = pos.shape[0]
    k = px.k
    buf = px.buf
    same_alive = True
    for i in range(n):
        same_alive &= alive[i] == px.p_alive[i]
    changed = record_changes(pos, alive, px.p_pos, px.p_alive)
    idx = px.hint
    near = np.zeros((0, k), np.bool_)
    valid = np.zeros((0, k), np.bool_)
    indptr = np.zeros(0, np.int32)
    indices = np.zeros(0, np.int32)
    if changed.shape[0] == 0:
        return changed, idx, near, valid, indptr, indices, False, False, buf
    alive_idx = np.flatnonzero(alive).astype(np.int64)
    m = alive_idx.shape[0]
    idx = px.hint.copy()
    near = np.empty((n, k), np.bool_)
    indptr = np.empty(n + 1, np.int32)
    if buf.shape[0] < m * m:
        buf = np.zeros(m * m, np.int32)  # (zeros: the returned scratch is the same bytes each run)
    few = same_alive and changed.shape[0] <= FEW_MAX and m >= 2
    for c in changed:
        few &= alive[c]  # (a dead slot's stored position may differ too)
    if few:
        proximity_few(pos, alive_idx, changed, k, px.t_close, px.t_nb, px.t_edge, idx, px.d2, near,
                      indptr, buf, px.indptr, px.indices)
    else:
        proximity_all(pos, alive_idx, k, px.t_close, px.t_nb, px.t_edge, idx, px.d2, near, indptr,
                      buf)
    close_changed, csr_changed = proximity_changes(idx, px.close_idx, near, px.close_nb, indptr,
                                                   px.indptr, buf, px.indices)
    if csr_changed:
        indices = buf[:indptr[n]].copy()
    if close_changed:
        valid = idx >= 0
    return changed, idx, near, valid, indptr, indices, close_changed, csr_changed, buf
