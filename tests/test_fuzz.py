"""Property-based fuzz over configs and actions (issue 15).

Invariants: a config is either refused with a ``ValueError``/``TypeError``
whose message names a config key, or it builds an env whose reset and first
steps give finite observations inside their spaces. Values are drawn from a
mix of good ones and the kinds of bad ones the issue found (huge ints, values
beyond float32, strings, bools, Decimals, arrays), on a small base config so
that the whole suite stays well under a minute.
"""

from __future__ import annotations

import dataclasses
from decimal import Decimal

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

import swarm_env  # noqa: E402
from swarm_env.config import SwarmConfig  # noqa: E402
from swarm_env.geometry import Box, Sphere  # noqa: E402

KEYS = {f.name for f in dataclasses.fields(SwarmConfig)} | {"max_cycles"}
BASE = dict(scenario="small-sphere", n_agents=4, coverage_samples=200, max_steps=5,
            init_extent=10.0)

# Values every key may meet: the bad kinds of issue 15.
JUNK = st.sampled_from([None, True, False, "2.0", b"3", Decimal("2"), 1 + 2j, [1, 2], (),
                        float("nan"), float("inf"), -1.0, 0, 2**64 + 1, 10**400, 1e39, 1e300,
                        np.array(["a", "b"]), np.zeros(3, bool), {"a": 1}])
SMALL_INT = st.integers(min_value=-3, max_value=8)
BIG_INT = st.sampled_from([10**9, 2**63, 2**70])
REAL = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False) | st.sampled_from([1e29, 1e31])

VALUES = {
    "n_agents": SMALL_INT | BIG_INT,
    "n_reserve": SMALL_INT | BIG_INT,
    "r_sc": REAL,
    "dt": REAL,
    "max_speed": REAL | st.lists(st.floats(0.1, 5.0), min_size=4, max_size=4),
    "noise": REAL,
    "max_steps": SMALL_INT | st.sampled_from([10**30, 1e6]),
    "max_cycles": SMALL_INT,
    "sense_grid": SMALL_INT | BIG_INT | st.sampled_from([12, 20]),
    "k_close": SMALL_INT | BIG_INT,
    "coverage_samples": st.sampled_from([99, 100, 300]) | BIG_INT,
    "coverage_target": REAL,
    "init": st.sampled_from(["paper", "rendezvoused", "given", "random"]),
    "init_positions": st.sampled_from([np.zeros((4, 3)), np.zeros((4, 3), bool),
                                       [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0],
                                        [3.0, 0.0, 0.0]]]),
    "init_extent": REAL,
    "rendezvous_eps": REAL,
    "render_size": st.sampled_from([(64, 64), (10, 10), "big"]),
    "shape": st.sampled_from([Sphere(30.0), Box((40.0, 20.0, 20.0)), Sphere(1e4), 42]),
    "obstacles": st.sampled_from([(), [Sphere(3.0, (30.0, 30.0, 30.0))], [Sphere(5.0)], 5]),
    "failures": st.sampled_from([(), [(2.0, 1)], ["12"], [(1.0, 2.5)], [(-1.0, 2)]]),
    "reward_coverage": REAL,
    "reward_time": REAL,
    "scenario": st.sampled_from(["small-sphere", "curriculum", "nope", ["small-sphere"]]),
    "memory_cap_gib": st.sampled_from([4.0, 1e-6, 0.0]),
}

CONFIGS = st.dictionaries(st.sampled_from(sorted(VALUES)), st.none(), max_size=4).flatmap(
    lambda keys: st.fixed_dictionaries(
        {k: st.one_of(VALUES[k], JUNK) for k in keys}))


def _check_observations(env, obs):
    for a in env.agents:
        space = env.observation_space(a)
        for key, arr in obs[a].items():
            assert np.all(np.isfinite(arr)), (a, key)
            assert space[key].contains(np.asarray(arr)), (a, key)


@settings(max_examples=200, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(CONFIGS, st.integers(0, 2**31 - 1))
def test_a_config_is_refused_naming_a_key_or_runs_finite(overrides, seed):
    kwargs = {**BASE, **overrides}
    try:
        env = swarm_env.parallel_env(**kwargs)
        obs, _ = env.reset(seed=seed)
    except (ValueError, TypeError) as exc:
        message = str(exc)
        assert any(key in message for key in KEYS), message
        return
    _check_observations(env, obs)
    rng = np.random.default_rng(seed)
    for _ in range(3):
        if not env.agents:
            break
        actions = {a: rng.uniform(-1, 1, 5).astype(np.float32) for a in env.agents}
        obs, rewards, *_ = env.step(actions)
        assert all(np.isfinite(r) for r in rewards.values())
        _check_observations(env, obs)
    env.close()


BAD_ACTIONS = st.sampled_from([[2**1024, 0, 0, 0, 0], [1j, 0, 0, 0, 0], ["0.5"] * 5,
                               [True, 0, 0, 0, 0], np.zeros(5, bool), np.array(["a"] * 5),
                               np.zeros(4), [[0] * 5], None, "abcde", np.array([None] * 5),
                               [float("nan")] * 5])


@settings(max_examples=40, deadline=None, derandomize=True)
@given(st.integers(1, 4), BAD_ACTIONS)
def test_a_bad_action_is_refused_naming_the_agent_and_changes_nothing(k, action):
    env = swarm_env.parallel_env(**BASE)
    env.reset(seed=0)
    pos = env.core.world.pos.copy()
    agent = f"u_{k}"
    actions = {a: np.zeros(5, np.float32) for a in env.agents}
    actions[agent] = action
    with pytest.raises(ValueError, match=rf"{agent}"):
        env.step(actions)
    np.testing.assert_array_equal(env.core.world.pos, pos)
    assert env.core.step_count == 0
