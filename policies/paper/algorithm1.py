"""Algorithm 1 of the paper: the resting ARs ``u_N -> u_2`` are sent to frontierPts one at a time."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from swarm_env.schema import PARENT, SELF

from ..phases import Phase
from .rejoin import Rejoin
from .rendezvous import Rendezvous
from .state import LEADER, Memory, Role, Settings, Step

__all__ = ["Trip", "Algorithm1", "frontier_holders"]


def frontier_holders(obs: dict[str, np.ndarray]) -> np.ndarray:
    """(rows,) bool: sensing ARs holding a frontierPt, in reach of the leader (BFS, Section 4.1)."""
    s = obs["self"]
    return (s[:, SELF.hops_frontier] == 0) & (s[:, SELF.sensing] > 0.5) & (s[:, SELF.hops_leader] >= 0)


@dataclass
class Trip:
    """The travel of the current ``u_i`` of Algorithm 1 (the leader's token, A4).

    Attributes
    ----------
    mover : int or None
        Slot of ``u_i``; None while nobody travels.
    path : (p,) int
        Path ARs from ``u_i`` to ``u_f`` (the last one).
    path_pts : (p, 3) float
        Their positions (they stand still while ``u_i`` travels).
    step_ok : (p,) bool
        Whether the element after each path AR (the next AR, or ``f_{u_i}``) lies
        within ``r_safe`` of it, so that it may be headed for early.
    widx : int
        Index of the path AR being headed for.
    final : bool
        On the last edge, from ``u_f`` to ``f_{u_i}``.
    u_f : int
        The frontierPt holder ``u_i`` goes to.
    target : (3,) float
        Where ``u_i`` switches its sensor on: ``margin`` inside ``r_sc`` of ``u_f``
        towards the chosen frontierPt.
    """

    mover: int | None = None
    path: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.intp))
    path_pts: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    step_ok: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    widx: int = 0
    final: bool = False
    u_f: int = -1
    target: np.ndarray = field(default_factory=lambda: np.zeros(3))


class Algorithm1:
    """Phase :attr:`Phase.FORM`: Algorithm 1 (and Algorithm 3, which reuses its loop).

    The leader switches its sensor on first (line 3); then the resting ARs
    ``u_N -> u_2`` are sent one at a time (lines 2, 4-5 and 16-17). Each finds
    the frontierPt holder ``u_f`` at the smallest hop distance (lines 6 and 10)
    and a frontierPt ``f_{u_i}`` of it (line 11), tracks the path to ``u_f``
    with Eq. (8), then the edge to ``f_{u_i}`` (line 12), and switches its
    sensor on on arrival (lines 13-14: EnableSensor, Algorithm 2). The loop
    ends when no frontierPt is detected (lines 7-9) or no resting AR is left.

    Parameters
    ----------
    settings : Settings
    memory : Memory
    rendezvous : Rendezvous
        Gathers new ARs at the leader before the loop goes on.
    rejoin : Rejoin
        Marks the deployed ARs that failures cut off.
    rng : numpy.random.Generator
        For ``point_choice="random"``.
    """

    def __init__(self, settings: Settings, memory: Memory, rendezvous: Rendezvous, rejoin: Rejoin,
                 rng: np.random.Generator):
        self.cfg, self.mem, self.rendezvous, self.rejoin, self.rng = (settings, memory, rendezvous,
                                                                      rejoin, rng)
        self.trip = Trip()

    def step(self, step: Step) -> Phase:
        """Lines 3-17 of Algorithm 1 for one step: pick ``u_i`` if none travels, move it."""
        lead_row = step.row_of[LEADER]
        if step.own[lead_row, SELF.sensing] < 0.5:
            step.sensor[lead_row] = 1.0  # Algorithm 1, line 3
            return Phase.FORM
        if self.trip.mover is None:
            self.rejoin.mark_cut_off(step)
            if self.mem.any_alive(Role.NEW):
                return self.rendezvous.regroup(step)
            if not self._next_mover(step):
                step.note("formation complete")
                return Phase.DONE
        self._advance(step)
        return Phase.FORM

    def on_deaths(self, step: Step, died: np.ndarray) -> None:
        """A failure killed ``u_i`` (nobody travels), or its path or ``u_f`` (plan again)."""
        trip = self.trip
        if trip.mover is None:
            return
        if died[trip.mover]:
            trip.mover = None
        elif np.any(died[trip.path]) or died[trip.u_f]:
            self._plan(step, trip.mover, replan=True)

    def _next_mover(self, step: Step) -> bool:
        """Hand the turn to the highest-numbered resting AR (lines 4 and 16, u_N -> u_2), plan its path."""
        if not np.any(frontier_holders(step.obs)):
            return False  # Algorithm 1, line 7: no frontierPt detected
        spares = np.flatnonzero(self.mem.alive & (self.mem.role == Role.REST))
        if len(spares) == 0:
            return False  # i reached 1: no AR left
        return self._plan(step, int(spares.max()), replan=False)

    def _path_bfs(self, step: Step, mover: int) -> list[int]:
        """The frontier BFS's path from ``u_i`` to the holder it leads to (``parents_id[1]``)."""
        own, row_of, parents = step.own, step.row_of, step.obs["parents_id"]
        path: list[int] = []
        p = int(parents[row_of[mover], PARENT.frontier])
        while p >= 0 and len(path) <= self.cfg.n:
            path.append(p)
            rp = row_of[p]
            if own[rp, SELF.hops_frontier] == 0:
                break
            p = int(parents[rp, PARENT.frontier])
        if not path or own[row_of[path[-1]], SELF.hops_frontier] != 0:
            return []
        return path

    def _path_tree(self, step: Step) -> list[int]:
        """The tree T's path from the leader down to the holder ``holder_choice`` picks.

        Among the holders with the fewest hops to the leader (``u_i`` starts within
        eps of it), the nearest to the leader (``"nearest"``) or the earliest
        deployed (``"oldest"``).
        """
        own, row_of, mem = step.own, step.row_of, self.mem
        hold = np.flatnonzero((own[:, SELF.hops_frontier] == 0) & (own[:, SELF.sensing] > 0.5))
        hops = own[hold, SELF.hops_leader]
        ok = hops >= 0
        hold, hops = hold[ok], hops[ok]
        if not len(hold):
            return []
        cand = step.ids[hold[hops == hops.min()]]
        if self.cfg.holder_choice == "nearest":
            f = int(cand[np.argmin(np.linalg.norm(mem.gk[cand] - mem.g_leader, axis=1))])
        else:
            f = int(cand[np.argmin(mem.deploy_order[cand])])
        chain = [f]
        while chain[-1] != LEADER and len(chain) <= self.cfg.n:
            chain.append(int(step.obs["parents_id"][row_of[chain[-1]], PARENT.leader]))
            if chain[-1] < 0:
                return []
        return chain[::-1]

    def _plan(self, step: Step, mover: int, replan: bool) -> bool:
        """Find u_f (Algorithm 1, lines 6 and 10), the path to it and f_{u_i} (line 11).

        ``replan``: the travelling ``u_i`` lost a path AR or ``u_f``; it follows the
        frontier BFS from where it is, or goes back to the leader as a spare.
        """
        cfg, mem, trip = self.cfg, self.mem, self.trip
        if cfg.holder_choice == "bfs" or replan:
            path = self._path_bfs(step, mover)
        else:
            path = self._path_tree(step)
        if not path or not np.all(mem.anchored[path]):
            if replan:
                # No holder in reach from here: go back to the leader and wait as a spare.
                trip.mover = None
                mem.role[mover] = Role.NEW
                mem.anchored[mover] = False
            return False
        f = path[-1]
        row_f = step.row_of[f]
        qs = np.flatnonzero(step.obs["frontier_mask"][row_f] > 0.5)
        rel = step.obs["frontier_rel"][row_f, qs].astype(np.float64)
        q = self._choose_point(rel, f)
        trip.mover = mover
        if not replan:
            mem.role[mover] = Role.MOVER
            mem.anchored[mover] = False
            mem.est[mover] = mem.gk[mover]
        trip.path = np.asarray(path, dtype=np.intp)
        trip.widx = 0
        trip.final = False
        trip.u_f = f
        trip.target = mem.gk[f] + rel[q] * ((cfg.r_sc - cfg.margin) / cfg.r_sc)
        # Path ARs stand still while u_i travels: their positions and which of them lie within
        # r_safe of the previous one (so the next one can be headed for early) are fixed.
        trip.path_pts = mem.gk[trip.path].copy()
        nxt = np.vstack([trip.path_pts[1:], trip.target[None]])
        trip.step_ok = np.linalg.norm(nxt - trip.path_pts, axis=1) < cfg.r_safe
        return True

    def _choose_point(self, rel: np.ndarray, f: int) -> int:
        """Index into ``rel`` (u_f's frontierPts, (q, 3)) of ``f_{u_i}`` (line 11)."""
        cfg, mem = self.cfg, self.mem
        rule = cfg.point_choice
        if rule == "first" or len(rel) == 1:
            return 0
        if rule == "random":
            return int(self.rng.integers(len(rel)))
        if rule in ("nearest_leader", "farthest_leader"):
            d = np.linalg.norm(mem.gk[f] + rel - mem.g_leader, axis=1)
            return int(np.argmin(d) if rule == "nearest_leader" else np.argmax(d))
        # most_cover: the placement that makes the most of u_f's frontierPts vanish.
        place = rel * ((cfg.r_sc - cfg.margin) / cfg.r_sc)
        d2 = np.sum((place[:, None, :] - rel[None, :, :]) ** 2, axis=2)
        return int(np.argmax((d2 <= cfg.r_sc ** 2).sum(axis=1)))

    def _localise_mover(self, step: Step, row: int, slot: int) -> np.ndarray:
        """``u_i``'s position from measured localised ARs (A1), else dead-reckoned."""
        obs, mem = step.obs, self.mem
        ids = np.concatenate((obs["close_id"][row], obs["parents_id"][row])).astype(np.intp)
        ok = ids >= 0
        ok &= mem.anchored[ids]
        if ok.any():
            rel = np.concatenate((obs["close_rel"][row], obs["parents_rel"][row]))[ok]
            e = (mem.gk[ids[ok]] - rel).sum(axis=0) / len(rel)
        else:
            e = mem.est[slot] + mem.last_v[slot] * self.cfg.dt
        mem.est[slot] = e
        return e

    def _advance(self, step: Step) -> None:
        """Line 12: one step of ``u_i`` along its path (Eq. 8), then to ``f_{u_i}``; lines 13-14 there."""
        cfg, trip = self.cfg, self.trip
        m = trip.mover
        row = step.row_of[m]
        e = self._localise_mover(step, row, m)
        pts = trip.path_pts
        n_path = len(pts)
        dist = np.sqrt(((pts - e) ** 2).sum(axis=1))
        if not trip.final:
            if dist[trip.widx] < cfg.waypoint_tol:
                # Met the current path AR: on to the next one, or the edge to f_{u_i}.
                trip.widx += 1
            if cfg.lookahead and trip.widx < n_path:
                # Anchor: the furthest path AR already within r_safe. Heading for the element
                # after it keeps the AR inside the anchor's r_safe ball when that element is
                # inside it too (the ball is convex); otherwise head for the anchor itself.
                near = np.flatnonzero(dist[max(trip.widx - 1, 0):] < cfg.r_safe)
                if len(near):
                    a = int(near[-1]) + max(trip.widx - 1, 0)
                    trip.widx = max(trip.widx, a + 1 if trip.step_ok[a] else a)
            trip.final = trip.widx >= n_path
            trip.widx = min(trip.widx, n_path - 1)
        goal = trip.target if trip.final else pts[trip.widx]
        gap = goal - e
        d = float(np.sqrt(gap @ gap))
        if trip.final and d < cfg.arrive_tol and self._lands(step, row, m, e):
            return
        smax = float(step.own[row, SELF.max_speed])
        speed = d / cfg.dt
        step.velocity[row] = gap / cfg.dt * (smax / speed if speed > smax else 1.0)

    def _lands(self, step: Step, row: int, m: int, e: np.ndarray) -> bool:
        """EnableSensor (Algorithm 2, lines 1-2) if strictly inside ``r_sc - margin / 4`` of ``u_f``."""
        cfg, mem, trip = self.cfg, self.mem, self.trip
        edge = e - mem.gk[trip.u_f]
        if float(np.sqrt(edge @ edge)) >= cfg.r_sc - 0.25 * cfg.margin:
            return False
        step.sensor[row] = 1.0
        mem.role[m] = Role.DEPLOYED
        mem.anchored[m] = True
        mem.gk[m] = e  # Theorem 2: localised from u_f's position and the measured vector
        mem.deploy_anchor[m] = trip.u_f
        mem.n_deployed_total += 1
        mem.deploy_order[m] = mem.n_deployed_total
        mem.n_moved += 1
        trip.mover = None
        return True
