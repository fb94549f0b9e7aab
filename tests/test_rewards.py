"""The per-AR difference reward computed by the core (``agent_reward="difference"``)."""

from __future__ import annotations

import numpy as np
import pytest

import swarm_env

POS = np.array([[0, 0, 0], [15, 0, 0], [-15, 0, 0], [0, 15, 0]], float)
CFG = dict(n_agents=4, init="given", init_positions=POS, noise=0.0, coverage_samples=2000,
           shape=swarm_env.geometry.Sphere(30.0), max_steps=20, terminate_on_cover=False)


def _switch_on(env, agents):
    return {a: np.array([0, 0, 0, 1.0 if a in agents else 0.0, 0], np.float32) for a in env.agents}


def test_difference_reward_is_the_coverage_only_this_ar_adds():
    env = swarm_env.parallel_env(agent_reward="difference", **CFG)
    env.reset(seed=0)
    _, rewards, _, _, infos = env.step(_switch_on(env, {"u_1", "u_2", "u_4"}))
    core = env.unwrapped.core
    samples = core.coverage.samples
    r_sc = core.r_sc * (1 + 1e-9)
    inside = np.linalg.norm(samples[:, None, :] - POS[None, [0, 1, 3]], axis=-1) <= r_sc
    only = (inside & (inside.sum(axis=1, keepdims=True) == 1)).mean(axis=0)
    w = core.config.reward_coverage
    time_term = -core.config.reward_time * core.dt
    got = np.array([rewards[a] for a in ("u_1", "u_2", "u_4")])
    np.testing.assert_allclose(got, w * only + time_term, atol=1e-3 * w)
    assert rewards["u_3"] == pytest.approx(time_term)  # its sensor is off
    info = infos["u_1"]
    assert info["agent_rewards"].shape == (4,)
    # The team reward, in the info, still credits the whole coverage gained.
    assert info["reward"] == pytest.approx(w * inside.any(axis=1).mean() + time_term, abs=1e-3 * w)
    # A second step with nothing changed gives every AR its time cost only.
    _, rewards, *_ = env.step(_switch_on(env, set()))
    assert all(r == pytest.approx(time_term) for r in rewards.values())


def test_team_reward_is_the_default_and_has_no_per_ar_values():
    env = swarm_env.parallel_env(**CFG)
    env.reset(seed=0)
    _, rewards, _, _, infos = env.step(_switch_on(env, {"u_1", "u_2"}))
    assert len(set(rewards.values())) == 1 and "agent_rewards" not in infos["u_1"]


def test_vector_env_hands_the_per_ar_rewards_in_infos():
    venv = swarm_env.vector_env(3, agent_reward="difference", **CFG)
    venv.reset(seed=0)
    act = np.zeros(venv.action_space.shape, np.float32)
    act[:, :, 3] = 1.0
    _, rewards, _, _, infos = venv.step(act)
    assert infos["agent_rewards"].shape == (3, 4)
    env = swarm_env.parallel_env(agent_reward="difference", **CFG)
    env.reset(seed=1)
    _, per_agent, *_ = env.step({a: act[1, i] for i, a in enumerate(env.agents)})
    np.testing.assert_array_equal(infos["agent_rewards"][1], [per_agent[a] for a in env.agents])
    assert rewards.dtype == np.float32


def test_bad_agent_reward_names_the_key():
    with pytest.raises(ValueError, match=r"agent_reward='best' is invalid: allowed 'team' or 'difference'"):
        swarm_env.parallel_env(agent_reward="best")


@pytest.mark.parametrize("mode", ["same_step", "next_step"])
def test_difference_rewards_stack_when_swarms_end_at_different_steps(mode):
    # A swarm reset by the autoreset while the other steps on: their infos have the same keys.
    from swarm_env.vector import SwarmVectorEnv

    envs = [swarm_env.parallel_env(scenario="small-sphere", agent_reward="difference",
                                   max_steps=m).unwrapped for m in (3, 5)]
    venv = SwarmVectorEnv.from_envs(envs, autoreset_mode=mode)
    _, infos = venv.reset(seed=0)
    assert infos["agent_rewards"].shape == (2, venv.n_slots)
    acts = np.zeros((2, venv.n_slots, 5), np.float32)
    ended = 0
    for _ in range(8):
        _, _, term, trunc, infos = venv.step(acts)
        ended += int((term | trunc).sum())
        assert infos["agent_rewards"].shape == (2, venv.n_slots)
    assert ended >= 2
