"""The vector env: B swarms as arrays, each bit-identical to its ParallelEnv twin."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import swarm_env
from swarm_env.geometry import Sphere
from swarm_env.schema import OBS_KEYS, SELF

CFG = dict(scenario="small-sphere", n_agents=12, n_reserve=2, coverage_samples=2000, max_steps=70,
           failures=((20.0, 5),))


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def _check_obs(vobs, k: int, env, obs) -> None:
    alive = vobs.alive[k]
    assert sorted(np.flatnonzero(alive).tolist()) == sorted(env.agent_name_mapping[a] for a in env.agents)
    for agent in env.agents:
        i = env.agent_name_mapping[agent]
        for key in OBS_KEYS:
            assert _same(vobs[key][k, i], obs[agent][key]), (k, agent, key)
    for key in OBS_KEYS:
        assert not np.any(vobs[key][k, ~alive]), key


def _events(t: int, v, singles) -> None:
    if t == 10:
        v.destroy(1, ["u_3"])
        singles[1].destroy(["u_3"])
    if t == 25:
        assert v.add_agents(2, 1) == singles[2].add_agents(1)
    if t == 40:
        v.set_shape(0, Sphere(25.0, (10.0, 0.0, 0.0)))
        singles[0].set_shape(Sphere(25.0, (10.0, 0.0, 0.0)))


# Vehicle dynamics (docs/dynamics.md) ride the same step: the velocity state through the events too.
_DYNAMICS = {"kinematic": {},
             "double-integrator": dict(dynamics="double-integrator", max_accel=0.4, drag=0.2,
                                       current=(0.1, 0.0, 0.0))}


@pytest.mark.parametrize("dynamics", list(_DYNAMICS))
@pytest.mark.parametrize("seed", [0, 11])
def test_vector_env_is_bit_identical_to_parallel_envs_over_an_episode(seed, dynamics):
    b = 3
    cfg = {**CFG, **_DYNAMICS[dynamics]}
    v = swarm_env.vector_env(num_envs=b, autoreset_mode="disabled", **cfg)
    singles = [swarm_env.parallel_env(**cfg) for _ in range(b)]
    vobs, vinfo = v.reset(seed=seed)
    sobs = [e.reset(seed=seed + k)[0] for k, e in enumerate(singles)]
    for k in range(b):
        _check_obs(vobs, k, singles[k], sobs[k])
    rng = np.random.default_rng(seed)
    ended = np.zeros(b, bool)
    steps = 0
    while not ended.all():
        _events(steps, v, singles)
        acts = rng.uniform(-1.0, 1.0, (b, v.n_slots, 5)).astype(np.float32)
        # Mostly keep the sensor state so that some ARs deploy and stay.
        acts[..., 3] *= 0.6
        vobs, rew, term, trunc, infos = v.step(acts)
        steps += 1
        for k, env in enumerate(singles):
            # Every alive AR acts, an AR added since the last step too (as in the vector env).
            alive = np.flatnonzero(env.core.world.alive)
            obs, r, te, tr, inf = env.step({env.possible_agents[i]: acts[k, i] for i in alive})
            assert rew[k] == np.float32(r["u_1"])
            assert term[k] == te["u_1"] and trunc[k] == tr["u_1"]
            for key, val in inf["u_1"].items():
                assert infos[key][k] == val, key
            if env.agents:
                _check_obs(vobs, k, env, obs)
            ended[k] = te["u_1"] or tr["u_1"]
            assert _same(v.state()[k], env.state())
        assert not (ended.any() and not ended.all()) or steps == CFG["max_steps"]
    assert steps == CFG["max_steps"] and trunc.all()
    # Every event happened: the failure at t = 20 s, the destroy, the addition, the shape.
    assert infos["n_alive"].tolist() == [12 - 1, 12 - 2, 12 - 1 + 1]


def test_shapes_dtypes_and_spaces():
    v = swarm_env.vector_env(num_envs=2, n_agents=6, coverage_samples=500)
    obs, infos = v.reset(seed=1)
    assert v.observation_space.contains({k: np.asarray(obs[k]) for k in OBS_KEYS})
    for key in OBS_KEYS:
        sub = v.single_observation_space[key]
        assert obs[key].shape == (2, v.n_slots) + sub.shape and obs[key].dtype == np.float32
        assert not obs[key].flags.writeable
    assert v.single_action_space.shape == (5,)
    assert v.state().shape == v.state_space.shape == (2, v.n_slots * 7)
    assert v.state_space.contains(v.state())
    assert v.action_space.shape == (2, v.n_slots, 5)
    obs, rew, term, trunc, infos = v.step(v.action_space.sample())
    assert rew.shape == (2,) and rew.dtype == np.float32
    assert term.dtype == bool and trunc.dtype == bool
    assert infos["coverage"].shape == (2,)
    # Named columns read the batched arrays as they read one AR's.
    assert np.all(obs["self"][:, 0, SELF.is_leader] == 1.0)
    assert np.all(obs["self"][:, 1:, SELF.is_leader] == 0.0)


def test_seed_int_and_list_agree_and_rerun_reproduces():
    v = swarm_env.vector_env(num_envs=2, n_agents=8, coverage_samples=500, max_steps=5)
    a, _ = v.reset(seed=5)
    b, _ = v.reset(seed=[5, 6])
    assert all(_same(a[k], b[k]) for k in OBS_KEYS)
    c, _ = v.reset(seed=[6, 5])
    assert _same(c["close_rel"][0], a["close_rel"][1])
    with pytest.raises(ValueError, match="seed"):
        v.reset(seed=[1])


@pytest.mark.parametrize("mode", ["next_step", "same_step"])
def test_autoreset(mode):
    v = swarm_env.vector_env(num_envs=2, autoreset_mode=mode, n_agents=6, coverage_samples=500,
                             max_steps=3)
    twin = swarm_env.parallel_env(n_agents=6, coverage_samples=500, max_steps=3)
    v.reset(seed=0)
    twin.reset(seed=0)
    zero = np.zeros((2, v.n_slots, 5), np.float32)
    for _ in range(2):
        _, _, _, trunc, _ = v.step(zero)
        assert not trunc.any()
    obs, rew, term, trunc, infos = v.step(zero)
    assert trunc.all()
    # The twin's second episode continues its generator, as the autoreset does.
    twin.reset()
    first = twin.observe()
    if mode == "same_step":
        assert infos["_final_obs"].all() and infos["final_info"]["step"].tolist() == [3, 3]
        assert infos["step"].tolist() == [0, 0]
        assert _same(obs["close_rel"][0, 1], first["u_2"]["close_rel"])
    else:
        assert infos["step"].tolist() == [3, 3]
        obs, rew, term, trunc, infos = v.step(np.ones((2, v.n_slots, 5), np.float32))
        assert not (term.any() or trunc.any()) and np.all(rew == 0.0)
        assert infos["step"].tolist() == [0, 0]
        assert _same(obs["close_rel"][0, 1], first["u_2"]["close_rel"])


def test_disabled_autoreset_and_bad_input():
    v = swarm_env.vector_env(num_envs=2, autoreset_mode="disabled", n_agents=6, coverage_samples=500,
                             max_steps=1)
    with pytest.raises(RuntimeError, match="reset"):
        v.step(np.zeros((2, v.n_slots, 5)))
    v.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        v.step(np.zeros((2, v.n_slots, 4)))
    bad = np.zeros((2, v.n_slots, 5))
    bad[1, 2, 0] = np.nan
    with pytest.raises(ValueError, match="env 1, agent 'u_3'"):
        v.step(bad)
    with pytest.raises(ValueError, match="real numbers"):
        v.step(np.zeros((2, v.n_slots, 5), complex))
    v.step(np.zeros((2, v.n_slots, 5)))
    with pytest.raises(RuntimeError, match="autoreset_mode='disabled'"):
        v.step(np.zeros((2, v.n_slots, 5)))
    with pytest.raises(ValueError, match="num_envs"):
        swarm_env.vector_env(num_envs=0)
    with pytest.raises(ValueError, match=r"num_envs=100000000 .*memory_cap_gib"):
        swarm_env.vector_env(num_envs=10**8)
    with pytest.raises(ValueError, match="autoreset_mode"):
        swarm_env.vector_env(num_envs=1, autoreset_mode="sometimes")
    with pytest.raises(ValueError, match="env_index"):
        v.destroy(2, ["u_2"])


def test_bad_action_is_checked_first_in_alive_rows_only():
    v = swarm_env.vector_env(num_envs=2, autoreset_mode="disabled", n_agents=6, n_reserve=2,
                             coverage_samples=500, max_steps=1)
    v.reset(seed=0)
    acts = np.zeros((2, v.n_slots, 5), np.float32)
    acts[0, v.n_slots - 1, 1] = np.nan  # a reserve slot: no AR there, the row is ignored
    acts[1, v.n_slots - 2] = np.inf
    v.step(acts)  # max_steps=1: both episodes end
    before = v.batch.state().copy()
    acts[1, 0, 3] = -np.inf
    acts[1, 4, 0] = np.nan
    # The first bad alive row is named, before the disabled autoreset's error and any change.
    with pytest.raises(ValueError, match="env 1, agent 'u_1' contains NaN or inf"):
        v.step(acts)
    assert np.array_equal(v.batch.state(), before)
    acts[1, 0, 3] = 0.0
    with pytest.raises(ValueError, match="env 1, agent 'u_5'"):
        v.step(acts.astype(np.float64))


def test_frontier_rel_is_mask_times_template():
    v = swarm_env.vector_env(num_envs=1, scenario="small-sphere", n_agents=12, coverage_samples=500)
    v.reset(seed=2)
    acts = np.zeros((1, v.n_slots, 5), np.float32)
    acts[0, :, 3] = 1.0  # every AR switches its sensor on
    obs = v.step(acts)[0]
    mask = obs["frontier_mask"]
    assert mask.any()
    rel = obs["frontier_rel"]
    assert np.array_equal(np.linalg.norm(rel, axis=-1) > 0, mask > 0)


# ------------------------------------------------------------ training adapters
def test_centralised_vector_env_equals_sync_vector_env_of_centralised_envs():
    import gymnasium as gym

    from swarm_env.wrappers import CentralisedSwarmEnv, CentralisedSwarmVectorEnv

    cfg = dict(n_agents=6, n_reserve=1, coverage_samples=500, max_steps=4, failures=((2.0, 3),))
    b = 2
    ours = CentralisedSwarmVectorEnv(b, **cfg)
    ref = gym.vector.SyncVectorEnv([lambda: CentralisedSwarmEnv(**cfg) for _ in range(b)])
    assert ours.single_observation_space == ref.single_observation_space
    assert ours.single_action_space == ref.single_action_space
    assert ours.observation_space == ref.observation_space
    o1, i1 = ours.reset(seed=3)
    o2, i2 = ref.reset(seed=3)
    assert _same(o1, o2) and np.array_equal(i1["alive"], i2["alive"])
    rng = np.random.default_rng(1)
    for _ in range(11):  # through two autoresets (next step)
        act = rng.uniform(-1, 1, ours.action_space.shape).astype(np.float32)
        a, b_ = ours.step(act), ref.step(act)
        assert _same(a[0], b_[0])
        for x, y in zip(a[1:4], b_[1:4]):
            assert np.array_equal(x, y) and x.dtype == y.dtype
        assert np.array_equal(a[4]["coverage"], b_[4]["coverage"])
    assert ours.state().shape == (b, ours.n_slots * 7)
    ours.close()


def test_sb3_vec_env_runs_on_the_vector_core():
    pytest.importorskip("stable_baselines3")
    from swarm_env.baselines.vec_env import SwarmVecEnv

    venv = SwarmVecEnv.from_config(2, n_agents=6, coverage_samples=500, max_steps=5)
    assert venv.vector.num_envs == 2 and venv.vector.autoreset_mode == "same_step"
    venv.seed(4)
    obs = venv.reset()
    twin = SwarmVecEnv([swarm_env.parallel_env(n_agents=6, coverage_samples=500, max_steps=5)
                        for _ in range(2)])
    twin.seed(4)
    assert _same(obs, twin.reset())
    with pytest.raises(ValueError, match="same_step"):
        SwarmVecEnv(swarm_env.vector_env(2, n_agents=6))


def test_docs_batched_example_runs():
    readme = (Path(__file__).resolve().parents[1] / "docs" / "observations.md").read_text()
    section = readme[readme.index("## Batched envs"):]
    start = section.index("```python") + len("```python")
    code = section[start:section.index("```\n", start)]
    assert "vector_env" in code
    exec(compile(code, "docs/observations.md", "exec"), {})


def test_wrappers_are_reachable_from_the_package():
    import subprocess
    import sys

    code = ("import swarm_env; "
            "print(swarm_env.wrappers.CentralisedSwarmVectorEnv.__name__, callable(swarm_env.env))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["CentralisedSwarmVectorEnv", "True"]


def test_gymnasium_make_builds_the_centralised_view(monkeypatch):
    import gymnasium
    from gymnasium.utils.env_checker import check_env

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    env = gymnasium.make("swarm_env/Centralised-v0", scenario="curriculum")
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs) and "coverage" in info
    check_env(env.unwrapped)
    env.close()


def test_a_parallel_env_policy_drives_the_vector_env_identically():
    # The paper's controller, written for the ParallelEnv, runs unchanged on each
    # swarm's rows of the batched observations: same actions, same trajectories.
    from swarm_env.policies import VectorPolicy
    from swarm_env.policies.paper import PaperPolicy

    cfg = dict(scenario="small-sphere", n_agents=10, coverage_samples=1000, max_steps=150)
    b, seed = 2, 4
    venv = swarm_env.vector_env(b, autoreset_mode="disabled", **cfg)
    vpol = VectorPolicy(PaperPolicy)
    obs, infos = venv.reset(seed=seed)
    vpol.reset(venv, seed=seed)
    singles = [swarm_env.parallel_env(**cfg) for _ in range(b)]
    pols = [PaperPolicy() for _ in range(b)]
    sobs = []
    for k, (env, pol) in enumerate(zip(singles, pols)):
        sobs.append(env.reset(seed=seed + k)[0])
        pol.reset(env, seed=seed + k)
    for _ in range(150):
        acts = vpol.act(obs, infos)
        for k, (env, pol) in enumerate(zip(singles, pols)):
            want = pol.act(sobs[k])
            for agent, a in want.items():
                assert _same(acts[k, env.agent_name_mapping[agent]], a)
            sobs[k] = env.step(want)[0]
        obs, _, term, trunc, infos = venv.step(acts)
        if (term | trunc).any():
            break
        for k, env in enumerate(singles):
            _check_obs(obs, k, env, sobs[k])
    assert infos["coverage"].min() > 0.5


def test_docs_controller_example_runs_in_the_vector_env_and_evaluate(tmp_path, monkeypatch):
    from swarm_env import evaluate

    readme = (Path(__file__).resolve().parents[1] / "docs" / "controllers.md").read_text()
    section = readme[readme.index("## Write your own controller"):]
    start = section.index("```python") + len("```python")
    code = section[start:section.index("```\n", start)]
    scope: dict = {}
    exec(compile(code, "docs/controllers.md", "exec"), scope)
    assert scope["infos"]["coverage"].min() > 0.3
    # The same class from a user's own file, through evaluate.py.
    (tmp_path / "my_file.py").write_text(code.split("\n\nvenv = ")[0] + "\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "out.json"
    assert evaluate.main(["--policy", "my_file:Spread", "--scenario", "small-sphere", "--config",
                          "n_agents=12", "--config", "max_steps=60", "--json", str(out)]) == 0
    rec = json.loads(out.read_text())["results"][0]
    assert rec["policy"] == "my_file:Spread" and rec["coverage"] > 0.3
    # ... and through train.py, as the teacher of behaviour cloning.
    pytest.importorskip("stable_baselines3")
    from swarm_env.baselines import train

    run = tmp_path / "run"
    assert train.main(["--teacher", "my_file:Spread", "--scenario", "small-sphere", "--bc-steps", "10",
                       "--bc-epochs", "1", "--timesteps", "256", "--n-steps", "16",
                       "--batch-size", "64", "--out", str(run)]) == 0
    cloned = json.loads((run / "summary.json").read_text())["behaviour_cloning"]
    assert cloned["teacher"] == "my_file:Spread" and cloned["samples"] > 0


def test_observation_buffers_are_reused_only_when_nobody_holds_them():
    v = swarm_env.vector_env(2, n_agents=6, coverage_samples=500)
    obs, _ = v.reset(seed=0)
    zero = np.zeros(v.action_space.shape, np.float32)
    kept = obs["close_rel"]                       # a view the caller keeps
    snapshot = kept.copy()
    row = obs["self"][0]
    for _ in range(4):
        obs = v.step(zero)[0]
    np.testing.assert_array_equal(kept, snapshot)  # never overwritten
    assert not kept.flags.writeable and not row.flags.writeable
    del obs, kept, row
    seen = set()
    for _ in range(6):
        obs = v.step(zero)[0]
        seen.add(id(obs["close_rel"].base))
    # Once dropped, the sets serve later steps again: two alternate (the one the caller
    # holds while the next step writes the other). A reuse check that never fires
    # would give six.
    assert len(seen) == 2


def test_vector_policy_seeded_run_repeats_across_autoresets(vector_actions):
    """A seeded VectorPolicy repeats exactly, through autoresets too (a random controller)."""
    from swarm_env.registry import policy_class

    # 20 steps: three episodes of 6, each restarted by the autoreset.
    runs = [vector_actions(policy_class("random"), 20, 11, scenario="small-sphere", max_steps=6)
            for _ in range(2)]
    np.testing.assert_array_equal(runs[0], runs[1])
    # The first act after reset keeps the seeded policies: swarm 0's first actions are those
    # of a random policy reset with seed 11 on its own.
    env = swarm_env.parallel_env(scenario="small-sphere", max_steps=6)
    obs0, _ = env.reset(seed=11)
    solo = policy_class("random")()
    solo.reset(env, seed=11)
    first = solo.act(obs0)
    np.testing.assert_array_equal(runs[0][0, 0, :len(first)], np.stack(list(first.values())))


def test_batched_flattener_matches_flatten_observation_per_agent():
    from swarm_env.wrappers import FlattenObservation, ObsFlattener

    cfg = dict(n_agents=6, coverage_samples=500, max_steps=5)
    venv = swarm_env.vector_env(2, **cfg)
    obs, _ = venv.reset(seed=3)
    flat, alive = ObsFlattener.from_env(venv).flatten_batch(obs)
    assert flat.shape == (2, venv.n_slots, ObsFlattener.from_env(venv).dim) and alive.all()
    for k in range(2):
        env = FlattenObservation(swarm_env.parallel_env(**cfg))
        per_agent, _ = env.reset(seed=3 + k)
        for a, row in per_agent.items():
            np.testing.assert_array_equal(flat[k, venv.agent_name_mapping[a]], row)
    with pytest.raises(TypeError, match="needs a SwarmEnv"):
        ObsFlattener.from_env(object())


def test_vector_env_renders_a_sub_env_and_refuses_a_window():
    venv = swarm_env.vector_env(2, n_agents=6, coverage_samples=500, render_mode="rgb_array")
    venv.reset(seed=0)
    frame = venv.render(1)
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8 and frame.any()
    with pytest.raises(ValueError, match="env_index=2 is invalid"):
        venv.render(2)
    venv.close()
    with pytest.raises(ValueError, match="render_mode='human' is invalid for a vector env"):
        swarm_env.vector_env(2, n_agents=6, render_mode="human")
