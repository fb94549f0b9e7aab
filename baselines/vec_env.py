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
from scipy.spatial import cKDTree
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from swarm_env.wrappers.flatten import POLICY_KEYS, ObsFlattener

__all__ = ["SwarmVecEnv", "REWARDS", "make_vec_env"]

REWARDS = ("team", "difference")


class SwarmVecEnv(VecEnv):
    """SB3 ``VecEnv`` with one sub-env per AR slot of each swarm env copy.

    Parameters
    ----------
    envs : sequence of SwarmEnv
        The env copies (same number of slots and observation space each).
    keys : sequence of str
        Observation keys to flatten (default :data:`~swarm_env.wrappers.flatten.POLICY_KEYS`).
    scale : bool
        Normalise lengths by r_sc (see :mod:`swarm_env.wrappers.flatten`).
    reward : {"team", "difference"}
        Per-AR reward (see the module docstring).

    Attributes
    ----------
    envs : list of SwarmEnv
    n_slots : int
        P, AR slots per copy; sub-env ``i`` is slot ``i % P`` of copy ``i // P``.
    flattener : ObsFlattener
    episode_stats : list of dict
        Every finished swarm episode's ``"episode"`` dict, in order.
    """

    def __init__(self, envs: Sequence[Any], keys: Sequence[str] | None = POLICY_KEYS,
                 scale: bool = True, reward: str = "team"):
        if reward not in REWARDS:
            raise ValueError(f"reward={reward!r} is invalid: allowed one of {list(REWARDS)}")
        self.reward = reward
        envs = list(envs)
        if not envs:
            raise ValueError("envs must hold at least one SwarmEnv")
        self.envs = envs
        base = envs[0].unwrapped
        self.n_slots = base.n_slots
        self.flattener = ObsFlattener.from_env(base, keys=keys, scale=scale)
        for e in envs[1:]:
            other = ObsFlattener.from_env(e, keys=keys, scale=scale)
            if e.unwrapped.n_slots != self.n_slots or other.dim != self.flattener.dim:
                raise ValueError("all env copies must have the same AR slots and observation size")
        self.n_copies = len(envs)
        self._names = [np.array(e.unwrapped.possible_agents) for e in envs]
        act_space = base.action_space(base.possible_agents[0])
        super().__init__(self.n_copies * self.n_slots, self.flattener.space, act_space)
        p, d = self.n_slots, self.flattener.dim
        self._obs = np.zeros((self.n_copies, p, d), np.float32)
        self._present = np.zeros((self.n_copies, p), bool)
        self._ep_return = np.zeros(self.n_copies)
        self._ep_len = np.zeros(self.n_copies, np.int64)
        self._ep_connected = np.ones(self.n_copies, bool)
        self._ep_start = np.zeros(self.n_copies)
        self._unique = np.zeros((self.n_copies, p))
        self._sample_trees: list[tuple[Any, Any] | None] = [None] * self.n_copies
        self._actions: np.ndarray | None = None
        self.episode_stats: list[dict[str, Any]] = []

    @classmethod
    def from_config(cls, n_copies: int = 1, keys: Sequence[str] | None = POLICY_KEYS, scale: bool = True,
                    reward: str = "team", **config: Any) -> SwarmVecEnv:
        """Build ``n_copies`` envs from :class:`~swarm_env.config.SwarmConfig` keys."""
        import swarm_env

        if not (isinstance(n_copies, (int, np.integer)) and n_copies >= 1):
            raise ValueError(f"n_copies={n_copies!r} is invalid: allowed an integer >= 1")
        return cls([swarm_env.parallel_env(**config) for _ in range(int(n_copies))], keys=keys,
                   scale=scale, reward=reward)

    # ------------------------------------------------------------- helpers
    def _observe(self, c: int, obs: Any) -> None:
        env = self.envs[c].unwrapped
        self._obs[c], self._present[c] = self.flattener.flatten_slots(
            obs, env.agent_name_mapping, self.n_slots)

    def unique_coverage(self, c: int) -> np.ndarray:
        """(n_slots,) float: fraction of the coverage sample that only slot ``i`` covers.

        ``G(z) - G(z without i)`` for the coverage G of copy ``c``: zero for ARs
        whose sensor is off. Uses the simulator's coverage sample (hidden state:
        a training reward, never an observation).
        """
        env = self.envs[c].unwrapped
        w = env.world
        samples = env.coverage.samples
        cached = self._sample_trees[c]
        if cached is None or cached[0] is not samples:
            # The sample changes only on reset or set_shape.
            cached = self._sample_trees[c] = (samples, cKDTree(samples))
        out = np.zeros(self.n_slots)
        on = np.flatnonzero(w.sensing & w.alive)
        if len(on) == 0 or len(samples) == 0:
            return out
        pairs = cKDTree(w.pos[on]).sparse_distance_matrix(cached[1], env.r_sc, output_type="ndarray")
        count = np.bincount(pairs["j"], minlength=len(samples))
        only = count[pairs["j"]] == 1
        out[on] = np.bincount(pairs["i"][only], minlength=len(on)) / len(samples)
        return out

    def _reset_copy(self, c: int) -> dict[str, Any]:
        seed = self._seeds[c * self.n_slots]
        opts = self._options[c * self.n_slots] or None
        obs, infos = self.envs[c].reset(seed=seed, options=opts)
        self._observe(c, obs)
        self._ep_return[c] = 0.0
        self._ep_len[c] = 0
        self._ep_connected[c] = True
        self._ep_start[c] = time.perf_counter()
        if self.reward == "difference":
            self._unique[c] = self.unique_coverage(c)
        return next(iter(infos.values())) if infos else {}

    # ----------------------------------------------------------- VecEnv API
    def reset(self) -> np.ndarray:
        for c in range(self.n_copies):
            info = self._reset_copy(c)
            self.reset_infos[c * self.n_slots] = {"team": info}
        self._reset_seeds()
        self._reset_options()
        return self._obs.reshape(self.num_envs, -1).copy()

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions, np.float32)
        expected = (self.num_envs,) + self.action_space.shape
        if actions.shape != expected:
            raise ValueError(f"actions have shape {actions.shape}; expected {expected}")
        self._actions = actions.reshape(self.n_copies, self.n_slots, -1)

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        p = self.n_slots
        rewards = np.zeros((self.n_copies, p), np.float32)
        dones = np.zeros((self.n_copies, p), bool)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for c, env in enumerate(self.envs):
            before = self._present[c].copy()
            # An AR destroyed by a call since the last step (env.destroy) still
            # has an observation here; it is sent no action: the world says it is gone.
            live = np.flatnonzero(before & env.unwrapped.world.alive)
            obs, rew, _, truncs, tinfos = env.step(dict(zip(self._names[c][live], self._actions[c, live])))
            self._observe(c, obs)
            team = next(iter(tinfos.values())) if tinfos else {}
            r = float(next(iter(rew.values()))) if rew else 0.0
            if self.reward == "difference":
                unique = self.unique_coverage(c)
                w_cov = env.unwrapped.config.reward_coverage
                per_ar = r - team.get("reward_coverage", 0.0) + w_cov * (unique - self._unique[c])
                self._unique[c] = unique
                rewards[c, before] = per_ar[before]
            else:
                rewards[c, before] = r
            self._ep_return[c] += r
            self._ep_len[c] += 1
            self._ep_connected[c] &= bool(team.get("connected", True))
            over = not env.agents
            changed = before != self._present[c]
            infos[c * p]["team"] = team
            if over:
                truncated = any(truncs.values())
                dones[c] = True
                for s in range(p):
                    infos[c * p + s]["terminal_observation"] = self._obs[c, s].copy()
                    # Bootstrap only ARs alive at the end; the others' trajectory ended.
                    infos[c * p + s]["TimeLimit.truncated"] = bool(truncated and self._present[c, s])
                stats = {"r": float(self._ep_return[c]), "l": int(self._ep_len[c]),
                         "t": round(float(time.perf_counter() - self._ep_start[c]), 6),
                         "coverage": float(team.get("coverage", np.nan)),
                         "connected_all": bool(self._ep_connected[c]),
                         "n_alive": int(team.get("n_alive", 0))}
                infos[c * p]["episode"] = stats
                self.episode_stats.append(stats)
                reset_info = self._reset_copy(c)
                self.reset_infos[c * p] = {"team": reset_info}
            elif changed.any():
                # A death (or a reserve AR joining) ends that slot's trajectory.
                for s in np.flatnonzero(changed):
                    dones[c, s] = True
                    infos[c * p + s]["terminal_observation"] = np.zeros(self.flattener.dim, np.float32)
                    infos[c * p + s]["TimeLimit.truncated"] = False
        self._actions = None
        return (self._obs.reshape(self.num_envs, -1).copy(), rewards.reshape(-1), dones.reshape(-1),
                infos)

    def close(self) -> None:
        for env in self.envs:
            env.close()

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
