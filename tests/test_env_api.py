"""The ParallelEnv and AEC API: PettingZoo tests, determinism, pickling, semantics of the spec."""

from __future__ import annotations

import pickle
import warnings

import networkx as nx
import numpy as np
import pytest
import trimesh
from gymnasium import spaces
from pettingzoo.test import api_test, parallel_api_test

import swarm_env
from swarm_env.config import scenario_names
from swarm_env.engine.frontier import COVER_TOL
from swarm_env.geometry import Box, MeshShape, Sphere

# Warnings parallel_api_test raises when the agent bookkeeping is wrong.
API_WARNINGS = ("Live agent was not given", "was dead last turn", "No agents present")


def _api_warnings(caught):
    return [str(w.message) for w in caught if any(s in str(w.message) for s in API_WARNINGS)]


@pytest.fixture(scope="module")
def mesh_shape_path(tmp_path_factory):
    """A watertight 60 m icosphere (STL), as a user would pass a mesh file."""
    path = tmp_path_factory.mktemp("env_mesh") / "ball.stl"
    trimesh.creation.icosphere(subdivisions=3, radius=60.0).export(path)
    return str(path)


# ----------------------------------------------------------------- PettingZoo tests


@pytest.mark.parametrize("scenario", scenario_names())
def test_parallel_api_test_every_scenario(scenario):
    env = swarm_env.parallel_env(scenario=scenario, coverage_samples=1000)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        parallel_api_test(env, num_cycles=25)
    assert not _api_warnings(caught)


@pytest.mark.parametrize("extra", [
    dict(max_steps=12),                                    # the episode ends inside the test
    dict(failures=[(2.0, 3), (4.0, 5), (4.0, 7)]),         # ARs destroyed mid-episode
    dict(obstacles=[Box((10.0, 10.0, 10.0), (35.0, 35.0, 35.0))]),
    dict(init="rendezvoused", station_noise=True),
], ids=["truncation", "failures", "obstacle", "rendezvoused"])
def test_parallel_api_test_variants(extra):
    env = swarm_env.parallel_env(scenario="small-sphere", n_agents=15, coverage_samples=1000, **extra)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        parallel_api_test(env, num_cycles=25)
    assert not _api_warnings(caught)


def test_parallel_api_test_mesh_file_shape(mesh_shape_path):
    env = swarm_env.parallel_env(shape=mesh_shape_path, n_agents=40, coverage_samples=1000)
    assert isinstance(env.shape, MeshShape)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        parallel_api_test(env, num_cycles=25)
    assert not _api_warnings(caught)


# api_test warns that Dict observations are not plain arrays: expected for this env.
AEC_FILTERS = [pytest.mark.filterwarnings("ignore:Observation is not a NumPy array"),
               pytest.mark.filterwarnings("ignore:Observation space for each agent probably")]


@pytest.mark.parametrize("scenario", scenario_names())
@AEC_FILTERS[0]
@AEC_FILTERS[1]
def test_aec_api_test_every_scenario(scenario):
    env = swarm_env.env(scenario=scenario, n_agents=8, coverage_samples=500)
    api_test(env, num_cycles=10)


@AEC_FILTERS[0]
@AEC_FILTERS[1]
def test_aec_api_test_mesh_file_shape_and_failures(mesh_shape_path):
    api_test(swarm_env.env(shape=mesh_shape_path, n_agents=8, coverage_samples=500), num_cycles=10)
    api_test(swarm_env.env(scenario="small-sphere", n_agents=8, coverage_samples=500,
                           failures=[(2.0, 2), (3.0, 6)], max_steps=6), num_cycles=10)


# ----------------------------------------------------------------- determinism, pickle


def _rollout(env, seed, action_seed, n_steps=None):
    """Run a whole episode (or n_steps) with random actions; return everything observed."""
    act_rng = np.random.default_rng(action_seed)
    obs, infos = env.reset(seed=seed)
    record = [({a: {k: v.copy() for k, v in o.items()} for a, o in obs.items()}, dict(infos))]
    steps = 0
    while env.agents and (n_steps is None or steps < n_steps):
        a = act_rng.uniform(-1, 1, size=(len(env.agents), 5)).astype(np.float32)
        a[:, 3] = np.where(act_rng.random(len(env.agents)) < 0.2, 1.0, 0.0)  # some ARs deploy
        actions = {ag: a[i] for i, ag in enumerate(env.agents)}
        out = env.step(actions)
        obs = out[0]
        record.append(({a: {k: v.copy() for k, v in o.items()} for a, o in obs.items()},) + tuple(
            dict(x) for x in out[1:]))
        steps += 1
    return record


def _assert_same(rec_a, rec_b):
    assert len(rec_a) == len(rec_b)
    for step, (ra, rb) in enumerate(zip(rec_a, rec_b)):
        obs_a, obs_b = ra[0], rb[0]
        assert obs_a.keys() == obs_b.keys(), step
        for agent in obs_a:
            for key in obs_a[agent]:
                np.testing.assert_array_equal(obs_a[agent][key], obs_b[agent][key],
                                              err_msg=f"step {step} {agent} {key}")
        assert ra[1:] == rb[1:], step  # rewards, terminations, truncations, infos


def _differs(rec_a, rec_b):
    for ra, rb in zip(rec_a, rec_b):
        if ra[0].keys() != rb[0].keys() or ra[1:] != rb[1:]:
            return True
        for agent in ra[0]:
            for key in ra[0][agent]:
                if not np.array_equal(ra[0][agent][key], rb[0][agent][key]):
                    return True
    return len(rec_a) != len(rec_b)


