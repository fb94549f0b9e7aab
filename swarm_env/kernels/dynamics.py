"""Actions to commands, sensor switching (Algorithm 2) and the moves of Eq. (10)."""

from __future__ import annotations

import numpy as np

from ._cache import njit

__all__ = ["parse_actions", "parse_actions_batch", "sensors_off", "sensors_on", "sensing_update",
           "clip_velocities", "apply_moves"]


@njit(cache=True, nogil=True, inline="always")
def _command(row, sp, on, off, v, sensor, i):
    """One action ``row`` (5,) to the velocity ``v`` (3,) (entries clipped to [-1, 1], norm
    clipped to 1, times the speed ``sp``) and ``sensor[i]`` (+1 above ``on``, -1 below ``off``)."""
    vx = min(max(row[0], -1.0), 1.0)
    vy = min(max(row[1], -1.0), 1.0)
    vz = min(max(row[2], -1.0), 1.0)
    norm = np.sqrt((vx * vx + vy * vy) + vz * vz)
    if norm > 1.0:
        vx /= norm
        vy /= norm
        vz /= norm
    v[0] = vx * sp
    v[1] = vy * sp
    v[2] = vz * sp
    sv = min(max(row[3], -1.0), 1.0)
    sensor[i] = 1.0 if sv > on else (-1.0 if sv < off else 0.0)


@njit(cache=True, nogil=True, inline="always")
def _finite(row):
    """Whether every entry of the action ``row`` is finite (no NaN, no inf)."""
    for c in range(row.shape[0]):
        if not np.isfinite(row[c]):
            return False
    return True


@njit(cache=True, nogil=True)
def parse_actions(arr, slots, max_speed, on, off, vel, sensor):
    """Actions (m, 5) of the agents in ``slots`` to per-slot commands.

    Clips every entry to [-1, 1], norm-clips the velocity part to 1 and scales
    it by the AR's ``max_speed``; the sensor entry becomes +1 (above ``on``),
    -1 (below ``off``) or 0. Slots not listed get zeros.

    Returns
    -------
    bad : int
        Row of the first non-finite action, or -1 (then ``vel`` (n, 3) and
        ``sensor`` (n,) are filled).
    """
    m = arr.shape[0]
    for a in range(m):
        if not _finite(arr[a]):
            return a
    vel[:] = 0.0
    sensor[:] = 0.0
    for a in range(m):
        i = slots[a]
        _command(arr[a], max_speed[i], on, off, vel[i], sensor, i)
    return -1


@njit(cache=True, nogil=True)
def parse_actions_batch(arr, alive, max_speed, on, off, vel, sensor, message):
    """:func:`parse_actions` of B swarms at once, every slot's row given.

    ``arr`` (B, n, 5), read in the rows of ``alive`` (B, n) bool (the other rows
    are ignored and get zero commands), ``max_speed`` (B, n); fills ``vel``
    (B, n, 3), ``sensor`` (B, n) and ``message`` (B,): the leader's (slot 0)
    entry clipped to [-1, 1], 0 where the leader is not alive.

    Returns
    -------
    bad : int
        ``b * n + i`` of the first alive row ``[b, i]`` with NaN or inf, or -1
        (then the commands are filled).
    """
    n = arr.shape[1]
    for b in range(arr.shape[0]):
        for i in range(n):
            if alive[b, i] and not _finite(arr[b, i]):
                return b * n + i
    for b in range(arr.shape[0]):
        vel[b] = 0.0
        sensor[b] = 0.0
        message[b] = min(max(arr[b, 0, 4], -1.0), 1.0) if alive[b, 0] else 0.0
        for i in range(n):
            if alive[b, i]:
                _command(arr[b, i], max_speed[b, i], on, off, vel[b, i], sensor[b], i)
    return -1


@njit(cache=True, nogil=True)
def sensors_off(sensing, cmd, vel, hold):
    """Before the move: switch off where ``cmd < 0``; if ``hold``, zero the velocity of sensing ARs."""
    for i in range(sensing.shape[0]):
        if cmd[i] < 0.0:
            sensing[i] = False
        if hold and sensing[i]:
            vel[i, 0] = 0.0
            vel[i, 1] = 0.0
            vel[i, 2] = 0.0


