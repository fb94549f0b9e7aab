"""Realism the paper assumes away: sensing noise, lossy and slow BFS messages, missed broadcasts."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest

import swarm_env
from swarm_env import _kernels as _k
from swarm_env.config import SwarmConfig
from swarm_env.engine.messaging import DistributedBFS
from swarm_env.network import build_network
from swarm_env.schema import OBS_KEYS

SMALL = dict(scenario="small-sphere", n_agents=14, coverage_samples=500, max_steps=60)


def _graph(rng, n=90, extent=100.0, r_sc=22.0):
    """A connected random geometric graph (resampled until connected) and its networkx twin."""
    while True:
        pos = rng.uniform(0.0, extent, (n, 3))
        net = build_network(pos, np.ones(n, bool), r_sc)
        if net.n_components == 1:
            break
    g = nx.Graph()
    g.add_nodes_from(range(n))
    g.add_edges_from(map(tuple, net.edges))
    net.pos = pos
    return net, g


def _exact(g, roots):
    d = nx.multi_source_dijkstra_path_length(g, set(roots))
    return np.array([d.get(i, -1) for i in range(g.number_of_nodes())])


def _rounds(net, roots, delay, p_loss, steps, rng, start=None):
    """Yield the DistributedBFS after each of ``steps`` rounds on a fixed graph."""
    n = len(net.alive)
    m = DistributedBFS(n, delay, p_loss)
    if start is not None:
        m.start(*start, net.indptr, net.indices)
    is_root = np.zeros(n, bool)
    is_root[list(roots)] = True
    for _ in range(steps):
        u = rng.random(len(net.indices)) if p_loss > 0 else np.zeros(0)
        m.round(net.indptr, net.indices, is_root, net.alive, u)
        yield m


@pytest.mark.parametrize("roots", [[0], [3, 40, 77]])
def test_message_bfs_converges_to_the_exact_bfs_within_the_farthest_hop_count(rng, roots):
    net, g = _graph(rng)
    exact = _exact(g, roots)
    ecc = int(exact.max())
    assert ecc >= 3  # a graph deep enough for the rounds to matter
    assert ecc <= nx.diameter(g)
    kernel_hops = _k.bfs(net.indptr, net.indices, np.array(roots, np.int64))[0]
    np.testing.assert_array_equal(kernel_hops, exact)
    for t, m in enumerate(_rounds(net, roots, 0, 0.0, ecc + 5, rng), start=1):
        # Synchronous Bellman-Ford: after t rounds every AR within t hops is exact ...
        near = exact <= t
        np.testing.assert_array_equal(m.hops[near], exact[near])
        # ... and the others have heard nothing yet.
        assert np.all(m.hops[~near] == -1)
        if t == ecc:
            assert t <= nx.diameter(g)
        if t >= ecc:
            np.testing.assert_array_equal(m.hops, exact)
            # Parents: a neighbour one hop nearer a root (a BFS tree of the graph).
            for i in range(len(exact)):
                p = m.parent[i]
                if i in roots:
                    assert p == -1
                else:
                    assert g.has_edge(i, p) and exact[p] == exact[i] - 1


@pytest.mark.parametrize("delay", [0, 3])
def test_lossy_slow_messages_give_stale_hop_counts_never_below_the_true_ones(rng, delay):
    net, g = _graph(rng)
    exact = _exact(g, [0])
    settled = _k.bfs(net.indptr, net.indices, np.array([0], np.int64))
    ever_wrong = False
    for m in _rounds(net, [0], delay, 0.3, 60, rng):
        known = m.hops >= 0
        # Every count is the length of a walk to the root: never shorter than the shortest.
        assert np.all(m.hops[known] >= exact[known])
        for i in np.flatnonzero(known & (m.parent >= 0)):
            assert g.has_edge(i, m.parent[i])
        ever_wrong |= bool(np.any(m.hops != exact))
    assert ever_wrong  # from scratch, with losses, the counts are stale for a while
    # From the settled counts on a fixed graph a loss changes nothing: every
    # message heard says the same.
    for m in _rounds(net, [0], delay, 0.3, 20, rng, start=settled[:2]):
        np.testing.assert_array_equal(m.hops, exact)


def test_delay_slows_convergence_by_its_steps_per_hop(rng):
    net, g = _graph(rng)
    exact = _exact(g, [0])
    ecc = int(exact.max())
    d = 2
    hist = [m.hops.copy() for m in _rounds(net, [0], d, 0.0, (d + 1) * ecc + 2, rng)]
    # A count needs d + 1 rounds per hop: first exact everywhere after (d + 1) ecc rounds.
    first = next(t for t, h in enumerate(hist, start=1) if np.array_equal(h, exact))
    assert first == (d + 1) * ecc


def test_a_part_cut_off_from_the_leader_counts_up_to_unreachable(rng):
    net, g = _graph(rng, n=40, extent=60.0, r_sc=22.0)
    n = len(net.alive)
    settled = _k.bfs(net.indptr, net.indices, np.array([0], np.int64))
    # Cut the leader off: its links vanish, the others still believe their old counts.
    alive = net.alive.copy()
    cut = build_network(10.0 * np.arange(3 * n, dtype=float).reshape(n, 3), alive, 1.0)
    assert len(cut.indices) == 0
    m = DistributedBFS(n, 0, 0.0)
    m.start(settled[0], settled[1], net.indptr, net.indices)
    is_root = np.zeros(n, bool)
    is_root[0] = True
    for _ in range(2):
        m.round(cut.indptr, cut.indices, is_root, alive, np.zeros(0))
    # Isolated ARs hear nothing and have no parent left: unreachable at once.
    assert m.hops[0] == 0 and np.all(m.hops[1:] == -1)
    # Without the leader but with the rest of the links the counts grow (each
    # AR believes a neighbour's old count) until the cap: unreachable.
    m.start(settled[0], settled[1], net.indptr, net.indices)
    is_root[0] = False
    alive[0] = False
    rest = build_network(net.pos, alive, 22.0)
    for t in range(3 * n):
        m.round(rest.indptr, rest.indices, is_root, alive, np.zeros(0))
        if t == 2:
            assert np.any(m.hops > settled[0])  # counting up, not yet unreachable
    assert np.all(m.hops == -1)


def _run(env, steps, seed=3):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    seen = [obs]
    for _ in range(steps):
        acts = rng.uniform(-1.0, 1.0, (len(env.agents), 5)).astype(np.float32)
        acts[:, 3] *= 0.6
        obs, *_ = env.step(dict(zip(env.agents, acts)))
        seen.append(obs)
    return seen


def test_sensing_noise_perturbs_the_readings_not_the_world():
    sn, sb = 0.8, 0.03
    env = swarm_env.parallel_env(**SMALL, sense_noise=sn, sense_noise_bearing=sb)
    _run(env, 5)
    obs = env.observe()
    assert env.observe()["u_2"]["close_rel"].tobytes() == obs["u_2"]["close_rel"].tobytes()
    pos = env.core.world.pos
    range_err, angle_err = [], []
    for a in env.agents:
        i = env.agent_name_mapping[a]
        o = obs[a]
        for c in np.flatnonzero(o["close_mask"]):
            j = int(o["close_id"][c])
            true = pos[j] - pos[i]
            meas = o["close_rel"][c].astype(np.float64)
            range_err.append(np.linalg.norm(meas) - np.linalg.norm(true))
            cos = meas @ true / (np.linalg.norm(meas) * np.linalg.norm(true))
            angle_err.append(np.arccos(np.clip(cos, -1.0, 1.0)))
        # One reading per neighbour and step: a parent's vector is its closeAR column's.
        for t in range(2):
            p = int(o["parents_id"][t])
            cols = np.flatnonzero((o["close_id"] == p) & (o["close_mask"] > 0))
            if p >= 0 and len(cols):
                np.testing.assert_array_equal(o["parents_rel"][t], o["close_rel"][cols[0]])
    range_err = np.array(range_err)
    assert len(range_err) > 100
    assert abs(range_err.mean()) < 0.3 and 0.6 < range_err.std() < 1.0
    # The tilt of a 2-D Gaussian of std sb per axis: Rayleigh, mean sb sqrt(pi / 2).
    assert 0.7 * sb * np.sqrt(np.pi / 2) < np.mean(angle_err) < 1.3 * sb * np.sqrt(np.pi / 2)
    # frontierPt vectors of the holders: about r_sc long, not exactly.
    holders = env.core.frontier.holder_idx
    assert len(holders)
    name = env.possible_agents[int(holders[0])]
    fr = obs[name]["frontier_rel"][obs[name]["frontier_mask"] > 0]
    lengths = np.linalg.norm(fr, axis=1)
    assert np.all(np.abs(lengths - env.core.r_sc) < 6 * sn) and np.std(lengths) > 0.3 * sn
    np.testing.assert_array_equal(obs.stacked["frontier_rel"][list(obs).index(name)],
                                  obs[name]["frontier_rel"])


def test_all_keys_zero_draw_nothing_extra():
    """Every realism key at 0 leaves the generator's sequence and the observations as they were."""
    a = swarm_env.parallel_env(**SMALL)
    b = swarm_env.parallel_env(**SMALL, sense_noise=0.0, message_loss=0.0, message_delay=0,
                               broadcast_loss=0.0, sense_noise_bearing=0.0)
    for oa, ob in zip(_run(a, 10), _run(b, 10)):
        for agent in oa:
            for key in OBS_KEYS:
                assert oa[agent][key].tobytes() == ob[agent][key].tobytes()
    assert a.core.rng.random() == b.core.rng.random()


