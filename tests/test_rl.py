"""Learning: flat observations, the single-agent view, the SB3 VecEnv adapter, train.py, PPOPolicy."""

from __future__ import annotations

import csv
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import swarm_env
from swarm_env.wrappers.flatten import OBS_KEYS, POLICY_KEYS, FlattenObservation, ObsFlattener
from swarm_env.wrappers.single_agent import CentralisedSwarmEnv

ROOT = Path(__file__).resolve().parents[1]
# A tiny world: 5 ARs (plus one reserve slot) rendezvoused in a 30 m sphere.
TINY = dict(shape=swarm_env.Sphere(30.0), r_sc=20.0, n_agents=5, init="rendezvoused", max_steps=25,
            noise=0.2, coverage_samples=1000)


# ------------------------------------------------------------------ flatten
# The never-added reserve slot u_6 is neither terminated nor truncated when the
# episode ends, which PettingZoo's test points out; that is the env's design.
@pytest.mark.filterwarnings("ignore:No agents present but not all possible_agents")
def test_flatten_passes_parallel_api_test_with_failures_and_reserve():
    env = FlattenObservation(swarm_env.parallel_env(**TINY, n_reserve=1, failures=((3.0, 2),)))
    parallel_api_test(env, num_cycles=40)
    space = env.observation_space("u_1")
    assert space is env.observation_space("u_1") is env.observation_space("u_6")
    assert space.shape == (env.flattener.dim,) and space.dtype == np.float32


def test_flatten_layout_matches_the_dict_and_scales_lengths_by_rsc():
    cfg = dict(TINY, max_speed=2.0)
    base = swarm_env.parallel_env(**cfg)
    env = FlattenObservation(swarm_env.parallel_env(**cfg))
    raw, _ = base.reset(seed=4)
    flat, _ = env.reset(seed=4)
    actions = {a: np.array([0.6, -0.3, 0.2, 1.0, 0.0], np.float32) for a in base.agents}
    raw, *_ = base.step(actions)
    flat, *_ = env.step(actions)
    fl = env.flattener
    assert fl.keys == OBS_KEYS
    for agent in base.agents:
        vec = flat[agent]
        assert vec.shape == (fl.dim,) and vec.dtype == np.float32
        assert vec in env.observation_space(agent)
        for key, a, b, shape in fl.layout:
            block = vec[a:b].reshape(shape)
            expected = raw[agent][key].astype(np.float64)
            if key in ("close_rel", "parents_rel", "frontier_rel", "global_pos"):
                expected = expected / TINY["r_sc"]
            elif key == "broadcast":
                expected[:3] /= cfg["max_speed"]
            np.testing.assert_allclose(block, expected, rtol=1e-6, atol=1e-7, err_msg=key)
        # unflatten undoes the scaling.
        back = fl.unflatten(vec)
        np.testing.assert_allclose(back["close_rel"], raw[agent]["close_rel"], rtol=1e-5, atol=1e-5)
    # The leader moved at 0.7 S_i: its broadcast velocity reads 0.7 of the scale.
    a, b = next((a, b) for k, a, b, _ in fl.layout if k == "broadcast")
    assert np.linalg.norm(flat["u_2"][a:a + 3]) == pytest.approx(0.7, rel=1e-5)
    # A closeAR lies within 2 r_sc, so its scaled coordinates within 2.
    assert np.abs(flat["u_1"][:48]).max() <= 2.0 + 1e-3
    assert np.abs(flat["u_1"][:48]).max() > 0


def test_flatten_unscaled_and_key_subset():
    env = swarm_env.parallel_env(**TINY)
    obs, _ = env.reset(seed=0)
    fl = ObsFlattener.from_env(env, keys=["self", "close_rel"], scale=False)
    assert fl.keys == ("close_rel", "self")  # always in OBS_KEYS order
    assert fl.dim == 16 * 3 + 5
    vec = fl.flatten(obs["u_2"])
    np.testing.assert_array_equal(vec[:48], obs["u_2"]["close_rel"].reshape(-1))
    np.testing.assert_array_equal(vec[48:], obs["u_2"]["self"])
    # Stacked flattening equals per-agent flattening.
    stacked = fl.flatten_stacked(obs.stacked)
    for row, agent in enumerate(obs.agents):
        np.testing.assert_array_equal(stacked[row], fl.flatten(obs[agent]))
    assert ObsFlattener.from_env(env, keys=POLICY_KEYS).dim == 376


