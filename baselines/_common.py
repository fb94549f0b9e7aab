"""Helpers shared by the heuristic baselines.

Everything here works from what the ARs observe (stacked over agents with
:func:`policies.stack_observations`) and from the env's *public* parameters;
nothing reads the simulator's hidden state, except :func:`rollout`, which is a
small episode runner for tests and measurements and reads ``env.unwrapped.view`` only to
report metrics.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from swarm_env.schema import PARENT

from ..policies.base import run_episode

__all__ = [
    "agent_slots",
    "localise",
    "check_number",
    "unit_ball_samples",
    "project_to_balls",
    "rollout",
]


def agent_slots(agents: list[str]) -> np.ndarray:
    """(n,) int: slot index of each agent name (``"u_{i+1}"`` -> ``i``)."""
    return np.fromiter((int(a[2:]) - 1 for a in agents), dtype=np.intp, count=len(agents))


def localise(stacked: Mapping[str, np.ndarray], slots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Global positions of the ARs connected to the leader, as Theorem 2 derives them.

    The leader knows its global position (A4). Every other AR adds the vector
    it measures to its parent in the spanning tree T (``parents_rel[:, 0]``,
    A1) to its parent's global position, one hop at a time down the tree: the
    deduction of Theorem 2's proof applied to every AR connected to the leader.
    It needs one message per tree edge (the parent's position), which is the
    same traffic as the distributed BFS of Section 4.1.

    Parameters
    ----------
    stacked : dict of str to (n, ...) float32
        Stacked observations (rows in the order of ``slots``).
    slots : (n,) int
        Slot index of each row.

    Returns
    -------
    pos : (n, 3) float
        Estimated global positions (zeros where unknown).
    ok : (n,) bool
        Whether the AR is localised (connected to the leader).
    """
    n = len(slots)
    pos = np.zeros((n, 3))
    ok = np.zeros(n, dtype=bool)
    if n == 0:
        return pos, ok
    selfv = stacked["self"]
    lead = np.flatnonzero(selfv[:, 3] > 0.5)
    if len(lead) == 0:
        return pos, ok
    pos[lead] = stacked["global_pos"][lead]
    ok[lead] = True
    hops = np.rint(selfv[:, 0]).astype(np.int64)
    row_of = np.full(int(slots.max()) + 1, -1, dtype=np.intp)
    row_of[slots] = np.arange(n)
    parent = np.rint(stacked["parents_id"][:, PARENT.leader]).astype(np.intp)
    rel = stacked["parents_rel"][:, PARENT.leader].astype(np.float64)
    # BFS parents sit exactly one hop closer to the leader: resolve level by level.
    order = np.argsort(hops, kind="stable")
    h_sorted = hops[order]
    levels = np.arange(1, max(int(h_sorted[-1]), 0) + 1)
    starts = np.searchsorted(h_sorted, levels, side="left")
    ends = np.searchsorted(h_sorted, levels, side="right")
    for lo, hi in zip(starts, ends):
        rows = order[lo:hi]
        p = parent[rows]
        valid = (p >= 0) & (p < len(row_of))
        pr = np.where(valid, row_of[np.where(valid, p, 0)], -1)
        good = pr >= 0
        good[good] = ok[pr[good]]
        rows, pr = rows[good], pr[good]
        pos[rows] = pos[pr] - rel[rows]
        ok[rows] = True
    return pos, ok


def check_number(name: str, value: Any, lo: float | None = None, hi: float | None = None,
                 lo_strict: bool = False, hi_strict: bool = False, integer: bool = False) -> float:
    """Validate a scalar parameter; ``ValueError`` naming it and its allowed range."""
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    ok = ok and bool(np.isfinite(value))
    if ok and lo is not None:
        ok = value > lo if lo_strict else value >= lo
    if ok and hi is not None:
        ok = value < hi if hi_strict else value <= hi
    if ok and integer:
        ok = float(value).is_integer()
    if not ok:
        parts = []
        if lo is not None:
            parts.append(f"{'>' if lo_strict else '>='} {lo:g}")
        if hi is not None:
            parts.append(f"{'<' if hi_strict else '<='} {hi:g}")
        kind = "an integer" if integer else "a finite number"
        rng = " and ".join(parts)
        raise ValueError(f"{name}={value!r} is invalid: allowed {kind}{' ' + rng if rng else ''}")
    return int(value) if integer else float(value)