DET_KWARGS = dict(scenario="small-sphere", n_agents=12, coverage_samples=1000, max_steps=40,
                  failures=[(10.0, 4)], n_reserve=0)


def test_whole_episode_determinism():
    rec_a = _rollout(swarm_env.parallel_env(**DET_KWARGS), seed=3, action_seed=9)
    rec_b = _rollout(swarm_env.parallel_env(**DET_KWARGS), seed=3, action_seed=9)
    assert len(rec_a) == 41  # reset + 40 steps, truncated at max_steps
    assert all(rec_a[-1][3].values())
    _assert_same(rec_a, rec_b)
    # The same env object, reset again with the same seed, repeats the episode too.
    env = swarm_env.parallel_env(**DET_KWARGS)
    _rollout(env, seed=100, action_seed=1)
    _assert_same(rec_a, _rollout(env, seed=3, action_seed=9))
    # Another seed gives another episode (same actions).
    assert _differs(rec_a, _rollout(swarm_env.parallel_env(**DET_KWARGS), seed=4, action_seed=9))


def test_pickle_round_trip_reproduces_the_original(mesh_shape_path):
    for kwargs in (DET_KWARGS, dict(shape=mesh_shape_path, n_agents=10, coverage_samples=500, max_steps=8),
                   dict(shape=MeshShape(trimesh.creation.box(extents=(80.0, 80.0, 80.0))), n_agents=10,
                        coverage_samples=500, max_steps=8)):
        env = swarm_env.parallel_env(**kwargs)
        _rollout(env, seed=0, action_seed=0, n_steps=5)  # mid-episode state
        clone = pickle.loads(pickle.dumps(env))
        assert clone.possible_agents == env.possible_agents
        _assert_same(_rollout(env, seed=21, action_seed=2, n_steps=8),
                     _rollout(clone, seed=21, action_seed=2, n_steps=8))


def test_observations_pickle_with_their_stacked_arrays():
    # (Vector-env wrappers send observations to other processes by pickling.)
    env = swarm_env.parallel_env(**DET_KWARGS)
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})
    _ = obs.stacked["frontier_mask"]  # one lazily stacked key built, the others not yet
    clone = pickle.loads(pickle.dumps(obs))
    assert set(clone) == set(obs) and list(clone.stacked) == list(obs.stacked)
    for key in obs.stacked:
        np.testing.assert_array_equal(clone.stacked[key], obs.stacked[key])
    for agent in obs:
        for key, arr in obs[agent].items():
            np.testing.assert_array_equal(clone[agent][key], arr)


# ----------------------------------------------------------------- spaces


def test_spaces_are_fixed_float32_objects(make_env, small_env_kwargs, random_actions, rng):
    env = make_env(**small_env_kwargs)
    obs, _ = env.reset(seed=0)
    space = env.observation_space("u_1")
    assert isinstance(space, spaces.Dict)
    for agent in env.possible_agents:
        assert env.observation_space(agent) is env.observation_space(agent)
        assert env.action_space(agent) is env.action_space(agent)
    for sub in space.values():
        assert sub.dtype == np.float32
    act = env.action_space("u_1")
    assert act.shape == (5,) and act.dtype == np.float32
    np.testing.assert_array_equal(act.low, -1.0)
    np.testing.assert_array_equal(act.high, 1.0)
    q = len(swarm_env.sense_sphere_directions(20))
    k = env.config.k_close
    expected_shapes = dict(close_rel=(k, 3), close_mask=(k,), close_id=(k,), close_hops=(k, 2),
                           close_flags=(k, 5), parents_rel=(2, 3), parents_id=(2,), frontier_rel=(q, 3),
                           frontier_mask=(q,), self=(5,), broadcast=(4,), global_pos=(3,))
    assert {key: sub.shape for key, sub in space.items()} == expected_shapes
    for _ in range(15):
        # The pre-stacked arrays hold the same numbers, row k for obs.agents[k].
        assert list(obs.agents) == list(env.agents)
        for row, agent in enumerate(obs.agents):
            for key, value in obs[agent].items():
                np.testing.assert_array_equal(obs.stacked[key][row], value)
        for agent, o in obs.items():
            assert set(o) == set(space.spaces)
            assert all(v.dtype == np.float32 for v in o.values())
            assert env.observation_space(agent).contains(o), agent
        obs, *_ = env.step(random_actions(env, rng))


# ----------------------------------------------------------------- observations vs brute force


def _brute_frontier_row(pos, sensing, i, shape, dirs, r_sc):
    if not sensing[i]:
        return np.zeros(len(dirs), bool)
    pts = pos[i] + r_sc * dirs
    others = pos[np.flatnonzero(sensing & (np.arange(len(pos)) != i))]
    d = np.linalg.norm(pts[:, None] - others[None], axis=2)
    return shape.contains(pts) & ~(d <= r_sc * (1 + COVER_TOL)).any(axis=1)


