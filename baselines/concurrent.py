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
leaving can disconnect nobody. Here the same role is played by the
*backbone*: every AR that stands still -- the deployed ARs (sensor on, they
hold station) and the idle ARs not yet given a job. Standing ARs feel no
process noise (Eq. 10 acts on maneuvering ARs), so the links between them
never change. Two rules keep the network connected at every step:

* an idle AR becomes a mover only if the backbone stays connected without it
  (it is not an articulation point of the backbone's neighbour graph) and no
  mover relies on it as its only anchor;
* a mover is always within ``r_place`` of a backbone AR (its *anchor*), so it
  is that AR's neighbour with ``r_sc - r_place`` to spare for noise. It
  travels by straight legs inside the anchor's ball: a segment stays within
  ``max(|x - a|, |y - a|)`` of any point ``a``, so a leg from a point of the
  ball to another never leaves it.

Each mover routes through the backbone graph (links at most ``r_link =
r_place + arrive_tol`` long) towards its target's deployed ancestor, heading
each step for the point of ``B(anchor, r_place) ∩ B(next node, r_place -
arrive_tol)`` nearest its target; once there, the next node anchors it. So the
legs are nearly straight, and a mover reaches a new anchor every leg.

By default (``rendezvous=None``) the ARs start from where they were deployed
(Eq. 9) when the leader's senseSphere already holds a shapePt; otherwise, or
with ``rendezvous=True``, they first rendezvous at the leader (Section 4.2,
all at once: straight at full speed, stopping within ``0.75 epsilon``; equal-
speed motion towards a common point never lengthens a link) while the leader
creeps towards the shape; Eq. (7) then holds at one instant and only the
movers move afterwards.

Claims: the plan of placements
------------------------------
As in Algorithm 1, an AR is sent to a frontierPt of a deployed AR, at
``r_place = r_sc - place_margin`` from it along the frontierPt's direction.
All the currently free frontierPts are claimed in one go: a claim creates a
*pending* AR at its target; frontierPts within ``claim_radius`` of a pending
target are no longer offered (they will be covered), and the pending AR's own
future frontierPts -- points of its senseSphere inside the shape that nobody
covers or will cover -- are offered at once. So one planning round lays out
the whole tree of placements that Algorithm 1 would build one arrival at a
time. A mover whose target hangs from a still-pending AR waits, anchored, in
the lens next to that AR's target until it is deployed. Frontier points that
appear later (an AR lands up to ``arrive_tol`` from its target) are claimed by
the remaining idle ARs the same way. Which offered frontierPt is claimed
first: the one whose ball covers the most shape volume nobody covers yet
(``selection="gain"``, on a fixed quasi-random sample of the shape), or, as in
Algorithm 1, one of the holder fewest hops from the leader (``"bfs"``). The
batch of claims is given to idle ARs by a min-cost assignment on the fourth
power of the straight-line distance (close to minimising the longest trip).
At its target a mover stops once within ``arrive_tol`` and switches its
sensor on (Algorithm 2).

What an AR knows, and from which assumption
-------------------------------------------
* Positions: every AR connected to the leader is localised by chaining the
  relative vectors of the spanning tree T from the leader (Theorem 2's
  deduction; :func:`baselines._common.localise`). Steering by the difference
  of two localised positions is steering by the relative vector to a closeAR
  (A1); the env's closeAR list is cut at ``k_close`` entries, chaining gives
  the same vector for any AR.
* frontierPts of deployed ARs (A2, ``frontier_mask``) and everyone's sensor
  state (``self``).
* The shape: localised ARs test points of their own future senseSphere
  (Section 3.1, the leader sends the shape); the leader's coverage-volume
  sample (A4).
* Claims, the backbone graph and its articulation points: one broadcast per
  claim, like the frontierPt "disappearance" broadcast of Section 4.3 (the
  leader can also reach every AR directly, A4); articulation points have
  distributed algorithms on the same one-hop links.
* ``env.config``: r_sc, epsilon, dt, the process-noise strength, sense_grid.

Not supported: obstacles (a straight leg could be blocked); ``reset`` raises.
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

from policies.base import Policy, make_actions, stack_observations
from swarm_env.frontier import COVER_TOL
from swarm_env.geometry import sample_interior, sense_sphere_directions

from ._common import agent_slots, check_number, localise, project_to_balls

__all__ = ["ConcurrentPolicy"]

SELECTIONS = ("gain", "bfs")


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


def _fibonacci_sphere(n: int) -> np.ndarray:
    """(n, 3) float: nearly uniform unit vectors (golden-angle spiral)."""
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    phi = np.pi * (3.0 - np.sqrt(5.0)) * k
    rho = np.sqrt(1.0 - z * z)
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1)


