"""Voronoi (Lloyd) coverage control restricted to the shape (Cortés et al. 2004, ref. [10]).

Cortés, Martínez, Karatas and Bullo drive every sensor to the centroid of its
Voronoi cell, a gradient descent of the locational cost
``H = sum_i integral over V_i of f(|q - p_i|) dq``. Their follow-up with
limited-range interactions uses the cell clipped to the ball of radius r, which
an AR can build from the ARs within 2 r -- exactly its closeARs (A1). We use
that r-limited cell, further restricted to the shape, with r = r_sc:

    V_i = { q in shape : |q - p_i| <= r_sc, |q - p_i| <= |q - p_j| for every closeAR j }

and ``f(d) = min(d^2, r_sc^2)``, so points nobody covers cost ``r_sc^2``
(:func:`locational_cost`). The centroid of ``V_i`` is a quadrature over a fixed
scrambled-Sobol set of ``n_samples`` points of the AR's ball (the same points
every step, so the controller is deterministic): a point is kept when it is
inside the shape and closer to the AR than to any closeAR. Voronoi cells use
the ``k_close`` nearest closeARs the env reports; with more ARs than that
within 2 r_sc the cell is a slight over-estimate.

What an AR knows, and from which assumption
-------------------------------------------
* Relative positions, ids and neighbour flags of its closeARs (A1) and its
  parent in the spanning tree T (``parents_rel``, ``parents_id``; Section 4.1).
* Shape membership of points of its ball: as for :mod:`baselines.gas`, an AR
  connected to the leader is localised by chaining relative vectors down T
  (Theorem 2's deduction, every step) and tests points against the shape the
  leader sent it (Section 3.1). An AR cut off from the leader holds still.
* ``env.config``: r_sc, dt, process-noise strength N (to size the margin).

Connectivity constraint
-----------------------
Every moving AR keeps every edge of a minimum spanning tree (MST) of the
current network -- to each of its MST neighbours -- shorter than
``r_safe = r_sc - margin`` after the move, assuming the other end may move a
full step ``S_j dt`` too: its next position must lie in the ball of radius
``r_safe - S_j dt`` around each MST neighbour ``j`` (and within ``S_i dt`` of
itself); the point is found by alternating projections onto those balls. If
all edges of a spanning tree survive a step the network stays connected, and
the next step's MST spans it again. The MST (weights: measured link lengths;
computable distributedly, Gallager-Humblet-Spira) is the spanning tree with
the shortest longest edge, so it constrains the least. The BFS tree T would
not do: in a dense swarm it is a star around the leader, and holding its edges
would pin every AR within ``r_safe`` of the leader. The default ``margin`` is
5 standard deviations of the process noise on an edge with two moving ends
(``5 sqrt(2) N``), plus 1 m.

Motion and the sensor
---------------------
A deployed AR holds station (env rule), so an AR moves with its sensor off
towards its centroid, at most ``S_i dt`` per step, and switches it on once the
centroid is within ``tol_on`` or once the connectivity constraint leaves it a
step shorter than ``min_progress S_i dt`` (a constrained equilibrium: moving
would only feed it process noise); a sensing AR whose centroid moved further
than ``tol_off`` away and that could step at least ``wake_progress S_i dt``
switches off and moves again. An AR whose clipped cell is empty (its ball misses the shape) moves
towards its parent in T, i.e. towards the leader's part of the swarm.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from swarm_env.schema import CLOSE_FLAG, PARENT, SELF

from ..policies.base import Policy, make_actions, stack_observations
from ._common import agent_slots, check_number, localise, project_to_balls, unit_ball_samples

__all__ = ["LloydPolicy", "locational_cost", "voronoi_centroids"]


def locational_cost(points: np.ndarray, positions: np.ndarray, r: float) -> float:
    """Mean r-limited locational cost over sample points of the shape.

    Parameters
    ----------
    points : (m, 3) float
        Quasi-random sample of the shape's interior.
    positions : (n, 3) float
        AR positions (every AR is a generator).
    r : float
        Sensing range; the cost of a point is ``min(d^2, r^2)`` with ``d`` the
        distance to the nearest AR.

    Returns
    -------
    cost : float
        ``H / volume`` in m^2.
    """
    d, _ = cKDTree(np.asarray(positions, dtype=np.float64)).query(np.asarray(points, dtype=np.float64))
    return float(np.mean(np.minimum(d * d, r * r)))


def voronoi_centroids(offsets: np.ndarray, close_rel: np.ndarray, close_mask: np.ndarray,
                      in_shape: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centroids of the r-limited Voronoi cells clipped to the shape.

    Parameters
    ----------
    offsets : (m, 3) float
        Quadrature points of the ball of radius r around an AR, relative to it.
    close_rel : (n, k, 3) float
        Relative positions of each AR's closeARs.
    close_mask : (n, k) float or bool
    in_shape : (n, m) bool
        Whether AR i's quadrature point ``p_i + offsets[s]`` is in the shape.

    Returns
    -------
    centroid : (n, 3) float
        Centroid of the cell relative to the AR (zeros for an empty cell).
    count : (n,) int
        Quadrature points in the cell.
    """
    # float32 halves the memory traffic of the (n, k, m) test; the cell is a
    # quadrature anyway.
    rel = np.asarray(close_rel, dtype=np.float32)
    offsets32 = np.asarray(offsets, dtype=np.float32)
    mask = np.asarray(close_mask) > 0.5
    # q is nearer to the AR than to closeAR j iff q . rel_j <= |rel_j|^2 / 2;
    # padding gets an infinite bound. matmul (BLAS) is much faster than einsum here.
    half_sq = np.where(mask, 0.5 * np.einsum("nkc,nkc->nk", rel, rel), np.inf).astype(np.float32)
    # Layout (n, k, m): the max over k then runs over contiguous rows of m.
    proj = np.matmul(rel, offsets32.T)
    proj -= half_sq[:, :, None]
    cell = (proj.max(axis=1) <= 0.0) & in_shape
    count = cell.sum(axis=1)
    total = cell.astype(np.float64) @ np.asarray(offsets, dtype=np.float64)
    centroid = np.where(count[:, None] > 0, total / np.maximum(count, 1)[:, None], 0.0)
    return centroid, count