def test_message_loss_shows_stale_hops_while_metrics_keep_the_truth():
    env = swarm_env.parallel_env(**SMALL, message_loss=0.4, message_delay=1)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(3)
    stale = 0
    for _ in range(40):
        core = env.core
        for a in obs:
            i = env.agent_name_mapping[a]
            assert obs[a]["self"][0] == core.seen_hops_leader[i]
            assert obs[a]["parents_id"][0] == core.seen_parent_leader[i]
            stale += core.seen_hops_leader[i] != core.hops_leader[i]
        # connected_fraction is the exact BFS's.
        exact = _k.bfs(core.network.indptr, core.network.indices, np.array([0], np.int64))[0]
        assert core.connected_fraction == np.count_nonzero(exact >= 0) / len(core.alive_idx)
        acts = rng.uniform(-1.0, 1.0, (len(env.agents), 5)).astype(np.float32)
        obs, *_ = env.step(dict(zip(env.agents, acts)))
    assert stale > 0


def test_broadcast_loss_zeroes_the_rows_of_the_ars_that_missed_it():
    p = 0.3
    env = swarm_env.parallel_env(**SMALL, broadcast_loss=p)
    missed = total = 0
    for obs in _run(env, 30)[1:]:
        assert np.any(obs["u_1"]["broadcast"])  # the leader hears itself
        rows = np.stack([obs[a]["broadcast"] for a in obs if a != "u_1"])
        missed += np.count_nonzero(~rows.any(axis=1))
        total += len(rows)
        np.testing.assert_array_equal(obs.stacked["broadcast"][1:], rows)
    assert 0.2 < missed / total < 0.4


