"""shapePts, frontierPts (Section 3.1) and the coverage estimate, against brute force."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_env.engine.frontier import COVER_TOL, CoverageTracker, FrontierMap
from swarm_env.geometry import Box, Shape, Sphere, Union, sense_sphere_directions

R_SC = 50.0


def _brute_frontier(pos, sensing, shape, dirs, r_sc):
    """(n, q) bool by loops: point q of sensing AR i is in the shape and farther than
    r_sc (closed ball, relative tolerance COVER_TOL) from every OTHER sensing AR."""
    n, q = len(pos), len(dirs)
    out = np.zeros((n, q), dtype=bool)
    in_shape = np.zeros((n, q), dtype=bool)
    sens = np.flatnonzero(sensing)
    for i in sens:
        pts = pos[i] + r_sc * dirs
        in_shape[i] = shape.contains(pts)
        others = pos[sens[sens != i]]
        d = np.linalg.norm(pts[:, None, :] - others[None, :, :], axis=2)  # (q, m - 1)
        out[i] = in_shape[i] & ~np.any(d <= r_sc * (1 + COVER_TOL), axis=1)
    return out, in_shape


def _check(fm, pos, sensing, shape, dirs, r_sc=R_SC):
    expected, in_shape = _brute_frontier(pos, sensing, shape, dirs, r_sc)
    np.testing.assert_array_equal(fm.frontier, expected)
    np.testing.assert_array_equal(fm.holders, expected.any(axis=1))
    assert fm.n_frontier == expected.sum()
    assert fm.n_shape_pts == in_shape.sum()
    return expected


@pytest.fixture(scope="module")
def dirs():
    return sense_sphere_directions(20)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_frontier_sparse_random_swarms(seed, dirs):
    rng = np.random.default_rng(seed)
    n = 40
    pos = rng.uniform(-150, 150, size=(n, 3))
    sensing = rng.random(n) < 0.6
    shape = Union([Sphere(120.0), Box((300.0, 60.0, 60.0))])
    fm = FrontierMap(dirs, R_SC, n)
    assert fm.update(pos, sensing, shape)
    expected = _check(fm, pos, sensing, shape, dirs)
    assert expected.any()
    # Non-sensing ARs hold no frontierPts.
    assert not fm.frontier[~sensing].any()


@pytest.mark.parametrize("seed", [0, 1])
def test_frontier_dense_overlapping_swarm(seed, dirs):
    # 150 sensing ARs in a 70 m cube with r_sc = 50 m: every AR has dozens of
    # coverers, more than any fixed nearest-k shortcut looks at.
    rng = np.random.default_rng(seed)
    n = 150
    pos = rng.uniform(0, 70, size=(n, 3))
    sensing = rng.random(n) < 0.9
    shape = Sphere(100.0, (35.0, 35.0, 35.0))
    fm = FrontierMap(dirs, R_SC, n)
    fm.update(pos, sensing, shape)
    expected = _check(fm, pos, sensing, shape, dirs)
    assert 0 < expected.sum() < 0.2 * sensing.sum() * len(dirs)


def test_points_exactly_r_sc_away_are_covered(dirs, rng):
    # Place B so that A's senseSphere point q lies exactly r_sc from B (up to
    # round-off): the closed ball covers it, whichever way the last bit falls.
    shape = Sphere(1000.0)
    for _ in range(20):
        q = rng.integers(len(dirs))
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        pos = np.array([[0.0, 0.0, 0.0], R_SC * (dirs[q] + u)])
        fm = FrontierMap(dirs, R_SC, 2)
        fm.update(pos, np.ones(2, bool), shape)
        assert not fm.frontier[0, q]
        _check(fm, pos, np.ones(2, bool), shape, dirs)


def test_coincident_sensing_ars_cover_each_other(dirs):
    pos = np.zeros((3, 3))
    fm = FrontierMap(dirs, R_SC, 3)
    fm.update(pos, np.array([True, True, False]), Sphere(500.0))
    assert fm.n_frontier == 0
    assert fm.n_shape_pts == 2 * len(dirs)
    # With one of them alone, every point is a frontierPt.
    fm.update(pos, np.array([True, False, False]), Sphere(500.0))
    assert fm.n_frontier == len(dirs)


def test_no_sensing_ar_means_no_frontier(dirs):
    fm = FrontierMap(dirs, R_SC, 4)
    assert fm.update(np.zeros((4, 3)), np.zeros(4, bool), Sphere(10.0))
    assert fm.n_frontier == 0 and fm.n_shape_pts == 0 and not fm.holders.any()


class CountingShape(Shape):
    """A sphere that counts the points it was asked about."""

    def __init__(self, radius):
        self.inner = Sphere(radius)
        self.queries = 0

    def contains(self, points):
        self.queries += len(points)
        return self.inner.contains(points)

    @property
    def bounds(self):
        return self.inner.bounds

    def to_trimesh(self):
        return self.inner.to_trimesh()

    def translated(self, offset):
        return self.inner.translated(offset)


def test_frontier_caching_recomputes_only_on_change(dirs, rng):
    n = 30
    pos = rng.uniform(-80, 80, size=(n, 3))
    sensing = rng.random(n) < 0.5
    shape = CountingShape(100.0)
    fm = FrontierMap(dirs, R_SC, n)
    assert fm.update(pos, sensing, shape)
    _check(fm, pos, sensing, shape.inner, dirs)
    calls, version = shape.queries, fm.version
    # Same state again, and a non-sensing AR moving: nothing recomputed.
    assert not fm.update(pos.copy(), sensing.copy(), shape)
    idle = np.flatnonzero(~sensing)[0]
    pos[idle] += 5.0
    assert not fm.update(pos, sensing, shape)
    assert shape.queries == calls and fm.version == version
    # A sensing AR moving: recomputed, and only its shapePts are re-tested.
    mover = np.flatnonzero(sensing)[0]
    pos[mover] += [3.0, -2.0, 1.0]
    assert fm.update(pos, sensing, shape)
    assert shape.queries == calls + len(dirs)
    _check(fm, pos, sensing, shape.inner, dirs)
    # A sensor switched on: recomputed and correct.
    sensing[idle] = True
    assert fm.update(pos, sensing, shape)
    _check(fm, pos, sensing, shape.inner, dirs)
    assert fm.version > version


@pytest.mark.parametrize("seed, shape", [
    (0, Sphere(110.0)), (1, Sphere(110.0)),
    (0, Box((200.0, 150.0, 120.0))),            # compiled primitives
    (0, Union([Sphere(110.0)])),                # the generic path (contains_sense_points)
])
def test_frontier_reuse_between_updates_equals_brute_force(seed, shape, dirs):
    # Rows are reused point by point (a covered point keeps its witness, a
    # frontierPt is tested only against new coverers): any sequence of
    # switches, moves of sensing and idle ARs, and updates touching few or
    # many ARs must give exactly the brute-force result after every update.
    rng = np.random.default_rng(seed)
    n = 40
    pos = rng.uniform(-70, 70, size=(n, 3))
    sensing = rng.random(n) < 0.5
    fm = FrontierMap(dirs, R_SC, n)
    for step in range(40):
        fm.update(pos, sensing, shape)
        _check(fm, pos, sensing, shape, dirs)
        few = step % 3 == 0  # one AR changes (the affected-rows path), else many
        k = 1 if few else n // 3
        who = rng.choice(n, k, replace=False)
        kind = rng.integers(0, 3, k)
        sensing[who[kind == 0]] ^= True
        pos[who[kind == 1]] += rng.normal(0, 8.0, (int((kind == 1).sum()), 3))
        # Switched on where it moved to: a new coverer in a new place.
        on = who[kind == 2]
        pos[on] += rng.normal(0, 8.0, (len(on), 3))
        sensing[on] = True


def test_invalidate_shape_uses_the_new_shape(dirs, rng):
    n = 25
    pos = rng.uniform(-60, 60, size=(n, 3))
    sensing = np.ones(n, bool)
    fm = FrontierMap(dirs, R_SC, n)
    fm.update(pos, sensing, Sphere(40.0))
    new_shape = Box((200.0, 200.0, 30.0))
    fm.invalidate_shape()
    assert fm.update(pos, sensing, new_shape)
    _check(fm, pos, sensing, new_shape, dirs)


# --------------------------------------------------------------------------- coverage


def _brute_covered(samples, centers, r_sc):
    if len(centers) == 0:
        return np.zeros(len(samples), bool)
    d = np.linalg.norm(samples[:, None, :] - centers[None, :, :], axis=2)
    return (d <= r_sc * (1 + COVER_TOL)).any(axis=1)


def test_coverage_tracker_matches_brute_force_through_updates(rng):
    n = 20
    shape = Sphere(100.0)
    ct = CoverageTracker(shape, R_SC, 3000, np.random.default_rng(3), n)
    assert ct.samples.shape == (3000, 3) and shape.contains(ct.samples).all()
    pos = rng.uniform(-90, 90, size=(n, 3))
    sensing = np.zeros(n, bool)
    for step in range(25):
        # Random sensor switches and moves of sensing and idle ARs.
        flip = rng.random(n) < 0.2
        sensing ^= flip
        movers = rng.random(n) < 0.3
        pos[movers] += rng.normal(scale=10.0, size=(movers.sum(), 3))
        frac = ct.update(pos, sensing)
        expected = _brute_covered(ct.samples, pos[sensing], R_SC)
        np.testing.assert_array_equal(ct.covered, expected, err_msg=f"step {step}")
        assert frac == pytest.approx(expected.mean()) and ct.fraction == frac
        p = expected.mean()
        assert ct.stderr == pytest.approx(np.sqrt(p * (1 - p) / 3000))
    assert 0 < frac < 1


def test_coverage_of_one_ball_at_the_centre_is_r_over_R_cubed():
    ct = CoverageTracker(Sphere(100.0), R_SC, 20_000, np.random.default_rng(0), 1)
    frac = ct.update(np.zeros((1, 3)), np.ones(1, bool))
    assert abs(frac - (R_SC / 100.0) ** 3) < 3 * ct.stderr


def test_coverage_of_a_ball_at_a_box_corner_is_an_eighth_ball():
    box = Box((100.0, 100.0, 100.0), (50.0, 50.0, 50.0))  # [0, 100]^3
    ct = CoverageTracker(box, 30.0, 20_000, np.random.default_rng(1), 1)
    frac = ct.update(np.zeros((1, 3)), np.ones(1, bool))
    expected = (4.0 / 3.0 * np.pi * 30.0**3 / 8.0) / 100.0**3
    assert abs(frac - expected) < 3 * ct.stderr + 1e-4


# ---------------------------------------------------------------- Theorem 1's caveat


def test_denser_grid_finds_a_hole_the_coarse_grid_misses():
    """A coarse Q can report "no frontierPt" while the shape has a hole (Theorem 1 needs Q -> inf).

    A sits at the origin, B at (25, 0, 0), both sensing (r_sc = 50). The shape is a
    ball of radius 28 at (50, 0, 20): it holds A's coarse point (50, 0, 0), which B
    covers, and pokes out of B's ball between B's six coarse points (+-x, +-y, +-z),
    none of which lies in the shape. The grid of 4 angles (6 points) sees one
    shapePt and no frontierPt; the paper's grid of 20 finds the hole.
    """
    pos = np.array([[0.0, 0.0, 0.0], [25.0, 0.0, 0.0]])
    sensing = np.ones(2, bool)
    shape = Sphere(28.0, (50.0, 0.0, 20.0))
    coarse_dirs = sense_sphere_directions(4)
    coarse = FrontierMap(coarse_dirs, R_SC, 2)
    coarse.update(pos, sensing, shape)
    assert coarse.n_shape_pts >= 1 and coarse.n_frontier == 0
    _check(coarse, pos, sensing, shape, coarse_dirs)
    fine_dirs = sense_sphere_directions(20)
    fine = FrontierMap(fine_dirs, R_SC, 2)
    fine.update(pos, sensing, shape)
    assert fine.n_frontier > 0
    _check(fine, pos, sensing, shape, fine_dirs)
    # The hole is real: part of the shape lies outside both balls.
    ct = CoverageTracker(shape, R_SC, 5000, np.random.default_rng(0), 2)
    frac = ct.update(pos, sensing)
    assert frac < 0.95
    assert frac == pytest.approx(_brute_covered(ct.samples, pos, R_SC).mean())


@pytest.mark.parametrize("shape_kind", ["primitive", "mesh"])
def test_frontier_in_parts_equals_one_call(shape_kind, monkeypatch):
    # A large swarm's frontier rows computed in parts at once (the step-by-step path) must
    # equal the one-call update, step after step, moves and switches included.
    import trimesh

    from swarm_env import _pool
    from swarm_env.engine import frontier
    from swarm_env.geometry import MeshShape, Sphere, sense_sphere_directions

    shape = (Sphere(100.0) if shape_kind == "primitive"
             else MeshShape(trimesh.creation.icosphere(subdivisions=3, radius=100.0)))
    n = 120
    rng = np.random.default_rng(8)
    monkeypatch.setattr(frontier, "SPLIT_MIN", 1)
    monkeypatch.setattr(frontier, "SPLIT_ROWS", 1)
    maps = {}
    for parts in (1, 3):
        monkeypatch.setattr(_pool, "parts", lambda parts=parts: parts)
        fm = frontier.FrontierMap(sense_sphere_directions(64), 50.0, n)
        pos = rng.uniform(-90, 90, (n, 3))
        sensing = rng.random(n) < 0.4
        states = []
        for _ in range(5):
            fm.update(pos, sensing, shape)
            states.append((fm.frontier.copy(), fm.in_shape.copy(), fm.n_frontier, fm.n_shape_pts,
                           fm.holder_idx.copy()))
            pos = pos.copy()
            movers = rng.random(n) < 0.2
            pos[movers] += rng.normal(0, 3.0, (movers.sum(), 3))
            sensing = sensing ^ (rng.random(n) < 0.1)
        rng = np.random.default_rng(8)
        maps[parts] = states
    for a, b in zip(maps[1], maps[3]):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)
    assert maps[1][-1][2] > 0
