"""Controllers on the env's step API; the registry of them by name is :mod:`swarm_env.registry`."""

from __future__ import annotations

if __name__ != "swarm_env.policies":  # e.g. `import policies` with the repository root on sys.path
    raise ImportError(f"import swarm_env.policies, not {__name__}: the repository's policies/ folder is "
                      "the package swarm_env.policies (one copy of its classes)")

from swarm_env.registry import POLICIES, make_policy, policy_class, policy_names, register_policy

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
           "stack_observations", "POLICIES", "make_policy", "policy_class", "policy_names",
           "register_policy"]

# Lazily imported (``module:Class``); swarm_env.baselines registers its own controllers.
register_policy("paper", f"{__name__}.paper:PaperPolicy")
