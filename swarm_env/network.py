"""The communication network (Kim 2022, Sections 3.1 and 4.1).

Two ARs are *neighbours* when they are closer than ``r_sc`` and the segment
between them is not blocked by an obstacle; *closeARs* are closer than
``2 r_sc`` (assumption A1). Hop counts and parent pointers are those the
distributed BFS of Section 4.1 converges to (Eq. 6): it computes exactly a
breadth-first search, so we evaluate it with scipy's csgraph instead of
simulating the message passing.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree

__all__ = [
    "Network",
    "build_network",
    "bfs_hops",
    "close_ars",
]

UNREACHABLE = -1


class Network:
    """Neighbour graph of the alive ARs.

    All arrays are indexed by AR slot (length ``n``, dead ARs included and isolated).

    Attributes
    ----------
    edges : (e, 2) int
        Undirected neighbour pairs ``i < j``.
    graph : (n, n) scipy.sparse.csr_matrix
        Symmetric 0/1 adjacency.
    alive : (n,) bool
    """

    def __init__(self, edges: np.ndarray, graph: csr_matrix, alive: np.ndarray):
        self.edges = edges
        self.graph = graph
        self.alive = alive
        self._labels: np.ndarray | None = None

    @property
    def labels(self) -> np.ndarray:
        """(n,) int: component label per AR (dead ARs get -1); computed on first use."""
        if self._labels is None:
            # Symmetric graph: strong components of the directed view are the
            # undirected components, and scipy finds them faster than 'weak'.
            _, labels = connected_components(self.graph, directed=True, connection="strong")
            labels = labels.astype(np.int64)
            labels[~self.alive] = -1
            self._labels = labels
        return self._labels

    @property
    def n_components(self) -> int:
        """Connected components among alive ARs (dead ARs are not counted)."""
        return len(np.unique(self.labels[self.alive])) if np.any(self.alive) else 0

    def connected_to(self, root: int, alive: np.ndarray | None = None) -> np.ndarray:
        """(n,) bool: alive ARs in the same component as ``root``."""
        alive = self.alive if alive is None else alive
        if not alive[root]:
            return np.zeros_like(alive)
        return alive & (self.labels == self.labels[root])


def _los_filter(pos: np.ndarray, pairs: np.ndarray, obstacles: Sequence) -> np.ndarray:
    if not obstacles or len(pairs) == 0:
        return pairs
    blocked = np.zeros(len(pairs), dtype=bool)
    for obs in obstacles:
        blocked |= obs.segments_blocked(pos[pairs[:, 0]], pos[pairs[:, 1]])
    return pairs[~blocked]


def build_network(
    pos: np.ndarray, alive: np.ndarray, r_sc: float, obstacles: Sequence = (),
    tree: cKDTree | None = None, alive_idx: np.ndarray | None = None,
) -> Network:
    """Neighbour graph: distance strictly below ``r_sc`` and line of sight.

    Parameters
    ----------
    pos : (n, 3) float
        AR positions.
    alive : (n,) bool
        Which ARs take part.
    r_sc : float
        Sensing/communication range, Eq. (1).
    obstacles : sequence of Shape
        Segments through any of them are blocked.
    tree, alive_idx : optional
        A cKDTree over ``pos[alive_idx]`` already built by the caller.
    """
    n = len(pos)
    if alive_idx is None:
        alive_idx = np.flatnonzero(alive)
    if tree is None:
        tree = cKDTree(pos[alive_idx]) if len(alive_idx) else None
    if tree is None or len(alive_idx) < 2:
        pairs = np.zeros((0, 2), dtype=np.intp)
    else:
        # query_pairs keeps distance <= r; neighbours need strictly < r_sc.
        local = tree.query_pairs(np.nextafter(r_sc, 0.0), output_type="ndarray")
        pairs = alive_idx[local] if len(alive_idx) < n else local
        pairs = _los_filter(pos, pairs, obstacles)
    return Network(edges=pairs, graph=_symmetric_csr(pairs, n), alive=alive.copy())


def _symmetric_csr(pairs: np.ndarray, n: int) -> csr_matrix:
    """CSR adjacency of undirected ``pairs`` (e, 2), built directly (no COO round trip)."""
    # Narrow ints make numpy's stable argsort a radix sort: linear time.
    itype = np.int16 if n < 2**15 else np.int32
    row = np.concatenate([pairs[:, 0], pairs[:, 1]]).astype(itype)
    col = np.concatenate([pairs[:, 1], pairs[:, 0]]).astype(np.int32)
    order = np.argsort(row, kind="stable")
    indptr = np.zeros(n + 1, dtype=np.int32)
    np.cumsum(np.bincount(row, minlength=n), out=indptr[1:])
    return csr_matrix((np.ones(len(row)), col[order], indptr), shape=(n, n))


def bfs_hops(graph: csr_matrix, sources: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Multi-source BFS: hop count to the nearest source, parent and that source.

    This is the fixed point of Eq. (6) with ``hops(source) = 0``; the parent of
    an AR is the neighbour through which its hop count was last lowered.

    Parameters
    ----------
    graph : (n, n) csr_matrix
        Neighbour adjacency.
    sources : (s,) int
        Root ARs (the leader for the spanning tree T; the frontierPt holders for
        Algorithm 1, line 6).

    Returns
    -------
    hops : (n,) int
        Hop distance, ``-1`` where no source is reachable.
    parent : (n,) int
        Next AR towards the nearest source, ``-1`` for sources and unreachable ARs.
    root : (n,) int
        The source each AR is attached to, ``-1`` if unreachable.
    """
    n = graph.shape[0]
    sources = np.asarray(sources, dtype=np.intp)
    if len(sources) == 0:
        minus = np.full(n, UNREACHABLE, dtype=np.int64)
        return minus, minus.copy(), minus.copy()
    # The adjacency is symmetric: the directed search is the undirected BFS, faster.
    dist, pred, root = dijkstra(
        graph, directed=True, indices=sources, unweighted=True, min_only=True,
        return_predecessors=True,
    )
    reach = np.isfinite(dist)
    hops = np.where(reach, dist, UNREACHABLE).astype(np.int64)
    parent = np.where(pred < 0, UNREACHABLE, pred).astype(np.int64)
    root = np.where(reach, root, UNREACHABLE).astype(np.int64)
    return hops, parent, root