@njit(cache=True, nogil=True)
def sensors_on(sensing, cmd, alive):
    """After the move: switch on where ``cmd > 0``; a dead AR never senses."""
    for i in range(sensing.shape[0]):
        sensing[i] = (sensing[i] or cmd[i] > 0.0) and alive[i]


@njit(cache=True, nogil=True)
def sensing_update(sensing, alive, now, moved):
    """The sensing ARs (sensor on and alive) into ``now`` (n,) bool, and whether they changed.

    Parameters
    ----------
    sensing, alive : (n,) bool
    now : (n,) bool, in/out
        In: the previous sensing set; out: the new one.
    moved : (c,) int
        Slots that moved since.

    Returns
    -------
    s_idx : (s,) int64
        The sensing ARs, increasing.
    changed : bool
        Whether the set changed or one of its ARs moved.
    """
    n = sensing.shape[0]
    idx = np.empty(n, np.int64)
    c = 0
    changed = False
    for i in range(n):
        on = sensing[i] and alive[i]
        changed |= on != now[i]
        now[i] = on
        idx[c] = i
        c += on
    for a in range(moved.shape[0]):
        changed |= now[moved[a]]
    return idx[:c].copy(), changed


@njit(cache=True, nogil=True)
def clip_velocities(velocity, alive, max_speed, station_noise, v_out, maneuver):
    """Eq. (10)'s V_i: zero for dead ARs, rescaled to ``||V_i|| <= S_i``.

    Parameters
    ----------
    velocity : (n, 3) float64
    alive : (n,) bool
    max_speed : (n,) float64
    station_noise : bool
        Whether ARs that do not maneuver are shaken by the noise too.
    v_out : (n, 3) float64, out
    maneuver : (n,) bool, out
        Alive with a non-zero command.

    Returns
    -------
    shaken : (s,) int64
        The ARs whose position the step can change (alive, and maneuvering
        unless ``station_noise``).
    """
    n = velocity.shape[0]
    shaken = np.empty(n, np.int64)
    ns = 0
    for i in range(n):
        if not alive[i]:
            v_out[i, 0] = 0.0
            v_out[i, 1] = 0.0
            v_out[i, 2] = 0.0
            maneuver[i] = False
            continue
        vx, vy, vz = velocity[i, 0], velocity[i, 1], velocity[i, 2]
        speed = np.sqrt((vx * vx + vy * vy) + vz * vz)
        if speed > max_speed[i]:
            f = max_speed[i] / speed
            vx *= f
            vy *= f
            vz *= f
        v_out[i, 0] = vx
        v_out[i, 1] = vy
        v_out[i, 2] = vz
        maneuver[i] = speed > 0
        if station_noise or speed > 0:
            shaken[ns] = i
            ns += 1
    return shaken[:ns].copy()


@njit(cache=True, nogil=True)
def apply_moves(pos, idx, v, dt, draws, noise, path_length):
    """``pos[i] += v[i] dt + noise * draw`` for ``i`` in ``idx``, adding each step's length.

    Parameters
    ----------
    pos : (n, 3) float64, in/out
    idx : (s,) int
    v : (n, 3) float64
    draws : (s, 3) float64
        Standard normal draws (ignored when ``noise == 0``).
    path_length : (n,) float64, in/out
    """
    for a in range(idx.shape[0]):
        i = idx[a]
        ox, oy, oz = pos[i, 0], pos[i, 1], pos[i, 2]
        nx = ox + v[i, 0] * dt
        ny = oy + v[i, 1] * dt
        nz = oz + v[i, 2] * dt
        if noise > 0:
            nx += noise * draws[a, 0]
            ny += noise * draws[a, 1]
            nz += noise * draws[a, 2]
        pos[i, 0] = nx
        pos[i, 1] = ny
        pos[i, 2] = nz
        dx = nx - ox
        dy = ny - oy
        dz = nz - oz
        path_length[i] += np.sqrt((dx * dx + dy * dy) + dz * dz)
