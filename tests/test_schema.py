"""The observation schema is the one source of the spaces, the kernel offsets and the columns."""

from __future__ import annotations

import numpy as np
import pytest

import swarm_env
from swarm_env.schema import (
    CLOSE_FLAG,
    CLOSE_HOPS,
    OBS_KEYS,
    OBS_SCHEMA,
    PARENT,
    SELF,
    ObsLayout,
    entry_scale,
)
from swarm_env.wrappers.flatten import ObsFlattener


@pytest.fixture(scope="module")
def small_env():
    env = swarm_env.parallel_env(n_agents=12, k_close=6, max_steps=20)
    obs, _ = env.reset(seed=3)
    return env, obs


def test_spaces_come_from_the_schema(small_env):
    env, _ = small_env
    space = env.observation_space("u_1")
    # (gymnasium.spaces.Dict sorts its keys; the schema order is the flat layout.)
    assert sorted(space.spaces) == sorted(OBS_KEYS) and OBS_KEYS == tuple(f.key for f in OBS_SCHEMA)
    layout = ObsLayout(6, env.core.q, env.n_slots, env.r_sc)
    for key in OBS_KEYS:
        lo, hi = layout.bounds(key)
        assert space[key].shape == layout.shapes[key] == lo.shape
        assert np.array_equal(space[key].low, lo) and np.array_equal(space[key].high, hi)
        assert space[key].dtype == np.float32


def test_close_offsets_tile_the_row():
    layout = ObsLayout(16, 182, 100, 50.0)
    off = layout.offsets("close")
    assert off[0] == 0 and off[-1] == 12 * 16 + 8
    assert np.all(np.diff(off) == [layout.sizes[k] for k in layout.keys("close")])
    buf = np.arange(3 * int(off[-1]), dtype=np.float32).reshape(3, -1)
    views = layout.views(buf, "close")
    flat = np.concatenate([views[k].reshape(3, -1) for k in layout.keys("close")], axis=1)
    assert np.array_equal(flat, buf)
    assert all(np.shares_memory(v, buf) for v in views.values())


def test_named_columns_read_what_the_kernels_wrote(small_env):
    env, obs = small_env
    lead, other = obs["u_1"], obs["u_2"]
    assert lead["self"][SELF.is_leader] == 1.0 and other["self"][SELF.is_leader] == 0.0
    assert lead["self"][SELF.hops_leader] == 0.0
    assert other["self"][SELF.max_speed] == pytest.approx(env.core.world.max_speed[1])
    real = other["close_mask"] == 1.0
    ids = other["close_id"][real].astype(int)
    # The leader flag and the hop columns line up with the ids they describe.
    assert np.array_equal(other["close_flags"][real, CLOSE_FLAG.is_leader] == 1.0, ids == 0)
    assert np.array_equal(other["close_hops"][real, CLOSE_HOPS.leader], env.core.hops_leader[ids])
    parent = int(other["parents_id"][PARENT.leader])
    assert parent == env.core.parent_leader[1]


def test_scale_follows_units():
    s = entry_scale("broadcast", (4,), 50.0, 2.0)
    assert s.tolist() == [2.0, 2.0, 2.0, 1.0]
    assert np.all(entry_scale("close_rel", (4, 3), 50.0, 2.0) == 50.0)
    assert np.all(entry_scale("self", (5,), 50.0, 2.0) == 1.0)
    env = swarm_env.parallel_env(n_agents=5)
    f = ObsFlattener.from_env(env)
    assert f.dim == sum(ObsLayout(env.config.k_close, env.core.q, 5, 50.0).sizes.values())


def test_table_lists_every_key_and_the_docs_generate_it():
    import importlib.util
    from pathlib import Path

    table = ObsLayout(16, 182, 100, 50.0).table()
    for key in OBS_KEYS:
        assert f"| `{key}` |" in table
    # docs/observations.md's table is generated from OBS_SCHEMA by the docs hook, key by key.
    path = Path(__file__).resolve().parents[1] / "docs" / "_hooks" / "generate.py"
    spec = importlib.util.spec_from_file_location("docs_generate", path)
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    assert "<!-- gen: obs-schema -->" in (path.parents[1] / "observations.md").read_text()
    rows = [line.split("|")[1].strip().strip("`") for line in gen.obs_schema().splitlines()[2:]]
    assert rows == list(OBS_KEYS)