@pytest.mark.parametrize("kwargs, match", [
    (dict(keys=["close_rel", "nope"]), r"keys=.*allowed a non-empty subset"),
    (dict(keys=[]), r"keys=.*allowed a non-empty subset"),
])
def test_flatten_rejects_bad_keys(kwargs, match):
    env = swarm_env.parallel_env(**TINY)
    with pytest.raises(ValueError, match=match):
        ObsFlattener.from_env(env, **kwargs)


def test_flattener_rejects_bad_scales():
    space = swarm_env.parallel_env(**TINY).observation_space("u_1")
    with pytest.raises(ValueError, match=r"r_sc=0 is invalid: allowed a finite number > 0"):
        ObsFlattener(space, r_sc=0)
    with pytest.raises(ValueError, match=r"max_speed=-1 is invalid"):
        ObsFlattener(space, r_sc=1.0, max_speed=-1)
    with pytest.raises(TypeError, match="gymnasium.spaces.Dict"):
        ObsFlattener(space["self"], r_sc=1.0)


# ------------------------------------------------------------ single agent
def test_single_agent_view_passes_gymnasium_check_env(no_warnings, monkeypatch):
    from gymnasium.utils.env_checker import check_env

    # Headless, as on CI servers and clusters: the render check runs too.
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    import gymnasium

    # (Made by its id: the checker then also tries each listed render mode.)
    env = gymnasium.make("swarm_env/Centralised-v0", **TINY, n_reserve=1, failures=((2.0, 3),),
                         render_mode="rgb_array").unwrapped
    assert isinstance(env, CentralisedSwarmEnv) and env.metadata["render_modes"] == ["rgb_array"]
    check_env(env)


def test_single_agent_view_passes_sb3_check_env():
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # SB3 warns about odd spaces; there must be none
        sb3_checker.check_env(CentralisedSwarmEnv(**TINY, n_reserve=1), warn=True)


def test_single_agent_view_slots_mask_and_episode_end():
    env = CentralisedSwarmEnv(**TINY, n_reserve=1, failures=((2.0, 3),))
    obs, info = env.reset(seed=1)
    p, row = env.n_slots, env.row_dim
    assert obs.shape == (p * row,) and env.action_space.shape == (p, 5)
    rows = obs.reshape(p, row)
    np.testing.assert_array_equal(rows[:, 0], [1, 1, 1, 1, 1, 0])  # reserve slot empty
    assert not rows[5].any()
    # Every AR drives outwards with the sensor off: positions change.
    act = np.zeros((p, 5), np.float32)
    act[:, 0] = 1.0
    for step in range(1, 30):
        obs, reward, terminated, truncated, info = env.step(act)
        rows = obs.reshape(p, row)
        if step >= 2:  # u_4 (slot 3) fails at t = 2 s
            assert rows[3, 0] == 0 and not rows[3].any() and not info["alive"][3]
        if terminated or truncated:
            break
    assert truncated and not terminated and step == TINY["max_steps"]
    assert isinstance(reward, float) and "coverage" in info


# ------------------------------------------------------------------ VecEnv
def test_vec_env_survives_destroyed_ar_and_auto_resets():
    pytest.importorskip("stable_baselines3")
    from swarm_env.baselines.vec_env import SwarmVecEnv

    venv = SwarmVecEnv.from_config(2, **TINY, n_reserve=1, failures=((3.0, 2),))
    p = venv.n_slots
    assert venv.num_envs == 2 * p == 12
    venv.seed(7)
    obs = venv.reset()
    assert obs.shape == (12, venv.flattener.dim) and obs.dtype == np.float32
    np.testing.assert_array_equal(venv.alive_mask(), [1] * 5 + [0] + [1] * 5 + [0])
    rng = np.random.default_rng(0)
    ends = 0
    for step in range(1, 2 * TINY["max_steps"] + 1):
        if step == 6:
            venv.envs[1].destroy(["u_4"])  # a call between steps, copy 1 slot 3 -> index 9
        actions = rng.uniform(-1, 1, (12, 5)).astype(np.float32)
        obs, rewards, dones, infos = venv.step(actions)
        assert obs.shape == (12, venv.flattener.dim) and rewards.shape == dones.shape == (12,)
        assert len(infos) == 12 and "team" in infos[0] and "team" in infos[p]
        episode_end = step % TINY["max_steps"] == 0
        if episode_end:
            ends += 1
            assert dones.all()
            for i in range(12):
                assert infos[i]["terminal_observation"].shape == (venv.flattener.dim,)
            # Alive ARs were truncated (bootstrap), dead or empty slots were not.
            assert infos[0]["TimeLimit.truncated"] and not infos[5]["TimeLimit.truncated"]
            assert not infos[2]["TimeLimit.truncated"]
            assert infos[9]["TimeLimit.truncated"] == (ends == 2)  # destroyed in episode 1 only
            assert infos[0]["episode"]["l"] == TINY["max_steps"]
            # Auto-reset: the destroyed slots are back with real observations.
            assert obs[2].any() and obs[9].any()
            np.testing.assert_array_equal(venv.alive_mask(), [1] * 5 + [0] + [1] * 5 + [0])
            continue
        t = step - ends * TINY["max_steps"]  # step within the episode
        if t == 3:  # u_3 (slot 2) fails at t = 3 s in both copies, every episode
            assert dones[2] and dones[p + 2] and dones.sum() == 2
            assert not infos[2]["terminal_observation"].any()
        elif step == 6:
            assert dones[9] and dones.sum() == 1
        else:
            assert not dones.any()
        if t > 3:
            assert not obs[2].any() and rewards[2] == 0 and not obs[5].any()
        if ends == 0 and t > 6:
            assert not obs[9].any() and rewards[9] == 0
        # Alive slots of a copy share the team reward; the empty reserve slot gets none.
        assert np.all(rewards[[0, 1, 3, 4]] == rewards[0]) and rewards[5] == 0
    assert ends == 2 and len(venv.episode_stats) == 4


