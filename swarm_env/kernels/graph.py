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
    """:func:`bfs` on a symmetric graph, whether its hops or parents differ from ``old_hops`` /
    ``old_parent``, and its reach.

    :func:`bfs`'s search level by level, each level in the cheaper of two
    directions (a direction-optimising BFS): down the rows of the level's
    nodes, as :func:`bfs`, or, where the unreached nodes have fewer links
    than the level, up the row of each unreached node, for its neighbour
    that comes first in the queue. On a symmetric graph whose rows are in
    increasing order (the neighbour graph) that neighbour is the node whose
    row :func:`bfs` would find it in first, and ordering the level's
    children by parent, then by index, is :func:`bfs`'s queue order: the
    hops, parents and roots are :func:`bfs`'s. The search ends once no
    unreached node has a link left.

    Parameters
    ----------
    indptr : (n + 1,) int
    indices : (nnz,) int
        Symmetric CSR graph, each row in increasing order.
    sources : (s,) int
        In search order (a repeated source counts once).
    old_hops, old_parent : (n,) int
        A previous result, to compare with.

    Returns
    -------
    hops, parent, root : (n,) int64
        As :func:`bfs`.
    changed : bool
    reached : int
        Nodes reached (``hops >= 0``).
    """
    n = indptr.shape[0] - 1
    hops = np.full(n, -1, np.int64)
    parent = np.full(n, -1, np.int64)
    root = np.full(n, -1, np.int64)
    # Node ids as unsigned: numba then skips its negative-index wraparound
    # test on every access.
    queue = np.empty(n, np.uint64)
    # Queue position per node, n while unreached (so the least over a row is
    # the neighbour first in the queue).
    at = np.full(n, n, np.int64)
    one = np.uint64(1)
    tail = 0
    # Links of the unreached nodes: what a level searched up their rows reads.
    m_left = np.int64(indptr[n]) - np.int64(indptr[0])
    for s in sources:
        s = np.uint64(s)
        if hops[s] < 0:
            hops[s] = 0
            root[s] = s
            at[s] = tail
            queue[tail] = s
            tail += 1
            m_left -= np.int64(indptr[s + one]) - np.int64(indptr[s])
    # Scratch of a level searched up the rows.
    found = np.empty(n, np.uint64)
    found_at = np.empty(n, np.int64)
    start = np.empty(n + 1, np.int64)
    head = 0
    while head < tail and m_left > 0:
        end = tail
        h = hops[queue[head]] + 1
        m_level = np.int64(0)
        for q in range(np.uint64(head), np.uint64(end)):
            u = queue[q]
            m_level += np.int64(indptr[u + one]) - np.int64(indptr[u])
        if m_left >= m_level:
            for q in range(np.uint64(head), np.uint64(end)):
                u = queue[q]
                ru = root[u]
                for e in range(np.uint64(indptr[u]), np.uint64(indptr[u + one])):
                    v = np.uint64(indices[e])
                    if hops[v] < 0:
                        hops[v] = h
                        parent[v] = u
                        root[v] = ru
                        at[v] = tail
                        queue[np.uint64(tail)] = v
                        tail += 1
                        m_left -= np.int64(indptr[v + one]) - np.int64(indptr[v])
            head = end
            continue
        # Up each unreached row, in increasing order. Its reached neighbours
        # are all of this level (one of an earlier level would have reached it).
        n_found = 0
        for w in range(np.uint64(n)):
            if hops[w] >= 0:
                continue
            best = n
            for e in range(np.uint64(indptr[w]), np.uint64(indptr[w + one])):
                best = min(best, at[np.uint64(indices[e])])
            if best < end:
                found[np.uint64(n_found)] = w
                found_at[np.uint64(n_found)] = best
                n_found += 1
        # The children in queue order: by parent (a counting sort over the
        # level's positions), each parent's by index (the order found).
        width = end - head
        for q in range(width + 1):
            start[q] = 0
        for f in range(n_found):
            start[found_at[f] - head + 1] += 1
        for q in range(width):
            start[q + 1] += start[q]
        for f in range(n_found):
            b = found_at[f]
            slot = tail + start[b - head]
            start[b - head] += 1
            v = found[f]
            u = queue[b]
            hops[v] = h
            parent[v] = u
            root[v] = root[u]
            at[v] = slot
            queue[slot] = v
            m_left -= np.int64(indptr[v + one]) - np.int64(indptr[v])
        tail += n_found
        head = end
    changed = False
    reached = 0
    for i in range(n):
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
