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

from swarm_env.actions import ActionDict
from swarm_env.engine.view import find_view

__all__ = ["Policy", "LeaderContext", "VectorPolicy", "SwarmRows", "stack_observations", "make_actions",
           "run_episode"]


class LeaderContext:
    """What a controller is handed besides the observations (A4), and nothing else.

    Parameters
    ----------
    env : SwarmEnv (or a wrapper of one), or SwarmView
        The swarm to control: an env, or one swarm of a vector env (``venv.view(k)``).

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
        # (Any other object stands for itself: a test double exposing the public names.)
        object.__setattr__(self, "_env", find_view(env) or env)

    def __getattr__(self, name: str) -> Any:
        env = self.__dict__.get("_env")
        if name.startswith("__") or env is None:  # (copy and pickle probe for dunders)
            raise AttributeError(name)
        if name in LeaderContext._PUBLIC:
            return getattr(env, name)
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
                 message: float = 0.0) -> ActionDict:
    """Build the action dict (an :class:`~swarm_env.actions.ActionDict`: its values are the rows
    of one (n, 5) float32 array, which the env and :class:`VectorPolicy` read directly).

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
    return ActionDict(agents, arr)


def run_episode(env: Any, policy: Policy, seed: int | None = None, max_steps: int | None = None,
                on_step: Callable[[Any], None] | None = None, observations: Any = None,
                stop: Callable[[dict], bool] | None = None) -> list[dict]:
    """Run ``policy`` on ``env`` until the episode ends: the project's one episode loop.

    ``evaluate.py`` runs it on the metric wrapper, ``baselines._common.rollout``
    and the tests on a bare env.

    Parameters
    ----------
    env : SwarmEnv, or a wrapper of one
    policy : Policy
        Reset with the same ``seed``.
    seed : int, optional
    max_steps : int, optional
        Stop earlier than the env's own truncation.
    on_step : callable, optional
        Called with ``env`` after the reset and after every step.
    observations : optional
        The observations of an env *and* policy the caller reset already (then
        neither is reset here, and ``seed`` is not used).
    stop : callable, optional
        Called with each step's team info (after ``on_step``); True ends the loop
        there (the evaluation's end rule, :class:`swarm_env.evaluate.outcomes.EndRule`).

    Returns
    -------
    infos : list of dict
        The team info dict after the reset and after every step.
    """
    if observations is None:
        obs, infos = env.reset(seed=seed)
        policy.reset(env, seed=seed)
        out = [next(iter(infos.values()))]
    else:
        obs, out = observations, []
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
        if stop is not None and stop(out[-1]):
            break
    return out


class SwarmRows(Mapping):
    """One swarm's observations taken from a vector env's ``ObsBatch``, as the ParallelEnv hands them.

    A mapping ``{agent: {key: array}}`` over the swarm's alive ARs (each dict
    built when first read), with the stacked form ``stacked`` (each key
    (m, ...), rows in slot order), ``agents`` and ``slots``, as
    :class:`~swarm_env.env.StackedObservations` has them: a policy written for
    the ParallelEnv reads it unchanged.
    """

    def __init__(self, batch: Mapping[str, np.ndarray], alive: np.ndarray, k: int,
                 names: list[str]):
        self.slots = np.flatnonzero(alive[k])
        self.agents = [names[i] for i in self.slots]
        rows = self.slots
        self.stacked = _Rows(batch, k, rows)
        self._index = {a: r for r, a in enumerate(self.agents)}

    def __getitem__(self, agent: str) -> dict[str, np.ndarray]:
        r = self._index[agent]
        return {key: self.stacked[key][r] for key in self.stacked}

    def __iter__(self):
        return iter(self.agents)

    def __len__(self) -> int:
        return len(self.agents)


class _Rows(Mapping):
    """``batch[key][k, rows]`` per key, each gathered when first read."""

    def __init__(self, batch: Mapping[str, np.ndarray], k: int, rows: np.ndarray):
        self._batch, self._k, self._rows = batch, k, rows
        self._cache: dict[str, np.ndarray] = {}

    def __getitem__(self, key: str) -> np.ndarray:
        arr = self._cache.get(key)
        if arr is None:
            arr = self._cache[key] = self._batch[key][self._k][self._rows]
            arr.setflags(write=False)
        return arr

    def __iter__(self):
        return iter(self._batch)

    def __len__(self) -> int:
        return len(self._batch)


class VectorPolicy:
    """One :class:`Policy` per swarm of a :class:`~swarm_env.vector.SwarmVectorEnv`.

    Each policy acts on its swarm's rows of the batched observations
    (:class:`SwarmRows`) and is handed that swarm's :class:`LeaderContext`,
    exactly as on a ParallelEnv; the actions come back as one (B, n_slots, 5)
    float32 array (zero rows for empty slots).

    Parameters
    ----------
    factory : callable
        Returns a fresh Policy (called once per swarm).
    """

    def __init__(self, factory: Callable[[], Policy]):
        self.factory = factory
        self.policies: list[Policy] = []

    def reset(self, venv: Any, seed: int | None = None) -> None:
        """Start every swarm's policy; swarm k is seeded ``seed + k`` (as ``venv.reset(seed)``).

        A policy restarted by an autoreset takes its seed from a generator
        seeded with ``seed``, so a seeded run repeats exactly.
        """
        self.venv = venv
        self.policies = [self.factory() for _ in range(venv.num_envs)]
        for k, pol in enumerate(self.policies):
            pol.reset(venv.view(k), seed=None if seed is None else seed + k)
        self._seeds = np.random.default_rng(None if seed is None else [seed, 0x5EED])
        # Just reset: the first act's infos (step 0) must not restart them again.
        self._fresh = np.ones(venv.num_envs, bool)

    def act(self, obs: Any, infos: Mapping[str, np.ndarray] | None = None) -> np.ndarray:
        """(B, n_slots, 5) float32 actions for the batched observations ``obs``.

        With the step's ``infos``, the policy of a swarm that the vector env
        reset at this step (``infos["step"] == 0``: autoreset) starts afresh.
        """
        venv = self.venv
        out = np.zeros((venv.num_envs, venv.n_slots, 5), np.float32)
        names = venv.possible_agents
        for k, pol in enumerate(self.policies):
            if infos is not None and infos["step"][k] == 0 and not self._fresh[k]:
                pol.reset(venv.view(k), seed=int(self._seeds.integers(2**63)))
            self._fresh[k] = False
            rows = SwarmRows(obs, obs.alive, k, names)
            if not rows.agents:
                continue
            actions = pol.act(rows)
            stacked = actions.stacked() if type(actions) is ActionDict else None
            if stacked is not None and list(actions) == rows.agents:
                out[k, rows.slots] = stacked  # (the usual case: no re-stacking of the rows)
            elif actions:
                slots = np.fromiter((venv.agent_name_mapping[a] for a in actions), np.intp,
                                    len(actions))
                out[k, slots] = np.asarray(list(actions.values()), np.float32)
        return out