def test_vec_env_copies_ending_at_different_steps():
    # One copy's episode ends while the other's goes on: only its slots are done, with their
    # own terminal observations (the final rows of that swarm alone).
    pytest.importorskip("stable_baselines3")
    from swarm_env.baselines.vec_env import SwarmVecEnv

    envs = [swarm_env.parallel_env(**{**TINY, "max_steps": m}) for m in (3, 5)]
    venv = SwarmVecEnv(envs)
    p = venv.n_slots
    venv.reset()
    zero = np.zeros((venv.num_envs, 5), np.float32)
    done_steps = {0: [], 1: []}
    for step in range(1, 11):
        obs, _, dones, infos = venv.step(zero)
        for c in (0, 1):
            if dones[c * p]:
                done_steps[c].append(step)
                assert dones[c * p:(c + 1) * p].all()
                term = infos[c * p]["terminal_observation"]
                assert term.shape == (venv.flattener.dim,) and term.any()
        assert dones.sum() in (0, p, 2 * p)
    assert done_steps == {0: [3, 6, 9], 1: [5, 10]}


def test_vec_env_difference_reward_is_unique_coverage():
    pytest.importorskip("stable_baselines3")
    from swarm_env.baselines.vec_env import SwarmVecEnv

    pos = np.array([[0, 0, 0], [15, 0, 0], [-15, 0, 0], [0, 15, 0]], float)
    cfg = dict(TINY, n_agents=4, init="given", init_positions=pos, noise=0.0)
    venv = SwarmVecEnv.from_config(1, reward="difference", **cfg)
    team = SwarmVecEnv.from_config(1, reward="team", **cfg)
    venv.seed(0)
    team.seed(0)
    venv.reset()
    team.reset()
    # u_1, u_2 and u_4 switch on; u_3 stays off.
    act = np.zeros((4, 5), np.float32)
    act[[0, 1, 3], 3] = 1.0
    _, rewards, _, _ = venv.step(act)
    _, team_rewards, _, _ = team.step(act)
    env = venv.envs[0]
    samples = env.view.coverage_samples
    inside = np.linalg.norm(samples[:, None, :] - pos[None, [0, 1, 3]], axis=-1) < cfg["r_sc"]
    only = inside & (inside.sum(axis=1, keepdims=True) == 1)
    w = env.config.reward_coverage
    time_term = -env.config.reward_time * env.config.dt
    np.testing.assert_allclose(rewards[[0, 1, 3]], w * only.mean(axis=0) + time_term, atol=2e-3 * w)
    assert rewards[2] == pytest.approx(time_term)
    # The team reward credits everyone with the whole coverage gained instead.
    np.testing.assert_allclose(team_rewards, w * inside.any(axis=1).mean() + time_term, atol=2e-3 * w)
    assert rewards[0] < team_rewards[0]


