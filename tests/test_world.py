"""World: Eq. (10) dynamics, speed limit, noise, obstacles, failures, Eq. (9) deployment."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest

from swarm_env.engine.world import LEADER, World, deploy_paper, deploy_rendezvoused
from swarm_env.geometry import Box


def _world(pos, max_speed=1.0):
    pos = np.asarray(pos, dtype=float)
    w = World(len(pos), np.broadcast_to(max_speed, (len(pos),)))
    w.place(pos)
    return w


def test_eq10_without_noise_is_u_plus_v_dt(rng):
    pos = rng.uniform(-10, 10, size=(50, 3))
    w = _world(pos, max_speed=2.0)
    v = rng.uniform(-1, 1, size=(50, 3))  # norms <= sqrt(3) < S_i = 2: no clipping
    w.step(v, 0.5, 0.0, rng)
    np.testing.assert_allclose(w.pos, pos + 0.5 * v, rtol=0, atol=1e-12)
    np.testing.assert_allclose(w.velocity, v)
    np.testing.assert_allclose(w.path_length, 0.5 * np.linalg.norm(v, axis=1))
    assert w.moved.all()


def test_speed_is_clipped_to_each_ars_max_speed(rng):
    pos = np.zeros((4, 3))
    speeds = np.array([1.0, 2.0, 0.5, 3.0])
    w = World(4, speeds)
    w.place(pos)
    v = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, -10.0], [0.1, 0.0, 0.0], [1.0, 1.0, 1.0]])
    w.step(v, 2.0, 0.0, rng)
    disp = w.pos / 2.0
    expected_speed = np.minimum(np.linalg.norm(v, axis=1), speeds)
    np.testing.assert_allclose(np.linalg.norm(disp, axis=1), expected_speed)
    # Direction is kept; only the magnitude is limited.
    np.testing.assert_allclose(disp / np.linalg.norm(disp, axis=1, keepdims=True),
                               v / np.linalg.norm(v, axis=1, keepdims=True))
    assert np.all(np.linalg.norm(w.velocity, axis=1) <= speeds + 1e-12)


def test_noise_only_on_commanded_ars(rng):
    n = 4000
    pos = rng.uniform(-100, 100, size=(n, 3))
    w = _world(pos)
    v = np.zeros((n, 3))
    movers = np.arange(n) % 2 == 0
    v[movers] = [0.3, 0.0, -0.4]
    w.step(v, 1.0, 2.0, rng)
    np.testing.assert_array_equal(w.pos[~movers], pos[~movers])
    resid = w.pos[movers] - pos[movers] - v[movers]
    assert np.std(resid) == pytest.approx(2.0, rel=0.04)
    np.testing.assert_allclose(resid.mean(axis=0), 0.0, atol=0.1)
    np.testing.assert_array_equal(w.moved, movers)


def test_station_noise_shakes_every_alive_ar(rng):
    n = 4000
    pos = rng.uniform(-100, 100, size=(n, 3))
    w = _world(pos)
    w.alive[-100:] = False  # the dead stay put
    w.step(np.zeros((n, 3)), 1.0, 0.5, rng, station_noise=True)
    resid = w.pos[:-100] - pos[:-100]
    assert np.std(resid) == pytest.approx(0.5, rel=0.04)
    np.testing.assert_array_equal(w.pos[-100:], pos[-100:])
    assert not w.moved.any()  # noise is not a maneuver


def test_dynamics_are_reproducible_by_seed():
    out = []
    for _ in range(2):
        w = _world(np.zeros((10, 3)))
        r = np.random.default_rng(5)
        for _ in range(5):
            w.step(np.ones((10, 3)), 1.0, 1.0, r)
        out.append(w.pos.copy())
    np.testing.assert_array_equal(out[0], out[1])


def test_dead_ars_do_not_move(rng):
    w = _world(np.zeros((3, 3)))
    w.destroy([2])
    w.step(np.ones((3, 3)), 1.0, 1.0, rng)
    np.testing.assert_array_equal(w.pos[2], 0.0)
    assert w.path_length[2] == 0 and not w.moved[2]


def test_obstacles_refuse_tunnelling_moves_and_count_collisions(rng):
    wall = Box((1.0, 10.0, 10.0))  # x in [-0.5, 0.5]
    pos = np.array([[-2.0, 0.0, 0.0],   # would jump clean through the wall
                    [-2.0, 0.0, 0.0],   # would stop inside it
                    [-2.0, 8.0, 0.0],   # passes beside it
                    [-3.0, 0.0, 0.0]])  # stays short of it
    w = _world(pos, max_speed=10.0)
    v = np.array([[4.0, 0, 0], [2.0, 0, 0], [4.0, 0, 0], [1.0, 0, 0]])
    collided = w.step(v, 1.0, 0.0, rng, obstacles=[wall])
    np.testing.assert_array_equal(collided, [True, True, False, False])
    np.testing.assert_array_equal(w.collisions, [1, 1, 0, 0])
    np.testing.assert_array_equal(w.pos[:2], pos[:2])
    np.testing.assert_allclose(w.pos[2:], pos[2:] + v[2:])
    # The refusal repeats, and the count accumulates.
    w.step(v, 1.0, 0.0, rng, obstacles=[wall])
    np.testing.assert_array_equal(w.collisions, [2, 2, 0, 0])
    assert not wall.contains(w.pos).any()


def test_noisy_moves_never_enter_an_obstacle(rng):
    wall = Box((2.0, 40.0, 40.0))
    pos = np.column_stack([rng.uniform(-3.0, -1.5, 500), rng.uniform(-10, 10, (500, 2))])
    w = _world(pos, max_speed=5.0)
    v = np.zeros((500, 3))
    v[:, 0] = 5.0
    for _ in range(3):
        w.step(v, 1.0, 1.0, rng, obstacles=[wall])
        assert not wall.contains(w.pos).any()
        assert (w.pos[:, 0] < 0).all()  # nobody got to the other side
    assert w.collisions.sum() > 0


def test_destroy_and_add_semantics(rng):
    w = World(8, np.ones(8))
    w.place(np.zeros((5, 3)) + [10.0, 0.0, 0.0])  # 5 alive, 3 reserve slots
    w.sensing[:5] = True
    w.destroy([2, 4])
    np.testing.assert_array_equal(w.alive, [1, 1, 0, 1, 0, 0, 0, 0])
    np.testing.assert_array_equal(w.sensing, [1, 1, 0, 1, 0, 0, 0, 0])
    np.testing.assert_array_equal(w.destroyed, [0, 0, 1, 0, 1, 0, 0, 0])
    # Destroyed slots are not reused: only never-used slots are free.
    np.testing.assert_array_equal(w.free_slots(), [5, 6, 7])
    w.pos[LEADER] = [1.0, 2.0, 3.0]
    slots = w.add(2, 1.0, rng)
    np.testing.assert_array_equal(slots, [5, 6])
    assert w.alive[slots].all() and not w.sensing[slots].any()
    assert np.all(np.linalg.norm(w.pos[slots] - [1.0, 2.0, 3.0], axis=1) <= 0.5)
    with pytest.raises(ValueError, match=r"m=2 is invalid: allowed 1\.\.1"):
        w.add(2, 1.0, rng)
    with pytest.raises(ValueError, match=r"m=0 is invalid"):
        w.add(0, 1.0, rng)


def test_leader_cannot_be_destroyed():
    w = _world(np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"leader \(u_1\) cannot be destroyed"):
        w.destroy([1, LEADER])
    assert w.alive.all()
    with pytest.raises(ValueError, match=r"out of range"):
        w.destroy([3])


def _connected(pos, r_sc):
    g = nx.Graph()
    g.add_nodes_from(range(len(pos)))
    d = np.linalg.norm(pos[:, None] - pos[None], axis=2)
    g.add_edges_from(zip(*np.nonzero(np.triu(d < r_sc, k=1))))
    return nx.is_connected(g)


def test_eq9_deployment_in_the_cube_and_connected():
    pos = deploy_paper(100, 70.0, 50.0, np.random.default_rng(0))
    assert pos.shape == (100, 3)
    np.testing.assert_array_equal(pos[LEADER], 0.0)
    assert (pos >= 0).all() and (pos <= 70).all()
    assert _connected(pos, 50.0)
    # Uniform in the cube: the mean is near the centre (std of the mean ~ 2 m).
    np.testing.assert_allclose(pos[1:].mean(axis=0), 35.0, atol=7.0)
    np.testing.assert_array_equal(pos, deploy_paper(100, 70.0, 50.0, np.random.default_rng(0)))


def test_eq9_deployment_resamples_until_connected():
    # With r_sc = 25 m most draws of 30 ARs in the 70 m cube are disconnected.
    rng = np.random.default_rng(1)
    draws = [rng.random((29, 3)) * 70.0 for _ in range(20)]
    assert sum(_connected(np.vstack([np.zeros(3), d]), 25.0) for d in draws) < 20
    for seed in range(5):
        pos = deploy_paper(30, 70.0, 25.0, np.random.default_rng(seed))
        assert _connected(pos, 25.0)


def test_eq9_deployment_keeps_ars_out_of_obstacles():
    # A 30 m cube in the middle of the 70 m cube: 8 % of it, so nearly every
    # plain draw of 99 ARs puts some inside, where they would be cut off.
    wall = Box((30.0, 30.0, 30.0), (35.0, 35.0, 35.0))
    pos = deploy_paper(100, 70.0, 50.0, np.random.default_rng(0), obstacles=[wall])
    assert not wall.contains(pos).any()
    assert (pos >= 0).all() and (pos <= 70).all()
    np.testing.assert_array_equal(pos[LEADER], 0.0)
    with pytest.raises(ValueError, match=r"obstacles fill too much of the deployment cube"):
        deploy_paper(10, 70.0, 50.0, np.random.default_rng(0), obstacles=[Box((200.0,) * 3)])


def test_eq9_deployment_gives_up_with_a_clear_error():
    with pytest.raises(ValueError, match=r"never gave a connected network.*assumption A3"):
        deploy_paper(40, 70.0, 1.0, np.random.default_rng(0))


def test_rendezvoused_deployment_within_eps_of_the_leader():
    pos = deploy_rendezvoused(200, 2.0, np.random.default_rng(0))
    np.testing.assert_array_equal(pos[LEADER], 0.0)
    assert np.all(np.linalg.norm(pos, axis=1) <= 1.0)  # eps / 2: any two within eps (Eq. 7)
    assert np.linalg.norm(pos[:, None] - pos[None], axis=2).max() < 2.0
