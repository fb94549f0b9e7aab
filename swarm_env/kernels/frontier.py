"""senseSphere points in the shape (shapePts) and frontierPts, Section 3.1."""

from __future__ import annotations

import numpy as np

from ._bits import LOWEST_BIT
from ._cache import njit
from ._lanes import PAIR_LUT, WIDE, cover_mask8, gather8, gather8_packed, settle_kept8
from ._simd import HAS_PERMD, PACK_LUT
from .records import FrontierState

__all__ = ["frontier_rows", "sense_points", "in_sphere", "in_box", "sense_in_shape", "frontier_affected",
           "frontier_update", "frontier_stats"]


@njit(cache=True, nogil=True, inline="always")
def _put(dx, dy, dz, dd, cid, c, ex, ey, ez, d2, s):
    """Candidate ``c`` of a coverer list: offset, squared distance, slot."""
    dx[c] = ex
    dy[c] = ey
    dz[c] = ez
    dd[c] = d2
    cid[c] = s


@njit(cache=True, nogil=True, inline="always")
def _covers(ux, uy, uz, ex, ey, ez, d2, two_r, slack):
    """Whether the ball (radius r) of a coverer at offset ``e`` (``|e|^2 = d2``) holds point ``r u``."""
    return two_r * ((ux * ex + uy * ey) + uz * ez) - d2 >= slack


@njit(cache=True, nogil=True, inline="always")
def _first_cover(ux, uy, uz, dx, dy, dz, dd, start, nch, two_r, slack):
    """Index of a candidate (among ``0 .. nch``, in chunks of 8) whose ball holds point ``r u``.

    Tests candidate ``start`` first, then chunks of 8 in one vector test each
    (:func:`~swarm_env.kernels._lanes.cover_mask8`, the arithmetic of :func:`_covers`),
    stopping at the first chunk with a hit: its lowest hit, read off the chunk's
    bit mask; ``-1`` if none.
    """
    if start < nch and _covers(ux, uy, uz, dx[start], dy[start], dz[start], dd[start], two_r,
                               slack):
        return start
    # Unsigned indices: numba then skips its negative-index wraparound test.
    eight = np.uint64(8)
    for c0 in range(np.uint64(0), np.uint64(nch), eight):
        hits = cover_mask8(ux, uy, uz, dx, dy, dz, dd, c0, two_r, slack)
        if hits:
            return np.int64(c0) + np.int64(LOWEST_BIT[hits])
    return -1


@njit(cache=True, nogil=True, inline="always")
def _gather(px, py, pz, sid, keep, need, i, xi, yi, zi, reach, dx, dy, dz, dd, cid):
    """The coverers of AR ``i`` (at ``xi, yi, zi``) within ``reach``: the entries ``b`` of
    ``px, py, pz, sid`` (padded to whole chunks of 8 with entries out of reach) with
    ``sid[b] != i`` and ``keep[b] >= need``, in order (eight at a time where the target
    has ``WIDE`` lanes, :func:`~swarm_env.kernels._lanes.gather8`, or AVX2,
    :func:`~swarm_env.kernels._lanes.gather8_packed`), then padded to whole chunks of 8
    with a candidate that covers nothing; returns their count rounded up to the chunk
    (the lists' entries past it are scratch)."""
    nc = np.uint64(0)
    if WIDE:
        for b0 in range(np.uint64(0), np.uint64(px.shape[0]), np.uint64(8)):
            nc = gather8(px, py, pz, sid, keep, b0, xi, yi, zi, i, need, reach, dx, dy, dz, dd,
                         cid, nc)
    elif HAS_PERMD:
        for b0 in range(np.uint64(0), np.uint64(px.shape[0]), np.uint64(8)):
            nc = gather8_packed(px, py, pz, sid, keep, b0, xi, yi, zi, i, need, reach, dx, dy, dz,
                                dd, cid, nc, PACK_LUT, PAIR_LUT)
    else:
        # The same list without a branch: every entry written, the count advanced
        # past the kept ones.
        for b in range(px.shape[0]):
            ex = px[b] - xi
            ey = py[b] - yi
            ez = pz[b] - zi
            d2 = (ex * ex + ey * ey) + ez * ez
            s = sid[b]
            _put(dx, dy, dz, dd, cid, nc, ex, ey, ez, d2, s)
            nc += np.uint64((d2 <= reach) & (s != i) & (keep[b] >= need))
    nch = (nc + np.uint64(7)) // np.uint64(8) * np.uint64(8)
    for c in range(nc, nch):
        _put(dx, dy, dz, dd, cid, c, 0.0, 0.0, 0.0, np.inf, 0)
    return np.int64(nch)


