"""Controllers on the env's step API, and a registry of them by name."""

from __future__ import annotations

import importlib
from typing import Any

from .base import (
    LeaderContext,
    Policy,
    SwarmRows,
    VectorPolicy,
    make_actions,
    run_episode,
    stack_observations,
)

__all__ = ["Policy", "LeaderContext", "VectorPolicy", "SwarmRows", "make_actions", "run_episode",
           "stack_observations", "POLICIES", "make_policy", "policy_names"]

# name -> "module:Class"; imported lazily so optional extras (torch) stay optional.
POLICIES: dict[str, str] = {
    "paper": "policies.paper:PaperPolicy",
    "random": "baselines.random_policy:RandomPolicy",
    "gas": "baselines.gas:GasPolicy",
    "lloyd": "baselines.lloyd:LloydPolicy",
    "concurrent": "baselines.concurrent:ConcurrentPolicy",
    "ppo": "baselines.ppo:PPOPolicy",
    "rllib": "baselines.rllib:RLlibPolicy",
}


def policy_names() -> list[str]:
    return list(POLICIES)


def make_policy(name: str, **kwargs: Any) -> Policy:
    """Instantiate a registered policy; ``ValueError`` for an unknown name."""
    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r}; allowed: {policy_names()}")
    module, cls = POLICIES[name].split(":")
    return getattr(importlib.import_module(module), cls)(**kwargs)
