"""The whole step of a plain swarm in two compiled calls (no Python between the kernels).

A swarm without obstacles, a primitive shape, exact sensing and messaging,
and no world event due spends a step in the kernels of the other modules,
called one after another: :func:`move_begin` before the noise draws (their
number depends on which ARs move), then :func:`step_swarm` after them, which
runs :func:`move_refresh` and, for the vector env, writes the observation
rows (:func:`slots_block`). The arithmetic
is that of the kernels they call, so the results are bit for bit those of
the call-by-call path (``swarm_env.engine.core.SwarmCore.refresh``), which every
other swarm takes. One call per swarm also means one release of the GIL per
swarm, which is what lets the vector env's two threads overlap.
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

__all__ = ["move_begin", "move_refresh", "step_swarm"]


@njit(cache=True, nogil=True)
def move_begin(sensing, cmd, vel, hold, alive, max_speed, station_noise, v_out, maneuver):
    """:func:`sensors_off` then :func:`clip_velocities` (same arguments); returns the shaken ARs."""
    sensors_off(sensing, cmd, vel, hold)
    return clip_velocities(vel, alive, max_speed, station_noise, v_out, maneuver)


@njit(cache=True, nogil=True)
def move_refresh(pos, shaken, v, dt, draws, noise, path_length, moved, maneuver, sensing, cmd,
                 alive,
                 p_pos, p_alive, k, t_close, t_nb, t_edge, hint, d2, buf, close_idx, close_nb,
                 indptr0, indices0,
                 sensing_now, stale, f_on, f_at, f_in_shape_at, reach, full_fraction, f_valid,
                 f_frontier, f_stable, dirs, r, tol, f_in_shape, f_witness, kind, pa, pb,
                 holder_idx,
                 c_bits_at, c_r2, sx, sy, sz, cell_start, lo, h, dims, c_bits, c_union,
                 leader_src, hops_l, parent_l, need_l, hops_f, parent_f, need_f):
    """The moves of Eq. (10), then proximity, sensing, frontier, coverage and both BFS.

    Parameters are those of :func:`apply_moves` (``pos`` is copied, not
    edited, when an AR moves), :func:`sensors_on`, :func:`proximity_dense`
    (``p_pos``, ``p_alive`` its record), :func:`sensing_update`,
    :func:`frontier_update` and :func:`coverage_update` (run when the sensing
    set or a sensing AR's position changed, or ``stale``), and
    :func:`bfs_changed` for the leader's tree (run when the graph changed or
    ``need_l``) and the frontier tree (when the graph or the frontier changed,
    or ``need_f``). ``holder_idx`` (h,): the frontierPt holders before the step.

    Returns
    -------
    tuple
        ``pos``; :func:`proximity_dense`'s nine results; ``s_idx``, whether the
        frontier and coverage were recomputed, ``n_front``, ``n_shape``,
        ``holder_idx``, ``holders``, ``n_covered``; whether the leader's BFS
        ran, its hops, parents, whether they changed and its reach; whether
        the frontier BFS ran, its hops, parents, roots and whether they changed.
    """
    n = pos.shape[0]
    if shaken.shape[0]:
        pos = pos.copy()
        apply_moves(pos, shaken, v, dt, draws, noise, path_length)
        for i in range(n):
            moved[i] |= maneuver[i]
    sensors_on(sensing, cmd, alive)
    (changed, idx, near, valid, indptr, indices, close_changed, csr_changed,
     buf) = proximity_dense(pos, alive, p_pos, p_alive, k, t_close, t_nb, t_edge, hint, d2, buf,
                            close_idx, close_nb, indptr0, indices0)
    if not csr_changed:
        g_ptr, g_idx = indptr0, indices0
    else:
        g_ptr, g_idx = indptr, indices
    s_idx, sensing_changed = sensing_update(sensing, alive, sensing_now, changed)
    recomputed = sensing_changed or stale
    holders = np.empty(n, np.bool_)
    n_front = 0
    n_shape = 0
    n_covered = 0
    h_idx = holder_idx.copy()
    if recomputed:
        n_front, n_shape, h_idx = frontier_update(pos, sensing_now, s_idx, f_on, f_at,
                                                  f_in_shape_at, reach, full_fraction, f_valid,
                                                  f_frontier, f_stable, dirs, r, tol, f_in_shape,
                                                  f_witness, kind, pa, pb, holders)
        n_covered = coverage_update(pos, s_idx, c_bits_at, c_r2, sx, sy, sz, cell_start, lo, h,
                                    dims, c_bits, c_union)
    ran_l = need_l or csr_changed
    hl, pl, diff_l, reached = hops_l, parent_l, False, 0
    if ran_l:
        hl, pl, _, diff_l, reached = bfs_changed(g_ptr, g_idx, leader_src, hops_l, parent_l)
    ran_f = need_f or csr_changed or recomputed
    hf, pf, root_f, diff_f = hops_f, parent_f, hops_f, False
    if ran_f:
        hf, pf, root_f, diff_f, _ = bfs_changed(g_ptr, g_idx, h_idx, hops_f, parent_f)
    return (pos, changed, idx, near, valid, indptr, indices, close_changed, csr_changed, buf,
            s_idx, recomputed, n_front, n_shape, h_idx, holders, n_covered,
            ran_l, hl, pl, diff_l, reached, ran_f, hf, pf, root_f, diff_f)


@njit(cache=True, nogil=True)
def step_swarm(pos, shaken, v, dt, draws, noise, path_length, moved, maneuver, sensing, cmd,
               alive, p_pos, p_alive, k, t_close, t_nb, t_edge, hint, d2, buf, close_idx,
               close_valid, close_nb, indptr0, indices0,
               sensing_now, stale, f_on, f_at, f_in_shape_at, reach, full_fraction, f_valid,
               f_frontier, f_stable, dirs, r, tol, f_in_shape, f_witness, kind, pa, pb,
               holder_idx,
               c_bits_at, c_r2, sx, sy, sz, cell_start, lo, h, dims, c_bits, c_union,
               leader_src, hops_l, parent_l, need_l, hops_f, parent_f, need_f,
               write, alive_idx, max_speed, offsets, message, missed, out, own, fmask, bcast, gpos,
               alive_out):
    """:func:`move_refresh` (the same parameters, ``close_valid`` beside them) and, if
    ``write``, :func:`slots_block` into ``out`` ... ``alive_out`` (one swarm's rows),
    the broadcast being the leader's velocity and ``message``.

    Returns
    -------
    tuple
        :func:`move_refresh`'s results.
    """
    res = move_refresh(pos, shaken, v, dt, draws, noise, path_length, moved, maneuver, sensing,
                       cmd, alive, p_pos, p_alive, k, t_close, t_nb, t_edge, hint, d2, buf,
                       close_idx, close_nb, indptr0, indices0, sensing_now, stale, f_on, f_at,
                       f_in_shape_at, reach, full_fraction, f_valid, f_frontier, f_stable, dirs,
                       r, tol, f_in_shape, f_witness, kind, pa, pb, holder_idx, c_bits_at, c_r2,
                       sx, sy, sz, cell_start, lo, h, dims, c_bits, c_union, leader_src, hops_l,
                       parent_l, need_l, hops_f, parent_f, need_f)
    if write:
        close_changed = res[7]
        idx = res[2] if close_changed else close_idx
        valid = res[4] if close_changed else close_valid
        near = res[3] if close_changed else close_nb
        leader = leader_src[0]
        b = np.empty(4)
        b[0] = v[leader, 0]
        b[1] = v[leader, 1]
        b[2] = v[leader, 2]
        b[3] = message
        slots_block(alive_idx, idx, valid, near, res[0], res[18], res[23], sensing, res[19],
                    res[24], leader, max_speed, offsets, f_frontier, alive, b, missed, out,
                    own, fmask, bcast, gpos, alive_out)
    return res