@njit(cache=True, nogil=True)
def frontier_rows(pos, s_idx, rows, dirs, in_shape, r, tol, out, witness, fresh, stable):
    """frontierPts of the sensing ARs ``rows``: shapePts outside every other sensing ball.

    Point ``r d`` of AR i lies in the closed ball (radius ``r``) of AR j at
    offset ``delta = p_j - p_i`` iff ``2 r d.delta - |delta|^2 >= 0`` (with a
    relative tolerance ``tol``): only ARs within ``2 r`` can cover it.

    A row that is not ``fresh`` reuses its previous result point by point:
    a point covered by a ``stable`` witness stays covered, a frontierPt can
    only be covered by a coverer that is not stable (switched on or moved),
    and only a point whose witness left is tested against every coverer.

    Parameters
    ----------
    pos : (n, 3) float64
    s_idx : (m,) int
        Every sensing AR (the possible coverers).
    rows : (r,) int
        The slots to compute (sensing ARs).
    dirs : (q, 3) float64
        Unit senseSphere directions.
    in_shape : (n, q) bool
        Which points are shapePts, per slot.
    out : (n, q) bool, in/out
        frontierPt mask per slot; only ``rows`` are written.
    witness : (n, q) int32, in/out
        Per point, a sensing AR covering it, ``-1`` if none (or not a shapePt).
    fresh : (r,) bool
        Rows to compute from scratch (``out`` and ``witness`` of the others
        hold the last update's result for the same own position and shapePts).
        A fresh row's old witnesses are only tried first, as guesses.
    stable : (n,) bool
        Sensing at the last update and now, at the same position.
    """
    m = s_idx.shape[0]
    q = dirs.shape[0]
    reach = (2.0 * r * (1.0 + tol)) ** 2
    slack = -2.0 * tol * r * r
    two_r = 2.0 * r
    # The sensing ARs' positions, slots and whether they moved, padded to whole chunks
    # of 8 with entries out of every reach (an infinite position).
    mp = (m + 7) // 8 * 8
    px = np.full(mp, np.inf)
    py = np.full(mp, np.inf)
    pz = np.full(mp, np.inf)
    sid = np.zeros(mp, np.int64)
    moved = np.zeros(mp, np.uint8)
    on = np.zeros(pos.shape[0], np.bool_)
    stab = np.empty(pos.shape[0], np.int32)
    for s in range(pos.shape[0]):
        stab[s] = stable[s]
    work = np.empty(q + 8, np.int64)
    # (settle_kept8 reads a row eight points at a time: rows of contiguous points.)
    rows_flat = (in_shape.strides[1] == 1) & (out.strides[1] == 1) & (witness.strides[1] == 4)
    for b in range(m):
        s = np.uint64(s_idx[b])
        on[s] = True
        px[b] = pos[s, 0]
        py[b] = pos[s, 1]
        pz[b] = pos[s, 2]
        sid[b] = s
        moved[b] = not stable[s]
    # The coverers of a row, all of them and those not stable, each gathered only
    # when a point of the row needs that list: most points are settled by their
    # witness.
    dx = np.empty(m + 8)
    dy = np.empty(m + 8)
    dz = np.empty(m + 8)
    dd = np.empty(m + 8)
    cid = np.empty(m + 8, np.int32)
    nx = np.empty(m + 8)
    ny = np.empty(m + 8)
    nz = np.empty(m + 8)
    nd = np.empty(m + 8)
    nid = np.empty(m + 8, np.int32)
    for a in range(rows.shape[0]):
        i = np.uint64(rows[a])
        any_in = False
        for p in range(q):
            any_in |= in_shape[i, p]
        if not any_in:  # no shapePt (an AR outside the shape): nothing to test
            for p in range(q):
                out[i, p] = False
                witness[i, p] = -1
            continue
        xi, yi, zi = pos[i, 0], pos[i, 1], pos[i, 2]
        nch = -1  # not gathered yet
        nnh = -1
        redo = fresh[a]
        # The candidate that covered the previous point: consecutive
        # senseSphere points are neighbours on the sphere, so it most often
        # covers this one too.
        last = 0
        if WIDE and rows_flat and not redo:
            # A row whose own position and shapePts are unchanged: most points keep
            # their result (a stable witness); the others are listed eight at a time,
            # without a branch per point, then searched in order.
            insr = in_shape[i]
            witr = witness[i]
            outr = out[i]
            nw = np.uint64(0)
            for p0 in range(np.uint64(0), np.uint64(q), np.uint64(8)):
                nw = settle_kept8(insr, witr, outr, stab, work, p0, np.uint64(q), nw)
            for t in range(nw):
                p = np.uint64(work[t])
                ux = dirs[p, 0]
                uy = dirs[p, 1]
                uz = dirs[p, 2]
                if witr[p] < 0:
                    # A frontierPt: only a new coverer can have covered it.
                    if nnh < 0:
                        nnh = _gather(px, py, pz, sid, moved, np.uint8(1), i, xi, yi, zi,
                                      reach, nx, ny, nz, nd, nid)
                    c = _first_cover(ux, uy, uz, nx, ny, nz, nd, nnh, nnh, two_r, slack)
                    if c >= 0:
                        outr[p] = False
                        witr[p] = nid[c]
                    continue
                if nch < 0:
                    nch = _gather(px, py, pz, sid, moved, np.uint8(0), i, xi, yi, zi, reach,
                                  dx, dy, dz, dd, cid)
                c = _first_cover(ux, uy, uz, dx, dy, dz, dd, last, nch, two_r, slack)
                if c >= 0:
                    last = c
                    outr[p] = False
                    witr[p] = cid[c]
                else:
                    outr[p] = True
                    witr[p] = -1
            continue
        for p in range(q):
            if not in_shape[i, p]:
                out[i, p] = False
                witness[i, p] = -1
                continue
            ux = dirs[p, 0]
            uy = dirs[p, 1]
            uz = dirs[p, 2]
            w = witness[i, p]
            if redo:
                # The point's last witness, as a first guess: after a small
                # move (flocking) it mostly still covers the point.
                if w >= 0 and w != i and on[np.uint64(w)]:
                    wu = np.uint64(w)
                    ex = pos[wu, 0] - xi
                    ey = pos[wu, 1] - yi
                    ez = pos[wu, 2] - zi
                    if _covers(ux, uy, uz, ex, ey, ez, (ex * ex + ey * ey) + ez * ez, two_r,
                               slack):
                        out[i, p] = False
                        continue
            else:
                if w >= 0 and stable[np.uint64(w)]:
                    continue
                if w < 0:
                    # A frontierPt: only a new coverer can have covered it.
                    if nnh < 0:
                        nnh = _gather(px, py, pz, sid, moved, np.uint8(1), i, xi, yi, zi,
                                      reach, nx, ny, nz, nd, nid)
                    c = _first_cover(ux, uy, uz, nx, ny, nz, nd, nnh, nnh, two_r, slack)
                    if c >= 0:
                        out[i, p] = False
                        witness[i, p] = nid[c]
                    continue
            if nch < 0:
                nch = _gather(px, py, pz, sid, moved, np.uint8(0), i, xi, yi, zi, reach,
                              dx, dy, dz, dd, cid)
            c = _first_cover(ux, uy, uz, dx, dy, dz, dd, last, nch, two_r, slack)
            if c >= 0:
                last = c
                out[i, p] = False
                witness[i, p] = cid[c]
            else:
                out[i, p] = True
                witness[i, p] = -1


