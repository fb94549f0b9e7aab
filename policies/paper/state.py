"""The state the paper's phase units share: settings, the ARs' memories, one step's context."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import numpy as np

from swarm_env.geometry import sample_interior

from ..phases import leader_sees_shape

__all__ = ["LEADER", "Role", "Settings", "Memory", "Step", "LeaderShape"]

LEADER = 0
"""Slot of the leader u_1."""


class Role(IntEnum):
    """Role of an AR in the coordinator's memory."""

    NEW = 0
    """Not yet in the tree T: a new AR, or a spare sent back to the leader."""
    REST = 1
    """At the leader after the rendezvous: a candidate ``u_i`` of Algorithm 1."""
    DEPLOYED = 2
    """Sensor on, holding its post (Algorithm 2, EnableSensor)."""
    WAIT = 3
    """In the rendezvous, waiting for its descendants in T to meet it."""
    MOVE = 4
    """In the rendezvous, visiting its ancestors (Eq. 8)."""
    MOVER = 5
    """The ``u_i`` of Algorithm 1 travelling to its frontierPt."""
    FOLLOW = 6
    """Following the leader while it approaches the shape."""
    REJOIN = 7
    """Cut off from the leader's network by failures, on its way back."""
    LEADER = 8
    """The leader u_1."""


@dataclass(frozen=True)
class Settings:
    """The controller's parameters for one episode: the constructor's choices and the env's values.

    Distances are metres, speeds m/s, ``dt`` seconds; see :class:`~policies.paper.PaperPolicy`
    for how each default is derived.
    """

    point_choice: str
    holder_choice: str
    tree_parent: str
    lookahead: bool
    leader_speed: float
    flock_gain: float
    r_sc: float
    dt: float
    sigma: float
    eps: float
    s1: float
    arrive_tol: float
    margin: float
    safe_margin: float
    waypoint_tol: float
    rendezvous_tol: float
    r_safe: float
    flock_slack: float
    dirs: np.ndarray
    n: int


@dataclass
class Memory:
    """What the ARs remember, by slot (the policy object plays all their memories).

    Attributes
    ----------
    role : (n,) int8
        :class:`Role` of each AR.
    alive : (n,) bool
        The ARs present this step.
    gk : (n, 3) float
        Known global positions (valid where ``anchored``).
    anchored : (n,) bool
        ARs standing still since ``gk`` was recorded: others may localise from them.
    est : (n, 3) float
        Estimated positions of moving ARs.
    last_v : (n, 3) float
        Each AR's command of the previous step (m/s), for dead reckoning.
    deploy_anchor : (n,) int
        The ``u_f`` each deployed AR was placed from (-1: none).
    deploy_order : (n,) int
        Rank of each AR's deployment (for ``holder_choice="oldest"``).
    g_leader : (3,) float
        The leader's global position (A4).
    n_moved, n_deployed_total : int
        ARs placed since the last shape change, and ever.
    """

    role: np.ndarray
    alive: np.ndarray
    gk: np.ndarray
    anchored: np.ndarray
    est: np.ndarray
    last_v: np.ndarray
    deploy_anchor: np.ndarray
    deploy_order: np.ndarray
    g_leader: np.ndarray = field(default_factory=lambda: np.zeros(3))
    n_moved: int = 0
    n_deployed_total: int = 0

    @classmethod
    def empty(cls, n: int) -> Memory:
        """The memories of ``n`` slots before the first step."""
        return cls(role=np.full(n, Role.NEW, dtype=np.int8), alive=np.zeros(n, dtype=bool),
                   gk=np.zeros((n, 3)), anchored=np.zeros(n, dtype=bool), est=np.zeros((n, 3)),
                   last_v=np.zeros((n, 3)), deploy_anchor=np.full(n, -1, dtype=np.intp),
                   deploy_order=np.full(n, np.iinfo(np.int64).max, dtype=np.int64))

    def forget_deployments(self) -> None:
        """A new shape: no AR holds a post any more (Section 6.1.2)."""
        self.n_moved = 0
        self.deploy_anchor[:] = -1
        self.deploy_order[:] = np.iinfo(np.int64).max

    def rows(self, step: Step, mask: np.ndarray) -> np.ndarray:
        """Rows of the alive ARs selected by a (n_slots,) mask."""
        return step.row_of[np.flatnonzero(mask & self.alive)]

    def track(self, slots: np.ndarray, measured: np.ndarray, ok: np.ndarray, dt: float) -> np.ndarray:
        """Estimated positions of moving ARs: ``measured`` where ``ok``, else dead-reckoned.

        Parameters
        ----------
        slots : (m,) int
        measured : (m, 3) float
            Positions localised from measurements this step.
        ok : (m,) bool
            Whether each AR measured a localised AR.
        dt : float

        Returns
        -------
        est : (m, 3) float
            Also stored in :attr:`est`.
        """
        e = np.where(ok[:, None], measured, self.est[slots] + self.last_v[slots] * dt)
        self.est[slots] = e
        return e

    def any_alive(self, *roles: Role) -> bool:
        """Whether any alive AR has one of ``roles``."""
        return bool(np.any(self.alive & np.isin(self.role, roles)))


@dataclass
class Step:
    """One step's context: the observations, the rows of the ARs and the commands being written.

    Attributes
    ----------
    obs : dict of str to (m, ...) float32
        Stacked observations, one row per alive AR.
    ids : (m,) int
        Slot of each row.
    row_of : (n,) int
        Row of each slot (-1: absent).
    velocity : (m, 3) float
        Commanded velocities, m/s (written by the units).
    sensor : (m,) float
        Sensor commands: +1 on, -1 off, 0 keep.
    index : int
        Steps since the episode began.
    events : list of (int, str)
        The controller's log, where :meth:`note` writes.
    message : float
        The leader's broadcast (> 0.5: flock).
    """

    obs: dict[str, np.ndarray]
    ids: np.ndarray
    row_of: np.ndarray
    velocity: np.ndarray
    sensor: np.ndarray
    index: int
    events: list[tuple[int, str]]
    message: float = 0.0

    def note(self, text: str) -> None:
        """Log an event of this step."""
        self.events.append((self.index, text))

    @property
    def own(self) -> np.ndarray:
        """(m, 6) float32: every AR's ``self`` observation (hop counts, sensor, S_i, ...)."""
        return self.obs["self"]


@dataclass
class LeaderShape:
    """The user's shape as the leader knows it (A4), with the approach's sample of its interior."""

    shape: Any
    version: int
    rng: np.random.Generator
    samples: np.ndarray | None = None

    def update(self, shape: Any, version: int) -> None:
        """The user gave a new shape."""
        self.shape, self.version, self.samples = shape, version, None

    def sees(self, p: np.ndarray, settings: Settings) -> bool:
        """Whether the leader at ``p`` has a shapePt in its senseSphere, or is in the shape."""
        return leader_sees_shape(self.shape, p, settings.r_sc, settings.dirs)

    def nearest_interior(self, p: np.ndarray) -> np.ndarray:
        """The nearest to ``p`` of 2048 quasi-random interior points of the shape."""
        if self.samples is None:
            self.samples = sample_interior(self.shape, 2048, self.rng)
        return self.samples[np.argmin(np.linalg.norm(self.samples - p, axis=1))]
