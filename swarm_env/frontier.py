"""shapePts and frontierPts bookkeeping (Kim 2022, Section 3.1), and coverage.

A *shapePt* of a sensing AR ``u_i`` is one of its senseSphere points (Eqs. 2-4)
inside the user-specified shape. A *frontierPt* is a shapePt outside the
coverage of every other sensing AR. Coverage spheres are closed balls: a point
at distance ``<= r_sc`` (up to a relative tolerance of 1e-9) of another sensing
AR is covered, so that two ARs placed exactly ``r_sc`` apart do not leave a
frontierPt on each other's sphere.

Both classes recompute only what a change can affect. The frontierPts of an AR
depend only on the sensing ARs within ``2 r_sc`` of it, so a sensor switched on
or off, or a sensing AR that moved, recomputes only the rows of the sensing ARs
near it; the coverage count changes only inside the balls that appeared or
vanished. A step in which only non-sensing ARs move costs nothing here.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .geometry import Shape, sample_interior
from .network import pairwise_sq_dist

__all__ = ["FrontierMap", "CoverageTracker", "COVER_TOL"]

COVER_TOL = 1e-9
# Nearest sensing neighbours tested exactly with the spherical-cap condition;
# the rare points they leave uncovered are checked against all sensing ARs.
_K_CAPS = 12
# Above this fraction of changed sensing ARs, recompute every row at once: the
# search for the affected rows would cost more than it saves.
_FULL_FRACTION = 0.3
# The hot paths call ufunc reductions and ndarray methods directly: np.any,
# ndarray.any/.sum, np.take and np.flatnonzero first run Python-level helpers,
# which on the small per-step arrays cost as much as the work itself.
_any = np.logical_or.reduce
_sum = np.add.reduce


def _small_matmul(a: np.ndarray, b: np.ndarray, rows: int = 256) -> np.ndarray:
    """``a @ b`` for a tall ``a`` (m, 3), in row chunks.

    OpenBLAS runs a product this large on several threads; on a machine whose
    cores are busy, the threads' start-up and spinning cost more than the
    product itself (measured: 2x slower frontier updates at N = 1,000). Chunks
    small enough to stay on one thread avoid that.
    """
    if len(a) <= rows:
        return a @ b
    out = np.empty((len(a), b.shape[1]))
    for s in range(0, len(a), rows):
        np.matmul(a[s:s + rows], b, out=out[s:s + rows])
    return out


class FrontierMap:
    """frontierPts of every AR, as a mask over the senseSphere directions.

    Parameters
    ----------
    dirs : (q, 3) float
        Unit senseSphere directions (:func:`~swarm_env.geometry.sense_sphere_directions`).
    r_sc : float
        Coverage radius.
    n : int
        Number of AR slots.
    """

    def __init__(self, dirs: np.ndarray, r_sc: float, n: int):
        self.dirs = np.asarray(dirs, dtype=np.float64)
        self._dirs_t = np.ascontiguousarray(self.dirs.T)
        self.r_sc = float(r_sc)
        self.n = int(n)
        q = len(self.dirs)
        self.in_shape = np.zeros((n, q), dtype=bool)
        self._in_shape_at = np.full((n, 3), np.nan)
        self.frontier = np.zeros((n, q), dtype=bool)
        self._key: tuple | None = None
        self._rows = np.zeros(0, dtype=np.intp)
        # The sensing set and positions the frontier mask was computed for.
        self._on = np.zeros(n, dtype=bool)
        self._at = np.zeros((n, 3))
        self._valid = False
        self.version = 0
        self._stats_version = -1

    def invalidate_shape(self) -> None:
        """Forget cached shapePts (call after the shape changed)."""
        self._in_shape_at[:] = np.nan
        self._key = None
        self._valid = False

    def update(self, pos: np.ndarray, sensing: np.ndarray, shape: Shape) -> bool:
        """Recompute frontierPts if the sensing ARs or their positions changed.

        Parameters
        ----------
        pos : (n, 3) float
        sensing : (n,) bool
            Alive ARs with their sensor on.
        shape : Shape

        Returns
        -------
        changed : bool
            Whether the frontier mask was recomputed.
        """
        s_idx = sensing.nonzero()[0]
        ps = pos[s_idx]
        key = (s_idx.tobytes(), ps.tobytes())
        if key == self._key:
            return False
        self._key = key
        self._rows = s_idx
        self.version += 1
        rows = self._affected_rows(pos, sensing, s_idx, ps)
        self.frontier[self._on & ~sensing] = False
        self._on[:] = sensing
        self._at[s_idx] = ps
        self._valid = True
        if len(rows) == 0:
            return True
        # Row positions within s_idx (both sorted).
        loc = np.searchsorted(s_idx, rows)
        pr = ps[loc]
        pts = pr[:, None, :] + self.r_sc * self.dirs[None, :, :]
        stale = np.any(self._in_shape_at[rows] != pr, axis=1)
        if np.any(stale):
            srows = rows[stale]
            self.in_shape[srows] = shape.contains(pts[stale].reshape(-1, 3)).reshape(len(srows), -1)
            self._in_shape_at[srows] = pr[stale]
        cand = self.in_shape[rows].copy()
        if len(s_idx) > 1 and np.any(cand):
            cand &= ~self._covered(ps, loc, pts, cand)
        self.frontier[rows] = cand
        return True

    def _affected_rows(self, pos: np.ndarray, sensing: np.ndarray, s_idx: np.ndarray,
                       ps: np.ndarray) -> np.ndarray:
        """Sensing ARs whose frontierPts may have changed since the last update.

        A frontierPt of AR i lies at distance r_sc from i, so only sensing ARs
        within 2 r_sc of i (before or after the change) can cover or uncover it.
        """
        if not self._valid:
            return s_idx
        moved = self._on & sensing & np.any(self._at != pos, axis=1)
        added = sensing & ~self._on
        removed = self._on & ~sensing
        n_changed = int(np.count_nonzero(moved | added | removed))
        if n_changed > _FULL_FRACTION * max(len(s_idx), 1):
            return s_idx
        centres = np.concatenate([self._at[moved | removed], pos[moved | added]])
        reach = (2.0 * self.r_sc * (1.0 + COVER_TOL)) ** 2
        near = np.any(pairwise_sq_dist(ps, centres) <= reach * (1.0 + 1e-12), axis=1)
        return s_idx[near]

    def _covered(self, ps: np.ndarray, loc: np.ndarray, pts: np.ndarray, cand: np.ndarray
                 ) -> np.ndarray:
        """(r, q) bool: senseSphere points of rows ``ps[loc]`` inside another sensing AR's ball.

        Parameters
        ----------
        ps : (m, 3) float
            Every sensing AR (the possible coverers).
        loc : (r,) int
            The rows to test, as indices into ``ps``.
        pts : (r, q, 3) float
            Their senseSphere points.
        cand : (r, q) bool
            The points that matter (shapePts).
        """
        r = self.r_sc
        m = len(ps)
        rows = len(loc)
        tree = cKDTree(ps)
        k = min(_K_CAPS + 1, m)
        dist, nb = tree.query(ps[loc], k=k, distance_upper_bound=2.0 * r * (1 + COVER_TOL))
        dist = dist.reshape(rows, k)
        nb = nb.reshape(rows, k)
        valid = (nb < m) & (nb != loc[:, None])
        delta = ps[np.minimum(nb, m - 1)] - ps[loc][:, None, :]
        # Point r*d of AR i lies in the closed ball (radius r) of AR j, at offset
        # delta, iff |r d - delta|^2 <= r^2, i.e. 2 r d.delta - |delta|^2 >= 0.
        # One (rows * k, 3) @ (3, q) product: BLAS, instead of a 3-term einsum.
        lhs = _small_matmul(delta.reshape(-1, 3), self._dirs_t).reshape(rows, k, -1)
        lhs *= 2.0 * r
        lhs -= np.einsum("mkc,mkc->mk", delta, delta)[:, :, None]
        hit = (lhs >= -2.0 * COVER_TOL * r * r) & valid[:, :, None]
        covered = hit.any(axis=1)
        # Rows whose k-th neighbour is still within 2 r may have more coverers.
        full = np.isfinite(dist[:, -1]) & (k < m)
        rest = cand & ~covered & full[:, None]
        if np.any(rest):
            counts = tree.query_ball_point(pts[rest], r * (1 + COVER_TOL), return_length=True)
            covered[rest] = counts >= 2  # the owner itself is at distance r
        return covered

    def _stats(self) -> None:
        if self._stats_version != self.version:
            holders = self.frontier.any(axis=1)
            holders.setflags(write=False)
            self._holders = holders
            self._n_frontier = int(np.count_nonzero(self.frontier))
            self._n_shape_pts = int(np.count_nonzero(self.in_shape[self._rows]))
            self._stats_version = self.version

    @property
    def holders(self) -> np.ndarray:
        """(n,) bool: ARs holding at least one frontierPt (read-only)."""
        self._stats()
        return self._holders

    @property
    def n_frontier(self) -> int:
        self._stats()
        return self._n_frontier

    @property
    def n_shape_pts(self) -> int:
        """shapePts of the ARs counted at the last update (sensing ARs only)."""
        self._stats()
        return self._n_shape_pts


class CoverageTracker:
    """Fraction of a shape covered by the union of the sensing ARs' spheres.

    Estimated on a fixed scrambled-Sobol sample of interior points. Each sample
    keeps a count of the sensing balls holding it; a sensor switched on or off,
    or a sensing AR that moved, updates only the samples of that ball.

    Parameters
    ----------
    shape : Shape
    r_sc : float
    n_samples : int
    rng : numpy.random.Generator
        Seeds the quasi-random sample.
    n_slots : int
        AR slots.
    """

    def __init__(self, shape: Shape, r_sc: float, n_samples: int, rng: np.random.Generator,
                 n_slots: int):
        self.r_sc = float(r_sc)
        self.samples = sample_interior(shape, n_samples, rng)
        self._tree = cKDTree(self.samples)
        self.count = np.zeros(len(self.samples), dtype=np.int32)
        self._on = np.zeros(n_slots, dtype=bool)
        self._at = np.zeros((n_slots, 3))
        self._members: dict[int, np.ndarray] = {}
        self._n_covered = 0

    def update(self, pos: np.ndarray, sensing: np.ndarray) -> float:
        """Coverage fraction for the ARs with ``sensing`` (n,) bool at ``pos`` (n, 3)."""
        moved = self._on & sensing & _any(self._at != pos, axis=1)
        removed = (self._on & (~sensing | moved)).nonzero()[0]
        added = (sensing & (~self._on | moved)).nonzero()[0]
        if len(removed) == 0 and len(added) == 0:
            return self.fraction
        m = len(self.samples)
        if len(removed):
            gone = np.concatenate([self._members.pop(i) for i in removed.tolist()])
            self.count -= np.bincount(gone, minlength=m).astype(np.int32)
        if len(added):
            # sparse_distance_matrix returns all (ball, sample) pairs as one array,
            # several times faster than query_ball_point's Python lists.
            pairs = cKDTree(pos[added]).sparse_distance_matrix(
                self._tree, self.r_sc * (1 + COVER_TOL), output_type="ndarray")
            ball = pairs["i"]
            # Group the samples by ball: a stable sort of small ints is a radix sort.
            order = np.argsort(ball.astype(np.int16 if len(added) < 2**15 else np.int32),
                               kind="stable")
            hits = pairs["j"][order]
            bounds = np.zeros(len(added) + 1, dtype=np.intp)
            np.cumsum(np.bincount(ball, minlength=len(added)), out=bounds[1:])
            # Each ball keeps a view of its samples, for when it is removed.
            for b, i in enumerate(added.tolist()):
                self._members[i] = hits[bounds[b]:bounds[b + 1]]
            self.count += np.bincount(hits, minlength=m).astype(np.int32)
        self._on[:] = sensing
        self._at[added] = pos[added]
        self._n_covered = int(np.count_nonzero(self.count))
        return self.fraction

    @property
    def covered(self) -> np.ndarray:
        """(n_samples,) bool: samples inside at least one sensing ball."""
        return self.count > 0

    @property
    def fraction(self) -> float:
        return self._n_covered / len(self.samples)

    @property
    def stderr(self) -> float:
        """Binomial standard error of :attr:`fraction` (conservative for Sobol points)."""
        p = self.fraction
        return float(np.sqrt(p * (1.0 - p) / len(self.samples)))
