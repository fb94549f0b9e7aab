"""The fused step (swarm_env.kernels.step) against the call-by-call path it replaces.

A plain swarm steps through two compiled calls; turning that path off for a
twin (``core._fast = False``) must leave every observation, info and world
array bit for bit the same over whole episodes, with sensors switching, ARs
dying, shape changes and the paper policy's one-mover regime.
"""

from __future__ import annotations

import numpy as np
import pytest
from swarm_env.policies.paper import PaperPolicy

import swarm_env
from swarm_env.geometry import Box, Sphere


def _twins(**config):
    fast = swarm_env.parallel_env(**config)
    slow = swarm_env.parallel_env(**config)
    slow.unwrapped.core._fast = False
    return fast, slow


def _same_world(a, b) -> None:
    ca, cb = a.unwrapped.core, b.unwrapped.core
    for name in ("pos", "alive", "sensing", "path_length", "moved", "velocity"):
        np.testing.assert_array_equal(getattr(ca.world, name), getattr(cb.world, name), err_msg=name)
    for name in ("hops_leader", "parent_leader", "hops_frontier", "parent_frontier",
                 "nearest_holder"):
        np.testing.assert_array_equal(getattr(ca, name), getattr(cb, name), err_msg=name)
    np.testing.assert_array_equal(ca.frontier.frontier, cb.frontier.frontier)
    np.testing.assert_array_equal(ca.network.indices, cb.network.indices)
    assert ca.coverage.fraction == cb.coverage.fraction
    assert ca.connected_fraction == cb.connected_fraction


def _same_obs(oa, ob) -> None:
    assert list(oa) == list(ob)
    for agent in oa:
        for key in oa[agent]:
            x, y = np.asarray(oa[agent][key]), np.asarray(ob[agent][key])
            assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), (agent, key)


def _run(fast, slow, steps, seed, act, events=lambda t, env: None) -> None:
    oa, _ = fast.reset(seed=seed)
    ob, _ = slow.reset(seed=seed)
    _same_obs(oa, ob)
    for t in range(steps):
        if not fast.agents:
            break
        actions = act(t, fast, oa)
        events(t, fast)
        events(t, slow)
        oa, ra, ta, ua, ia = fast.step(actions)
        ob, rb, tb, ub, ib = slow.step(actions)
        _same_obs(oa, ob)
        assert (ra, ta, ua) == (rb, tb, ub)
        assert {a: {k: v for k, v in i.items()} for a, i in ia.items()} == ib
        _same_world(fast, slow)
    assert fast.unwrapped.core._fast and not slow.unwrapped.core._fast


def _random_actions(seed: int):
    rng = np.random.default_rng(seed)

    def act(t, env, obs):
        a = rng.uniform(-1.0, 1.0, (len(env.agents), 5)).astype(np.float32)
        return dict(zip(env.agents, a))
    return act


@pytest.mark.parametrize("scenario", ["paper-sphere", "paper-box", "small-sphere"])
def test_random_actions_bit_identical(scenario):
    fast, slow = _twins(scenario=scenario, n_agents=30, coverage_samples=2000, max_steps=60,
                        terminate_on_cover=False)
    _run(fast, slow, 60, seed=3, act=_random_actions(3))


def test_events_between_steps_bit_identical():
    fast, slow = _twins(scenario="small-sphere", n_agents=20, n_reserve=3, coverage_samples=1000,
                        max_steps=80, terminate_on_cover=False, render_mode="rgb_array")

    def events(t, env):
        if t == 10:
            env.destroy([env.agents[-1]])
        elif t == 20:
            env.add_agents(2)
        elif t == 30:
            env.set_shape(Box((30.0, 30.0, 10.0)))
        elif t == 40:
            env.set_shape(Sphere(12.0, (3.0, 0.0, 0.0)))

    _run(fast, slow, 80, seed=5, act=_random_actions(5), events=events)
    assert len(fast.unwrapped.core.trails) == len(slow.unwrapped.core.trails) > 1
    for a, b in zip(fast.unwrapped.core.trails, slow.unwrapped.core.trails):
        np.testing.assert_array_equal(a, b)


def test_paper_policy_bit_identical():
    fast, slow = _twins(scenario="small-sphere", n_agents=12, coverage_samples=1000, max_steps=400)
    pa, pb = PaperPolicy(), PaperPolicy()
    oa, _ = fast.reset(seed=1)
    ob, _ = slow.reset(seed=1)
    pa.reset(fast, seed=1)
    pb.reset(slow, seed=1)
    while fast.agents:
        aa, ab = pa.act(oa), pb.act(ob)
        assert aa.keys() == ab.keys() and all(np.array_equal(aa[k], ab[k]) for k in aa)
        oa, ra, *_ = fast.step(aa)
        ob, rb, *_ = slow.step(ab)
        _same_obs(oa, ob)
        assert ra == rb
    _same_world(fast, slow)
    assert not slow.agents


def test_timeline_events_take_the_slow_step():
    """A step with a world event due runs call by call; the next ones fuse again."""
    fast, slow = _twins(scenario="small-sphere", n_agents=12, coverage_samples=1000, max_steps=30,
                        terminate_on_cover=False, failures=((1.0, 5), (2.0, 7)))
    _run(fast, slow, 30, seed=2, act=_random_actions(2))
    assert not fast.unwrapped.core.world.alive[[5, 7]].any()


def test_vector_rows_written_by_the_step_equal_write_slots():
    venv = swarm_env.vector_env(3, scenario="small-sphere", n_agents=15, n_reserve=2,
                                coverage_samples=1000, max_steps=40, terminate_on_cover=False)
    venv.reset(seed=4)
    rng = np.random.default_rng(4)
    venv.destroy(1, ["u_7"])
    for _ in range(30):
        obs, *_ = venv.step(rng.uniform(-1, 1, venv.action_space.shape).astype(np.float32))
        assert all(core.rows_written for core in venv.batch.cores)
        again = venv.observe()  # every row written by write_slots
        for key in obs:
            assert obs[key].tobytes() == again[key].tobytes(), key
        np.testing.assert_array_equal(obs.alive, again.alive)