def test_observations_match_an_independent_computation(make_env, rng):
    # A spread start (45 m cube, r_sc = 25 m): some closeARs are neighbours, some not.
    env = make_env(scenario="small-sphere", n_agents=30, k_close=6, coverage_samples=1000, noise=0.5,
                   init_extent=45.0)
    obs, _ = env.reset(seed=1)
    # Spread the swarm and deploy a third of it, then inspect one step's observations.
    for t in range(6):
        a = rng.uniform(-1, 1, size=(len(env.agents), 5)).astype(np.float32)
        a[:, 3] = (t == 5) & (rng.random(len(env.agents)) < 0.35)
        obs, *_ = env.step({ag: a[i] for i, ag in enumerate(env.agents)})
    w = env.core.world
    assert w.alive[:30].all()  # nobody died: every slot is a live AR
    pos, sensing = w.pos, w.sensing & w.alive
    r = env.r_sc
    n = len(pos)
    d = np.linalg.norm(pos[:, None] - pos[None], axis=2)
    g = nx.Graph()
    g.add_nodes_from(range(n))
    g.add_edges_from((i, j) for i in range(n) for j in range(i + 1, n) if d[i, j] < r)
    hops_leader = nx.single_source_shortest_path_length(g, 0)
    frontier = np.array([_brute_frontier_row(pos, sensing, i, env.shape, env.core.dirs, r) for i in range(n)])
    holders = set(np.flatnonzero(frontier.any(axis=1)).tolist())
    hops_front = nx.multi_source_dijkstra_path_length(g, holders) if holders else {}
    assert sensing.sum() >= 3
    seen_flags = set()
    for i in range(n):
        o = obs[f"u_{i + 1}"]
        # closeARs: the k nearest others within 2 r_sc, nearest first.
        order = [j for j in np.argsort(d[i], kind="stable") if j != i and d[i, j] < 2 * r][:6]
        m = len(order)
        np.testing.assert_array_equal(o["close_id"][:m], order)
        np.testing.assert_array_equal(o["close_id"][m:], -1)
        np.testing.assert_array_equal(o["close_mask"], np.arange(6) < m)
        np.testing.assert_allclose(o["close_rel"][:m], pos[order] - pos[i], atol=1e-4)
        np.testing.assert_array_equal(o["close_rel"][m:], 0.0)
        np.testing.assert_array_equal(o["close_hops"][m:], -1.0)
        np.testing.assert_array_equal(o["close_flags"][m:], 0.0)
        np.testing.assert_array_equal(o["close_hops"][:m, 0], [hops_leader.get(j, -1) for j in order])
        np.testing.assert_array_equal(o["close_hops"][:m, 1], [hops_front.get(j, -1) for j in order])
        flags = o["close_flags"][:m]
        np.testing.assert_array_equal(flags[:, 0], d[i, order] < r)
        seen_flags |= set(flags[:, 0].tolist())
        np.testing.assert_array_equal(flags[:, 1], sensing[order])
        np.testing.assert_array_equal(flags[:, 4], np.array(order) == 0)
        # Own hop counts and the parents of both BFS trees.
        assert o["self"][0] == hops_leader.get(i, -1)
        assert o["self"][1] == hops_front.get(i, -1)
        assert o["self"][2] == sensing[i] and o["self"][3] == (i == 0)
        assert o["self"][4] == pytest.approx(w.max_speed[i])
        for tree, hops in ((0, hops_leader), (1, hops_front)):
            p = int(o["parents_id"][tree])
            if hops.get(i, 0) == 0:
                assert p == -1
                np.testing.assert_array_equal(o["parents_rel"][tree], 0.0)
            else:
                assert g.has_edge(i, p) and hops[p] == hops[i] - 1
                np.testing.assert_allclose(o["parents_rel"][tree], pos[p] - pos[i], atol=1e-4)
                if p in order:
                    assert flags[order.index(p), 2 + tree] == 1.0
        # Own frontierPts as vectors from the AR.
        np.testing.assert_array_equal(o["frontier_mask"], frontier[i])
        np.testing.assert_allclose(o["frontier_rel"][frontier[i]], r * env.core.dirs[frontier[i]], atol=1e-4)
        np.testing.assert_array_equal(o["frontier_rel"][~frontier[i]], 0.0)
    assert seen_flags == {0.0, 1.0}
    assert frontier.any() and max(hops_leader.values()) >= 2


def test_only_the_leader_gets_its_global_position(make_env, small_env_kwargs, rng, random_actions):
    env = make_env(**small_env_kwargs)
    obs, _ = env.reset(seed=2)
    for _ in range(3):
        obs, *_ = env.step(random_actions(env, rng))
        np.testing.assert_allclose(obs["u_1"]["global_pos"], env.core.world.pos[0], atol=1e-4)
        assert np.any(env.core.world.pos[0] != 0)
        for agent in env.agents[1:]:
            np.testing.assert_array_equal(obs[agent]["global_pos"], 0.0)


def test_broadcast_carries_the_leaders_velocity_and_message(make_env, small_env_kwargs, still_actions):
    env = make_env(**small_env_kwargs, noise=0.0)
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs["u_2"]["broadcast"], 0.0)
    actions = still_actions(env)
    actions["u_1"] = np.array([0.6, 0.0, -0.8, 0.0, 0.3], np.float32)
    obs, *_ = env.step(actions)
    for agent in env.agents:
        np.testing.assert_allclose(obs[agent]["broadcast"], [0.6, 0.0, -0.8, 0.3], atol=1e-6)


# ----------------------------------------------------------------- episode semantics


