"""SuperSuit's vector env and Stable-Baselines3 PPO through AR failures (parameter sharing).

SuperSuit is not a dependency of swarm-env; install it beside the ``rl`` extra:

    pip install -e ".[rl]" supersuit

then run ``python examples/supersuit_sb3.py``.

``pettingzoo_env_to_vec_env_v1`` turns the ParallelEnv into one vector env
whose entries are the agents, which needs a fixed agent set: with
``fixed_agents=True`` every slot (reserves included) stays an agent all episode,
a destroyed AR's slot gets a zero observation and reward 0, and
``infos[agent]["active"]`` is 0 for it. ``concat_vec_envs_v1`` stacks two such
swarms for SB3, and one PPO policy is shared by every AR.

SuperSuit's observation wrappers need Box observations: ``flatten_v0``,
``pad_observations_v0`` and ``black_death_v3`` fail on the Dict observation, so
:class:`~swarm_env.wrappers.FlattenObservation` comes first (as here). Use
``fixed_agents=True`` rather than ``black_death_v3``: SuperSuit 3.11.0's
``black_death_v3`` never ends an episode that is truncated (it ends one only
when every agent is terminated *and* truncated) and it cannot add agents.
"""

from __future__ import annotations

import time

import numpy as np
import torch

import swarm_env
from swarm_env.wrappers import FlattenObservation

# 6 ARs and 2 reserve slots (never added here); slot 3 fails after 1 s, slot 2 after 3 s.
CONFIG = dict(scenario="small-sphere", n_agents=6, n_reserve=2, max_steps=40, coverage_samples=500,
              failures=[(1.0, 3), (3.0, 2)], fixed_agents=True)
N_SWARMS = 2


def make_vec_env(config=CONFIG, n_swarms: int = N_SWARMS):
    """The swarm as an SB3 VecEnv: one entry per agent slot of each of ``n_swarms`` swarms."""
    import supersuit as ss

    vec = ss.pettingzoo_env_to_vec_env_v1(FlattenObservation(swarm_env.parallel_env(**config)))
    return ss.concat_vec_envs_v1(vec, n_swarms, num_cpus=0, base_class="stable_baselines3")


def main() -> None:
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    n_slots = CONFIG["n_agents"] + CONFIG["n_reserve"]
    venv = make_vec_env()
    assert venv.num_envs == N_SWARMS * n_slots
    t0 = time.perf_counter()
    # No seed= here: PPO would call venv.seed(), which SuperSuit's ConcatVecEnv does not have.
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=64, n_epochs=1, verbose=0)
    model.learn(200)
    learn_s = time.perf_counter() - t0
    # The trained policy through both failures: the failed slots go inactive, their observations 0.
    obs = venv.reset()
    for step in range(1, 5):
        action, _ = model.predict(obs, deterministic=True)
        obs, rewards, dones, infos = venv.step(action)
        active = np.array([info["active"] for info in infos]).reshape(N_SWARMS, n_slots)
        inactive = [int(i) for i in np.flatnonzero(active[0] == 0)]
        expected = [3, 6, 7] if step < 3 else [2, 3, 6, 7]
        assert inactive == expected, (step, active.tolist())
        assert (obs.reshape(N_SWARMS, n_slots, -1)[:, inactive] == 0).all()
        assert not dones.any()
    # On to the end of the episode (max_steps): every slot is done at once, and the swarms reset.
    for step in range(5, CONFIG["max_steps"] + 1):
        obs, rewards, dones, infos = venv.step(model.predict(obs, deterministic=True)[0])
        assert dones.all() == (step == CONFIG["max_steps"]) and (dones.all() or not dones.any())
    # The observations after the end are the new episodes' first: all 6 ARs back, reserves 0.
    zero = (obs.reshape(N_SWARMS, n_slots, -1) == 0).all(-1)
    assert (zero == (np.arange(n_slots) >= CONFIG["n_agents"])).all(), zero.tolist()
    print(f"SuperSuit + SB3 PPO: {model.num_timesteps} steps learned in {learn_s:.1f} s on "
          f"{venv.num_envs} agent slots; inactive slots after both failures: {inactive}")


if __name__ == "__main__":
    main()
