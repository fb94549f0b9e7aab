"""Flat observations: each AR's ``Dict`` observation as one float32 vector.

:class:`ObsFlattener` holds the layout (which keys, in which order, how they
are scaled) and turns either one observation dict or the env's stacked arrays
(``StackedObservations.stacked``, one row per agent) into flat vectors without
per-agent Python loops. :class:`FlattenObservation` wraps a
:class:`~swarm_env.env.SwarmEnv` (or any ParallelEnv with the same Dict
observations) so that every agent observes a ``Box``.

Layout
------
The keys of :data:`OBS_KEYS` that were selected, in that order, each
flattened in C order (row-major: ``close_rel`` is ``x0 y0 z0 x1 y1 z1 ...``).
``ObsFlattener.layout`` lists ``(key, start, stop, shape)`` for every block;
``ObsFlattener.describe()`` prints it. With the default keys and the paper's
K = 16, Q = 182 the vector has 940 entries
(376 with :data:`POLICY_KEYS`).

Scaling (``scale=True``)
------------------------
Lengths are divided by ``r_sc`` so that the policy sees the same numbers at
every communication range: ``close_rel``, ``parents_rel``, ``frontier_rel``
and ``global_pos`` (a closeAR then lies within distance 2, a frontierPt at
distance 1). The leader's broadcast velocity (the first three entries of
``broadcast``) is divided by the largest S_i, so it lies in [-1, 1]. Hop
counts, ids, masks, flags and S_i are left as they are. The ``Box`` bounds are
the env's bounds scaled the same way.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo.utils.wrappers import BaseParallelWrapper

from ..schema import F32_MAX, OBS_KEYS, entry_scale

__all__ = ["OBS_KEYS", "POLICY_KEYS", "ObsFlattener", "FlattenObservation"]

# A compact subset for learned policies: ids are slot numbers (meaningless
# across episodes and swarm sizes) and ``frontier_rel`` is ``frontier_mask``
# times a fixed direction per index, so both add inputs but no information.
POLICY_KEYS: tuple[str, ...] = (
    "close_rel", "close_mask", "close_hops", "close_flags", "parents_rel", "frontier_mask",
    "self", "broadcast", "global_pos",
)


class ObsFlattener:
    """The flat layout of a per-AR ``Dict`` observation, built once.

    Parameters
    ----------
    dict_space : gymnasium.spaces.Dict
        The per-agent observation space of the env.
    r_sc : float
        Communication/sensing range, metres (the length scale); > 0.
    max_speed : float
        Largest S_i in m/s (the velocity scale of ``broadcast``); > 0.
    keys : sequence of str, optional
        Which observation keys to keep, any subset of :data:`OBS_KEYS`; they are
        always laid out in :data:`OBS_KEYS` order. Default: all keys.
    scale : bool
        Normalise lengths by ``r_sc`` and the broadcast velocity by ``max_speed``
        (see the module docstring).

    Attributes
    ----------
    keys : tuple of str
    layout : list of (str, int, int, tuple)
        ``(key, start, stop, shape)`` of each block in the flat vector.
    dim : int
        Length D of the flat vector.
    space : gymnasium.spaces.Box
        ``Box(low, high, (D,), float32)``, one object shared by every agent.
    """

    def __init__(self, dict_space: spaces.Dict, r_sc: float, max_speed: float = 1.0,
                 keys: Sequence[str] | None = None, scale: bool = True):
        if not isinstance(dict_space, spaces.Dict):
            raise TypeError(f"dict_space must be a gymnasium.spaces.Dict, got {type(dict_space).__name__}")
        if not (np.isfinite(r_sc) and r_sc > 0):
            raise ValueError(f"r_sc={r_sc!r} is invalid: allowed a finite number > 0")
        if not (np.isfinite(max_speed) and max_speed > 0):
            raise ValueError(f"max_speed={max_speed!r} is invalid: allowed a finite number > 0")
        wanted = OBS_KEYS if keys is None else tuple(keys)
        unknown = sorted(set(wanted) - set(OBS_KEYS))
        if unknown or not wanted:
            raise ValueError(f"keys={list(wanted)!r} is invalid: allowed a non-empty subset of "
                             f"{list(OBS_KEYS)}")
        missing = sorted(set(wanted) - set(dict_space.spaces))
        if missing:
            raise ValueError(f"keys {missing} are not in the observation space "
                             f"(it has {sorted(dict_space.spaces)})")
        self.keys = tuple(k for k in OBS_KEYS if k in wanted)
        self.r_sc = float(r_sc)
        self.max_speed = float(max_speed)
        self.scale = bool(scale)
        self.layout: list[tuple[str, int, int, tuple[int, ...]]] = []
        lows, highs, factors = [], [], []
        start = 0
        for key in self.keys:
            sub = dict_space[key]
            shape = tuple(sub.shape)
            size = int(np.prod(shape))
            # The schema says which entries are lengths and speeds.
            factor = (1.0 / entry_scale(key, shape, self.r_sc, self.max_speed) if self.scale
                      else np.ones(size))
            lo = np.asarray(sub.low, np.float64).reshape(-1) * factor
            hi = np.asarray(sub.high, np.float64).reshape(-1) * factor
            # Dividing float32's max by a small r_sc must not overflow to inf.
            lows.append(np.clip(lo, -F32_MAX, F32_MAX))
            highs.append(np.clip(hi, -F32_MAX, F32_MAX))
            factors.append(factor)
            self.layout.append((key, start, start + size, shape))
            start += size
        self.dim = start
        self._factor = np.concatenate(factors).astype(np.float32)
        self._unit = bool(np.all(self._factor == 1.0))
        self.space = spaces.Box(np.concatenate(lows).astype(np.float32),
                                np.concatenate(highs).astype(np.float32), dtype=np.float32)

    @classmethod
    def from_env(cls, env: Any, keys: Sequence[str] | None = None, scale: bool = True) -> ObsFlattener:
        """The flattener for a :class:`~swarm_env.env.SwarmEnv` (or a wrapper of one) or a
        :class:`~swarm_env.vector.SwarmVectorEnv` (the same layout for each AR row).

        Reads only public parameters: one AR's observation space, ``config.r_sc``
        and the largest ``config`` S_i.
        """
        base = getattr(env, "unwrapped", env)
        cfg = getattr(base, "config", None)
        space = getattr(base, "single_observation_space", None)
        if space is None and hasattr(base, "observation_space") and hasattr(base, "possible_agents"):
            space = base.observation_space(base.possible_agents[0])
        if cfg is None or space is None:
            raise TypeError(f"ObsFlattener.from_env needs a SwarmEnv (or a wrapper of one) or a "
                            f"SwarmVectorEnv, got {type(base).__name__}")
        return cls(space, cfg.r_sc, float(np.max(cfg.max_speeds())), keys=keys, scale=scale)

    def settings(self) -> dict[str, Any]:
        """The options that rebuild this layout on another env (saved with a model)."""
        return {"keys": list(self.keys), "scale": self.scale, "dim": self.dim}

    def describe(self) -> str:
        """One line per block: ``start:stop  key  shape``."""
        return "\n".join(f"{a:5d}:{b:<5d} {k:14s} {s}" for k, a, b, s in self.layout)

    # ----------------------------------------------------------- flattening
    def flatten_stacked(self, stacked: Mapping[str, np.ndarray]) -> np.ndarray:
        """Flatten observations stacked over agents.

        Parameters
        ----------
        stacked : dict of str to (m, ...) float32
            One array per observation key, row ``k`` for agent ``k`` (e.g.
            ``StackedObservations.stacked``).

        Returns
        -------
        flat : (m, D) float32
        """
        first = stacked[self.keys[0]]
        m = len(first)
        out = np.empty((m, self.dim), np.float32)
        for key, a, b, _ in self.layout:
            out[:, a:b] = np.asarray(stacked[key], np.float32).reshape(m, b - a)
        if self.scale and not self._unit:
            out *= self._factor
        return out

    def flatten_batch(self, obs: Any) -> tuple[np.ndarray, np.ndarray]:
        """Flatten a vector env's observations, every AR row in this layout.

        Parameters
        ----------
        obs : ObsBatch
            What :class:`~swarm_env.vector.SwarmVectorEnv` returns (or its
            ``infos["final_obs"]``): every key (b, n_slots, ...).

        Returns
        -------
        flat : (b, n_slots, D) float32
            Row ``[k, i]`` is slot ``i`` of swarm ``k`` (zeros where the slot holds no
            alive AR), as :class:`FlattenObservation` would give that agent.
        alive : (b, n_slots) bool
        """
        alive = np.array(obs.alive)
        b, p = alive.shape
        stacked = {k: obs[k].reshape((b * p,) + obs[k].shape[2:]) for k in self.keys}
        return self.flatten_stacked(stacked).reshape(b, p, self.dim), alive

    def flatten(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """Flatten one agent's observation dict; returns (D,) float32."""
        return self.flatten_stacked({k: np.asarray(obs[k])[None] for k in self.keys})[0]

    def flatten_slots(self, obs: Mapping[str, Any], slot_of: Mapping[str, int], n_slots: int
                      ) -> tuple[np.ndarray, np.ndarray]:
        """Flat observations of the alive agents scattered into fixed AR slots.

        Parameters
        ----------
        obs : dict of str to observation dict
            What the env returned; a ``StackedObservations`` is flattened in one
            operation from its ``.stacked`` arrays.
        slot_of : dict of str to int
            Agent name to slot index (``env.agent_name_mapping``).
        n_slots : int

        Returns
        -------
        flat : (n_slots, D) float32
            Row ``i`` is slot ``i``; zero for slots without an alive agent.
        present : (n_slots,) bool
            Slots whose agent is in ``obs.agents`` (alive), or in ``obs`` when it
            is a plain dict.
        """
        flat = np.zeros((n_slots, self.dim), np.float32)
        present = np.zeros(n_slots, bool)
        stacked = getattr(obs, "stacked", None)
        if stacked is not None:
            slots = np.asarray(obs.slots, np.intp)
            if len(slots):
                flat[slots] = self.flatten_stacked(stacked)
                present[slots] = True
            return flat, present
        for name, o in obs.items():
            i = slot_of[name]
            flat[i] = self.flatten(o)
            present[i] = True
        return flat, present

    def unflatten(self, flat: np.ndarray) -> dict[str, np.ndarray]:
        """Inverse of :meth:`flatten` for one (D,) vector (scaling undone)."""
        flat = np.asarray(flat, np.float32)
        if flat.shape != (self.dim,):
            raise ValueError(f"flat has shape {flat.shape}; expected ({self.dim},)")
        raw = flat / self._factor
        return {k: raw[a:b].reshape(s) for k, a, b, s in self.layout}


