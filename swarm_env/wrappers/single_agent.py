"""A Gymnasium single-agent view of the swarm: one centralised controller for every AR.

The controller sees every AR's own flat observation (nothing more: the view
adds no global state) in a fixed number of slots and commands every AR at
once. This is what single-agent RL libraries and ``check_env`` expect; for a
decentralised, parameter-shared policy use :mod:`baselines.vec_env` instead.
The env's centralised ``state()`` stays available beside the observation, for
an asymmetric actor-critic whose critic may see the hidden state.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .. import spaces as _spaces
from .flatten import ObsFlattener

__all__ = ["CentralisedSwarmEnv", "centralised_spaces"]


def centralised_spaces(flattener: ObsFlattener, n_slots: int) -> tuple[spaces.Box, spaces.Box]:
    """The observation ``(P * (1 + D),)`` and action ``(P, 5)`` spaces of one centralised swarm.

    Each of the ``P = n_slots`` rows is a presence flag then the flattened
    observation of ``flattener`` (``D`` values); zero rows (empty slots) lie inside.
    """
    fl = flattener.space
    low = np.concatenate([np.zeros(1, np.float32), fl.low])
    high = np.concatenate([np.ones(1, np.float32), fl.high])
    # A row of zeros (a dead slot) must lie inside the space too.
    low, high = np.minimum(low, 0), np.maximum(high, 0)
    obs = spaces.Box(np.tile(low, n_slots), np.tile(high, n_slots), dtype=np.float32)
    act = _spaces.action_space()
    return obs, spaces.Box(-1.0, 1.0, (n_slots, act.shape[0]), dtype=np.float32)


class CentralisedSwarmEnv(gym.Env):
    """Gymnasium ``Env`` over all AR slots of a :class:`~swarm_env.env.SwarmEnv`.

    ## Observation space
    ``Box(low, high, (P * (1 + D),), float32)`` with P = ``n_agents +
    n_reserve`` AR slots and D the flat per-AR observation of
    :class:`~swarm_env.wrappers.flatten.ObsFlattener`: a 1-D vector (what
    SB3's MLP policies expect) that ``obs.reshape(P, 1 + D)`` turns into one row
    per slot. Row ``i`` is slot ``i`` (agent ``u_{i+1}``): column 0 is 1 while
    the AR is alive (the mask), columns ``1:`` its flat observation. Rows of
    destroyed or not-yet-added ARs are all zero.

    ## Action space
    ``Box(-1, 1, (P, 5), float32)``: row ``i`` is the env action of slot ``i``
    (velocity, sensor, message; see :class:`~swarm_env.env.SwarmEnv`). Rows of
    slots without an alive AR are ignored.

    ## Rewards
    The env's team reward.

    ## Episode end
    ``terminated`` when the env terminates the episode (the shape is covered or
    every AR is gone), ``truncated`` at ``max_steps``. A single destroyed AR
    does not end the episode: its row becomes zero.

    ## Info
    The env's team info dict, plus ``alive`` ((P,) bool).

    ## State
    ``state()`` and ``state_space`` are the wrapped env's centralised state
    (``(P * 7,)`` float32, see :class:`~swarm_env.env.SwarmEnv`): not part of
    the observation, for a critic that may see the hidden state.

    ## Arguments
    env : SwarmEnv, optional
        An existing env to drive; otherwise one is built from ``**config``.
    keys, scale
        Passed to :class:`~swarm_env.wrappers.flatten.ObsFlattener`.
    **config
        :class:`~swarm_env.config.SwarmConfig` keys (only without ``env``).

    Registered with Gymnasium: ``gymnasium.make("swarm_env/Centralised-v0",
    scenario="curriculum")``.
    """

    # Class-level, as gymnasium.make reads it before building the env.
    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(self, env: Any = None, *, keys: Sequence[str] | None = None, scale: bool = True,
                 **config: Any):
        if env is None:
            import swarm_env

            env = swarm_env.parallel_env(**config)
        elif config:
            raise ValueError(f"pass either env or config keys, not both (got {sorted(config)})")
        self.env = env
        base = env.unwrapped
        self.n_slots = base.n_slots
        self.flattener = ObsFlattener.from_env(env, keys=keys, scale=scale)
        self.metadata = dict(base.metadata)
        self.render_mode = base.render_mode
        self.row_dim = 1 + self.flattener.dim
        self.observation_space, self.action_space = centralised_spaces(self.flattener, self.n_slots)
        self._names = np.array(base.possible_agents)
        self.state_space: spaces.Box = env.state_space

    def state(self) -> np.ndarray:
        """The wrapped env's centralised state, (P * 7,) float32 (see ``SwarmEnv``)."""
        return self.env.state()

    def _observe(self, obs: Any) -> tuple[np.ndarray, np.ndarray]:
        base = self.env.unwrapped
        flat, alive = self.flattener.flatten_slots(obs, base.agent_name_mapping, self.n_slots)
        out = np.empty((self.n_slots, self.row_dim), np.float32)
        out[:, 0] = alive
        out[:, 1:] = flat
        return out.reshape(-1), alive

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs, infos = self.env.reset(seed=seed, options=options)
        out, alive = self._observe(obs)
        info = dict(next(iter(infos.values()))) if infos else {}
        info["alive"] = alive
        return out, info

    def step(self, action: np.ndarray):
        action = np.asarray(action, np.float32)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action has shape {action.shape}; expected {self.action_space.shape}")
        base = self.env.unwrapped
        live = np.asarray([base.agent_name_mapping[a] for a in self.env.agents], np.intp)
        obs, rewards, terms, truncs, infos = self.env.step(dict(zip(self._names[live], action[live])))
        out, alive = self._observe(obs)
        over = not self.env.agents
        truncated = over and any(truncs.values())
        terminated = over and not truncated
        # The team reward and info are the same for every agent; the leader never fails.
        reward = float(next(iter(rewards.values()))) if rewards else 0.0
        info = dict(next(iter(infos.values()))) if infos else {}
        info["alive"] = alive
        return out, reward, terminated, truncated, info

    def render(self):
        return self.env.render()

    def close(self) -> None:
        self.env.close()
