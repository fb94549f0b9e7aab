"""The records the fused step's kernels take and return: one per concern, fields by name.

Each is a ``typing.NamedTuple``: inside the kernels a record's fields are read
by name (``px.close_idx``, ``res.prox.csr_changed``), and a kernel takes a
handful of records instead of dozens of positional arrays. Across the
Python/numba boundary each travels as the plain tuple of its fields, in the
order declared here: numba unboxes a plain tuple in half the time of a named
one, and boxing a named tuple runs its class in Python, which a pending
Ctrl-C can interrupt mid-boxing. The Python side builds the tuples where the
state lives (``Proximity.dense_record``, ``FrontierMap.record``,
``CoverageTracker.record``, ``SwarmCore._advance_fused``).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

__all__ = ["Moves", "ProximityState", "FrontierState", "CoverageState", "BfsState", "RowsOut",
           "CloseInputs", "ProximityResult", "FrontierResult", "BfsResult", "StepResult",
           "GridCells", "GridLists", "GridRows"]


class Moves(NamedTuple):
    """The moves of Eq. (10) and the sensor switches of one step (:func:`apply_moves`, :func:`sensors_on`)."""

    pos: np.ndarray          # (n, 3) float: positions before the step (copied, not edited)
    shaken: np.ndarray       # (s,) int: ARs that move or are shaken by station noise
    v: np.ndarray            # (n, 3) float: the clipped velocities
    dt: float
    draws: np.ndarray        # (s, 3) float: the standard normal draws of the shaken ARs
    noise: float
    path_length: np.ndarray  # (n,) float, updated in place
    moved: np.ndarray        # (n,) bool, updated in place
    maneuver: np.ndarray     # (n,) bool: ARs that maneuver this step
    sensing: np.ndarray      # (n,) bool, updated in place
    cmd: np.ndarray          # (n,) float: sensor commands (+1 on, -1 off)
    alive: np.ndarray        # (n,) bool


class ProximityState(NamedTuple):
    """What :func:`proximity_dense` compares against and updates (``Proximity``'s arrays)."""

    p_pos: np.ndarray        # (n, 3) float: positions of the last update
    p_alive: np.ndarray      # (n,) bool: alive set of the last update
    k: int                   # closeARs kept per AR
    t_close: float
    t_nb: float
    t_edge: float
    hint: np.ndarray         # (n, k) int: the previous raw closeAR lists
    d2: np.ndarray           # (n, k) float: scratch
    buf: np.ndarray          # int32 scratch for the CSR indices
    close_idx: np.ndarray    # (n, k) int
    close_valid: np.ndarray  # (n, k) bool
    close_nb: np.ndarray     # (n, k) bool
    indptr: np.ndarray       # (n + 1,) int32: the neighbour graph of the last update
    indices: np.ndarray      # int32


class ProximityResult(NamedTuple):
    """:func:`proximity_dense`'s results."""

    changed: np.ndarray
    idx: np.ndarray
    near: np.ndarray
    valid: np.ndarray
    indptr: np.ndarray
    indices: np.ndarray
    close_changed: bool
    csr_changed: bool
    buf: np.ndarray


class GridCells(NamedTuple):
    """The alive ARs sorted by grid cell (:func:`grid_layout`'s results but ``hashed`` and ``where``)."""

    dims: np.ndarray         # (3,) int: cells per axis
    start: np.ndarray        # (cells + 1,) int: cell f's sorted ARs are start[f] .. start[f + 1] - 1
    sx: np.ndarray           # (m,) float: their coordinates, sorted
    sy: np.ndarray
    sz: np.ndarray
    sj: np.ndarray           # (m,) int: their slots


class GridLists(NamedTuple):
    """The closeAR lists :func:`grid_search` writes, and what it keeps in them."""

    hint: np.ndarray         # (n, k) int: the previous lists (first guesses)
    k: int                   # closeARs kept per AR
    t_close: float           # squared-distance bounds (see proximity_all)
    t_nb: float
    t_edge: float
    close_idx: np.ndarray    # (n, k) int, out: cleared to -1 beforehand (grid_begin)
    close_d2: np.ndarray     # (n, k) float, out: cleared to inf
    close_nb: np.ndarray     # (n, k) bool, out: cleared to False


class GridRows(NamedTuple):
    """:func:`grid_search`'s neighbour rows, unsorted: sorted AR q's are
    ``raw[raw_start[q]:raw_end[q]]``."""

    raw: np.ndarray          # int32 scratch (replaced by a larger copy when too small)
    raw_start: np.ndarray    # (m,) int, out
    raw_end: np.ndarray      # (m,) int, out


class FrontierState(NamedTuple):
    """The frontierPt bookkeeping of :func:`frontier_update` (``FrontierMap``'s arrays)."""

    sensing_now: np.ndarray  # (n,) bool: alive and sensing, updated in place
    stale: bool              # recompute whatever changed
    on: np.ndarray
    at: np.ndarray
    in_shape_at: np.ndarray
    reach: float
    full_fraction: float
    valid: bool
    frontier: np.ndarray     # (n, Q) bool, updated in place
    stable: np.ndarray
    dirs: np.ndarray         # (Q, 3) float
    r: float
    tol: float
    in_shape: np.ndarray     # (n, Q) bool
    witness: np.ndarray
    kind: int                # the primitive shape's kind and parameters (Shape.compiled_form)
    pa: Any
    pb: Any
    holder_idx: np.ndarray   # (h,) int: the frontierPt holders before the step


class FrontierResult(NamedTuple):
    """The sensing set and, if recomputed, the frontier and coverage of the step."""

    s_idx: np.ndarray
    recomputed: bool
    n_front: int
    n_shape: int
    holder_idx: np.ndarray
    holders: np.ndarray
    n_covered: int


class CoverageState(NamedTuple):
    """The ball bitsets of :func:`coverage_update` (``CoverageTracker``'s arrays)."""

    bits_at: np.ndarray
    r2: float
    sx: np.ndarray
    sy: np.ndarray
    sz: np.ndarray
    cell_start: np.ndarray
    lo: np.ndarray
    h: float
    dims: np.ndarray
    bits: np.ndarray
    union: np.ndarray


class BfsState(NamedTuple):
    """Both BFS trees before the step, and whether each must run whatever changed."""

    leader_src: np.ndarray   # (1,) int: the leader's slot
    hops_l: np.ndarray
    parent_l: np.ndarray
    need_l: bool
    hops_f: np.ndarray
    parent_f: np.ndarray
    need_f: bool


class BfsResult(NamedTuple):
    """Both BFS trees after the step (the inputs where a search did not run)."""

    ran_l: bool
    hops_l: np.ndarray
    parent_l: np.ndarray
    diff_l: bool
    reached: int
    ran_f: bool
    hops_f: np.ndarray
    parent_f: np.ndarray
    root_f: np.ndarray
    diff_f: bool


class RowsOut(NamedTuple):
    """Where :func:`slots_block` writes one swarm's observation rows, and what it needs."""

    write: bool              # False: no rows (the ParallelEnv builds its own)
    alive_idx: np.ndarray
    max_speed: np.ndarray
    offsets: np.ndarray
    message: float
    missed: np.ndarray
    out: np.ndarray
    own: np.ndarray
    fmask: np.ndarray
    bcast: np.ndarray
    gpos: np.ndarray
    alive_out: np.ndarray


class CloseInputs(NamedTuple):
    """What :func:`close_block` reads of one swarm to write its close and self blocks."""

    close_idx: np.ndarray        # (n, k) int: closeARs per slot, -1 padding
    close_valid: np.ndarray      # (n, k) bool: a real closeAR in line of sight
    nbr: np.ndarray              # (n, k) bool: closeAR is a neighbour
    pos: np.ndarray              # (n, 3) float64
    hops_leader: np.ndarray      # (n,) int: BFS hops, -1 unreachable
    hops_frontier: np.ndarray    # (n,) int
    sensing: np.ndarray          # (n,) bool
    parent_leader: np.ndarray    # (n,) int: BFS parents, -1 none
    parent_frontier: np.ndarray  # (n,) int
    leader: int                  # the leader's slot
    max_speed: np.ndarray        # (n,) float64
    offsets: np.ndarray          # (8,) int64: start of each close key in a row


class StepResult(NamedTuple):
    """What the fused step returns."""

    pos: np.ndarray
    prox: ProximityResult
    front: FrontierResult
    bfs: BfsResult
