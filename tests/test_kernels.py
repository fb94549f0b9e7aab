"""The compiled kernels against plain numpy formulations of the same computations.

The env's own tests (frontier, coverage, proximity, observations) compare whole
results with independent computations; these pin each kernel down on the
cases its loop structure makes special (chunk padding, cell borders, ties,
balls outside the sample grid, non-finite input).
"""

from __future__ import annotations

import numba
import numpy as np
import pytest

from swarm_env import _kernels as K
from swarm_env.engine.frontier import COVER_TOL, CoverageTracker
from swarm_env.geometry import Box, Sphere, sense_sphere_directions
from swarm_env.kernels._lanes import PAIR_LUT, cover_mask8, gather8, gather8_packed, settle_kept8
from swarm_env.kernels._simd import HAS_PERMD, PACK_LUT


def test_parse_actions_equals_the_numpy_rules(rng):
    n = 12
    slots = np.array([0, 2, 3, 5, 7, 11])
    arr = rng.uniform(-3, 3, (len(slots), 5))
    arr[0, :3] = [0.1, -0.2, 0.3]  # inside the unit ball: not rescaled
    speed = rng.uniform(0.5, 2.0, n)
    vel, sensor = np.empty((n, 3)), np.empty(n)
    assert K.parse_actions(arr, slots, speed, 0.5, -0.5, vel, sensor) == -1
    c = np.clip(arr, -1, 1)
    v = c[:, :3].copy()
    norm = np.sqrt((v * v).sum(axis=1))
    v[norm > 1] /= norm[norm > 1, None]
    want = np.zeros((n, 3))
    want[slots] = v * speed[slots, None]
    np.testing.assert_array_equal(vel, want)
    want_s = np.zeros(n)
    want_s[slots] = (c[:, 3] > 0.5).astype(float) - (c[:, 3] < -0.5)
    np.testing.assert_array_equal(sensor, want_s)
    arr[3, 4] = np.nan
    assert K.parse_actions(arr, slots, speed, 0.5, -0.5, vel, sensor) == 3


def test_primitive_containment_equals_numpy_on_and_off_the_boundary(rng):
    pts = rng.uniform(-12, 12, (5000, 3))
    pts[:6] = [[10, 0, 0], [0, -10, 0], [0, 0, 10], [5, 5, 5], [-5, 5, -5], [5, -5, 5.0000001]]
    s = Sphere(10.0)
    np.testing.assert_array_equal(s.contains(pts), ((pts - s.center) ** 2).sum(axis=1) <= 100.0)
    b = Box((10.0, 10.0, 10.0))
    lo, hi = b.bounds
    np.testing.assert_array_equal(b.contains(pts), np.all((pts >= lo) & (pts <= hi), axis=1))
    assert s.contains(np.array([[np.nan, 0, 0]])).tolist() == [False]


def test_sense_points_equal_the_broadcast_sum(rng):
    dirs = sense_sphere_directions(20)
    pos = rng.uniform(-50, 50, (9, 3))
    rows = np.array([8, 0, 4])
    got = K.sense_points(pos, rows, dirs, 37.5)
    want = (pos[rows][:, None, :] + 37.5 * dirs[None]).reshape(-1, 3)
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("shape", [Sphere(60.0), Box((200.0, 40.0, 40.0), (30.0, 0.0, 0.0))])
@pytest.mark.parametrize("n_samples", [3000, 1001])  # a last word, and group of 8, partly filled
def test_coverage_counts_equal_brute_force_and_return_to_zero(shape, n_samples, rng):
    r_sc = 25.0
    ct = CoverageTracker(shape, r_sc, n_samples, np.random.default_rng(1), 40)
    pos = rng.uniform(-90, 90, (40, 3))  # some balls reach outside the sample grid
    pos[:3] = ct.samples[:3]             # centred on samples
    pos[3] = ct._lo                      # on the grid's corner
    sensing = rng.random(40) < 0.5
    for _ in range(6):
        ct.update(pos, sensing)
        d2 = ((ct.samples[:, None, :] - pos[sensing][None]) ** 2).sum(axis=-1)
        want = (d2 <= (r_sc * (1 + COVER_TOL)) ** 2).sum(axis=1)
        np.testing.assert_array_equal(ct.count, want)
        assert ct.fraction == np.count_nonzero(want) / len(want)
        flip = rng.random(40) < 0.3
        sensing = sensing ^ flip
        pos = pos.copy()
        pos[~sensing] += rng.normal(scale=5.0, size=(np.count_nonzero(~sensing), 3))
    ct.update(pos, np.zeros(40, bool))
    assert not ct.count.any() and ct.fraction == 0.0