def test_infos_report_the_team_state(make_env, small_env_kwargs, rng, random_actions):
    env = make_env(**small_env_kwargs, dt=0.5)
    _, infos = env.reset(seed=0)
    assert set(infos) == set(env.agents)
    for k in range(1, 6):
        actions = random_actions(env, rng)
        actions["u_1"][3] = 1.0
        _, rewards, _, _, infos = env.step(actions)
        info = infos["u_1"]
        assert all(infos[a] == info for a in infos)
        assert info["step"] == k and info["t"] == pytest.approx(0.5 * k)
        w = env.core.world
        sens = w.sensing & w.alive
        d = np.linalg.norm(env.core.coverage.samples[:, None] - w.pos[sens][None], axis=2)
        assert info["coverage"] == pytest.approx((d <= env.r_sc * (1 + COVER_TOL)).any(axis=1).mean())
        assert info["n_alive"] == w.alive.sum() and info["n_sensing"] == sens.sum()
        assert info["n_frontier"] == env.core.frontier.frontier.sum()
        for key in ("coverage_stderr", "n_frontier_holders", "n_shape_pts", "connected",
                    "connected_fraction", "n_components", "collisions"):
            assert key in info


def test_reward_terms_add_up(make_env, small_env_kwargs, rng, random_actions):
    env = make_env(**small_env_kwargs, reward_coverage=50.0, reward_disconnect=3.0, reward_time=0.2,
                   dt=2.0)
    _, infos = env.reset(seed=4)
    prev_cov = infos["u_1"]["coverage"]
    saw_gain = False
    for _ in range(25):
        actions = random_actions(env, rng)
        for a in actions.values():
            a[3] = 1.0 if rng.random() < 0.3 else -1.0 if rng.random() < 0.1 else 0.0
        _, rewards, _, _, infos = env.step(actions)
        info = infos["u_1"]
        total = info["reward_coverage"] + info["reward_disconnect"] + info["reward_time"]
        assert all(r == pytest.approx(total) for r in rewards.values())
        assert info["reward_time"] == pytest.approx(-0.2 * 2.0)
        assert info["reward_coverage"] == pytest.approx(50.0 * (info["coverage"] - prev_cov))
        assert info["reward_disconnect"] == pytest.approx(-3.0 * (1 - info["connected_fraction"]))
        saw_gain |= info["reward_coverage"] > 0
        prev_cov = info["coverage"]
        if not env.agents:
            break
    assert saw_gain


def test_connected_fraction_matches_networkx(make_env, rng):
    env = make_env(scenario="small-sphere", n_agents=20, coverage_samples=500, noise=0.0)
    env.reset(seed=0)
    # Drive half the swarm away at full speed until the network splits.
    for _ in range(40):
        acts = {a: np.array([1.0, 0.0, 0.0, 0.0, 0.0], np.float32) if int(a[2:]) % 2 else
                np.array([-1.0, 0.0, 0.0, 0.0, 0.0], np.float32) for a in env.agents}
        _, _, _, _, infos = env.step(acts)
    pos = env.core.world.pos[env.core.world.alive]
    d = np.linalg.norm(pos[:, None] - pos[None], axis=2)
    g = nx.from_numpy_array((d < env.r_sc) & ~np.eye(len(pos), dtype=bool))
    comp = nx.node_connected_component(g, 0)
    info = infos["u_1"]
    assert info["connected_fraction"] == pytest.approx(len(comp) / len(pos))
    assert info["n_components"] == nx.number_connected_components(g) > 1
    assert info["connected"] is False or info["connected"] == np.False_


def test_obstacles_block_moves_and_sight(make_env, still_actions):
    wall = Box((2.0, 20.0, 20.0))  # the plane x = 0, 2 m thick
    env = make_env(n_agents=3, r_sc=20.0, init="given", noise=0.0, coverage_samples=500,
                   shape=Sphere(30.0), obstacles=[wall], max_speed=5.0,
                   init_positions=[[-5.0, 0.0, 0.0], [-5.0, 12.0, 0.0], [5.0, 12.0, 0.0]])
    obs, _ = env.reset(seed=0)
    # u_1 and u_3 are 15.6 m apart (< r_sc) but the wall hides them from each other.
    assert 2 not in obs["u_1"]["close_id"][obs["u_1"]["close_mask"] == 1]
    assert 1 in obs["u_1"]["close_id"][obs["u_1"]["close_mask"] == 1]
    acts = still_actions(env)
    acts["u_1"][:3] = [1.0, 0.0, 0.0]  # 5 m/s: would end inside the wall
    _, _, _, _, infos = env.step(acts)
    assert infos["u_1"]["collisions"] == 1
    np.testing.assert_array_equal(env.core.world.pos[0], [-5.0, 0.0, 0.0])
    assert env.core.world.collisions[0] == 1


def test_set_shape_recomputes_frontier_and_coverage(make_env, still_actions, rng, random_actions):
    env = make_env(scenario="small-sphere", n_agents=12, coverage_samples=1000)
    env.reset(seed=0)
    acts = random_actions(env, rng)
    for a in acts.values():
        a[3] = 1.0
    env.step(acts)
    new_shape = Box((30.0, 80.0, 30.0), (10.0, 0.0, 10.0))
    env.set_shape(new_shape)
    # The env keeps its own copy: the caller's object may change afterwards.
    assert env.shape is not new_shape and repr(env.shape) == repr(new_shape)
    assert new_shape.contains(env.core.coverage.samples).all()
    w = env.core.world
    sens = w.sensing & w.alive
    for i in range(12):
        np.testing.assert_array_equal(
            env.core.frontier.frontier[i],
            _brute_frontier_row(w.pos, sens, i, new_shape, env.core.dirs, env.r_sc))
    obs, _, _, _, infos = env.step(still_actions(env))
    np.testing.assert_array_equal(obs["u_2"]["frontier_mask"], env.core.frontier.frontier[1])
    d = np.linalg.norm(env.core.coverage.samples[:, None] - w.pos[sens][None], axis=2)
    assert infos["u_1"]["coverage"] == pytest.approx((d <= env.r_sc * (1 + COVER_TOL)).any(axis=1).mean())


