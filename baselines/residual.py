"""A learned correction on top of a hand-written controller (residual policy learning).

Silver et al. (2018, "Residual Policy Learning") and Johannink et al. (2019,
"Residual Reinforcement Learning for Robot Control") start RL from a working
controller: the action is the base controller's plus what the network adds,

    a_i = clip(base(o_i) + f_theta(o_i), -1, 1)

per AR, from that AR's own observation only (the base controller is itself
decentralised: ``lloyd`` reads the AR's closeARs, parents and shape). With
the network's output near zero at the start (SB3 initialises the action head
with gain 0.01), training begins at the base controller's behaviour instead of
at random motion, and PPO only has to learn the correction.

``train.py --residual lloyd`` trains such a model (the vector env adds the base
actions, :class:`~swarm_env.baselines.vec_env.SwarmVecEnv`); ``model.zip``
records the base controller's name, and :class:`ResidualPPOPolicy` (registered
as ``ppo-residual``) acts with both.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from swarm_env.actions import ActionDict

from ..policies.base import Policy
from .ppo import PPOPolicy

__all__ = ["ResidualPPOPolicy", "RESIDUAL_ATTR", "combine"]

RESIDUAL_ATTR = "swarm_residual_base"


def combine(base: np.ndarray, correction: np.ndarray) -> np.ndarray:
    """(m, 5) float32: ``clip(base + correction, -1, 1)``, the residual policy's actions."""
    return np.clip(np.asarray(base, np.float32) + np.asarray(correction, np.float32), -1.0, 1.0)


class ResidualPPOPolicy(Policy):
    """A base controller plus a PPO model's correction (:mod:`baselines.residual`).

    Parameters
    ----------
    model : str or path or PPO, optional
        A ``model.zip`` written by ``train.py --residual NAME`` or the name of a shipped
        model; default: the shipped ``paper-residual-lloyd`` (:attr:`DEFAULT_MODEL`).
    base : str, optional
        The base controller (a registered name or ``module:Class``); default: the
        one recorded in the model.
    deterministic, device
        As for :class:`~swarm_env.baselines.ppo.PPOPolicy`.
    """

    name = "ppo-residual"
    DEFAULT_MODEL = "paper-residual-lloyd"

    def __init__(self, model: Any = None, base: str | None = None, deterministic: bool = True,
                 device: str = "cpu"):
        from swarm_env.registry import make_policy

        if model is None:
            model = self.DEFAULT_MODEL  # the shipped model (swarm_env.models)
        self.learned = PPOPolicy(model, deterministic=deterministic, device=device)
        recorded = getattr(self.learned.model, RESIDUAL_ATTR, None)
        if base is None:
            base = recorded
        if base is None:
            raise ValueError("base is required: this model records no base controller (train it "
                             "with train.py --residual NAME, or pass base=NAME)")
        self.base_name = str(base)
        self.base = make_policy(self.base_name)

    def reset(self, env: Any, seed: int | None = None) -> None:
        super().reset(env, seed)
        self.base.reset(env, seed)
        self.learned.reset(env, seed)

    def act(self, observations: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
        base = self.base.act(observations)
        correction = self.learned.act(observations)
        b = base.stacked() if type(base) is ActionDict else None
        c = correction.stacked() if type(correction) is ActionDict else None
        if b is not None and c is not None and list(base) == list(correction):
            return ActionDict(list(base), combine(b, c))
        names = [a for a in correction if a in base]
        if not names:
            return ActionDict([], np.zeros((0, 5), np.float32))
        b = np.stack([np.asarray(base[a], np.float32) for a in names])
        c = np.stack([correction[a] for a in names])
        return ActionDict(names, combine(b, c))
