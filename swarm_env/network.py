"""The communication network (Kim 2022, Sections 3.1 and 4.1).

Two ARs are *neighbours* when they are closer than ``r_sc`` and the segment
between them is not blocked by an obstacle; *closeARs* are closer than
``2 r_sc`` (assumption A1). Hop counts and parent pointers are those the
distributed BFS of Section 4.1 converges to (Eq. 6): it computes exactly a
breadth-first search, so we run one (a compiled FIFO search on the CSR
adjacency; the tests compare it with networkx) instead of simulating the
message passing.

Distances are compared exactly as computed: ``d2 = (dx^2 + dy^2) + dz^2`` in
float64 (what ``cKDTree`` computes; ``d = sqrt(d2)``). closeARs need
``d < 2 r_sc``; the neighbour flag of a closeAR ``d < r_sc``; graph edges
``d2 <= edge_bound(r_sc)``, the test of ``cKDTree.query_pairs`` -- the same up
to the last bit of a distance. Ties in distance are broken by AR index, so
every result depends only on the positions, never on how a k-d tree happened
to split them.

:class:`~swarm_env.engine.proximity.Proximity` keeps the closeARs and the
adjacency up to date for the env.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.sparse import csr_matrix
from scipy.spatial import cKDTree

from . import _kernels as _k

__all__ = [
    "Network",
    "build_network",
    "bfs_hops",
]

UNREACHABLE = -1
# The hot paths call ufunc reductions and ndarray methods directly: np.any,
# ndarray.any/.sum, np.take and np.flatnonzero first run Python-level helpers,
# which on the small per-step arrays cost as much as the work itself.
_any = np.logical_or.reduce
_sum = np.add.reduce


def sqrt_bound(r: float) -> float:
    """Smallest float64 ``t`` with ``sqrt(t) >= r``: ``sqrt(d2) < r`` exactly when ``d2 < t``.

    Comparing squared distances against ``t`` gives bit-for-bit the decision
    ``distance < r`` on the rounded distance, without a square root per pair.
    """
    t = float(r) * float(r)
    while np.sqrt(t) >= r:
        t = float(np.nextafter(t, 0.0))
    while np.sqrt(t) < r:
        t = float(np.nextafter(t, np.inf))
    return t


def _sq_dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(..., ) squared distances of broadcast point arrays ``a``, ``b`` (..., 3).

    Summed as ``(dx^2 + dy^2) + dz^2``, the order cKDTree uses, so that the
    values (and their square roots) equal the tree's bit for bit.
    """
    d = a - b
    d *= d
    out = d[..., 0] + d[..., 1]
    out += d[..., 2]
    return out