@njit(cache=True, nogil=True)
def sense_points(pos, rows, dirs, r):
    """(len(rows) * q, 3): the senseSphere points ``pos[i] + r * dirs`` of each AR in ``rows``."""
    q = dirs.shape[0]
    out = np.empty((rows.shape[0] * q, 3))
    for a in range(rows.shape[0]):
        i = rows[a]
        for p in range(q):
            for c in range(3):
                out[a * q + p, c] = pos[i, c] + r * dirs[p, c]
    return out


@njit(cache=True, nogil=True)
def in_sphere(pts, center, r2):
    """(m,) bool: ``|p - center|^2 <= r2``."""
    out = np.empty(pts.shape[0], np.bool_)
    for s in range(pts.shape[0]):
        dx = pts[s, 0] - center[0]
        dy = pts[s, 1] - center[1]
        dz = pts[s, 2] - center[2]
        out[s] = (dx * dx + dy * dy) + dz * dz <= r2
    return out


@njit(cache=True, nogil=True)
def in_box(pts, lo, hi):
    """(m,) bool: ``lo <= p <= hi`` in every coordinate."""
    out = np.empty(pts.shape[0], np.bool_)
    for s in range(pts.shape[0]):
        out[s] = ((lo[0] <= pts[s, 0]) & (pts[s, 0] <= hi[0]) & (lo[1] <= pts[s, 1])
                  & (pts[s, 1] <= hi[1]) & (lo[2] <= pts[s, 2]) & (pts[s, 2] <= hi[2]))
    return out