def test_vector_env_agrees_with_the_parallel_env_under_every_realism_key():
    kw = dict(SMALL, sense_noise=0.5, sense_noise_bearing=0.02, message_loss=0.2,
              message_delay=2, broadcast_loss=0.2)
    v = swarm_env.vector_env(num_envs=2, autoreset_mode="disabled", **kw)
    singles = [swarm_env.parallel_env(**kw) for _ in range(2)]
    vobs, _ = v.reset(seed=5)
    sobs = [e.reset(seed=5 + k)[0] for k, e in enumerate(singles)]
    rng = np.random.default_rng(0)
    for _ in range(15):
        for k, e in enumerate(singles):
            for agent in e.agents:
                i = e.agent_name_mapping[agent]
                for key in OBS_KEYS:
                    assert vobs[key][k, i].tobytes() == sobs[k][agent][key].tobytes(), (k, agent, key)
        acts = rng.uniform(-1.0, 1.0, (2, v.n_slots, 5)).astype(np.float32)
        vobs, *_ = v.step(acts)
        sobs = [e.step({a: acts[k, e.agent_name_mapping[a]] for a in e.agents})[0]
                for k, e in enumerate(singles)]


def test_default_deployment_cube_fits_any_swarm():
    assert SwarmConfig.from_kwargs().deployment_extent() == 70.0
    assert SwarmConfig.from_kwargs(n_agents=400, r_sc=70.0).deployment_extent() == 70.0
    small = SwarmConfig.from_kwargs(n_agents=7, r_sc=30.0)
    assert small.deployment_extent() == pytest.approx(70.0 * 0.6 * 0.07 ** (1 / 3))
    assert SwarmConfig.from_kwargs(n_agents=7, init_extent=50.0).deployment_extent() == 50.0
    # A replaced config derives its own default (none is frozen into the field).
    assert SwarmConfig.from_kwargs().replace(n_agents=7, r_sc=30.0).deployment_extent() \
        == small.deployment_extent()


@pytest.mark.parametrize("n, r_sc", [(7, 30.0), (3, 5.0), (20, 12.0)])
def test_default_deployment_starts_connected_for_small_swarms(n, r_sc):
    import trimesh

    ring = trimesh.creation.annulus(r_min=60.0, r_max=90.0, height=30.0)
    for seed in range(3):
        env = swarm_env.parallel_env(shape=ring, n_agents=n, r_sc=r_sc, coverage_samples=500,
                                     rendezvous_eps=min(2.0, r_sc / 2))
        _, infos = env.reset(seed=seed)
        assert infos["u_1"]["connected"]


def test_concurrent_margins_grow_with_the_sensing_noise():
    from swarm_env.baselines.concurrent import ConcurrentPolicy

    margins = []
    for sn in (0.0, 1.0, 100.0):
        env = swarm_env.parallel_env(**SMALL, sense_noise=sn)
        env.reset(seed=0)
        pol = ConcurrentPolicy()
        pol.reset(env, seed=0)
        margins.append((env.core.r_sc - pol.ranges.r_place, pol.ranges.r_follow))
    (m0, f0), (m1, f1), (m2, f2) = margins
    noise = 0.5  # small-sphere's process noise
    assert m0 == pytest.approx(max(1.5 * noise, 0.01 * 25.0) + 4.5 * noise)
    assert m1 == pytest.approx(m0 + 3.0) and f1 == pytest.approx(f0 - 3.0)
    # Capped: the targets stay beyond r_sc / 2 of their holder.
    assert m2 == pytest.approx(0.45 * 25.0) and f2 == pytest.approx(12.5)


def test_concurrent_stays_connected_under_heavy_sensing_noise():
    """sense_noise = 4 m broke a link on paper-sphere (min connected fraction 0.990) before the margin."""
    from swarm_env.evaluate import run_episode

    rec = run_episode("concurrent", "paper-sphere", seed=0,
                      overrides={"sense_noise": 4.0, "message_loss": 0.2})
    assert rec["outcome"] == "formed" and rec["coverage"] >= 0.99
    assert rec["connected_all_steps"], rec["min_connected_fraction"]
