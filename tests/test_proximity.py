"""Incremental bookkeeping: Proximity and the env's cached observations equal a fresh computation.

The env recomputes between steps only what the ARs that moved (or switched a
sensor, or died) can change. These tests drive it through such changes and
compare, after every update, with an independent from-scratch computation.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
from scipy.spatial import cKDTree

import swarm_env
import swarm_env.engine.proximity as proximity
import swarm_env.network as network
from swarm_env.engine.proximity import Proximity, close_ars
from swarm_env.geometry import Sphere
from swarm_env.network import build_network


def _sorted_pairs(edges: np.ndarray) -> np.ndarray:
    return edges[np.lexsort((edges[:, 1], edges[:, 0]))]


def _brute_close(pos, alive_idx, k, r_sc):
    """closeARs by a loop: (distance, index) order, distance < 2 r_sc."""
    out = []
    for i in alive_idx:
        d = np.sqrt(((pos[alive_idx] - pos[i]) ** 2).sum(axis=1))
        cand = sorted((d[c], j) for c, j in enumerate(alive_idx) if j != i and d[c] < 2 * r_sc)
        out.append([j for _, j in cand[:k]] + [-1] * (k - len(cand[:k])))
    return np.array(out)


@pytest.mark.parametrize("dense", [True, False])
@pytest.mark.parametrize("with_obstacle", [False, True])
def test_proximity_tracks_moves_and_failures_exactly(dense, with_obstacle, monkeypatch, rng):
    if not dense:
        # The k-d tree with obstacles, the hashed grid without.
        monkeypatch.setattr(proximity, "DENSE_MAX", 0)
        monkeypatch.setattr(proximity, "GRID_MIN", 0)
    obstacles = (Sphere(6.0, (30.0, 30.0, 30.0)),) if with_obstacle else ()
    n, k, r_sc = 70, 8, 12.0
    prox = Proximity(n, r_sc, k, obstacles)
    assert prox.dense is dense
    pos = rng.uniform(0, 60, (n, 3))
    alive = rng.random(n) > 0.1
    alive[0] = True
    n_edge_changes = 0
    for step in range(40):
        # One mover, many movers, nothing, failures/recoveries, coincident ARs.
        movers = [rng.random(n) < 0.015, rng.random(n) < 0.6, np.zeros(n, bool),
                  rng.random(n) < 0.1][step % 4]
        if step % 4 == 3:
            flip = rng.random(n) < 0.05
            flip[0] = False
            alive ^= flip
        pos = pos.copy()
        pos[movers] += rng.normal(scale=2.0, size=(movers.sum(), 3))
        if step == 21:
            pos[5] = pos[6]
        version = prox.edges_version
        prox.update(pos, alive)
        n_edge_changes += prox.edges_version != version
        a = np.flatnonzero(alive)
        ref = build_network(pos, alive, r_sc, obstacles)
        np.testing.assert_array_equal(_sorted_pairs(prox.edges), _sorted_pairs(ref.edges))
        idx, dist = close_ars(pos, a, k, r_sc, cKDTree(pos[a]))
        np.testing.assert_array_equal(prox.close_idx[a], np.where(idx >= 0, idx, -1))
        np.testing.assert_array_equal(idx, _brute_close(pos, a, k, r_sc))
        valid = idx >= 0
        if obstacles:
            r, c = np.nonzero(valid)
            blocked = obstacles[0].segments_blocked(pos[a[r]], pos[idx[r, c]])
            valid[r[blocked], c[blocked]] = False
        np.testing.assert_array_equal(prox.close_valid[a], valid)
        np.testing.assert_array_equal(prox.close_nb[a], valid & (dist < r_sc))
        assert (prox.close_idx[~alive] == -1).all()
    assert n_edge_changes > 5


def test_dense_kernel_matches_the_tree_for_many_movers_and_any_hint(rng):
    # Steps where most ARs move and steps with few, with deaths: the compiled
    # pass equals the k-d tree path; its starting guess (the previous lists)
    # changes only the speed, never the result.
    from swarm_env import _kernels

    n, k, r_sc = 260, 10, 15.0
    prox = Proximity(n, r_sc, k)
    assert prox.dense
    pos = rng.uniform(0, 120, (n, 3))
    alive = np.ones(n, bool)
    for step in range(12):
        movers = rng.random(n) < (0.9 if step % 3 == 0 else 0.01)
        if step % 4 == 2:
            alive[rng.integers(1, n, 5)] = False
        pos = pos.copy()
        pos[movers] += rng.normal(scale=3.0, size=(movers.sum(), 3))
        prox.update(pos, alive)
        a = np.flatnonzero(alive)
        ref = build_network(pos, alive, r_sc)
        np.testing.assert_array_equal(_sorted_pairs(prox.edges), _sorted_pairs(ref.edges))
        idx, dist = close_ars(pos, a, k, r_sc, cKDTree(pos[a]))
        np.testing.assert_array_equal(prox.close_idx[a], idx)
        np.testing.assert_array_equal(prox.close_nb[a], (idx >= 0) & (dist < r_sc))
        assert (prox.close_idx[~alive] == -1).all()
    for hint in (np.full((n, k), -1), rng.integers(-3, n + 3, (n, k))):
        hint = hint.astype(np.int64)
        d2, near = np.empty((n, k)), np.empty((n, k), bool)
        indptr, indices = np.empty(n + 1, np.int32), np.empty(n * n, np.int32)
        _kernels.proximity_all(pos, np.flatnonzero(alive).astype(np.int64), k, prox.t_close,
                               prox.t_nb, prox.t_edge, hint, d2, near, indptr, indices)
        np.testing.assert_array_equal(hint, prox.close_idx)
        np.testing.assert_array_equal(indptr, prox._csr[0])


def test_ties_are_ordered_by_index_in_both_paths(monkeypatch):
    # A cubic lattice: many exactly equal distances.
    g = np.arange(4) * 10.0
    pos = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    alive = np.ones(len(pos), bool)
    dense = Proximity(len(pos), 12.0, 6)
    dense.update(pos, alive)
    monkeypatch.setattr(proximity, "DENSE_MAX", 0)
    monkeypatch.setattr(proximity, "GRID_MIN", 0)  # (without obstacles: the grid)
    tree = Proximity(len(pos), 12.0, 6)
    tree.update(pos, alive)
    ref = _brute_close(pos, np.arange(len(pos)), 6, 12.0)
    np.testing.assert_array_equal(dense.close_idx, ref)
    np.testing.assert_array_equal(tree.close_idx, ref)


def _fresh(env) -> swarm_env.env.StackedObservations:
    """The observations of a copy of ``env`` that recomputes everything from its world state."""
    # (copy.deepcopy(env) would go through EzPickle and rebuild an unreset env.)
    twin = object.__new__(type(env))
    twin.__dict__ = copy.deepcopy(env.__dict__)
    twin.core._reset_derived()
    twin.core.refresh()
    return twin._observations()


def _assert_same_obs(got, want):
    assert list(got.agents) == list(want.agents) and set(want) <= set(got)
    for agent in set(got) - set(want):
        # An AR destroyed this step gets one last, all-zero observation.
        assert all(not arr.any() for arr in got[agent].values())
    for key, arr in want.stacked.items():
        # Bit for bit, so that +0.0 / -0.0 or a float rounding would show.
        np.testing.assert_array_equal(got.stacked[key].view(np.uint32), arr.view(np.uint32), err_msg=key)
    for agent in want:
        for key, arr in want[agent].items():
            np.testing.assert_array_equal(got[agent][key], arr, err_msg=f"{agent} {key}")


def test_incremental_observations_equal_a_fresh_computation(rng):
    env = swarm_env.parallel_env(scenario="small-sphere", n_agents=20, n_reserve=3, coverage_samples=2000,
                                 max_steps=10**6, terminate_on_cover=False)
    obs, _ = env.reset(seed=3)
    _assert_same_obs(obs, _fresh(env))
    kept = []
    for step in range(90):
        act = np.zeros((len(env.agents), 5), np.float32)
        phase = step // 30
        if phase == 0:
            # One mover at a time (Algorithm 1), deploying when it stops.
            mover = 1 + (step // 6) % (len(env.agents) - 1)
            act[mover, :3] = rng.uniform(-1, 1, 3)
            act[mover, 3] = 1.0 if step % 6 == 5 else 0.0
        elif phase == 1:
            act = rng.uniform(-1, 1, act.shape).astype(np.float32)
        else:
            act[:, :3] = rng.uniform(-0.3, 0.3, (len(act), 3))
            act[0, 4] = 1.0  # flock: deployed ARs move too
        obs, *_ = env.step(dict(zip(env.agents, act)))
        kept.append((obs, {k: v.copy() for k, v in obs.stacked.items()}))
        _assert_same_obs(obs, _fresh(env))
        if step in (40, 60):
            # World events between steps (Section 5), observed as evaluate.py does.
            if step == 40:
                env.destroy(["u_4", "u_9"])
            else:
                env.add_agents(2)
            _assert_same_obs(env._observations(), _fresh(env))
    # Earlier observations never changed afterwards, and cannot be edited.
    for old, snap in kept:
        for key, arr in snap.items():
            np.testing.assert_array_equal(old.stacked[key], arr)
        agent = next(iter(old.agents))
        with pytest.raises(ValueError):
            old[agent]["close_rel"][0, 0] = 1.0
        with pytest.raises(ValueError):
            old.stacked["self"][0, 0] = 1.0


def test_dense_and_tree_agree_on_pairs_within_an_ulp_of_r_sc(rng):
    # Pairs placed at r_sc give distances a few ulps either side of it: the
    # dense matrix and cKDTree must make the same neighbour decision on each.
    r_sc, n = 50.0, 200
    u = rng.normal(size=(n // 2, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    base = rng.uniform(-300, 300, (n // 2, 3)) * 10.0
    far = base + r_sc * u
    far += rng.integers(-3, 4, far.shape) * np.spacing(far)
    pos = np.empty((n, 3))
    pos[0::2], pos[1::2] = base, far
    alive = np.ones(n, bool)
    dense = Proximity(n, r_sc, 4)
    dense.update(pos, alive)
    ref = build_network(pos, alive, r_sc)
    np.testing.assert_array_equal(_sorted_pairs(dense.edges), _sorted_pairs(ref.edges))
    linked = {tuple(e) for e in ref.edges.tolist()}
    # Both decisions occur among the crafted pairs, so the test can fail.
    assert 0 < sum((2 * i, 2 * i + 1) in linked for i in range(n // 2)) < n // 2


def _kernel_lists(fn, pos, alive, k, r_sc, hint=None):
    from swarm_env import _kernels

    n = len(pos)
    a = np.flatnonzero(alive).astype(np.int64)
    idx = np.full((n, k), -1, np.int64) if hint is None else hint.copy()
    d2, near = np.empty((n, k)), np.empty((n, k), bool)
    indptr = np.empty(n + 1, np.int32)
    buf = np.empty(len(a) ** 2 if fn is _kernels.proximity_all else 3, np.int32)
    t = (network.sqrt_bound(2 * r_sc), network.sqrt_bound(r_sc), network.edge_bound(r_sc))
    out = fn(pos, a, k, *t, idx, d2, near, indptr, buf)
    indices = buf if out is None else out
    return idx, d2, near, indptr, indices[:indptr[n]]


@pytest.mark.parametrize("layout", ["paper", "sparse", "clustered", "lattice", "spread"])
def test_grid_kernel_equals_all_pairs(layout, rng):
    # The uniform grid (and its hashed fallback for thin swarms) must give the
    # all-pairs kernel's lists and adjacency exactly, ties included.
    from swarm_env import _kernels

    n, k, r_sc = 700, 16, 50.0
    if layout == "paper":
        pos = rng.uniform(0, 70.0 * (n / 100) ** (1 / 3), (n, 3))
    elif layout == "sparse":
        pos = rng.uniform(0, 3000.0, (n, 3))
    elif layout == "clustered":
        pos = rng.normal(0, 5.0, (n, 3)) + rng.integers(0, 4, (n, 1)) * 160.0
    elif layout == "lattice":
        g = np.arange(9) * 25.0
        pos = np.stack(np.meshgrid(g, g, g), -1).reshape(-1, 3)
        n = len(pos)
    else:  # a few ARs very far away: the hashed fallback
        pos = rng.uniform(0, 200.0, (n, 3))
        pos[:5] *= 1e6
    pos[3] = pos[4]  # coincident ARs
    alive = rng.random(n) > 0.1
    hint = rng.integers(-3, n + 3, (n, k)).astype(np.int64)
    ref = _kernel_lists(_kernels.proximity_all, pos, alive, k, r_sc)
    for h in (None, hint):
        got = _kernel_lists(_kernels.proximity_grid, pos, alive, k, r_sc, h)
        for x, y in zip(got, ref):
            np.testing.assert_array_equal(x, y)
    assert ref[4].size > 0


@pytest.mark.parametrize("layout", ["paper", "clustered", "spread"])
@pytest.mark.parametrize("threads", [2, 3])
def test_grid_search_split_over_threads_equals_one_call(layout, threads, rng):
    # A large swarm's cells searched in ranges at once (Proximity._grid_split) must give
    # proximity_grid's lists and adjacency exactly, for any number of ranges.
    from swarm_env import _kernels
    from swarm_env.engine.proximity import Proximity

    n, k, r_sc = 900, 16, 50.0
    if layout == "paper":
        pos = rng.uniform(0, 70.0 * (n / 100) ** (1 / 3), (n, 3))
    elif layout == "clustered":
        pos = rng.normal(0, 5.0, (n, 3)) + rng.integers(0, 4, (n, 1)) * 160.0
    else:  # the hashed fallback
        pos = rng.uniform(0, 200.0, (n, 3))
        pos[:5] *= 1e6
    alive = rng.random(n) > 0.1
    a = np.flatnonzero(alive).astype(np.int64)
    hint = rng.integers(-3, n + 3, (n, k)).astype(np.int64)
    ref = _kernel_lists(_kernels.proximity_grid, pos, alive, k, r_sc, hint)
    prox = Proximity(n, r_sc, k)
    idx, near, indptr = hint.copy(), np.empty((n, k), bool), np.empty(n + 1, np.int32)
    indices = prox._grid_split(pos, a, idx, near, indptr, threads)
    got = (idx, prox._d2_buf, near, indptr, indices[:indptr[n]])
    for x, y in zip(got, ref):
        np.testing.assert_array_equal(x, y)


def test_large_swarm_episode_same_with_and_without_split(monkeypatch):
    # Whole steps of a swarm above SPLIT_MIN: splitting the grid search changes nothing.
    import swarm_env
    from swarm_env import _pool
    from swarm_env.engine.proximity import SPLIT_MIN, Proximity

    n = SPLIT_MIN + 200
    calls = []
    split = Proximity._grid_split
    monkeypatch.setattr(Proximity, "_grid_split", lambda self, *a: calls.append(a[-1]) or split(self, *a))
    runs = []
    for parts in (1, 3):
        monkeypatch.setattr(_pool, "parts", lambda parts=parts: parts)
        env = swarm_env.parallel_env(scenario="paper-sphere", n_agents=n, coverage_samples=2000,
                                     init_extent=70.0 * (n / 100) ** (1 / 3))
        obs, _ = env.reset(seed=4)
        rng = np.random.default_rng(4)
        out = []
        for _ in range(6):
            acts = rng.uniform(-1, 1, (len(env.agents), 5)).astype(np.float32)
            obs, *_ = env.step(dict(zip(env.agents, acts)))
            core = env.unwrapped.core
            out.append((core._prox.close_idx.copy(), core.network.indptr.copy(),
                        core.network.indices.copy(), core.hops_leader.copy(),
                        core.hops_frontier.copy(), core.frontier.frontier.copy(),
                        *(obs.stacked[k].copy() for k in ("close_rel", "close_id", "close_hops",
                                                           "close_flags", "self"))))
        runs.append(out)
    assert calls and set(calls) == {3}  # the second run split every grid search
    for a, b in zip(*runs):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)