def test_vec_env_rejects_bad_arguments():
    pytest.importorskip("stable_baselines3")
    from swarm_env.baselines.vec_env import SwarmVecEnv

    with pytest.raises(ValueError, match=r"reward='best' is invalid: allowed one of \['team', 'differ"):
        SwarmVecEnv.from_config(1, reward="best", **TINY)
    with pytest.raises(ValueError, match=r"n_copies=0 is invalid"):
        SwarmVecEnv.from_config(0, **TINY)
    venv = SwarmVecEnv.from_config(1, **TINY)
    venv.reset()
    with pytest.raises(ValueError, match=r"actions have shape \(4, 5\); expected \(5, 5\)"):
        venv.step(np.zeros((4, 5)))


# ------------------------------------------------------------------ training
@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A smoke training run on the curriculum scenario (a few thousand agent-steps)."""
    pytest.importorskip("stable_baselines3")
    from swarm_env.baselines import train

    out = tmp_path_factory.mktemp("ppo")
    rc = train.main(["--algo", "ppo", "--scenario", "curriculum", "--timesteps", "3000", "--seed", "1",
                     "--out", str(out), "--n-steps", "128", "--batch-size", "256", "--n-epochs", "2"])
    assert rc == 0
    return out


def test_train_writes_model_curve_png_and_tensorboard(trained):
    for name in ("model.zip", "progress.csv", "curve.png", "args.json", "summary.json"):
        assert (trained / name).is_file(), name
    with open(trained / "progress.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    # 3,072 agent-steps of 8 ARs = 384 env steps = 6 episodes of 60 steps.
    assert len(rows) == 6
    assert [int(r["length"]) for r in rows] == [60] * 6
    assert all(0.0 <= float(r["coverage"]) <= 1.0 for r in rows)
    assert int(rows[-1]["timesteps"]) == 6 * 60 * 8
    assert (trained / "curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    events = list((trained / "tb").rglob("events.out.tfevents.*"))
    assert events and events[0].stat().st_size > 0


def test_ppo_policy_loads_through_the_registry_and_acts(trained):
    from swarm_env.policies import make_policy

    policy = make_policy("ppo", model=str(trained / "model.zip"))
    env = swarm_env.parallel_env(scenario="curriculum")
    obs, _ = env.reset(seed=123)
    policy.reset(env, seed=0)
    actions = policy.act(obs)
    assert set(actions) == set(env.agents)
    stacked = np.stack([actions[a] for a in env.agents])
    assert stacked.shape == (8, 5) and stacked.dtype == np.float32
    assert np.all(np.abs(stacked) <= 1.0)
    # Deterministic by default: the same observations give the same actions,
    # and they are the model's own deterministic predictions.
    again = policy.act(obs)
    np.testing.assert_array_equal(stacked, np.stack([again[a] for a in env.agents]))
    flat = policy.flattener.flatten_stacked(obs.stacked)
    predicted, _ = policy.model.predict(flat, deterministic=True)
    np.testing.assert_allclose(stacked, predicted, atol=1e-6)
    # A whole episode runs; once gone, a destroyed AR is not asked to act.
    while env.agents:
        if env.core.step_count == 5:
            env.destroy(["u_5"])
        obs, *_ = env.step(policy.act(obs))
        if env.agents and env.core.step_count > 5:
            assert set(policy.act(obs)) == set(env.agents) and "u_5" not in env.agents
    assert env.core.step_count == 60


def test_ppo_policy_stochastic_is_seeded(trained):
    from swarm_env.baselines.ppo import PPOPolicy

    env = swarm_env.parallel_env(scenario="curriculum")
    obs, _ = env.reset(seed=5)
    draws = []
    for _ in range(2):
        policy = PPOPolicy(trained / "model.zip", deterministic=False)
        policy.reset(env, seed=42)
        draws.append(np.stack(list(policy.act(obs).values())))
    np.testing.assert_array_equal(draws[0], draws[1])
    det = PPOPolicy(trained / "model.zip")
    det.reset(env)
    assert not np.array_equal(draws[0], np.stack(list(det.act(obs).values())))


def test_ppo_policy_runs_on_a_paper_sized_swarm(trained):
    """Parameter sharing: a model trained on 8 ARs drives 100 ARs with another r_sc."""
    from swarm_env.baselines.ppo import PPOPolicy

    env = swarm_env.parallel_env(scenario="paper-sphere", coverage_samples=1000, max_steps=3)
    policy = PPOPolicy(trained / "model.zip")
    obs, _ = env.reset(seed=0)
    policy.reset(env, seed=0)
    while env.agents:
        actions = policy.act(obs)
        assert len(actions) == 100
        obs, *_ = env.step(actions)


def test_ppo_policy_rejects_a_model_of_another_layout_and_bad_paths(trained, tmp_path):
    from swarm_env.baselines.ppo import PPOPolicy

    policy = PPOPolicy(trained / "model.zip")
    env = swarm_env.parallel_env(**TINY, k_close=4)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"expects 376 observation entries but this env gives 244 "
                                         r"\(k_close=4, sense_grid=20\)"):
        policy.reset(env)
    with pytest.raises(ValueError, match=r"model='.*missing.zip' is invalid: no such file"):
        PPOPolicy(str(tmp_path / "missing.zip"))
    bad = tmp_path / "bad.zip"
    bad.write_text("not a zip")
    with pytest.raises(ValueError, match=r"could not be loaded as an SB3 PPO model"):
        PPOPolicy(str(bad))
    # No model given: the shipped one, as an installed wheel has it.
    default = PPOPolicy().model.observation_space.shape
    assert default == PPOPolicy("paper-sphere-bc").model.observation_space.shape


# ------------------------------------------------------------------ CLI
@pytest.mark.parametrize("argv, message", [
    (["--timesteps", "0"], "--timesteps=0 is invalid: allowed an integer >= 1"),
    (["--scenario", "moon"], "--scenario='moon' is invalid: allowed one of ["),
    (["--algo", "dqn"], "--algo='dqn' is invalid: allowed one of ['ppo']"),
    (["--gamma", "1.5"], "--gamma=1.5 is invalid: allowed a number in (0, 1]"),
    (["--net-arch", "64,x"], "--net-arch='64,x' is invalid: allowed 1 to 8 comma-separated integers"),
    (["--timesteps", "many"], "argument --timesteps: invalid int value: 'many'"),
    (["--bogus", "1"], "unrecognized arguments: --bogus 1"),
])
def test_train_cli_bad_values_give_one_line_and_status_2(argv, message, tmp_path):
    proc = subprocess.run([sys.executable, str(ROOT / "train.py"), *argv, "--out", str(tmp_path / "x")],
                          capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("train.py: error: ")
    assert message in lines[0]
    assert "Traceback" not in proc.stderr and not (tmp_path / "x").exists()


def test_train_help_documents_every_field():
    import dataclasses

    from swarm_env.baselines import train

    text = train.build_parser().format_help()
    docs = train._field_docs(train.Args)
    for field in dataclasses.fields(train.Args):
        assert field.name in docs, f"Args.{field.name} has no docstring"
        flag = "--" + field.name.replace("_", "-")
        assert (flag in text) == field.metadata.get("cli", True), flag  # `given` is not an option
    assert "Training budget in agent-steps" in text


@pytest.mark.parametrize("argv, message", [
    (["--learning-rate", "inf"], "--learning-rate=inf is invalid: allowed a number in (0, 1]"),
    (["--learning-rate", "nan"], "--learning-rate=nan is invalid"),
    (["--learning-rate", "5"], "--learning-rate=5.0 is invalid"),
    (["--ent-coef", "inf"], "--ent-coef=inf is invalid: allowed a number in [0, 100]"),
    (["--ent-coef", "nan"], "--ent-coef=nan is invalid"),
    (["--log-std-init", "nan"], "--log-std-init=nan is invalid: allowed a number in [-20, 5]"),
    (["--log-std-init=-inf"], "--log-std-init=-inf is invalid"),
    (["--log-std-init", "50"], "--log-std-init=50.0 is invalid"),
    (["--net-arch", "1000000000"], "allowed 1 to 8 comma-separated integers in 1..4096"),
    (["--net-arch", ",".join(["8"] * 9)], "--net-arch="),
    (["--n-copies", "1000000000"], "--n-copies=1000000000 is invalid: allowed an integer in 1..256"),
    (["--out", "FILE"], "--out 'FILE' exists and is not a directory"),
    (["--out", "FILE/sub"], "lies under 'FILE', which is not a directory"),
    (["--out", "/proc/x"], "--out '/proc/x' cannot be written"),
])
def test_train_refuses_absurd_values_and_outputs_before_training(argv, message, tmp_path,
                                                                  capsys, monkeypatch):
    from swarm_env.baselines import train

    def refuse(args):
        raise AssertionError("training started before the bad value was reported")

    monkeypatch.setattr(train, "train", refuse)
    path = tmp_path / "file"
    path.write_text("x")
    argv = [a.replace("FILE", str(path)) for a in argv]
    message = message.replace("FILE", str(path))
    if "--out" not in argv:
        argv += ["--out", str(tmp_path / "out")]
    assert train.main(argv) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("train.py: error: "), err
    assert message in lines[0] and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]  # nothing written
    assert path.read_text() == "x"
