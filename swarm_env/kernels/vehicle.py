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

from ._cache import njit

__all__ = ["VehicleState", "track_velocity", "expand_draws", "contact_sweep", "motion_tally"]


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
def contact_sweep(pos, ids, reach, collided):
    """The pairs of ARs ``ids`` closer than ``reach`` (two body radii), and the smallest distance.

    A sweep along x (``ids`` sorted by x; a pair is measured only while its x
    gap is below ``reach`` and the smallest distance so far), so about
    O(n log n) for a spread swarm, O(n^2) at worst. (The sorting is the
    caller's, in numpy: numba's sorts take seconds to compile.)

    Parameters
    ----------
    pos : (n, 3) float64
    ids : (m,) int64
        The alive ARs, by increasing x.
    reach : float
        Centre distance below which two ARs touch.
    collided : (n,) bool, in/out
        Set for every AR of a touching pair.

    Returns
    -------
    keys : (p,) int64
        The touching pairs, as keys ``i n + j`` (``i < j``), in no order.
    min_sep : float
        Smallest centre distance between two of ``ids`` (inf with fewer than two).
    """
    n = pos.shape[0]
    m = ids.shape[0]
    p3 = np.empty((m, 3))
    for a in range(m):
        p3[a, 0] = pos[ids[a], 0]
        p3[a, 1] = pos[ids[a], 1]
        p3[a, 2] = pos[ids[a], 2]
    best = np.inf
    cap = 16
    out = np.empty(cap, np.int64)
    p = 0
    r2 = reach * reach
    for a in range(m):
        for b in range(a + 1, m):
            dx = p3[b, 0] - p3[a, 0]
            if dx * dx >= r2 and dx * dx >= best:
                break  # sorted by x: every later AR is farther along x alone
            dy = p3[b, 1] - p3[a, 1]
            dz = p3[b, 2] - p3[a, 2]
            d2 = (dx * dx + dy * dy) + dz * dz
            if d2 < best:
                best = d2
            if d2 < r2:
                i, j = min(ids[a], ids[b]), max(ids[a], ids[b])
                if p == cap:
                    cap *= 2
                    grown = np.empty(cap, np.int64)
                    # (A loop, not grown[:p] = out[:p]: a slice assignment compiles numba's
                    # shape-mismatch message, a second or so of a cold start.)
                    for c in range(p):
                        grown[c] = out[c]
                    out = grown
                out[p] = i * n + j
                p += 1
                collided[i] = True
                collided[j] = True
    return out[:p], np.sqrt(best)


@njit(cache=True, nogil=True)
def motion_tally(v, command, thrust, alive, prev_v, dt, use_thrust):
    """One step's thrust integral and command tracking over the alive ARs.

    Parameters
    ----------
    v, command : (n, 3) float64
        The velocities of the step's moves and the commands.
    thrust : (n, 3) float64
        The step's thrust acceleration (read if ``use_thrust``).
    prev_v : (n, 3) float64, in/out
        The last step's velocities (zero for dead ARs); becomes ``v``.
    use_thrust : bool
        False under Eq. (10): a step's thrust integral is then ``||v - prev_v||``.

    Returns
    -------
    energy : float
        Sum over the alive ARs of ``||thrust|| dt`` (delta-v, m/s).
    track_sum, track_max : float
        Sum and largest ``||v - command||`` over the alive ARs.
    count : int
        Alive ARs.
    """
    energy = 0.0
    track_sum = 0.0
    track_max = 0.0
    count = 0
    for i in range(v.shape[0]):
        if not alive[i]:
            prev_v[i, 0] = 0.0
            prev_v[i, 1] = 0.0
            prev_v[i, 2] = 0.0
            continue
        if use_thrust:
            ax, ay, az = thrust[i, 0], thrust[i, 1], thrust[i, 2]
            energy += np.sqrt((ax * ax + ay * ay) + az * az) * dt
        else:
            ax, ay, az = v[i, 0] - prev_v[i, 0], v[i, 1] - prev_v[i, 1], v[i, 2] - prev_v[i, 2]
            energy += np.sqrt((ax * ax + ay * ay) + az * az)
        ex, ey, ez = v[i, 0] - command[i, 0], v[i, 1] - command[i, 1], v[i, 2] - command[i, 2]
        e = np.sqrt((ex * ex + ey * ey) + ez * ez)
        track_sum += e
        if e > track_max:
            track_max = e
        count += 1
        prev_v[i, 0] = v[i, 0]
        prev_v[i, 1] = v[i, 1]
        prev_v[i, 2] = v[i, 2]
    return energy, track_sum, track_max, count