def test_truncation_at_max_steps(make_env, small_env_kwargs, still_actions):
    env = make_env(**small_env_kwargs, max_steps=5)
    env.reset(seed=0)
    for k in range(1, 6):
        _, _, terms, truncs, _ = env.step(still_actions(env))
        assert not any(terms.values())
        assert all(truncs.values()) == (k == 5) and any(truncs.values()) == (k == 5)
    assert env.agents == []
    with pytest.raises(RuntimeError, match=r"step\(\) called after the episode ended: call reset\(\) first"):
        env.step({})
    env.reset(seed=0)
    assert len(env.agents) == 12  # a new episode can start


def test_step_before_reset_raises(make_env, small_env_kwargs):
    env = make_env(**small_env_kwargs)
    with pytest.raises(RuntimeError, match=r"call reset\(\) first"):
        env.step({})


# Two ARs r_sc / 2 apart and a ball of radius 0.8 r_sc between them: each AR's
# shapePts lie in the other's coverage, and the union of the two balls holds the
# whole shape (the farthest shape point from both is 0.84 r_sc away).
COVER_R = 20.0
COVER_KW = dict(n_agents=2, r_sc=COVER_R, init="given", noise=0.0, coverage_samples=2000,
                init_positions=[[0.0, 0.0, 0.0], [COVER_R / 2, 0.0, 0.0]],
                shape=Sphere(0.8 * COVER_R, (COVER_R / 4, 0.0, 0.0)))


def test_terminated_when_the_shape_is_covered(make_env, still_actions):
    env = make_env(**COVER_KW)
    env.reset(seed=0)
    actions = still_actions(env)
    actions["u_1"][3] = 1.0  # only the leader deploys: its far shapePts are frontierPts
    _, _, terms, truncs, infos = env.step(actions)
    assert not any(terms.values()) and infos["u_1"]["n_frontier"] > 0
    assert infos["u_1"]["coverage"] < 1.0
    _, _, terms, truncs, infos = env.step(still_actions(env, sensor=1.0))
    assert terms == {"u_1": True, "u_2": True} and not any(truncs.values())
    assert infos["u_1"]["n_frontier"] == 0 and infos["u_1"]["n_shape_pts"] > 0
    assert infos["u_1"]["coverage"] == 1.0
    assert env.agents == []
    # With terminate_on_cover=False the same state runs on.
    env = make_env(**COVER_KW, terminate_on_cover=False)
    env.reset(seed=0)
    _, _, terms, _, _ = env.step(still_actions(env, sensor=1.0))
    assert not any(terms.values()) and env.agents == ["u_1", "u_2"]


def test_terminated_when_a_tiny_shape_is_inside_the_leaders_ball(make_env, still_actions):
    env = make_env(shape=Sphere(1.0), n_agents=3, init="rendezvoused", noise=0.0, coverage_samples=500)
    env.reset(seed=0)
    actions = still_actions(env)
    actions["u_1"][3] = 1.0
    _, _, terms, _, infos = env.step(actions)
    assert infos["u_1"]["coverage"] == 1.0
    assert all(terms.values())


def test_coarse_sense_grid_terminates_with_a_hole(make_env, still_actions):
    """Theorem 1's caveat at the env level: with Q = 6 points the env declares the
    shape covered although 10 % of it is not; the paper's grid of 20 does not."""
    kw = dict(n_agents=2, r_sc=50.0, init="given", noise=0.0, coverage_samples=4000,
              init_positions=[[0.0, 0.0, 0.0], [25.0, 0.0, 0.0]], shape=Sphere(28.0, (50.0, 0.0, 20.0)))
    coarse = make_env(**kw, sense_grid=4)
    coarse.reset(seed=0)
    _, _, terms, _, infos = coarse.step(still_actions(coarse, sensor=1.0))
    assert all(terms.values()) and infos["u_1"]["coverage"] < 0.9
    fine = make_env(**kw, sense_grid=20)
    fine.reset(seed=0)
    _, _, terms, _, infos = fine.step(still_actions(fine, sensor=1.0))
    assert not any(terms.values()) and infos["u_1"]["n_frontier"] > 0


def test_scheduled_failures_terminate_the_ar(make_env, small_env_kwargs, still_actions):
    env = make_env(**small_env_kwargs, failures=[(3.0, 2), (3.5, 5)], noise=0.0)
    env.reset(seed=0)
    for k in range(1, 6):
        before = list(env.agents)
        _, rewards, terms, _, infos = env.step(still_actions(env))
        assert set(rewards) == set(terms) == set(before)
        dead_now = {a for a, t in terms.items() if t}
        if k < 3:
            assert not dead_now
        elif k == 3:
            assert dead_now == {"u_3"}
        elif k == 4:
            assert dead_now == {"u_6"}
        else:
            assert not dead_now
        assert not dead_now & set(env.agents)
    assert not env.core.world.alive[[2, 5]].any() and env.core.world.destroyed[[2, 5]].all()
    assert infos["u_1"]["n_alive"] == 10