@njit(cache=True, nogil=True)
def sense_in_shape(pos, rows, dirs, r, kind, a, b):
    """(len(rows), q) bool: which senseSphere points (as :func:`sense_points`) of each AR in
    ``rows`` lie in a primitive: ``kind`` 1, :func:`in_sphere` (centre ``a``, squared radius
    ``b[0]``); 2, :func:`in_box` (corners ``a``, ``b``)."""
    q = dirs.shape[0]
    out = np.empty((rows.shape[0], q), np.bool_)
    # The offsets ``r * dirs`` once (the same products for every AR), and one loop nest
    # per kind: a branch inside the loops kept them from vectorising.
    ox = np.empty(q)
    oy = np.empty(q)
    oz = np.empty(q)
    for p in range(q):
        ox[p] = r * dirs[p, 0]
        oy[p] = r * dirs[p, 1]
        oz[p] = r * dirs[p, 2]
    if kind == 1:
        ax, ay, az, r2 = a[0], a[1], a[2], b[0]
        for c in range(rows.shape[0]):
            i = rows[c]
            xi, yi, zi = pos[i, 0], pos[i, 1], pos[i, 2]
            for p in range(q):
                dx = (xi + ox[p]) - ax
                dy = (yi + oy[p]) - ay
                dz = (zi + oz[p]) - az
                out[c, p] = (dx * dx + dy * dy) + dz * dz <= r2
    else:
        lx, ly, lz, hx, hy, hz = a[0], a[1], a[2], b[0], b[1], b[2]
        for c in range(rows.shape[0]):
            i = rows[c]
            xi, yi, zi = pos[i, 0], pos[i, 1], pos[i, 2]
            for p in range(q):
                x = xi + ox[p]
                y = yi + oy[p]
                z = zi + oz[p]
                out[c, p] = ((lx <= x) & (x <= hx) & (ly <= y) & (y <= hy)
                             & (lz <= z) & (z <= hz))
    return out


@njit(cache=True, nogil=True)
def frontier_affected(pos, sensing, on, at, in_shape_at, s_idx, reach, full_fraction, valid,
                      frontier, stable):
    """Which sensing ARs' frontierPts a change of the sensing set can have changed.

    A frontierPt of AR i lies at distance r_sc from i, so only sensing ARs
    within 2 r_sc of i (``d2 <= reach``), before or after the change, can cover
    or uncover it. Clears the rows of ARs that stopped sensing and records the
    new sensing set and positions in ``on`` / ``at``.

    Parameters
    ----------
    pos : (n, 3) float64
    sensing : (n,) bool
    on : (n,) bool, in/out
        The sensing set of the last update.
    at : (n, 3) float64, in/out
        Positions of the last update.
    in_shape_at : (n, 3) float64
        Where each row's shapePts were computed.
    s_idx : (m,) int
        ``sensing.nonzero()[0]``.
    valid : bool
        False: every sensing AR is affected.
    frontier : (n, q) bool, in/out
    stable : (n,) bool, out
        Sensing at the last update and now, at the same position (and ``valid``).

    Returns
    -------
    rows : (r,) int64
        Affected sensing ARs.
    stale : (r,) bool
        Whose shapePts need recomputing (they moved since).
    fresh : (r,) bool
        Whose frontierPts cannot be reused point by point (not stable).
    """
    n = pos.shape[0]
    m = s_idx.shape[0]
    cx = np.empty(2 * n)
    cy = np.empty(2 * n)
    cz = np.empty(2 * n)
    nc = 0
    n_changed = 0
    for i in range(n):
        was, now = on[i], sensing[i]
        if not (was or now):
            stable[i] = False
            continue
        moved = was and now and (at[i, 0] != pos[i, 0] or at[i, 1] != pos[i, 1]
                                 or at[i, 2] != pos[i, 2])
        if was and (moved or not now):
            cx[nc], cy[nc], cz[nc] = at[i, 0], at[i, 1], at[i, 2]
            nc += 1
        if now and (moved or not was):
            cx[nc], cy[nc], cz[nc] = pos[i, 0], pos[i, 1], pos[i, 2]
            nc += 1
        if moved or was != now:
            n_changed += 1
        stable[i] = valid and was and now and not moved
        if was and not now:
            for p in range(frontier.shape[1]):
                frontier[i, p] = False
    everything = (not valid) or n_changed > full_fraction * max(m, 1)
    rows = np.empty(m, np.int64)
    nr = 0
    for a in range(m):
        i = s_idx[a]
        hit = everything
        if not hit:
            for c in range(nc):
                dx = pos[i, 0] - cx[c]
                dy = pos[i, 1] - cy[c]
                dz = pos[i, 2] - cz[c]
                if (dx * dx + dy * dy) + dz * dz <= reach:
                    hit = True
                    break
        if hit:
            rows[nr] = i
            nr += 1
    for i in range(n):
        on[i] = sensing[i]
    for a in range(m):
        i = s_idx[a]
        at[i, 0], at[i, 1], at[i, 2] = pos[i, 0], pos[i, 1], pos[i, 2]
    rows = rows[:nr].copy()
    stale = np.empty(nr, np.bool_)
    fresh = np.empty(nr, np.bool_)
    for a in range(nr):
        i = rows[a]
        stale[a] = (in_shape_at[i, 0] != pos[i, 0] or in_shape_at[i, 1] != pos[i, 1]
                    or in_shape_at[i, 2] != pos[i, 2])
        fresh[a] = stale[a] or not stable[i]
    return rows, stale, fresh


