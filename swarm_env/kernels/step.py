"""The whole step of a plain swarm in two compiled calls (no Python between the kernels).

A swarm without obstacles, a primitive shape, exact sensing and messaging,
and no world event due spends a step in the kernels of the other modules,
called one after another: :func:`move_begin` before the noise draws (their
number depends on which ARs move), then :func:`step_swarm` after them, which
runs :func:`move_refresh` and, for the vector env, writes the observation
rows (:func:`slots_block`). The arithmetic is that of the kernels they call,
so the results are bit for bit those of the call-by-call path
(``swarm_env.engine.core.SwarmCore.refresh``), which every other swarm takes.
One call per swarm also means one release of the GIL per swarm, which is
what lets the vector env's threads overlap.

Arguments and results travel as the records of :mod:`swarm_env.kernels.records`,
one per concern.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .coverage import coverage_update
from .dynamics import apply_moves, clip_velocities, sensing_update, sensors_off, sensors_on
from .frontier import frontier_update
from .graph import bfs_changed
from .observation import slots_block
from .proximity import proximity_dense
from .records import (
    BfsResult,
    BfsState,
    CloseInputs,
    CoverageState,
    FrontierResult,
    FrontierState,
    Moves,
    ProximityResult,
    ProximityState,
    RowsOut,
    StepResult,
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

    Returns
    -------
    StepResult
    """
    pos = mv.pos
    n = pos.shape[0]
    if mv.shaken.shape[0]:
        pos = pos.copy()
        apply_moves(pos, mv.shaken, mv.v, mv.dt, mv.draws, mv.noise, mv.path_length)
        for i in range(n):
            mv.moved[i] |= mv.maneuver[i]
    sensors_on(mv.sensing, mv.cmd, mv.alive)
    prox = ProximityResult(*proximity_dense(pos, mv.alive, px))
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
        n_front, n_shape, h_idx = frontier_update(pos, s_idx, fr, holders)
        n_covered = coverage_update(pos, s_idx, cv)
    ran_l = bf.need_l or prox.csr_changed
    hl, pl, diff_l, reached = bf.hops_l, bf.parent_l, False, 0
    if ran_l:
        hl, pl, _, diff_l, reached = bfs_changed(g_ptr, g_idx, bf.leader_src, bf.hops_l, bf.parent_l)
    ran_f = bf.need_f or prox.csr_changed or recomputed
    hf, pf, root_f, diff_f = bf.hops_f, bf.parent_f, bf.hops_f, False
    if ran_f:
        hf, pf, root_f, diff_f, _ = bfs_changed(g_ptr, g_idx, h_idx, bf.hops_f, bf.parent_f)
    return StepResult(
        pos,
        prox,
        FrontierResult(s_idx, recomputed, n_front, n_shape, h_idx, holders, n_covered),
        BfsResult(ran_l, hl, pl, diff_l, reached, ran_f, hf, pf, root_f, diff_f))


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
    mv, px, fr = Moves(*mv), ProximityState(*px), FrontierState(*fr)
    cv, bf, rows = CoverageState(*cv), BfsState(*bf), RowsOut(*rows)
    res = move_refresh(mv, px, fr, cv, bf)
    if rows.write:
        p = res.prox
        idx = p.idx if p.close_changed else px.close_idx
        valid = p.valid if p.close_changed else px.close_valid
        near = p.near if p.close_changed else px.close_nb
        leader = bf.leader_src[0]
        b = np.empty(4)
        b[0] = mv.v[leader, 0]
        b[1] = mv.v[leader, 1]
        b[2] = mv.v[leader, 2]
        b[3] = rows.message
        ci = CloseInputs(idx, valid, near, res.pos, res.bfs.hops_l, res.bfs.hops_f, mv.sensing,
                         res.bfs.parent_l, res.bfs.parent_f, leader, rows.max_speed, rows.offsets)
        slots_block(rows.alive_idx, ci, fr.frontier, mv.alive, b, rows.missed, rows.out, rows.own,
                    rows.fmask, rows.bcast, rows.gpos, rows.alive_out)
    p, f, g = res.prox, res.front, res.bfs
    return (res.pos,
            (p.changed, p.idx, p.near, p.valid, p.indptr, p.indices, p.close_changed, p.csr_changed,
             p.buf),
            (f.s_idx, f.recomputed, f.n_front, f.n_shape, f.holder_idx, f.holders, f.n_covered),
            (g.ran_l, g.hops_l, g.parent_l, g.diff_l, g.reached, g.ran_f, g.hops_f, g.parent_f,
             g.root_f, g.diff_f))