def test_destroy_removes_the_ar_at_the_next_step(make_env, small_env_kwargs, still_actions):
    env = make_env(**small_env_kwargs)
    env.reset(seed=0)
    env.destroy(["u_4", 6])
    assert not env.core.world.alive[[3, 6]].any()
    acts = {a: v for a, v in still_actions(env).items() if a not in ("u_4", "u_7")}
    _, _, terms, _, _ = env.step(acts)
    assert terms["u_4"] and terms["u_7"]
    assert not any(v for a, v in terms.items() if a not in ("u_4", "u_7"))
    assert "u_4" not in env.agents and "u_7" not in env.agents and len(env.agents) == 10
    with pytest.raises(ValueError, match=r"not in env.agents \(dead or not added\): \['u_4'\]"):
        env.step({"u_4": np.zeros(5, np.float32)})
    with pytest.raises(ValueError, match=r"leader \(u_1\) cannot be destroyed"):
        env.destroy(["u_1"])


def test_acting_for_env_agents_after_destroy(make_env, small_env_kwargs, still_actions):
    env = make_env(**small_env_kwargs)
    env.reset(seed=0)
    env.destroy(["u_4"])
    _, _, terms, _, _ = env.step(still_actions(env))
    assert terms["u_4"] and "u_4" not in env.agents


def test_add_agents_join_near_the_leader(make_env, small_env_kwargs, still_actions, rng, random_actions):
    env = make_env(**small_env_kwargs, n_reserve=3)
    assert len(env.possible_agents) == 15
    env.reset(seed=0)
    assert env.agents == [f"u_{i}" for i in range(1, 13)]
    env.step(random_actions(env, rng))
    new = env.add_agents(2)
    assert new == ["u_13", "u_14"]
    lead = env.core.world.pos[0]
    near = np.linalg.norm(env.core.world.pos[[12, 13]] - lead, axis=1)
    assert np.all(near <= env.config.rendezvous_eps / 2)
    obs, rewards, terms, truncs, infos = env.step(still_actions(env))
    assert set(new) <= set(env.agents) and set(new) <= set(obs)
    for a in new:
        assert rewards[a] == 0.0 and not terms[a] and not truncs[a] and a in infos
    # The new ARs act like any other from now on.
    obs, rewards, *_ = env.step(random_actions(env, rng))
    assert set(new) <= set(rewards)
    with pytest.raises(ValueError, match=r"m=2 is invalid: allowed 1\.\.1"):
        env.add_agents(2)
    assert env.add_agents(1) == ["u_15"]


def test_add_agents_without_reserve_fails(make_env, small_env_kwargs):
    env = make_env(**small_env_kwargs)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"m=1 is invalid: allowed 1\.\.0"):
        env.add_agents(1)


def test_world_events_before_the_first_reset_say_to_reset(make_env, small_env_kwargs):
    env = make_env(**small_env_kwargs, n_reserve=2)
    with pytest.raises(RuntimeError, match=r"destroy\(\) called before the first episode: "
                                           r"call reset\(\) first"):
        env.destroy(["u_2"])
    with pytest.raises(RuntimeError, match=r"add_agents\(\) called outside an episode: "
                                           r"call reset\(\) first"):
        env.add_agents(1)


@pytest.mark.parametrize("agents, error, match", [
    (True, TypeError, r"destroy\(\) takes an agent name, a slot index or a sequence .*got bool"),
    (1.5, TypeError, r"destroy\(\) takes .*got float"),
    (None, TypeError, r"destroy\(\) takes .*got NoneType"),
    (b"u_2", TypeError, r"destroy\(\) takes .*got bytes"),
    ([1.5], TypeError, r"agents are names \('u_2'\) or slot indices \(int\), got 1\.5 \(float\)"),
    ([True], TypeError, r"got True \(bool\)"),
    ([None], TypeError, r"got None \(NoneType\)"),
    (["u_99"], ValueError, r"unknown agent 'u_99'"),
    ([99], ValueError, r"AR index out of range 1\.\.13: 99"),
    ([-1], ValueError, r"AR index out of range"),
    (["u_13"], ValueError, r"cannot destroy \['u_13'\]: reserve slots never added"),
    (12, ValueError, r"cannot destroy \['u_13'\]: reserve slots never added"),
])
def test_destroy_rejects_what_is_not_an_ar(agents, error, match, make_env, small_env_kwargs):
    env = make_env(**small_env_kwargs, n_reserve=2)
    env.reset(seed=0)
    with pytest.raises(error, match=match):
        env.destroy(agents)
    assert env.core.world.alive[:12].all() and not env.core.world.destroyed.any()
    assert len(env.core.world.free_slots()) == 2  # the reserve is untouched
    env.destroy([np.int64(2), "u_4"])  # numpy ints and names still work
    assert not env.core.world.alive[[2, 3]].any()


@pytest.mark.parametrize("m", [1.5, True, "1", None, np.float64(1.0)])
def test_add_agents_takes_an_int(m, make_env, small_env_kwargs):
    env = make_env(**small_env_kwargs, n_reserve=2)
    env.reset(seed=0)
    with pytest.raises(TypeError, match=r"add_agents\(m\): m must be an int"):
        env.add_agents(m)
    assert len(env.core.world.free_slots()) == 2
    assert env.add_agents(np.int64(1)) == ["u_13"]


# ----------------------------------------------------------------- actions


