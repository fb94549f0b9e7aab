"""Breadth-first search over the neighbour graph (hop counts and parents) and its components."""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["bfs", "bfs_changed", "components"]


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
