"""The ParallelEnv keeps the row views of observation rows that did not change (``env._RowViews``).

What must hold: every agent's arrays show exactly this step's bytes (the
stacked arrays, built afresh, are the reference), an observation once returned
never changes, rows that did not change keep their arrays, and the blocks an
observation still points into stay bounded.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import numpy as np

import swarm_env

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import bench_step_regimes  # noqa: E402

env_module = importlib.import_module("swarm_env.env")
CLOSE_KEYS = ("close_rel", "close_mask", "close_id", "close_hops", "close_flags", "parents_rel",
              "parents_id", "self")


def _one_mover(steps: int):
    env = bench_step_regimes._make_env("one-mover")
    obs, _ = env.reset(seed=3)
    deploy = np.zeros((len(env.agents), 5), np.float32)
    deploy[1:bench_step_regimes.N_DEPLOYED + 1, 3] = 1.0
    yield env.step(dict(zip(env.agents, deploy)))[0]
    acts = bench_step_regimes._actions("one-mover", steps, env.n_slots, np.random.default_rng(0))
    for a in acts:
        yield env.step(dict(zip(env.agents, a)))[0]


def _bits(x: np.ndarray) -> bytes:
    return np.ascontiguousarray(x).view(np.uint32).tobytes()


def test_reused_rows_show_this_steps_bytes_and_old_observations_never_change():
    kept = []
    reused = 0
    prev = None
    for t, obs in enumerate(_one_mover(60)):
        for k, name in enumerate(obs.agents):
            for key in CLOSE_KEYS:
                assert _bits(obs[name][key]) == _bits(obs.stacked[key][k]), (t, name, key)
                if prev is not None and name in prev and obs[name][key] is prev[name][key]:
                    reused += 1
        if t % 10 == 0:
            kept.append((obs, {n: {key: obs[n][key].copy() for key in CLOSE_KEYS} for n in obs}))
        prev = obs
    # One AR moves: most rows keep their arrays from one step to the next.
    assert reused > 0.5 * 60 * len(CLOSE_KEYS) * len(prev)
    for obs, copies in kept:
        for name, arrays in copies.items():
            for key, value in arrays.items():
                assert _bits(obs[name][key]) == _bits(value)


def test_every_observation_array_is_read_only_and_the_old_blocks_stay_bounded(monkeypatch):
    # A budget of one byte: every view is renewed after MIN_AGE steps.
    monkeypatch.setattr(env_module._RowViews, "BUDGET", 1)
    age = env_module._RowViews.MIN_AGE
    most = 0
    for obs in _one_mover(12 * age):
        bases = {id(obs[n][key].base) for n in obs for key in CLOSE_KEYS}
        most = max(most, len(bases))
        assert not any(obs[n][key].flags.writeable for n in obs for key in CLOSE_KEYS)
    # Two blocks per step (close, self), each pointed into for at most `age` steps.
    assert 2 < most <= 2 * age


def test_agents_that_change_get_fresh_rows():
    env = swarm_env.parallel_env(scenario="paper-sphere", n_agents=30, max_steps=50)
    obs, _ = env.reset(seed=1)
    rng = np.random.default_rng(1)
    for _ in range(20):
        obs, *_ = env.step({a: rng.uniform(-1, 1, 5).astype(np.float32) for a in env.agents})
        for k, name in enumerate(obs.agents):
            for key in CLOSE_KEYS:
                assert _bits(obs[name][key]) == _bits(obs.stacked[key][k])
        if not env.agents:
            break
