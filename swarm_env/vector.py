"""B independent swarms behind one array API: ``vector_env(num_envs=B, **config)``.

Observations, actions, rewards and episode ends are arrays over (envs, AR
slots): nothing is per agent in Python. Sub-env ``k`` reset with seed
``s + k`` follows exactly the trajectory of ``parallel_env(**config)`` reset
with ``s + k`` and given the same actions (bit for bit: the same engine step
on the same inputs; tested over whole episodes with world events).

The adapter over the engine's :class:`~swarm_env.engine.batch.SwarmBatch`,
beside the ParallelEnv (a batch of one), never around it: the config is
validated and the spaces built once; the observation kernels write every
swarm's rows straight into the batch buffers laid out by the schema
(:mod:`swarm_env.schema`).
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.vector.utils import batch_space

from . import spaces as _spaces
from .config import SwarmConfig
from .engine.batch import SwarmBatch, check_options, check_seed
from .engine.core import ACTION_DIM
from .engine.view import SwarmView
from .env import SwarmEnv
from .schema import OBS_KEYS, ObsArrays

__all__ = ["SwarmVectorEnv", "SubEnv", "ObsBatch", "AUTORESET_MODES"]

AUTORESET_MODES = ("next_step", "same_step", "disabled")


def _refcounts(items: tuple) -> list[int]:
    return [sys.getrefcount(x) for x in items]


# What _refcounts reports for an object its tuple alone refers to: measured, not
# assumed, since the loop's own references differ between interpreters (the check
# this replaced assumed 2 where CPython 3.11 counts 3, so no buffer set was ever reused).
_ALONE = _refcounts((object(),))[0]


def _unreferenced(bufs: tuple[np.ndarray, ...]) -> bool:
    """Whether nothing but the tuple ``bufs`` refers to its arrays (no observation, view or
    array of them is held anywhere), so that they may be written again."""
    return all(c == _ALONE for c in _refcounts(bufs))


def _frontier_rel(mask: np.ndarray, template: np.ndarray) -> np.ndarray:
    return np.where(mask[..., None] != 0, template, np.float32(0.0))


class ObsBatch(ObsArrays):
    """Every observation key as one float32 array over (envs, AR slots, ...), and the alive mask.

    ``obs["close_rel"]`` is (B, n_slots, K, 3) and so on (the schema,
    :data:`swarm_env.schema.OBS_SCHEMA`); row ``[b, i]`` is slot ``i``
    (agent ``u_{i+1}``) of env ``b``, zero where the slot holds no alive AR.
    ``frontier_rel`` (``frontier_mask`` times the fixed senseSphere vectors) is
    built on first access. The arrays are read-only; copy one to modify it.

    Attributes
    ----------
    alive : (B, n_slots) bool
        Slots holding an alive AR (the rows that are observations).
    """

    def __init__(self, arrays: dict[str, np.ndarray], alive: np.ndarray, template: np.ndarray):
        # (A partial of a module function, not a bound method: no reference cycle, so a
        # batch and its buffers are freed as soon as the caller drops it.)
        lazy = {} if "frontier_rel" in arrays else {
            "frontier_rel": functools.partial(_frontier_rel, arrays["frontier_mask"], template)}
        super().__init__(arrays, lazy)
        self.alive = alive
        self._template = template

    def __repr__(self) -> str:
        return f"ObsBatch(envs={self.alive.shape[0]}, n_slots={self.alive.shape[1]}, keys={list(OBS_KEYS)})"

    def __reduce__(self):
        return ObsBatch, ({k: self[k] for k in OBS_KEYS}, self.alive, self._template)


def _check_autoreset(mode: str) -> None:
    if mode not in AUTORESET_MODES:
        raise ValueError(f"autoreset_mode={mode!r} is invalid: allowed one of {list(AUTORESET_MODES)}")


class SwarmVectorEnv:
    """``num_envs`` independent swarm formation envs stepped as arrays.

    Parameters
    ----------
    num_envs : int
        B, the number of swarms (>= 1).
    autoreset_mode : {"next_step", "same_step", "disabled"}
        As Gymnasium 1.x's ``AutoresetMode``. ``"next_step"`` (the default, as
        Gymnasium's vector envs): the step after a sub-env's episode ended
        resets it; that step ignores its actions and returns its first
        observation with reward 0 and ``terminated = truncated = False``.
        ``"same_step"``: a sub-env is reset in the step its episode ends; the
        returned observation is the new episode's first, and the last one is in
        ``infos["final_obs"]`` (an :class:`ObsBatch` of the ended envs' rows,
        ``infos["_final_obs"]`` (B,) bool says which) with ``infos["final_info"]``.
        ``"disabled"``: stepping an ended sub-env raises; call :meth:`reset`.
    num_threads : int, optional
        Threads that step the swarms (the compiled kernels release the GIL);
        default ``min(2, cpu_count)``. Results do not depend on it.
    **config
        :class:`~swarm_env.config.SwarmConfig` keys, the same for every sub-env.

    Attributes
    ----------
    num_envs, n_slots : int
    single_observation_space : gymnasium.spaces.Dict
        One AR's observation (the ParallelEnv's ``observation_space(agent)``).
    single_action_space : gymnasium.spaces.Box
        One AR's action, ``Box(-1, 1, (5,), float32)``.
    observation_space, action_space
        The batched spaces: every key (B, n_slots, ...), actions (B, n_slots, 5).
    single_state_space, state_space : gymnasium.spaces.Box
        One swarm's centralised state (n_slots * 7,), and the batch (B, n_slots * 7).
    batch : SwarmBatch
        The engine: the B swarms and their step (for tools and tests;
        controllers see their observations and ``view(k)``'s public part).
    possible_agents, agent_name_mapping
        The AR names of every sub-env (PettingZoo's), and their slots.

    Notes
    -----
    ``step(actions)`` takes (B, n_slots, 5) float actions (rows of slots
    without an alive AR are ignored) and returns ``(obs, rewards (B,) float32,
    terminated (B,) bool, truncated (B,) bool, infos)``; ``infos`` maps each
    team info key of the ParallelEnv (``coverage``, ``connected_fraction``,
    ...) to a (B,) array. The team reward is the ParallelEnv's, shared by every
    AR of a swarm.
    """

    metadata = {"autoreset_mode": "next_step", "name": "swarm_formation_vector_v0"}

    def __init__(self, num_envs: int = 1, autoreset_mode: str = "next_step",
                 num_threads: int | None = None, **config: Any):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs={num_envs!r} is invalid: allowed an int >= 1")
        _check_autoreset(autoreset_mode)
        cfg = SwarmConfig.from_kwargs(**config)
        self._setup(SwarmBatch.build(cfg, int(num_envs), num_threads), autoreset_mode)

    @classmethod
    def from_envs(cls, envs: Sequence[SwarmEnv], autoreset_mode: str = "next_step",
                  num_threads: int | None = None) -> SwarmVectorEnv:
        """A vector env over the swarms of existing :class:`SwarmEnv` objects (same slots and spaces).

        The envs' swarms become the sub-envs (the envs themselves are not kept):
        step them only through the vector env. The same env twice is refused.
        """
        envs = list(envs)
        if not envs or not all(isinstance(e, SwarmEnv) for e in envs):
            raise ValueError("envs must be a non-empty sequence of SwarmEnv (unwrapped)")
        _check_autoreset(autoreset_mode)
        self = cls.__new__(cls)
        self._setup(SwarmBatch([e.core for e in envs], num_threads), autoreset_mode)
        return self

    def _setup(self, batch: SwarmBatch, autoreset_mode: str) -> None:
        if batch.config.render_mode == "human":
            raise ValueError("render_mode='human' is invalid for a vector env: allowed None or "
                             "'rgb_array' (render(k) returns sub-env k's frame)")
        self.batch = batch
        self.num_envs = batch.num_envs
        self.num_threads = batch.num_threads
        self.autoreset_mode = autoreset_mode
        self.metadata = dict(type(self).metadata, autoreset_mode=self.autoreset_mode)
        self.config = batch.config
        self.n_slots = batch.n_slots
        self.possible_agents = list(batch.views[0].possible_agents)
        self.agent_name_mapping = dict(batch.views[0].agent_name_mapping)
        self.single_observation_space = _spaces.observation_space(batch.layout)
        self.single_action_space = _spaces.action_space()
        self._observation_space: Any = None
        self.action_space = batch_space(batch_space(self.single_action_space, self.n_slots),
                                        self.num_envs)
        self.single_state_space = _spaces.state_space(self.n_slots)
        self.state_space = batch_space(self.single_state_space, self.num_envs)
        self._layout = batch.layout
        self._template = batch.frontier_template
        self._offsets = self._layout.offsets("close")
        self._needs_reset = np.zeros(self.num_envs, dtype=bool)
        self._recent: list[tuple[np.ndarray, ...]] = []  # the last observation buffers
        self._started = False
        self._renderers: dict[int, Any] = {}

    def view(self, env_index: int) -> SwarmView:
        """The read-only :class:`~swarm_env.engine.view.SwarmView` of sub-env ``env_index``."""
        return self.batch.views[self._index(env_index)]

    def sub_env(self, env_index: int) -> SubEnv:
        """Sub-env ``env_index`` by itself: its view, parameters and world events (no step)."""
        return SubEnv(self, self._index(env_index))

    # ------------------------------------------------------------------ reset
    def reset(self, seed: int | Sequence[int] | None = None, options: dict | None = None
              ) -> tuple[ObsBatch, dict[str, np.ndarray]]:
        """Reset every sub-env.

        Parameters
        ----------
        seed : int, sequence of B ints (or None), or None
            An int ``s`` seeds sub-env ``k`` with ``s + k``; a sequence gives each
            its own seed; None continues a sub-env's generator.
        options : dict, optional
            Accepted as Gymnasium's API requires; no key is read (the episode is
            set by the config). Anything but None or a dict raises ``ValueError``.
        """
        check_options(options)
        seeds = self._seeds(seed)
        infos = [self.batch.reset(k, s) for k, s in enumerate(seeds)]
        self._needs_reset[:] = False
        self._started = True
        return self.observe(), self._stack_infos(infos)

    def _seeds(self, seed: int | Sequence[int] | None) -> list[int | None]:
        """Each sub-env's seed: ``s + k`` from an int ``s``, or one per env from a sequence."""
        b = self.num_envs
        if seed is None:
            return [None] * b
        if not isinstance(seed, (list, tuple, np.ndarray)):
            check_seed(seed)
            return [int(seed) + k for k in range(b)]
        seeds = list(seed)
        if len(seeds) != b:
            raise ValueError(f"seed={seed!r} is invalid: allowed None, an int, or {b} ints (or None)")
        for s in seeds:
            check_seed(s)
        return [None if s is None else int(s) for s in seeds]

    # ------------------------------------------------------------------- step
    def step(self, actions: np.ndarray):
        """Advance every sub-env by one sample time dt.

        Parameters
        ----------
        actions : (B, n_slots, 5) float
            Row ``[b, i]`` is the action of slot ``i`` of env ``b`` (see the
            ParallelEnv's action space); rows of slots without an alive AR are
            ignored. NaN or inf in an alive AR's row raises ``ValueError``.

        Returns
        -------
        obs : ObsBatch
        rewards : (B,) float32
        terminated, truncated : (B,) bool
        infos : dict of str to (B,) array
        """
        if not self._started:
            raise RuntimeError("step() called before reset()")
        arr = np.asarray(actions)
        shape = (self.num_envs, self.n_slots, ACTION_DIM)
        if arr.shape != shape:
            raise ValueError(f"actions have shape {arr.shape}; expected {shape}")
        if arr.dtype != np.float32:
            # (float32 is read as it is, as the ParallelEnv does: the kernel widens it exactly.)
            if not np.issubdtype(arr.dtype, np.number) or np.iscomplexobj(arr):
                raise ValueError(f"actions must be real numbers, got dtype {arr.dtype}")
            arr = arr.astype(np.float64)
        b = self.num_envs
        batch = self.batch
        # (Parsed before the resets below: the alive rows checked are those the actions were for.)
        vel, sensor, message, bad = batch.commands(arr, batch.alive())
        if bad is not None:
            k, i = bad
            raise ValueError(f"action of env {k}, agent {self.possible_agents[i]!r} contains NaN or inf")
        if self._needs_reset.any() and self.autoreset_mode == "disabled":
            k = int(np.flatnonzero(self._needs_reset)[0])
            raise RuntimeError(f"sub-env {k} ended its episode: call reset() first "
                               "(autoreset_mode='disabled')")
        fresh = {int(k): batch.reset(k) for k in np.flatnonzero(self._needs_reset)}
        stepping = np.flatnonzero(~self._needs_reset)
        self._needs_reset[:] = False
        bufs = self._buffers()
        rewards, terminated, truncated, team, written = batch.step(stepping, vel, sensor, message, bufs)
        for k, info in fresh.items():
            team[k] = info
        final = np.flatnonzero(terminated | truncated)
        infos: dict[str, Any]
        if len(final) and self.autoreset_mode == "same_step":
            last = self._observe(bufs, written)
            mask = np.zeros(b, bool)
            mask[final] = True
            final_info = self._stack_infos([team[k] for k in final])
            for k in final:
                team[k] = batch.reset(k)
            infos = self._stack_infos(team)
            infos["final_obs"] = ObsBatch({key: last[key][mask] for key in OBS_KEYS
                                           if key != "frontier_rel"}, last.alive[mask], self._template)
            infos["_final_obs"] = mask
            infos["final_info"] = final_info
            infos["_final_info"] = mask
        else:
            infos = self._stack_infos(team)
            self._needs_reset[final] = True
            return self._observe(bufs, written), rewards, terminated, truncated, infos
        return self.observe(), rewards, terminated, truncated, infos

    @property
    def observation_space(self) -> Any:
        """The batched observation space (every key (B, n_slots, ...)), built on first use.

        Its bounds are B x n_slots copies of one AR's: 150 MB at one swarm of
        10,000 ARs, which most training loops never read.
        """
        if self._observation_space is None:
            per_swarm = batch_space(self.single_observation_space, self.n_slots)
            self._observation_space = batch_space(per_swarm, self.num_envs)
        return self._observation_space

    @staticmethod
    def _stack_infos(team: list[dict]) -> dict[str, np.ndarray]:
        out = {}
        for key in team[0]:
            values = [t[key] for t in team]
            if isinstance(values[0], (list, dict)):
                # (B,) object array of the per-swarm lists (np.array would stack them).
                arr = np.empty(len(values), object)
                arr[:] = values
                out[key] = arr
            else:
                out[key] = np.array(values)
        return out

    # ----------------------------------------------------------- observations
    def observe(self) -> ObsBatch:
        """The observations of every sub-env for the current state (after world events too)."""
        if not self._started:
            raise RuntimeError("observe() called before reset()")
        return self._observe(self._buffers(), np.zeros(self.num_envs, bool))

    def _observe(self, bufs: tuple[np.ndarray, ...], written: np.ndarray) -> ObsBatch:
        """An ObsBatch of the buffers ``bufs``, first writing the rows of the sub-envs not
        ``written`` (B,) bool (the fused step wrote the others already)."""
        layout = self._layout
        close, own, fmask, bcast, gpos, alive = bufs
        self.batch.write_rows(bufs, np.flatnonzero(~written))
        for arr in bufs:
            arr.setflags(write=False)  # before taking views: they inherit it
        arrays = layout.views(close, "close")
        arrays.update({"self": own, "frontier_mask": fmask, "broadcast": bcast, "global_pos": gpos})
        if self.batch.cores[0].noisy_sensing:
            # With sensing noise each reading differs: built here, not from the template.
            rel = np.stack([core.frontier_rel() for core in self.batch.cores])
            rel.setflags(write=False)
            arrays["frontier_rel"] = rel
        return ObsBatch(arrays, alive, self._template)

    def _buffers(self) -> tuple[np.ndarray, ...]:
        """The six observation buffers for a step: a recent set nobody holds any more, or new ones.

        Fresh buffers of a few MB at every step cost their page faults (and
        the allocator's churn) each time; a set is reused only when no
        observation, view or array of it is referenced outside this pool, so an
        observation once returned never changes.
        """
        for k, bufs in enumerate(self._recent):
            if _unreferenced(bufs):
                for arr in bufs:
                    arr.setflags(write=True)
                self._recent.append(self._recent.pop(k))
                return bufs
        b, n = self.num_envs, self.n_slots
        layout = self._layout
        # np.empty: every row is written, the rows of absent slots with zeros.
        bufs = (np.empty((b, n, int(self._offsets[-1])), np.float32),
                np.empty((b, n, layout.sizes["self"]), np.float32),
                np.empty((b, n, layout.q), np.float32), np.empty((b, n, 4), np.float32),
                np.empty((b, n, 3), np.float32), np.empty((b, n), bool))
        self._recent = [*self._recent[-1:], bufs]
        return bufs

    def state(self) -> np.ndarray:
        """(B, n_slots * 7) float32: each swarm's centralised state (``SwarmEnv.state``), for critics."""
        if not self._started:
            raise RuntimeError("state() called before reset()")
        return self.batch.state()

    # ----------------------------------------------------------- world events
    def _index(self, env_index: int) -> int:
        if isinstance(env_index, bool) or not isinstance(env_index, (int, np.integer)) \
                or not 0 <= env_index < self.num_envs:
            raise ValueError(f"env_index={env_index!r} is invalid: allowed 0..{self.num_envs - 1}")
        return int(env_index)

    def _event_index(self, env_index: int) -> int:
        k = self._index(env_index)
        if not self._started:
            raise RuntimeError("world events need an episode: call reset() first")
        return k

    def destroy(self, env_index: int, agents: Sequence[str | int]) -> None:
        """Destroy ARs of sub-env ``env_index`` now (Section 5); see ``SwarmEnv.destroy``."""
        self.batch.destroy(self._event_index(env_index), agents)

    def add_agents(self, env_index: int, m: int) -> list[str]:
        """Add ``m`` reserve ARs to sub-env ``env_index``; returns their names."""
        return [self.possible_agents[i] for i in self.batch.add(self._event_index(env_index), m)]

    def set_shape(self, env_index: int, shape: Any) -> None:
        """Give sub-env ``env_index``'s leader a new shape (Section 6.1.2)."""
        self.batch.set_shape(self._event_index(env_index), shape)

    def render(self, env_index: int = 0) -> np.ndarray | None:
        """Draw sub-env ``env_index`` (as ``SwarmEnv.render``): an (H, W, 3) uint8 frame with
        ``render_mode="rgb_array"``; None, with a warning, without a render mode."""
        k = self._index(env_index)
        mode = self.config.render_mode
        if mode is None:
            import warnings

            warnings.warn("render() called with render_mode=None; pass render_mode='rgb_array' "
                          "to vector_env", stacklevel=2)
            return None
        if mode != "rgb_array":
            raise ValueError(f"render_mode={mode!r} is invalid for a vector env: allowed 'rgb_array'")
        if not self._started:
            raise RuntimeError("render() called before reset()")
        from .rendering import Renderer

        renderer = self._renderers.get(k)
        if renderer is None:
            renderer = self._renderers[k] = Renderer(self.config.render_size, human=False)
        return renderer.draw(self.batch.views[k])

    def close(self) -> None:
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers = {}
        self.batch.close()

    def __repr__(self) -> str:
        return f"SwarmVectorEnv(num_envs={self.num_envs}, n_slots={self.n_slots})"

    # ------------------------------------------------------------- pickling
    def __getstate__(self) -> dict[str, Any]:
        """Every sub-env's episode state (the batch pickles without its thread pool)."""
        state = self.__dict__.copy()
        state["_recent"] = []  # (spare observation buffers: not part of the episode)
        state["_renderers"] = {}  # (matplotlib figures: rebuilt on the next render)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)


class SubEnv:
    """One sub-env of a :class:`SwarmVectorEnv`, by index: what a per-env consumer reads
    (SB3's ``get_attr`` / ``env_method``), without a step of its own.

    Attributes
    ----------
    index : int
    view : SwarmView
    config, n_slots, possible_agents, agent_name_mapping
        As the vector env's.
    """

    def __init__(self, venv: SwarmVectorEnv, index: int):
        self._venv = venv
        self.index = index
        self.view = venv.batch.views[index]
        self.config = venv.config
        self.n_slots = venv.n_slots
        self.possible_agents = venv.possible_agents
        self.agent_name_mapping = venv.agent_name_mapping

    def __repr__(self) -> str:
        return f"SubEnv(index={self.index}, {self.view!r})"

    def destroy(self, agents: Sequence[str | int]) -> None:
        self._venv.destroy(self.index, agents)

    def add_agents(self, m: int) -> list[str]:
        return self._venv.add_agents(self.index, m)

    def set_shape(self, shape: Any) -> None:
        self._venv.set_shape(self.index, shape)

    def render(self) -> np.ndarray | None:
        return self._venv.render(self.index)

    def state(self) -> np.ndarray:
        return self._venv.batch.cores[self.index].state()
