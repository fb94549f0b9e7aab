"""A read-only, typed view of one swarm: what metrics, rendering, replays and controllers read.

:class:`SwarmView` reads the live state of one :class:`~swarm_env.engine.core.SwarmCore`
through named properties; every array it returns is a read-only view (writing
to one raises ``ValueError``), so a consumer cannot change the world by
accident, and a name that is not here is an ``AttributeError`` rather than a
silent read of some internal. Get one from ``env.view`` (the ParallelEnv,
through any wrapper as ``env.unwrapped.view``) or ``venv.view(k)`` (swarm
``k`` of the vector env).

The view follows the swarm: it always shows the current step, so keep the
view, not the arrays, when you need the state of a later step.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from ..config import SwarmConfig
    from ..geometry import Shape
    from ..network import Network
    from ..scenario import Scenario
    from .core import SwarmCore

__all__ = ["SwarmView", "agent_names", "find_view"]


def agent_names(n_slots: int) -> list[str]:
    """The PettingZoo names of the AR slots: ``["u_1", ..., "u_{n_slots}"]`` (``u_1`` the leader)."""
    return [f"u_{i + 1}" for i in range(n_slots)]


def find_view(env: Any) -> SwarmView | None:
    """The :class:`SwarmView` of an env, of a PettingZoo wrapper of one, or the view itself;
    None for anything else. Reads no other attribute of ``env`` (a test double may forbid them)."""
    if isinstance(env, SwarmView):
        return env
    view = getattr(env, "__dict__", {}).get("view")
    if not isinstance(view, SwarmView) and hasattr(type(env), "unwrapped"):
        # A wrapper: the view of the env it wraps.
        view = getattr(env.unwrapped, "view", None)
    return view if isinstance(view, SwarmView) else None


def _ro(arr: np.ndarray) -> np.ndarray:
    out = arr.view()
    out.flags.writeable = False
    return out


class SwarmView:
    """The state of one swarm, read-only (Kim 2022, Sections 3-5).

    Parameters
    ----------
    core : SwarmCore
        The swarm to show.

    Notes
    -----
    Arrays are over the AR slots, ``n_slots = n_agents + n_reserve``; slot
    ``i`` is agent ``u_{i+1}``. ``-1`` in a hop count or parent means
    unreachable. Controllers get only the public part
    (:class:`~swarm_env.policies.LeaderContext`); the rest is hidden state for
    metrics, rendering and tests.
    """

    __slots__ = ("_core", "possible_agents", "agent_name_mapping", "_names_of")

    def __init__(self, core: SwarmCore):
        self._core = core
        self.possible_agents: list[str] = agent_names(core.n_slots)
        self.agent_name_mapping: dict[str, int] = {a: i for i, a in enumerate(self.possible_agents)}
        self._names_of: tuple[int, list[str]] = (-1, [])

    def __repr__(self) -> str:
        return (f"SwarmView(t={self.t:g}, step={self.step_count}, n_alive={self.n_alive}, "
                f"coverage={self.coverage:.3f}, connected_fraction={self.connected_fraction:.3f})")

    # ---------------------------------------------------------- fixed for the env's life
    @property
    def config(self) -> SwarmConfig:
        """The validated configuration (frozen)."""
        return self._core.config

    @property
    def n_slots(self) -> int:
        return self._core.n_slots

    @property
    def r_sc(self) -> float:
        """The communication and sensing range r_sc (m)."""
        return self._core.r_sc

    @property
    def dt(self) -> float:
        """The sample time (s)."""
        return self._core.dt

    @property
    def dirs(self) -> np.ndarray:
        """(Q, 3) float: the unit directions of the senseSphere points."""
        return _ro(self._core.dirs)

    @property
    def obstacles(self) -> tuple[Shape, ...]:
        return self._core.obstacles

    @property
    def scenario(self) -> Scenario:
        return self._core.scenario

    # ---------------------------------------------------------------- time and task
    @property
    def t(self) -> float:
        """Simulated time (s) since the reset."""
        return float(self._core.t)

    @property
    def step_count(self) -> int:
        return int(self._core.step_count)

    @property
    def started(self) -> bool:
        """Whether an episode was ever started (the swarm has a state to read)."""
        return self._core.rng is not None

    @property
    def done(self) -> bool:
        """Whether the episode ended (or none started)."""
        return bool(self._core.done)

    @property
    def shape(self) -> Shape:
        """The current user-specified shape (the leader's knowledge, A4)."""
        return self._core.shape

    @property
    def shape_version(self) -> int:
        """Changes with every shape change (each reset, ``set_shape``, a scenario's event)."""
        return self._core.shape_version

    @property
    def events(self) -> list[dict]:
        """The records of the timeline events applied in the last step, in order (``infos``
        counts them as ``n_events``): dicts with ``kind``, ``when``, ``t``, ``step`` and what
        happened (``destroyed``, ``failure_partitioned``, ``added``); ``phase`` for those applied
        once the formation was complete."""
        return list(self._core._step_events)

    @property
    def events_left(self) -> int:
        """Timeline events not applied yet: timed ones to come and "formed" ones (each waits
        for the current formation to be complete)."""
        return len(self._core._pending_time) + len(self._core._pending_formed)

    # ---------------------------------------------------------------------- world
    @property
    def pos(self) -> np.ndarray:
        """(n_slots, 3) float: true positions (m); rows of empty slots mean nothing."""
        return _ro(self._core.world.pos)

    @property
    def alive(self) -> np.ndarray:
        """(n_slots,) bool: slots holding an AR that was not destroyed."""
        return _ro(self._core.world.alive)

    @property
    def destroyed(self) -> np.ndarray:
        """(n_slots,) bool: slots whose AR was destroyed."""
        return _ro(self._core.world.destroyed)

    @property
    def sensing(self) -> np.ndarray:
        """(n_slots,) bool: ARs with the sensor on."""
        return _ro(self._core.world.sensing)

    @property
    def velocity(self) -> np.ndarray:
        """(n_slots, 3) float: the velocities of the last step's moves (the clipped commands
        under Eq. 10; the vehicles' velocities with ``dynamics="double-integrator"``)."""
        return _ro(self._core.world.velocity)

    @property
    def command(self) -> np.ndarray:
        """(n_slots, 3) float: the last step's commanded velocities after the max_speed clip
        (the velocity itself under Eq. 10, the velocity tracked with a vehicle's dynamics)."""
        veh = self._core.world.vehicle
        return _ro(self._core.world.velocity if veh is None else veh.command)

    @property
    def thrust(self) -> np.ndarray | None:
        """(n_slots, 3) float: the last step's thrust acceleration (m/s^2) with a vehicle's
        dynamics; None under Eq. (10), whose velocity changes at once."""
        veh = self._core.world.vehicle
        return None if veh is None else _ro(veh.thrust)

    @property
    def max_speed(self) -> np.ndarray:
        """(n_slots,) float: each AR's speed limit S_i (m/s)."""
        return _ro(self._core.world.max_speed)

    @property
    def path_length(self) -> np.ndarray:
        """(n_slots,) float: the distance each AR has travelled since the reset (m)."""
        return _ro(self._core.world.path_length)

    @property
    def moved(self) -> np.ndarray:
        """(n_slots,) bool: ARs that have moved since the reset."""
        return _ro(self._core.world.moved)

    @property
    def alive_idx(self) -> np.ndarray:
        """(n_alive,) int: the alive slots in increasing order."""
        return _ro(self._core.alive_idx)

    @property
    def n_alive(self) -> int:
        return len(self._core.alive_idx)

    @property
    def agents(self) -> list[str]:
        """The names of the alive ARs in slot order (a new list)."""
        return list(self.alive_names())

    def alive_names(self) -> list[str]:
        """The names of the alive ARs in slot order: one list, rebuilt only when the alive set
        changes (read it, do not modify it; :attr:`agents` is a copy)."""
        ver, names = self._names_of
        if ver != self._core.alive_version:
            names = [self.possible_agents[i] for i in self._core.alive_idx]
            self._names_of = (self._core.alive_version, names)
        return names

    @property
    def trails(self) -> list[np.ndarray]:
        """The positions of every step so far, (n_slots, 3) each (kept only with a ``render_mode``)."""
        return self._core.trails

    # --------------------------------------------------------------------- network
    @property
    def network(self) -> Network:
        """The neighbour graph of the alive ARs (a new object whenever its links may change)."""
        return self._core.network

    @property
    def hops_leader(self) -> np.ndarray:
        """(n_slots,) int: BFS hops to the leader (Section 4.1)."""
        return _ro(self._core.hops_leader)

    @property
    def parent_leader(self) -> np.ndarray:
        """(n_slots,) int: parents in the leader's BFS tree T."""
        return _ro(self._core.parent_leader)

    @property
    def hops_frontier(self) -> np.ndarray:
        """(n_slots,) int: BFS hops to the nearest frontierPt holder (Algorithm 1, line 6)."""
        return _ro(self._core.hops_frontier)

    @property
    def parent_frontier(self) -> np.ndarray:
        return _ro(self._core.parent_frontier)

    @property
    def nearest_holder(self) -> np.ndarray:
        """(n_slots,) int: the frontierPt holder each AR's frontier BFS reached first."""
        return _ro(self._core.nearest_holder)

    @property
    def seen_hops_leader(self) -> np.ndarray:
        """(n_slots,) int: the hop counts the ARs observe (the distributed BFS under message loss)."""
        return _ro(self._core.seen_hops_leader)

    @property
    def seen_hops_frontier(self) -> np.ndarray:
        return _ro(self._core.seen_hops_frontier)

    @property
    def connected_fraction(self) -> float:
        """The fraction of alive ARs in the leader's component."""
        return float(self._core.connected_fraction)

    @property
    def broadcast(self) -> np.ndarray:
        """(4,) float: the leader's velocity command and message of the last step (A4)."""
        return _ro(self._core.broadcast)

    @property
    def broadcast_missed(self) -> np.ndarray:
        """(n_slots,) bool: ARs that missed the last broadcast (``broadcast_loss``)."""
        return _ro(self._core.broadcast_missed)

    # ------------------------------------------------------- frontier and coverage
    @property
    def frontier_mask(self) -> np.ndarray:
        """(n_slots, Q) bool: which senseSphere points of each AR are frontierPts (Section 3.1)."""
        return _ro(self._core.frontier.frontier)

    @property
    def frontier_holders(self) -> np.ndarray:
        """(h,) int: the slots holding at least one frontierPt."""
        return _ro(self._core.frontier.holder_idx)

    @property
    def n_frontier(self) -> int:
        return int(self._core.frontier.n_frontier)

    @property
    def n_shape_pts(self) -> int:
        return int(self._core.frontier.n_shape_pts)

    @property
    def n_sensing(self) -> int:
        return int(self._core.n_sensing)

    @property
    def coverage(self) -> float:
        """The covered fraction of the shape's volume (a Monte Carlo estimate)."""
        return float(self._core.coverage.fraction)

    @property
    def coverage_stderr(self) -> float:
        return float(self._core.coverage.stderr)

    @property
    def coverage_samples(self) -> np.ndarray:
        """(M, 3) float: the points inside the shape the coverage is estimated on."""
        return _ro(self._core.coverage.samples)

    @property
    def covered(self) -> np.ndarray:
        """(M,) bool: the samples inside the sensing ball of a sensing AR."""
        return _ro(np.asarray(self._core.coverage.covered))

    def add_pre_event_hook(self, hook: Callable[[dict], None]) -> None:
        """Call ``hook(info)`` with a step's team info just before a timeline event applied on
        formation changes the world in that step (a recorder scores the formation there)."""
        if not callable(hook):
            raise TypeError(f"hook must be callable, got {type(hook).__name__}")
        self._core.pre_event_hooks.append(hook)