class LloydPolicy(Policy):
    """Move every AR to the centroid of its shape-clipped, r_sc-limited Voronoi cell.

    Parameters
    ----------
    n_samples : int
        Quadrature points per AR ball, >= 16.
    margin : float, optional
        Connectivity margin in metres: tree edges stay shorter than
        ``r_sc - margin``; in [0, r_sc). Default ``5 sqrt(2) N + 1``.
    tol_on : float, optional
        Centroid distance (metres) below which an AR settles and senses; > 0.
        Default ``max(2 N, 0.05 r_sc)``.
    tol_off : float, optional
        Centroid distance above which a sensing AR moves again; >= tol_on.
        Default ``3 tol_on``.
    min_progress : float
        An AR whose constrained step towards its centroid is shorter than this
        fraction of ``S_i dt`` has reached a constrained equilibrium and
        settles; in [0, 1].
    wake_progress : float
        A sensing AR moves again only if it could step at least this fraction
        of ``S_i dt`` (and its centroid is beyond ``tol_off``); in
        [min_progress, 1].
    sample_seed : int
        Seed of the fixed quadrature set.
    """

    name = "lloyd"

    def __init__(self, n_samples: int = 1024, margin: float | None = None,
                 tol_on: float | None = None, tol_off: float | None = None, min_progress: float = 0.25,
                 wake_progress: float = 0.5, sample_seed: int = 0):
        self.n_samples = check_number("n_samples", n_samples, 16, integer=True)
        self.margin = None if margin is None else check_number("margin", margin, 0.0)
        self.tol_on = None if tol_on is None else check_number("tol_on", tol_on, 0.0, lo_strict=True)
        self.tol_off = None if tol_off is None else check_number("tol_off", tol_off, 0.0, lo_strict=True)
        if self.tol_on is not None and self.tol_off is not None and self.tol_off < self.tol_on:
            raise ValueError(f"tol_off={self.tol_off!r} is invalid: allowed >= tol_on ({self.tol_on:g})")
        self.min_progress = check_number("min_progress", min_progress, 0.0, 1.0)
        self.wake_progress = check_number("wake_progress", wake_progress, self.min_progress, 1.0)
        self.sample_seed = check_number("sample_seed", sample_seed, 0, integer=True)

    def reset(self, env: Any, seed: int | None = None) -> None:
        super().reset(env, seed)
        cfg = env.config
        self.r = cfg.r_sc
        self.dt = cfg.dt
        margin = 5.0 * np.sqrt(2.0) * cfg.noise + 1.0 if self.margin is None else self.margin
        if not 0.0 <= margin < self.r:
            raise ValueError(f"margin={margin!r} is invalid: allowed >= 0 and < r_sc ({self.r:g})")
        self.r_safe = self.r - margin
        self.on = max(2.0 * cfg.noise, 0.05 * self.r) if self.tol_on is None else self.tol_on
        self.off = 3.0 * self.on if self.tol_off is None else max(self.tol_off, self.on)
        self.offsets = self.r * unit_ball_samples(self.n_samples, self.sample_seed)
        self._last_key: tuple | None = None
        self._last_action: tuple[np.ndarray, np.ndarray] = (np.zeros((0, 3)), np.zeros(0))

    def centroids(self, stacked: Mapping[str, np.ndarray], pos: np.ndarray,
                  localised: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cell centroids (relative, (n, 3)) and quadrature counts ((n,)) of the localised ARs."""
        n = len(pos)
        centroid = np.zeros((n, 3))
        count = np.zeros(n, dtype=np.int64)
        rows = np.flatnonzero(localised)
        if len(rows):
            pts = pos[rows, None, :] + self.offsets[None, :, :]
            in_shape = self.env.shape.contains(pts.reshape(-1, 3)).reshape(len(rows), -1)
            c, k = voronoi_centroids(self.offsets, stacked["close_rel"][rows],
                                     stacked["close_mask"][rows], in_shape)
            centroid[rows] = c
            count[rows] = k
        return centroid, count

    def act(self, observations: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
        agents, st = stack_observations(observations)
        n = len(agents)
        if n == 0:
            return {}
        # The controller is a deterministic function of the observation: once
        # every AR has settled nothing changes, so skip the quadrature.
        key = (tuple(agents), st["close_rel"].tobytes(), st["self"].tobytes(), st["global_pos"].tobytes())
        if key == self._last_key:
            return make_actions(agents, *self._last_action)
        slots = agent_slots(agents)
        pos, localised = localise(st, slots)
        sensing = st["self"][:, SELF.sensing] > 0.5
        step_len = st["self"][:, SELF.max_speed].astype(np.float64) * self.dt

        centroid, count = self.centroids(st, pos, localised)
        # Empty cell: head back along T towards the leader.
        has_parent = st["parents_id"][:, PARENT.leader] >= 0
        empty = localised & (count == 0)
        centroid[empty & has_parent] = st["parents_rel"][empty & has_parent, PARENT.leader]
        gap = np.linalg.norm(centroid, axis=1)

        # The step the connectivity constraint lets each AR take towards its centroid.
        want = localised & (gap > 1e-9)
        step = centroid * np.minimum(1.0, step_len / np.maximum(gap, 1e-12))[:, None]
        new = self._constrain(st, slots, pos, step_len, pos + step, want)
        progress = np.linalg.norm(new - pos, axis=1)
        # Settled: at the centroid, or at a constrained equilibrium (its MST
        # links stop it); moving on would only feed it process noise.
        stuck = progress < self.min_progress * step_len
        converged = localised & ((gap < self.on) | stuck) & ~empty
        settle = ~sensing & converged
        wake = sensing & localised & (((gap > self.off) & (progress >= self.wake_progress * step_len))
                                      | empty)
        moving = want & ((~sensing & ~converged) | wake)
        sensor = np.zeros(n)
        sensor[settle] = 1.0
        sensor[wake] = -1.0

        velocity = np.zeros((n, 3))
        velocity[moving] = (new - pos)[moving] / np.maximum(step_len[moving], 1e-12)[:, None]
        norm = np.linalg.norm(velocity, axis=1, keepdims=True)
        velocity = np.where(norm > 1.0, velocity / np.maximum(norm, 1e-12), velocity)
        self._last_key, self._last_action = key, (velocity, sensor)
        return make_actions(agents, velocity, sensor)

    def _constrain(self, st: Mapping[str, np.ndarray], slots: np.ndarray, pos: np.ndarray,
                   step_len: np.ndarray, desired: np.ndarray, moving: np.ndarray) -> np.ndarray:
        """Project desired positions so that every edge of the minimum spanning tree survives."""
        n = len(slots)
        nbr = spanning_tree_neighbours(st, slots)
        valid = nbr >= 0
        safe = np.where(valid, nbr, 0)
        centres = np.concatenate([pos[safe], pos[:, None, :]], axis=1)
        radii = np.concatenate([self.r_safe - step_len[safe], step_len[:, None]], axis=1)
        ok = np.concatenate([valid, np.ones((n, 1), dtype=bool)], axis=1)
        rows = np.flatnonzero(moving)
        out = pos.copy()
        out[rows] = project_to_balls(desired[rows], centres[rows], radii[rows], ok[rows])
        return out


def spanning_tree_neighbours(stacked: Mapping[str, np.ndarray], slots: np.ndarray) -> np.ndarray:
    """Neighbours of each AR in a minimum spanning tree of the observed network.

    Edges are the neighbour links each AR sees (closeARs flagged neighbour,
    weighted by their measured length) plus its link to its BFS parent (always
    observed, so the graph spans what T spans). The minimum spanning tree is
    the one with the shortest longest edge, i.e. the least restrictive tree to
    preserve; a distributed MST (Gallager, Humblet and Spira 1983) computes it
    from the same one-hop measurements.

    Returns
    -------
    nbr : (n, e) int
        Row indices of each row's tree neighbours, -1 padding.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import minimum_spanning_tree

    n = len(slots)
    row_of = np.full(int(slots.max()) + 1, -1, dtype=np.intp)
    row_of[slots] = np.arange(n)
    cid = np.rint(stacked["close_id"]).astype(np.intp)
    link = ((stacked["close_mask"] > 0.5) & (stacked["close_flags"][:, :, CLOSE_FLAG.neighbor] > 0.5)
            & (cid >= 0))
    link &= cid < len(row_of)
    r_idx, k_idx = np.nonzero(link)
    a = r_idx
    b = row_of[cid[r_idx, k_idx]]
    w = np.linalg.norm(stacked["close_rel"][r_idx, k_idx].astype(np.float64), axis=1)
    pid = np.rint(stacked["parents_id"][:, PARENT.leader]).astype(np.intp)
    has = (pid >= 0) & (pid < len(row_of))
    pa = np.flatnonzero(has)
    pb = row_of[pid[pa]]
    pw = np.linalg.norm(stacked["parents_rel"][pa, PARENT.leader].astype(np.float64), axis=1)
    a = np.concatenate([a, pa])
    b = np.concatenate([b, pb])
    w = np.concatenate([w, pw])
    good = b >= 0
    a, b, w = a[good], b[good], w[good]
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    keep = lo != hi
    # Zero weights would read as missing edges: coincident ARs get a tiny one.
    g = coo_matrix((w[keep] + 1e-6, (lo[keep], hi[keep])), shape=(n, n)).tocsr()
    g.sum_duplicates()
    mst = minimum_spanning_tree(g).tocoo()
    ea = np.concatenate([mst.row, mst.col])
    eb = np.concatenate([mst.col, mst.row])
    if len(ea) == 0:
        return np.full((n, 1), -1, dtype=np.intp)
    order = np.argsort(ea, kind="stable")
    ea, eb = ea[order], eb[order]
    start = np.searchsorted(ea, ea, side="left")
    rank = np.arange(len(ea)) - start
    nbr = np.full((n, int(rank.max()) + 1), -1, dtype=np.intp)
    nbr[ea, rank] = eb
    return nbr
