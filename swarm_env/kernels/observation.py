"""Observation rows written in the schema's layout."""

from __future__ import annotations

import math

import numpy as np

from ._cache import njit
from .records import CloseInputs

__all__ = ["close_block", "slots_block", "frontier_block", "perturb_close", "perturb_vectors"]


@njit(cache=True, nogil=True)
def close_block(rows, dest, ci, out, own):
    """Fill the close block and the (r, 5) self block of the observations.

    Per observer, contiguous segments in the order of the schema's close block
    (``swarm_env.schema``): relative positions of the k closeARs (k, 3), mask
    (k,), ids (k,), hops (k, 2), flags (k, 5) = [neighbour, sensing, my
    leader-tree parent, my frontier-tree parent, leader], then the two BFS
    parents' relative positions (2, 3) and ids (2,). Padding (and a closeAR
    out of line of sight): zeros, id and hops -1.

    Parameters
    ----------
    rows : (r,) int
        Observing AR slots.
    dest : (r,) int
        Row of ``out`` and ``own`` that observer ``rows[a]`` is written to
        (``arange(r)`` for a compact block, ``rows`` for a block over all slots).
    ci : CloseInputs
        Or the plain tuple of its fields (a call from Python): the closeAR
        lists (a closeAR not ``close_valid``, out of line of sight, is shown as
        padding), BFS hops and parents, sensing, the leader's slot, max speeds
        and ``offsets``, the start of each close key in a row
        (``ObsLayout.offsets("close")``).
    out : (r, offsets[-1]) float32, out
        The close block, one key after another.
    own : (r, 5) float32, out
        The self block: hops to the leader, hops to the nearest frontier
        holder, sensing, is leader, max speed.
    """
    ci = CloseInputs(*ci)
    close_idx, close_valid, nbr, pos = ci.close_idx, ci.close_valid, ci.nbr, ci.pos
    hops_leader, hops_frontier, sensing = ci.hops_leader, ci.hops_frontier, ci.sensing
    parent_leader, parent_frontier, leader = ci.parent_leader, ci.parent_frontier, ci.leader
    max_speed, offsets = ci.max_speed, ci.offsets
    k = close_idx.shape[1]
    # Unsigned indices (a slot once known to be one): numba then skips its
    # negative-index wraparound test on every access.
    o_mask, o_id, o_hops, o_flags, o_prel, o_pid = (np.uint64(offsets[1]), np.uint64(offsets[2]),
                                                    np.uint64(offsets[3]), np.uint64(offsets[4]),
                                                    np.uint64(offsets[5]), np.uint64(offsets[6]))
    one = np.float32(1.0)
    zero = np.float32(0.0)
    u1, u2, u3, u4, u5 = np.uint64(1), np.uint64(2), np.uint64(3), np.uint64(4), np.uint64(5)
    for r in range(rows.shape[0]):
        i = np.uint64(rows[r])
        a = np.uint64(dest[r])
        o = out[a]  # the observer's row: one index per write
        p0 = parent_leader[i]
        p1 = parent_frontier[i]
        xi, yi, zi = pos[i, 0], pos[i, 1], pos[i, 2]
        own[a, 0] = hops_leader[i]
        own[a, 1] = hops_frontier[i]
        own[a, 2] = 1.0 if sensing[i] else 0.0
        own[a, 3] = 1.0 if rows[r] == leader else 0.0
        own[a, 4] = max_speed[i]
        for c in range(np.uint64(k)):
            j = close_idx[i, c] if close_valid[i, c] else -1
            f = o_flags + u5 * c
            if j >= 0:
                ju = np.uint64(j)
                o[u3 * c] = pos[ju, 0] - xi
                o[u3 * c + u1] = pos[ju, 1] - yi
                o[u3 * c + u2] = pos[ju, 2] - zi
                o[o_mask + c] = one
                o[o_hops + u2 * c] = hops_leader[ju]
                o[o_hops + u2 * c + u1] = hops_frontier[ju]
                o[f + u1] = one if sensing[ju] else zero
                o[f + u2] = one if j == p0 else zero
                o[f + u3] = one if j == p1 else zero
                o[f + u4] = one if j == leader else zero
            else:
                o[u3 * c] = zero
                o[u3 * c + u1] = zero
                o[u3 * c + u2] = zero
                o[o_mask + c] = zero
                o[o_hops + u2 * c] = -one
                o[o_hops + u2 * c + u1] = -one
                o[f + u1] = zero
                o[f + u2] = zero
                o[f + u3] = zero
                o[f + u4] = zero
            o[o_id + c] = j
            o[f] = one if nbr[i, c] else zero
        for c in range(2):
            j = p0 if c == 0 else p1
            b = o_prel + np.uint64(3 * c)
            if j >= 0:
                ju = np.uint64(j)
                o[b] = pos[ju, 0] - xi
                o[b + u1] = pos[ju, 1] - yi
                o[b + u2] = pos[ju, 2] - zi
            else:
                o[b] = zero
                o[b + u1] = zero
                o[b + u2] = zero
            o[o_pid + np.uint64(c)] = j


