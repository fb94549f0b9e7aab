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
near it; the coverage needs a new ball bitset only for an AR that switched its
sensor on somewhere new. A step in which only non-sensing ARs move costs nothing
here.
"""

from __future__ import annotations

import math

import numpy as np

from .. import _kernels as _k
from .. import _pool
from .._pool import SPLIT_MIN
from ..geometry import Shape, sample_interior
from ..kernels.records import CoverageState

__all__ = ["FrontierMap", "CoverageTracker", "COVER_TOL", "coverage_grid_cells"]

COVER_TOL = 1e-9
# Above this fraction of changed sensing ARs, recompute every row: the search
# for the affected rows would cost more than it saves.
_FULL_FRACTION = 0.3
# A split frontier update computes its rows in parts from this many rows on.
SPLIT_ROWS = 256
# The hot paths call ufunc reductions and ndarray methods directly: np.any,
# ndarray.any/.sum, np.take and np.flatnonzero first run Python-level helpers,
# which on the small per-step arrays cost as much as the work itself.
_any = np.logical_or.reduce
_NO_HOLDERS = np.zeros(0, dtype=np.int64)
# Read-only, as the holder list the fused step passes in the same field: one type, so
# frontier_update has one signature (one compilation) on both paths.
_NO_HOLDERS.setflags(write=False)


def _cell_size(span: np.ndarray, n_pts: int, r_sc: float) -> float:
    """Side of the coverage grid's cells (see :meth:`CoverageTracker._grid`)."""
    volume = float(np.prod(np.maximum(span, 1e-9)))
    # (A float count: an absurd coverage_samples such as 10**400 must give a tiny
    # cell, for the memory estimate to refuse, not an OverflowError.)
    h = (16.0 * volume / min(max(n_pts, 1), 1e300)) ** (1.0 / 3.0)
    h = min(max(h, r_sc / 8.0, float(span.max()) / 128.0), r_sc)
    return max(h, 1e-9)