class FlattenObservation(BaseParallelWrapper):
    """ParallelEnv wrapper: every agent observes one flat float32 ``Box``.

    Parameters
    ----------
    env : SwarmEnv
        The env to wrap (its observations are ``Dict`` spaces).
    keys : sequence of str, optional
        Observation keys to keep (default: all of :data:`OBS_KEYS`).
    scale : bool
        Normalise lengths by ``r_sc`` (see the module docstring). Default True.

    Notes
    -----
    ``observation_space(agent)`` returns the same ``Box`` object for every agent
    and every call. Rewards, terminations, truncations and infos pass through,
    and so do the centralised ``state()`` and ``state_space`` (already flat;
    see ``SwarmEnv``). The env's stacked observations are flattened in one
    array operation.
    """

    def __init__(self, env: Any, keys: Sequence[str] | None = None, scale: bool = True):
        super().__init__(env)
        self.flattener = ObsFlattener.from_env(env, keys=keys, scale=scale)
        self._space = self.flattener.space
        # Copied so that attribute lookups of the API test do not depend on
        # forwarding through __getattr__.
        self.possible_agents = list(env.possible_agents)
        self.metadata = dict(env.metadata)

    @property
    def agents(self) -> list[str]:
        return self.env.agents

    @property
    def state_space(self) -> spaces.Box:
        # Explicit rather than through __getattr__, as possible_agents above;
        # BaseParallelWrapper forwards state() itself.
        return self.env.state_space

    def observation_space(self, agent: str) -> spaces.Box:
        if agent not in self.env.unwrapped.agent_name_mapping:
            raise ValueError(f"unknown agent {agent!r}")
        return self._space

    def _flat(self, obs: Mapping[str, Any]) -> dict[str, np.ndarray]:
        stacked = getattr(obs, "stacked", None)
        out: dict[str, np.ndarray] = {}
        if stacked is not None and len(obs.agents):
            out = dict(zip(obs.agents, self.flattener.flatten_stacked(stacked)))
        for name, o in obs.items():
            # Agents that left this step (and observations without .stacked).
            if name not in out:
                out[name] = self.flattener.flatten(o)
        return out

    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, infos = self.env.reset(seed=seed, options=options)
        return self._flat(obs), infos

    def step(self, actions: Mapping[str, Any]):
        obs, rewards, terminations, truncations, infos = self.env.step(actions)
        return self._flat(obs), rewards, terminations, truncations, infos