class ConcurrentPolicy(Policy):
    """Claim every free frontierPt at once and send idle ARs there together.

    Parameters
    ----------
    arrive_tol : float, optional
        A mover switches its sensor on once within this distance (metres) of
        its target; > 0. Default ``max(2.5 N, 0.01 r_sc)`` (N: process-noise
        strength; with N = 1 m a step aimed at the target lands within it 90%
        of the time).
    place_margin : float, optional
        Targets sit at ``r_place = r_sc - place_margin`` from their holder;
        in (arrive_tol, r_sc / 2). Default ``arrive_tol + 4.5 N``: a mover is at
        most ``r_place + arrive_tol`` from its anchor, 4.5 noise standard
        deviations inside the link range.
    claim_radius : float, optional
        A frontierPt within this distance of a pending target counts as
        covered by it; in (0, r_sc]. Default ``r_sc``.
    selection : {"gain", "bfs"}
        Which offered frontierPt is claimed first: the one covering the most
        uncovered shape volume, or (Algorithm 1) one of the holder with the
        fewest hops from the leader, the most volume first.
    gain_samples : int
        Size of the leader's quasi-random sample of the shape; >= 64.
    rendezvous : bool or None
        Gather at the leader first (Section 4.2). None: only if the leader's
        senseSphere holds no shapePt.
    leader_speed : float
        Speed (fraction of S_1) at which the leader creeps towards the shape
        when its senseSphere holds no shapePt; in (0, 1].
    """

    name = "concurrent"

    def __init__(self, arrive_tol: float | None = None, place_margin: float | None = None,
                 claim_radius: float | None = None, selection: str = "gain",
                 gain_samples: int = 4096, fill_volume: bool = True, rendezvous: bool | None = None,
                 leader_speed: float = 0.5):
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
        if not isinstance(fill_volume, (bool, np.bool_)):
            raise ValueError(f"fill_volume={fill_volume!r} is invalid: allowed True or False")
        self.fill_volume = bool(fill_volume)
        if rendezvous is not None and not isinstance(rendezvous, (bool, np.bool_)):
            raise ValueError(f"rendezvous={rendezvous!r} is invalid: allowed True, False or None")
        self.rendezvous = rendezvous
        self.leader_speed = check_number("leader_speed", leader_speed, 0.0, 1.0, lo_strict=True)

    # ------------------------------------------------------------------ reset
    def reset(self, env: Any, seed: int | None = None) -> None:
        super().reset(env, seed)
        cfg = env.config
        if cfg.obstacles:
            raise ValueError("ConcurrentPolicy does not support obstacles (a straight leg could be "
                             "blocked); use the paper policy")
        self.r = r = cfg.r_sc
        self.dt = cfg.dt
        tol = max(2.5 * cfg.noise, 0.01 * r) if self.arrive_tol is None else self.arrive_tol
        margin = tol + 4.5 * cfg.noise if self.place_margin is None else self.place_margin
        if not tol < margin < 0.5 * r:
            raise ValueError(f"place_margin={margin!r} is invalid: allowed > arrive_tol ({tol:g}) "
                             f"and < r_sc / 2 ({0.5 * r:g})")
        claim = r if self.claim_radius is None else self.claim_radius
        if claim > r:
            raise ValueError(f"claim_radius={claim!r} is invalid: allowed > 0 and <= r_sc ({r:g})")
        self.tol, self.r_place, self.r_claim = tol, r - margin, claim
        self.r_link = self.r_place + tol
        self.r_route = 2.0 * (self.r_place - tol)
        self.eps = cfg.rendezvous_eps
        self.eps_stop = 0.75 * cfg.rendezvous_eps
        self.dirs = sense_sphere_directions(cfg.sense_grid)
        self.fill_dirs = _fibonacci_sphere(256)
        n = self.n_slots = cfg.n_slots
        self.phase = "start"
        # The plan, by slot: a pending mover's target is ``holder``'s position plus
        # ``offset``; ``qdir`` is the claimed frontierPt of the holder (-1 for a
        # volume-filling claim).
        self.holder = np.full(n, -1, dtype=np.intp)
        self.offset = np.zeros((n, 3))
        self.qdir = np.full(n, -1, dtype=np.intp)
        self.depth = np.zeros(n, dtype=np.intp)  # placements between it and a deployed AR
        self.pending = np.zeros(n, dtype=bool)
        self.deployed = np.zeros(n, dtype=bool)
        self.claimed: set[tuple[int, int]] = set()
        self.n_claims = 0
        # The leader's sample of the shape, to measure the volume a claim covers (A4).
        self.samples = sample_interior(env.shape, self.gain_samples, np.random.default_rng(0))
        self._inside_cache: dict[bytes, np.ndarray] = {}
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
        sensing = st["self"][:, 2] > 0.5
        step_len = st["self"][:, 4].astype(np.float64) * self.dt
        velocity = np.zeros((n, 3))
        sensor = np.zeros(n)
        lead_rows = np.flatnonzero(st["self"][:, 3] > 0.5)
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
            self._travel(slots, pos, ok, sensing, step_len, node, velocity, sensor)
        norm = np.linalg.norm(velocity, axis=1, keepdims=True)
        velocity = np.where(norm > 1.0, velocity / np.maximum(norm, 1e-12), velocity)
        return make_actions(agents, velocity, sensor)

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

        planned = [p for p in node[pend]]
        d, _ = cKDTree(np.concatenate([dep_pos, node[pend]])).query(self.samples,
                                                                     distance_upper_bound=reach)
        uncovered = ~np.isfinite(d)
        idle_rows = np.flatnonzero(ok & ~sensing & ~self.pending[slots] & (st["self"][:, 3] < 0.5))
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
        if self.fill_volume:
            self._fill(new, planned, dep_pos, dep_slots, node, pend, hops, len(idle_rows))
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
            if qd >= 0:
                self.claimed.add((hslot, qd))
            self.n_claims += 1

    def _fill(self, new, planned, dep_pos, dep_slots, node, pend, hops, budget) -> None:
        """Add claims until the leader's shape sample is covered with an arrival margin.

        The senseSphere has only Q points: an uncovered pocket no frontierPt
        touches (Theorem 1's caveat) is found only when noise shifts a deployed AR
        so that one of its points falls in it -- late, and far from the idle
        ARs. Covering the sample now, with balls shrunk by ``arrive_tol`` so that
        landing errors cannot reopen it, settles those pockets in the first round.
        """
        r_fill = self.r - self.tol
        reach = self.r * (1.0 + COVER_TOL)
        unc = np.ones(len(self.samples), dtype=bool)
        if len(dep_pos):
            d, _ = cKDTree(dep_pos).query(self.samples, distance_upper_bound=reach)
            unc &= ~np.isfinite(d)
        if planned:
            d, _ = cKDTree(np.stack(planned)).query(self.samples, distance_upper_bound=r_fill)
            unc &= ~np.isfinite(d)
        keys = [int(s) for s in dep_slots] + [int(k) for k in pend] + \
            [self.n_slots + j for j in range(len(new))]
        where = np.concatenate([dep_pos, node[pend]] + [np.stack([t for *_, t in new])] if new
                               else [dep_pos, node[pend]])
        deep = np.array([hops.get(k, 0) for k in keys[:len(dep_slots)]]
                        + [int(self.depth[k]) for k in pend] + [0] * len(new), dtype=np.float64)
        offsets = self.r_place * self.fill_dirs
        while np.any(unc) and len(new) < budget:
            cand = (where[:, None, :] + offsets[None, :, :]).reshape(-1, 3)
            gain = cKDTree(self.samples[unc]).query_ball_point(cand, r_fill, return_length=True)
            best = int(np.lexsort((np.repeat(deep, len(offsets)), -gain))[0])
            if gain[best] < 1:
                return
            i, j = divmod(best, len(offsets))
            t = cand[best]
            new.append((keys[i], -1, offsets[j].copy(), t))
            keys.append(self.n_slots + len(new) - 1)
            where = np.concatenate([where, t[None]])
            deep = np.append(deep, deep[i] + 1)
            unc &= np.linalg.norm(self.samples - t, axis=1) > r_fill

    def _backbone_hops(self, slots, pos, sensing, ok, st) -> dict[int, int]:
        """Hops from the leader through deployed ARs (links <= r_link), for ``bfs``."""
        if self.selection != "bfs":
            return {}
        rows = np.flatnonzero(sensing & ok)
        g = _graph(pos[rows], self.r_link, strict=False).tocsr()
        src = int(np.flatnonzero(st["self"][rows, 3] > 0.5)[0])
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
        needed: set[int] = set()
        if len(mv_rows):
            lists = cKDTree(bb_pos).query_ball_point(pos[mv_rows], self.r_place - 2.0 * self.tol)
            needed = {nb[0] for nb in lists if len(nb) == 1}
        eligible = [i for i, li in enumerate(idle_local)
                    if li not in cut and has_anchor[i] and li not in needed]
        for _ in range(len(targets) + 1):
            if not eligible:
                return out
            cand = idle_local[eligible]
            cost = np.linalg.norm(targets[:, None, :] - bb_pos[cand][None, :, :], axis=2) ** 4
            rows_t, cols = linear_sum_assignment(cost)
            chosen = cand[cols]
            rest = np.setdiff1d(np.arange(len(bb_rows)), chosen)
            sub = graph.subgraph(rest.tolist())
            if nx.is_connected(sub):
                out[rows_t] = slots[bb_rows[chosen]]
                return out
            # Removing several non-cut ARs together can still cut the backbone:
            # keep back the chosen AR that touches most of the pieces and retry.
            comp_of = {v: i for i, comp in enumerate(nx.connected_components(sub)) for v in comp}
            worst = max(chosen.tolist(), key=lambda c: len({comp_of[v] for v in graph[c] if v in comp_of}))
            eligible = [i for i in eligible if idle_local[i] != worst]
        return out

    # --------------------------------------------------------------- travel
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

    def _travel(self, slots, pos, ok, sensing, step_len, node, velocity, sensor) -> None:
        """Move every mover one step through the backbone towards its target.

        A mover's *goal* is its target once some backbone AR is within
        ``r_link`` of the target (its holder once deployed, or an idle AR
        nearby); before that, the point nearest the target of the ball
        ``B(b, r_place - tol)`` of the backbone AR ``b`` nearest the target,
        where it waits. The goal's *ends* are those backbone ARs. The mover's
        anchor is the backbone AR within ``r_link`` of it with the shortest
        route to an end; at an end it flies straight to the goal, otherwise it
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
        near_x = np.linalg.norm(x[:, None, :] - bb_pos[None, :, :], axis=2) <= self.r_link
        score = np.where(near_x, route, np.inf)
        anchor = np.argmin(score, axis=1)
        anchored = np.isfinite(score[ridx, anchor])
        at_end = anchored & ends[ridx, anchor]
        transit = anchored & ~at_end
        if np.any(transit):
            ti = np.flatnonzero(transit)
            nxt = pred[end_of[ti, anchor[ti]], anchor[ti]]
            centres = np.stack([bb_pos[anchor[ti]], bb_pos[nxt]], axis=1)
            radii = np.tile([self.r_place, self.r_place - self.tol], (len(ti), 1))
            goal[ti] = project_to_balls(t[ti], centres, radii, np.ones((len(ti), 2), dtype=bool))
        # No backbone AR within r_link (noise pushed it out): close in on the nearest.
        lost = ~anchored
        if np.any(lost):
            goal[lost] = bb_pos[np.argmin(np.linalg.norm(x[lost, None, :] - bb_pos[None], axis=2), axis=1)]
        gap = goal - x
        d = np.linalg.norm(gap, axis=1)
        arrived = at_end & final & (d <= self.tol)
        parked = at_end & wait & (d <= self.tol)
        go = ~arrived & ~parked
        sl = step_len[rows]
        v = np.zeros_like(gap)
        v[go] = gap[go] / np.maximum(np.maximum(d[go], sl[go]), 1e-12)[:, None]
        velocity[rows] = v
        sensor[rows[arrived]] = 1.0
        self._dbg = dict(movers=movers, x=x, goal=goal, anchor=slots[bb_rows[anchor]], at_end=at_end, final=final,
                         d=d, anchored=anchored)