@pytest.mark.parametrize("m", [1, 2, 7, 8, 9, 17, 40])
def test_frontier_rows_equal_brute_force_for_any_number_of_coverers(m, rng):
    r = 10.0
    dirs = sense_sphere_directions(12)
    pos = rng.uniform(-15, 15, (m + 2, 3))
    s_idx = np.arange(1, m + 1)  # slot 0 and the last slot are not sensing
    in_shape = rng.random((m + 2, len(dirs))) < 0.8
    out = np.ones((m + 2, len(dirs)), bool)
    witness = np.full(out.shape, -1, np.int32)
    fresh = np.ones(m, bool)
    K.frontier_rows(pos, s_idx, s_idx, dirs, in_shape, r, COVER_TOL, out, witness, fresh,
                    np.zeros(m + 2, bool))
    for i in s_idx:
        pts = pos[i] + r * dirs
        others = pos[[j for j in s_idx if j != i]]
        if len(others) == 0:
            others = np.full((1, 3), np.inf)
        d2 = ((pts[:, None, :] - others[None]) ** 2).sum(axis=-1)
        covered = (d2 <= (r * (1 + COVER_TOL)) ** 2 * (1 + 1e-12)).any(axis=1)
        np.testing.assert_array_equal(out[i], in_shape[i] & ~covered, err_msg=f"row {i}")
        # A witness per covered shapePt, and it does cover the point.
        w = witness[i]
        assert ((w >= 0) == (in_shape[i] & covered)).all()
        hit = np.flatnonzero(w >= 0)
        assert (((pts[hit] - pos[w[hit]]) ** 2).sum(axis=1) <= (r * (1 + COVER_TOL)) ** 2
                * (1 + 1e-12)).all()
    assert out[0].all() and out[-1].all()  # rows not asked for are left alone


