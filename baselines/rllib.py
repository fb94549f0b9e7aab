"""PPO on RLlib (new API stack): one RLModule shared by every AR, from its flattened observation.

``train.py --backend rllib`` builds the algorithm with :func:`ppo_config` and
writes an RLlib checkpoint; :class:`RLlibPolicy` (``evaluate.py --policy rllib
--model DIR``) acts from that checkpoint's shared module.

Facts a new RLlib user meets here:

* RLlib has no default encoder for the env's ``Dict`` observation space, so
  the env is wrapped in :class:`swarm_env.wrappers.FlattenObservation` (one flat
  ``Box`` per AR) before PettingZoo's ``ParallelPettingZooEnv`` adapter.
* Each AR gets the env's team reward, and RLlib's ``episode_return_mean`` is
  the sum over the agents: N times the team return (the SB3 curve shows the
  team return itself).
* Ray 2.60's ``ray[rllib]`` extra pins ``gymnasium==1.2.2``; RLlib runs here
  with gymnasium 1.4 when its other dependencies are installed by name (the
  ``rllib`` extra of this package), never through that extra.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.callbacks.callbacks import RLlibCallback
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

from .ppo import PPOPolicy

__all__ = ["MODULE_ID", "SETTINGS_FILE", "SwarmRLlibEnv", "SwarmMetrics", "ppo_config", "module_path",
           "RLlibPolicy"]

# The one policy (RLModule) every AR is mapped to.
MODULE_ID = "shared"
# Written beside the checkpoint: the observation layout the module was trained on.
SETTINGS_FILE = "swarm_obs_settings.json"


class SwarmRLlibEnv(ParallelPettingZooEnv):
    """The swarm env as an RLlib ``MultiAgentEnv``: every AR observes one flat ``Box``.

    Parameters
    ----------
    config : mapping, optional
        RLlib's ``env_config``: ``scenario`` (a registered name or
        ``module:Class``; default ``curriculum``) and ``keys`` (the observation
        keys :class:`~swarm_env.wrappers.FlattenObservation` keeps; default all).
    """

    def __init__(self, config: Mapping[str, Any] | None = None):
        import swarm_env
        from swarm_env.wrappers import FlattenObservation

        config = dict(config or {})
        env = swarm_env.parallel_env(scenario=config.get("scenario", "curriculum"))
        super().__init__(FlattenObservation(env, keys=config.get("keys")))


def _team_info(episode: Any) -> Mapping[str, Any] | None:
    """The team info of the episode's last step (every AR carries the same one)."""
    infos = episode.get_infos(-1)
    return next((i for i in infos.values() if i), None) if infos else None


class SwarmMetrics(RLlibCallback):
    """Logs each finished episode's final coverage, whether it stayed connected, and the ARs alive.

    Reported under ``env_runners`` as ``swarm/coverage``, ``swarm/connected_all``
    and ``swarm/n_alive`` (means over the iteration's episodes).
    """

    def on_episode_step(self, *, episode: Any, **kwargs: Any) -> None:
        info = _team_info(episode)
        if info is not None and not info.get("connected", True):
            episode.custom_data["disconnected"] = True

    def on_episode_end(self, *, episode: Any, metrics_logger: Any = None, **kwargs: Any) -> None:
        info = _team_info(episode)
        if info is None or metrics_logger is None:
            return
        metrics_logger.log_value("swarm/coverage", float(info["coverage"]), reduce="mean")
        metrics_logger.log_value("swarm/connected_all",
                                 float(not episode.custom_data.get("disconnected", False)), reduce="mean")
        metrics_logger.log_value("swarm/n_alive", float(info["n_alive"]), reduce="mean")


