"""Episode metrics as pure functions on numpy arrays (issue 3, section 2).

Everything here works on plain arrays — sample points, ball centres, per-step
series recorded by :class:`swarm_env.wrappers.MetricsRecorder` — and knows
nothing of Gymnasium or PettingZoo, so the same numbers can be recomputed
offline from a saved trajectory and checked against independent computations.

* coverage of a shape by the union of the sensing ARs' balls, estimated on
  fixed interior sample points, with its standard error;
* connectivity over an episode (connected at every step, the smallest
  fraction of alive ARs in the leader's component, steps disconnected);
* completion time: the first time no frontierPt remains *and* coverage
  reaches a target (Theorem 1 needs Q -> infinity; with the paper's finite Q
  a missing frontierPt alone does not prove coverage, so both must hold);
* rendezvous time: the first time Eq. (7) holds for every alive AR;
* path-length statistics.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

__all__ = [
    "COVER_TOL",
    "CoverageEstimate",
    "coverage_fraction",
    "covered_mask",
    "binomial_stderr",
    "connectivity_summary",
    "completion_time",
    "first_true_time",
    "rendezvous_time",
    "max_distance_to_leader",
    "path_lengths",
    "path_length_stats",
]

# Coverage balls are closed, with the same relative tolerance as the env's
# frontier bookkeeping (swarm_env.engine.frontier.COVER_TOL; a test keeps them equal),
# so a point exactly r_sc from a sensing AR counts as covered in both places.
COVER_TOL = 1e-9


class CoverageEstimate(NamedTuple):
    """Covered fraction of the sample points and its binomial standard error."""

    fraction: float
    stderr: float
    n_samples: int


def _points(a: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3), got {np.shape(a)}")
    return arr


def _series(a, name: str, dtype=np.float64) -> np.ndarray:
    arr = np.asarray(a, dtype=dtype)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a 1-D per-step series, got shape {arr.shape}")
    return arr


def covered_mask(samples: np.ndarray, centers: np.ndarray, r: float) -> np.ndarray:
    """Which sample points lie in the union of closed balls of radius ``r``.

    Parameters
    ----------
    samples : (n, 3) float
        Points inside the shape.
    centers : (m, 3) float
        Ball centres (the sensing ARs).
    r : float
        Ball radius (r_sc), > 0.

    Returns
    -------
    covered : (n,) bool
    """
    samples = _points(samples, "samples")
    centers = _points(centers, "centers")
    if not (np.isfinite(r) and r > 0):
        raise ValueError(f"r={r!r} is invalid: allowed a finite number > 0")
    if len(centers) == 0 or len(samples) == 0:
        return np.zeros(len(samples), dtype=bool)
    # Nearest centre within r decides it: one kd-tree query, O(n log m).
    d, _ = cKDTree(centers).query(samples, k=1, distance_upper_bound=r * (1 + COVER_TOL))
    return np.isfinite(d)


def binomial_stderr(fraction: float, n: int) -> float:
    """Standard error ``sqrt(p (1 - p) / n)`` of a fraction estimated on ``n`` points.

    For quasi-random (Sobol) samples the true error is smaller: this is a
    conservative bound, exact for independent uniform samples.
    """
    if n < 1:
        raise ValueError(f"n={n!r} is invalid: allowed an integer >= 1")
    p = float(fraction)
    return float(np.sqrt(max(p * (1.0 - p), 0.0) / n))


def coverage_fraction(samples: np.ndarray, centers: np.ndarray, r: float) -> CoverageEstimate:
    """Fraction of the shape's volume covered by the union of balls.

    The shape is represented by ``samples``, points spread uniformly (ideally
    quasi-randomly) over its interior; the covered fraction of the samples
    estimates the covered fraction of the volume.

    Parameters
    ----------
    samples : (n, 3) float
        Interior sample points, n >= 1.
    centers : (m, 3) float
        Ball centres (m may be 0).
    r : float
        Ball radius.

    Returns
    -------
    CoverageEstimate
        ``fraction`` in [0, 1], its ``stderr`` and ``n_samples``.
    """
    mask = covered_mask(samples, centers, r)
    n = len(mask)
    if n == 0:
        raise ValueError("samples must hold at least one point")
    frac = float(mask.mean())
    return CoverageEstimate(frac, binomial_stderr(frac, n), n)


def connectivity_summary(connected: Sequence[bool] | np.ndarray,
                         connected_fraction: Sequence[float] | np.ndarray | None = None) -> dict:
    """Summarise a per-step connectivity series.

    Parameters
    ----------
    connected : (T,) bool
        Whether the alive ARs formed one network at each recorded step.
    connected_fraction : (T,) float, optional
        Fraction of alive ARs in the leader's component at each step; when
        omitted it is 1 where connected and unknown (NaN) elsewhere.

    Returns
    -------
    dict
        ``connected_all_steps`` (bool), ``min_connected_fraction`` (float, NaN
        for an empty series), ``steps_disconnected`` (int) and
        ``first_disconnected_step`` (index into the series, or None).
    """
    conn = _series(connected, "connected", dtype=bool)
    if connected_fraction is None:
        frac = np.where(conn, 1.0, np.nan)
    else:
        frac = _series(connected_fraction, "connected_fraction")
        if frac.shape != conn.shape:
            raise ValueError(f"connected_fraction has {len(frac)} steps but connected has {len(conn)}")
    bad = np.flatnonzero(~conn)
    return {
        "connected_all_steps": bool(conn.all()),
        "min_connected_fraction": float(np.nanmin(frac)) if np.any(np.isfinite(frac)) else float("nan"),
        "steps_disconnected": int(len(bad)),
        "first_disconnected_step": int(bad[0]) if len(bad) else None,
    }


def first_true_time(t: Sequence[float] | np.ndarray, condition: Sequence[bool] | np.ndarray,
                    start: int = 0) -> float | None:
    """``t[k]`` of the first ``k >= start`` where ``condition[k]`` holds, else None."""
    t = _series(t, "t")
    cond = _series(condition, "condition", dtype=bool)
    if t.shape != cond.shape:
        raise ValueError(f"t has {len(t)} steps but condition has {len(cond)}")
    hits = np.flatnonzero(cond[start:])
    return float(t[start + hits[0]]) if len(hits) else None


def completion_time(t: Sequence[float] | np.ndarray, n_frontier: Sequence[int] | np.ndarray,
                    coverage: Sequence[float] | np.ndarray, target: float = 0.99,
                    n_shape_pts: Sequence[int] | np.ndarray | None = None,
                    start: int = 0) -> float | None:
    """Simulated time at which the shape first counts as covered.

    Covered means no frontierPt remains (Algorithm 1 stops, line 7) and the
    coverage estimate is at least ``target``. The coverage condition already
    excludes the trivial case of no sensing AR (no frontierPt either); pass
    ``n_shape_pts`` to also require some shapePt, as the env's termination does.

    Parameters
    ----------
    t : (T,) float
        Simulated time of each recorded step, seconds.
    n_frontier : (T,) int
        frontierPts left at each step.
    coverage : (T,) float
        Covered fraction at each step.
    target : float
        Coverage needed, in (0, 1].
    n_shape_pts : (T,) int, optional
        shapePts of the sensing ARs; when given, steps with none never count.
    start : int
        First index to consider (the start of a phase after a world event).

    Returns
    -------
    float or None
        ``t`` of the first covered step, None if never covered.
    """
    if not (0.0 < target <= 1.0):
        raise ValueError(f"target={target!r} is invalid: allowed a number in (0, 1]")
    nf = _series(n_frontier, "n_frontier")
    cov = _series(coverage, "coverage")
    if nf.shape != cov.shape:
        raise ValueError(f"n_frontier has {len(nf)} steps but coverage has {len(cov)}")
    done = (nf == 0) & (cov >= target)
    if n_shape_pts is not None:
        nsp = _series(n_shape_pts, "n_shape_pts")
        if nsp.shape != nf.shape:
            raise ValueError(f"n_shape_pts has {len(nsp)} steps but n_frontier has {len(nf)}")
        done &= nsp > 0
    return first_true_time(t, done, start)


def max_distance_to_leader(pos: np.ndarray, alive: np.ndarray, leader: int = 0) -> float:
    """Largest distance of an alive AR from the leader (the left side of Eq. 7).

    Parameters
    ----------
    pos : (n, 3) float
    alive : (n,) bool
    leader : int
        Slot of the leader.

    Returns
    -------
    float
        0 when the leader is alone, inf when the leader is not alive.
    """
    pos = _points(pos, "pos")
    alive = np.asarray(alive, dtype=bool)
    if not alive[leader]:
        return float("inf")
    d = pos[alive] - pos[leader]
    return float(np.sqrt(np.einsum("ij,ij->i", d, d).max())) if len(d) else 0.0


def rendezvous_time(t: Sequence[float] | np.ndarray, max_dist: Sequence[float] | np.ndarray,
                    eps: float, start: int = 0) -> float | None:
    """First time Eq. (7), ``||u_j - u_1|| < eps`` for every alive AR, holds.

    Parameters
    ----------
    t : (T,) float
    max_dist : (T,) float
        :func:`max_distance_to_leader` at each step.
    eps : float
        epsilon of Eq. (7), > 0.
    start : int
        First index to consider.
    """
    if not (np.isfinite(eps) and eps > 0):
        raise ValueError(f"eps={eps!r} is invalid: allowed a finite number > 0")
    return first_true_time(t, _series(max_dist, "max_dist") < eps, start)


def path_lengths(trajectory: np.ndarray) -> np.ndarray:
    """Distance travelled by each AR along a recorded trajectory.

    Parameters
    ----------
    trajectory : (T, n, 3) float
        Positions at each recorded step.

    Returns
    -------
    length : (n,) float
        Sum of the segment lengths; 0 for a single step.
    """
    traj = np.asarray(trajectory, dtype=np.float64)
    if traj.ndim != 3 or traj.shape[2] != 3:
        raise ValueError(f"trajectory must have shape (T, n, 3), got {traj.shape}")
    if len(traj) < 2:
        return np.zeros(traj.shape[1])
    return np.linalg.norm(np.diff(traj, axis=0), axis=2).sum(axis=0)


def path_length_stats(length: np.ndarray, moved: np.ndarray | None = None) -> dict:
    """Total, maximum and mean path length.

    Parameters
    ----------
    length : (n,) float
        Path length per AR, metres.
    moved : (n,) bool, optional
        ARs that maneuvered; the mean is over these (over all ARs if omitted).

    Returns
    -------
    dict
        ``total_path_m``, ``max_path_m``, ``mean_path_m`` (0 when no AR moved).
    """
    length = _series(length, "length")
    sel = length if moved is None else length[np.asarray(moved, dtype=bool)]
    return {
        "total_path_m": float(length.sum()),
        "max_path_m": float(length.max()) if len(length) else 0.0,
        "mean_path_m": float(sel.mean()) if len(sel) else 0.0,
    }