@numba.njit
def _lanes_vs_scalar(ux, uy, uz, dx, dy, dz, dd, two_r, slack, px, py, pz, sid, keep, i, need,
                     reach):
    """(vector, scalar) results of :mod:`swarm_env.kernels._lanes` on every chunk of 8."""
    n = dx.shape[0]
    masks = np.empty((n // 8, 2), np.int64)
    for c0 in range(0, n, 8):
        want = 0
        for k in range(8):
            c = c0 + k
            want |= (two_r * ((ux * dx[c] + uy * dy[c]) + uz * dz[c]) - dd[c] >= slack) << k
        masks[c0 // 8, 0] = cover_mask8(ux, uy, uz, dx, dy, dz, dd, np.uint64(c0), two_r, slack)
        masks[c0 // 8, 1] = want
    got = np.zeros((5, n + 8))
    gid = np.zeros(n + 8, np.int32)
    nc = np.uint64(0)
    for b0 in range(0, n, 8):
        nc = gather8(px, py, pz, sid, keep, np.uint64(b0), 0.5, -1.0, 2.0, np.uint64(i),
                     np.uint8(need), reach, got[0], got[1], got[2], got[3], gid, nc)
    want_l = np.zeros((5, n + 8))
    wid = np.zeros(n + 8, np.int32)
    w = 0
    for b in range(n):
        ex, ey, ez = px[b] - 0.5, py[b] - -1.0, pz[b] - 2.0
        d2 = (ex * ex + ey * ey) + ez * ez
        if d2 <= reach and sid[b] != i and keep[b] >= need:
            want_l[0, w], want_l[1, w], want_l[2, w], want_l[3, w] = ex, ey, ez, d2
            wid[w] = sid[b]
            w += 1
    return masks, np.int64(nc), got, gid, w, want_l, wid


@numba.njit
def _packed_gather(px, py, pz, sid, keep, i, need, reach):
    """The lists of :func:`gather8_packed` over every chunk of 8 (AVX2 only) and their length."""
    n = px.shape[0]
    got = np.zeros((5, n + 8))
    gid = np.zeros(n + 8, np.int32)
    nc = np.uint64(0)
    for b0 in range(0, n, 8):
        nc = gather8_packed(px, py, pz, sid, keep, np.uint64(b0), 0.5, -1.0, 2.0, np.uint64(i),
                            np.uint8(need), reach, got[0], got[1], got[2], got[3], gid, nc,
                            PACK_LUT, PAIR_LUT)
    return got, gid, np.int64(nc)


@pytest.mark.parametrize("need", [0, 1])
def test_lane_kernels_equal_their_scalar_expressions(need, rng):
    n = 64
    dx, dy, dz = (rng.uniform(-20, 20, n) for _ in range(3))
    dd = (dx * dx + dy * dy) + dz * dz
    dd[:4] = [np.inf, np.nan, 0.0, -0.0]
    dx[5] = np.nan
    u = rng.normal(size=3)
    u /= np.linalg.norm(u)
    two_r = 20.0
    # A slack met with equality somewhere: the compare's tie.
    s = two_r * ((u[0] * dx + u[1] * dy) + u[2] * dz) - dd
    slack = float(s[10])
    px, py, pz = (rng.uniform(-15, 15, n) for _ in range(3))
    px[-3:] = np.inf
    py[7] = np.nan
    sid = rng.permutation(n).astype(np.int64)
    keep = (rng.random(n) < 0.5).astype(np.uint8)
    masks, nc, got, gid, w, want, wid = _lanes_vs_scalar(u[0], u[1], u[2], dx, dy, dz, dd, two_r,
                                                        slack, px, py, pz, sid, keep, sid[3], need,
                                                        300.0)
    np.testing.assert_array_equal(masks[:, 0], masks[:, 1])
    assert masks[1, 1] & 4  # the tie (lane 10) counts as covered
    assert nc == w and 0 < w < n
    assert got[:, :w].tobytes() == want[:, :w].tobytes() and (gid[:w] == wid[:w]).all()
    if HAS_PERMD:
        pgot, pgid, pnc = _packed_gather(px, py, pz, sid, keep, sid[3], need, 300.0)
        assert pnc == w
        assert pgot[:, :w].tobytes() == want[:, :w].tobytes() and (pgid[:w] == wid[:w]).all()


@numba.njit
def _settle_rows(ins, wit, out, stab):
    """:func:`settle_kept8` over each row; the work lists, one row each (-1 padded)."""
    q = ins.shape[1]
    work = np.empty(q + 8, np.int64)
    lists = np.full((ins.shape[0], q), -1, np.int64)
    for i in range(ins.shape[0]):
        nw = np.uint64(0)
        for p0 in range(0, q, 8):
            nw = settle_kept8(ins[i], wit[i], out[i], stab, work, np.uint64(p0), np.uint64(q), nw)
        lists[i, :nw] = work[:nw]
    return lists


def test_settle_kept8_equals_the_scalar_rule_and_stays_in_its_row(rng):
    n, q = 9, 21  # q not a multiple of 8: the last chunk of a row is partial
    ins = rng.random((n, q)) < 0.6
    wit = rng.integers(-1, n, (n, q)).astype(np.int32)
    out = rng.random((n, q)) < 0.5
    stab = (rng.random(n) < 0.5).astype(np.int32)
    want_out = out & ins
    want_wit = np.where(ins, wit, -1)
    kept = (wit >= 0) & (stab[np.maximum(wit, 0)] != 0)
    lists = _settle_rows(ins, wit, out, stab)
    np.testing.assert_array_equal(out, want_out)
    np.testing.assert_array_equal(wit, want_wit)
    for i in range(n):
        want = np.flatnonzero(ins[i] & ~kept[i])
        np.testing.assert_array_equal(lists[i, :len(want)], want)
        assert (lists[i, len(want):] == -1).all()


def test_frontier_rows_take_the_same_results_from_strided_arrays(rng):
    # Rows whose points are not contiguous (Fortran order) take the point-by-point
    # path: the same results, step after step.
    n, r = 30, 10.0
    dirs = sense_sphere_directions(40)
    q = len(dirs)
    pos = rng.uniform(-12, 12, (n, 3))
    s_idx = np.flatnonzero(rng.random(n) < 0.7)
    in_shape = rng.random((n, q)) < 0.7
    res = {}
    for order in ("C", "F"):
        out = np.zeros((n, q), bool, order=order)
        witness = np.full((n, q), -1, np.int32, order=order)
        stable = np.zeros(n, bool)
        p = pos.copy()
        g = np.random.default_rng(3)
        for _ in range(4):
            fresh = ~stable[s_idx]
            K.frontier_rows(p, s_idx, s_idx, dirs, np.asarray(in_shape, order=order), r,
                            COVER_TOL, out, witness, fresh, stable)
            stable = g.random(n) < 0.6
            p = p.copy()
            p[~stable] += g.normal(0, 1.0, (np.count_nonzero(~stable), 3))
        res[order] = (out.copy(), witness.copy())
    np.testing.assert_array_equal(res["C"][0], res["F"][0])
    np.testing.assert_array_equal(res["C"][1], res["F"][1])


def test_bfs_parents_are_first_discoverers_from_sorted_sources():
    # 0 - 1 - 3, 0 - 2 - 3, 2 - 4: node 3 is reached from 1 first (scanned before 2).
    edges = [(0, 1), (0, 2), (1, 3), (2, 3), (2, 4)]
    adj = [[] for _ in range(5)]
    for a, b in edges:
        adj[a].append(b)
        adj[b].append(a)
    indptr = np.cumsum([0] + [len(x) for x in adj]).astype(np.int32)
    indices = np.concatenate([sorted(x) for x in adj]).astype(np.int32)
    hops, parent, root = K.bfs(indptr, indices, np.array([0], np.int64))
    assert hops.tolist() == [0, 1, 1, 2, 2]
    assert parent.tolist() == [-1, 0, 0, 1, 2]
    # Two sources: 2 neighbours both; source 3 is searched first and claims it.
    hops, parent, root = K.bfs(indptr, indices, np.array([3, 4], np.int64))
    assert hops.tolist() == [2, 1, 1, 0, 0]
    assert parent.tolist() == [1, 3, 3, -1, -1] and root.tolist() == [3, 3, 3, 3, 4]
    # bfs_changed: the same search, compared with a previous result.
    *same, changed, reached = K.bfs_changed(indptr, indices, np.array([3, 4], np.int64), hops,
                                            parent)
    assert reached == 5
    assert not changed and all((x == y).all() for x, y in zip(same, (hops, parent, root)))
    moved = hops.copy()
    moved[0] = 5
    assert K.bfs_changed(indptr, indices, np.array([3, 4], np.int64), moved, parent)[3]
    other = parent.copy()
    other[2] = 4
    assert K.bfs_changed(indptr, indices, np.array([3, 4], np.int64), hops, other)[3]


@pytest.mark.parametrize("reach", [0.05, 0.15, 0.4, 2.0])
def test_bfs_changed_equals_bfs_whichever_way_each_level_is_searched(reach, rng):
    # Geometric graphs from sparse (several components, isolated nodes) to complete:
    # levels searched down the rows, up them, and both in one search.
    for _ in range(30):
        n = int(rng.integers(1, 120))
        pts = rng.random((n, 3))
        adj = ((pts[:, None] - pts[None]) ** 2).sum(axis=-1) <= reach ** 2
        np.fill_diagonal(adj, False)
        indptr = np.r_[0, np.cumsum(adj.sum(axis=1))].astype(np.int32)
        # (An unused tail, as the proximity kernels leave.)
        indices = np.r_[np.flatnonzero(adj) % n, np.zeros(5, int)].astype(np.int32)
        sources = rng.integers(0, n, int(rng.integers(1, 6)))  # repeats included
        hops, parent, root = K.bfs(indptr, indices, sources)
        old = parent.copy()
        old[0] = 7
        got = K.bfs_changed(indptr, indices, sources, hops, old)
        for a, b in zip(got[:3], (hops, parent, root)):
            np.testing.assert_array_equal(a, b)
        assert got[3] == (old[0] != parent[0]) and got[4] == np.count_nonzero(hops >= 0)
        assert not K.bfs_changed(indptr, indices, sources, hops, parent)[3]


@pytest.mark.parametrize("p_edge", [0.0, 0.02, 0.1])
def test_components_equal_scipy_with_dead_nodes_excluded(p_edge, rng):
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    n = 60
    upper = np.triu(rng.random((n, n)) < p_edge, 1)
    alive = rng.random(n) < 0.8
    # A dead node keeps its edges here: the kernel must not walk through it.
    adj = csr_matrix(upper | upper.T)
    adj.sort_indices()
    labels, count = K.components(adj.indptr, adj.indices, alive)
    live = np.flatnonzero(alive)
    ref_count, ref = connected_components(adj[live][:, live], directed=False)
    assert count == ref_count
    assert (labels[~alive] == -1).all()
    # The same partition: labels map one to one.
    pairs = set(zip(labels[live].tolist(), ref.tolist()))
    assert len(pairs) == count == len({a for a, _ in pairs}) == len({b for _, b in pairs})
    # Numbered by lowest node.
    first = [int(np.flatnonzero(labels == c)[0]) for c in range(count)]
    assert first == sorted(first)


def test_proximity_changes_flags_each_kind_of_change(rng):
    idx = rng.integers(-1, 9, (6, 3)).astype(np.int64)
    nb = rng.random((6, 3)) < 0.5
    indptr = np.array([0, 2, 3, 3, 5, 6, 6], np.int32)
    indices = np.array([1, 3, 0, 0, 4, 3, 99, 99], np.int32)  # entries past indptr[-1] ignored
    old_indices = indices[:6].copy()

    def flags(i2=idx, n2=nb, p2=indptr, x2=indices):
        return K.proximity_changes(i2, idx, n2, nb, p2, indptr, x2, old_indices)

    assert flags() == (False, False)
    i2 = idx.copy()
    i2[5, 2] += 1
    assert flags(i2=i2) == (True, False)
    n2 = nb.copy()
    n2[0, 0] ^= True
    assert flags(n2=n2) == (True, False)
    p2 = indptr.copy()
    p2[2] = 2
    assert flags(p2=p2) == (False, True)
    x2 = indices.copy()
    x2[5] = 2
    assert flags(x2=x2) == (False, True)


def test_record_changes_lists_moved_and_toggled_slots_and_records_them(rng):
    pos = rng.normal(size=(5, 3))
    alive = np.ones(5, bool)
    old_pos = np.full((5, 3), np.nan)
    old_alive = np.zeros(5, bool)
    assert K.record_changes(pos, alive, old_pos, old_alive).tolist() == [0, 1, 2, 3, 4]
    np.testing.assert_array_equal(old_pos, pos)
    assert old_alive.all()
    assert K.record_changes(pos, alive, old_pos, old_alive).tolist() == []
    pos[3, 2] += 1e-12
    alive[1] = False
    assert K.record_changes(pos, alive, old_pos, old_alive).tolist() == [1, 3]
    np.testing.assert_array_equal(old_pos, pos)
    np.testing.assert_array_equal(old_alive, alive)


@pytest.mark.parametrize("shape", [Sphere(10.0, (1.0, -2.0, 0.5)), Box((20.0, 8.0, 12.0), (0.0, 1.0, -1.0))])
def test_sense_point_containment_equals_contains_on_the_points(shape, rng):
    from swarm_env.geometry import Union

    dirs = sense_sphere_directions(20)
    pos = rng.uniform(-15, 15, (30, 3))
    # ARs whose senseSphere touches the boundary: points on it or within rounding.
    pos[:5] = shape.center if isinstance(shape, Sphere) else shape.center + [5.0, 0.0, 0.0]
    rows = np.arange(1, 30, 2).astype(np.int64)
    r = 10.0 if isinstance(shape, Sphere) else 5.0
    want = shape.contains(K.sense_points(pos, rows, dirs, r)).reshape(len(rows), -1)
    np.testing.assert_array_equal(shape.contains_sense_points(pos, rows, dirs, r), want)
    # The generic path (a union) gives the same as the shape on its own.
    np.testing.assert_array_equal(Union([shape]).contains_sense_points(pos, rows, dirs, r), want)
    assert want.any() and not want.all()


def test_sensor_switches_follow_the_numpy_rules(rng):
    for hold in (True, False):
        sensing = rng.random(40) < 0.5
        alive = rng.random(40) < 0.9
        cmd = rng.choice([-1.0, 0.0, 1.0], 40)
        vel = rng.normal(size=(40, 3))
        want_s, want_v = sensing.copy(), vel.copy()
        want_s[cmd < 0] = False
        if hold:
            want_v[want_s] = 0.0
        K.sensors_off(sensing, cmd, vel, hold)
        np.testing.assert_array_equal(sensing, want_s)
        np.testing.assert_array_equal(vel, want_v)
        want_s[cmd > 0] = True
        want_s &= alive
        K.sensors_on(sensing, cmd, alive)
        np.testing.assert_array_equal(sensing, want_s)


def test_sensing_update_reports_switches_and_moves_of_sensing_ars(rng):
    sensing = rng.random(30) < 0.5
    alive = rng.random(30) < 0.9
    now = np.zeros(30, bool)
    s_idx, changed = K.sensing_update(sensing, alive, now, np.zeros(0, np.int64))
    np.testing.assert_array_equal(now, sensing & alive)
    np.testing.assert_array_equal(s_idx, np.flatnonzero(sensing & alive))
    assert changed == (sensing & alive).any()
    # Same set, an idle AR moved: no change; a sensing AR moved: a change.
    idle, on = np.flatnonzero(~now)[0], np.flatnonzero(now)[0]
    assert not K.sensing_update(sensing, alive, now, np.array([idle]))[1]
    assert K.sensing_update(sensing, alive, now, np.array([idle, on]))[1]
    sensing[idle] = True
    alive[idle] = True
    assert K.sensing_update(sensing, alive, now, np.zeros(0, np.int64))[1] and now[idle]
