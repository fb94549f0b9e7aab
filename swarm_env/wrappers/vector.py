"""Gymnasium ``VectorEnv`` twin of :class:`~swarm_env.wrappers.single_agent.CentralisedSwarmEnv`.

``CentralisedSwarmVectorEnv(num_envs=B, **config)`` is what
``gymnasium.vector.SyncVectorEnv([CentralisedSwarmEnv(**config)] * B)`` would
be, with the same spaces, values and autoreset, but stepped by the array core
(:mod:`swarm_env.vector`): the swarms' observations are flattened in one array
operation, not per agent or per env.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .flatten import ObsFlattener
from .single_agent import centralised_spaces

__all__ = ["CentralisedSwarmVectorEnv"]


class CentralisedSwarmVectorEnv(VectorEnv):
    """B centralised swarm envs as one Gymnasium ``VectorEnv``.

    Parameters
    ----------
    num_envs : int
        B (>= 1).
    keys, scale
        Passed to :class:`~swarm_env.wrappers.flatten.ObsFlattener`.
    autoreset_mode : {"next_step", "same_step"}
        Gymnasium's ``AutoresetMode`` (default next step, as ``SyncVectorEnv``).
    **config
        :class:`~swarm_env.config.SwarmConfig` keys, the same for every env.

    Notes
    -----
    ``single_observation_space`` / ``single_action_space`` are those of
    :class:`CentralisedSwarmEnv` (``(P * (1 + D),)`` and ``(P, 5)``); a step
    returns ``obs (B, P * (1 + D))``, ``rewards (B,)`` float64 (as
    ``SyncVectorEnv``), ``terminated``/``truncated (B,)`` and ``infos`` as a
    dict of (B,) arrays (the team info keys) plus ``alive (B, P)``.
    ``state()`` is (B, P * 7) float32.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, *, keys: Sequence[str] | None = None, scale: bool = True,
                 autoreset_mode: str | AutoresetMode = "next_step", **config: Any):
        import swarm_env

        modes = {"next_step": AutoresetMode.NEXT_STEP, "same_step": AutoresetMode.SAME_STEP,
                 AutoresetMode.NEXT_STEP: AutoresetMode.NEXT_STEP,
                 AutoresetMode.SAME_STEP: AutoresetMode.SAME_STEP}
        if autoreset_mode not in modes:
            raise ValueError(f"autoreset_mode={autoreset_mode!r} is invalid: allowed 'next_step' or "
                             "'same_step' (or the AutoresetMode members)")
        mode = modes[autoreset_mode]
        name = "next_step" if mode is AutoresetMode.NEXT_STEP else "same_step"
        self.vector = swarm_env.vector_env(num_envs, autoreset_mode=name, **config)
        self.num_envs = self.vector.num_envs
        self.metadata = dict(self.metadata, autoreset_mode=mode)
        self.flattener: ObsFlattener = ObsFlattener.from_env(self.vector, keys=keys, scale=scale)
        self.n_slots = self.vector.n_slots
        self.row_dim = 1 + self.flattener.dim
        self.single_observation_space, self.single_action_space = centralised_spaces(
            self.flattener, self.n_slots)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.single_state_space = self.vector.single_state_space
        self.state_space = self.vector.state_space
        self.render_mode = None

    def _flat(self, obs: Any) -> tuple[np.ndarray, np.ndarray]:
        flat, alive = self.flattener.flatten_batch(obs)
        b, p = alive.shape
        out = np.empty((b, p, self.row_dim), np.float32)
        out[:, :, 0] = alive
        out[:, :, 1:] = flat
        return out.reshape(b, -1), alive

    def _infos(self, infos: dict[str, Any], alive: np.ndarray) -> dict[str, Any]:
        out = {k: v for k, v in infos.items() if not k.startswith(("final", "_final"))}
        out["alive"] = alive
        if "final_obs" in infos:
            last, last_alive = self._flat(infos["final_obs"])
            mask = infos["_final_obs"]
            full = np.zeros((self.num_envs, last.shape[1]), np.float32)
            full[mask] = last
            out["final_obs"], out["_final_obs"] = full, mask
            out["final_info"], out["_final_info"] = infos["final_info"], mask
        return out

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        if seed is not None:
            self._np_random_seed = seed
        obs, infos = self.vector.reset(seed=seed, options=options)
        flat, alive = self._flat(obs)
        return flat, self._infos(infos, alive)

    def step(self, actions: np.ndarray):
        actions = np.asarray(actions)
        if actions.shape != self.action_space.shape:
            raise ValueError(f"actions have shape {actions.shape}; expected {self.action_space.shape}")
        obs, rewards, terminated, truncated, infos = self.vector.step(actions)
        flat, alive = self._flat(obs)
        # The team reward in float64, as the env's infos carry it (the core's rewards are
        # float32). An env reset in this step (next-step autoreset) reports reward 0, as
        # SyncVectorEnv gives; one that ended and was reset at once (same step) has its
        # step's reward in final_info.
        team = np.array(infos["reward"], dtype=np.float64)
        if "final_info" in infos:
            team[infos["_final_info"]] = infos["final_info"]["reward"]
        return flat, team, terminated, truncated, self._infos(infos, alive)

    def state(self) -> np.ndarray:
        return self.vector.state()

    def close_extras(self, **kwargs: Any) -> None:
        self.vector.close()
