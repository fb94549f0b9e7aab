"""B swarms of one configuration and their one step path: what both adapters stand on.

:class:`SwarmBatch` holds the B swarms (:class:`~swarm_env.engine.core.SwarmCore`,
one swarm's state each) and steps them; the ParallelEnv is a batch of one, the
vector env a batch of B, and both advance a swarm only through
:meth:`SwarmBatch.step_swarm`. World events act on a swarm by its index,
checked first (:mod:`swarm_env.engine.events`). The swarms step in
``num_threads`` threads: the compiled kernels release the GIL, and each
swarm's own Generator makes the results independent of the schedule.

Follow one step from ``vector_env(...).step(actions)``: the adapter checks the
actions (:mod:`swarm_env.vector`), :meth:`SwarmBatch.commands` turns them into
velocities and sensor commands (``kernels/dynamics.py``), :meth:`SwarmBatch.step`
calls :meth:`SwarmCore.advance` per swarm, whose plain-swarm path is the two
compiled calls of ``kernels/step.py`` (Eq. (10) in ``kernels/dynamics.py``).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any, NamedTuple

import numpy as np

from .. import _kernels as _k
from ..config import SwarmConfig
from .core import SENSOR_OFF, SENSOR_ON, SwarmCore
from .events import add_count, destroy_slots
from .view import SwarmView

__all__ = ["SwarmBatch", "SwarmStep", "BatchStep", "check_memory", "check_seed", "check_options"]


class SwarmStep(NamedTuple):
    """What one swarm's step returns."""

    reward: float
    terminated: bool
    truncated: bool
    info: dict
    rows_written: bool
    """Whether the step wrote the swarm's observation rows (the fused path, no event after)."""


class Commands(NamedTuple):
    """The parsed actions of a batch (:meth:`SwarmBatch.commands`)."""

    vel: np.ndarray
    sensor: np.ndarray
    message: np.ndarray
    bad: tuple[int, int] | None
    """``(k, i)``: swarm and slot of the first alive row with NaN or inf, or None."""


class BatchStep(NamedTuple):
    """What a step of the batch returns: (B,) arrays and the B team infos."""

    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    infos: list
    rows_written: np.ndarray


def check_memory(config: SwarmConfig, num_envs: int) -> None:
    """ValueError naming ``num_envs`` if B swarms of ``config`` exceed ``memory_cap_gib`` together."""
    per_env = sum(config.estimate_memory().values()) + 8 * config.n_slots * 600  # + the batch rows
    cap = config.memory_cap_gib * 2.0**30
    if num_envs * per_env > cap:
        raise ValueError(f"num_envs={num_envs} swarms need about {num_envs * per_env / 2**30:.1f} GiB, "
                         f"over memory_cap_gib={config.memory_cap_gib:g}: allowed num_envs <= "
                         f"{max(int(cap // per_env), 1)} for this configuration")


def check_seed(seed: Any) -> None:
    """ValueError unless ``seed`` is None or an int >= 0 (what ``np.random.default_rng`` takes)."""
    if seed is None:
        return
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed={seed!r} is invalid: allowed None or an int >= 0")


def check_options(options: Any) -> None:
    """ValueError unless ``options`` is None or a dict.

    The envs read no reset option (the episode is set by the config); a dict
    is accepted as PettingZoo's and Gymnasium's API require (their checkers
    pass one), anything else is a mistake worth naming.
    """
    if options is not None and not isinstance(options, dict):
        raise ValueError(f"reset(options={options!r}) is invalid: allowed None or a dict (no key "
                         "is read: configure the env with SwarmConfig keys)")


def _positive_int(value: Any, name: str, allow_none: bool = False) -> int | None:
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        allowed = "an int >= 1 or None" if allow_none else "an int >= 1"
        raise ValueError(f"{name}={value!r} is invalid: allowed {allowed}")
    return int(value)


