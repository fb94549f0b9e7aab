"""The centralised state: the hidden simulator state as one fixed-length float32 vector.

For centralised critics (MAPPO and the like) only: no AR observes it. The
vector has one row of :data:`STATE_COLUMNS` per AR *slot* (all ``n_slots =
n_agents + n_reserve`` of them, alive or not), so its length ``n_slots *
STATE_ROW_DIM`` stays the same over an episode while ARs are destroyed or
added. Row ``i`` is slot ``i`` (agent ``u_{i+1}``); the flat vector is the
(n_slots, STATE_ROW_DIM) table in C order, so ``state.reshape(n_slots, -1)``
gives it back.

Layout of a row
---------------
============== ===== ===================================================================
column         width content
============== ===== ===================================================================
rel_pos        3     (position - leader's position) / r_sc
alive          1     1 while the AR is present and not destroyed, else 0
sensor_on      1     1 while its proximity sensor is on, else 0
hops_leader    1     BFS hops to the leader (0 for the leader), -1 if unreachable
hops_frontier  1     BFS hops to the nearest frontierPt holder, -1 if unreachable or none
============== ===== ===================================================================

Rows of slots without an alive AR (destroyed, or a reserve not yet added) are
``0 0 0 0 0 -1 -1``. Hop counts are left unscaled, as in the observations.

Bounds
------
Hop counts lie in [-1, n_slots - 1] (a shortest path visits each slot at most
once), flags in [0, 1]. Relative positions have no bound the dynamics could
guarantee (ARs fly freely and the position noise is Gaussian), so their bound
is float32's largest finite value, and :func:`state_vector` clips to it: the
vector is always finite.

This module knows neither Gymnasium nor PettingZoo: the env builds its
``state_space`` Box from :func:`state_bounds`.
"""

from __future__ import annotations

import numpy as np

from .world import LEADER

__all__ = ["STATE_COLUMNS", "STATE_ROW_DIM", "state_vector", "state_bounds", "state_slices"]

# (name, width) of each column of a slot's row, in order: the one declaration
# of the layout, which the docs above and the env's docstring describe.
STATE_COLUMNS: tuple[tuple[str, int], ...] = (
    ("rel_pos", 3),
    ("alive", 1),
    ("sensor_on", 1),
    ("hops_leader", 1),
    ("hops_frontier", 1),
)
STATE_ROW_DIM: int = sum(w for _, w in STATE_COLUMNS)
_F32_MAX = float(np.finfo(np.float32).max)


def state_slices() -> dict[str, slice]:
    """Where each column of :data:`STATE_COLUMNS` lies in a slot's row.

    Returns
    -------
    slices : dict of str to slice
        ``state.reshape(n_slots, STATE_ROW_DIM)[:, slices[name]]`` is column
        ``name`` of every slot.
    """
    out, start = {}, 0
    for name, width in STATE_COLUMNS:
        out[name] = slice(start, start + width)
        start += width
    return out


_SLICES = state_slices()


def state_vector(pos: np.ndarray, alive: np.ndarray, sensing: np.ndarray, hops_leader: np.ndarray,
                 hops_frontier: np.ndarray, r_sc: float) -> np.ndarray:
    """The state vector of one instant of the world.

    Parameters
    ----------
    pos : (n_slots, 3) float
        Positions, metres; row ``LEADER`` (0) is the leader's.
    alive : (n_slots,) bool
    sensing : (n_slots,) bool
        Sensor switched on (ignored for slots that are not alive).
    hops_leader, hops_frontier : (n_slots,) int
        BFS hop counts, -1 where unreachable (ignored for slots that are not alive).
    r_sc : float
        Communication/sensing range, metres (the length scale); > 0.

    Returns
    -------
    state : (n_slots * STATE_ROW_DIM,) float32
        The rows of :data:`STATE_COLUMNS`, slot after slot; finite.
    """
    pos = np.asarray(pos, np.float64)
    alive = np.asarray(alive, bool)
    n = len(pos)
    rows = np.zeros((n, STATE_ROW_DIM), np.float64)
    rel = (pos - pos[LEADER]) / r_sc
    # Far-flung ARs: clipped, so that the float32 cast cannot overflow to inf.
    rows[:, _SLICES["rel_pos"]] = np.clip(rel, -_F32_MAX, _F32_MAX)
    rows[:, _SLICES["alive"]] = alive[:, None]
    rows[:, _SLICES["sensor_on"]] = np.asarray(sensing, bool)[:, None]
    rows[:, _SLICES["hops_leader"]] = np.asarray(hops_leader)[:, None]
    rows[:, _SLICES["hops_frontier"]] = np.asarray(hops_frontier)[:, None]
    # A slot without an alive AR keeps no stale position, sensor or hops.
    dead = ~alive
    rows[dead] = 0.0
    rows[dead, _SLICES["hops_leader"]] = -1.0
    rows[dead, _SLICES["hops_frontier"]] = -1.0
    return rows.astype(np.float32).reshape(-1)


def state_bounds(n_slots: int) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of every :func:`state_vector` of ``n_slots`` slots (see the module docstring).

    Parameters
    ----------
    n_slots : int
        Number of AR slots, >= 1.

    Returns
    -------
    low, high : (n_slots * STATE_ROW_DIM,) float32
    """
    if n_slots < 1:
        raise ValueError(f"n_slots={n_slots!r} is invalid: allowed an integer >= 1")
    limits = {"rel_pos": (-_F32_MAX, _F32_MAX), "alive": (0.0, 1.0), "sensor_on": (0.0, 1.0),
              "hops_leader": (-1.0, n_slots - 1.0), "hops_frontier": (-1.0, n_slots - 1.0)}
    low = np.empty(STATE_ROW_DIM, np.float32)
    high = np.empty(STATE_ROW_DIM, np.float32)
    for name, _ in STATE_COLUMNS:
        low[_SLICES[name]], high[_SLICES[name]] = limits[name]
    return np.tile(low, n_slots), np.tile(high, n_slots)
