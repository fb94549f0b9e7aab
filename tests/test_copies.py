"""pickle and copy.deepcopy of envs mid-episode: the copy continues the episode identically."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest
import trimesh

import swarm_env
from swarm_env.geometry import Box, MeshShape

CFG = dict(scenario="small-sphere", n_agents=12, n_reserve=3, coverage_samples=1000, max_steps=60,
           failures=((2.5, 6),))
# A mesh shape (its ray intersector is rebuilt on load), an obstacle (line-of-sight
# cache) and a renderer (a matplotlib figure, dropped).
CFG_MESH = dict(shape=MeshShape(trimesh.creation.icosphere(subdivisions=3, radius=40.0)), n_agents=10,
                n_reserve=2, coverage_samples=800, init_extent=20.0, r_sc=25.0, max_steps=60,
                obstacles=(Box((4.0, 4.0, 4.0), center=(15.0, 15.0, 0.0)),), render_mode="rgb_array")


def _copies(obj):
    return [pickle.loads(pickle.dumps(obj)), copy.deepcopy(obj)]


def _actions(env, rng):
    a = rng.uniform(-1.0, 1.0, (len(env.agents), 5)).astype(np.float32)
    a[:, 3] = np.where(rng.random(len(env.agents)) < 0.3, 1.0, a[:, 3] * 0.4)  # some ARs deploy
    return {agent: a[i] for i, agent in enumerate(env.agents)}


def _events(t, env):
    if t == 5:
        env.destroy(["u_3", 8])
    if t == 12:
        assert len(env.add_agents(2)) == 2


def _same_obs(a, b, where):
    assert list(a) == list(b), where
    for agent in a:
        assert list(a[agent]) == list(b[agent]), (where, agent)
        for key, val in a[agent].items():
            other = b[agent][key]
            assert val.dtype == other.dtype and val.shape == other.shape, (where, agent, key)
            assert val.tobytes() == other.tobytes(), (where, agent, key)


def _same_step(out_a, out_b, where):
    _same_obs(out_a[0], out_b[0], where)
    for k, name in enumerate(("rewards", "terminations", "truncations", "infos"), start=1):
        # (pickle.dumps compares NaN bit for bit where == would not.)
        assert pickle.dumps(out_a[k]) == pickle.dumps(out_b[k]), (where, name)


@pytest.mark.parametrize("cfg", [CFG, CFG_MESH], ids=["sphere", "mesh-obstacle-render"])
def test_env_copied_mid_episode_continues_it_identically(cfg):
    env = swarm_env.parallel_env(**cfg)
    rng = np.random.default_rng(3)
    env.reset(seed=7)
    for _ in range(10):
        env.step(_actions(env, rng))
    if env.render_mode:
        assert env.render().ndim == 3  # a renderer exists now: it must not be copied
    envs = [env, *_copies(env)]
    assert all(e.agents == env.agents and e.core.step_count == 10 for e in envs)
    # Nothing is shared: stepping the original leaves the copies untouched, and vice versa.
    assert not np.shares_memory(envs[1].core.world.pos, env.core.world.pos)
    rngs = [np.random.default_rng(11) for _ in envs]
    for t in range(30):
        outs = []
        for e, r in zip(envs, rngs):
            _events(t, e)
            outs.append(e.step(_actions(e, r)))
        for out in outs[1:]:
            _same_step(outs[0], out, f"step {t}")
    # The events happened (the failure at t = 2.5 s too).
    info = outs[0][4]["u_1"]
    assert info["n_alive"] == cfg["n_agents"] - 2 - len(cfg.get("failures", ())) + 2
    for e in envs:
        e.close()


def test_env_copies_keep_read_only_observations():
    # The cached blocks behind observations stay read-only in a copy: an in-place
    # edit of a returned array raises instead of corrupting later observations.
    env = swarm_env.parallel_env(**CFG)
    env.reset(seed=0)
    env.step(_actions(env, np.random.default_rng(0)))
    for clone in _copies(env):
        obs = clone.observe()
        for key in ("close_rel", "self", "frontier_mask", "broadcast", "global_pos"):
            with pytest.raises(ValueError, match="read-only"):
                obs["u_2"][key][...] = 1.0


def test_env_copied_before_reset_is_still_never_reset():
    env = swarm_env.parallel_env(**CFG)
    for clone in _copies(env):
        assert clone.agents == []
        with pytest.raises(RuntimeError, match=r"step\(\) called after the episode ended"):
            clone.step({})
        with pytest.raises(RuntimeError, match=r"destroy\(\) called before the first episode"):
            clone.destroy(["u_2"])
        # Reset, the copy runs the episode a fresh env runs.
        twin = swarm_env.parallel_env(**CFG)
        _same_obs(clone.reset(seed=4)[0], twin.reset(seed=4)[0], "reset")
        ra, rb = np.random.default_rng(1), np.random.default_rng(1)
        for t in range(5):
            _same_step(clone.step(_actions(clone, ra)), twin.step(_actions(twin, rb)), f"step {t}")


def test_vector_env_copied_mid_episode_continues_it_identically():
    v = swarm_env.vector_env(num_envs=2, num_threads=2, **CFG)
    v.reset(seed=5)
    rng = np.random.default_rng(2)
    for _ in range(10):
        v.step(rng.uniform(-1.0, 1.0, (2, v.n_slots, 5)).astype(np.float32))
    assert v.batch._pool is not None  # the two swarms were stepped in threads
    vs = [v, *_copies(v)]
    for t in range(30):
        acts = rng.uniform(-1.0, 1.0, (2, v.n_slots, 5)).astype(np.float32)
        outs = []
        for e in vs:
            if t == 5:
                e.destroy(1, ["u_3"])
            if t == 12:
                e.add_agents(0, 2)
            outs.append(e.step(acts))
        for out in outs[1:]:
            for key in outs[0][0]:
                assert outs[0][0][key].tobytes() == out[0][key].tobytes(), (t, key)
            assert outs[0][0].alive.tobytes() == out[0].alive.tobytes()
            for a, b in zip(outs[0][1:4], out[1:4]):
                assert a.tobytes() == b.tobytes(), t
            assert pickle.dumps(outs[0][4]) == pickle.dumps(out[4]), t
    assert outs[0][4]["n_alive"].tolist() == [12 - 1 + 2, 12 - 2]
    assert all(e.batch._pool is not None for e in vs)  # the copies started their own pools
    for e in vs:
        e.close()
