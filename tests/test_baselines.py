"""Heuristic baselines (issue 4, section 1): each one's defining behaviour.

Small swarms and few coverage samples keep this file fast; every episode is
seeded, so the assertions are deterministic.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree
from swarm_env.baselines._common import agent_slots, localise, project_to_balls, rollout, unit_ball_samples
from swarm_env.baselines.concurrent import ConcurrentPolicy
from swarm_env.baselines.gas import GasPolicy, repulsion
from swarm_env.baselines.lloyd import (
    LloydPolicy,
    locational_cost,
    spanning_tree_neighbours,
    voronoi_centroids,
)
from swarm_env.baselines.random_policy import RandomPolicy
from swarm_env.policies import make_policy, stack_observations

import swarm_env
from swarm_env.geometry import Box, Sphere


def small_env(**kw) -> swarm_env.SwarmEnv:
    cfg = dict(scenario="small-sphere", coverage_samples=4000)
    cfg.update(kw)
    return swarm_env.parallel_env(**cfg)


def cluster(n: int, half: float, seed: int = 0) -> np.ndarray:
    """A compact (connected) cluster around the leader at the origin."""
    pos = np.random.default_rng(seed).uniform(-half, half, (n, 3))
    pos[0] = 0.0
    return pos


def nearest_neighbour_mean(p: np.ndarray) -> float:
    return float(cKDTree(p).query(p, k=2)[0][:, 1].mean())


# ----------------------------------------------------------------- registry
@pytest.mark.parametrize("name, cls", [("random", RandomPolicy), ("gas", GasPolicy),
                                       ("lloyd", LloydPolicy), ("concurrent", ConcurrentPolicy)])
def test_registry_builds_each_baseline(name, cls):
    policy = make_policy(name)
    assert isinstance(policy, cls) and policy.name == name


@pytest.mark.parametrize("factory, match", [
    (lambda: RandomPolicy(sensor_on_prob=1.5), "sensor_on_prob"),
    (lambda: RandomPolicy(sensor_on_prob=0.7, sensor_off_prob=0.7), "sensor_off_prob"),
    (lambda: GasPolicy(unsettle_threshold=0.01, settle_threshold=0.1), "unsettle_threshold"),
    (lambda: GasPolicy(gain=0.0), "gain"),
    (lambda: LloydPolicy(n_samples=4), "n_samples"),
    (lambda: LloydPolicy(tol_on=3.0, tol_off=1.0), "tol_off"),
    (lambda: ConcurrentPolicy(selection="nearest"), "selection"),
    (lambda: ConcurrentPolicy(widen=0.5), "widen"),
    (lambda: ConcurrentPolicy(rendezvous="yes"), "rendezvous"),
])
def test_bad_parameters_raise_naming_them(factory, match):
    with pytest.raises(ValueError, match=match):
        factory()


def test_concurrent_rejects_bad_margin_and_obstacles():
    env = small_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="place_margin"):
        ConcurrentPolicy(place_margin=20.0).reset(env, seed=0)
    env = small_env(obstacles=(Box((2.0, 2.0, 2.0), center=(30.0, 30.0, 30.0)),))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="obstacles"):
        ConcurrentPolicy().reset(env, seed=0)


# ------------------------------------------------------------------ helpers
def test_localise_recovers_global_positions_from_tree_vectors():
    env = swarm_env.parallel_env(scenario="paper-sphere", coverage_samples=1000)
    obs, _ = env.reset(seed=3)
    agents, st = stack_observations(obs)
    slots = agent_slots(agents)
    pos, ok = localise(st, slots)
    assert ok.all()
    np.testing.assert_allclose(pos, env.core.world.pos[slots], atol=1e-3)


def test_project_to_balls_lands_in_every_ball():
    rng = np.random.default_rng(0)
    centres = rng.uniform(-1, 1, (50, 3, 3))
    radii = np.full((50, 3), 2.0)  # all three balls contain the centres' centroid region
    x = rng.uniform(-10, 10, (50, 3))
    out = project_to_balls(x, centres, radii, np.ones((50, 3), dtype=bool), n_iter=200)
    dist = np.linalg.norm(out[:, None, :] - centres, axis=2)
    assert np.all(dist <= radii + 1e-6)


def test_unit_ball_samples_are_uniform_in_the_ball():
    p = unit_ball_samples(4096, seed=0)
    r = np.linalg.norm(p, axis=1)
    assert p.shape == (4096, 3) and r.max() <= 1.0
    # Uniform in volume: P(r <= 1/2) = 1/8, mean 0.
    assert abs(np.mean(r <= 0.5) - 0.125) < 0.02
    assert np.all(np.abs(p.mean(axis=0)) < 0.03)


# ------------------------------------------------------------------- random
def test_random_is_reproducible_by_seed_and_respects_the_action_space():
    env = small_env()

    def actions(seed):
        obs, _ = env.reset(seed=0)
        policy = RandomPolicy()
        policy.reset(env, seed=seed)
        out = []
        for _ in range(15):
            act = policy.act(obs)
            for a, v in act.items():
                assert env.action_space(a).contains(v)
            out.append(np.stack([act[a] for a in sorted(act)]))
            obs, *_ = env.step(act)
        return np.stack(out)

    a, b, c = actions(1), actions(1), actions(2)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_random_sensor_commands_follow_their_probabilities():
    env = small_env()
    obs, _ = env.reset(seed=0)
    policy = RandomPolicy(sensor_on_prob=0.1, sensor_off_prob=0.3, flock_prob=0.0)
    policy.reset(env, seed=0)
    cmds = np.concatenate([np.array([v[3] for v in policy.act(obs).values()]) for _ in range(200)])
    n = len(cmds)
    for value, p in ((1.0, 0.1), (-1.0, 0.3), (0.0, 0.6)):
        assert abs(np.mean(cmds == value) - p) < 4 * np.sqrt(p * (1 - p) / n)
    assert all(v[4] == 0.0 for v in policy.act(obs).values())


def test_random_swarm_senses_and_covers_part_of_the_shape():
    env = small_env()
    summary = rollout(env, RandomPolicy(), seed=0, max_steps=60)
    # About half the ARs sense at any time, so some of the shape is covered.
    assert summary["coverage"] > 0.2
    assert 0 < summary["ars_deployed"] < 29


# ---------------------------------------------------------------------- gas
def test_repulsion_pushes_apart_and_fades_at_the_radius():
    rel = np.array([[[3.0, 0.0, 0.0], [0.0, 12.0, 0.0], [0.0, 0.0, 0.0]]])
    mask = np.array([[1.0, 1.0, 0.0]])
    f = repulsion(rel, mask, radius=10.0)
    # Only the closeAR inside the radius pushes, away from it, with weight 1 - 3/10.
    np.testing.assert_allclose(f, [[-0.7, 0.0, 0.0]])
    coincident = repulsion(np.zeros((1, 1, 3)), np.ones((1, 1)), 10.0)
    assert np.linalg.norm(coincident) == pytest.approx(1.0)


def gas_env(n: int = 12, seed: int = 0) -> swarm_env.SwarmEnv:
    return swarm_env.parallel_env(shape=Sphere(100.0), r_sc=25.0, n_agents=n, init="given",
                                  init_positions=cluster(n, 4.0, seed), noise=0.5,
                                  coverage_samples=2000, max_steps=300)


def test_gas_particles_inside_spread_apart_and_disconnect_the_network():
    env = gas_env()
    summary = rollout(env, GasPolicy(), seed=0, record=True)
    start, end = summary["positions"][0][:12], summary["positions"][-1][:12]
    # Repulsion spreads the packed cluster to about the link range ...
    assert nearest_neighbour_mean(end) > 5 * nearest_neighbour_mean(start)
    # ... and nothing holds neighbours together: the paper's point about ref. [1].
    assert not summary["connected_all_steps"]
    assert summary["min_connected_fraction"] < 1.0


def test_gas_settled_particles_sense_and_outsiders_wander_blind():
    env = gas_env()
    rollout(env, GasPolicy(), seed=0, max_steps=150)
    # Settled particles inside the shape switched their sensors on.
    assert env.core.world.sensing[env.core.world.alive].sum() > 6
    # A swarm entirely outside its shape: every AR wanders with its sensor off.
    far = swarm_env.parallel_env(shape=Sphere(5.0, center=(300.0, 0.0, 0.0)), r_sc=25.0, n_agents=8,
                                 init="given", init_positions=cluster(8, 4.0), noise=0.5,
                                 coverage_samples=500)
    obs, _ = far.reset(seed=0)
    policy = GasPolicy()
    policy.reset(far, seed=0)
    act = policy.act(obs)
    v = np.array([a[:3] for a in act.values()])
    assert np.allclose(np.linalg.norm(v, axis=1), 1.0)
    assert all(a[3] <= 0 for a in act.values())


# -------------------------------------------------------------------- lloyd
def test_voronoi_centroid_moves_away_from_a_neighbour():
    offsets = 10.0 * unit_ball_samples(2048)
    inside = np.ones((2, len(offsets)), dtype=bool)
    rel = np.array([[[8.0, 0.0, 0.0]], [[0.0, 0.0, 0.0]]])
    mask = np.array([[1.0], [0.0]])
    c, count = voronoi_centroids(offsets, rel, mask, inside)
    # Alone: the centroid of the whole ball is the AR itself.
    assert np.linalg.norm(c[1]) < 0.2 and count[1] == len(offsets)
    # A neighbour at +x cuts the cell at x = 4: the centroid lies towards -x.
    assert c[0, 0] < -1.0 and abs(c[0, 1]) < 0.3 and count[0] < len(offsets)


def test_spanning_tree_neighbours_form_a_spanning_tree():
    env = swarm_env.parallel_env(scenario="paper-sphere", coverage_samples=1000)
    obs, _ = env.reset(seed=0)
    agents, st = stack_observations(obs)
    nbr = spanning_tree_neighbours(st, agent_slots(agents))
    edges = {(min(i, j), max(i, j)) for i, row in enumerate(nbr) for j in row if j >= 0}
    assert len(edges) == len(agents) - 1
    import networkx as nx
    g = nx.Graph(list(edges))
    assert nx.is_connected(g) and g.number_of_nodes() == len(agents)
    # Tree edges are real links (shorter than r_sc).
    pos = env.core.world.pos[agent_slots(agents)]
    assert max(np.linalg.norm(pos[i] - pos[j]) for i, j in edges) < env.config.r_sc


def test_lloyd_lowers_the_locational_cost_and_keeps_the_network_connected():
    env = small_env()
    policy = LloydPolicy()
    summary = rollout(env, policy, seed=0, record=True)
    samples = env.core.coverage.samples
    r = env.config.r_sc
    before = locational_cost(samples, summary["positions"][0][:30], r)
    after = locational_cost(samples, summary["positions"][-1][:30], r)
    assert after < 0.5 * before
    assert summary["coverage_curve"][-1] > summary["coverage_curve"][1]
    assert summary["coverage"] >= 0.99
    assert summary["connected_all_steps"]


# --------------------------------------------------------------- concurrent
def test_concurrent_covers_connected_at_every_step_moving_only_the_placed_ars():
    env = small_env()
    policy = ConcurrentPolicy()
    summary = rollout(env, policy, seed=0)
    assert summary["terminated"] and summary["completion_time_s"] is not None
    assert summary["coverage"] >= 0.99
    assert summary["connected_all_steps"]
    # Idle ARs never move: every AR that maneuvered was sent to a frontierPt.
    assert summary["ars_moved"] == policy.n_claims
    assert summary["ars_deployed"] <= policy.n_claims
    # Many ARs travel at the same time (the point of the controller).
    assert policy.n_claims > 10


def test_concurrent_with_rendezvous_first_meets_eq7_then_forms():
    from swarm_env.wrappers import MetricsRecorder

    env = small_env()
    rec = MetricsRecorder(env)
    obs, _ = rec.reset(seed=1)
    policy = ConcurrentPolicy(rendezvous=True)
    policy.reset(env, seed=1)
    while env.agents:
        obs, *_ = rec.step(policy.act(obs))
    s = rec.summary()
    assert s["rendezvous_time_s"] is not None
    assert s["completion_time_s"] is not None and s["coverage"] >= 0.99
    assert s["connected_all_steps"]
    assert s["ars_moved"] == policy.n_claims


def test_concurrent_leader_outside_the_shape_gathers_and_approaches_it():
    shape = Sphere(20.0, center=(80.0, 0.0, 0.0))
    env = swarm_env.parallel_env(shape=shape, r_sc=15.0, n_agents=20, init="given",
                                 init_positions=cluster(20, 4.0), noise=0.5, coverage_samples=2000,
                                 max_steps=1500)
    policy = ConcurrentPolicy()
    summary = rollout(env, policy, seed=0)
    assert policy.phase == "form"
    # The leader itself flew to the shape (Section 4.2) and the others followed.
    assert env.core.world.moved[0] and np.linalg.norm(env.core.world.pos[0]) > 40.0
    assert summary["completion_time_s"] is not None and summary["coverage"] >= 0.99
    assert summary["connected_all_steps"]


def test_concurrent_is_faster_than_the_paper_policy_with_no_more_ars_moved():
    paper = pytest.importorskip("swarm_env.policies.paper")
    from swarm_env.wrappers import MetricsRecorder

    def run(policy, seed):
        env = small_env()
        rec = MetricsRecorder(env)
        obs, _ = rec.reset(seed=seed)
        policy.reset(env, seed=seed)
        while env.agents:
            obs, *_ = rec.step(policy.act(obs))
        return rec.summary()

    ours = run(ConcurrentPolicy(), 0)
    ref = run(paper.PaperPolicy(), 0)
    assert ours["completion_time_s"] is not None and ref["completion_time_s"] is not None
    assert ours["completion_time_s"] <= ref["completion_time_s"] / 5
    assert ours["ars_moved"] <= ref["ars_moved"]
    assert ours["coverage"] >= 0.99 and ours["connected_all_steps"]


def test_concurrent_takes_about_the_longest_single_trip_not_the_sum():
    env = swarm_env.parallel_env(scenario="paper-box", coverage_samples=4000)
    policy = ConcurrentPolicy()
    summary = rollout(env, policy, seed=0, record=True)
    start, end = summary["positions"][0], summary["positions"][-1]
    trips = np.linalg.norm(end - start, axis=1)[env.core.world.moved]
    assert summary["completion_time_s"] is not None and summary["connected_all_steps"]
    # A chain of placements along the box travels as a train: the whole
    # formation takes little more than its longest straight trip, far less
    # than the sum of the trips (what one-at-a-time placement costs).
    assert summary["completion_time_s"] < 1.5 * trips.max()
    assert summary["completion_time_s"] < 0.5 * trips.sum()
