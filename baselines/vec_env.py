"""Parameter sharing: the swarm ParallelEnv as a stable-baselines3 ``VecEnv``.

One SB3 policy acts for every AR from that AR's own flat observation. Each AR
*slot* of each env copy is one sub-env of the vector, so ``num_envs =
n_copies * n_slots`` and a policy network sees exactly what one AR sees.

Why not SuperSuit's ``pettingzoo_env_to_vec_env_v1``: it needs a fixed agent
set (its ``black_death`` wrapper) and a flat ``Box`` per agent, and its
``flatten_v0`` fails on this env's ``Dict`` observations (``'Dict' object has no
attribute 'low'``, SuperSuit 3.11). This adapter is small, in-process (the
machine has two cores) and handles the changing agent set of Section 5.

Slot semantics
--------------
* An alive AR's sub-env observes :class:`~swarm_env.wrappers.flatten.ObsFlattener`
  output and receives the team reward.
* A destroyed AR's slot keeps its place in the vector: the step it dies it
  reports ``done=True`` with its last observation (zeros, as the env gives
  departed agents) in ``infos[i]["terminal_observation"]``; afterwards it
  observes zeros, gets reward 0 and ``done=False`` until the episode ends.
  Its actions are ignored. A reserve slot that joins (``add_agents``) reports
  ``done=True`` the step it appears, so no value is bootstrapped across the
  boundary between "absent" and "present".
* When the swarm episode ends (terminated or truncated) every slot of that
  copy reports ``done=True``, ``terminal_observation`` and
  ``TimeLimit.truncated`` (true only for a time-limit end of an AR alive at the
  end), exactly as SB3's ``DummyVecEnv`` does; the copy is reset at once and
  the returned observations are the first of the next episode.
* ``reward="team"`` gives every AR the env's team reward. ``reward="difference"``
  replaces its coverage term by the AR's *difference reward* (Wolpert &
  Tumer): the change in the fraction of the shape that only this AR covers,
  ``G(z) - G(z without i)``, times ``reward_coverage``; the disconnection and
  time terms stay team terms. It is computed from the simulator's coverage
  sample (training signal only: the policy never sees it) and gives each AR
  credit for its own deployment instead of the noise of seven others.
* ``infos[i]`` of each copy's leader slot (``u_1``, which cannot fail) carries
  ``"team"``, the env's team info dict, every step, and at episode end
  ``"episode"`` = ``{"r": team return, "l": steps, "t": wall seconds,
  "coverage", "connected_all", "n_alive"}``; SB3 logs ``r`` and ``l`` as
  ``rollout/ep_rew_mean`` and ``ep_len_mean``, one entry per swarm episode.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from swarm_env.wrappers.flatten import POLICY_KEYS, ObsFlattener

__all__ = ["SwarmVecEnv", "REWARDS", "make_vec_env"]

REWARDS = ("team", "difference")


class SwarmVecEnv(VecEnv):
    """SB3 ``VecEnv`` with one sub-env per AR slot of each swarm of a vector env.

    Parameters
    ----------
    envs : SwarmVectorEnv or sequence of SwarmEnv
        The swarms, stepped together as arrays (:mod:`swarm_env.vector`); a
        sequence of envs (same slots and observation space) is adopted into
        one vector env.
    keys : sequence of str
        Observation keys to flatten (default :data:`~swarm_env.wrappers.flatten.POLICY_KEYS`).
    scale : bool
        Normalise lengths by r_sc (see :mod:`swarm_env.wrappers.flatten`).
    reward : {"team", "difference"}, optional
        Per-AR reward (see the module docstring); by default the swarms'
        ``agent_reward``. "difference" needs swarms built with it.
    safety : bool
        Pass the actions through the connectivity safety layer
        (:mod:`swarm_env.baselines.safety`, the first swarm's config) before
        stepping: the policy then learns with it, as ``ppo-safe`` acts.

    Attributes
    ----------
    vector : SwarmVectorEnv
    envs : list of SubEnv
        One handle per swarm (``vector.sub_env(k)``): its view, config and world events.
    n_slots : int
        P, AR slots per copy; sub-env ``i`` is slot ``i % P`` of copy ``i // P``.
    flattener : ObsFlattener
    episode_stats : list of dict
        Every finished swarm episode's ``"episode"`` dict, in order.
    """

    def __init__(self, envs: Any, keys: Sequence[str] | None = POLICY_KEYS,
                 scale: bool = True, reward: str | None = None, safety: bool = False,
                 base: Callable[[], Any] | None = None):
        from swarm_env.vector import SwarmVectorEnv

        if reward is not None and reward not in REWARDS:
            raise ValueError(f"reward={reward!r} is invalid: allowed one of {list(REWARDS)}")
        if isinstance(envs, SwarmVectorEnv):
            if envs.autoreset_mode != "same_step":
                raise ValueError("the vector env must use autoreset_mode='same_step' (SB3's convention)")
            self.vector = envs
        else:
            envs = list(envs)
            if not envs:
                raise ValueError("envs must hold at least one SwarmEnv")
            self.vector = SwarmVectorEnv.from_envs([e.unwrapped for e in envs], autoreset_mode="same_step")
        # One handle per swarm (its view, config and world events) for get_attr / env_method.
        self.envs = [self.vector.sub_env(k) for k in range(self.vector.num_envs)]
        first = self.vector
        built = first.config.agent_reward
        if reward == "difference" and built != "difference":
            raise ValueError("reward='difference' needs swarms built with agent_reward='difference' "
                             f"(these have {built!r}): SwarmVecEnv.from_config(reward=...) builds them")
        self.reward = built if reward is None else reward
        self.safety = bool(safety)
        # Residual learning (baselines.residual): a base controller per swarm, whose actions
        # are added to the policy's.
        self.base = None
        if base is not None:
            from ..policies import VectorPolicy

            self.base = VectorPolicy(base)
        self._raw: Any = None
        self._raw_infos: Any = None
        self.n_slots = first.n_slots
        self.flattener = ObsFlattener.from_env(first, keys=keys, scale=scale)
        self.n_copies = self.vector.num_envs
        super().__init__(self.n_copies * self.n_slots, self.flattener.space,
                         self.vector.single_action_space)
        p, d = self.n_slots, self.flattener.dim
        self._obs = np.zeros((self.n_copies, p, d), np.float32)
        self._present = np.zeros((self.n_copies, p), bool)
        self._ep_return = np.zeros(self.n_copies)
        self._ep_len = np.zeros(self.n_copies, np.int64)
        self._ep_connected = np.ones(self.n_copies, bool)
        self._ep_start = np.zeros(self.n_copies)
        self._actions: np.ndarray | None = None
        self.episode_stats: list[dict[str, Any]] = []

    @classmethod
    def from_config(cls, n_copies: int = 1, keys: Sequence[str] | None = POLICY_KEYS, scale: bool = True,
                    reward: str = "team", safety: bool = False, base: Callable[[], Any] | None = None,
                    **config: Any) -> SwarmVecEnv:
        """Build a vector env of ``n_copies`` swarms from :class:`~swarm_env.config.SwarmConfig` keys."""
        import swarm_env

        if isinstance(n_copies, bool) or not (isinstance(n_copies, (int, np.integer)) and n_copies >= 1):
            raise ValueError(f"n_copies={n_copies!r} is invalid: allowed an integer >= 1")
        if reward not in REWARDS:
            raise ValueError(f"reward={reward!r} is invalid: allowed one of {list(REWARDS)}")
        return cls(swarm_env.vector_env(int(n_copies), autoreset_mode="same_step", agent_reward=reward,
                                        **config), keys=keys, scale=scale, reward=reward,
                   safety=safety, base=base)

    # ------------------------------------------------------------- helpers
    def _flatten(self, obs: Any) -> tuple[np.ndarray, np.ndarray]:
        """(b, P, D) flat observations and (b, P) presence from an ObsBatch of b swarms (all
        B, or the ones that just ended: ``infos["final_obs"]``)."""
        return self.flattener.flatten_batch(obs)

    def _start_episode(self, c: int) -> None:
        self._ep_return[c] = 0.0
        self._ep_len[c] = 0
        self._ep_connected[c] = True
        self._ep_start[c] = time.perf_counter()

    @staticmethod
    def _row(infos: dict[str, np.ndarray], c: int) -> dict[str, Any]:
        return {k: (v[c].item() if v.dtype != object and v.ndim == 1 else v[c])
                for k, v in infos.items() if not k.startswith(("_", "final"))}

    # ----------------------------------------------------------- VecEnv API
    def reset(self) -> np.ndarray:
        seeds = [self._seeds[c * self.n_slots] for c in range(self.n_copies)]
        obs, infos = self.vector.reset(seed=seeds, options=self._options[0] or None)
        self._raw = obs
        if self.base is not None:
            # (Swarm k's base controller seeded as the swarm; None continues unseeded.)
            self.base.reset(self.vector, seed=seeds[0])
            self._raw_infos = None
        self._obs, self._present = self._flatten(obs)
        for c in range(self.n_copies):
            self._start_episode(c)
            self.reset_infos[c * self.n_slots] = {"team": self._row(infos, c)}
        self._reset_seeds()
        self._reset_options()
        return self._obs.reshape(self.num_envs, -1).copy()

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions, np.float32)
        expected = (self.num_envs,) + self.action_space.shape
        if actions.shape != expected:
            raise ValueError(f"actions have shape {actions.shape}; expected {expected}")
        self._actions = actions.reshape(self.n_copies, self.n_slots, -1)
        if self.base is not None:
            from .residual import combine

            base = self.base.act(self._raw, self._raw_infos)
            self._actions = combine(base, self._actions)
        if self.safety:
            from .safety import SAFETY_KEYS, safe_actions

            raw, rows = self._raw, self.n_copies * self.n_slots
            flat = safe_actions(self._actions.reshape(rows, -1),
                                {k: raw[k].reshape((rows,) + raw[k].shape[2:]) for k in SAFETY_KEYS},
                                self.vector.config)
            self._actions = flat.reshape(self.n_copies, self.n_slots, -1)

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        p = self.n_slots
        before = self._present
        # Slots without an AR (dead, or destroyed by a call since the last step)
        # are ignored by the vector env: the world says they are gone.
        obs, _, _, truncs, vinfos = self.vector.step(self._actions)
        self._actions = None
        self._raw = obs
        # (Its "step" column tells the base controllers which swarms were just reset.)
        self._raw_infos = vinfos
        self._obs, self._present = self._flatten(obs)
        rewards = np.zeros((self.n_copies, p), np.float32)
        dones = np.zeros((self.n_copies, p), bool)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        ended = vinfos.get("_final_obs", np.zeros(self.n_copies, bool))
        if ended.any():
            last, _ = self._flatten(vinfos["final_obs"])
            last_present = np.array(vinfos["final_obs"].alive)
            final_rows = {c: j for j, c in enumerate(np.flatnonzero(ended))}
        for c in range(self.n_copies):
            team = self._row(vinfos["final_info"], final_rows[c]) if ended[c] else self._row(vinfos, c)
            # The team reward in float64 (the vector env's rewards are float32).
            r = team["reward"]
            if self.reward == "difference":
                rewards[c, before[c]] = team["agent_rewards"][before[c]]
            else:
                rewards[c, before[c]] = r
            self._ep_return[c] += r
            self._ep_len[c] += 1
            self._ep_connected[c] &= bool(team.get("connected", True))
            infos[c * p]["team"] = team
            if ended[c]:
                j = final_rows[c]
                dones[c] = True
                for s in range(p):
                    infos[c * p + s]["terminal_observation"] = last[j, s].copy()
                    # Bootstrap only ARs alive at the end; the others' trajectory ended.
                    infos[c * p + s]["TimeLimit.truncated"] = bool(truncs[c] and last_present[j, s])
                stats = {"r": float(self._ep_return[c]), "l": int(self._ep_len[c]),
                         "t": round(float(time.perf_counter() - self._ep_start[c]), 6),
                         "coverage": float(team.get("coverage", np.nan)),
                         "connected_all": bool(self._ep_connected[c]),
                         "n_alive": int(team.get("n_alive", 0))}
                infos[c * p]["episode"] = stats
                self.episode_stats.append(stats)
                self._start_episode(c)
                self.reset_infos[c * p] = {"team": self._row(vinfos, c)}
                continue
            changed = before[c] != self._present[c]
            # A death (or a reserve AR joining) ends that slot's trajectory.
            for s in np.flatnonzero(changed):
                dones[c, s] = True
                infos[c * p + s]["terminal_observation"] = np.zeros(self.flattener.dim, np.float32)
                infos[c * p + s]["TimeLimit.truncated"] = False
        return (self._obs.reshape(self.num_envs, -1).copy(), rewards.reshape(-1), dones.reshape(-1),
                infos)

    def close(self) -> None:
        self.vector.close()

    def _copies(self, indices: VecEnvIndices) -> list[Any]:
        return [self.envs[i // self.n_slots] for i in self._get_indices(indices)]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(e, attr_name) for e in self._copies(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for e in {id(e): e for e in self._copies(indices)}.values():
            setattr(e, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None,
                   **method_kwargs) -> list[Any]:
        # A method runs once per env copy, however many of its slots are named.
        done: dict[int, Any] = {}
        out = []
        for e in self._copies(indices):
            if id(e) not in done:
                done[id(e)] = getattr(e, method_name)(*method_args, **method_kwargs)
            out.append(done[id(e)])
        return out

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        # The copies are PettingZoo envs, never wrapped in Gymnasium wrappers.
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [e.render() for e in self.envs]

    def alive_mask(self) -> np.ndarray:
        """(num_envs,) bool: sub-envs whose AR is alive now."""
        return self._present.reshape(-1).copy()


def make_vec_env(scenario: str | None = None, n_copies: int = 1,
                 keys: Sequence[str] | None = POLICY_KEYS, scale: bool = True, reward: str = "team",
                 env_factory: Callable[[], Any] | None = None, **config: Any) -> SwarmVecEnv:
    """Convenience: a :class:`SwarmVecEnv` of ``n_copies`` envs of ``scenario``.

    ``env_factory`` (no arguments, returns a SwarmEnv) overrides ``scenario``
    and ``config``.
    """
    if env_factory is not None:
        if not (isinstance(n_copies, (int, np.integer)) and n_copies >= 1):
            raise ValueError(f"n_copies={n_copies!r} is invalid: allowed an integer >= 1")
        return SwarmVecEnv([env_factory() for _ in range(int(n_copies))], keys=keys, scale=scale,
                           reward=reward)
    if scenario is not None:
        config["scenario"] = scenario
    return SwarmVecEnv.from_config(n_copies, keys=keys, scale=scale, reward=reward, **config)
