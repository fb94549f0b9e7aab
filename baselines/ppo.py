"""A PPO policy trained with stable-baselines3 (``train.py``), shared by every AR.

Each AR acts from its own flat observation (parameter sharing, see
:mod:`baselines.vec_env`), so one model drives swarms of any size as long as
the per-AR observation layout matches the one it was trained on (same
``k_close`` and ``sense_grid``; lengths are normalised by r_sc, so r_sc may
differ).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from swarm_env.actions import ActionDict
from swarm_env.wrappers.flatten import POLICY_KEYS, ObsFlattener

from ..policies.base import Policy, stack_observations

__all__ = ["PPOPolicy", "load_ppo", "OBS_SETTINGS_ATTR"]

# The attribute train.py sets on the model before saving; SB3 stores it in
# the zip and restores it on load.
OBS_SETTINGS_ATTR = "swarm_obs_settings"


def load_ppo(path: str | os.PathLike, device: str = "cpu", env: Any = None, **settings: Any) -> Any:
    """Load an SB3 PPO model; ``ValueError`` with the path if that fails.

    ``path`` is a file, or the name of a shipped model (:mod:`swarm_env.models`).

    ``env`` (a VecEnv) attaches the model to it; its number of sub-envs may
    differ from the one the model was trained with (rollout buffers are rebuilt).
    ``settings`` (e.g. ``learning_rate``, ``n_steps``) replace the saved ones
    before SB3 rebuilds its schedules and buffers.
    """
    from stable_baselines3 import PPO

    path = os.fspath(path)
    if not os.path.isfile(path):
        from swarm_env.models import model_names, model_path

        if path not in model_names():
            raise ValueError(f"model={path!r} is invalid: no such file (a model.zip written by train.py, "
                             f"or a shipped model: {', '.join(model_names())})")
        path = os.fspath(model_path(path))
    try:
        return PPO.load(path, env=env, device=device, **settings)
    except Exception as exc:  # SB3 raises many types for a bad zip
        raise ValueError(f"model={path!r} could not be loaded as an SB3 PPO model: {exc}") from exc


class PPOPolicy(Policy):
    """Every AR acts from its own flat observation through one SB3 PPO model.

    Parameters
    ----------
    model : str or path or PPO, optional
        A ``model.zip`` written by ``train.py``, the name of a shipped model
        (:mod:`swarm_env.models`), or an already loaded model; default: the shipped
        ``paper-sphere-bc`` (:attr:`DEFAULT_MODEL`).
    deterministic : bool
        Act with the mean of the policy's Gaussian (default). Otherwise sample,
        with the noise drawn from the policy's own seeded generator.
    device : str
        Torch device for inference.
    """

    name = "ppo"
    DEFAULT_MODEL = "paper-sphere-bc"

    def __init__(self, model: Any = None, deterministic: bool = True, device: str = "cpu"):
        if model is None:
            model = self.DEFAULT_MODEL
        self.model = load_ppo(model, device) if isinstance(model, (str, os.PathLike)) else model
        settings = getattr(self.model, OBS_SETTINGS_ATTR, None) or {
            "keys": list(POLICY_KEYS), "scale": True}
        self.keys = tuple(settings["keys"])
        self.scale = bool(settings["scale"])
        self.deterministic = bool(deterministic)
        self.dim = int(self.model.observation_space.shape[0])
        self.flattener: ObsFlattener | None = None

    def reset(self, env: Any, seed: int | None = None) -> None:
        super().reset(env, seed)
        self.flattener = ObsFlattener.from_env(env, keys=self.keys, scale=self.scale)
        if self.flattener.dim != self.dim:
            cfg = env.unwrapped.config
            raise ValueError(
                f"the model expects {self.dim} observation entries but this env gives "
                f"{self.flattener.dim} (k_close={cfg.k_close}, sense_grid={cfg.sense_grid}): train "
                "with the same k_close and sense_grid")

    def act(self, observations: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
        if self.flattener is None:
            raise RuntimeError("act() called before reset(env)")
        agents, stacked = stack_observations(observations)
        if not agents:
            return {}
        if getattr(observations, "stacked", None) is None:
            # A plain dict may still hold agents that left this step.
            alive = set(self.env.agents)
            keep = [k for k, a in enumerate(agents) if a in alive]
            agents = [agents[k] for k in keep]
            stacked = {key: v[keep] for key, v in stacked.items()}
        flat = self.flattener.flatten_stacked(stacked)
        return ActionDict(agents, self.actions(flat))

    def actions(self, flat: np.ndarray) -> np.ndarray:
        """Actions for a batch of flat observations.

        Parameters
        ----------
        flat : (m, D) float32

        Returns
        -------
        actions : (m, 5) float32, clipped to [-1, 1]
        """
        import torch

        policy = self.model.policy
        with torch.no_grad():
            dist = policy.get_distribution(torch.as_tensor(flat, device=policy.device))
            mean = dist.distribution.mean.cpu().numpy()
            if not self.deterministic:
                std = dist.distribution.stddev.cpu().numpy()
                mean = mean + std * self.rng.standard_normal(mean.shape)
        return np.clip(mean, -1.0, 1.0).astype(np.float32)