@pytest.mark.parametrize("actions, match", [
    ({"u_1": np.zeros(4, np.float32)}, r"action for 'u_1' has shape \(4,\); expected \(5,\)"),
    ({"u_1": np.zeros((1, 5), np.float32)}, r"action for 'u_1' has shape \(1, 5\); expected \(5,\)"),
    ({"u_1": np.zeros(5), "u_2": np.zeros(6)}, r"action for 'u_2' has shape \(6,\)"),
    ({"u_99": np.zeros(5, np.float32)}, r"unknown agent 'u_99' in actions"),
    ({"leader": np.zeros(5, np.float32)}, r"unknown agent 'leader' in actions"),
    ({"u_2": np.array([0, np.nan, 0, 0, 0], np.float32)}, r"action for 'u_2' contains NaN or inf"),
    ({"u_3": np.array([0, 0, 0, np.inf, 0], np.float32)}, r"action for 'u_3' contains NaN or inf"),
    ({"u_13": np.zeros(5, np.float32)}, r"not in env.agents \(dead or not added\): \['u_13'\]"),
    ([np.zeros(5)], r"actions must be a dict"),
    # issue 15: numpy would convert these silently (or raise OverflowError).
    ({"u_1": [2**1024, 0, 0, 0, 0]}, r"action for 'u_1' must hold real numbers .*got int"),
    ({"u_1": np.zeros(5), "u_2": [0, 0, 2**1100, 0, 0]}, r"action for 'u_2' must hold real numbers"),
    ({"u_1": np.array([0.5 + 1j, 0, 0, 0, 0])}, r"action for 'u_1' .*got an array of dtype complex"),
    ({"u_2": [0.5j, 0, 0, 0, 0]}, r"action for 'u_2' must hold real numbers .*got complex"),
    ({"u_1": np.array(["0.5"] * 5)}, r"action for 'u_1' .*got an array of dtype <U3"),
    ({"u_1": ["0.5", 0, 0, 0, 0]}, r"action for 'u_1' must hold real numbers .*got str '0.5'"),
    ({"u_1": np.ones(5, bool)}, r"action for 'u_1' .*got an array of dtype bool"),
    ({"u_1": np.zeros(5, np.float32), "u_2": np.ones(5, bool)}, r"action for 'u_2' .*dtype bool"),
    ({"u_3": [True, 0.0, 0.0, 0.0, 0.0]}, r"action for 'u_3' must hold real numbers .*got bool"),
    ({"u_1": np.array([None] * 5)}, r"action for 'u_1' .*got an array of dtype object"),
], ids=["short", "2d", "long", "unknown", "name", "nan", "inf", "not-added", "list", "huge-int",
        "huge-int-2", "complex", "complex-list", "str", "str-list", "bool", "bool-mixed",
        "bool-list", "object"])
def test_bad_actions_raise(actions, match, make_env, small_env_kwargs):
    env = make_env(**small_env_kwargs, n_reserve=2)
    env.reset(seed=0)
    pos = env.core.world.pos.copy()
    with pytest.raises(ValueError, match=match):
        env.step(actions)
    np.testing.assert_array_equal(env.core.world.pos, pos)  # a rejected step changes nothing
    assert env.core.step_count == 0


def test_velocity_is_norm_clipped_to_max_speed(make_env, still_actions):
    env = make_env(scenario="small-sphere", n_agents=4, noise=0.0, coverage_samples=500,
                   max_speed=[2.0, 1.0, 0.5, 1.0], dt=0.5)
    env.reset(seed=0)
    pos = env.core.world.pos.copy()
    acts = still_actions(env)
    acts["u_1"][:3] = [1.0, 1.0, 1.0]       # norm sqrt(3): clipped to S_1
    acts["u_2"][:3] = [3.0, 0.0, 0.0]       # outside the Box: clipped to 1
    acts["u_3"][:3] = [0.0, 0.3, -0.4]      # norm 0.5: kept
    env.step(acts)
    disp = env.core.world.pos - pos
    np.testing.assert_allclose(disp[0], 2.0 * 0.5 * np.ones(3) / np.sqrt(3))
    np.testing.assert_allclose(disp[1], [0.5, 0.0, 0.0])
    np.testing.assert_allclose(disp[2], 0.5 * 0.5 * np.array([0.0, 0.3, -0.4]))
    np.testing.assert_array_equal(disp[3], 0.0)


def test_deployed_ars_hold_station_unless_flocking(make_env, still_actions):
    env = make_env(scenario="small-sphere", n_agents=5, noise=1.0, coverage_samples=500)
    env.reset(seed=0)
    move = np.array([0.0, 1.0, 0.0, 0.0, 0.0], np.float32)
    # Deploy u_2 and u_3 in place.
    acts = still_actions(env)
    acts["u_2"][3] = acts["u_3"][3] = 1.0
    pos = env.core.world.pos.copy()
    env.step(acts)
    np.testing.assert_array_equal(env.core.world.pos, pos)  # nobody commanded: no noise either
    assert env.core.world.sensing[[1, 2]].all()
    # Deployed ARs ignore their velocity; a non-deployed one moves (with noise).
    pos = env.core.world.pos.copy()
    acts = {a: move.copy() for a in env.agents}
    acts["u_1"] = np.zeros(5, np.float32)
    env.step(acts)
    np.testing.assert_array_equal(env.core.world.pos[[0, 1, 2]], pos[[0, 1, 2]])
    assert np.all(env.core.world.pos[[3, 4]] != pos[[3, 4]])
    # The leader's message > 0.5 means flock: deployed ARs follow their commands.
    pos = env.core.world.pos.copy()
    acts = {a: move.copy() for a in env.agents}
    acts["u_1"][4] = 1.0
    env.step(acts)
    assert np.all(env.core.world.pos[[1, 2]] != pos[[1, 2]])
    assert env.core.world.sensing[[1, 2]].all()
    # Switching off applies before the move: [v, -1] undeploys and moves in one step.
    pos = env.core.world.pos.copy()
    acts = still_actions(env)
    acts["u_2"] = np.array([0.0, 0.0, 1.0, -1.0, 0.0], np.float32)
    env.step(acts)
    assert not env.core.world.sensing[1] and np.any(env.core.world.pos[1] != pos[1])


