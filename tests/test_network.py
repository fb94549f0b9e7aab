"""Network: neighbours, line of sight, distributed BFS (Section 4.1), closeARs (A1)."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest
from scipy.spatial import cKDTree

from swarm_env.engine.proximity import close_ars
from swarm_env.geometry import Box, Sphere
from swarm_env.network import bfs_hops, build_network


def _brute_edges(pos, alive, r_sc, blocked=None):
    """All alive pairs i < j closer than r_sc (strictly), by a double loop."""
    out = set()
    n = len(pos)
    for i in range(n):
        for j in range(i + 1, n):
            if alive[i] and alive[j] and np.linalg.norm(pos[i] - pos[j]) < r_sc:
                if blocked is None or not blocked(pos[i], pos[j]):
                    out.add((i, j))
    return out


def _nx_graph(n, edges):
    g = nx.Graph()
    g.add_nodes_from(range(n))
    g.add_edges_from(edges)
    return g


@pytest.fixture
def swarm(rng):
    """120 ARs in a 100 m cube, a fifth of them dead, r_sc = 18 m (several components)."""
    pos = rng.uniform(0.0, 100.0, size=(120, 3))
    alive = rng.random(120) > 0.2
    alive[0] = True
    return pos, alive, 18.0


def test_neighbour_edges_match_pairwise_distances(swarm):
    pos, alive, r_sc = swarm
    net = build_network(pos, alive, r_sc)
    got = {tuple(e) for e in np.sort(net.edges, axis=1).tolist()}
    assert got == _brute_edges(pos, alive, r_sc)
    assert len(got) > 50
    # The adjacency matrix is the same graph, symmetric.
    dense = net.graph.toarray() != 0
    assert (dense == dense.T).all()
    assert {(i, j) for i, j in zip(*np.nonzero(np.triu(dense)))} == got


def test_neighbours_need_strictly_less_than_r_sc():
    pos = np.array([[0.0, 0, 0], [8.0, 0, 0], [16.0 - 1e-9, 0, 0]])
    net = build_network(pos, np.ones(3, bool), 8.0)
    # 0-1 exactly r_sc apart: not neighbours; 1-2 just under: neighbours.
    assert {tuple(e) for e in np.sort(net.edges, axis=1).tolist()} == {(1, 2)}
    assert net.n_components == 2


def test_components_and_labels_match_networkx(swarm):
    pos, alive, r_sc = swarm
    net = build_network(pos, alive, r_sc)
    g = _nx_graph(len(pos), _brute_edges(pos, alive, r_sc)).subgraph(np.flatnonzero(alive))
    comps = list(nx.connected_components(g))
    assert net.n_components == len(comps) > 1
    assert (net.labels[~alive] == -1).all()
    for comp in comps:
        labels = net.labels[list(comp)]
        assert (labels == labels[0]).all()
    assert len({net.labels[next(iter(c))] for c in comps}) == len(comps)
    # connected_to: the alive ARs in the leader's component.
    leader_comp = next(c for c in comps if 0 in c)
    np.testing.assert_array_equal(np.flatnonzero(net.connected_to(0, alive)), sorted(leader_comp))


def test_dead_root_is_connected_to_nothing(swarm):
    pos, alive, r_sc = swarm
    alive = alive.copy()
    alive[0] = False
    net = build_network(pos, alive, r_sc)
    assert not net.connected_to(0, alive).any()


def test_line_of_sight_box_blocks_a_pair():
    # 0 and 1 face each other through a 2 m cube; 2 and 3 pass beside it.
    pos = np.array([[-4.0, 0, 0], [4.0, 0, 0], [-4.0, 5.0, 0], [4.0, 5.0, 0]])
    alive = np.ones(4, bool)
    wall = Box((2.0, 2.0, 2.0))
    free = build_network(pos, alive, 10.0)
    assert {tuple(e) for e in np.sort(free.edges, axis=1).tolist()} == \
        {(0, 1), (2, 3), (0, 2), (1, 3), (0, 3), (1, 2)}
    net = build_network(pos, alive, 10.0, obstacles=[wall])
    assert {tuple(e) for e in np.sort(net.edges, axis=1).tolist()} == {(2, 3), (0, 2), (1, 3), (0, 3),
                                                                        (1, 2)}
    # A sphere obstacle on the other pair instead.
    net = build_network(pos, alive, 10.0, obstacles=[Sphere(1.0, (0.0, 5.0, 0.0))])
    assert (2, 3) not in {tuple(e) for e in np.sort(net.edges, axis=1).tolist()}
    assert (0, 1) in {tuple(e) for e in np.sort(net.edges, axis=1).tolist()}


def test_line_of_sight_random_swarm_matches_brute_force(rng):
    pos = rng.uniform(-30, 30, size=(80, 3))
    alive = np.ones(80, bool)
    wall = Box((60.0, 60.0, 4.0))  # a slab through the middle of the swarm

    def blocked(a, b):
        t = np.linspace(0, 1, 4001)[:, None]
        return wall.contains(a + t * (b - a)).any()

    net = build_network(pos, alive, 20.0, obstacles=[wall])
    got = {tuple(e) for e in np.sort(net.edges, axis=1).tolist()}
    assert got == _brute_edges(pos, alive, 20.0, blocked)
    assert len(_brute_edges(pos, alive, 20.0)) > len(got) > 0


# --------------------------------------------------------------------------- BFS


def _check_bfs(graph_nx, sources, hops, parent, root):
    n = graph_nx.number_of_nodes()
    ref = nx.multi_source_dijkstra_path_length(graph_nx, set(sources)) if len(sources) else {}
    for v in range(n):
        if v in ref:
            assert hops[v] == ref[v], v
            if hops[v] == 0:
                assert v in sources and parent[v] == -1 and root[v] == v
            else:
                p = parent[v]
                assert graph_nx.has_edge(v, p), (v, p)
                assert hops[p] == hops[v] - 1
                assert root[v] in sources
                assert nx.shortest_path_length(graph_nx, v, root[v]) == hops[v]
        else:
            assert hops[v] == -1 and parent[v] == -1 and root[v] == -1


def test_bfs_from_the_leader_matches_networkx(swarm):
    pos, alive, r_sc = swarm
    net = build_network(pos, alive, r_sc)
    g = _nx_graph(len(pos), _brute_edges(pos, alive, r_sc))
    hops, parent, root = bfs_hops(net.graph, [0])
    _check_bfs(g, [0], hops, parent, root)
    assert hops.max() >= 3 and (hops == -1).any()


def test_multi_source_bfs_matches_networkx(swarm, rng):
    pos, alive, r_sc = swarm
    net = build_network(pos, alive, r_sc)
    g = _nx_graph(len(pos), _brute_edges(pos, alive, r_sc))
    sources = rng.choice(np.flatnonzero(alive), size=6, replace=False)
    hops, parent, root = bfs_hops(net.graph, sources)
    _check_bfs(g, set(sources.tolist()), hops, parent, root)
    assert len(set(root[root >= 0].tolist())) > 1


def test_bfs_on_a_hand_made_chain():
    # 0 - 1 - 2 - 3   4 (isolated); sources 0 and 3.
    pos = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0], [3.0, 0, 0], [9.0, 0, 0]])
    net = build_network(pos, np.ones(5, bool), 1.5)
    hops, parent, root = bfs_hops(net.graph, [0])
    np.testing.assert_array_equal(hops, [0, 1, 2, 3, -1])
    np.testing.assert_array_equal(parent, [-1, 0, 1, 2, -1])
    hops, parent, root = bfs_hops(net.graph, [0, 3])
    np.testing.assert_array_equal(hops, [0, 1, 1, 0, -1])
    np.testing.assert_array_equal(parent, [-1, 0, 3, -1, -1])
    np.testing.assert_array_equal(root, [0, 0, 3, 3, -1])


def test_bfs_without_sources_reaches_nothing(swarm):
    pos, alive, r_sc = swarm
    net = build_network(pos, alive, r_sc)
    for arr in bfs_hops(net.graph, np.zeros(0, dtype=int)):
        assert (arr == -1).all() and arr.shape == (len(pos),)


# --------------------------------------------------------------------------- closeARs


def _brute_close(pos, alive_idx, k, r_sc):
    idx = np.full((len(alive_idx), k), -1)
    dist = np.full((len(alive_idx), k), np.inf)
    for row, i in enumerate(alive_idx):
        others = [(np.linalg.norm(pos[i] - pos[j]), j) for j in alive_idx if j != i]
        others = sorted(o for o in others if o[0] < 2 * r_sc)[:k]
        for c, (d, j) in enumerate(others):
            idx[row, c], dist[row, c] = j, d
    return idx, dist


@pytest.mark.parametrize("n, k", [(60, 8), (5, 8), (1, 4), (9, 8)])
def test_close_ars_match_brute_force(n, k, rng):
    pos = rng.uniform(0, 40, size=(n, 3))
    alive = rng.random(n) > 0.15
    alive[0] = True
    alive_idx = np.flatnonzero(alive)
    r_sc = 6.0
    idx, dist = close_ars(pos, alive_idx, k, r_sc, cKDTree(pos[alive_idx]))
    ref_idx, ref_dist = _brute_close(pos, alive_idx, k, r_sc)
    assert idx.shape == dist.shape == (len(alive_idx), k)
    np.testing.assert_array_equal(idx, ref_idx)
    np.testing.assert_allclose(dist, ref_dist)
    # Never the AR itself, never a dead AR.
    assert not (idx == alive_idx[:, None]).any()
    assert alive[idx[idx >= 0]].all()


def test_close_ars_with_coincident_points_exclude_only_self():
    # Three ARs at the same spot (e.g. after rendezvous) and one 1.5 r_sc away.
    pos = np.array([[0.0, 0, 0], [0.0, 0, 0], [0.0, 0, 0], [3.0, 0, 0], [50.0, 0, 0]])
    alive_idx = np.arange(5)
    idx, dist = close_ars(pos, alive_idx, 3, 2.0, cKDTree(pos))
    for row in range(3):
        others = {0, 1, 2} - {row}
        assert set(idx[row, :2].tolist()) == others
        np.testing.assert_array_equal(dist[row, :2], 0.0)
        assert idx[row, 2] == 3 and dist[row, 2] == pytest.approx(3.0)
    # The far AR has no closeAR: all padding.
    np.testing.assert_array_equal(idx[4], -1)
    assert np.isinf(dist[4]).all()
    # AR 3 sees the three coincident ARs (distance 3 < 2 r_sc = 4) but not AR 4.
    assert set(idx[3].tolist()) == {0, 1, 2}


@pytest.mark.parametrize("k", [2, 8])
def test_close_ars_of_a_fully_coincident_swarm(k):
    # Fewer ARs than k (k = 8) takes another path through the query than k + 1 <= m.
    pos = np.zeros((3, 3))
    idx, dist = close_ars(pos, np.arange(3), k, 2.0, cKDTree(pos))
    for row in range(3):
        assert set(idx[row, :2].tolist()) == {0, 1, 2} - {row}
        np.testing.assert_array_equal(idx[row, 2:], -1)
        np.testing.assert_array_equal(dist[row, :2], 0.0)


def test_close_ars_need_strictly_less_than_two_r_sc():
    pos = np.array([[0.0, 0, 0], [4.0, 0, 0], [0.0, 4.0 - 1e-9, 0]])
    idx, dist = close_ars(pos, np.arange(3), 4, 2.0, cKDTree(pos))
    assert set(idx[0][idx[0] >= 0].tolist()) == {2}


def test_network_forms_agree_whichever_is_given(rng):
    # Proximity hands the env a Network built from raw CSR arrays; build_network
    # one from edges. Edges, scipy graph, CSR and components must agree.
    from swarm_env.engine.proximity import Proximity
    from swarm_env.network import Network

    pos = rng.uniform(0, 100, (60, 3))
    alive = np.ones(60, bool)
    alive[[3, 17]] = False
    ref = build_network(pos, alive, 25.0)
    prox = Proximity(60, 25.0, 6)
    prox.update(pos, alive)
    net = prox.network(alive)
    np.testing.assert_array_equal(net.edges, ref.edges[np.lexsort((ref.edges[:, 1], ref.edges[:, 0]))])
    assert (net.graph != ref.graph).nnz == 0
    np.testing.assert_array_equal(net.indptr, ref.indptr)
    np.testing.assert_array_equal(net.indices, ref.indices)
    assert net.n_components == ref.n_components
    for form in (dict(edges=ref.edges), dict(graph=ref.graph), dict(csr=(net.indptr, net.indices))):
        other = Network(alive=alive, **form)
        np.testing.assert_array_equal(np.sort(other.labels), np.sort(ref.labels))
        hops, parent, root = bfs_hops(other, [0])
        hops_ref, _, _ = bfs_hops(ref.graph, [0])
        np.testing.assert_array_equal(hops, hops_ref)
    with pytest.raises(ValueError, match="edges, graph or csr"):
        Network(alive=alive)
