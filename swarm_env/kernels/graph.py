"""Breadth-first search over the neighbour graph (hop counts and parents) and its components."""

from __future__ import annotations

import numpy as np

from ._cache import njit

__all__ = ["bfs", "bfs_changed", "components", "message_bfs_round", "remap_links"]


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


@njit(cache=True, nogil=True)
def message_bfs_round(indptr, indices, is_root, alive, sent, lost_u, p_loss, cap, heard, hops,
                      parent):
    """One synchronous round of the distributed BFS of Section 4.1, over lossy links.

    Each AR keeps the hop count it last heard from each neighbour
    (``heard``, one entry per directed link). A message that is not lost
    overwrites its link's entry with what the neighbour sent (``sent``,
    which a delayed channel gives as it was some steps ago); a lost one
    leaves the entry stale. Every AR then takes one more than the least
    entry as its hop count and that neighbour as its parent (the lowest id
    on a tie); a root is 0 without a parent. Counts above ``cap`` (no simple
    path is that long) read as unreachable: that ends the count to infinity
    of a part cut off from every root.

    On a fixed graph with fixed roots every count is the length of a walk to
    a root, hence never below the true hop count; without losses and delays
    a round is a step of synchronous Bellman-Ford, exact for every AR within
    ``t`` hops of a root after ``t`` rounds.

    Parameters
    ----------
    indptr : (n + 1,) int
    indices : (nnz,) int
        The symmetric CSR neighbour graph; entry ``e`` of row ``i`` is the
        link ``indices[e] -> i``.
    is_root : (n,) bool
    alive : (n,) bool
    sent : (n,) int
        The hop count each AR's message carries, ``-1`` unreachable.
    lost_u : (nnz,) float64
        Uniform draws per link (read only when ``p_loss > 0``): lost below ``p_loss``.
    p_loss : float
    cap : int
    heard : (nnz,) int64, in/out
        Last count heard over each link, ``-1`` nothing yet.
    hops, parent : (n,) int64, out
    """
    n = indptr.shape[0] - 1
    for i in range(n):
        best = -1
        best_j = -1
        for e in range(indptr[i], indptr[i + 1]):
            j = indices[e]
            if not (p_loss > 0.0 and lost_u[e] < p_loss):
                heard[e] = sent[j]
            v = heard[e]
            if v >= 0 and (best < 0 or v < best or (v == best and j < best_j)):
                best = v
                best_j = j
        if not alive[i]:
            hops[i] = -1
            parent[i] = -1
        elif is_root[i]:
            hops[i] = 0
            parent[i] = -1
        elif best >= 0 and best + 1 <= cap:
            hops[i] = best + 1
            parent[i] = best_j
        else:
            hops[i] = -1
            parent[i] = -1


@njit(cache=True, nogil=True)
def remap_links(old_indptr, old_indices, old_vals, indptr, indices, fill):
    """Per-link values carried from one CSR graph to the next; ``fill`` on new links.

    Rows list their neighbours by increasing index in both graphs, so each
    row is a merge of two sorted lists.

    Returns
    -------
    vals : (nnz,) int64
    """
    n = indptr.shape[0] - 1
    vals = np.full(indices.shape[0], fill, np.int64)
    n_old = old_indptr.shape[0] - 1
    for i in range(min(n, n_old)):
        a = old_indptr[i]
        a_end = old_indptr[i + 1]
        for e in range(indptr[i], indptr[i + 1]):
            j = indices[e]
            while a < a_end and old_indices[a] < j:
                a += 1
            if a < a_end and old_indices[a] == j:
                vals[e] = old_vals[a]
    return vals
