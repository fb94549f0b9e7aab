"""Vehicle dynamics of the ``double-integrator`` world and the contact metrics of every world.

Under ``dynamics="double-integrator"`` the command of Eq. (10) is no longer the
velocity the AR moves by but the velocity its controller tracks. Each AR has
a velocity ``u`` (state), a thrust acceleration ``a`` with ``||a|| <= a_max``
and linear drag towards the local current ``c``::

    du/dt = a - k (u - c)

integrated exactly over the sample time with ``a`` and ``c`` held (zero-order
hold), so that any ``k dt`` is stable::

    u(k+1) = c + (u(k) - c) e^{-k dt} + a * (1 - e^{-k dt}) / k     (a * dt when k = 0)

The controller asks for the thrust that brings ``u`` to the command ``V``
in one step; when that thrust is within ``a_max`` it is used and ``u(k+1) = V``
exactly, otherwise it is scaled down to ``a_max``. The position moves by
``u(k+1) dt`` (plus Eq. (10)'s noise), so with ``a_max = inf`` the moves are
exactly those of Eq. (10).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

__all__ = ["VehicleState", "track_velocity", "expand_draws", "contacts"]


class VehicleState(NamedTuple):
    """Per-AR vehicle state and the constants of one step (:func:`track_velocity`)."""

    u: np.ndarray          # (n, 3) float: velocity, updated in place
    thrust: np.ndarray     # (n, 3) float: the step's thrust acceleration, out
    energy: np.ndarray     # (n,) float: integral of ||thrust|| dt so far, updated in place
    current: np.ndarray    # (n, 3) float: the current at each AR this step
    dt: float
    max_accel: float       # a_max (inf: no limit)
    decay: float           # e^{-k dt}
    gain: float            # (1 - e^{-k dt}) / k, or dt when k = 0


@njit(cache=True, nogil=True)
def track_velocity(veh, cmd, alive, v_out, moving):
    """One step of the tracking controller and the drag (module docstring) for every AR.

    Parameters
    ----------
    veh : tuple
        The fields of a :class:`VehicleState` in their order.
    cmd : (n, 3) float64
        The commanded velocities (already clipped to ``||V_i|| <= S_i``).
    alive : (n,) bool
        Dead ARs get ``u = 0`` and no thrust.
    v_out : (n, 3) float64, out
        The velocity each AR moves by this step, ``u(k+1)``.
    moving : (n,) bool, out
        Alive with a non-zero ``u(k+1)``.
    """
    vs = VehicleState(*veh)
    u, thrust, cur = vs.u, vs.thrust, vs.current
    for i in range(cmd.shape[0]):
        if not alive[i]:
            for d in range(3):
                u[i, d] = 0.0
                thrust[i, d] = 0.0
                v_out[i, d] = 0.0
            moving[i] = False
            continue
        fx = cur[i, 0] + (u[i, 0] - cur[i, 0]) * vs.decay
        fy = cur[i, 1] + (u[i, 1] - cur[i, 1]) * vs.decay
        fz = cur[i, 2] + (u[i, 2] - cur[i, 2]) * vs.decay
        ax = (cmd[i, 0] - fx) / vs.gain
        ay = (cmd[i, 1] - fy) / vs.gain
        az = (cmd[i, 2] - fz) / vs.gain
        need = np.sqrt((ax * ax + ay * ay) + az * az)
        if need <= vs.max_accel:
            # Within the thrust limit the command is reached: exactly, not up to rounding.
            nx, ny, nz = cmd[i, 0], cmd[i, 1], cmd[i, 2]
        else:
            f = vs.max_accel / need
            ax *= f
            ay *= f
            az *= f
            need = vs.max_accel
            nx = fx + ax * vs.gain
            ny = fy + ay * vs.gain
            nz = fz + az * vs.gain
        thrust[i, 0] = ax
        thrust[i, 1] = ay
        thrust[i, 2] = az
        vs.energy[i] += need * vs.dt
        u[i, 0] = v_out[i, 0] = nx
        u[i, 1] = v_out[i, 1] = ny
        u[i, 2] = v_out[i, 2] = nz
        moving[i] = nx != 0.0 or ny != 0.0 or nz != 0.0


@njit(cache=True, nogil=True)
def expand_draws(shaken, draws, moving):
    """The ARs that move (``moving`` or in ``shaken``) and their noise draws.

    Parameters
    ----------
    shaken : (s,) int64, increasing
        The ARs Eq. (10)'s noise acts on; ``draws`` (s, 3) are theirs.
    moving : (n,) bool
        ARs whose own velocity moves them.

    Returns
    -------
    idx : (m,) int64, increasing
        ``shaken`` united with ``moving``.
    rows : (m, 3) float64
        ``draws`` of the shaken ARs, zeros for the others (their position then
        changes by the velocity alone: adding 0.0 changes no bit).
    """
    n = moving.shape[0]
    idx = np.empty(n, np.int64)
    rows = np.zeros((n, 3))
    m = 0
    a = 0
    for i in range(n):
        if a < shaken.shape[0] and shaken[a] == i:
            if draws.shape[0]:
                rows[m, 0] = draws[a, 0]
                rows[m, 1] = draws[a, 1]
                rows[m, 2] = draws[a, 2]
            idx[m] = i
            m += 1
            a += 1
        elif moving[i]:
            idx[m] = i
            m += 1
    return idx[:m].copy(), rows[:m].copy()


@njit(cache=True, nogil=True)
def contacts(pos, alive, reach):
    """All pairs of alive ARs closer than ``reach`` (two body radii), and the smallest distance.

    O(n^2) over the alive ARs: a metric, not part of the step.

    Parameters
    ----------
    pos : (n, 3) float64
    alive : (n,) bool
    reach : float
        Centre distance below which two ARs touch.

    Returns
    -------
    pairs : (p, 2) int64
        ``i < j``, in increasing order of ``i`` then ``j``.
    min_sep : float
        Smallest centre distance between two alive ARs (inf with fewer than two).
    """
    n = pos.shape[0]
    idx = np.empty(n, np.int64)
    m = 0
    for i in range(n):
        if alive[i]:
            idx[m] = i
            m += 1
    best = np.inf
    cap = 16
    out = np.empty((cap, 2), np.int64)
    p = 0
    r2 = reach * reach
    for a in range(m):
        i = idx[a]
        for b in range(a + 1, m):
            j = idx[b]
            dx = pos[i, 0] - pos[j, 0]
            dy = pos[i, 1] - pos[j, 1]
            dz = pos[i, 2] - pos[j, 2]
            d2 = (dx * dx + dy * dy) + dz * dz
            if d2 < best:
                best = d2
            if d2 < r2:
                if p == cap:
                    cap *= 2
                    grown = np.empty((cap, 2), np.int64)
                    grown[:p] = out[:p]
                    out = grown
                out[p, 0] = i
                out[p, 1] = j
                p += 1
    return out[:p].copy(), np.sqrt(best)
