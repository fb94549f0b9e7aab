"""The communication network (Kim 2022, Sections 3.1 and 4.1).

Two ARs are *neighbours* when they are closer than ``r_sc`` and the segment
between them is not blocked by an obstacle; *closeARs* are closer than
``2 r_sc`` (assumption A1). Hop counts and parent pointers are those the
distributed BFS of Section 4.1 converges to (Eq. 6): it computes exactly a
breadth-first search, so we evaluate it with scipy's csgraph instead of
simulating the message passing.

Distances are compared exactly as computed: ``d2 = (dx^2 + dy^2) + dz^2`` in
float64 (what ``cKDTree`` computes; ``d = sqrt(d2)``). closeARs need
``d < 2 r_sc``; the neighbour flag of a closeAR ``d < r_sc``; graph edges
``d2 <= edge_bound(r_sc)``, the test of ``cKDTree.query_pairs`` -- the same up
to the last bit of a distance. Ties in distance are broken by AR index, so
every result depends only on the positions, never on how a k-d tree happened
to split them.

:class:`Proximity` keeps all of this up to date incrementally for the env:
between steps it recomputes only what involves the ARs that moved.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree

__all__ = [
    "Network",
    "Proximity",
    "build_network",
    "bfs_hops",
    "close_ars",
]

UNREACHABLE = -1
# Up to this many AR slots, Proximity keeps the dense (n, n) matrix of squared
# distances (2 MiB at 512) and updates only the rows of the ARs that moved;
# beyond it, a k-d tree over the alive ARs is rebuilt whenever any AR moved.
DENSE_MAX = 512
# With more ARs than this, a step in which most of them moved goes through the
# k-d tree even in dense mode (measured crossover: about 200 ARs).
DENSE_FULL_MAX = 200
# Candidate searches in a k-d tree use a radius this much larger than the exact
# bound, so that the exact float64 test afterwards sees every candidate.
_TREE_SLACK = 1e-9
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


def pairwise_sq_dist(pa: np.ndarray, pb: np.ndarray) -> np.ndarray:
    """(m, n) squared distances between rows of ``pa`` (m, 3) and ``pb`` (n, 3).

    Summed as ``(dx^2 + dy^2) + dz^2`` like :func:`_sq_dist`, and ``(a - b)^2 ==
    (b - a)^2`` exactly, so the matrix is exactly symmetric when ``pa is pb``
    and every entry equals the cKDTree distance squared, whichever branch runs.
    """
    if len(pa) <= 8:
        # A few rows (the ARs that moved): broadcast over (m, n, 3) in 4 calls.
        d = pb[None, :, :] - pa[:, None, :]
        d *= d
        out = d[..., 0] + d[..., 1]
        out += d[..., 2]
        return out
    # Many rows: coordinate by coordinate, as broadcasting over a trailing axis
    # of length 3 is several times slower on large arrays.
    out = np.subtract.outer(pa[:, 0], pb[:, 0])
    out *= out
    for c in (1, 2):
        d = np.subtract.outer(pa[:, c], pb[:, c])
        d *= d
        out += d
    return out


class Network:
    """Neighbour graph of the alive ARs.

    All arrays are indexed by AR slot (length ``n``, dead ARs included and isolated).

    Attributes
    ----------
    edges : (e, 2) int
        Undirected neighbour pairs ``i < j``, each once.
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