def test_switch_on_applies_after_the_move(make_env, still_actions):
    env = make_env(scenario="small-sphere", n_agents=3, noise=0.0, coverage_samples=500,
                   missing_actions="zero")
    env.reset(seed=0)
    pos = env.core.world.pos.copy()
    acts = still_actions(env)
    acts["u_2"] = np.array([1.0, 0.0, 0.0, 1.0, 0.0], np.float32)
    acts["u_3"] = np.array([0.0, 0.0, 0.0, 0.4, 0.0], np.float32)  # in (-0.5, 0.5): keep off
    env.step(acts)
    np.testing.assert_allclose(env.core.world.pos[1], pos[1] + [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(env.core.world.sensing[:3], [False, True, False])
    # With missing_actions="zero" a missing agent keeps still and keeps its sensor state.
    env.step({"u_1": np.zeros(5, np.float32)})
    assert env.core.world.sensing[1]
    np.testing.assert_allclose(env.core.world.pos[1], pos[1] + [1.0, 0.0, 0.0])


def test_observe_between_steps_reflects_a_world_event(make_env, still_actions):
    env = make_env(scenario="small-sphere", init="rendezvoused", noise=0.0)
    env.reset(seed=0)
    env.step(still_actions(env, sensor=1.0))
    before = env.observe()
    assert set(before) == set(env.agents)
    assert before["u_1"]["frontier_mask"].sum() == 0  # every ball covers the others' points
    env.set_shape(Sphere(200.0))
    after = env.observe()
    # The bigger shape puts the swarm's outer senseSphere points back on the frontier.
    assert sum(o["frontier_mask"].sum() for o in after.values()) > 0
    env.close()


def test_observe_outside_an_episode_raises(make_env):
    env = make_env(scenario="small-sphere")
    with pytest.raises(RuntimeError, match="outside an episode"):
        env.observe()


# ---------------------------------------------------------------- the view
def test_view_is_read_only_typed_and_follows_the_swarm():
    env = swarm_env.parallel_env(n_agents=8, max_steps=5, coverage_samples=500)
    env.reset(seed=0)
    view = env.view
    assert view.n_alive == 8 and view.agents == env.agents and view.step_count == 0
    with pytest.raises(ValueError, match="read-only"):
        view.pos[0, 0] = 1.0
    with pytest.raises(AttributeError):
        view.pos = np.zeros((8, 3))
    env.step({a: env.action_space(a).sample() for a in env.agents})
    assert view.step_count == 1 and view.t == pytest.approx(env.dt)
    np.testing.assert_array_equal(view.pos, env.core.world.pos)
    assert view.coverage == env.core.coverage.fraction
    assert "SwarmView(" in repr(view)


def test_env_has_no_read_through_to_hidden_state():
    env = swarm_env.parallel_env(n_agents=8, max_steps=5, coverage_samples=500)
    env.reset(seed=0)
    for name in ("world", "frontier", "coverage", "network", "hops_leader", "t", "trails"):
        with pytest.raises(AttributeError):
            getattr(env, name)


def test_fixed_agents_keep_every_slot_through_failures_and_additions():
    from pettingzoo.test import parallel_api_test

    cfg = dict(n_agents=6, n_reserve=2, coverage_samples=500, max_steps=8, failures=((0.2, 3),),
               fixed_agents=True)
    parallel_api_test(swarm_env.parallel_env(**cfg), num_cycles=8)
    env = swarm_env.parallel_env(**cfg)
    obs, infos = env.reset(seed=0)
    assert env.agents == env.possible_agents and set(obs) == set(env.possible_agents)
    assert [infos[a]["active"] for a in env.possible_agents] == [1] * 6 + [0, 0]
    assert not any(v.any() for v in obs["u_7"].values())  # a reserve: zero observation
    acts = {a: np.full(5, 0.5, np.float32) for a in env.possible_agents}
    for _ in range(3):
        obs, rewards, terms, truncs, infos = env.step(acts)
        assert env.agents == env.possible_agents and not any(terms.values())
        assert rewards["u_7"] == 0.0 and infos["u_7"]["active"] == 0
    assert infos["u_4"]["active"] == 0 and not any(v.any() for v in obs["u_4"].values())
    assert rewards["u_4"] == 0.0 and rewards["u_1"] == infos["u_1"]["reward"]
    (name,) = env.add_agents(1)
    obs, rewards, terms, _, infos = env.step(acts)
    assert infos[name]["active"] == 1 and obs[name]["self"].any()
    with pytest.raises(ValueError, match="unknown agent 'u_99'"):
        env.step({"u_99": np.zeros(5, np.float32)})
    with pytest.raises(ValueError, match="fixed_agents=1 is invalid"):
        swarm_env.parallel_env(fixed_agents=1)