@njit(cache=True, nogil=True)
def slots_block(rows, ci, frontier, alive_in, broadcast, missed, out, own, fmask, bcast, gpos,
                alive):
    """Every slot's observation rows: :func:`close_block` for the alive ARs ``rows``, zeros for
    the other slots.

    Parameters
    ----------
    rows : (m,) int
        The alive ARs (``alive_in.nonzero()[0]``).
    ci : CloseInputs
        As :func:`close_block`.
    frontier : (n, q) bool
    alive_in : (n,) bool
    broadcast : (4,) float64
        The leader's broadcast, shown to every alive AR but those ``missed`` (n,) bool.
    out, own : (n, W), (n, 5) float32, out
        As :func:`close_block`, one row per slot.
    fmask : (n, q) float32, out
    bcast : (n, 4) float32, out
    gpos : (n, 3) float32, out
        The leader's position in its row, zeros elsewhere.
    alive : (n,) bool, out
    """
    # (close_block gets the plain tuple, as from Python: one signature, one compilation.)
    close_block(rows, rows, ci, out, own)
    record = CloseInputs(*ci)
    leader, pos = record.leader, record.pos
    q = frontier.shape[1]
    one = np.float32(1.0)
    zero = np.float32(0.0)
    for i in range(np.uint64(alive_in.shape[0])):
        here = alive_in[i]
        alive[i] = here
        # One point loop per case: no test of ``here`` per point.
        if here:
            for p in range(np.uint64(q)):
                fmask[i, p] = one if frontier[i, p] else zero
        else:
            for p in range(np.uint64(q)):
                fmask[i, p] = zero
        shown = here and not missed[i]
        for c in range(4):
            bcast[i, c] = broadcast[c] if shown else 0.0
        for c in range(3):
            gpos[i, c] = 0.0
        if not here:
            for c in range(out.shape[1]):
                out[i, c] = 0.0
            for c in range(own.shape[1]):
                own[i, c] = 0.0
    if rows.shape[0] and rows[0] == leader:
        for c in range(3):
            gpos[leader, c] = pos[leader, c]


@njit(cache=True, nogil=True)
def frontier_block(frontier, rows, template, out):
    """Fill the (r, q, 4) frontier block: relative frontierPt vectors (3) and mask.

    Parameters
    ----------
    frontier : (n, q) bool
        frontierPt mask per slot.
    rows : (r,) int
        Observing AR slots.
    template : (q, 3) float32
        ``r_sc`` times the senseSphere directions.
    out : (r, q, 4) float32, out
    """
    q = template.shape[0]
    for a in range(rows.shape[0]):
        i = rows[a]
        for p in range(q):
            if frontier[i, p]:
                out[a, p, 0] = template[p, 0]
                out[a, p, 1] = template[p, 1]
                out[a, p, 2] = template[p, 2]
                out[a, p, 3] = 1.0
            else:
                out[a, p, 0] = 0.0
                out[a, p, 1] = 0.0
                out[a, p, 2] = 0.0
                out[a, p, 3] = 0.0


