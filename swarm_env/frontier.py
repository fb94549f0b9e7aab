"""shapePts and frontierPts bookkeeping (Kim 2022, Section 3.1), and coverage.

A *shapePt* of a sensing AR ``u_i`` is one of its senseSphere points (Eqs. 2-4)
inside the user-specified shape. A *frontierPt* is a shapePt outside the
coverage of every other sensing AR. Coverage spheres are closed balls: a point
at distance ``<= r_sc`` (up to a relative tolerance of 1e-9) of another sensing
AR is covered, so that two ARs placed exactly ``r_sc`` apart do not leave a
frontierPt on each other's sphere.

Both classes recompute only when something they depend on changed (the set of
sensing ARs, their positions, or the shape); between such events they return
cached arrays, so a step in which only non-sensing ARs move costs nothing here.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .geometry import Shape, sample_interior

__all__ = ["FrontierMap", "CoverageTracker", "COVER_TOL"]

COVER_TOL = 1e-9
# Nearest sensing neighbours tested exactly with the spherical-cap condition;
# the rare points they leave uncovered are checked against all sensing ARs.
_K_CAPS = 12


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
        self.r_sc = float(r_sc)
        self.n = int(n)
        q = len(self.dirs)
        self.in_shape = np.zeros((n, q), dtype=bool)
        self._in_shape_at = np.full((n, 3), np.nan)
        self.frontier = np.zeros((n, q), dtype=bool)
        self._key: tuple | None = None
        self._rows = np.zeros(0, dtype=np.intp)
        self.version = 0

    def invalidate_shape(self) -> None:
        """Forget cached shapePts (call after the shape changed)."""
        self._in_shape_at[:] = np.nan
        self._key = None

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
        s_idx = np.flatnonzero(sensing)
        ps = pos[s_idx]
        key = (s_idx.tobytes(), ps.tobytes())
        if key == self._key:
            return False
        self._key = key
        self._rows = s_idx
        self.frontier[:] = False
        if len(s_idx) == 0:
            self.version += 1
            return True
        pts = ps[:, None, :] + self.r_sc * self.dirs[None, :, :]
        stale = np.any(self._in_shape_at[s_idx] != ps, axis=1)
        if np.any(stale):
            rows = s_idx[stale]
            self.in_shape[rows] = shape.contains(pts[stale].reshape(-1, 3)).reshape(len(rows), -1)
            self._in_shape_at[rows] = ps[stale]
        cand = self.in_shape[s_idx].copy()
        if len(s_idx) > 1 and np.any(cand):
            cand &= ~self._covered(ps, pts, cand)
        self.frontier[s_idx] = cand
        self.version += 1
        return True

    def _covered(self, ps: np.ndarray, pts: np.ndarray, cand: np.ndarray) -> np.ndarray:
        r = self.r_sc
        m = len(ps)
        tree = cKDTree(ps)
        k = min(_K_CAPS + 1, m)
        dist, nb = tree.query(ps, k=k, distance_upper_bound=2.0 * r * (1 + COVER_TOL))
        dist = dist.reshape(m, k)
        nb = nb.reshape(m, k)
        valid = (nb < m) & (nb != np.arange(m)[:, None])
        delta = ps[np.minimum(nb, m - 1)] - ps[:, None, :]
        # Point r*d of AR i lies in the closed ball (radius r) of AR j, at offset
        # delta, iff |r d - delta|^2 <= r^2, i.e. 2 r d.delta - |delta|^2 >= 0.
        lhs = 2.0 * r * np.einsum("qc,mkc->mkq", self.dirs, delta)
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

    @property
    def holders(self) -> np.ndarray:
        """(n,) bool: ARs holding at least one frontierPt."""
        return self.frontier.any(axis=1)

    @property
    def n_frontier(self) -> int:
        return int(self.frontier.sum())

    @property
    def n_shape_pts(self) -> int:
        """shapePts of the ARs counted at the last update (sensing ARs only)."""
        return int(self.in_shape[self._rows].sum())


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
        moved = self._on & sensing & np.any(self._at != pos, axis=1)
        removed = np.flatnonzero(self._on & (~sensing | moved))
        added = np.flatnonzero(sensing & (~self._on | moved))
        if len(removed) == 0 and len(added) == 0:
            return self.fraction
        m = len(self.samples)
        delta = np.zeros(m, dtype=np.int32)
        if len(removed):
            gone = np.concatenate([self._members.pop(i) for i in removed.tolist()])
            delta -= np.bincount(gone, minlength=m).astype(np.int32)
        if len(added):
            # sparse_distance_matrix returns all (ball, sample) pairs as one array,
            # several times faster than query_ball_point's Python lists.
            pairs = cKDTree(pos[added]).sparse_distance_matrix(
                self._tree, self.r_sc * (1 + COVER_TOL), output_type="ndarray")
            order = np.argsort(pairs["i"], kind="stable")
            hits = pairs["j"][order].astype(np.intp)
            bounds = np.cumsum(np.bincount(pairs["i"], minlength=len(added)))[:-1]
            for i, ball in zip(added.tolist(), np.split(hits, bounds)):
                self._members[i] = ball
            delta += np.bincount(hits, minlength=m).astype(np.int32)
        self.count += delta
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