def ppo_config(scenario: str, keys: Sequence[str], *, num_env_runners: int = 0,
               train_batch_size: int = 2048, minibatch_size: int = 512, num_epochs: int = 5,
               lr: float = 3e-4, gamma: float = 0.98, lambda_: float = 0.95, entropy_coeff: float = 0.0,
               hiddens: Sequence[int] = (128, 128), seed: int = 0) -> PPOConfig:
    """The RLlib PPO config: new API stack, one module (:data:`MODULE_ID`) for every AR.

    Steps are counted in agent-steps (one per AR per env step), as SB3's
    timesteps in ``train.py``: ``train_batch_size`` and ``minibatch_size`` are
    agent-steps.

    Parameters
    ----------
    scenario : str
        Registered scenario name or ``module:Class``.
    keys : sequence of str
        Observation keys kept by the flattening.
    num_env_runners : int
        Remote env runners (Ray actors, one CPU each); 0 samples in the driver.
    train_batch_size, minibatch_size, num_epochs, lr, gamma, lambda_, entropy_coeff
        PPO's settings.
    hiddens : sequence of int
        Hidden layer sizes of the policy and value networks (tanh).
    seed : int
        Seeds the module, the env runners and their envs.
    """
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    return (
        PPOConfig()
        .environment(SwarmRLlibEnv, env_config={"scenario": scenario, "keys": list(keys)})
        .framework("torch")
        .env_runners(num_env_runners=num_env_runners, rollout_fragment_length="auto")
        .multi_agent(policies={MODULE_ID}, policy_mapping_fn=_to_shared_module,
                     count_steps_by="agent_steps")
        .training(train_batch_size_per_learner=train_batch_size, minibatch_size=minibatch_size,
                  num_epochs=num_epochs, lr=lr, gamma=gamma, lambda_=lambda_, entropy_coeff=entropy_coeff)
        .rl_module(model_config=DefaultModelConfig(fcnet_hiddens=list(hiddens), fcnet_activation="tanh"))
        .callbacks(SwarmMetrics)
        .debugging(seed=seed)
    )


def _to_shared_module(agent_id: Any, episode: Any = None, **kwargs: Any) -> str:
    return MODULE_ID


def module_path(checkpoint: str | os.PathLike) -> Path:
    """The shared RLModule's folder inside an algorithm checkpoint (``Algorithm.save_to_path``)."""
    return Path(checkpoint) / "learner_group" / "learner" / "rl_module" / MODULE_ID


class RLlibPolicy(PPOPolicy):
    """Every AR acts from its own flat observation through the shared RLModule of an RLlib checkpoint.

    Parameters
    ----------
    model : str or path
        The checkpoint folder ``train.py --backend rllib`` wrote (``OUT/checkpoint``),
        or ``OUT`` itself.
    deterministic : bool
        Act with the mean of the module's Gaussian (default); otherwise sample,
        with the policy's own seeded generator.
    """

    name = "rllib"

    def __init__(self, model: Any = None, deterministic: bool = True):
        import torch  # noqa: F401  (RLModule.from_checkpoint needs it; fail here, not mid-episode)
        from ray.rllib.core.rl_module.rl_module import RLModule

        if model is None:
            raise ValueError("model is required: the checkpoint folder written by train.py --backend "
                             "rllib (evaluate.py --policy rllib --model OUT/checkpoint)")
        path = Path(model)
        if not module_path(path).is_dir() and module_path(path / "checkpoint").is_dir():
            path = path / "checkpoint"
        if not module_path(path).is_dir():
            raise ValueError(f"model={os.fspath(model)!r} is invalid: no RLlib checkpoint with a "
                             f"{MODULE_ID!r} module (written by train.py --backend rllib)")
        try:
            self.module = RLModule.from_checkpoint(module_path(path))
        except Exception as exc:  # RLlib raises many types for a bad checkpoint
            raise ValueError(f"model={os.fspath(model)!r} could not be loaded as an RLlib module: "
                             f"{exc}") from exc
        self.module.eval()
        settings_file = path / SETTINGS_FILE
        settings = json.loads(settings_file.read_text()) if settings_file.is_file() else {}
        from swarm_env.wrappers.flatten import POLICY_KEYS

        self.keys = tuple(settings.get("keys", POLICY_KEYS))
        self.scale = bool(settings.get("scale", True))
        self.deterministic = bool(deterministic)
        self.dim = int(self.module.observation_space.shape[0])
        self.flattener = None

    def actions(self, flat: np.ndarray) -> np.ndarray:
        """Actions for a batch of flat observations ((m, D) float32 -> (m, 5), clipped to [-1, 1]).

        The module's action-distribution inputs are a diagonal Gaussian's
        (mean, log std). RLlib's default action normalisation maps [-1, 1] onto
        the action space, which is [-1, 1] here: the identity.
        """
        import torch
        from ray.rllib.core.columns import Columns

        with torch.no_grad():
            out = self.module.forward_inference({Columns.OBS: torch.as_tensor(flat)})
        logits = out[Columns.ACTION_DIST_INPUTS].cpu().numpy()
        half = logits.shape[1] // 2
        act = logits[:, :half]
        if not self.deterministic:
            act = act + np.exp(logits[:, half:]) * self.rng.standard_normal(act.shape)
        return np.clip(act, -1.0, 1.0).astype(np.float32)
