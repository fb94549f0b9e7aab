"""The whole step of a plain swarm in two compiled calls (no Python between the kernels).

A swarm without obstacles, a primitive shape, exact sensing and messaging,
and no world event due spends a step in the kernels of the other modules,
called one after another: :func:`move_begin` before the noise draws (their
number depends on which ARs move), then :func:`move_refresh` after them, or,
for the vector env, :func:`step_swarm`, which is :func:`move_refresh` and the
observation rows (:func:`slots_block`) in the same call. The ParallelEnv calls
:func:`move_refresh` itself so that it never compiles the rows it does not
use. The arithmetic is that of the kernels they call,
so the results are bit for bit those of the call-by-call path
(``swarm_env.engine.core.SwarmCore.refresh``), which every other swarm takes.
One call per swarm also means one release of the GIL per swarm, which is
what lets the vector env's threads overlap.

Arguments and results travel as the records of :mod:`swarm_env.kernels.records`,
one per concern.
"""

from __future__ import annotations

import numpy as np

from ._cache import njit
from .coverage import coverage_update
from .dynamics import apply_moves, clip_velocities, sensing_update, sensors_off, sensors_on
from .frontier import frontier_update
from .graph import bfs_changed
from .observation import slots_block
from .proximity import proximity_dense
from .records import (
    BfsResult,
    BfsState,
    FrontierState,
    Moves,
    ProximityResult,
    ProximityState,
    RowsOut,
)

__all__ = ["move_begin", "move_refresh", "step_swarm"]


@njit(cache=True, nogil=True)
def move_begin(sensing, cmd, vel, hold, alive, max_speed, station_noise, v_out, maneuver):
    """:func:`sensors_off` then :func:`clip_velocities` (same arguments); returns the shaken ARs."""
    sensors_off(sensing, cmd, vel, hold)
    return clip_velocities(vel, alive, max_speed, station_noise, v_out, maneuver)


@njit(cache=True, nogil=True)
def move_refresh(mv, px, fr, cv, bf):
    """The moves of Eq. (10), then proximity, sensing, frontier, coverage and both BFS.

    The step of a swarm whose observation rows are not wanted (the ParallelEnv
    builds its own); :func:`step_swarm` is this and the rows.

    Parameters
    ----------
    mv : Moves
        :func:`apply_moves` and :func:`sensors_on` (``pos`` is copied, not
        edited, when an AR moves).
    px : ProximityState
        :func:`proximity_dense`'s record of the last update.
    fr : FrontierState
        :func:`sensing_update`, then :func:`frontier_update` (run when the
        sensing set or a sensing AR's position changed, or ``stale``).
    cv : CoverageState
        :func:`coverage_update` (run with the frontier).
    bf : BfsState
        :func:`bfs_changed` for the leader's tree (run when the graph changed
        or ``need_l``) and the frontier tree (when the graph or the frontier
        changed, or ``need_f``).

    Each record travels as the plain tuple of its fields (see :func:`step_swarm`).

    Returns
    -------
    tuple
        The fields of a :class:`StepResult`, its records as plain tuples.
    """
    # The sub-kernels get the plain tuples, as the call-by-call path passes them: one
    # signature each, so one compilation (a named tuple would be another type).
    px_t, fr_t, cv_t = px, fr, cv
    mv, px, fr = Moves(*mv), ProximityState(*px), FrontierState(*fr)
    bf = BfsState(*bf)
    pos = mv.pos
    n = pos.shape[0]
    if mv.shaken.shape[0]:
        pos = pos.copy()
        apply_moves(pos, mv.shaken, mv.v, mv.dt, mv.draws, mv.noise, mv.path_length)
        for i in range(n):
            mv.moved[i] |= mv.maneuver[i]
    sensors_on(mv.sensing, mv.cmd, mv.alive)
    prox = ProximityResult(*proximity_dense(pos, mv.alive, px_t))
    if not prox.csr_changed:
        g_ptr, g_idx = px.indptr, px.indices
    else:
        g_ptr, g_idx = prox.indptr, prox.indices
    s_idx, sensing_changed = sensing_update(mv.sensing, mv.alive, fr.sensing_now, prox.changed)
    recomputed = sensing_changed or fr.stale
    # (Zeroed, not left uninitialised: the result is then the same bytes whenever the
    # frontier is not recomputed, which a replay of recorded steps checks.)
    holders = np.zeros(n, np.bool_)
    n_front = 0
    n_shape = 0
    n_covered = 0
    h_idx = fr.holder_idx.copy()
    if recomputed:
        n_front, n_shape, h_idx = frontier_update(pos, s_idx, fr_t, holders)
        n_covered = coverage_update(pos, s_idx, cv_t)
    ran_l = bf.need_l or prox.csr_changed
    hl, pl, diff_l, reached = bf.hops_l, bf.parent_l, False, 0
    if ran_l:
        hl, pl, _, diff_l, reached = bfs_changed(g_ptr, g_idx, bf.leader_src, bf.hops_l, bf.parent_l)
    ran_f = bf.need_f or prox.csr_changed or recomputed
    hf, pf, root_f, diff_f = bf.hops_f, bf.parent_f, bf.hops_f, False
    if ran_f:
        hf, pf, root_f, diff_f, _ = bfs_changed(g_ptr, g_idx, h_idx, bf.hops_f, bf.parent_f)
    return (pos,
            (prox.changed, prox.idx, prox.near, prox.valid, prox.indptr, prox.indices,
             prox.close_changed, prox.csr_changed, prox.buf),
            (s_idx, recomputed, n_front, n_shape, h_idx, holders, n_covered),
            (ran_l, hl, pl, diff_l, reached, ran_f, hf, pf, root_f, diff_f))