@njit(cache=True, nogil=True)
def frontier_update(pos, s_idx, fr, holders):
    """One frontier update for a primitive shape: :func:`frontier_affected`, the
    shapePts of the ARs that moved, :func:`frontier_rows` and :func:`frontier_stats`.

    Parameters
    ----------
    pos : (n, 3) float64
    s_idx : (m,) int
        The sensing ARs, increasing (``fr.sensing_now.nonzero()[0]``).
    fr : FrontierState
        Or the plain tuple of its fields (a call from Python): the arguments of
        the four kernels by name, the sensing set being ``fr.sensing_now`` and
        the primitive ``fr.kind``, ``fr.pa``, ``fr.pb`` (as :func:`sense_in_shape`
        takes it); ``fr.stale`` and ``fr.holder_idx`` are not read.
    holders : (n,) bool, out
        As :func:`frontier_stats`.

    Returns
    -------
    n_front, n_shape, holder_idx : as :func:`frontier_stats`
    """
    fr = FrontierState(*fr)
    dirs, r = fr.dirs, fr.r
    in_shape, in_shape_at = fr.in_shape, fr.in_shape_at
    frontier = fr.frontier
    rows, stale, fresh = frontier_affected(pos, fr.sensing_now, fr.on, fr.at, in_shape_at, s_idx,
                                           fr.reach, fr.full_fraction, fr.valid, frontier,
                                           fr.stable)
    ns = 0
    for a in range(rows.shape[0]):
        ns += stale[a]
    if ns:
        srows = np.empty(ns, np.int64)
        c = 0
        for a in range(rows.shape[0]):
            if stale[a]:
                srows[c] = rows[a]
                c += 1
        inside = sense_in_shape(pos, srows, dirs, r, fr.kind, fr.pa, fr.pb)
        for c in range(ns):
            i = srows[c]
            for p in range(dirs.shape[0]):
                in_shape[i, p] = inside[c, p]
            in_shape_at[i, 0] = pos[i, 0]
            in_shape_at[i, 1] = pos[i, 1]
            in_shape_at[i, 2] = pos[i, 2]
    if rows.shape[0]:
        frontier_rows(pos, s_idx, rows, dirs, in_shape, r, fr.tol, frontier, fr.witness, fresh,
                      fr.stable)
    return frontier_stats(frontier, in_shape, s_idx, holders)


@njit(cache=True, nogil=True)
def frontier_stats(frontier, in_shape, s_idx, holders):
    """Counts over the sensing ARs ``s_idx`` (increasing; only they hold frontierPts).

    Fills ``holders`` (n,) bool (any frontierPt).

    Returns
    -------
    n_front, n_shape : int
        frontierPts, and shapePts of ``s_idx``.
    holder_idx : (h,) int64
        The holders, increasing.
    """
    holders[:] = False
    idx = np.empty(s_idx.shape[0], np.int64)
    nh = 0
    n_front = 0
    n_shape = 0
    for a in range(s_idx.shape[0]):
        i = s_idx[a]
        c = 0
        for p in range(frontier.shape[1]):
            c += frontier[i, p]
            n_shape += in_shape[i, p]
        holders[i] = c > 0
        idx[nh] = i
        nh += c > 0
        n_front += c
    return n_front, n_shape, idx[:nh].copy()
