"""The policy interface every controller in the project follows.

A policy sees what the ParallelEnv returns and answers with actions, nothing
else::

    policy.reset(env, seed=0)          # once per episode, after env.reset()
    actions = policy.act(observations) # {agent: (5,) float32}

``reset`` receives the env; :meth:`Policy.reset` keeps only a
:class:`LeaderContext` of it (``self.env``): the *public* parameters
(``config``: r_sc, dt, S_i, ...), the agent names and, for the leader only,
the shape with a version counter that changes with every shape change
(assumption A4). The simulator's hidden state (``world``, ``network``,
``frontier``, ``coverage``) is not reachable through it: everything an AR
knows arrives in its observation.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

__all__ = ["Policy", "LeaderContext", "stack_observations", "make_actions", "run_episode"]


class LeaderContext:
    """What a controller is handed besides the observations (A4), and nothing else.

    Parameters
    ----------
    env : SwarmEnv (or a wrapper of one)

    Attributes
    ----------
    config : SwarmConfig
        The public parameters (r_sc, dt, S_i, noise, ...).
    shape : Shape
        The current user-specified shape: the leader's knowledge (A4).
    shape_version : int
        Changes with every shape change (``set_shape``, a scenario's event).
    agents, possible_agents, agent_name_mapping, n_slots
        The agent names (PettingZoo's) and slots.

    Any other attribute -- the world, the network, the frontier map, the
    coverage -- raises ``AttributeError``: it is the simulator's hidden state.
    """

    _PUBLIC = ("config", "shape", "shape_version", "agents", "possible_agents", "agent_name_mapping",
               "n_slots")

    def __init__(self, env: Any):
        object.__setattr__(self, "_env", env)

    def __getattr__(self, name: str) -> Any:
        if name in LeaderContext._PUBLIC:
            return getattr(self.__dict__["_env"], name)
        raise AttributeError(f"a controller may not read env.{name}: it sees its observations and "
                             f"the LeaderContext ({', '.join(LeaderContext._PUBLIC)}) only")

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("the LeaderContext is read-only")

    @property
    def unwrapped(self) -> LeaderContext:
        return self


class Policy:
    """Base class: a controller for all ARs of a :class:`swarm_env.SwarmEnv`."""

    name = "policy"

    def reset(self, env: Any, seed: int | None = None) -> None:
        """Start an episode on ``env`` (already reset); ``self.env`` is its :class:`LeaderContext`."""
        self.env = env if isinstance(env, LeaderContext) else LeaderContext(env)
        self.rng = np.random.default_rng(seed)

    def act(self, observations: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
        """Actions for every agent in ``observations``."""
        raise NotImplementedError


def stack_observations(observations: Mapping[str, Mapping[str, np.ndarray]]
                       ) -> tuple[list[str], dict[str, np.ndarray]]:
    """Stack per-agent observation dicts into arrays over agents.

    Uses the env's pre-stacked arrays when ``observations`` came straight from
    :class:`swarm_env.SwarmEnv` (a :class:`~swarm_env.env.StackedObservations`),
    which holds exactly the same numbers.

    Returns
    -------
    agents : list of str
        Row order of the stacked arrays.
    stacked : dict of str to (n_agents, ...) float32
    """
    stacked = getattr(observations, "stacked", None)
    if stacked is not None:
        return list(observations.agents), stacked
    agents = list(observations)
    if not agents:
        return [], {}
    keys = list(observations[agents[0]])
    return agents, {k: np.stack([observations[a][k] for a in agents]) for k in keys}


def make_actions(agents: list[str], velocity: np.ndarray, sensor: np.ndarray | float = 0.0,
                 message: float = 0.0) -> dict[str, np.ndarray]:
    """Build the action dict.

    Parameters
    ----------
    agents : list of str
    velocity : (n, 3) float
        Velocity as a fraction of S_i (norm <= 1).
    sensor : (n,) float or float
        +1 switch on, -1 switch off, 0 keep.
    message : float
        The leader's broadcast (used only for ``u_1``).
    """
    n = len(agents)
    arr = np.zeros((n, 5), dtype=np.float32)
    arr[:, :3] = velocity
    arr[:, 3] = sensor
    arr[:, 4] = message
    return dict(zip(agents, arr))


def run_episode(env: Any, policy: Policy, seed: int | None = None, max_steps: int | None = None,
                on_step: Callable[[Any], None] | None = None) -> list[dict]:
    """Run ``policy`` on ``env`` from ``reset(seed)`` until the episode ends.

    The plain loop shared by tests and quick measurements; ``evaluate.run_episode``
    adds the metric wrapper and the world events of the evaluation scenarios.

    Parameters
    ----------
    env : SwarmEnv
    policy : Policy
        Reset with the same ``seed``.
    seed : int, optional
    max_steps : int, optional
        Stop earlier than the env's own truncation.
    on_step : callable, optional
        Called with ``env`` after the reset and after every step.

    Returns
    -------
    infos : list of dict
        The team info dict after the reset and after every step.
    """
    obs, infos = env.reset(seed=seed)
    policy.reset(env, seed=seed)
    out = [next(iter(infos.values()))]
    if on_step is not None:
        on_step(env)
    limit = env.config.max_steps if max_steps is None else int(max_steps)
    for _ in range(limit):
        if not env.agents:
            break
        obs, _, _, _, infos = env.step(policy.act(obs))
        out.append(next(iter(infos.values())))
        if on_step is not None:
            on_step(env)
    return out