def close_ars(
    pos: np.ndarray, alive_idx: np.ndarray, k: int, r_sc: float, tree: cKDTree,
) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` nearest closeARs (distance < 2 r_sc) of every alive AR.

    Parameters
    ----------
    pos : (n, 3) float
    alive_idx : (m,) int
        Alive ARs; ``tree`` is built over ``pos[alive_idx]``.
    k : int
        How many closeARs to return per AR.
    r_sc : float
    tree : cKDTree

    Returns
    -------
    idx : (m, k) int
        Global AR indices, nearest first, ``-1`` where fewer than k exist.
    dist : (m, k) float
        Distances, ``inf`` for padding.
    """
    m = len(alive_idx)
    if m == 0:
        return np.zeros((0, k), dtype=np.int64), np.zeros((0, k))
    kq = min(k + 1, m)
    dist, loc = tree.query(pos[alive_idx], k=kq, distance_upper_bound=2.0 * r_sc)
    dist = dist.reshape(m, kq)
    loc = loc.reshape(m, kq)
    # The AR itself is normally first, but coincident ARs can tie with it: move
    # it to the end wherever it is and keep the first k.
    if np.array_equal(loc[:, 0], np.arange(m)):
        loc, dist = loc[:, 1:k + 1], dist[:, 1:k + 1]
    else:
        is_self = loc == np.arange(m)[:, None]
        order = np.argsort(is_self, axis=1, kind="stable")
        loc = np.take_along_axis(loc, order, axis=1)[:, :k]
        dist = np.take_along_axis(dist, order, axis=1)[:, :k]
    # distance_upper_bound is inclusive; closeARs need strictly < 2 r_sc. With
    # m <= k the AR itself survives the cut above, so mask it explicitly.
    valid = (loc < m) & (loc != np.arange(m)[:, None]) & (dist < 2.0 * r_sc)
    idx = np.where(valid, alive_idx[np.minimum(loc, m - 1)], -1)
    dist = np.where(valid, dist, np.inf)
    if idx.shape[1] < k:
        pad = k - idx.shape[1]
        idx = np.pad(idx, ((0, 0), (0, pad)), constant_values=-1)
        dist = np.pad(dist, ((0, 0), (0, pad)), constant_values=np.inf)
    return idx, dist
