"""swarm-env: the 3D robot-swarm formation problem of Kim (2022) as a PettingZoo env.

``parallel_env(**config)`` builds the :class:`~swarm_env.env.SwarmEnv`
ParallelEnv; ``env(**config)`` the AEC version through PettingZoo's conversion;
``vector_env(num_envs=B, **config)`` B swarms stepped as arrays
(:class:`~swarm_env.vector.SwarmVectorEnv`).
"""

from __future__ import annotations

import os
from typing import Any

from . import _checkout
from .config import SwarmConfig
from .geometry import Box, MeshShape, Shape, Sphere, Union, sense_sphere_directions
from .scenario import SCENARIOS, Event, Scenario, get_scenario, register_scenario, scenario_names
from .vector import SwarmVectorEnv

# In a source checkout, swarm_env.policies / .baselines are the root folders of that checkout.
_checkout.install(os.path.dirname(__file__))

__version__ = "0.1.0"

__all__ = [
    "parallel_env",
    "env",
    "vector_env",
    "SwarmVectorEnv",
    "wrappers",
    "SwarmEnv",
    "SwarmConfig",
    "SCENARIOS",
    "Scenario",
    "Event",
    "register_scenario",
    "get_scenario",
    "scenario_names",
    "Shape",
    "Sphere",
    "Box",
    "Union",
    "MeshShape",
    "sense_sphere_directions",
]


def parallel_env(**config: Any) -> SwarmEnv:
    """The swarm formation ParallelEnv; see :class:`SwarmEnv` for the keys."""
    from .env import SwarmEnv

    return SwarmEnv(**config)


def vector_env(num_envs: int = 1, autoreset_mode: str = "next_step", num_threads: int | None = None,
               **config: Any) -> SwarmVectorEnv:
    """``num_envs`` swarms stepped as arrays over (envs, AR slots); see :class:`SwarmVectorEnv`."""
    return SwarmVectorEnv(num_envs=num_envs, autoreset_mode=autoreset_mode, num_threads=num_threads,
                          **config)


# Import the submodule before defining ``env``: importing ``swarm_env.env`` for the
# first time binds the package attribute ``env`` to the module, which would
# otherwise shadow the AEC constructor below as soon as parallel_env() ran.
from .env import SwarmEnv  # noqa: E402


def env(**config: Any):
    """The AEC version of :func:`parallel_env` (PettingZoo's parallel_to_aec)."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(parallel_env(**config))


# ``swarm_env.wrappers.X`` after a plain ``import swarm_env``, as users of Gymnasium expect.
from . import wrappers  # noqa: E402


def _register_gymnasium_ids() -> None:
    """Gymnasium ids of the single-agent view (one controller over every AR slot,
    :class:`~swarm_env.wrappers.CentralisedSwarmEnv`): ``swarm_env/Centralised-v0`` takes any
    config keys; ``swarm_env/<preset>-v<version>`` (``swarm_env/paper-sphere-v1``) is a preset,
    each with ``max_episode_steps`` its ``max_steps``."""
    import gymnasium

    from .scenario import PRESET_VERSIONS

    entry = "swarm_env.wrappers.single_agent:CentralisedSwarmEnv"
    ids = {"swarm_env/Centralised-v0": ({}, SwarmConfig().max_steps)}
    for name, version in PRESET_VERSIONS.items():
        steps = get_scenario(name).config.get("max_steps", SwarmConfig().max_steps)
        ids[f"swarm_env/{name}-v{version}"] = ({"scenario": f"{name}-v{version}"}, steps)
    for env_id, (kwargs, steps) in ids.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry, kwargs=kwargs, max_episode_steps=steps)


_register_gymnasium_ids()
