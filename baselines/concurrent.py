"""Many ARs at once: the paper's guarantees with concurrent moves.

Kim's Algorithm 1 moves one AR at a time: u_i leaves only after u_{i+1} has
switched its sensor on, so the time to cover the shape is the *sum* of the
movers' trips. This controller keeps what makes that algorithm safe -- a
connected network at every step, one leader with global coordinates, coverage
certified by the absence of frontierPts (Theorem 1), local measurements only --
but every AR that has a job travels at once, so the time is about the
*longest* single trip.

The stationary backbone
-----------------------
The paper first gathers every AR at the leader (Section 4.2) so that a mover
leaving disconnects nobody. Here that role is played by the *backbone*: every
AR that stands still -- the deployed ARs (sensor on, they hold station) and
the idle ARs not given a job. Standing ARs feel no process noise (Eq. 10 acts
on maneuvering ARs), so the links between them never change. Two rules keep
the network connected at every step:

* an idle AR becomes a mover only if the backbone stays connected without it
  (it is not an articulation point of the backbone's neighbour graph, jointly
  for a batch) and every mover keeps a backbone AR within ``r_link``;
* a mover stays within ``r_link = r_place + arrive_tol`` of a backbone AR, its
  *anchor* (or follows its holder, see Trains below), so it is that AR's
  neighbour with ``r_sc - r_link`` (4.5 noise standard deviations by default)
  to spare. It travels by straight legs inside
  its anchor's ball: a segment stays within ``max(|x - a|, |y - a|)`` of any
  point ``a``, so a leg between two points of a ball never leaves it.

A mover's *goal* is its target once a backbone AR is within ``r_link`` of it
(the target's holder once deployed, or an idle AR nearby); until then it is
the point nearest the target of the ball ``B(b, r_place - arrive_tol)`` of the
backbone AR ``b`` nearest the target, where the mover waits. The backbone ARs
within ``r_link`` of the goal are its *ends*. The mover's anchor is the backbone
AR within reach with the shortest route (through backbone ARs at most
``2 (r_place - arrive_tol)`` apart) to an end; from an end it flies straight to
the goal, otherwise to the point of ``B(anchor, r_place) ∩ B(next,
r_place - arrive_tol)`` nearest its target (``next``: the following AR on the
route), where ``next`` becomes its anchor. Legs are therefore nearly straight.

Trains. A mover whose target hangs from a still-pending holder need not wait:
it may follow that holder, heading for the point nearest its target within
``r_follow = r_sc - 4.5 sqrt(2) N`` of the holder's commanded next position
(both ends of that link feel noise), as long as the step ends there or within
``r_link`` of a backbone AR. A chain of placements then travels as one train
-- each link kept, the tail anchored to the backbone -- and the last AR of a
chain arrives about when a straight flight would bring it. A follower beyond
``r_hold`` of the backbone hangs on its holder's link alone: the holder brakes
when its step would stretch that link, and the follower closes in on it
rather than turn back (without that, on shapes the leader starts outside of,
a holder that turned or a follower routed back cut the follower off).

By default (``rendezvous=None``) the ARs start from where Eq. (9) deployed
them if the leader's senseSphere already holds a shapePt; otherwise, or with
``rendezvous=True``, they first rendezvous at the leader (Section 4.2, all at
once: straight at full speed, stopping within ``0.75 epsilon``; equal-speed
motion towards a common point never lengthens a link) while the leader creeps
towards the shape. Eq. (7) then holds at one instant and from there on only
movers move. Without the rendezvous the idle ARs never move at all, so the
ARs that maneuver are exactly the ones sent to a frontierPt.

Claims: the plan of placements
------------------------------
As in Algorithm 1, an AR is sent to a frontierPt of a deployed AR, at
``r_place = r_sc - place_margin`` from it along the frontierPt's direction.
All the free frontierPts are claimed in one planning round: a claim creates a
*pending* AR at its target; frontierPts within ``claim_radius`` of a pending
target are no longer offered (they will be covered), and the pending AR's own
future frontierPts -- points of its senseSphere inside the shape that nobody
covers or will cover -- are offered at once. One round thus lays out the tree
of placements that Algorithm 1 builds one arrival at a time. Which offered
frontierPt is claimed next: as in Algorithm 1, one of the holder fewest hops
from the leader (``selection="bfs"``, default), the one whose ball covers the
most uncovered shape volume first (volume on a fixed quasi-random sample of
the shape); or the most volume regardless of hops (``"gain"``). The claims of
a round go to idle ARs by a min-cost assignment on the fourth power of the
straight-line distance (close to minimising the longest trip). A round runs
whenever the deployed or pending ARs changed and idle ARs are left.

Landing. At its target a mover switches its sensor on (Algorithm 2) once it
is within ``arrive_tol`` -- widening, up to ``widen`` times, with every step
spent near the target, because the last metres are a random walk (a 1 m step
against 1 m of noise per axis). A landing off the exact target could uncover
a point the plan counted as covered by it and reveal a frontierPt only after
it lands, far from the idle ARs, so a landing is accepted only if every point
entrusted to the AR is still covered and its own frontierPts are those it
would have had at the target (:meth:`ConcurrentPolicy._landing_ok`); the last
steps aim at the point near the target with the most slack for the entrusted
points. After ``patience`` steps near the target any landing is accepted.

What an AR knows, and from which assumption
-------------------------------------------
* Positions: every AR connected to the leader is localised by chaining the
  relative vectors of the spanning tree T from the leader (Theorem 2's
  deduction; :func:`baselines._common.localise`). Steering by the difference
  of two localised positions is steering by the relative vector to a closeAR
  (A1); the env's closeAR list is cut at ``k_close`` entries, chaining gives
  the same vector for any AR. A mover cut off from the leader (never seen in
  our runs) closes in on its nearest sensing closeAR, measured directly.
* frontierPts of deployed ARs (A2, ``frontier_mask``) and every AR's sensor
  state (``self``).
* The shape: localised ARs test points of their own future senseSphere
  (Section 3.1: the leader sends the shape); the leader's coverage-volume
  sample (A4).
* Claims, the backbone graph, its articulation points and shortest routes:
  one broadcast per claim, like the frontierPt "disappearance" broadcast of
  Section 4.3 (the leader also reaches every AR directly, A4); articulation
  points and shortest paths have distributed algorithms on the same one-hop
  links. The policy object plays all the ARs' memories.
* ``env.config``: r_sc, epsilon, dt, the process-noise strength, sense_grid.

Not supported: obstacles (a straight leg could be blocked); ``reset`` raises.
Failures are survived (claims of lost ARs are dropped and re-made) but not
tuned for.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import networkx as nx
import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from swarm_env.frontier import COVER_TOL
from swarm_env.geometry import sample_interior, sense_sphere_directions
from swarm_env.schema import CLOSE_FLAG, SELF

from ..policies.base import Policy, make_actions, stack_observations
from ._common import agent_slots, check_number, localise, project_to_balls, unit_ball_samples

__all__ = ["ConcurrentPolicy"]

SELECTIONS = ("bfs", "gain")


def _graph(points: np.ndarray, radius: float, strict: bool) -> coo_matrix:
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


class ConcurrentPolicy(Policy):
    """Claim every free frontierPt at once and send idle ARs there together.

    Parameters
    ----------
    arrive_tol : float, optional
        A mover may switch its sensor on once within this distance (metres) of
        its target; > 0. Default ``max(1.5 N, 0.01 r_sc)`` (N: process-noise
        strength).
    place_margin : float, optional
        Targets sit at ``r_place = r_sc - place_margin`` from their holder;
        in (arrive_tol, r_sc / 2). Default ``arrive_tol + 4.5 N``, so a mover,
        at most ``r_place + arrive_tol`` from its anchor, is 4.5 noise standard
        deviations inside the link range; with sensing noise (``sense_noise``
        s, ``sense_noise_bearing`` b) plus ``3 (s + r_sc b)``, at most
        that part capped at ``0.45 r_sc`` in all. The trains' ``r_follow``
        shrinks by the same amount (down to ``r_sc / 2``).
    claim_radius : float, optional
        A frontierPt within this distance of a pending target counts as
        covered by it; in (0, r_sc]. Default ``r_sc``.
    selection : {"bfs", "gain"}
        Which offered frontierPt is claimed next: of the holder fewest hops
        from the leader, most uncovered volume first (Algorithm 1's order), or
        the most uncovered volume overall.
    gain_samples : int
        Size of the leader's quasi-random sample of the shape; >= 64.
    rendezvous : bool or None
        Gather at the leader first (Section 4.2). None: only if the leader's
        senseSphere holds no shapePt.
    leader_speed : float
        Speed (fraction of S_1) at which the leader creeps towards the shape
        when its senseSphere holds no shapePt; in (0, 1].
    widen : float
        The arrival tolerance grows by ``arrive_tol / 10`` per step spent near
        the target, up to ``widen * arrive_tol``; >= 1.
    patience : int
        Steps near the target after which any landing within the tolerance is
        accepted; >= 0.

    Attributes
    ----------
    phase : str
        ``"start"``, ``"rendezvous"`` or ``"form"``.
    n_claims : int
        ARs sent to a frontierPt so far.
    """

    name = "concurrent"

    def __init__(self, arrive_tol: float | None = None, place_margin: float | None = None,
                 claim_radius: float | None = None, selection: str = "bfs",
                 gain_samples: int = 4096, rendezvous: bool | None = None,
                 leader_speed: float = 0.5, widen: float = 2.0, patience: int = 30):
        self.arrive_tol = None if arrive_tol is None else check_number(
            "arrive_tol", arrive_tol, 0.0, lo_strict=True)
        self.place_margin = None if place_margin is None else check_number(
            "place_margin", place_margin, 0.0, lo_strict=True)
        self.claim_radius = None if claim_radius is None else check_number(
            "claim_radius", claim_radius, 0.0, lo_strict=True)
        if selection not in SELECTIONS:
            raise ValueError(f"selection={selection!r} is invalid: allowed {SELECTIONS}")
        self.selection = selection
        self.gain_samples = check_number("gain_samples", gain_samples, 64, integer=True)
        if rendezvous is not None and not isinstance(rendezvous, (bool, np.bool_)):
            raise ValueError(f"rendezvous={rendezvous!r} is invalid: allowed True, False or None")
        self.rendezvous = rendezvous
        self.leader_speed = check_number("leader_speed", leader_speed, 0.0, 1.0, lo_strict=True)
        self.widen = check_number("widen", widen, 1.0)
        self.patience = check_number("patience", patience, 0, integer=True)

    # ------------------------------------------------------------------ reset
    def reset(self, env: Any, seed: int | None = None) -> None:
        super().reset(env, seed)
        cfg = env.config
        if cfg.obstacles:
            raise ValueError("ConcurrentPolicy does not support obstacles (a straight leg could be "
                             "blocked); use the paper policy")
        self.r = r = cfg.r_sc
        self.dt = cfg.dt
        tol = max(1.5 * cfg.noise, 0.01 * r) if self.arrive_tol is None else self.arrive_tol
        # Sensing error (A1 relaxed): the measured vectors that localise an AR are off
        # by about sense_noise in range and r_sc * sense_noise_bearing sideways;
        # every link margin grows by 3 times that (0 with exact sensing).
        sense = 3.0 * (cfg.sense_noise + r * cfg.sense_noise_bearing)
        base = tol + 4.5 * cfg.noise
        # (The sensing part is capped so that the margin stays below r_sc / 2.)
        margin = base + min(sense, max(0.45 * r - base, 0.0)) if self.place_margin is None \
            else self.place_margin
        if not tol < margin < 0.5 * r:
            raise ValueError(f"place_margin={margin!r} is invalid: allowed > arrive_tol ({tol:g}) "
                             f"and < r_sc / 2 ({0.5 * r:g})")
        claim = r if self.claim_radius is None else self.claim_radius
        if claim > r:
            raise ValueError(f"claim_radius={claim!r} is invalid: allowed > 0 and <= r_sc ({r:g})")
        self.tol, self.r_place, self.r_claim = tol, r - margin, claim
        self.r_link = self.r_place + tol
        self.r_route = 2.0 * (self.r_place - tol)
        self.r_hold = 0.5 * (self.r_link + r)
        follow = r - 4.5 * np.sqrt(2.0) * cfg.noise - 0.5
        self.r_follow = follow - min(sense, max(follow - 0.5 * r, 0.0))
        self.eps = cfg.rendezvous_eps
        self.eps_stop = 0.75 * cfg.rendezvous_eps
        self.dirs = sense_sphere_directions(cfg.sense_grid)
        n = self.n_slots = cfg.n_slots
        self.phase = "start"
        # The plan, by slot: a pending mover's target is ``holder``'s position plus
        # ``offset``; ``qdir`` is the claimed frontierPt of the holder.
        self.holder = np.full(n, -1, dtype=np.intp)
        self.offset = np.zeros((n, 3))
        self.qdir = np.full(n, -1, dtype=np.intp)
        self.depth = np.zeros(n, dtype=np.intp)  # placements between it and a deployed AR
        self.approach = np.zeros(n, dtype=np.int64)  # steps spent near the target
        self.pending = np.zeros(n, dtype=bool)
        self.deployed = np.zeros(n, dtype=bool)
        self.claimed: set[tuple[int, int]] = set()
        self.n_claims = 0
        # The leader's sample of the shape, to measure the volume a claim covers (A4).
        self.samples = sample_interior(env.shape, self.gain_samples, np.random.default_rng(0))
        self._inside_cache: dict[bytes, np.ndarray] = {}
        self._trust_cache: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
        # Candidate aim offsets (fractions of arrive_tol): the centre and a fixed
        # quasi-random cloud in the unit ball.
        self._aim_offsets = np.concatenate([np.zeros((1, 3)), unit_ball_samples(63, seed=1)])
        self._plan_key: tuple[bytes, bytes] | None = None
        self._route_key: bytes | None = None
        self._route: tuple[np.ndarray, np.ndarray] = (np.zeros((0, 0)), np.zeros((0, 0), dtype=np.intp))

    # -------------------------------------------------------------------- act
    def act(self, observations: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
        agents, st = stack_observations(observations)
        n = len(agents)
        if n == 0:
            return {}
        slots = agent_slots(agents)
        pos, ok = localise(st, slots)
        sensing = st["self"][:, SELF.sensing] > 0.5
        step_len = st["self"][:, SELF.max_speed].astype(np.float64) * self.dt
        velocity = np.zeros((n, 3))
        sensor = np.zeros(n)
        lead_rows = np.flatnonzero(st["self"][:, SELF.is_leader] > 0.5)
        if len(lead_rows) == 0:
            return make_actions(agents, velocity, sensor)
        lead = int(lead_rows[0])

        present = np.zeros(self.n_slots, dtype=bool)
        present[slots] = True
        self._forget_lost(present)
        self.deployed[:] = False
        self.deployed[slots[sensing & ok]] = True
        self.pending &= ~self.deployed

        if self.phase == "start":
            gather = self.rendezvous
            if gather is None:
                gather = not self._has_shape_pt(pos[lead])
            self.phase = "rendezvous" if gather else "form"
        if self.phase == "rendezvous":
            self._gather(pos, ok, sensing, step_len, lead, velocity, sensor)
        if self.phase == "form":
            if not sensing[lead]:
                sensor[lead] = 1.0
            node = self._node_positions(slots, pos)
            idle = ok & ~sensing & ~self.pending[slots]
            idle[lead] = False
            key = (self.deployed.tobytes(), self.pending.tobytes())
            # Plan again only when the deployed or pending ARs changed.
            if sensing[lead] and np.any(idle) and key != self._plan_key:
                self._claim(st, slots, pos, ok, sensing, node)
                node = self._node_positions(slots, pos)
                self._plan_key = (self.deployed.tobytes(), self.pending.tobytes())
            self._travel(st, slots, pos, ok, sensing, step_len, node, velocity, sensor)
            self._recover(st, slots, ok, velocity)
        norm = np.linalg.norm(velocity, axis=1, keepdims=True)
        velocity = np.where(norm > 1.0, velocity / np.maximum(norm, 1e-12), velocity)
        return make_actions(agents, velocity, sensor)

    def _recover(self, st, slots, ok, velocity) -> None:
        """A mover cut off from the leader (cannot localise) closes in on its nearest
        sensing closeAR, measured directly (A1), until it is connected again."""
        lost = np.flatnonzero(~ok & self.pending[slots])
        if len(lost) == 0:
            return
        rel = st["close_rel"][lost].astype(np.float64)
        valid = st["close_mask"][lost] > 0.5
        still = valid & (st["close_flags"][lost, :, CLOSE_FLAG.sensing] > 0.5)
        pick = np.where(still.any(axis=1, keepdims=True), still, valid)
        d = np.where(pick, np.linalg.norm(rel, axis=2), np.inf)
        k = np.argmin(d, axis=1)
        has = np.isfinite(d[np.arange(len(lost)), k])
        v = rel[np.arange(len(lost)), k]
        norm = np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)
        velocity[lost[has]] = (v / norm)[has]

    def _has_shape_pt(self, p: np.ndarray) -> bool:
        shape = self.env.shape
        return bool(np.any(shape.contains(p + self.r * self.dirs)) or shape.contains(p[None])[0])

    # ------------------------------------------------------------ rendezvous
    def _gather(self, pos, ok, sensing, step_len, lead, velocity, sensor) -> None:
        """Section 4.2, all at once; the leader approaches the shape if it must."""
        lp = pos[lead]
        ready = self._has_shape_pt(lp)
        if ready:
            if not sensing[lead]:
                sensor[lead] = 1.0
        else:
            sensor[lead] = -1.0
            d = self.samples[np.argmin(np.linalg.norm(self.samples - lp, axis=1))] - lp
            velocity[lead] = self.leader_speed * d / max(np.linalg.norm(d), 1e-12)
        others = ok.copy()
        others[lead] = False
        gap = lp - pos
        dist = np.linalg.norm(gap, axis=1)
        far = others & (dist > self.eps_stop)
        velocity[far] = gap[far] / np.maximum(np.maximum(dist[far], step_len[far]), 1e-12)[:, None]
        sensor[others & sensing] = -1.0
        # Eq. (7) holds once every AR is within epsilon: stop everyone at that
        # instant, so that later moves are formation moves only.
        if ready and sensing[lead] and np.all(dist[others] < self.eps * (1.0 - 1e-9)):
            self.phase = "form"
            velocity[others] = 0.0

    # -------------------------------------------------------------- planning
    def _forget_lost(self, present: np.ndarray) -> None:
        """Drop claims whose mover or (pending) holder is gone (failures)."""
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

    def _node_positions(self, slots: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """(n_slots, 3): actual positions of present ARs, targets of pending ones."""
        node = np.full((self.n_slots, 3), np.nan)
        node[slots] = pos
        pend = np.flatnonzero(self.pending)
        # Holders are shallower than their claimers: resolve level by level.
        for level in np.unique(self.depth[pend]):
            m = pend[self.depth[pend] == level]
            node[m] = node[self.holder[m]] + self.offset[m]
        return node

    def _inside(self, target: np.ndarray) -> np.ndarray:
        """(q,) bool: senseSphere points of a future AR at ``target`` inside the shape (cached)."""
        key = target.tobytes()
        hit = self._inside_cache.get(key)
        if hit is None:
            hit = self._inside_cache[key] = self.env.shape.contains(target + self.r * self.dirs)
        return hit

    def _claim(self, st, slots, pos, ok, sensing, node) -> None:
        """Lay out every placement the free frontierPts call for, then assign idle ARs."""
        r, rc = self.r, self.r_claim
        reach = r * (1.0 + COVER_TOL)
        dep_rows = np.flatnonzero(sensing & ok)
        dep_slots, dep_pos = slots[dep_rows], pos[dep_rows]
        dep_tree = cKDTree(dep_pos)
        pend = np.flatnonzero(self.pending)
        hops = self._backbone_hops(slots, pos, sensing, ok, st)
        # Offered frontierPts as parallel arrays: holder key (a slot, or n_slots + j
        # for the j-th new claim), its position and depth, direction q, the point.
        fr_rows, fr_q = np.nonzero(st["frontier_mask"][dep_rows] > 0.5)
        hk = [dep_slots[fr_rows]]
        hp = [dep_pos[fr_rows]]
        hd = [np.array([hops.get(int(k), 0) for k in dep_slots[fr_rows]], dtype=np.float64)]
        qs = [fr_q]
        for k in pend:
            qk = np.flatnonzero(self._inside(node[k]))
            hk.append(np.full(len(qk), k))
            hp.append(np.broadcast_to(node[k], (len(qk), 3)))
            hd.append(np.full(len(qk), float(self.depth[k] + hops.get(int(self.holder[k]), 0))))
            qs.append(qk)
        h, hpos, hdep, q = (np.concatenate(hk), np.concatenate(hp), np.concatenate(hd),
                            np.concatenate(qs))
        f = hpos + r * self.dirs[q]
        keep = np.fromiter(((int(a), int(b)) not in self.claimed for a, b in zip(h, q)), bool, len(h))
        virtual = self.pending[h]
        if np.any(virtual):
            d, _ = dep_tree.query(f[virtual], distance_upper_bound=reach)
            keep[virtual] &= ~np.isfinite(d)
        if len(pend):
            d = np.linalg.norm(f[:, None, :] - node[pend][None, :, :], axis=2)
            keep &= ~np.any((d <= rc) & (h[:, None] != pend[None, :]), axis=1)
        h, hpos, hdep, q, f = h[keep], hpos[keep], hdep[keep], q[keep], f[keep]

        planned = list(node[pend])
        d, _ = cKDTree(np.concatenate([dep_pos, node[pend]])).query(self.samples,
                                                                     distance_upper_bound=reach)
        uncovered = ~np.isfinite(d)
        leader = st["self"][:, SELF.is_leader] > 0.5
        idle_rows = np.flatnonzero(ok & ~sensing & ~self.pending[slots] & ~leader)
        new: list[tuple[int, int, np.ndarray, np.ndarray]] = []  # (holder key, q, offset, target)
        while len(h) and len(new) < len(idle_rows):
            targets = hpos + self.r_place * self.dirs[q]
            gain = np.zeros(len(h))
            if np.any(uncovered):
                gain = cKDTree(self.samples[uncovered]).query_ball_point(
                    targets, r, return_length=True).astype(np.float64)
            order = np.lexsort((hdep, -gain)) if self.selection == "gain" else np.lexsort((-gain, hdep))
            b = int(order[0])
            key, t, depth = self.n_slots + len(new), targets[b], hdep[b] + 1.0
            new.append((int(h[b]), int(q[b]), self.r_place * self.dirs[q[b]], t))
            self.claimed.add((int(h[b]), int(q[b])))
            uncovered &= np.linalg.norm(self.samples - t, axis=1) > reach
            alive = np.linalg.norm(f - t, axis=1) > rc
            alive[b] = False
            h, hpos, hdep, q, f = h[alive], hpos[alive], hdep[alive], q[alive], f[alive]
            # Its own future frontierPts: inside the shape, covered by nobody planned.
            nq = np.flatnonzero(self._inside(t))
            nf = t + r * self.dirs[nq]
            d, _ = dep_tree.query(nf, distance_upper_bound=reach)
            nk = ~np.isfinite(d)
            if planned:
                nk &= ~np.any(np.linalg.norm(nf[:, None, :] - np.stack(planned)[None], axis=2) <= rc,
                              axis=1)
            planned.append(t)
            m = int(nk.sum())
            h = np.concatenate([h, np.full(m, key)])
            hpos = np.concatenate([hpos, np.broadcast_to(t, (m, 3))])
            hdep = np.concatenate([hdep, np.full(m, depth)])
            q = np.concatenate([q, nq[nk]])
            f = np.concatenate([f, nf[nk]])
        if not new:
            return
        movers = self._assign(slots, pos, ok, sensing, idle_rows, np.stack([t for *_, t in new]))
        # Claims are in creation order, holders first: a claim whose holder got no
        # mover is dropped too, and its frontierPt released.
        slot_of: dict[int, int] = {}
        for j, (hkey, qd, off, _) in enumerate(new):
            self.claimed.discard((hkey, qd))
            m = int(movers[j])
            hslot = slot_of.get(hkey, -1) if hkey >= self.n_slots else hkey
            if m < 0 or hslot < 0:
                continue
            slot_of[self.n_slots + j] = m
            self.holder[m] = hslot
            self.offset[m] = off
            self.qdir[m] = qd
            self.depth[m] = self.depth[hslot] + 1 if self.pending[hslot] else 1
            self.pending[m] = True
            self.claimed.add((hslot, qd))
            self.n_claims += 1

    def _backbone_hops(self, slots, pos, sensing, ok, st) -> dict[int, int]:
        """Hops from the leader through deployed ARs (links <= r_link), for ``bfs``."""
        if self.selection != "bfs":
            return {}
        rows = np.flatnonzero(sensing & ok)
        g = _graph(pos[rows], self.r_link, strict=False).tocsr()
        src = int(np.flatnonzero(st["self"][rows, SELF.is_leader] > 0.5)[0])
        hops = dijkstra(g, directed=False, indices=src, unweighted=True)
        return {int(s): int(hh) if np.isfinite(hh) else 10**6 for s, hh in zip(slots[rows], hops)}

    def _assign(self, slots, pos, ok, sensing, idle_rows, targets) -> np.ndarray:
        """Slot of the idle AR sent to each target (-1 if none may leave).

        Min-cost assignment on the fourth power of the straight-line distance,
        among the idle ARs whose departure keeps the backbone connected, that
        still have a backbone AR within ``r_place`` and that no mover needs as
        its only anchor.
        """
        out = np.full(len(targets), -1, dtype=np.intp)
        bb_rows = np.flatnonzero(ok & (sensing | ~self.pending[slots]))
        bb_pos = pos[bb_rows]
        local = {int(rw): i for i, rw in enumerate(bb_rows)}
        idle_local = np.array([local[int(rw)] for rw in idle_rows], dtype=np.intp)
        g = _graph(bb_pos, self.r, strict=True).tocoo()
        graph = nx.Graph()
        graph.add_nodes_from(range(len(bb_rows)))
        graph.add_edges_from(zip(g.row.tolist(), g.col.tolist()))
        cut = set(nx.articulation_points(graph))
        near = cKDTree(bb_pos).query_ball_point(bb_pos[idle_local], self.r_link)
        has_anchor = np.array([len(nb) > 1 for nb in near], dtype=bool)
        mv_rows = np.flatnonzero(ok & self.pending[slots] & ~sensing)
        near_mv = cKDTree(bb_pos).query_ball_point(pos[mv_rows], self.r_link) if len(mv_rows) else []
        eligible = [i for i, li in enumerate(idle_local) if li not in cut and has_anchor[i]]
        for _ in range(len(targets) + 1):
            if not eligible:
                return out
            cand = idle_local[eligible]
            cost = np.linalg.norm(targets[:, None, :] - bb_pos[cand][None, :, :], axis=2) ** 4
            rows_t, cols = linear_sum_assignment(cost)
            chosen = cand[cols]
            gone = set(chosen.tolist())
            rest = [v for v in range(len(bb_rows)) if v not in gone]
            sub = graph.subgraph(rest)
            # Every mover, old and new, must keep a backbone AR within r_link.
            # (A mover with no backbone AR in reach is tailgating its holder.)
            stranded = [nb for nb in list(near_mv) + [near[i] for i in np.asarray(eligible)[cols]]
                        if nb and not any(v not in gone for v in nb)]
            if nx.is_connected(sub) and not stranded:
                out[rows_t] = slots[bb_rows[chosen]]
                return out
            if stranded:
                # Keep back a chosen AR that some mover would be left without.
                worst = next(v for v in stranded[0] if v in gone)
            else:
                # Removing several non-cut ARs together can still cut the backbone:
                # keep back the chosen AR that touches most of the pieces.
                comp_of = {v: i for i, comp in enumerate(nx.connected_components(sub)) for v in comp}
                worst = max(chosen.tolist(),
                            key=lambda c: len({comp_of[v] for v in graph[c] if v in comp_of}))
            eligible = [i for i in eligible if idle_local[i] != worst]
        return out

    # --------------------------------------------------------------- travel
    def _entrusted(self, st, pos, sensing, ok, node, m: int) -> tuple[np.ndarray, np.ndarray]:
        """Points only mover ``m`` is planned to cover, and the ARs already deployed.

        The frontierPts within ``claim_radius`` of its target -- real ones of
        deployed ARs (A1, A2) and future ones of pending ARs (the claims
        broadcast and the shape, Section 3.1) -- that no other deployed or
        pending AR covers. Cached until the deployed or pending ARs change.

        Returns
        -------
        points : (k, 3) float
        dep_pos : (d, 3) float
        """
        key = (m, self.deployed.tobytes(), self.pending.tobytes())
        hit = self._trust_cache.get(key)
        if hit is not None:
            return hit
        r, reach, t = self.r, self.r * (1.0 + COVER_TOL), node[m]
        dep_rows = np.flatnonzero(sensing & ok)
        dep_pos = pos[dep_rows]
        fr_rows, fr_q = np.nonzero(st["frontier_mask"][dep_rows] > 0.5)
        pend = np.flatnonzero(self.pending)
        others = pend[pend != m]
        centres = np.concatenate([dep_pos, node[others]])
        # Candidate points, each with the index (in centres) of the AR it lies on.
        pts, owner = [dep_pos[fr_rows] + r * self.dirs[fr_q]], [fr_rows]
        for j, k in enumerate(others):
            if np.linalg.norm(node[k] - t) <= 2.0 * r:
                qk = np.flatnonzero(self._inside(node[k]))
                pts.append(node[k] + r * self.dirs[qk])
                owner.append(np.full(len(qk), len(dep_pos) + j))
        pts, owner = np.concatenate(pts), np.concatenate(owner)
        sel = np.linalg.norm(pts - t, axis=1) <= self.r_claim
        pts, owner = pts[sel], owner[sel]
        if len(pts):
            d = np.linalg.norm(pts[:, None, :] - centres[None, :, :], axis=2)
            d[np.arange(len(pts)), owner] = np.inf  # a point lies on its own AR's sphere
            pts = pts[d.min(axis=1) > reach]
        self._trust_cache = {key: (pts, dep_pos)}
        return pts, dep_pos

    def _landing_ok(self, st, pos, sensing, ok, node, movers, xs) -> np.ndarray:
        """(m,) bool: may each mover switch its sensor on at ``xs`` rather than its exact target?

        A landing a little off the target must not leave work the plan did not
        foresee (it would be found late, far from the idle ARs): every point
        entrusted to the AR (:meth:`_entrusted`) must be within ``r_sc`` of
        ``xs``, and its own frontierPts at ``xs`` must be among those it would
        have at its target.
        """
        out = np.ones(len(movers), dtype=bool)
        reach = self.r * (1.0 + COVER_TOL)
        pend = np.flatnonzero(self.pending)
        for i, (m, x) in enumerate(zip(movers, xs)):
            pts, dep_pos = self._entrusted(st, pos, sensing, ok, node, int(m))
            if len(pts) and np.any(np.linalg.norm(pts - x, axis=1) > reach):
                out[i] = False
                continue
            others = node[pend[pend != m]]
            out[i] = not np.any(self._free(x, dep_pos, others) & ~self._free(node[m], dep_pos, others))
        return out

    def _aim(self, st, pos, sensing, ok, node, m: int) -> np.ndarray:
        """Where to aim the last steps: the point near the target with the most slack.

        Process noise scatters the landing about the aim by ~1 m per axis. The
        entrusted points must stay within ``r_sc``; aiming at the point of the
        ball ``B(target, arrive_tol)`` that maximises the smallest slack
        ``r_sc - |aim - p|`` makes an acceptable landing likelier.
        """
        pts, _ = self._entrusted(st, pos, sensing, ok, node, m)
        t = node[m]
        if len(pts) == 0:
            return t
        cand = t + self.tol * self._aim_offsets
        slack = self.r - np.linalg.norm(cand[:, None, :] - pts[None, :, :], axis=2).max(axis=1)
        return cand[int(np.argmax(slack))]

    def _free(self, c: np.ndarray, dep_pos: np.ndarray, pend_pos: np.ndarray) -> np.ndarray:
        """(q,) bool: senseSphere points of an AR at ``c`` that would be frontierPts."""
        pts = c + self.r * self.dirs
        free = self.env.shape.contains(pts)
        if len(dep_pos):
            d, _ = cKDTree(dep_pos).query(pts, distance_upper_bound=self.r * (1.0 + COVER_TOL))
            free &= ~np.isfinite(d)
        if len(pend_pos):
            free &= ~np.any(np.linalg.norm(pts[:, None, :] - pend_pos[None], axis=2) <= self.r_claim, axis=1)
        return free

    def _routes(self, bb_slots: np.ndarray, bb_pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """All-pairs shortest routes through the backbone, cached while it is unchanged.

        Any two backbone ARs whose lens ``B(a, r_place) ∩ B(b, r_place - tol)``
        is fat (at most ``r_route`` apart) can be a leg: the mover stays within
        ``r_link`` of one end throughout.
        """
        key = bb_slots.tobytes()
        if self._route_key != key:
            g = _graph(bb_pos, self.r_route, strict=False).tocsr()
            self._route = dijkstra(g, directed=False, return_predecessors=True)
            self._route_key = key
        return self._route

    def _travel(self, st, slots, pos, ok, sensing, step_len, node, velocity, sensor) -> None:
        """Move every mover one step through the backbone towards its target.

        A mover's *goal* is its target once some backbone AR is within
        ``r_link`` of the target (its holder once deployed, or an idle AR
        nearby); before that, the point nearest the target of the ball
        ``B(b, r_place - tol)`` of the backbone AR ``b`` nearest the target,
        where it waits. The goal's *ends* are those backbone ARs. The mover's
        anchor is the backbone AR within ``r_hold`` (halfway from ``r_link`` to
        ``r_sc``: noise may carry it a little out) with the shortest route to
        an end; at an end it flies straight to the goal, otherwise it
        heads for the point of ``B(anchor, r_place) ∩ B(next, r_place - tol)``
        nearest its target, ``next`` being the following AR on the route.
        """
        row_of = np.full(self.n_slots, -1, dtype=np.intp)
        row_of[slots] = np.arange(len(slots))
        movers = np.flatnonzero(self.pending)
        movers = movers[row_of[movers] >= 0]
        movers = movers[ok[row_of[movers]]]
        if len(movers) == 0:
            return
        rows = row_of[movers]
        bb_rows = np.flatnonzero(ok & (sensing | ~self.pending[slots]))
        bb_pos = pos[bb_rows]
        gdist, pred = self._routes(slots[bb_rows], bb_pos)
        x = pos[rows]
        t = node[movers]
        to_target = np.linalg.norm(t[:, None, :] - bb_pos[None, :, :], axis=2)
        ends = to_target <= self.r_link
        final = ends.any(axis=1)
        nearest = np.argmin(to_target, axis=1)
        ridx = np.arange(len(movers))
        ends[~final, nearest[~final]] = True
        goal = t.copy()
        wait = ~final
        if np.any(wait):
            b = bb_pos[nearest[wait]]
            u = t[wait] - b
            goal[wait] = b + (self.r_place - self.tol) * u / np.maximum(
                np.linalg.norm(u, axis=1, keepdims=True), 1e-12)
        # Route length from each backbone AR to the nearest end of each mover's goal.
        via = np.where(ends[:, :, None], gdist[None, :, :], np.inf)  # (movers, end, from)
        end_of = np.argmin(via, axis=1)  # best end per starting AR
        route = np.take_along_axis(via, end_of[:, None, :], axis=1)[:, 0, :]
        # Noise can carry a mover a little past r_link of its anchor (it is still
        # its neighbour): keep routing from there rather than turn back.
        euclid_x = np.linalg.norm(x[:, None, :] - bb_pos[None, :, :], axis=2)
        near_x = euclid_x <= self.r_hold
        score = np.where(near_x, route, np.inf)
        anchor = np.argmin(score, axis=1)
        # No backbone AR that close (a long final approach wandered out): route
        # from the nearest one -- every goal lies inside an anchor's ball, so
        # this turns the mover back inwards.
        lost = ~np.isfinite(score[ridx, anchor])
        if np.any(lost):
            far = np.where(np.isfinite(route[lost]), euclid_x[lost], np.inf)
            anchor[lost] = np.argmin(far, axis=1)
        anchored = np.isfinite(route[ridx, anchor])
        at_end = anchored & ends[ridx, anchor]
        transit = anchored & ~at_end
        if np.any(transit):
            ti = np.flatnonzero(transit)
            nxt = pred[end_of[ti, anchor[ti]], anchor[ti]]
            centres = np.stack([bb_pos[anchor[ti]], bb_pos[nxt]], axis=1)
            radii = np.tile([self.r_place, self.r_place - self.tol], (len(ti), 1))
            goal[ti] = project_to_balls(t[ti], centres, radii, np.ones((len(ti), 2), dtype=bool))
        # Without any route (the backbone graph is split at its long links): make
        # for the nearest backbone AR.
        if np.any(~anchored):
            goal[~anchored] = bb_pos[np.argmin(euclid_x[~anchored], axis=1)]
        gap = goal - x
        d = np.linalg.norm(gap, axis=1)
        # The final approach is a noisy random walk around the target (a 1 m step
        # against 1 m of noise per axis); the tolerance widens with every step
        # spent near it, up to twice arrive_tol, while the AR stays within r_link
        # of the backbone AR it is attached to.
        near_t = final & at_end & (d <= 4.0 * self.tol)
        for i in np.flatnonzero(near_t):
            goal[i] = self._aim(st, pos, sensing, ok, node, int(movers[i]))
        gap = goal - x
        dv = np.linalg.norm(gap, axis=1)
        self.approach[movers] = np.where(near_t, self.approach[movers] + 1, 0)
        tol = self.tol * np.minimum(self.widen, 1.0 + self.approach[movers] / 10.0)
        attached = euclid_x[ridx, anchor] <= self.r_link
        arrived = at_end & final & (d <= tol) & attached
        if np.any(arrived):
            ai = np.flatnonzero(arrived)
            good = self._landing_ok(st, pos, sensing, ok, node, movers[ai], x[ai])
            # Give up being choosy after a long approach: stopping ends the noise.
            good |= self.approach[movers[ai]] > self.patience
            arrived[ai[~good]] = False
        parked = at_end & wait & (d <= self.tol)
        go = ~arrived & ~parked
        sl = step_len[rows]
        v = np.zeros_like(gap)
        v[go] = gap[go] / np.maximum(np.maximum(dv[go], sl[go]), 1e-12)[:, None]
        self._tailgate(movers, x, t, wait, v, sl, bb_pos, row_of, velocity)
        self._keep_train_links(movers, x, v, sl, bb_pos)
        velocity[rows] = v
        sensor[rows[arrived]] = 1.0

    def _keep_train_links(self, movers: np.ndarray, x: np.ndarray, v: np.ndarray, sl: np.ndarray,
                          bb_pos: np.ndarray) -> None:
        """Keep every mover that hangs on its (moving) holder's link alone connected to it.

        A mover beyond ``r_hold`` of every backbone AR but linked to its holder
        -- a train's follower -- is connected through it only. Two rules, over
        every such mover
        (waiting or on its final approach alike):

        * brakes, deepest first: a holder whose step would stretch that link
          past ``r_brake`` (halfway from ``r_follow`` to ``r_sc``, less the
          follower's step) waits; at rest it feels no noise, and its own holder
          then sees it still, so a brake travels up the train;
        * a follower whose own step would end neither within ``r_follow`` of
          the holder's next position nor within ``r_link`` of a backbone AR
          closes in on the holder instead (turning back to the backbone would
          cut its only link).

        Without these a holder that turns, or a follower whose target became
        reachable from the backbone (its rule then routes it back), broke the
        link on shapes the leader starts outside of (its trains are long).

        Parameters
        ----------
        movers : (m,) int
            Slots of the moving ARs; ``x`` (m, 3) their positions, ``v`` (m, 3)
            their commands (edited in place), ``sl`` (m,) their step lengths.
        bb_pos : (b, 3) float
            Positions of the backbone ARs.
        """
        if len(movers) < 2:
            return
        local = {int(m): i for i, m in enumerate(movers)}
        holder_row = np.array([local.get(int(h), -1) for h in self.holder[movers]], dtype=np.intp)
        if len(bb_pos):
            near_bb = np.min(np.linalg.norm(x[:, None, :] - bb_pos[None, :, :], axis=2), axis=1)
        else:
            near_bb = np.full(len(movers), np.inf)
        linked = np.zeros(len(movers), dtype=bool)
        has = holder_row >= 0
        linked[has] = np.linalg.norm(x[has] - x[holder_row[has]], axis=1) < self.r
        # (Between r_link and r_hold the backbone rule still holds the mover: noise
        # carried it a little out, it routes back.)
        hanging = np.flatnonzero(linked & (near_bb > self.r_hold))
        if len(hanging) == 0:
            return
        r_brake = 0.5 * (self.r_follow + self.r)
        depth = self.depth[movers[hanging]]
        for i in hanging[np.argsort(-depth, kind="stable")]:
            j = holder_row[i]
            if np.linalg.norm(x[j] + v[j] * sl[j] - x[i]) > r_brake - sl[i]:
                v[j] = 0.0
        for i in hanging[np.argsort(depth, kind="stable")]:
            j = holder_row[i]
            nxt = x[j] + v[j] * sl[j]
            p = x[i] + v[i] * sl[i]
            if np.linalg.norm(p - nxt) <= self.r_follow or (
                    len(bb_pos) and np.min(np.linalg.norm(bb_pos - p, axis=1)) <= self.r_link):
                continue
            gap = nxt - x[i]
            v[i] = gap / max(float(np.linalg.norm(gap)), sl[i], 1e-12)

    def _tailgate(self, movers, x, t, wait, v, sl, bb_pos, row_of, velocity) -> None:
        """Let a waiting mover follow its (moving) holder instead of waiting.

        A mover whose target hangs from a pending holder heads for the point of
        ``B(holder's next position, r_follow)`` nearest its target, where
        ``r_follow = r_sc - 4.5 sqrt(2) N``: both ends of that link move, so its
        length feels noise from both. The step is taken only if it ends within
        ``r_follow`` of the holder's commanded next position or within
        ``r_link`` of a backbone AR; otherwise the backbone rule stands. Holders
        are planned before their claimers (by depth), so the holder's command
        of this step is known. When the holder deploys, the mover is next to its
        own target. Each link of such a train is kept, so the network stays
        connected; the gain is that a chain of placements travels together
        instead of hop by hop.
        """
        w = np.flatnonzero(wait)
        if len(w) == 0:
            return
        local = {int(m): i for i, m in enumerate(movers)}
        for i in w[np.argsort(self.depth[movers[w]], kind="stable")]:
            h = int(self.holder[movers[i]])
            if h not in local:
                continue
            j = local[h]
            nxt = x[j] + v[j] * sl[j]  # the holder's commanded next position
            u = t[i] - nxt
            du = np.linalg.norm(u)
            goal = t[i] if du <= self.r_follow else nxt + self.r_follow * u / du
            gap = goal - x[i]
            dg = np.linalg.norm(gap)
            if dg <= self.tol:
                cand = np.zeros(3)
            else:
                cand = gap / max(dg, sl[i])
            p = x[i] + cand * sl[i]
            safe = np.linalg.norm(p - nxt) <= self.r_follow or \
                np.min(np.linalg.norm(bb_pos - p, axis=1)) <= self.r_link
            if safe:
                v[i] = cand
