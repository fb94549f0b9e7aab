"""Vectorised navigation primitives of the paper's controller (policies.paper).

Everything here works on the stacked observations (row ``k`` is one AR) and on
per-slot arrays indexed by AR id; nothing reads the simulator's hidden state.
The measurements used are the ones assumption A1 grants an AR: the relative
coordinates of its listed closeARs (``close_rel`` / ``close_id``) and of its
two BFS parents (``parents_rel`` / ``parents_id``).
"""

from __future__ import annotations

import numpy as np

from swarm_env.schema import CLOSE_FLAG, CLOSE_HOPS, PARENT, SELF

__all__ = [
    "measurements",
    "localise",
    "measured_rel",
    "tree_parents",
    "ancestor_chains",
    "speed_limited",
]


def measurements(st: dict[str, np.ndarray], rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every relative vector the ARs in ``rows`` measure this step (A1).

    Parameters
    ----------
    st : dict of str to (n_agents, ...) float32
        Stacked observations.
    rows : (m,) int
        Rows of the ARs.

    Returns
    -------
    ids : (m, K + 2) int
        Id of each measured AR (closeARs, then the two BFS parents), -1 if none.
    rel : (m, K + 2, 3) float
        ``position(measured AR) - position(AR)``, metres.
    """
    ids = np.concatenate([st["close_id"][rows], st["parents_id"][rows]], axis=1).astype(np.intp)
    rel = np.concatenate([st["close_rel"][rows], st["parents_rel"][rows]], axis=1).astype(np.float64)
    return ids, rel


def localise(st: dict[str, np.ndarray], rows: np.ndarray, anchored: np.ndarray,
             gk: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Global position of each AR in ``rows`` from measured, localised ARs.

    An AR ``x`` that measures ``r = u_a - u_x`` to an AR ``a`` whose global
    position ``g_a`` is known (the leader by A4; a deployed AR by Theorem 2; a
    resting or waiting AR whose position was composed from measured tree edges)
    knows its own: ``g_x = g_a - r``. The estimate averages all such ARs.

    Parameters
    ----------
    st : dict of stacked observations
    rows : (m,) int
    anchored : (n_slots,) bool
        ARs whose ``gk`` is valid (they stand still since it was recorded).
    gk : (n_slots, 3) float
        Known global positions.

    Returns
    -------
    est : (m, 3) float
        Estimated global positions (zeros where ``ok`` is False).
    ok : (m,) bool
        Whether at least one localised AR was measured.
    """
    ids, rel = measurements(st, rows)
    valid = ids >= 0
    safe = np.where(valid, ids, 0)
    valid &= anchored[safe]
    cnt = valid.sum(axis=1)
    tot = np.einsum("mk,mkc->mc", valid.astype(np.float64), gk[safe] - rel)
    est = tot / np.maximum(cnt, 1)[:, None]
    return est, cnt > 0


def measured_rel(st: dict[str, np.ndarray], rows: np.ndarray,
                 targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Measured vector from each AR in ``rows`` to ``targets`` (A1), where listed.

    Parameters
    ----------
    st : dict of stacked observations
    rows : (m,) int
    targets : (m,) int
        Target AR id per row.

    Returns
    -------
    rel : (m, 3) float
        ``position(target) - position(AR)`` (zeros where not measured).
    ok : (m,) bool
    """
    ids, rel = measurements(st, rows)
    match = (ids == np.asarray(targets)[:, None]) & (ids >= 0)
    ok = match.any(axis=1)
    k = np.argmax(match, axis=1)
    out = rel[np.arange(len(rows)), k]
    out[~ok] = 0.0
    return out, ok


def tree_parents(st: dict[str, np.ndarray], rows: np.ndarray,
                 rule: str) -> tuple[np.ndarray, np.ndarray]:
    """Parent of each AR in the spanning tree T rooted at the leader (Section 4.1).

    The BFS of Eq. (6) fixes each AR's hop count; which neighbour with one hop
    less becomes the parent is the order messages arrive in. ``rule="bfs"``
    keeps the env's BFS parent; ``rule="nearest"`` takes the nearest listed
    neighbour whose hop count is one less (the AR measures the distances, A1),
    falling back to the BFS parent. Shorter tree edges keep a departing AR far
    inside ``r_sc`` of its parent under process noise.

    Returns
    -------
    parent : (m,) int
        Parent id, -1 for the leader and for ARs cut off from it.
    rel : (m, 3) float
        Measured vector to the parent.
    """
    pid = st["parents_id"][rows, PARENT.leader].astype(np.intp)
    prel = st["parents_rel"][rows, PARENT.leader].astype(np.float64)
    if rule == "bfs":
        return pid, prel
    own = st["self"][rows, SELF.hops_leader]
    cid = st["close_id"][rows].astype(np.intp)
    cand = ((st["close_flags"][rows, :, CLOSE_FLAG.neighbor] > 0.5) & (cid >= 0)
            & (st["close_hops"][rows, :, CLOSE_HOPS.leader] == (own - 1)[:, None]) & (own >= 1)[:, None])
    has = cand.any(axis=1)
    k = np.argmax(cand, axis=1)  # close lists are sorted nearest first
    r = np.arange(len(rows))
    parent = np.where(has, cid[r, k], pid)
    rel = np.where(has[:, None], st["close_rel"][rows][r, k].astype(np.float64), prel)
    return parent, rel


def ancestor_chains(parent: np.ndarray) -> np.ndarray:
    """Ancestors of every AR in a tree given by parent pointers.

    Parameters
    ----------
    parent : (n,) int
        Parent id per AR, -1 at the root and for ARs outside the tree.

    Returns
    -------
    anc : (n, D) int
        ``anc[v, k]`` is the (k+1)-th ancestor of ``v`` (parent first), -1 past
        the root. ``D`` is the depth of the deepest AR (at least 1).
    """
    n = len(parent)
    cols = [np.asarray(parent, dtype=np.intp)]
    for _ in range(n):
        prev = cols[-1]
        nxt = np.where(prev >= 0, parent[np.maximum(prev, 0)], -1)
        if not np.any(nxt >= 0):
            break
        cols.append(nxt)
    return np.stack(cols, axis=1)


def speed_limited(vec: np.ndarray, dt: float, smax: np.ndarray) -> np.ndarray:
    """Closed-loop velocity towards a relative target: ``min(S_i, |d| / dt)`` along ``d``.

    Parameters
    ----------
    vec : (m, 3) float
        Target minus position, metres.
    dt : float
    smax : (m,) float
        S_i, m/s.

    Returns
    -------
    v : (m, 3) float
        Velocity in m/s (Eq. 8 far from the target; lands on it when closer than S_i dt).
    """
    v = vec / dt
    speed = np.linalg.norm(v, axis=1)
    scale = np.where(speed > smax, smax / np.maximum(speed, 1e-300), 1.0)
    return v * scale[:, None]
