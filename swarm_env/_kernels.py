"""Compiled inner loops of the step hot path (numba, cached on disk).

Each kernel does for every AR at once what the numpy formulation did with
tens of small array calls: at N = 100 those calls' fixed overhead, not the
arithmetic, was the cost of a step. The kernels keep the exact arithmetic of
the numpy code they replace -- squared distances summed as
``(dx^2 + dy^2) + dz^2`` in float64, no fast-math, so no fused multiply-adds --
and therefore its decisions bit for bit.

Nothing here knows the env: plain arrays in, plain arrays out.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "proximity_all",
    "proximity_grid",
    "bfs",
    "bfs_changed",
    "components",
    "frontier_rows",
    "ball_bits",
    "union_count",
    "coverage_update",
    "close_block",
    "frontier_block",
    "parse_actions",
    "sensors_off",
    "sensors_on",
    "sensing_update",
    "sense_points",
    "in_sphere",
    "in_box",
    "sense_in_shape",
    "clip_velocities",
    "apply_moves",
    "frontier_affected",
    "frontier_stats",
    "frontier_update",
    "rows_differ",
    "segments_differ",
    "proximity_changes",
    "proximity_dense",
    "record_changes",
]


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
    local = np.full(n, -1, np.int64)
    px = np.empty(m)
    py = np.empty(m)
    pz = np.empty(m)
    for a in range(m):
        local[alive_idx[a]] = a
        px[a] = pos[alive_idx[a], 0]
        py[a] = pos[alive_idx[a], 1]
        pz[a] = pos[alive_idx[a], 2]
    row = np.empty(m)
    cand = np.empty(m + 1, np.int64)
    bd = np.empty(k)
    bi = np.empty(k, np.int64)
    ne = 0
    indptr[0] = 0
    slot = 0
    for a in range(m):
        i = alive_idx[a]
        while slot < i:  # dead slots: empty rows
            indptr[slot + 1] = ne
            slot += 1
        # Branch-free passes first (distances, edges): the scans over every
        # other AR then take one well-predicted branch per AR.
        xi, yi, zi = px[a], py[a], pz[a]
        for b in range(m):
            dx = xi - px[b]
            dy = yi - py[b]
            dz = zi - pz[b]
            row[b] = (dx * dx + dy * dy) + dz * dz
        row[a] = inf
        for b in range(m):
            indices[np.uint64(ne)] = alive_idx[b]
            ne += row[b] <= t_edge
        indptr[i + 1] = ne
        slot = i + 1
        # The previous list first: its ARs are most likely still the nearest,
        # which makes the bound tight for the scan that follows. A seen entry
        # is stored negated (-d2 - 1) so that the scan skips it.
        cnt = 0
        for c in range(k):
            j = close_idx_in[i, c]
            if j < 0 or j >= n:
                continue
            b = local[j]
            if b < 0 or row[b] < 0.0:
                continue
            d2 = row[b]
            row[b] = -d2 - 1.0
            if d2 < t_close:
                cnt = _insert(bd, bi, cnt, k, d2, j)
        # The ARs within the bound, gathered without a branch (seen ones are
        # negative), then inserted one by one: the bound only shrinks.
        thr = bd[k - 1] if cnt == k else t_close
        nq = 0
        for b in range(m):
            d2 = row[b]
            cand[np.uint64(nq)] = b
            nq += (d2 <= thr) & (d2 >= 0.0)
        for q in range(nq):
            b = cand[q]
            d2 = row[b]
            if d2 > thr:
                continue
            j = alive_idx[b]
            if cnt == k:
                if d2 == thr and j > bi[k - 1]:
                    continue
            elif d2 >= t_close:
                continue
            cnt = _insert(bd, bi, cnt, k, d2, j)
            if cnt == k:
                thr = bd[k - 1]
        for c in range(cnt):
            close_idx[i, c] = bi[c]
            close_d2[i, c] = bd[c]
            close_nb[i, c] = bd[c] < t_nb
    while slot < n:
        indptr[slot + 1] = ne
        slot += 1


@njit(cache=True, nogil=True, inline="always")
def _cell_hash(cx, cy, cz, mask):
    return ((cx * 73856093) ^ (cy * 19349663) ^ (cz * 83492791)) & mask


@njit(cache=True, nogil=True)
def _proximity_hashed(pos, alive_idx, k, t_close, t_nb, t_edge, close_idx, close_d2, close_nb,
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
    bd = np.empty(k)
    bi = np.empty(k, np.int64)
    nbrs = np.empty(m, np.int32)
    ne = 0
    indptr[0] = 0
    slot = 0
    for a in range(m):
        i = alive_idx[a]
        while slot < i:  # dead slots: empty rows
            indptr[slot + 1] = ne
            slot += 1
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
            grown = np.empty(max(2 * indices.shape[0], ne + nn), np.int32)
            grown[:ne] = indices[:ne]
            indices = grown
        row = np.sort(nbrs[:nn])
        for e in range(nn):
            indices[ne + e] = row[e]
        ne += nn
        indptr[i + 1] = ne
        slot = i + 1
        for c in range(cnt):
            close_idx[i, c] = bi[c]
            close_d2[i, c] = bd[c]
            close_nb[i, c] = bd[c] < t_nb
    while slot < n:
        indptr[slot + 1] = ne
        slot += 1
    return indices


@njit(cache=True, nogil=True)
def proximity_grid(pos, alive_idx, k, t_close, t_nb, t_edge, close_idx, close_d2, close_nb,
                   indptr, indices):
    """:func:`proximity_all` through a uniform grid: the same outputs in O(m) expected time.

    Cells are ``h`` = half the closeAR range (a hair more), so every AR closer
    than ``h`` -- every neighbour, and at the paper's densities each of the k
    nearest -- lies in the 27 cells around an AR. The ARs are sorted by cell;
    for each cell the ARs of its 27 cells are copied into contiguous arrays
    once and every AR of the cell scans them without branches, as
    :func:`proximity_all` scans all ARs. An AR whose k-th nearest is farther
    than ``h`` also searches the ring of cells beyond. Neighbour rows come
    out in cell order and are put in index order by one transposition (the
    graph is symmetric). The kept lists follow the same (distance, index)
    order and exact tests as :func:`proximity_all`, whatever the scan order,
    so both give identical results. A swarm spread so thin that the grid
    would have many more cells than ARs is searched through a hash table
    (:func:`_proximity_hashed`).

    Parameters are those of :func:`proximity_all`, but ``indices`` may be any
    size: the returned array holds the adjacency (``indices`` itself if it
    was large enough).
    """
    n = pos.shape[0]
    m = alive_idx.shape[0]
    inf = np.inf
    h = 0.5 * np.sqrt(t_close) * (1.0 + 1e-9)
    t_inner = (h * (1.0 - 1e-6)) ** 2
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
    if cells > 4.0 * m + 64.0:
        return _proximity_hashed(pos, alive_idx, k, t_close, t_nb, t_edge, close_idx, close_d2,
                                 close_nb, indptr, indices)
    close_idx_in = close_idx.copy()
    close_idx[:] = -1
    close_d2[:] = inf
    close_nb[:] = False
    nc = dims[0] * dims[1] * dims[2]
    cell = np.empty((m, 3), np.int64)
    flat = np.empty(m, np.int64)
    start = np.zeros(nc + 1, np.int64)
    for a in range(m):
        i = alive_idx[a]
        for c in range(3):
            cell[a, c] = min(np.int64(np.floor((pos[i, c] - lo[c]) / h)), dims[c] - 1)
        flat[a] = (cell[a, 0] * dims[1] + cell[a, 1]) * dims[2] + cell[a, 2]
        start[flat[a] + 1] += 1
    for f in range(nc):
        start[f + 1] += start[f]
    fill = start[:-1].copy()
    # Sorted by cell: coordinates and slots in that order.
    sx = np.empty(m)
    sy = np.empty(m)
    sz = np.empty(m)
    sj = np.empty(m, np.int64)
    where = np.empty(m, np.int64)  # sorted position of alive AR a
    for a in range(m):
        q = fill[flat[a]]
        fill[flat[a]] += 1
        i = alive_idx[a]
        sx[q], sy[q], sz[q], sj[q] = pos[i, 0], pos[i, 1], pos[i, 2], i
        where[a] = q
    cx = np.empty(m)
    cy = np.empty(m)
    cz = np.empty(m)
    cj = np.empty(m, np.int64)
    row = np.empty(m)
    cand = np.empty(m + 1, np.int64)
    local = np.full(n, -1, np.int64)  # candidate index of a slot, for the current cell
    bd = np.empty(k)
    bi = np.empty(k, np.int64)
    # Neighbour lists in sorted-AR order, unsorted within a row.
    raw = np.empty(max(indices.shape[0], 16 * m), np.int32)
    raw_start = np.zeros(m + 1, np.int64)
    ne = 0
    for f in range(nc):
        if start[f] == start[f + 1]:
            continue
        fz = f % dims[2]
        fy = (f // dims[2]) % dims[1]
        fx = f // (dims[1] * dims[2])
        nq = 0
        own = 0
        for dx in range(-1, 2):
            gx = fx + dx
            if gx < 0 or gx >= dims[0]:
                continue
            for dy in range(-1, 2):
                gy = fy + dy
                if gy < 0 or gy >= dims[1]:
                    continue
                for dz in range(-1, 2):
                    gz = fz + dz
                    if gz < 0 or gz >= dims[2]:
                        continue
                    g = (gx * dims[1] + gy) * dims[2] + gz
                    if g == f:
                        own = nq
                    for q in range(start[g], start[g + 1]):
                        cx[nq], cy[nq], cz[nq], cj[nq] = sx[q], sy[q], sz[q], sj[q]
                        local[sj[q]] = nq
                        nq += 1
        for q0 in range(start[f], start[f + 1]):
            xi, yi, zi = sx[q0], sy[q0], sz[q0]
            i = sj[q0]
            for b in range(nq):
                ex = xi - cx[b]
                ey = yi - cy[b]
                ez = zi - cz[b]
                row[b] = (ex * ex + ey * ey) + ez * ez
            row[own + q0 - start[f]] = inf
            if ne + nq > raw.shape[0]:
                grown = np.empty(2 * raw.shape[0] + nq, np.int32)
                grown[:ne] = raw[:ne]
                raw = grown
            raw_start[q0] = ne
            for b in range(nq):
                raw[np.uint64(ne)] = cj[b]
                ne += row[b] <= t_edge
            # As proximity_all: the previous list first (a tight bound), seen
            # entries negated, then a branch-free gather of the ARs within it.
            cnt = 0
            for c in range(k):
                j = close_idx_in[i, c]
                if j < 0 or j >= n:
                    continue
                b = local[j]
                if b < 0 or row[b] < 0.0:
                    continue
                d2 = row[b]
                row[b] = -d2 - 1.0
                if d2 < t_close:
                    cnt = _insert(bd, bi, cnt, k, d2, j)
            thr = bd[k - 1] if cnt == k else t_close
            nc2 = 0
            for b in range(nq):
                d2 = row[b]
                cand[np.uint64(nc2)] = b
                nc2 += (d2 <= thr) & (d2 >= 0.0)
            for q in range(nc2):
                b = cand[q]
                d2 = row[b]
                if d2 > thr:
                    continue
                j = cj[b]
                if cnt == k:
                    if d2 == thr and j > bi[k - 1]:
                        continue
                elif d2 >= t_close:
                    continue
                cnt = _insert(bd, bi, cnt, k, d2, j)
                if cnt == k:
                    thr = bd[k - 1]
            if not (cnt == k and bd[k - 1] < t_inner):
                # The k-th nearest may lie beyond h: the ring of cells out to 2 h.
                for dx in range(-2, 3):
                    gx = fx + dx
                    if gx < 0 or gx >= dims[0]:
                        continue
                    for dy in range(-2, 3):
                        gy = fy + dy
                        if gy < 0 or gy >= dims[1]:
                            continue
                        for dz in range(-2, 3):
                            gz = fz + dz
                            if gz < 0 or gz >= dims[2] or max(abs(dx), max(abs(dy), abs(dz))) < 2:
                                continue
                            g = (gx * dims[1] + gy) * dims[2] + gz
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
            for c in range(cnt):
                close_idx[i, c] = bi[c]
                close_d2[i, c] = bd[c]
                close_nb[i, c] = bd[c] < t_nb
        for b in range(nq):
            local[cj[b]] = -1
    raw_start[m] = ne
    # Rows in index order: appending i to each neighbour's row while i increases
    # sorts every row (the adjacency is its own transpose).
    deg = np.zeros(n, np.int64)
    for a in range(m):
        deg[alive_idx[a]] = raw_start[where[a] + 1] - raw_start[where[a]]
    indptr[0] = 0
    for i in range(n):
        indptr[i + 1] = indptr[i] + deg[i]
    if indices.shape[0] < ne:
        indices = np.empty(max(2 * indices.shape[0], ne), np.int32)
    put = np.empty(n, np.int64)
    for i in range(n):
        put[i] = indptr[i]
    for a in range(m):
        i = alive_idx[a]
        q = where[a]
        for e in range(raw_start[q], raw_start[q + 1]):
            j = raw[e]
            indices[put[j]] = i
            put[j] += 1
    return indices


@njit(cache=True, nogil=True)
def bfs(indptr, indices, sources):
    """Multi-source BFS on a CSR graph: hop count, parent and root per node.

    A FIFO search from the sources in the given order, scanning each node's
    neighbours by increasing index: a node's parent is the neighbour that
    reached it first, its root the source that parent's chain ends at.

    Returns
    -------
    hops, parent, root : (n,) int64
        ``-1`` where unreachable (``parent`` also ``-1`` for sources).
    """
    n = indptr.shape[0] - 1
    hops = np.full(n, -1, np.int64)
    parent = np.full(n, -1, np.int64)
    root = np.full(n, -1, np.int64)
    # Node ids as unsigned: numba then skips its negative-index wraparound
    # test on every access (twice as fast).
    queue = np.empty(n, np.uint64)
    one = np.uint64(1)
    tail = 0
    for s in sources:
        s = np.uint64(s)
        if hops[s] < 0:
            hops[s] = 0
            root[s] = s
            queue[tail] = s
            tail += 1
    head = 0
    while head < tail:
        u = queue[head]
        head += 1
        h = hops[u] + 1
        ru = root[u]
        for e in range(np.uint64(indptr[u]), np.uint64(indptr[u + one])):
            v = np.uint64(indices[e])
            if hops[v] < 0:
                hops[v] = h
                parent[v] = u
                root[v] = ru
                queue[tail] = v
                tail += 1
    return hops, parent, root


@njit(cache=True, nogil=True)
def bfs_changed(indptr, indices, sources, old_hops, old_parent):
    """:func:`bfs`, whether its hops or parents differ from ``old_hops`` / ``old_parent``, and its reach.

    Returns
    -------
    hops, parent, root : (n,) int64
    changed : bool
    reached : int
        Nodes reached (``hops >= 0``).
    """
    hops, parent, root = bfs(indptr, indices, sources)
    changed = False
    reached = 0
    for i in range(hops.shape[0]):
        changed |= (hops[i] != old_hops[i]) | (parent[i] != old_parent[i])
        reached += hops[i] >= 0
    return hops, parent, root, changed, reached


@njit(cache=True, nogil=True)
def components(indptr, indices, alive):
    """Connected components of the alive nodes of a symmetric CSR graph.

    The same search as :func:`bfs`, restarted from the lowest unlabelled
    alive node: scipy's ``connected_components`` gives the same partition, but
    building its ``csr_matrix`` costs more than the search at every step.

    Returns
    -------
    labels : (n,) int64
        Component per node, numbered in order of their lowest node; ``-1`` for dead nodes.
    count : int
        Number of components.
    """
    n = indptr.shape[0] - 1
    labels = np.full(n, -1, np.int64)
    queue = np.empty(n, np.uint64)  # unsigned ids: see bfs
    one = np.uint64(1)
    count = 0
    for s in range(n):
        if not alive[s] or labels[s] >= 0:
            continue
        labels[s] = count
        queue[0] = s
        head = 0
        tail = 1
        while head < tail:
            u = queue[head]
            head += 1
            for e in range(np.uint64(indptr[u]), np.uint64(indptr[u + one])):
                v = np.uint64(indices[e])
                if labels[v] < 0 and alive[v]:
                    labels[v] = count
                    queue[tail] = v
                    tail += 1
        count += 1
    return labels, count


@njit(cache=True, nogil=True, inline="always")
def _put(dx, dy, dz, dd, cid, c, ex, ey, ez, d2, s):
    """Candidate ``c`` of a coverer list: offset, squared distance, slot."""
    dx[c] = ex
    dy[c] = ey
    dz[c] = ez
    dd[c] = d2
    cid[c] = s


@njit(cache=True, nogil=True, inline="always")
def _covers(ux, uy, uz, ex, ey, ez, d2, two_r, slack):
    """Whether the ball (radius r) of a coverer at offset ``e`` (``|e|^2 = d2``) holds point ``r u``."""
    return two_r * ((ux * ex + uy * ey) + uz * ez) - d2 >= slack


@njit(cache=True, nogil=True, inline="always")
def _first_cover(ux, uy, uz, dx, dy, dz, dd, start, nch, two_r, slack):
    """Index of a candidate (among ``0 .. nch``, in chunks of 8) whose ball holds point ``r u``.

    Tests candidate ``start`` first, then chunks of 8 without a branch (the
    loop vectorises), stopping at the first chunk with a hit; ``-1`` if none.
    """
    if start < nch and _covers(ux, uy, uz, dx[start], dy[start], dz[start], dd[start], two_r,
                               slack):
        return start
    # Unsigned indices: numba then skips its negative-index wraparound
    # test, which kept these loops from vectorising.
    eight = np.uint64(8)
    for c0 in range(np.uint64(0), np.uint64(nch), eight):
        hits = 0
        for c in range(c0, c0 + eight):
            hits += _covers(ux, uy, uz, dx[c], dy[c], dz[c], dd[c], two_r, slack)
        if hits:
            for c in range(c0, c0 + eight):
                if _covers(ux, uy, uz, dx[c], dy[c], dz[c], dd[c], two_r, slack):
                    return np.int64(c)
    return -1


@njit(cache=True, nogil=True)
def frontier_rows(pos, s_idx, rows, dirs, in_shape, r, tol, out, witness, fresh, stable):
    """frontierPts of the sensing ARs ``rows``: shapePts outside every other sensing ball.

    Point ``r d`` of AR i lies in the closed ball (radius ``r``) of AR j at
    offset ``delta = p_j - p_i`` iff ``2 r d.delta - |delta|^2 >= 0`` (with a
    relative tolerance ``tol``): only ARs within ``2 r`` can cover it.

    A row that is not ``fresh`` reuses its previous result point by point:
    a point covered by a ``stable`` witness stays covered, a frontierPt can
    only be covered by a coverer that is not stable (switched on or moved),
    and only a point whose witness left is tested against every coverer.

    Parameters
    ----------
    pos : (n, 3) float64
    s_idx : (m,) int
        Every sensing AR (the possible coverers).
    rows : (r,) int
        The slots to compute (sensing ARs).
    dirs : (q, 3) float64
        Unit senseSphere directions.
    in_shape : (n, q) bool
        Which points are shapePts, per slot.
    out : (n, q) bool, in/out
        frontierPt mask per slot; only ``rows`` are written.
    witness : (n, q) int32, in/out
        Per point, a sensing AR covering it, ``-1`` if none (or not a shapePt).
    fresh : (r,) bool
        Rows to compute from scratch (``out`` and ``witness`` of the others
        hold the last update's result for the same own position and shapePts).
        A fresh row's old witnesses are only tried first, as guesses.
    stable : (n,) bool
        Sensing at the last update and now, at the same position.
    """
    m = s_idx.shape[0]
    q = dirs.shape[0]
    reach = (2.0 * r * (1.0 + tol)) ** 2
    slack = -2.0 * tol * r * r
    two_r = 2.0 * r
    px = np.empty(m)
    py = np.empty(m)
    pz = np.empty(m)
    on = np.zeros(pos.shape[0], np.bool_)
    for b in range(m):
        s = np.uint64(s_idx[b])
        on[s] = True
        px[b] = pos[s, 0]
        py[b] = pos[s, 1]
        pz[b] = pos[s, 2]
    # All coverers of a row, then (from index m + 8 on) the ones not stable.
    # (Slots read from arrays are made unsigned: see _first_cover.)
    size = 2 * (m + 8)
    dx = np.empty(size)
    dy = np.empty(size)
    dz = np.empty(size)
    dd = np.empty(size)
    cid = np.empty(size, np.int32)
    base = m + 8
    for a in range(rows.shape[0]):
        i = np.uint64(rows[a])
        any_in = False
        for p in range(q):
            any_in |= in_shape[i, p]
        if not any_in:  # no shapePt (an AR outside the shape): nothing to test
            for p in range(q):
                out[i, p] = False
                witness[i, p] = -1
            continue
        # The coverers within 2 r, gathered without a branch: mispredicted
        # branches, not arithmetic, were the cost of this loop.
        xi, yi, zi = pos[i, 0], pos[i, 1], pos[i, 2]
        nc = 0
        nn = base
        for b in range(m):
            s = np.uint64(s_idx[b])
            ex = px[b] - xi
            ey = py[b] - yi
            ez = pz[b] - zi
            d2 = (ex * ex + ey * ey) + ez * ez
            _put(dx, dy, dz, dd, cid, np.uint64(nc), ex, ey, ez, d2, s)
            ok = (d2 <= reach) & (s != i)
            nc += ok
            _put(dx, dy, dz, dd, cid, np.uint64(nn), ex, ey, ez, d2, s)
            nn += ok & (not stable[s])
        # Pad both lists to whole chunks with a candidate that covers nothing.
        nch = (nc + 7) // 8 * 8
        nnh = base + (nn - base + 7) // 8 * 8
        for c in range(nc, nch):
            _put(dx, dy, dz, dd, cid, c, 0.0, 0.0, 0.0, np.inf, 0)
        for c in range(nn, nnh):
            _put(dx, dy, dz, dd, cid, c, 0.0, 0.0, 0.0, np.inf, 0)
        redo = fresh[a]
        # The candidate that covered the previous point: consecutive
        # senseSphere points are neighbours on the sphere, so it most often
        # covers this one too.
        last = 0
        for p in range(q):
            if not in_shape[i, p]:
                out[i, p] = False
                witness[i, p] = -1
                continue
            ux = dirs[p, 0]
            uy = dirs[p, 1]
            uz = dirs[p, 2]
            w = witness[i, p]
            if redo:
                # The point's last witness, as a first guess: after a small
                # move (flocking) it mostly still covers the point.
                if w >= 0 and w != i and on[np.uint64(w)]:
                    wu = np.uint64(w)
                    ex = pos[wu, 0] - xi
                    ey = pos[wu, 1] - yi
                    ez = pos[wu, 2] - zi
                    if _covers(ux, uy, uz, ex, ey, ez, (ex * ex + ey * ey) + ez * ez, two_r,
                               slack):
                        out[i, p] = False
                        continue
            else:
                if w >= 0 and stable[np.uint64(w)]:
                    continue
                if w < 0:
                    # A frontierPt: only a new coverer can have covered it.
                    nnew = nnh - base
                    c = _first_cover(ux, uy, uz, dx[base:], dy[base:], dz[base:], dd[base:],
                                     nnew, nnew, two_r, slack)
                    if c >= 0:
                        out[i, p] = False
                        witness[i, p] = cid[base + c]
                    continue
            c = _first_cover(ux, uy, uz, dx, dy, dz, dd, last, nch, two_r, slack)
            if c >= 0:
                last = c
                out[i, p] = False
                witness[i, p] = cid[c]
            else:
                out[i, p] = True
                witness[i, p] = -1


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
def coverage_update(pos, s_idx, bits_at, r2, sx, sy, sz, cell_start, lo, h, dims, bits, union):
    """Renew the ball bitsets of the sensing ARs ``s_idx`` that moved, then count their union.

    A slot's bitset is recomputed (:func:`ball_bits`) only where ``bits_at``
    (n, 3), the centre it was computed for, differs from ``pos``; ``bits_at``
    is updated. Writes the union of the rows ``s_idx`` to ``union`` (w,).

    Returns
    -------
    count : int
        Samples inside at least one ball of ``s_idx``.
    """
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
        ball_bits(pos, stale[:ns], r2, sx, sy, sz, cell_start, lo, h, dims, bits)
    return union_count(bits, s_idx, union)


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
def close_block(rows, dest, close_idx, close_valid, nbr, pos, hops_leader, hops_frontier, sensing,
                parent_leader, parent_frontier, leader, max_speed, offsets, out, own):
    """Fill the close block and the (r, 5) self block of the observations.

    Per observer, contiguous segments in the order of the schema's close block
    (``swarm_env.schema``): relative positions of the k closeARs (k, 3), mask
    (k,), ids (k,), hops (k, 2), flags (k, 5) = [neighbour, sensing, my
    leader-tree parent, my frontier-tree parent, leader], then the two BFS
    parents' relative positions (2, 3) and ids (2,). Padding (and a closeAR
    out of line of sight): zeros, id and hops -1.

    Parameters
    ----------
    rows : (r,) int
        Observing AR slots.
    dest : (r,) int
        Row of ``out`` and ``own`` that observer ``rows[a]`` is written to
        (``arange(r)`` for a compact block, ``rows`` for a block over all slots).
    close_idx : (n, k) int
        closeARs per slot, ``-1`` padding.
    close_valid : (n, k) bool
        A real closeAR in line of sight (shown); the others are padding.
    nbr : (n, k) bool
        closeAR is a neighbour.
    pos : (n, 3) float64
    hops_leader, hops_frontier : (n,) int
        BFS hop counts per slot, ``-1`` unreachable.
    sensing : (n,) bool
    parent_leader, parent_frontier : (n,) int
        BFS parents per slot, ``-1`` none.
    leader : int
        The leader's slot.
    max_speed : (n,) float64
    offsets : (8,) int64
        Start of each close key in a row (``ObsLayout.offsets("close")``).
    out : (r, offsets[-1]) float32, out
        The close block, one key after another.
    own : (r, 5) float32, out
        The self block: hops to the leader, hops to the nearest frontier
        holder, sensing, is leader, max speed.
    """
    k = close_idx.shape[1]
    o_mask, o_id, o_hops, o_flags, o_prel, o_pid = (offsets[1], offsets[2], offsets[3], offsets[4],
                                                    offsets[5], offsets[6])
    for r in range(rows.shape[0]):
        i = rows[r]
        a = dest[r]
        p0 = parent_leader[i]
        p1 = parent_frontier[i]
        xi, yi, zi = pos[i, 0], pos[i, 1], pos[i, 2]
        own[a, 0] = hops_leader[i]
        own[a, 1] = hops_frontier[i]
        own[a, 2] = 1.0 if sensing[i] else 0.0
        own[a, 3] = 1.0 if i == leader else 0.0
        own[a, 4] = max_speed[i]
        for c in range(k):
            j = close_idx[i, c] if close_valid[i, c] else -1
            f = o_flags + 5 * c
            if j >= 0:
                out[a, 3 * c] = pos[j, 0] - xi
                out[a, 3 * c + 1] = pos[j, 1] - yi
                out[a, 3 * c + 2] = pos[j, 2] - zi
                out[a, o_mask + c] = 1.0
                out[a, o_hops + 2 * c] = hops_leader[j]
                out[a, o_hops + 2 * c + 1] = hops_frontier[j]
                out[a, f + 1] = 1.0 if sensing[j] else 0.0
                out[a, f + 2] = 1.0 if j == p0 else 0.0
                out[a, f + 3] = 1.0 if j == p1 else 0.0
                out[a, f + 4] = 1.0 if j == leader else 0.0
            else:
                out[a, 3 * c] = 0.0
                out[a, 3 * c + 1] = 0.0
                out[a, 3 * c + 2] = 0.0
                out[a, o_mask + c] = 0.0
                out[a, o_hops + 2 * c] = -1.0
                out[a, o_hops + 2 * c + 1] = -1.0
                out[a, f + 1] = 0.0
                out[a, f + 2] = 0.0
                out[a, f + 3] = 0.0
                out[a, f + 4] = 0.0
            out[a, o_id + c] = j
            out[a, f] = 1.0 if nbr[i, c] else 0.0
        for c in range(2):
            j = p0 if c == 0 else p1
            if j >= 0:
                out[a, o_prel + 3 * c] = pos[j, 0] - xi
                out[a, o_prel + 3 * c + 1] = pos[j, 1] - yi
                out[a, o_prel + 3 * c + 2] = pos[j, 2] - zi
            else:
                out[a, o_prel + 3 * c] = 0.0
                out[a, o_prel + 3 * c + 1] = 0.0
                out[a, o_prel + 3 * c + 2] = 0.0
            out[a, o_pid + c] = j


@njit(cache=True, nogil=True)
def frontier_block(frontier, rows, template, out):
    """Fill the (r, q, 4) frontier block: relative frontierPt vectors (3) and mask.

    Parameters
    ----------
    frontier : (n, q) bool
        frontierPt mask per slot.
    rows : (r,) int
        Observing AR slots.
    template : (q, 3) float32
        ``r_sc`` times the senseSphere directions.
    out : (r, q, 4) float32, out
    """
    q = template.shape[0]
    for a in range(rows.shape[0]):
        i = rows[a]
        for p in range(q):
            if frontier[i, p]:
                out[a, p, 0] = template[p, 0]
                out[a, p, 1] = template[p, 1]
                out[a, p, 2] = template[p, 2]
                out[a, p, 3] = 1.0
            else:
                out[a, p, 0] = 0.0
                out[a, p, 1] = 0.0
                out[a, p, 2] = 0.0
                out[a, p, 3] = 0.0


@njit(cache=True, nogil=True)
def parse_actions(arr, slots, max_speed, on, off, vel, sensor):
    """Actions (m, 5) of the agents in ``slots`` to per-slot commands.

    Clips every entry to [-1, 1], norm-clips the velocity part to 1 and scales
    it by the AR's ``max_speed``; the sensor entry becomes +1 (above ``on``),
    -1 (below ``off``) or 0. Slots not listed get zeros.

    Returns
    -------
    bad : int
        Row of the first non-finite action, or -1 (then ``vel`` (n, 3) and
        ``sensor`` (n,) are filled).
    """
    m = arr.shape[0]
    for a in range(m):
        for c in range(arr.shape[1]):
            if not np.isfinite(arr[a, c]):
                return a
    vel[:] = 0.0
    sensor[:] = 0.0
    for a in range(m):
        i = slots[a]
        vx = min(max(arr[a, 0], -1.0), 1.0)
        vy = min(max(arr[a, 1], -1.0), 1.0)
        vz = min(max(arr[a, 2], -1.0), 1.0)
        norm = np.sqrt((vx * vx + vy * vy) + vz * vz)
        if norm > 1.0:
            vx /= norm
            vy /= norm
            vz /= norm
        sp = max_speed[i]
        vel[i, 0] = vx * sp
        vel[i, 1] = vy * sp
        vel[i, 2] = vz * sp
        sv = min(max(arr[a, 3], -1.0), 1.0)
        sensor[i] = 1.0 if sv > on else (-1.0 if sv < off else 0.0)
    return -1


@njit(cache=True, nogil=True)
def sense_points(pos, rows, dirs, r):
    """(len(rows) * q, 3): the senseSphere points ``pos[i] + r * dirs`` of each AR in ``rows``."""
    q = dirs.shape[0]
    out = np.empty((rows.shape[0] * q, 3))
    for a in range(rows.shape[0]):
        i = rows[a]
        for p in range(q):
            for c in range(3):
                out[a * q + p, c] = pos[i, c] + r * dirs[p, c]
    return out


@njit(cache=True, nogil=True)
def in_sphere(pts, center, r2):
    """(m,) bool: ``|p - center|^2 <= r2``."""
    out = np.empty(pts.shape[0], np.bool_)
    for s in range(pts.shape[0]):
        dx = pts[s, 0] - center[0]
        dy = pts[s, 1] - center[1]
        dz = pts[s, 2] - center[2]
        out[s] = (dx * dx + dy * dy) + dz * dz <= r2
    return out


@njit(cache=True, nogil=True)
def in_box(pts, lo, hi):
    """(m,) bool: ``lo <= p <= hi`` in every coordinate."""
    out = np.empty(pts.shape[0], np.bool_)
    for s in range(pts.shape[0]):
        out[s] = ((lo[0] <= pts[s, 0]) & (pts[s, 0] <= hi[0]) & (lo[1] <= pts[s, 1])
                  & (pts[s, 1] <= hi[1]) & (lo[2] <= pts[s, 2]) & (pts[s, 2] <= hi[2]))
    return out


@njit(cache=True, nogil=True)
def sense_in_shape(pos, rows, dirs, r, kind, a, b):
    """(len(rows), q) bool: which senseSphere points (as :func:`sense_points`) of each AR in
    ``rows`` lie in a primitive: ``kind`` 1, :func:`in_sphere` (centre ``a``, squared radius
    ``b[0]``); 2, :func:`in_box` (corners ``a``, ``b``)."""
    q = dirs.shape[0]
    out = np.empty((rows.shape[0], q), np.bool_)
    for c in range(rows.shape[0]):
        i = rows[c]
        for p in range(q):
            x = pos[i, 0] + r * dirs[p, 0]
            y = pos[i, 1] + r * dirs[p, 1]
            z = pos[i, 2] + r * dirs[p, 2]
            if kind == 1:
                dx = x - a[0]
                dy = y - a[1]
                dz = z - a[2]
                out[c, p] = (dx * dx + dy * dy) + dz * dz <= b[0]
            else:
                out[c, p] = ((a[0] <= x) & (x <= b[0]) & (a[1] <= y) & (y <= b[1])
                             & (a[2] <= z) & (z <= b[2]))
    return out


@njit(cache=True, nogil=True)
def sensors_off(sensing, cmd, vel, hold):
    """Before the move: switch off where ``cmd < 0``; if ``hold``, zero the velocity of sensing ARs."""
    for i in range(sensing.shape[0]):
        if cmd[i] < 0.0:
            sensing[i] = False
        if hold and sensing[i]:
            vel[i, 0] = 0.0
            vel[i, 1] = 0.0
            vel[i, 2] = 0.0


@njit(cache=True, nogil=True)
def sensors_on(sensing, cmd, alive):
    """After the move: switch on where ``cmd > 0``; a dead AR never senses."""
    for i in range(sensing.shape[0]):
        sensing[i] = (sensing[i] or cmd[i] > 0.0) and alive[i]


@njit(cache=True, nogil=True)
def sensing_update(sensing, alive, now, moved):
    """The sensing ARs (sensor on and alive) into ``now`` (n,) bool, and whether they changed.

    Parameters
    ----------
    sensing, alive : (n,) bool
    now : (n,) bool, in/out
        In: the previous sensing set; out: the new one.
    moved : (c,) int
        Slots that moved since.

    Returns
    -------
    s_idx : (s,) int64
        The sensing ARs, increasing.
    changed : bool
        Whether the set changed or one of its ARs moved.
    """
    n = sensing.shape[0]
    idx = np.empty(n, np.int64)
    c = 0
    changed = False
    for i in range(n):
        on = sensing[i] and alive[i]
        changed |= on != now[i]
        now[i] = on
        idx[c] = i
        c += on
    for a in range(moved.shape[0]):
        changed |= now[moved[a]]
    return idx[:c].copy(), changed


@njit(cache=True, nogil=True)
def clip_velocities(velocity, alive, max_speed, station_noise, v_out, maneuver):
    """Eq. (10)'s V_i: zero for dead ARs, rescaled to ``||V_i|| <= S_i``.

    Parameters
    ----------
    velocity : (n, 3) float64
    alive : (n,) bool
    max_speed : (n,) float64
    station_noise : bool
        Whether ARs that do not maneuver are shaken by the noise too.
    v_out : (n, 3) float64, out
    maneuver : (n,) bool, out
        Alive with a non-zero command.

    Returns
    -------
    shaken : (s,) int64
        The ARs whose position the step can change (alive, and maneuvering
        unless ``station_noise``).
    """
    n = velocity.shape[0]
    shaken = np.empty(n, np.int64)
    ns = 0
    for i in range(n):
        if not alive[i]:
            v_out[i, 0] = 0.0
            v_out[i, 1] = 0.0
            v_out[i, 2] = 0.0
            maneuver[i] = False
            continue
        vx, vy, vz = velocity[i, 0], velocity[i, 1], velocity[i, 2]
        speed = np.sqrt((vx * vx + vy * vy) + vz * vz)
        if speed > max_speed[i]:
            f = max_speed[i] / speed
            vx *= f
            vy *= f
            vz *= f
        v_out[i, 0] = vx
        v_out[i, 1] = vy
        v_out[i, 2] = vz
        maneuver[i] = speed > 0
        if station_noise or speed > 0:
            shaken[ns] = i
            ns += 1
    return shaken[:ns].copy()


@njit(cache=True, nogil=True)
def apply_moves(pos, idx, v, dt, draws, noise, path_length):
    """``pos[i] += v[i] dt + noise * draw`` for ``i`` in ``idx``, adding each step's length.

    Parameters
    ----------
    pos : (n, 3) float64, in/out
    idx : (s,) int
    v : (n, 3) float64
    draws : (s, 3) float64
        Standard normal draws (ignored when ``noise == 0``).
    path_length : (n,) float64, in/out
    """
    for a in range(idx.shape[0]):
        i = idx[a]
        ox, oy, oz = pos[i, 0], pos[i, 1], pos[i, 2]
        nx = ox + v[i, 0] * dt
        ny = oy + v[i, 1] * dt
        nz = oz + v[i, 2] * dt
        if noise > 0:
            nx += noise * draws[a, 0]
            ny += noise * draws[a, 1]
            nz += noise * draws[a, 2]
        pos[i, 0] = nx
        pos[i, 1] = ny
        pos[i, 2] = nz
        dx = nx - ox
        dy = ny - oy
        dz = nz - oz
        path_length[i] += np.sqrt((dx * dx + dy * dy) + dz * dz)


@njit(cache=True, nogil=True)
def frontier_affected(pos, sensing, on, at, in_shape_at, s_idx, reach, full_fraction, valid,
                      frontier, stable):
    """Which sensing ARs' frontierPts a change of the sensing set can have changed.

    A frontierPt of AR i lies at distance r_sc from i, so only sensing ARs
    within 2 r_sc of i (``d2 <= reach``), before or after the change, can cover
    or uncover it. Clears the rows of ARs that stopped sensing and records the
    new sensing set and positions in ``on`` / ``at``.

    Parameters
    ----------
    pos : (n, 3) float64
    sensing : (n,) bool
    on : (n,) bool, in/out
        The sensing set of the last update.
    at : (n, 3) float64, in/out
        Positions of the last update.
    in_shape_at : (n, 3) float64
        Where each row's shapePts were computed.
    s_idx : (m,) int
        ``sensing.nonzero()[0]``.
    valid : bool
        False: every sensing AR is affected.
    frontier : (n, q) bool, in/out
    stable : (n,) bool, out
        Sensing at the last update and now, at the same position (and ``valid``).

    Returns
    -------
    rows : (r,) int64
        Affected sensing ARs.
    stale : (r,) bool
        Whose shapePts need recomputing (they moved since).
    fresh : (r,) bool
        Whose frontierPts cannot be reused point by point (not stable).
    """
    n = pos.shape[0]
    m = s_idx.shape[0]
    cx = np.empty(2 * n)
    cy = np.empty(2 * n)
    cz = np.empty(2 * n)
    nc = 0
    n_changed = 0
    for i in range(n):
        was, now = on[i], sensing[i]
        if not (was or now):
            stable[i] = False
            continue
        moved = was and now and (at[i, 0] != pos[i, 0] or at[i, 1] != pos[i, 1]
                                 or at[i, 2] != pos[i, 2])
        if was and (moved or not now):
            cx[nc], cy[nc], cz[nc] = at[i, 0], at[i, 1], at[i, 2]
            nc += 1
        if now and (moved or not was):
            cx[nc], cy[nc], cz[nc] = pos[i, 0], pos[i, 1], pos[i, 2]
            nc += 1
        if moved or was != now:
            n_changed += 1
        stable[i] = valid and was and now and not moved
        if was and not now:
            for p in range(frontier.shape[1]):
                frontier[i, p] = False
    everything = (not valid) or n_changed > full_fraction * max(m, 1)
    rows = np.empty(m, np.int64)
    nr = 0
    for a in range(m):
        i = s_idx[a]
        hit = everything
        if not hit:
            for c in range(nc):
                dx = pos[i, 0] - cx[c]
                dy = pos[i, 1] - cy[c]
                dz = pos[i, 2] - cz[c]
                if (dx * dx + dy * dy) + dz * dz <= reach:
                    hit = True
                    break
        if hit:
            rows[nr] = i
            nr += 1
    for i in range(n):
        on[i] = sensing[i]
    for a in range(m):
        i = s_idx[a]
        at[i, 0], at[i, 1], at[i, 2] = pos[i, 0], pos[i, 1], pos[i, 2]
    rows = rows[:nr].copy()
    stale = np.empty(nr, np.bool_)
    fresh = np.empty(nr, np.bool_)
    for a in range(nr):
        i = rows[a]
        stale[a] = (in_shape_at[i, 0] != pos[i, 0] or in_shape_at[i, 1] != pos[i, 1]
                    or in_shape_at[i, 2] != pos[i, 2])
        fresh[a] = stale[a] or not stable[i]
    return rows, stale, fresh


@njit(cache=True, nogil=True)
def frontier_update(pos, sensing, s_idx, on, at, in_shape_at, reach, full_fraction, valid,
                    frontier, stable, dirs, r, tol, in_shape, witness, kind, pa, pb, holders):
    """One frontier update for a primitive shape: :func:`frontier_affected`, the
    shapePts of the ARs that moved, :func:`frontier_rows` and :func:`frontier_stats`.

    ``kind``, ``pa``, ``pb``: the primitive, as :func:`sense_in_shape` takes it.
    The other arguments are those of the four kernels.

    Returns
    -------
    n_front, n_shape, holder_idx : as :func:`frontier_stats`
    """
    rows, stale, fresh = frontier_affected(pos, sensing, on, at, in_shape_at, s_idx, reach,
                                           full_fraction, valid, frontier, stable)
    ns = 0
    for a in range(rows.shape[0]):
        ns += stale[a]
    if ns:
        srows = np.empty(ns, np.int64)
        c = 0
        for a in range(rows.shape[0]):
            if stale[a]:
                srows[c] = rows[a]
                c += 1
        inside = sense_in_shape(pos, srows, dirs, r, kind, pa, pb)
        for c in range(ns):
            i = srows[c]
            for p in range(dirs.shape[0]):
                in_shape[i, p] = inside[c, p]
            in_shape_at[i, 0] = pos[i, 0]
            in_shape_at[i, 1] = pos[i, 1]
            in_shape_at[i, 2] = pos[i, 2]
    if rows.shape[0]:
        frontier_rows(pos, s_idx, rows, dirs, in_shape, r, tol, frontier, witness, fresh, stable)
    return frontier_stats(frontier, in_shape, s_idx, holders)


@njit(cache=True, nogil=True)
def frontier_stats(frontier, in_shape, s_idx, holders):
    """Counts over the sensing ARs ``s_idx`` (increasing; only they hold frontierPts).

    Fills ``holders`` (n,) bool (any frontierPt).

    Returns
    -------
    n_front, n_shape : int
        frontierPts, and shapePts of ``s_idx``.
    holder_idx : (h,) int64
        The holders, increasing.
    """
    holders[:] = False
    idx = np.empty(s_idx.shape[0], np.int64)
    nh = 0
    n_front = 0
    n_shape = 0
    for a in range(s_idx.shape[0]):
        i = s_idx[a]
        c = 0
        for p in range(frontier.shape[1]):
            c += frontier[i, p]
            n_shape += in_shape[i, p]
        holders[i] = c > 0
        idx[nh] = i
        nh += c > 0
        n_front += c
    return n_front, n_shape, idx[:nh].copy()


@njit(cache=True, nogil=True)
def rows_differ(new, old):
    """(m,) bool: rows of the byte arrays ``new`` and ``old`` (m, b) that differ."""
    m, b = new.shape
    out = np.empty(m, np.bool_)
    for i in range(m):
        d = False
        for j in range(b):
            if new[i, j] != old[i, j]:
                d = True
                break
        out[i] = d
    return out


@njit(cache=True, nogil=True)
def segments_differ(new, old, bounds):
    """Per segment, the rows in which ``new`` and ``old`` (m, l) int32 differ.

    Segment ``s`` is columns ``bounds[s]:bounds[s + 1]``; compare float32
    blocks through their int32 views to compare bits (so that -0.0 differs
    from 0.0).

    Returns
    -------
    counts : (s,) int64
        Rows that differ, per segment.
    rows : (s, m) int64
        ``rows[s, :counts[s]]``: those rows, increasing.
    """
    m = new.shape[0]
    ns = bounds.shape[0] - 1
    counts = np.zeros(ns, np.int64)
    rows = np.empty((ns, m), np.int64)
    for i in range(m):
        rn = new[i]
        ro = old[i]
        for s in range(ns):
            # Branch-free, over row views, with an unsigned range (no
            # negative-index wraparound): the loop vectorises (3x faster).
            x = 0
            for e in range(np.uint64(bounds[s]), np.uint64(bounds[s + 1])):
                x |= rn[e] ^ ro[e]
            rows[s, counts[s]] = i
            counts[s] += x != 0
    return counts, rows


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
def proximity_dense(pos, alive, old_pos, old_alive, k, t_close, t_nb, t_edge, hint, d2, buf,
                    close_idx, close_nb, old_indptr, old_indices, grid_min):
    """One proximity update without obstacles: :func:`record_changes`,
    :func:`proximity_all` (or, above ``grid_min`` alive ARs, :func:`proximity_grid`:
    the same results) and :func:`proximity_changes` in one call.

    Parameters are those of the three kernels; ``hint`` (n, k) holds the
    previous closeAR lists, ``buf`` the adjacency scratch (replaced when too
    small).

    Returns
    -------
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
    n = pos.shape[0]
    changed = record_changes(pos, alive, old_pos, old_alive)
    idx = hint
    near = np.zeros((0, k), np.bool_)
    valid = np.zeros((0, k), np.bool_)
    indptr = np.zeros(0, np.int32)
    indices = np.zeros(0, np.int32)
    if changed.shape[0] == 0:
        return changed, idx, near, valid, indptr, indices, False, False, buf
    alive_idx = np.flatnonzero(alive).astype(np.int64)
    m = alive_idx.shape[0]
    idx = hint.copy()
    near = np.empty((n, k), np.bool_)
    indptr = np.empty(n + 1, np.int32)
    if m <= grid_min:
        if buf.shape[0] < m * m:
            buf = np.empty(m * m, np.int32)
        proximity_all(pos, alive_idx, k, t_close, t_nb, t_edge, idx, d2, near, indptr, buf)
    else:
        buf = proximity_grid(pos, alive_idx, k, t_close, t_nb, t_edge, idx, d2, near, indptr, buf)
    close_changed, csr_changed = proximity_changes(idx, close_idx, near, close_nb, indptr,
                                                   old_indptr, buf, old_indices)
    if csr_changed:
        indices = buf[:indptr[n]].copy()
    if close_changed:
        valid = idx >= 0
    return changed, idx, near, valid, indptr, indices, close_changed, csr_changed, buf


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