def _canonical_rows(idx: np.ndarray, d2: np.ndarray, k: int, t_close: float,
                    rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Order candidate closeARs by (distance, index), keep the first ``k`` with ``d < 2 r_sc``.

    Parameters
    ----------
    idx : (m, c) int
        Candidate AR indices per row (any order; ``c >= k`` unless fewer exist).
    d2 : (m, c) float
        Their squared distances (``inf`` for none).
    rows : (m, 1) int, optional
        ``arange(m)[:, None]``, if the caller has it.

    Returns
    -------
    idx : (m, k) int, ``-1`` padding
    d2 : (m, k) float, ``inf`` padding
    """
    m, c = idx.shape
    if rows is None:
        rows = np.arange(m)[:, None]
    order = np.lexsort((idx, d2), axis=1)[:, :k]
    idx = idx[rows, order]
    d2 = d2[rows, order]
    invalid = d2 >= t_close
    if _any(invalid, axis=None):
        idx[invalid] = -1
        d2[invalid] = np.inf
    if c < k:
        idx = np.pad(idx, ((0, 0), (0, k - c)), constant_values=-1)
        d2 = np.pad(d2, ((0, 0), (0, k - c)), constant_values=np.inf)
    return idx, d2


def _tree_close(pos: np.ndarray, alive_idx: np.ndarray, k: int, r_sc: float, t_close: float,
                tree: cKDTree) -> tuple[np.ndarray, np.ndarray]:
    """(m, k) closeAR indices and distances of every alive AR, found with ``tree``.

    The tree orders each row by the exact squared distance, so where no two
    distances in a row tie -- including the first one past the k kept -- and
    the AR itself comes first, its order is the canonical (distance, index)
    one. Other rows (rare: symmetric or coincident positions) are redone from
    every candidate up to their farthest distance found, sorted exactly.
    """
    m = len(alive_idx)
    if m < 2:  # no other AR
        return np.full((m, k), -1, dtype=np.intp), np.full((m, k), np.inf)
    bound = 2.0 * r_sc * (1.0 + _TREE_SLACK)
    kq = min(k + 2, m)
    pa = pos[alive_idx]
    dist, loc = tree.query(pa, k=kq, distance_upper_bound=bound)
    dist = dist.reshape(m, kq)
    loc = loc.reshape(m, kq)
    own = np.arange(m)
    slow = loc[:, 0] != own
    slow |= ((dist[:, 2:] == dist[:, 1:-1]) & np.isfinite(dist[:, 2:])).any(axis=1)
    slow |= dist[:, 1] == 0.0  # another AR coincides with this one
    # Drop the AR itself (first) and the extra look-ahead column; "none" is (inf, m).
    loc_k, dist_k = loc[:, 1:k + 1], dist[:, 1:k + 1]
    valid = dist_k < 2.0 * r_sc  # == (d2 < t_close): dist is exactly sqrt(d2)
    idx = np.where(valid, np.take(alive_idx, np.minimum(loc_k, m - 1)), -1)
    dist_k = np.where(valid, dist_k, np.inf)
    if idx.shape[1] < k:
        pad = k - idx.shape[1]
        idx = np.pad(idx, ((0, 0), (0, pad)), constant_values=-1)
        dist_k = np.pad(dist_k, ((0, 0), (0, pad)), constant_values=np.inf)
    if slow.any():
        rows = np.flatnonzero(slow)
        far = np.where(np.isfinite(dist[rows]), dist[rows], 0.0).max(axis=1)
        full = np.isfinite(dist[rows, -1]) & (kq == k + 2)
        # Every candidate up to the farthest one found (all within 2 r_sc if
        # the row is not full), then the exact (distance, index) order.
        radius = np.where(full, far * (1.0 + _TREE_SLACK), bound)
        lists = tree.query_ball_point(pa[rows], radius)
        width = max(len(c) for c in lists)
        cand = np.full((len(rows), width), -1, np.intp)
        for r, c in enumerate(lists):
            cand[r, :len(c)] = c
        found = (cand >= 0) & (cand != own[rows, None])
        ri = np.where(found, np.take(alive_idx, np.maximum(cand, 0)), -1)
        d2 = np.where(found, _sq_dist(pos[np.maximum(ri, 0)], pa[rows][:, None, :]), np.inf)
        ri, d2 = _canonical_rows(ri, d2, k, t_close)
        idx[rows] = ri
        dist_k[rows] = np.sqrt(d2)
    return idx, dist_k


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
        Global AR indices, nearest first (ties by index), ``-1`` where fewer than k exist.
    dist : (m, k) float
        Distances, ``inf`` for padding.
    """
    return _tree_close(pos, np.asarray(alive_idx, dtype=np.intp), k, r_sc, sqrt_bound(2.0 * r_sc), tree)


class Proximity:
    """Neighbours and closeARs of every alive AR, updated incrementally.

    :meth:`update` compares the positions and the alive set with those of the
    previous call and recomputes only what involves the ARs that changed: in
    the paper's Algorithm 1 one AR moves at a time, and its row and column of
    the distance matrix are all that change. The results equal those of
    :func:`build_network` and :func:`close_ars` (the same exact tests and tie
    rules), whichever path computed them.

    Parameters
    ----------
    n : int
        AR slots.
    r_sc : float
    k : int
        closeARs kept per AR.
    obstacles : sequence of Shape
        Block neighbour and closeAR links whose segment they cross.

    Attributes
    ----------
    edges : (e, 2) int
        Neighbour pairs ``i < j`` (sorted in dense mode, in k-d tree order
        otherwise); a new array object whenever the set changes.
    edges_version : int
        Incremented whenever ``edges`` changes.
    close_idx : (n, k) int
        closeARs per slot, nearest first, ``-1`` padding (and for dead slots).
    close_valid, close_nb : (n, k) bool
        A real closeAR in line of sight; and also a neighbour (``d < r_sc``).
    close_version : int
        Incremented whenever a row of ``close_idx``/``close_valid``/``close_nb`` changes.
    close_dirty : (n,) bool
        Rows whose closeAR list changed since the caller last cleared this mask.
    changed : (c,) int
        Slots whose position or alive state changed at the last update.
    """

    def __init__(self, n: int, r_sc: float, k: int, obstacles: Sequence = ()):
        self.n = int(n)
        self.r_sc = float(r_sc)
        self.k = int(k)
        self.obstacles = tuple(obstacles)
        self.t_nb = sqrt_bound(self.r_sc)
        self.t_edge = edge_bound(self.r_sc)
        self.t_close = sqrt_bound(2.0 * self.r_sc)
        self.dense = self.n <= DENSE_MAX
        # Strict upper triangle: each undirected pair once, as i < j.
        self._upper = np.triu(np.ones((self.n, self.n), dtype=bool), 1) if self.dense else None
        self.edges_version = 0
        self.close_version = 0
        self.reset()

    def reset(self) -> None:
        """Forget everything: the next :meth:`update` recomputes from scratch."""
        n, k = self.n, self.k
        self._pos = np.full((n, 3), np.nan)
        self._alive = np.zeros(n, dtype=bool)
        self._alive_key = self._alive.tobytes()
        self._all_alive = np.ones(n, dtype=bool).tobytes()
        self._d2_valid = False
        self.d2 = np.full((n, n), np.inf) if self.dense else None
        self._nb = np.zeros((n, n), dtype=bool) if self.dense else None
        self.edges = np.zeros((0, 2), dtype=np.intp)
        self.close_idx = np.full((n, k), -1, dtype=np.intp)
        self.close_valid = np.zeros((n, k), dtype=bool)
        self.close_nb = np.zeros((n, k), dtype=bool)
        self.close_d2 = np.full((n, k), np.inf)
        # Squared distance a changed AR must not exceed to enter a row's list:
        # the row's k-th closeAR, or 2 r_sc while the list has room.
        self._enter = np.full(n, self.t_close)
        # Marks slots in the changed set; index n (for padding -1) stays False.
        self._mark = np.zeros(n + 1, dtype=bool)
        self.close_dirty = np.ones(n, dtype=bool)
        self.changed = np.zeros(0, dtype=np.intp)
        self.edges_version += 1
        self.close_version += 1

    def update(self, pos: np.ndarray, alive: np.ndarray) -> np.ndarray:
        """Bring everything up to date with ``pos`` (n, 3) and ``alive`` (n,) bool.

        Returns
        -------
        changed : (c,) int
            Slots whose position or alive state changed since the last call
            (a dead slot whose stored position changed may be listed too).
        """
        # This runs at every env step: as few numpy calls as possible.
        diff = _any(pos != self._pos, axis=1)
        alive_key = alive.tobytes()
        if alive_key != self._alive_key:
            diff |= alive != self._alive
        changed = diff.nonzero()[0]
        self.changed = changed
        if len(changed) == 0:
            return changed
        if self.dense:
            self._update_dense(pos, alive, changed, alive_key == self._all_alive)
        else:
            self._update_tree(pos, alive)
        self._pos[changed] = pos[changed]
        self._alive[changed] = alive[changed]
        self._alive_key = alive_key
        return changed

    # ------------------------------------------------------------ dense path
    def _update_dense(self, pos: np.ndarray, alive: np.ndarray, changed: np.ndarray,
                      all_alive: bool) -> None:
        n, d2 = self.n, self.d2
        many = 4 * len(changed) > n
        if many and n > DENSE_FULL_MAX:
            # Most ARs moved: recomputing the whole (n, n) matrix costs more than a
            # k-d tree here. The matrix goes stale until a step with few movers.
            self._update_tree(pos, alive)
            self._d2_valid = False
            self._nb = None
            return
        if many or not self._d2_valid:
            d2[:] = pairwise_sq_dist(pos, pos)
            if not all_alive:
                d2[~alive] = np.inf
                d2[:, ~alive] = np.inf
            np.fill_diagonal(d2, np.inf)
            self._d2_valid = True
            self.close_d2[:] = np.inf
            self._enter[:] = self.t_close
            rows = np.flatnonzero(alive)
            nb = d2 <= self.t_edge
            edges_changed = self._nb is None or _any(nb != self._nb, axis=None)
            self._nb = nb
        else:
            new = pairwise_sq_dist(pos[changed], pos)
            if not all_alive:
                new[:, ~alive] = np.inf
                new[~alive[changed]] = np.inf
            if len(changed) == 1:
                new[0, changed[0]] = np.inf
            else:
                new[np.arange(len(changed)), changed] = np.inf
            d2[changed] = new
            d2[:, changed] = new.T
            # A row's closeAR list can change only if a changed AR was in it, or
            # is now near enough to enter it; every other row keeps its list.
            mark = self._mark
            mark[changed] = True
            touched = _any(mark.take(self.close_idx), axis=1)  # -1 reads mark[n]: False
            mark[changed] = False
            touched |= _any(new <= self._enter, axis=0)
            touched[changed] = True
            rows = (touched if all_alive else touched & alive).nonzero()[0]
            nb_new = new <= self.t_edge
            edges_changed = _any(nb_new != self._nb[changed], axis=None)
            if edges_changed:
                self._nb[changed] = nb_new
                self._nb[:, changed] = nb_new.T
        if edges_changed or self.obstacles:
            # Row-major order: pairs i < j sorted, the canonical edge order.
            edges = _los_filter(pos, np.argwhere(self._nb & self._upper), self.obstacles)
            if self.obstacles:
                self._set_edges(edges)
            else:
                self.edges = edges
                self.edges_version += 1
        if not all_alive:
            self._clear_rows(changed[~alive[changed]])
        if len(rows):
            idx, d2 = self._dense_close(rows)
            self.close_d2[rows] = d2
            self._enter[rows] = np.minimum(d2[:, -1], self.t_close)
            self._set_close_rows(pos, rows, idx, d2 < self.t_nb)  # padding has d2 = inf

    def _dense_close(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(r, k) closeARs of ``rows`` from the dense distance matrix, by (distance, index)."""
        k = self.k
        sub = self.d2.take(rows, axis=0)
        r, c = sub.shape
        if c <= k:
            return _canonical_rows(np.broadcast_to(np.arange(c), sub.shape), sub, k, self.t_close)
        # The k-th smallest distance per row (a value partition, cheaper than an
        # index partition), then the entries up to it: exactly k per row unless
        # the k-th distance ties, and np.nonzero lists them in index order.
        part = sub.copy()
        part.partition(k - 1, axis=1)
        kth = part[:, k - 1]
        mask = sub <= kth[:, None]
        tie = _sum(mask, axis=1) > k
        cand = np.empty((r, k), np.intp)
        if _any(tie, axis=0):
            # The canonical rule keeps the lowest indices among the tied: a
            # stable sort of the whole row gives them.
            cand[tie] = np.argsort(sub[tie], axis=1, kind="stable")[:, :k]
            mask[tie] = False
            cand[~tie] = mask.nonzero()[1].reshape(-1, k)
        else:
            cand[:] = mask.nonzero()[1].reshape(r, k)
        ar = np.arange(r)[:, None]
        vals = sub[ar, cand]
        # Candidates are in index order: a stable sort by distance gives (distance, index).
        order = vals.argsort(axis=1, kind="stable")
        idx = cand[ar, order]
        d2 = vals[ar, order]
        invalid = d2 >= self.t_close
        if _any(invalid, axis=None):
            idx[invalid] = -1
            d2[invalid] = np.inf
        return idx, d2

    # ------------------------------------------------------------- tree path
    def _update_tree(self, pos: np.ndarray, alive: np.ndarray) -> None:
        alive_idx = np.flatnonzero(alive)
        tree = cKDTree(pos[alive_idx]) if len(alive_idx) else None
        if tree is None:
            edges = np.zeros((0, 2), dtype=np.intp)
        else:
            edges = _los_filter(pos, _tree_edges(pos, alive_idx, tree, self.r_sc), self.obstacles)
        self._set_edges(edges)
        self._clear_rows(np.flatnonzero(~alive & self._alive))
        if tree is not None:
            idx, dist = _tree_close(pos, alive_idx, self.k, self.r_sc, self.t_close, tree)
            self._set_close_rows(pos, alive_idx, idx, dist < self.r_sc)

    # --------------------------------------------------------------- shared
    def _set_edges(self, edges: np.ndarray) -> None:
        if len(edges) == len(self.edges) and np.array_equal(edges, self.edges):
            return
        self.edges = edges
        self.edges_version += 1

    def _clear_rows(self, rows: np.ndarray) -> None:
        if len(rows) and (self.close_idx[rows] >= 0).any():
            self.close_idx[rows] = -1
            self.close_valid[rows] = False
            self.close_nb[rows] = False
            self.close_d2[rows] = np.inf
            self._enter[rows] = self.t_close
            self.close_dirty[rows] = True
            self.close_version += 1

    def _set_close_rows(self, pos: np.ndarray, rows: np.ndarray, idx: np.ndarray,
                        near: np.ndarray) -> None:
        """Store the closeAR lists ``idx`` (r, k) of ``rows``; ``near`` (r, k): closer than r_sc."""
        if self.obstacles:
            valid = idx >= 0
            if valid.any():
                r, c = np.nonzero(valid)
                blocked = np.zeros(len(r), dtype=bool)
                for obs in self.obstacles:
                    blocked |= obs.segments_blocked(pos[rows[r]], pos[idx[r, c]])
                valid[r[blocked], c[blocked]] = False
            nb = valid & near
        else:
            valid = None  # idx >= 0, computed only if a row changed
            nb = near
        # Rows whose list, line of sight or neighbour flags differ from before.
        diff = _any(idx != self.close_idx[rows], axis=1)
        diff |= _any(nb != self.close_nb[rows], axis=1)
        if valid is not None:
            diff |= _any(valid != self.close_valid[rows], axis=1)
        if not _any(diff, axis=0):
            return
        if not np.logical_and.reduce(diff, axis=0):
            rows, idx, nb = rows[diff], idx[diff], nb[diff]
            valid = None if valid is None else valid[diff]
        self.close_idx[rows] = idx
        self.close_valid[rows] = idx >= 0 if valid is None else valid
        self.close_nb[rows] = nb
        self.close_dirty[rows] = True
        self.close_version += 1

    def network(self, alive: np.ndarray) -> Network:
        """A :class:`Network` of the current edges (``alive`` (n,) bool is copied)."""
        return Network(edges=self.edges, graph=_symmetric_csr(self.edges, self.n), alive=alive.copy())