class SwarmBatch:
    """B swarms of one configuration, stepped together.

    Parameters
    ----------
    cores : sequence of SwarmCore
        The swarms (distinct objects, the same AR slots and schema).
    num_threads : int, optional
        Threads that step the swarms; default ``min(2, cpu_count)``. Results
        do not depend on it.

    Attributes
    ----------
    cores : tuple of SwarmCore
    views : tuple of SwarmView
        The read-only view of each swarm.
    num_envs, n_slots : int
    config : SwarmConfig
        The first swarm's (all share the schema).
    layout : ObsLayout
        The observation schema of these swarms.
    frontier_template : (Q, 3) float32
        ``r_sc`` times the senseSphere directions.
    """

    def __init__(self, cores: Sequence[SwarmCore], num_threads: int | None = None):
        cores = tuple(cores)
        if not cores or not all(isinstance(c, SwarmCore) for c in cores):
            raise ValueError("a SwarmBatch needs a non-empty sequence of SwarmCore")
        if len({id(c) for c in cores}) != len(cores):
            # The same swarm twice would be stepped twice per step.
            raise ValueError("the swarms of a batch must be distinct objects (the same swarm was given "
                             "twice)")
        first = cores[0]
        def schema(c: SwarmCore) -> tuple:
            return c.n_slots, c.layout.k, c.layout.q, c.layout.r

        if any(schema(c) != schema(first) for c in cores[1:]):
            raise ValueError("all swarms of a batch must have the same AR slots and observation schema")
        threads = _positive_int(num_threads, "num_threads", allow_none=True)
        if threads is None:
            threads = min(2, os.cpu_count() or 1)
        self.cores = cores
        self.views: tuple[SwarmView, ...] = tuple(c.view for c in cores)
        self.num_envs = len(cores)
        self.n_slots = first.n_slots
        self.config = first.config
        self.layout = first.layout
        self.frontier_template = first.frontier_template
        self.num_threads = int(min(threads, self.num_envs))
        self._pool: ThreadPoolExecutor | None = None

    @classmethod
    def build(cls, config: SwarmConfig, num_envs: int, num_threads: int | None = None) -> SwarmBatch:
        """``num_envs`` fresh swarms of one validated ``config`` (memory checked first)."""
        b = _positive_int(num_envs, "num_envs")
        check_memory(config, b)
        return cls([SwarmCore(config) for _ in range(b)], num_threads)

    def __repr__(self) -> str:
        return f"SwarmBatch(num_envs={self.num_envs}, n_slots={self.n_slots})"

    # ---------------------------------------------------------------- episodes
    def reset(self, k: int, seed: int | None = None) -> dict:
        """Start swarm ``k``'s episode (``seed`` creates its Generator); returns its team info."""
        check_seed(seed)
        return self.cores[k].reset(seed)

    def alive(self) -> np.ndarray:
        """(B, n_slots) bool: the alive slots of every swarm."""
        return self._rows([c.world.alive for c in self.cores])

    def _rows(self, rows: list[np.ndarray]) -> np.ndarray:
        # (One concatenation: np.stack costs three times as much for B short rows.)
        return np.concatenate(rows).reshape(self.num_envs, self.n_slots)

    def commands(self, actions: np.ndarray, alive: np.ndarray) -> Commands:
        """Velocity, sensor and message commands of every swarm, and the first bad action.

        Parameters
        ----------
        actions : (B, n_slots, 5) float32 or float64
            Read in the rows of ``alive``; the other rows are ignored.
        alive : (B, n_slots) bool

        Returns
        -------
        Commands
            ``vel`` (B, n_slots, 3), ``sensor`` (B, n_slots) (+1 switch on, -1
            switch off, 0 keep), ``message`` (B,) (the leader's message), and
            ``bad``: ``(k, i)`` of the first alive row with NaN or inf (then the
            commands mean nothing), or None.
        """
        b, n = self.num_envs, self.n_slots
        vel = np.empty((b, n, 3))
        sensor = np.empty((b, n))
        message = np.empty(b)
        first = _k.parse_actions_batch(actions, alive, self._rows([c.world.max_speed for c in self.cores]),
                                       SENSOR_ON, SENSOR_OFF, vel, sensor, message)
        return Commands(vel, sensor, message, None if first < 0 else divmod(int(first), n))

    def step_swarm(self, k: int, vel: np.ndarray, sensor: np.ndarray, message: float,
                   rows: tuple[np.ndarray, ...] | None = None) -> SwarmStep:
        """Advance swarm ``k`` by one sample time: the one step path of every adapter.

        Parameters
        ----------
        vel : (n_slots, 3) float
        sensor : (n_slots,) float
        message : float
        rows : tuple of six arrays, optional
            Swarm ``k``'s observation rows (:meth:`SwarmCore.write_slots`), written in
            the same compiled call when the step takes the fused path.
        """
        core = self.cores[k]
        n_coll = core.advance(vel, sensor, message, rows=rows)
        reward, terminated, truncated, info = core.outcome(n_coll)
        # (A timeline event applied on formation changed the world after the rows.)
        return SwarmStep(reward, terminated, truncated, info, core.rows_written and not info["n_events"])

    def step(self, swarms: np.ndarray, vel: np.ndarray, sensor: np.ndarray, message: np.ndarray,
             rows: tuple[np.ndarray, ...] | None = None) -> BatchStep:
        """:meth:`step_swarm` of the swarms ``swarms`` (indices), in the batch's threads.

        ``vel`` (B, n_slots, 3), ``sensor`` (B, n_slots), ``message`` (B,), as
        :meth:`commands` returns them; ``rows``: the six (B, n_slots, ...) buffers
        the observation rows go to. Swarms not stepped keep reward 0 and ``{}``.
        """
        b = self.num_envs
        rewards = np.zeros(b, np.float32)
        terminated = np.zeros(b, bool)
        truncated = np.zeros(b, bool)
        written = np.zeros(b, bool)
        infos: list[dict] = [{}] * b

        def run(items) -> None:
            for k in items:
                out = self.step_swarm(k, vel[k], sensor[k], float(message[k]),
                                      None if rows is None else tuple(x[k] for x in rows))
                rewards[k], terminated[k], truncated[k], infos[k], written[k] = out

        self.map(run, swarms)
        return BatchStep(rewards, terminated, truncated, infos, written)

    def write_rows(self, bufs: tuple[np.ndarray, ...], swarms: np.ndarray) -> None:
        """Write the observation rows of the swarms ``swarms`` into the (B, n_slots, ...) ``bufs``."""
        close, own, fmask, bcast, gpos, alive = bufs

        def run(items) -> None:
            for k in items:
                self.cores[k].write_slots(close[k], own[k], fmask[k], bcast[k], gpos[k], alive[k])

        self.map(run, swarms)

    def map(self, fn: Callable[[Any], None], items: np.ndarray) -> None:
        """``fn(swarms)`` in ``num_threads`` threads that share one iterator over ``items``.

        Each thread takes the next swarm when it is done with one (a list
        iterator's ``next`` is atomic under the GIL), so a slow swarm does not
        leave the other core idle at the end; each swarm is touched by one
        thread only.
        """
        if self.num_threads == 1 or len(items) < 2:
            fn(items)
            return
        if self._pool is None:
            self._pool = ThreadPoolExecutor(self.num_threads, thread_name_prefix="swarm")
        shared = iter(np.asarray(items).tolist())
        for f in [self._pool.submit(fn, shared) for _ in range(min(self.num_threads, len(items)))]:
            f.result()

    def state(self) -> np.ndarray:
        """(B, n_slots * 7) float32: each swarm's centralised state (:mod:`swarm_env.engine.state`)."""
        return np.stack([c.state() for c in self.cores])

    # ------------------------------------------------------------- world events
    def destroy(self, k: int, agents: Any) -> list[int]:
        """Destroy ARs of swarm ``k`` now (Section 5): names or slots, checked first; their slots."""
        slots = destroy_slots(self.views[k], agents)
        self.cores[k].destroy(slots)
        return slots

    def add(self, k: int, m: Any) -> np.ndarray:
        """Add ``m`` reserve ARs to swarm ``k`` within rendezvous_eps of its leader; their slots."""
        return self.cores[k].add(add_count(self.views[k], m))

    def set_shape(self, k: int, shape: Any) -> None:
        """Give swarm ``k``'s leader a new shape (Section 6.1.2); checked before any change."""
        self.cores[k].set_shape(shape)

    # -------------------------------------------------------------- lifecycle
    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def __getstate__(self) -> dict[str, Any]:
        # A ThreadPoolExecutor cannot be pickled: map() starts a new one when needed.
        state = self.__dict__.copy()
        state["_pool"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