@njit(cache=True, nogil=True)
def step_swarm(mv, px, fr, cv, bf, rows):
    """:func:`move_refresh` and, if ``rows.write``, :func:`slots_block` into ``rows``
    (one swarm's observation rows), the broadcast being the leader's velocity and
    ``rows.message``.

    Parameters
    ----------
    mv, px, fr, cv, bf, rows : tuple
        The fields of a :class:`Moves`, :class:`ProximityState`, :class:`FrontierState`,
        :class:`CoverageState`, :class:`BfsState` and :class:`RowsOut`, in their order
        (``tuple(record)``): numba unboxes a plain tuple in half the time of a named
        one, and the records are rebuilt here at no cost.

    Returns
    -------
    tuple
        :func:`move_refresh`'s :class:`StepResult` as plain tuples (``pos``, then the
        fields of its ``prox``, ``front`` and ``bfs`` records, each a tuple, in the order
        of :class:`ProximityResult`, :class:`FrontierResult`, :class:`BfsResult`). (Boxing a named
        tuple runs its class in Python, where a pending KeyboardInterrupt leaves
        numba a NULL to box: a crash, seen on Ctrl-C. Plain tuples run no Python.)
    """
    out = move_refresh(mv, px, fr, cv, bf)
    rows = RowsOut(*rows)
    if rows.write:
        m, s, f = Moves(*mv), ProximityState(*px), FrontierState(*fr)
        pos, p, g = out[0], ProximityResult(*out[1]), BfsResult(*out[3])
        idx = p.idx if p.close_changed else s.close_idx
        valid = p.valid if p.close_changed else s.close_valid
        near = p.near if p.close_changed else s.close_nb
        leader = BfsState(*bf).leader_src[0]
        b = np.empty(4)
        b[0] = m.v[leader, 0]
        b[1] = m.v[leader, 1]
        b[2] = m.v[leader, 2]
        b[3] = rows.message
        # A CloseInputs record as its plain tuple (see move_refresh).
        ci = (idx, valid, near, pos, g.hops_l, g.hops_f, m.sensing, g.parent_l, g.parent_f, leader,
              rows.max_speed, rows.offsets)
        slots_block(rows.alive_idx, ci, f.frontier, m.alive, b, rows.missed, rows.out, rows.own,
                    rows.fmask, rows.bcast, rows.gpos, rows.alive_out)
    return out
