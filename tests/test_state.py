"""The centralised state: PettingZoo's state test, its space, and its values against the world."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import networkx as nx
import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo.test import parallel_api_test, state_test
from pettingzoo.utils.conversions import parallel_to_aec

import swarm_env
from swarm_env.engine.state import STATE_COLUMNS, STATE_ROW_DIM, state_bounds, state_vector
from swarm_env.wrappers import CentralisedSwarmEnv, FlattenObservation, MetricsRecorder

ROW = 7  # the documented row length: rel_pos (3), alive, sensor_on, hops_leader, hops_frontier
F32_MAX = np.finfo(np.float32).max
DOCS_HOOK = Path(__file__).resolve().parents[1] / "docs" / "_hooks" / "generate.py"


def _small(**extra) -> dict:
    return {"scenario": "small-sphere", "n_agents": 8, "max_steps": 30, "coverage_samples": 500,
            **extra}


def _state_warnings(caught) -> list[str]:
    # state_test reports most of its findings as warnings, not failures.
    return [str(w.message) for w in caught if "state" in str(w.message).lower()]


def _expected_rows(env) -> np.ndarray:
    """The state table computed from the world directly, hops by networkx BFS."""
    w = env.core.world
    n = env.n_slots
    alive = np.flatnonzero(w.alive)
    d = np.linalg.norm(w.pos[:, None] - w.pos[None], axis=2)
    g = nx.Graph()
    g.add_nodes_from(alive.tolist())
    # Neighbours: closer than r_sc (no obstacles in these configurations).
    g.add_edges_from((int(i), int(j)) for i in alive for j in alive if i < j and d[i, j] < env.r_sc)
    to_leader = nx.single_source_shortest_path_length(g, 0)
    holders = set(env.core.frontier.holder_idx.tolist())
    to_front = nx.multi_source_dijkstra_path_length(g, holders) if holders else {}
    rows = np.zeros((n, ROW))
    rows[:, 5:] = -1.0
    for i in alive:
        rows[i, 0:3] = (w.pos[i] - w.pos[0]) / env.r_sc
        rows[i, 3] = 1.0
        rows[i, 4] = float(w.sensing[i])
        rows[i, 5] = to_leader.get(int(i), -1)
        rows[i, 6] = to_front.get(int(i), -1)
    return rows


def _check_state(env, state: np.ndarray) -> np.ndarray:
    assert isinstance(state, np.ndarray) and state.dtype == np.float32
    assert state.shape == (env.n_slots * ROW,)
    assert np.isfinite(state).all()
    assert env.state_space.contains(state)
    rows = state.reshape(env.n_slots, ROW)
    np.testing.assert_allclose(rows, _expected_rows(env), rtol=1e-6, atol=1e-5)
    # The leader's row: at the origin of the relative frame, alive, 0 hops to itself.
    np.testing.assert_array_equal(rows[0, :4], [0, 0, 0, 1])
    assert rows[0, 5] == 0
    return rows


# ------------------------------------------------------------------ PettingZoo tests


def test_pettingzoo_state_test_parallel_and_aec():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        state_test(swarm_env.env(**_small()), swarm_env.parallel_env(**_small()), num_cycles=10)
    assert not _state_warnings(caught)


def test_pettingzoo_state_test_with_failures_and_reserve():
    # ARs destroyed during the AEC cycles; reserve slots that stay empty.
    cfg = _small(n_reserve=2, failures=[(0.5, 3), (1.0, 5)])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        state_test(swarm_env.env(**cfg), swarm_env.parallel_env(**cfg), num_cycles=10)
    assert not _state_warnings(caught)


def test_pettingzoo_state_test_through_flatten_wrapper():
    flat = FlattenObservation(swarm_env.parallel_env(**_small()))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        state_test(parallel_to_aec(FlattenObservation(swarm_env.parallel_env(**_small()))), flat,
                   num_cycles=5)
    assert not _state_warnings(caught)


def test_parallel_api_test_small_config():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        parallel_api_test(swarm_env.parallel_env(**_small()), num_cycles=30)
    assert not [str(w.message) for w in caught if "agent" in str(w.message)]


# ------------------------------------------------------------------------ the space


def test_state_space_is_one_finite_box_everywhere():
    env = swarm_env.parallel_env(**_small(n_reserve=3))
    sp = env.state_space
    assert isinstance(sp, spaces.Box) and sp.dtype == np.float32
    assert sp.shape == (11 * ROW,)
    assert env.state_space is sp  # built once
    assert np.isfinite(sp.low).all() and np.isfinite(sp.high).all()
    assert (sp.low < sp.high).all()
    low, high = sp.low.reshape(11, ROW), sp.high.reshape(11, ROW)
    np.testing.assert_array_equal(low[:, 3:], np.tile([0, 0, -1, -1], (11, 1)))
    np.testing.assert_array_equal(high[:, 3:], np.tile([1, 1, 10, 10], (11, 1)))
    np.testing.assert_array_equal(high[:, :3], F32_MAX)
    # Every wrapper hands out the same object.
    aec = swarm_env.env(**_small())
    assert aec.state_space is aec.unwrapped.state_space
    assert FlattenObservation(env).state_space is sp
    assert MetricsRecorder(env).state_space is sp
    assert CentralisedSwarmEnv(env).state_space is sp


def test_layout_is_documented_in_order():
    assert STATE_ROW_DIM == ROW == sum(w for _, w in STATE_COLUMNS)
    names = [name for name, _ in STATE_COLUMNS]
    assert names == ["rel_pos", "alive", "sensor_on", "hops_leader", "hops_frontier"]
    # The tables of the class docstring (its manual) and of the docs (generated), row by row.
    import importlib.util

    spec = importlib.util.spec_from_file_location("docs_generate", DOCS_HOOK)
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    for doc in (swarm_env.SwarmEnv.__doc__, gen.state_columns()):
        found = re.findall(r"^ *\| [0-9-]+ \| `+(\w+)`+ \|", doc, flags=re.M)
        assert found == names


# ----------------------------------------------------------------------- the values


def test_state_before_reset_raises():
    with pytest.raises(RuntimeError, match="before reset"):
        swarm_env.parallel_env(**_small()).state()


def test_state_tracks_the_world_over_an_episode(rng):
    env = swarm_env.parallel_env(**_small(n_reserve=2, max_steps=40))
    env.reset(seed=3)
    n = env.n_slots
    rows = _check_state(env, env.state())
    assert (rows[8:] == [0, 0, 0, 0, 0, -1, -1]).all()  # reserves: empty slots
    seen_sensing = seen_frontier = False
    for t in range(40):
        if t == 4:
            env.destroy(["u_3"])
            rows = _check_state(env, env.state())  # at once, before the next step
            np.testing.assert_array_equal(rows[2], [0, 0, 0, 0, 0, -1, -1])
        if t == 8:
            (new,) = env.add_agents(1)
            assert new == "u_9"
            rows = _check_state(env, env.state())
            assert rows[8, 3] == 1 and rows[8, 4] == 0
            # Within rendezvous_eps / 2 of the leader.
            assert np.linalg.norm(rows[8, :3]) * env.r_sc <= env.config.rendezvous_eps / 2 + 1e-6
        a = rng.uniform(-1, 1, size=(len(env.agents), 5)).astype(np.float32)
        a[:, 3] = np.where(rng.random(len(env.agents)) < 0.3, 1.0, 0.0)
        obs, *_ = env.step({ag: a[k] for k, ag in enumerate(env.agents)})
        state = env.state()
        assert state.shape == (n * ROW,)
        rows = _check_state(env, state)
        # What each AR observes of itself agrees with its row.
        for ag in env.agents:
            i = env.agent_name_mapping[ag]
            np.testing.assert_array_equal(rows[i, 5:7], obs[ag]["self"][:2])
            assert rows[i, 4] == obs[ag]["self"][2]
        seen_sensing |= bool(rows[:, 4].any())
        seen_frontier |= bool((rows[:, 6] >= 0).any())
        if not env.agents:
            break
    assert rows[2, 3] == 0 and rows[8, 3] == 1
    assert seen_sensing and seen_frontier  # the columns were exercised, not all default
    _check_state(env, env.state())  # still readable after the episode ended


def test_state_through_wrappers_equals_the_env_state(rng):
    base = swarm_env.parallel_env(**_small())
    flat = FlattenObservation(base)
    flat.reset(seed=0)
    np.testing.assert_array_equal(flat.state(), base.state())
    central = CentralisedSwarmEnv(swarm_env.parallel_env(**_small()))
    central.reset(seed=0)
    np.testing.assert_array_equal(central.state(), base.state())
    central.step(rng.uniform(-1, 1, central.action_space.shape).astype(np.float32))
    _check_state(central.env, central.state())
    aec = swarm_env.env(**_small())
    aec.reset(seed=0)
    np.testing.assert_array_equal(aec.state(), base.state())


# --------------------------------------------------------------- the pure function


def test_state_vector_stays_finite_and_in_bounds_far_away():
    pos = np.array([[0.0, 0.0, 0.0], [1e39, -1e39, 5.0], [2.5, 0.0, -5.0], [7.0, 7.0, 7.0]])
    alive = np.array([True, True, True, False])
    sensing = np.array([False, True, False, True])
    hops = np.array([0, -1, 1, 2])
    s = state_vector(pos, alive, sensing, hops, np.array([-1, -1, 0, 1]), r_sc=2.5)
    low, high = state_bounds(4)
    assert s.dtype == np.float32 and s.shape == (4 * ROW,)
    assert np.isfinite(s).all() and (low <= s).all() and (s <= high).all()
    rows = s.reshape(4, ROW)
    np.testing.assert_array_equal(rows[1], [F32_MAX, -F32_MAX, 2.0, 1, 1, -1, -1])
    np.testing.assert_array_equal(rows[2], [1.0, 0.0, -2.0, 1, 0, 1, 0])
    # A slot without an alive AR shows nothing of its stale sensor, hops or position.
    np.testing.assert_array_equal(rows[3], [0, 0, 0, 0, 0, -1, -1])


def test_state_bounds_rejects_no_slots():
    with pytest.raises(ValueError, match="n_slots"):
        state_bounds(0)
