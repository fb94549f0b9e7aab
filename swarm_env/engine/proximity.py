"""closeARs and neighbours of every AR, kept up to date between steps (assumption A1).

:class:`Proximity` is what the env uses: nothing is recomputed while no AR
moved, one compiled pass over all pairs otherwise, a uniform grid for a large
swarm without obstacles and a k-d tree beyond ``DENSE_MAX`` slots -- every path
with the exact tests and tie rules of :mod:`swarm_env.network`, so their
results are the same. :func:`close_ars` is the reference of the closeAR lists.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial import cKDTree

from .. import _kernels as _k
from .. import _pool
from .._pool import SPLIT_MIN
from ..network import (
    Network,
    _los_filter,
    _sq_dist,
    _symmetric_csr,
    _tree_edges,
    _upper_pairs,
    edge_bound,
    sqrt_bound,
)

__all__ = ["Proximity", "close_ars", "DENSE_MAX", "GRID_MIN"]

# Up to this many AR slots, Proximity recomputes every pair with a compiled
# kernel whenever an AR moved, which is cheaper than rebuilding a k-d tree at
# such sizes; beyond it, a k-d tree over the alive ARs is rebuilt.
DENSE_MAX = 2048
# Without obstacles, above this many alive ARs the compiled update searches a
# hashed uniform grid instead of all pairs (same results; linear in N).
GRID_MIN = 512
# ... and only when the swarm spans at least this many cells of the grid.
_GRID_MIN_CELLS = 8.0
# Candidate searches in a k-d tree use a radius this much larger than the exact
# bound, so that the exact float64 test afterwards sees every candidate.
_TREE_SLACK = 1e-9
_any = np.logical_or.reduce
_sum = np.add.reduce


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
    """Neighbours and closeARs of every alive AR, kept up to date between steps.

    :meth:`update` compares the positions and the alive set with those of the
    previous call and does nothing if they are the same. Otherwise, up to
    ``DENSE_MAX`` slots, one compiled pass over all pairs recomputes the
    closeAR lists and the adjacency (at N = 100 cheaper than the numpy calls
    of an incremental update); beyond it, a k-d tree over the
    alive ARs is rebuilt. Either way the results equal those of
    :func:`build_network` and :func:`close_ars` (the same exact tests and tie
    rules), and the versions below change only when a result did.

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
        otherwise).
    edges_version : int
        Incremented whenever the neighbour graph changes.
    close_idx : (n, k) int
        closeARs per slot, nearest first, ``-1`` padding (and for dead slots).
    close_valid, close_nb : (n, k) bool
        A real closeAR in line of sight; and also a neighbour (``d < r_sc``).
    close_version : int
        Incremented whenever a row of ``close_idx``/``close_valid``/``close_nb`` changes.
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
        self.edges_version = 0
        self.close_version = 0
        self.reset()

    def reset(self) -> None:
        """Forget everything: the next :meth:`update` recomputes from scratch."""
        n, k = self.n, self.k
        self._pos = np.full((n, 3), np.nan)
        self._alive = np.zeros(n, dtype=bool)
        self._edges: np.ndarray | None = np.zeros((0, 2), dtype=np.intp)
        self._csr = (np.zeros(n + 1, np.int32), np.zeros(0, np.int32))
        self._indices_buf = np.empty(0, np.int32)
        self._d2_buf = np.empty((n, k))
        self._los_cache: tuple[np.ndarray, np.ndarray] | None = None
        self.close_idx = np.full((n, k), -1, dtype=np.int64)
        self.close_valid = np.zeros((n, k), dtype=bool)
        self.close_nb = np.zeros((n, k), dtype=bool)
        self._close_raw = self.close_idx.copy()  # before the line-of-sight filter
        self.changed = np.zeros(0, dtype=np.intp)
        self.edges_version += 1
        self.close_version += 1

    @property
    def edges(self) -> np.ndarray:
        if self._edges is None:
            self._edges = _upper_pairs(*self._csr)
        return self._edges

    def update(self, pos: np.ndarray, alive: np.ndarray) -> np.ndarray:
        """Bring everything up to date with ``pos`` (n, 3) and ``alive`` (n,) bool.

        Returns
        -------
        changed : (c,) int
            Slots whose position or alive state changed since the last call
            (a dead slot whose stored position changed may be listed too).
        """
        if not self.obstacles:
            pos = np.ascontiguousarray(pos, dtype=np.float64)
            if int(np.count_nonzero(alive)) <= GRID_MIN or not self._grid_pays(pos, alive):
                # The common case in one compiled call.
                out = _k.proximity_dense(pos, alive, self.dense_record())
            else:
                out = self._grid_update(pos, alive)
            return self.commit(*out)
        was_alive = None if self.dense else self._alive.copy()  # (the tree path reads it)
        # (Records the new state in self._pos / self._alive.)
        changed = _k.record_changes(np.ascontiguousarray(pos, dtype=np.float64), alive, self._pos,
                                    self._alive)
        self.changed = changed
        if len(changed) == 0:
            return changed
        if self.dense:
            self._update_dense_obstacles(pos, alive, changed)
        else:
            self._update_tree(pos, alive, was_alive)
        return changed

    def dense_pass(self, n_alive: int) -> bool:
        """Whether :meth:`update` takes the all-pairs kernel for ``n_alive`` ARs whatever their
        layout (no obstacles, at most ``GRID_MIN`` ARs): the fused step's test."""
        return not self.obstacles and n_alive <= GRID_MIN

    def dense_record(self) -> tuple:
        """:func:`~swarm_env._kernels.proximity_dense`'s state: the fields of a
        :class:`~swarm_env.kernels.records.ProximityState`, in order (the kernel names them)."""
        return (self._pos, self._alive, self.k, self.t_close, self.t_nb, self.t_edge,
                self._close_raw, self._d2_buf, self._indices_buf, self.close_idx, self.close_valid,
                self.close_nb, *self._csr)

    def commit(self, changed: np.ndarray, idx: np.ndarray, near: np.ndarray, valid: np.ndarray,
               indptr: np.ndarray, indices: np.ndarray, close_changed: bool, csr_changed: bool,
               buf: np.ndarray) -> np.ndarray:
        """Take the results of a dense or grid update without obstacles
        (:func:`~swarm_env._kernels.proximity_dense`'s nine); returns ``changed``."""
        self._indices_buf = buf
        self.changed = changed
        if len(changed) == 0:
            return changed
        if csr_changed:
            self._csr = (indptr, indices)
            self._edges = None
            self.edges_version += 1
        # Without obstacles the stored lists are the raw ones.
        self._close_raw = idx
        if close_changed:
            self.close_idx = idx
            self.close_valid = valid
            self.close_nb = near
            self.close_version += 1
        return changed

    def _grid_pays(self, pos: np.ndarray, alive: np.ndarray) -> bool:
        """Whether the swarm spans enough grid cells (of half the closeAR range) to search them.

        A swarm only about two cells wide (the paper's literal 70 m cube at
        N = 1,000) puts nearly every AR in the 27 cells around each one, and
        the all-pairs pass is faster there (at N = 1,000, in separate runs of
        bench_env.py: 126-134 env steps/s against 106 with the grid); from
        three cells a side on, the grid wins.
        """
        p = pos[alive]
        span = p.max(axis=0) - p.min(axis=0)
        h = 0.5 * np.sqrt(self.t_close)
        return float(np.prod(np.maximum(span / h, 1.0))) >= _GRID_MIN_CELLS

    def _grid_update(self, pos: np.ndarray, alive: np.ndarray) -> tuple:
        """``_k.proximity_dense``'s steps and results with the grid search (a large swarm)."""
        n, k = self.n, self.k
        changed = _k.record_changes(pos, alive, self._pos, self._alive)
        none = np.zeros((0, k), bool)
        if len(changed) == 0:
            return (changed, self._close_raw, none, none, np.zeros(0, np.int32), np.zeros(0, np.int32),
                    False, False, self._indices_buf)
        idx = self._close_raw.copy()
        near = np.empty((n, k), bool)
        indptr = np.empty(n + 1, np.int32)
        alive_idx = np.flatnonzero(alive).astype(np.int64)
        threads = _pool.parts() if len(alive_idx) >= SPLIT_MIN else 1
        if threads > 1:
            buf = self._grid_split(pos, alive_idx, idx, near, indptr, threads)
        else:
            buf = _k.proximity_grid(pos, alive_idx, k, self.t_close, self.t_nb, self.t_edge, idx,
                                    self._d2_buf, near, indptr, self._indices_buf)
        close_changed, csr_changed = _k.proximity_changes(idx, self.close_idx, near, self.close_nb,
                                                          indptr, self._csr[0], buf, self._csr[1])
        indices = buf[:indptr[n]].copy() if csr_changed else np.zeros(0, np.int32)
        valid = idx >= 0 if close_changed else none
        return changed, idx, near, valid, indptr, indices, close_changed, csr_changed, buf

    def _grid_split(self, pos: np.ndarray, alive_idx: np.ndarray, idx: np.ndarray,
                    near: np.ndarray, indptr: np.ndarray, threads: int) -> np.ndarray:
        """``_k.proximity_grid`` with its cells searched in ``threads`` ranges at once (the same
        results: each range writes its own ARs' rows); returns the adjacency's indices."""
        hashed, dims, start, sx, sy, sz, sj, where = _k.grid_layout(pos, alive_idx, self.t_close)
        d2 = self._d2_buf
        if hashed:
            return _k.proximity_hashed(pos, alive_idx, self.k, self.t_close, self.t_nb, self.t_edge,
                                       idx, d2, near, indptr, self._indices_buf)
        m = len(alive_idx)
        hint, raw_start, raw_end = _k.grid_begin(idx, d2, near, m)
        # Cell ranges of about m / threads ARs each.
        cuts = np.searchsorted(start, np.linspace(0, m, threads + 1)[1:-1])
        bounds = [0, *cuts.tolist(), len(start) - 1]
        ranges = [(f0, f1) for f0, f1 in zip(bounds[:-1], bounds[1:]) if f1 > f0]
        # GridCells and GridLists records as plain tuples (see swarm_env.kernels.records).
        cells = (dims, start, sx, sy, sz, sj)
        lists = (hint, self.k, self.t_close, self.t_nb, self.t_edge, idx, d2, near)
        # Room for a quarter more neighbours per AR than the last graph had: a range's search
        # then rarely grows its rows (each growth copies them).
        per = 16 + int(1.25 * int(self._csr[0][-1]) / m)
        out = _pool.run(_k.grid_search, [
            (f0, f1, cells, lists,
             (np.empty(per * int(start[f1] - start[f0]) + 64, np.int32), raw_start, raw_end))
            for f0, f1 in ranges])
        base = 0
        for (f0, f1), (_, ne) in zip(ranges, out):
            qa, qb = start[f0], start[f1]
            raw_start[qa:qb] += base
            raw_end[qa:qb] += base
            base += ne
        raw = np.concatenate([r[:ne] for r, ne in out])
        indices = _k.grid_degrees(alive_idx, where, raw_start, raw_end, indptr, self._indices_buf)
        # Target rows in ranges of about equal entries.
        cuts = np.searchsorted(indptr, np.linspace(0, indptr[-1], threads + 1)[1:-1])
        rows = [0, *np.minimum(cuts, self.n).tolist(), self.n]
        _pool.run(_k.grid_rows, [(alive_idx, where, raw, raw_start, raw_end, indptr, indices,
                                       j0, j1) for j0, j1 in zip(rows[:-1], rows[1:]) if j1 > j0])
        return indices

    # ------------------------------------------------------------ dense path
    def _update_dense_obstacles(self, pos: np.ndarray, alive: np.ndarray,
                                changed: np.ndarray) -> None:
        """The dense update with obstacles: pairs and closeARs re-tested for line of sight."""
        n, k = self.n, self.k
        alive_idx = alive.nonzero()[0].astype(np.int64)
        m = len(alive_idx)
        if len(self._indices_buf) < m * m:
            self._indices_buf = np.empty(m * m, np.int32)
        idx = self._close_raw.copy()  # the previous lists: the kernel's starting guess
        d2 = self._d2_buf  # scratch: nothing keeps the distances
        near = np.empty((n, k), bool)
        indptr = np.empty(n + 1, np.int32)
        _k.proximity_all(np.ascontiguousarray(pos, dtype=np.float64), alive_idx, k, self.t_close,
                         self.t_nb, self.t_edge, idx, d2, near, indptr, self._indices_buf)
        indices = self._indices_buf[:indptr[n]].copy()
        indptr, indices = self._los_csr(pos, indptr, indices, changed)
        old = self._csr
        if not (len(indices) == len(old[1]) and np.array_equal(indptr, old[0])
                and np.array_equal(indices, old[1])):
            self._csr = (indptr, indices)
            self._edges = None
            self.edges_version += 1
        raw_changed = _any(idx != self._close_raw, axis=1)
        valid = self._los_close(pos, idx, changed, raw_changed)
        nb = valid & near
        rows = _any(idx != self.close_idx, axis=1) | _any(valid != self.close_valid, axis=1)
        self._close_raw = idx
        rows |= _any(nb != self.close_nb, axis=1)
        if _any(rows, axis=0):
            self.close_idx = idx
            self.close_valid = valid
            self.close_nb = nb
            self.close_version += 1

    def _los_csr(self, pos: np.ndarray, indptr: np.ndarray, indices: np.ndarray,
                 changed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The adjacency without the pairs an obstacle blocks.

        A pair whose two ARs did not move keeps its previous verdict: only the
        segments of the ARs that moved are tested again.
        """
        n = self.n
        pairs = _upper_pairs(indptr, indices)
        keys = pairs[:, 0] * n + pairs[:, 1]
        blocked = np.zeros(len(pairs), bool)
        test = np.ones(len(pairs), bool)
        if self._los_cache is not None and len(pairs):
            old_keys, old_blocked = self._los_cache
            moved = np.zeros(n, bool)
            moved[changed] = True
            known = ~(moved[pairs[:, 0]] | moved[pairs[:, 1]])
            if len(old_keys):
                loc = np.minimum(np.searchsorted(old_keys, keys), len(old_keys) - 1)
                known &= old_keys[loc] == keys
            else:
                known[:] = False
                loc = np.zeros(len(keys), np.intp)
            blocked[known] = old_blocked[loc[known]]
            test = ~known
        if test.any():
            sub = pairs[test]
            hit = np.zeros(len(sub), bool)
            for obs in self.obstacles:
                hit |= obs.segments_blocked(pos[sub[:, 0]], pos[sub[:, 1]])
            blocked[test] = hit
        self._los_cache = (keys, blocked)
        keep = pairs[~blocked]
        csr = _symmetric_csr(keep, n)
        csr.sort_indices()
        return csr.indptr.astype(np.int32), csr.indices.astype(np.int32)

    def _los_close(self, pos: np.ndarray, idx: np.ndarray, changed: np.ndarray,
                   raw_changed: np.ndarray) -> np.ndarray:
        """(n, k) bool: closeARs in line of sight; rows re-tested only where something moved."""
        moved = np.zeros(self.n + 1, bool)
        moved[changed] = True
        redo = raw_changed | moved[:-1] | _any(moved.take(idx), axis=1)  # -1 reads moved[n]
        valid = self.close_valid.copy()
        valid[redo] = idx[redo] >= 0
        r, c = np.nonzero(valid & redo[:, None])
        if len(r):
            blocked = np.zeros(len(r), dtype=bool)
            for obs in self.obstacles:
                blocked |= obs.segments_blocked(pos[r], pos[idx[r, c]])
            valid[r[blocked], c[blocked]] = False
        return valid

    # ------------------------------------------------------------- tree path
    def _update_tree(self, pos: np.ndarray, alive: np.ndarray, was_alive: np.ndarray) -> None:
        alive_idx = np.flatnonzero(alive)
        tree = cKDTree(pos[alive_idx]) if len(alive_idx) else None
        if tree is None:
            edges = np.zeros((0, 2), dtype=np.intp)
        else:
            edges = _los_filter(pos, _tree_edges(pos, alive_idx, tree, self.r_sc), self.obstacles)
        self._set_edges(edges)
        self._clear_rows(np.flatnonzero(~alive & was_alive))
        if tree is not None:
            idx, dist = _tree_close(pos, alive_idx, self.k, self.r_sc, self.t_close, tree)
            self._set_close_rows(pos, alive_idx, idx, dist < self.r_sc)

    def _set_edges(self, edges: np.ndarray) -> None:
        old = self.edges
        if len(edges) == len(old) and np.array_equal(edges, old):
            return
        self._edges = edges
        csr = _symmetric_csr(edges, self.n)
        csr.sort_indices()
        self._csr = (csr.indptr.astype(np.int32), csr.indices.astype(np.int32))
        self.edges_version += 1

    def _clear_rows(self, rows: np.ndarray) -> None:
        if len(rows) and (self.close_idx[rows] >= 0).any():
            self.close_idx[rows] = -1
            self.close_valid[rows] = False
            self.close_nb[rows] = False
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
        self.close_version += 1

    def network(self, alive: np.ndarray) -> Network:
        """A :class:`Network` of the current edges (``alive`` (n,) bool is copied)."""
        return Network(edges=self._edges, csr=self._csr, alive=alive.copy())
