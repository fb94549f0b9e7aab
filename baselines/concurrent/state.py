"""The state the concurrent controller's units share: ranges, the plan, the shape, one step."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.sparse import coo_matrix
from scipy.spatial import cKDTree

from swarm_env.geometry import sample_interior
from swarm_env.schema import SELF

from ...policies.phases import leader_sees_shape
from .._common import localise

__all__ = ["Ranges", "Plan", "ShapeView", "PlanUnit", "Step", "Legs", "Offers", "graph"]


def graph(points: np.ndarray, radius: float, strict: bool) -> coo_matrix:
    """Symmetric distance-weighted graph of the points closer than ``radius``."""
    n = len(points)
    if n < 2:
        return coo_matrix((n, n))
    pairs = cKDTree(points).query_pairs(radius, output_type="ndarray")
    w = np.linalg.norm(points[pairs[:, 0]] - points[pairs[:, 1]], axis=1)
    keep = w < radius if strict else w <= radius
    pairs, w = pairs[keep], w[keep] + 1e-9  # zero weights would read as missing edges
    return coo_matrix((np.concatenate([w, w]), (np.concatenate([pairs[:, 0], pairs[:, 1]]),
                                                np.concatenate([pairs[:, 1], pairs[:, 0]]))),
                      shape=(n, n))


@dataclass(frozen=True)
class Ranges:
    """The episode's distances (metres) and rules; see :class:`~baselines.concurrent.ConcurrentPolicy`.

    Attributes
    ----------
    r : float
        ``r_sc``.
    dt : float
    tol : float
        ``arrive_tol``.
    r_place, r_claim, r_link, r_route, r_hold, r_follow : float
        Target distance from the holder; claim radius; a mover's reach from its
        anchor (``r_place + tol``); longest backbone leg (``2 (r_place - tol)``);
        how far noise may carry a mover from its anchor (halfway from ``r_link``
        to ``r_sc``); a train's link length.
    eps, eps_stop : float
        ``rendezvous_eps`` and where a gathering AR stops (``0.75 eps``).
    dirs : (q, 3) float
        The senseSphere's unit directions.
    n_slots : int
    selection : str
    leader_speed, widen : float
    patience : int
    """

    r: float
    dt: float
    tol: float
    r_place: float
    r_claim: float
    r_link: float
    r_route: float
    r_hold: float
    r_follow: float
    eps: float
    eps_stop: float
    dirs: np.ndarray
    n_slots: int
    selection: str
    leader_speed: float
    widen: float
    patience: int


@dataclass
class Plan:
    """The plan of placements, by slot (one broadcast per claim).

    A pending mover's target is ``holder``'s position plus ``offset``; ``qdir`` is
    the claimed frontierPt of the holder.

    Attributes
    ----------
    holder, qdir : (n,) int
    offset : (n, 3) float
    depth : (n,) int
        Placements between a pending AR and a deployed AR.
    approach : (n,) int
        Steps each mover has spent near its target.
    pending, deployed : (n,) bool
    claimed : set of (int, int)
        The claimed (holder, frontierPt) pairs.
    n_claims : int
        ARs sent to a frontierPt so far.
    """

    holder: np.ndarray
    offset: np.ndarray
    qdir: np.ndarray
    depth: np.ndarray
    approach: np.ndarray
    pending: np.ndarray
    deployed: np.ndarray
    claimed: set[tuple[int, int]] = field(default_factory=set)
    n_claims: int = 0

    @classmethod
    def empty(cls, n: int) -> Plan:
        """No claims yet, for ``n`` slots."""
        return cls(holder=np.full(n, -1, dtype=np.intp), offset=np.zeros((n, 3)),
                   qdir=np.full(n, -1, dtype=np.intp), depth=np.zeros(n, dtype=np.intp),
                   approach=np.zeros(n, dtype=np.int64), pending=np.zeros(n, dtype=bool),
                   deployed=np.zeros(n, dtype=bool))

    def key(self) -> tuple[bytes, bytes]:
        """Changes whenever the deployed or pending ARs do."""
        return self.deployed.tobytes(), self.pending.tobytes()

    def forget_lost(self, present: np.ndarray) -> None:
        """Drop claims whose mover or (pending) holder is gone (failures).

        A deployed AR that is destroyed gives its claim back too: the frontierPt
        it covered is a frontierPt of its holder again, and a claim left in
        ``claimed`` would keep it from ever being offered (nobody would come).
        """
        gone = np.flatnonzero(~present & ~self.pending & (self.holder >= 0))
        for m in gone:
            self.claimed.discard((int(self.holder[m]), int(self.qdir[m])))
            self.holder[m] = -1
        while True:
            movers = np.flatnonzero(self.pending)
            h = self.holder[movers]
            lost = ~present[movers] | ~(present[h] | self.pending[h])
            if not np.any(lost):
                return
            for m in movers[lost]:
                self.pending[m] = False
                self.claimed.discard((int(self.holder[m]), int(self.qdir[m])))
                self.holder[m] = -1

    def release_landed(self) -> None:
        """Keep only the claims of pending ARs: a frontierPt still there after its claimer
        landed (or was lost) is offered again at the next round."""
        movers = np.flatnonzero(self.pending)
        self.claimed = {(int(self.holder[m]), int(self.qdir[m])) for m in movers}

    def node_positions(self, slots: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """(n_slots, 3): actual positions of present ARs, targets of pending ones."""
        node = np.full((len(self.pending), 3), np.nan)
        node[slots] = pos
        pend = np.flatnonzero(self.pending)
        # Holders are shallower than their claimers: resolve level by level.
        for level in np.unique(self.depth[pend]):
            m = pend[self.depth[pend] == level]
            node[m] = node[self.holder[m]] + self.offset[m]
        return node


class ShapeView:
    """The shape as the ARs know it (Section 3.1, A4), and the leader's sample of it.

    Parameters
    ----------
    env : LeaderContext
        Read for ``env.shape`` only.
    ranges : Ranges
    gain_samples : int
        Size of the quasi-random sample of the shape that measures covered volume.
    """

    def __init__(self, env: Any, ranges: Ranges, gain_samples: int):
        self.env, self.ranges = env, ranges
        self.samples = sample_interior(env.shape, gain_samples, np.random.default_rng(0))
        self._inside: dict[bytes, np.ndarray] = {}

    def inside(self, target: np.ndarray) -> np.ndarray:
        """(q,) bool: senseSphere points of a future AR at ``target`` inside the shape (cached)."""
        key = target.tobytes()
        hit = self._inside.get(key)
        if hit is None:
            hit = self._inside[key] = self.env.shape.contains(target + self.ranges.r * self.ranges.dirs)
        return hit

    def seen_from(self, p: np.ndarray) -> bool:
        """Whether an AR at ``p`` has a shapePt in its senseSphere, or is in the shape."""
        return leader_sees_shape(self.env.shape, p, self.ranges.r, self.ranges.dirs)


class PlanUnit:
    """A part of the formation phase: it works on the shared plan of placements.

    Parameters
    ----------
    ranges : Ranges
    plan : Plan
    shape : ShapeView
    """

    def __init__(self, ranges: Ranges, plan: Plan, shape: ShapeView):
        self.ranges, self.plan, self.shape = ranges, plan, shape


@dataclass
class Step:
    """One step's context, rows in the order of the observations.

    Built by :meth:`observe`; the units write the commands ``velocity`` and ``sensor``.

    Attributes
    ----------
    obs : dict of str to (n, ...) float32
        The observations, stacked over the ARs present.
    slots : (n,) int
        Each row's slot.
    pos : (n, 3) float
        Localised positions (Theorem 2); valid where ``ok``.
    ok : (n,) bool
        Connected to the leader, hence localised.
    sensing : (n,) bool
    step_len : (n,) float
        ``S_i dt``, metres.
    lead : int
        The leader's row.
    velocity : (n, 3) float
        Commands as fractions of S_i (written by the units).
    sensor : (n,) float
        +1 on, -1 off, 0 keep.
    """

    obs: dict[str, np.ndarray]
    slots: np.ndarray
    pos: np.ndarray
    ok: np.ndarray
    sensing: np.ndarray
    step_len: np.ndarray
    lead: int
    velocity: np.ndarray
    sensor: np.ndarray

    @classmethod
    def observe(cls, obs: dict[str, np.ndarray], slots: np.ndarray, dt: float) -> Step | None:
        """The context of a step with these observations; None when the leader is not among them.

        Every AR connected to the leader is localised by chaining the measured
        vectors of the tree T from it (Theorem 2, :func:`baselines._common.localise`).
        """
        lead_rows = np.flatnonzero(obs["self"][:, SELF.is_leader] > 0.5)
        if len(lead_rows) == 0:
            return None
        pos, ok = localise(obs, slots)
        n = len(slots)
        return cls(obs=obs, slots=slots, pos=pos, ok=ok, sensing=obs["self"][:, SELF.sensing] > 0.5,
                   step_len=obs["self"][:, SELF.max_speed].astype(np.float64) * dt,
                   lead=int(lead_rows[0]), velocity=np.zeros((n, 3)), sensor=np.zeros(n))

    def backbone_rows(self, plan: Plan) -> np.ndarray:
        """Rows of the ARs that stand still: deployed, or idle (no claim)."""
        return np.flatnonzero(self.ok & (self.sensing | ~plan.pending[self.slots]))

    def deployed_rows(self) -> np.ndarray:
        """Rows of the localised ARs whose sensor is on."""
        return np.flatnonzero(self.sensing & self.ok)


@dataclass
class Legs:
    """This step's movers and their legs; arrays over the movers unless noted.

    Attributes
    ----------
    movers : (m,) int
        Slots of the pending ARs that are localised.
    rows : (m,) int
        Their rows.
    bb_pos : (b, 3) float
        Positions of the backbone ARs (those standing still).
    x, t, goal : (m, 3) float
        Position, target and this step's goal.
    ends : (m, b) bool
        The backbone ARs within ``r_link`` of each goal's target (else the nearest one).
    final : (m,) bool
        A backbone AR is within ``r_link`` of the target: the goal is the target.
    wait : (m,) bool
        Not ``final``: the goal is where the mover waits, near the backbone.
    euclid_x : (m, b) float
        Distance to every backbone AR.
    anchor : (m,) int
        Index (in ``bb_pos``) of each mover's anchor.
    at_end : (m,) bool
        The anchor is an end of the goal: the mover flies straight to it.
    """

    movers: np.ndarray
    rows: np.ndarray
    bb_pos: np.ndarray
    x: np.ndarray
    t: np.ndarray
    goal: np.ndarray
    ends: np.ndarray
    final: np.ndarray
    wait: np.ndarray
    euclid_x: np.ndarray | None = None
    anchor: np.ndarray | None = None
    at_end: np.ndarray | None = None


@dataclass
class Offers:
    """The offered frontierPts, as parallel arrays.

    Attributes
    ----------
    holder : (k,) int
        Holder key: a slot, or ``n_slots + j`` for the j-th claim of this round.
    hpos : (k, 3) float
        The holder's position (its target if pending).
    hdep : (k,) float
        Its hops from the leader (``selection="bfs"``) plus its placement depth.
    q : (k,) int
        The frontierPt's senseSphere direction.
    f : (k, 3) float
        The frontierPt.
    """

    holder: np.ndarray
    hpos: np.ndarray
    hdep: np.ndarray
    q: np.ndarray
    f: np.ndarray

    def keep(self, mask: np.ndarray) -> None:
        """Keep only the offers where ``mask``."""
        self.holder, self.hpos, self.hdep, self.q, self.f = (
            self.holder[mask], self.hpos[mask], self.hdep[mask], self.q[mask], self.f[mask])

    def add(self, key: int, pos: np.ndarray, depth: float, q: np.ndarray, f: np.ndarray) -> None:
        """Offer the frontierPts ``q`` (points ``f``) of one holder at ``pos``."""
        m = len(q)
        self.holder = np.concatenate([self.holder, np.full(m, key)])
        self.hpos = np.concatenate([self.hpos, np.broadcast_to(pos, (m, 3))])
        self.hdep = np.concatenate([self.hdep, np.full(m, depth)])
        self.q = np.concatenate([self.q, q])
        self.f = np.concatenate([self.f, f])
