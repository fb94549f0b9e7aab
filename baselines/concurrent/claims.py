"""Claims: one planning round lays out every placement the free frontierPts call for."""

from __future__ import annotations

import networkx as nx
import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from swarm_env.engine.frontier import COVER_TOL
from swarm_env.schema import SELF

from .state import Offers, PlanUnit, Step, graph

__all__ = ["Claims"]


class Claims(PlanUnit):
    """Claim the free frontierPts at once and assign idle ARs to them (Algorithm 1's order).

    As in Algorithm 1, an AR is sent to a frontierPt of a deployed AR, at
    ``r_place`` from it. A claim creates a pending AR at its target; frontierPts
    within ``claim_radius`` of a pending target are no longer offered, and the
    pending AR's own future frontierPts are offered at once.
    """

    def claim(self, step: Step, node: np.ndarray) -> None:
        """Lay out every placement the free frontierPts call for, then assign idle ARs."""
        rg, plan = self.ranges, self.plan
        reach = rg.r * (1.0 + COVER_TOL)
        dep_rows = step.deployed_rows()
        dep_pos = step.pos[dep_rows]
        dep_tree = cKDTree(dep_pos)
        pend = np.flatnonzero(plan.pending)
        offers = self._offers(step, node, dep_rows, dep_tree)
        planned = list(node[pend])
        d, _ = cKDTree(np.concatenate([dep_pos, node[pend]])).query(self.shape.samples,
                                                                     distance_upper_bound=reach)
        uncovered = ~np.isfinite(d)
        leader = step.obs["self"][:, SELF.is_leader] > 0.5
        idle_rows = np.flatnonzero(step.ok & ~step.sensing & ~plan.pending[step.slots] & ~leader)
        new: list[tuple[int, int, np.ndarray, np.ndarray]] = []  # (holder key, q, offset, target)
        while len(offers.holder) and len(new) < len(idle_rows):
            t, depth = self._claim_best(offers, uncovered, new)
            uncovered &= np.linalg.norm(self.shape.samples - t, axis=1) > reach
            # Its own future frontierPts: inside the shape, covered by nobody planned.
            nq = np.flatnonzero(self.shape.inside(t))
            nf = t + rg.r * rg.dirs[nq]
            d, _ = dep_tree.query(nf, distance_upper_bound=reach)
            nk = ~np.isfinite(d)
            if planned:
                nk &= ~np.any(np.linalg.norm(nf[:, None, :] - np.stack(planned)[None], axis=2)
                              <= rg.r_claim, axis=1)
            planned.append(t)
            offers.add(rg.n_slots + len(new) - 1, t, depth, nq[nk], nf[nk])
        if new:
            self._commit(new, self._assign(step, idle_rows, np.stack([t for *_, t in new])))

    def _offers(self, step: Step, node: np.ndarray, dep_rows: np.ndarray,
                dep_tree: cKDTree) -> Offers:
        """The frontierPts of deployed ARs and the future ones of pending ARs, still free."""
        rg, plan = self.ranges, self.plan
        reach = rg.r * (1.0 + COVER_TOL)
        dep_slots, dep_pos = step.slots[dep_rows], step.pos[dep_rows]
        pend = np.flatnonzero(plan.pending)
        hops = self._backbone_hops(step)
        fr_rows, fr_q = np.nonzero(step.obs["frontier_mask"][dep_rows] > 0.5)
        hk = [dep_slots[fr_rows]]
        hp = [dep_pos[fr_rows]]
        hd = [np.array([hops.get(int(k), 0) for k in dep_slots[fr_rows]], dtype=np.float64)]
        qs = [fr_q]
        for k in pend:
            qk = np.flatnonzero(self.shape.inside(node[k]))
            hk.append(np.full(len(qk), k))
            hp.append(np.broadcast_to(node[k], (len(qk), 3)))
            hd.append(np.full(len(qk), float(plan.depth[k] + hops.get(int(plan.holder[k]), 0))))
            qs.append(qk)
        h, hpos, q = np.concatenate(hk), np.concatenate(hp), np.concatenate(qs)
        offers = Offers(h, hpos, np.concatenate(hd), q, hpos + rg.r * rg.dirs[q])
        keep = np.fromiter(((int(a), int(b)) not in plan.claimed for a, b in zip(h, q)), bool, len(h))
        virtual = plan.pending[h]
        if np.any(virtual):
            d, _ = dep_tree.query(offers.f[virtual], distance_upper_bound=reach)
            keep[virtual] &= ~np.isfinite(d)
        if len(pend):
            d = np.linalg.norm(offers.f[:, None, :] - node[pend][None, :, :], axis=2)
            keep &= ~np.any((d <= rg.r_claim) & (h[:, None] != pend[None, :]), axis=1)
        offers.keep(keep)
        return offers

    def _claim_best(self, offers: Offers, uncovered: np.ndarray,
                    new: list[tuple[int, int, np.ndarray, np.ndarray]]) -> tuple[np.ndarray, float]:
        """Claim the next offer (by ``selection``) and drop the offers it covers.

        Returns the claim's target and its holder depth (the depth its own offers get).
        """
        rg = self.ranges
        targets = offers.hpos + rg.r_place * rg.dirs[offers.q]
        gain = np.zeros(len(offers.holder))
        if np.any(uncovered):
            gain = cKDTree(self.shape.samples[uncovered]).query_ball_point(
                targets, rg.r, return_length=True).astype(np.float64)
        if rg.selection == "gain":
            order = np.lexsort((offers.hdep, -gain))
        else:
            order = np.lexsort((-gain, offers.hdep))
        b = int(order[0])
        t = targets[b]
        depth = offers.hdep[b] + 1.0
        new.append((int(offers.holder[b]), int(offers.q[b]), rg.r_place * rg.dirs[offers.q[b]], t))
        self.plan.claimed.add((int(offers.holder[b]), int(offers.q[b])))
        alive = np.linalg.norm(offers.f - t, axis=1) > rg.r_claim
        alive[b] = False
        offers.keep(alive)
        return t, depth

    def _commit(self, new: list[tuple[int, int, np.ndarray, np.ndarray]], movers: np.ndarray) -> None:
        """Record the claims that got a mover.

        Claims are in creation order, holders first: a claim whose holder got no
        mover is dropped too, and its frontierPt released.
        """
        plan, n_slots = self.plan, self.ranges.n_slots
        slot_of: dict[int, int] = {}
        for j, (hkey, qd, off, _) in enumerate(new):
            plan.claimed.discard((hkey, qd))
            m = int(movers[j])
            hslot = slot_of.get(hkey, -1) if hkey >= n_slots else hkey
            if m < 0 or hslot < 0:
                continue
            slot_of[n_slots + j] = m
            plan.holder[m] = hslot
            plan.offset[m] = off
            plan.qdir[m] = qd
            plan.depth[m] = plan.depth[hslot] + 1 if plan.pending[hslot] else 1
            plan.pending[m] = True
            plan.claimed.add((hslot, qd))
            plan.n_claims += 1

    def _backbone_hops(self, step: Step) -> dict[int, int]:
        """Hops from the leader through deployed ARs (links <= r_link), for ``bfs``."""
        if self.ranges.selection != "bfs":
            return {}
        rows = step.deployed_rows()
        g = graph(step.pos[rows], self.ranges.r_link, strict=False).tocsr()
        src = int(np.flatnonzero(step.obs["self"][rows, SELF.is_leader] > 0.5)[0])
        hops = dijkstra(g, directed=False, indices=src, unweighted=True)
        return {int(s): int(hh) if np.isfinite(hh) else 10**6 for s, hh in zip(step.slots[rows], hops)}

    def _assign(self, step: Step, idle_rows: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """Slot of the idle AR sent to each target (-1 if none may leave).

        Min-cost assignment on the fourth power of the straight-line distance,
        among the idle ARs whose departure keeps the backbone connected, that
        still have a backbone AR within ``r_place`` and that no mover needs as
        its only anchor.
        """
        rg, plan, pos = self.ranges, self.plan, step.pos
        out = np.full(len(targets), -1, dtype=np.intp)
        bb_rows = step.backbone_rows(plan)
        bb_pos = pos[bb_rows]
        local = {int(rw): i for i, rw in enumerate(bb_rows)}
        idle_local = np.array([local[int(rw)] for rw in idle_rows], dtype=np.intp)
        g = graph(bb_pos, rg.r, strict=True).tocoo()
        net = nx.Graph()
        net.add_nodes_from(range(len(bb_rows)))
        net.add_edges_from(zip(g.row.tolist(), g.col.tolist()))
        cut = set(nx.articulation_points(net))
        near = cKDTree(bb_pos).query_ball_point(bb_pos[idle_local], rg.r_link)
        has_anchor = np.array([len(nb) > 1 for nb in near], dtype=bool)
        mv_rows = np.flatnonzero(step.ok & plan.pending[step.slots] & ~step.sensing)
        near_mv = cKDTree(bb_pos).query_ball_point(pos[mv_rows], rg.r_link) if len(mv_rows) else []
        eligible = [i for i, li in enumerate(idle_local) if li not in cut and has_anchor[i]]
        for _ in range(len(targets) + 1):
            if not eligible:
                return out
            cand = idle_local[eligible]
            cost = np.linalg.norm(targets[:, None, :] - bb_pos[cand][None, :, :], axis=2) ** 4
            rows_t, cols = linear_sum_assignment(cost)
            chosen = cand[cols]
            gone = set(chosen.tolist())
            sub = net.subgraph([v for v in range(len(bb_rows)) if v not in gone])
            # Every mover, old and new, must keep a backbone AR within r_link.
            # (A mover with no backbone AR in reach is tailgating its holder.)
            stranded = [nb for nb in list(near_mv) + [near[i] for i in np.asarray(eligible)[cols]]
                        if nb and not any(v not in gone for v in nb)]
            if nx.is_connected(sub) and not stranded:
                out[rows_t] = step.slots[bb_rows[chosen]]
                return out
            if stranded:
                # Keep back a chosen AR that some mover would be left without.
                worst = next(v for v in stranded[0] if v in gone)
            else:
                # Removing several non-cut ARs together can still cut the backbone:
                # keep back the chosen AR that touches most of the pieces.
                comp_of = {v: i for i, comp in enumerate(nx.connected_components(sub)) for v in comp}
                worst = max(chosen.tolist(),
                            key=lambda c: len({comp_of[v] for v in net[c] if v in comp_of}))
            eligible = [i for i in eligible if idle_local[i] != worst]
        return out