@njit(cache=True, nogil=True)
def _perturb(x, y, z, g, sr, sb):
    """The measured ``(x, y, z)``: range error ``sr * g[0]``, bearing tilt ``sb * g[1:4]``.

    The tilt is ``g[1:4]`` projected on the plane normal to the true
    direction, so the direction moves by ``atan(sb |g_perp|)``: about ``sb``
    radians of std per tangent axis for small ``sb``. The range is folded at
    zero (a distance is never negative). A zero vector (padding) stays zero.
    """
    d = math.sqrt((x * x + y * y) + z * z)
    if d == 0.0:
        return 0.0, 0.0, 0.0
    ux, uy, uz = x / d, y / d, z / d
    gu = (g[1] * ux + g[2] * uy) + g[3] * uz
    wx = ux + sb * (g[1] - gu * ux)
    wy = uy + sb * (g[2] - gu * uy)
    wz = uz + sb * (g[3] - gu * uz)
    wn = math.sqrt((wx * wx + wy * wy) + wz * wz)
    dm = abs(d + sr * g[0]) / wn
    return wx * dm, wy * dm, wz * dm


@njit(cache=True, nogil=True)
def perturb_close(rows, dest, offsets, k, noise, sr, sb, out):
    """Sensing error on the relative positions of a close block written by :func:`close_block`.

    Each shown closeAR's ``close_rel`` gets the error ``noise[i, c]`` of its
    column; a BFS parent's ``parents_rel`` is the same measurement as its
    closeAR column when it is one (one reading per neighbour and step), else
    it gets ``noise[i, k + tree]``.

    Parameters
    ----------
    rows, dest : (r,) int
        Observer slots and their rows of ``out`` (as :func:`close_block`).
    offsets : (8,) int64
    k : int
        closeAR columns.
    noise : (n, k + 2, 4) float64
        Standard normal draws per observer slot: range, then the 3 bearing components.
    sr, sb : float
        Range std (metres) and bearing std (radians).
    out : (r, offsets[-1]) float32, in/out
    """
    o_mask, o_id, o_prel, o_pid = offsets[1], offsets[2], offsets[5], offsets[6]
    for r in range(rows.shape[0]):
        i = rows[r]
        a = dest[r]
        for c in range(k):
            if out[a, o_mask + c] != 0.0:
                x, y, z = _perturb(float(out[a, 3 * c]), float(out[a, 3 * c + 1]),
                                   float(out[a, 3 * c + 2]), noise[i, c], sr, sb)
                out[a, 3 * c] = x
                out[a, 3 * c + 1] = y
                out[a, 3 * c + 2] = z
        for t in range(2):
            pid = out[a, o_pid + t]
            if pid < 0.0:
                continue
            col = -1
            for c in range(k):
                if out[a, o_mask + c] != 0.0 and out[a, o_id + c] == pid:
                    col = c
                    break
            b = o_prel + 3 * t
            if col >= 0:
                out[a, b] = out[a, 3 * col]
                out[a, b + 1] = out[a, 3 * col + 1]
                out[a, b + 2] = out[a, 3 * col + 2]
            else:
                x, y, z = _perturb(float(out[a, b]), float(out[a, b + 1]), float(out[a, b + 2]),
                                   noise[i, k + t], sr, sb)
                out[a, b] = x
                out[a, b + 1] = y
                out[a, b + 2] = z


@njit(cache=True, nogil=True)
def perturb_vectors(vec, rows, noise, sr, sb):
    """Sensing error on (r, m, 3) relative vectors in place (frontierPt vectors).

    Parameters
    ----------
    vec : (r, m, 3) float32, in/out
        Zero vectors (no frontierPt) stay zero.
    rows : (r,) int
        Slot of each row, indexing ``noise``.
    noise : (n, m, 4) float64
        Standard normal draws: range, then the 3 bearing components.
    sr, sb : float
    """
    for a in range(rows.shape[0]):
        i = rows[a]
        for p in range(vec.shape[1]):
            x, y, z = _perturb(float(vec[a, p, 0]), float(vec[a, p, 1]), float(vec[a, p, 2]),
                               noise[i, p], sr, sb)
            vec[a, p, 0] = x
            vec[a, p, 1] = y
            vec[a, p, 2] = z