def unit_ball_samples(m: int, seed: int = 0) -> np.ndarray:
    """(m, 3) float: scrambled-Sobol points uniform in the unit ball.

    Drawn in the cube [-1, 1]^3 and kept inside the ball until ``m`` remain, so
    the set is fixed for a given seed (a deterministic quadrature rule).
    """
    from scipy.stats import qmc

    sampler = qmc.Sobol(d=3, scramble=True, rng=np.random.default_rng(seed))
    kept: list[np.ndarray] = []
    total = 0
    while total < m:
        pts = 2.0 * sampler.random(int(2 ** np.ceil(np.log2(max(2 * m, 64))))) - 1.0
        pts = pts[np.einsum("ij,ij->i", pts, pts) <= 1.0]
        kept.append(pts)
        total += len(pts)
    return np.concatenate(kept)[:m]


def project_to_balls(x: np.ndarray, centres: np.ndarray, radii: np.ndarray, valid: np.ndarray,
                     n_iter: int = 30) -> np.ndarray:
    """Alternating projections of each row's point onto the intersection of its balls.

    Parameters
    ----------
    x : (n, 3) float
        Desired points.
    centres : (n, e, 3) float
    radii : (n, e) float
    valid : (n, e) bool
    n_iter : int
        Each iteration projects every row onto its most violated ball.

    Returns
    -------
    x : (n, 3) float
        A point in (or, if the balls do not meet, near) every valid ball.
    """
    x = x.copy()
    rows = np.arange(len(x))
    for _ in range(n_iter):
        diff = x[:, None, :] - centres
        dist = np.linalg.norm(diff, axis=2)
        excess = np.where(valid, dist - radii, -np.inf)
        j = np.argmax(excess, axis=1) if excess.shape[1] else np.zeros(len(x), dtype=np.intp)
        worst = excess[rows, j] if excess.shape[1] else np.full(len(x), -np.inf)
        bad = worst > 1e-9
        if not np.any(bad):
            break
        b = rows[bad]
        jb = j[bad]
        scale = radii[b, jb] / np.maximum(dist[b, jb], 1e-12)
        x[b] = centres[b, jb] + diff[b, jb] * scale[:, None]
    return x


def rollout(env: Any, policy: Any, seed: int | None = None, max_steps: int | None = None,
            record: bool = False) -> dict[str, Any]:
    """Run one episode and summarise it (tests and quick measurements).

    Reads ``env.unwrapped.view`` for the metrics only; the policy never sees it.

    Parameters
    ----------
    env : SwarmEnv
    policy : Policy
    seed : int, optional
        Seeds both ``env.reset`` and ``policy.reset``.
    max_steps : int, optional
        Stop earlier than the env's own truncation.
    record : bool
        Also return the positions of every step (``positions``, list of (n_slots, 3)).

    Returns
    -------
    summary : dict
        ``coverage``, ``connected_all_steps``, ``min_connected_fraction``,
        ``completion_time_s`` (time at termination with coverage >= the target,
        else None), ``ars_moved`` (ARs that ever maneuvered, leader excluded),
        ``ars_deployed`` (sensing at the end, leader excluded), ``steps``, ``t``,
        ``terminated``, ``coverage_curve`` (per step).
    """
    positions: list[np.ndarray] = []
    infos = run_episode(env, policy, seed=seed, max_steps=max_steps,
                        on_step=(lambda e: positions.append(e.unwrapped.view.pos.copy())) if record else None)
    info = infos[-1]
    # The env empties `agents` when the episode ends; before max_steps only a
    # termination can end it, at max_steps the env's own termination test decides.
    covered = info["n_frontier"] == 0 and (info["n_shape_pts"] > 0 or info["coverage"] > 0)
    ended_early = env.unwrapped.view.step_count < env.config.max_steps
    terminated = not env.agents and (ended_early or info["n_alive"] == 0
                                     or (env.config.terminate_on_cover and covered))
    steps = len(infos) - 1
    w = env.unwrapped.view
    target = env.config.coverage_target
    done = terminated and info["n_frontier"] == 0 and info["coverage"] >= target
    out = {
        "coverage": float(info["coverage"]),
        "connected_all_steps": all(bool(i["connected"]) for i in infos),
        "min_connected_fraction": min(float(i["connected_fraction"]) for i in infos),
        "completion_time_s": float(info["t"]) if done else None,
        "ars_moved": int(w.moved[1:].sum()),
        "ars_deployed": int((w.sensing & w.alive)[1:].sum()),
        "total_path_m": float(w.path_length.sum()),
        "steps": steps,
        "t": float(info["t"]),
        "terminated": terminated,
        "n_frontier": int(info["n_frontier"]),
        "coverage_curve": np.array([float(i["coverage"]) for i in infos]),
    }
    if record:
        out["positions"] = positions
    return out