def _upper_pairs(indptr: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """(e, 2) pairs ``i < j`` of a symmetric CSR adjacency, in row-major order."""
    rows = np.repeat(np.arange(len(indptr) - 1), np.diff(indptr))
    upper = rows < indices
    return np.stack([rows[upper], indices[upper].astype(np.intp)], axis=1)


class Network:
    """Neighbour graph of the alive ARs.

    All arrays are indexed by AR slot (length ``n``, dead ARs included and isolated).

    Parameters
    ----------
    edges : (e, 2) int, optional
        Undirected neighbour pairs ``i < j``, each once.
    graph : (n, n) scipy.sparse.csr_matrix, optional
        Symmetric 0/1 adjacency.
    alive : (n,) bool
    csr : (indptr (n + 1,), indices (2 e,)), optional
        The adjacency as raw CSR arrays (rows in increasing index order); the
        other forms are derived from whichever is given, on first use.

    Attributes
    ----------
    edges, graph : as above
    indptr, indices : the CSR arrays of ``graph``
    alive : (n,) bool
    """

    def __init__(self, edges: np.ndarray | None = None, graph: csr_matrix | None = None,
                 alive: np.ndarray | None = None,
                 csr: tuple[np.ndarray, np.ndarray] | None = None):
        if alive is None:
            raise ValueError("Network needs alive (n,) bool")
        if edges is None and graph is None and csr is None:
            raise ValueError("Network needs edges, graph or csr")
        self.alive = alive
        self._edges = edges
        self._graph = graph
        self._csr = csr
        self._labels: np.ndarray | None = None

    @property
    def indptr(self) -> np.ndarray:
        return self._csr_arrays()[0]

    @property
    def indices(self) -> np.ndarray:
        return self._csr_arrays()[1]

    def _csr_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        if self._csr is None:
            g = self.graph
            if not g.has_sorted_indices:
                g = g.sorted_indices()
            self._csr = (g.indptr, g.indices)
        return self._csr

    @property
    def graph(self) -> csr_matrix:
        if self._graph is None:
            if self._csr is not None:
                indptr, indices = self._csr
                n = len(indptr) - 1
                self._graph = csr_matrix((np.ones(len(indices)), indices, indptr), shape=(n, n))
            else:
                self._graph = _symmetric_csr(self._edges, len(self.alive))
        return self._graph

    @property
    def edges(self) -> np.ndarray:
        if self._edges is None:
            self._edges = _upper_pairs(*self._csr)
        return self._edges

    def _components(self) -> tuple[np.ndarray, int]:
        if self._labels is None:
            indptr, indices = self._csr_arrays()
            labels, count = _k.components(indptr, indices, np.ascontiguousarray(self.alive))
            labels.setflags(write=False)
            self._labels, self._n_components = labels, int(count)
        return self._labels, self._n_components

    @property
    def labels(self) -> np.ndarray:
        """(n,) int: component label per AR (dead ARs get -1), read-only; computed on first use."""
        return self._components()[0]

    @property
    def n_components(self) -> int:
        """Connected components among alive ARs (dead ARs are not counted)."""
        return self._components()[1]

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


def edge_bound(r_sc: float) -> float:
    """Squared-distance bound of the neighbour test: a pair is linked when ``d2 <= edge_bound``.

    ``cKDTree.query_pairs(r)`` keeps exactly the pairs with ``d2 <= r * r``; with
    ``r = nextafter(r_sc, 0)`` that is "distance < r_sc" (up to the rounding of
    ``r * r``). The dense path applies the same test to the same ``d2``, so both
    give the same edges, and both the edges of earlier versions.
    """
    r = float(np.nextafter(r_sc, 0.0))
    return r * r


def _tree_edges(pos: np.ndarray, alive_idx: np.ndarray, tree: cKDTree, r_sc: float) -> np.ndarray:
    """(e, 2) pairs ``i < j`` of alive ARs with ``d2 <= edge_bound(r_sc)``, in ``tree``'s order."""
    if len(alive_idx) < 2:
        return np.zeros((0, 2), dtype=np.intp)
    local = tree.query_pairs(float(np.nextafter(r_sc, 0.0)), output_type="ndarray")
    return alive_idx[local] if len(alive_idx) < len(pos) else local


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
    if tree is None:
        pairs = np.zeros((0, 2), dtype=np.intp)
    else:
        pairs = _los_filter(pos, _tree_edges(pos, alive_idx, tree, r_sc), obstacles)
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

    This is the fixed point of Eq. (6) with ``hops(source) = 0``. Of the
    neighbours one hop nearer (the distributed BFS may settle on any of them),
    the parent is the one a FIFO search reaches it from first, the sources
    taken by increasing index and each AR's neighbours likewise: the choice
    depends on the graph alone.

    Parameters
    ----------
    graph : (n, n) csr_matrix or Network
        Symmetric neighbour adjacency.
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
    indptr, indices = graph.indptr, graph.indices
    sources = np.unique(np.asarray(sources, dtype=np.int64).reshape(-1))
    n = len(indptr) - 1
    if len(sources) and (sources.min() < 0 or sources.max() >= n):
        raise ValueError(f"sources must be node indices in [0, {n}), got {sources.tolist()}")
    return _k.bfs(indptr, indices, sources)