def coverage_grid_cells(span: np.ndarray, n_samples: int, r_sc: float) -> float:
    """Cells of the grid a :class:`CoverageTracker` builds over samples spanning ``span`` (3,).

    The grid's cells are at most ``r_sc`` wide, so a shape large against
    ``r_sc`` needs ``(extent / r_sc)**3`` of them whatever the sample size (a
    10 km sphere with ``r_sc = 20`` m: 1e9 cells, 8 bytes each). Computed in
    floats, so that absurd extents give a large number rather than overflow.
    """
    span = np.asarray(span, dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        h = _cell_size(span, n_samples, float(r_sc))
        return float(np.prod(np.floor(span / h) + 1.0))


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
        self.dirs = np.ascontiguousarray(dirs, dtype=np.float64)
        self.r_sc = float(r_sc)
        self.n = int(n)
        q = len(self.dirs)
        self.in_shape = np.zeros((n, q), dtype=bool)
        self._in_shape_at = np.full((n, 3), np.nan)
        self.frontier = np.zeros((n, q), dtype=bool)
        # Per point, a sensing AR that covered it at the last update (-1: none).
        self._witness = np.full((n, q), -1, dtype=np.int32)
        self._stable = np.zeros(n, dtype=bool)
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
        key = (s_idx.tobytes(), pos[s_idx].tobytes())
        if key == self._key:
            return False
        self.recompute(pos, sensing, s_idx, shape)
        self._key = key
        return True

    def recompute(self, pos: np.ndarray, sensing: np.ndarray, s_idx: np.ndarray,
                  shape: Shape) -> None:
        """:meth:`update` for a caller that knows the sensing ARs or their positions changed.

        ``s_idx`` (s,) int: ``sensing.nonzero()[0]``. Skips the comparison
        with the last update's state (the next :meth:`update` then recomputes).
        """
        form = shape.compiled_form()
        parts = _pool.parts() if len(s_idx) >= SPLIT_MIN else 1
        if form is not None and parts == 1:
            # A primitive: the whole update, and its statistics, in one compiled call.
            holders = np.empty(self.n, dtype=bool)
            # (frontier_update reads neither ``stale`` nor the holders before the step.)
            stats = _k.frontier_update(pos, s_idx, self._state(form, sensing, False, _NO_HOLDERS),
                                       holders)
            self.commit(s_idx, holders, *stats)
            return
        # Step by step (the same kernels and results): a mesh shape, or a swarm so large
        # that its rows are worth computing in parts at once.
        self._key = None
        self._rows = s_idx
        self.version += 1
        reach = self._reach
        rows, stale, fresh = _k.frontier_affected(pos, sensing, self._on, self._at,
                                                  self._in_shape_at, s_idx, reach, _FULL_FRACTION,
                                                  self._valid, self.frontier, self._stable)
        self._valid = True
        if len(rows) == 0:
            return
        if _any(stale, axis=0):
            srows = rows[stale]
            if form is not None:
                inside = _k.sense_in_shape(pos, srows, self.dirs, self.r_sc, *form)
            else:
                inside = shape.contains_sense_points(pos, srows, self.dirs, self.r_sc)
            self.in_shape[srows] = inside
            self._in_shape_at[srows] = pos[srows]
        # Each part writes the rows of its own ARs only.
        parts = parts if len(rows) >= SPLIT_ROWS else 1
        _pool.run(_k.frontier_rows, [
            (pos, s_idx, rows[c], self.dirs, self.in_shape, self.r_sc, COVER_TOL, self.frontier,
             self._witness, fresh[c], self._stable) for c in _pool.chunks(len(rows), parts)])

    @property
    def _reach(self) -> float:
        return (2.0 * self.r_sc * (1.0 + COVER_TOL)) ** 2 * (1.0 + 1e-12)

    def record(self, form: tuple, sensing_now: np.ndarray, stale: bool) -> tuple:
        """The fused step's frontier state for the primitive ``form``, the sensing set
        ``sensing_now`` (n,) bool and whether everything is ``stale``: the fields of a
        :class:`~swarm_env.kernels.records.FrontierState`, in order (the kernel names them)."""
        return self._state(form, sensing_now, stale, self.holder_idx)

    def _state(self, form: tuple, sensing_now: np.ndarray, stale: bool,
               holder_idx: np.ndarray) -> tuple:
        return (sensing_now, stale, self._on, self._at, self._in_shape_at, self._reach,
                _FULL_FRACTION, self._valid, self.frontier, self._stable, self.dirs, self.r_sc,
                COVER_TOL, self.in_shape, self._witness, *form, holder_idx)

    def commit(self, s_idx: np.ndarray, holders: np.ndarray, n_front: int, n_shape: int,
               holder_idx: np.ndarray) -> None:
        """Take the results of :func:`~swarm_env._kernels.frontier_update` over ``s_idx``."""
        self._key = None
        self._rows = s_idx
        self.version += 1
        self._valid = True
        self._set_stats(holders, n_front, n_shape, holder_idx)

    def _stats(self) -> None:
        if self._stats_version != self.version:
            holders = np.empty(self.n, dtype=bool)
            self._set_stats(holders, *_k.frontier_stats(self.frontier, self.in_shape, self._rows,
                                                        holders))

    def _set_stats(self, holders: np.ndarray, n_front: int, n_shape: int, idx: np.ndarray) -> None:
        holders.setflags(write=False)
        self._holders = holders
        idx.setflags(write=False)
        self._holder_idx = idx
        self._n_frontier = int(n_front)
        self._n_shape_pts = int(n_shape)
        self._stats_version = self.version

    @property
    def holders(self) -> np.ndarray:
        """(n,) bool: ARs holding at least one frontierPt (read-only)."""
        self._stats()
        return self._holders

    @property
    def holder_idx(self) -> np.ndarray:
        """(h,) int64: slots of the ARs holding a frontierPt, increasing (read-only)."""
        self._stats()
        return self._holder_idx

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

    Estimated on a fixed scrambled-Sobol sample of interior points (stored
    sorted by grid cell, so :attr:`samples` is in that order). Each sensing AR
    keeps a bitset of the samples in its ball, computed (through a uniform
    grid over the samples, one compiled loop per ball) when it switches its
    sensor on or moves while sensing; the coverage is the size of the union
    of the sensing ARs' bitsets. A sensor switched off costs nothing, and a
    deployed AR that switches off and on again in place reuses its bitset.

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
        try:
            samples = sample_interior(shape, n_samples, rng)
        except ValueError as exc:  # (named by the config key it comes from)
            raise ValueError(f"shape: {exc}") from None
        self.samples = np.ascontiguousarray(samples, dtype=np.float64)
        self._r2 = (self.r_sc * (1 + COVER_TOL)) ** 2
        self._grid()
        self._record: tuple | None = None
        words = (len(self.samples) + 63) // 64
        self._bits = np.zeros((n_slots, words), dtype=np.uint64)
        self._bits_at = np.full((n_slots, 3), np.nan)  # where each bitset was computed
        self._union = np.zeros(words, dtype=np.uint64)
        self._members = np.zeros(0, dtype=np.intp)
        self._key: tuple | None = None
        self._n_covered = 0

    def _grid(self) -> None:
        # Cells holding about 16 samples each (at least r_sc / 8, at most r_sc,
        # at most 128 per axis): fewer and the per-column overhead of a ball's
        # walk dominates, more and the ball's boundary cells hold many
        # samples outside it.
        pts = self.samples
        lo = pts.min(axis=0) if len(pts) else np.zeros(3)
        span = (pts.max(axis=0) - lo) if len(pts) else np.zeros(3)
        h = _cell_size(span, len(pts), self.r_sc)
        dims = np.maximum(np.floor(span / h).astype(np.int64) + 1, 1)
        cell = np.minimum(np.floor((pts - lo) / h).astype(np.int64), dims - 1)
        flat = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
        # Samples stored cell by cell: a ball's candidates are then contiguous runs.
        order = np.argsort(flat, kind="stable")
        self.samples = np.ascontiguousarray(pts[order])
        # Coordinate arrays: the kernel's loop over a cell run reads them in order.
        self._soa = tuple(np.ascontiguousarray(self.samples[:, c]) for c in range(3))
        flat = flat[order]
        start = np.zeros(int(np.prod(dims)) + 1, dtype=np.int64)
        np.cumsum(np.bincount(flat, minlength=int(np.prod(dims))), out=start[1:])
        self._cell_start = start
        self._lo, self._h, self._dims = lo.astype(np.float64), float(h), dims

    def update(self, pos: np.ndarray, sensing: np.ndarray) -> float:
        """Coverage fraction for the ARs with ``sensing`` (n,) bool at ``pos`` (n, 3)."""
        s_idx = sensing.nonzero()[0]
        key = (s_idx.tobytes(), pos[s_idx].tobytes())
        if key == self._key:
            return self.fraction
        self.recompute(pos, s_idx)
        self._key = key
        return self.fraction

    def recompute(self, pos: np.ndarray, s_idx: np.ndarray) -> float:
        """:meth:`update` for a caller that knows the sensing ARs ``s_idx`` (s,) int or
        their positions changed (the next :meth:`update` then recomputes)."""
        n_covered = _k.coverage_update(np.ascontiguousarray(pos, dtype=np.float64),
                                       s_idx.astype(np.int64), self.record())
        self.commit(s_idx, n_covered)
        return self.fraction

    def record(self) -> tuple:
        """:func:`~swarm_env._kernels.coverage_update`'s state: the fields of a
        :class:`~swarm_env.kernels.records.CoverageState`, in order. Built once: the
        kernel updates these arrays in place, and only a new tracker has others."""
        if self._record is None:
            self._record = tuple(CoverageState(self._bits_at, self._r2, *self._soa,
                                               self._cell_start, self._lo, self._h, self._dims,
                                               self._bits, self._union))
        return self._record

    def commit(self, s_idx: np.ndarray, n_covered: int) -> None:
        """Take the count of :func:`~swarm_env._kernels.coverage_update` over ``s_idx``."""
        self._key = None
        self._members = s_idx
        self._n_covered = int(n_covered)

    @property
    def covered(self) -> np.ndarray:
        """(n_samples,) bool: samples inside at least one sensing ball."""
        bits = np.unpackbits(self._union.astype("<u8").view(np.uint8), bitorder="little")
        return bits[:len(self.samples)].astype(bool)

    @property
    def count(self) -> np.ndarray:
        """(n_samples,) int: how many sensing balls hold each sample."""
        rows = self._bits[self._members].astype("<u8").view(np.uint8)
        bits = np.unpackbits(rows, axis=1, bitorder="little")[:, :len(self.samples)]
        return bits.sum(axis=0, dtype=np.int32)

    def unique_fraction(self) -> np.ndarray:
        """(n_slots,) float: the fraction of the sample inside slot i's ball and no other.

        ``G(z) - G(z without i)`` for the coverage G (Wolpert and Tumer's
        difference reward): zero for ARs that do not sense.
        """
        counts = np.empty(self._bits.shape[0], np.int64)
        _k.unique_counts(self._bits, self._members.astype(np.int64), counts)
        return counts / max(len(self.samples), 1)

    @property
    def fraction(self) -> float:
        return self._n_covered / len(self.samples)

    @property
    def stderr(self) -> float:
        """Binomial standard error of :attr:`fraction` (conservative for Sobol points)."""
        p = self.fraction
        return math.sqrt(p * (1.0 - p) / len(self.samples))
