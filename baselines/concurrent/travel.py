"""Travel: every mover's step through the stationary backbone, trains, and the landing."""

from __future__ import annotations

import numpy as np
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from swarm_env.engine.frontier import COVER_TOL
from swarm_env.schema import CLOSE_FLAG

from .._common import project_to_balls, unit_ball_samples
from .state import Legs, Plan, PlanUnit, Ranges, ShapeView, Step, graph

__all__ = ["Travel"]


class Travel(PlanUnit):
    """Move every mover one step through the backbone towards its target.

    A mover's *goal* is its target once some backbone AR is within ``r_link``
    of the target (its holder once deployed, or an idle AR nearby); before
    that, the point nearest the target of the ball ``B(b, r_place - tol)`` of
    the backbone AR ``b`` nearest the target, where it waits. The goal's *ends*
    are those backbone ARs. The mover's anchor is the backbone AR within
    ``r_hold`` (halfway from ``r_link`` to ``r_sc``: noise may carry it a little
    out) with the shortest route to an end; at an end it flies straight to the
    goal, otherwise it heads for the point of ``B(anchor, r_place) ∩ B(next,
    r_place - tol)`` nearest its target, ``next`` being the following AR on the
    route. At the target it switches its sensor on (Algorithm 2) when the
    landing is acceptable.
    """

    def __init__(self, ranges: Ranges, plan: Plan, shape: ShapeView):
        super().__init__(ranges, plan, shape)
        self._trust_cache: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
        # Candidate aim offsets (fractions of arrive_tol): the centre and a fixed
        # quasi-random cloud in the unit ball.
        self._aim_offsets = np.concatenate([np.zeros((1, 3)), unit_ball_samples(63, seed=1)])
        self._route_key: bytes | None = None
        self._route: tuple[np.ndarray, np.ndarray] = (np.zeros((0, 0)), np.zeros((0, 0), dtype=np.intp))

    def step(self, step: Step, node: np.ndarray) -> None:
        """One step of every localised mover; see the class docstring."""
        legs = self._legs(step, node)
        if legs is not None:
            self._route_legs(step, legs)
            self._land_or_go(step, node, legs)

    def recover(self, step: Step) -> None:
        """A mover cut off from the leader (cannot localise) closes in on its nearest
        sensing closeAR, measured directly (A1), until it is connected again."""
        lost = np.flatnonzero(~step.ok & self.plan.pending[step.slots])
        if len(lost) == 0:
            return
        obs = step.obs
        rel = obs["close_rel"][lost].astype(np.float64)
        valid = obs["close_mask"][lost] > 0.5
        still = valid & (obs["close_flags"][lost, :, CLOSE_FLAG.sensing] > 0.5)
        pick = np.where(still.any(axis=1, keepdims=True), still, valid)
        d = np.where(pick, np.linalg.norm(rel, axis=2), np.inf)
        k = np.argmin(d, axis=1)
        has = np.isfinite(d[np.arange(len(lost)), k])
        v = rel[np.arange(len(lost)), k]
        norm = np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)
        step.velocity[lost[has]] = (v / norm)[has]

    def _legs(self, step: Step, node: np.ndarray) -> Legs | None:
        """The movers, the backbone and every mover's goal (its target, or where it waits)."""
        rg, plan = self.ranges, self.plan
        row_of = np.full(rg.n_slots, -1, dtype=np.intp)
        row_of[step.slots] = np.arange(len(step.slots))
        movers = np.flatnonzero(plan.pending)
        movers = movers[row_of[movers] >= 0]
        movers = movers[step.ok[row_of[movers]]]
        if len(movers) == 0:
            return None
        rows = row_of[movers]
        bb_pos = step.pos[step.backbone_rows(plan)]
        t = node[movers]
        to_target = np.linalg.norm(t[:, None, :] - bb_pos[None, :, :], axis=2)
        ends = to_target <= rg.r_link
        final = ends.any(axis=1)
        nearest = np.argmin(to_target, axis=1)
        ends[~final, nearest[~final]] = True
        goal = t.copy()
        wait = ~final
        if np.any(wait):
            b = bb_pos[nearest[wait]]
            u = t[wait] - b
            goal[wait] = b + (rg.r_place - rg.tol) * u / np.maximum(
                np.linalg.norm(u, axis=1, keepdims=True), 1e-12)
        return Legs(movers=movers, rows=rows, bb_pos=bb_pos, x=step.pos[rows], t=t, goal=goal,
                    ends=ends, final=final, wait=wait)

    def _route_legs(self, step: Step, legs: Legs) -> None:
        """Each mover's anchor and, off an end, the next point on its route (edits ``legs``)."""
        rg, bb_pos, x, t, ends = self.ranges, legs.bb_pos, legs.x, legs.t, legs.ends
        gdist, pred = self._routes(step.slots[step.backbone_rows(self.plan)], bb_pos)
        ridx = np.arange(len(legs.movers))
        # Route length from each backbone AR to the nearest end of each mover's goal.
        via = np.where(ends[:, :, None], gdist[None, :, :], np.inf)  # (movers, end, from)
        end_of = np.argmin(via, axis=1)  # best end per starting AR
        route = np.take_along_axis(via, end_of[:, None, :], axis=1)[:, 0, :]
        # Noise can carry a mover a little past r_link of its anchor (it is still
        # its neighbour): keep routing from there rather than turn back.
        euclid_x = np.linalg.norm(x[:, None, :] - bb_pos[None, :, :], axis=2)
        score = np.where(euclid_x <= rg.r_hold, route, np.inf)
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
            radii = np.tile([rg.r_place, rg.r_place - rg.tol], (len(ti), 1))
            legs.goal[ti] = project_to_balls(t[ti], centres, radii, np.ones((len(ti), 2), dtype=bool))
        # Without any route (the backbone graph is split at its long links): make
        # for the nearest backbone AR.
        if np.any(~anchored):
            legs.goal[~anchored] = bb_pos[np.argmin(euclid_x[~anchored], axis=1)]
        legs.euclid_x, legs.anchor, legs.at_end = euclid_x, anchor, at_end

    def _land_or_go(self, step: Step, node: np.ndarray, legs: Legs) -> None:
        """Land the movers that arrived acceptably, command the others' steps."""
        rg, plan = self.ranges, self.plan
        movers, x, goal, at_end, final = legs.movers, legs.x, legs.goal, legs.at_end, legs.final
        ridx = np.arange(len(movers))
        d = np.linalg.norm(goal - x, axis=1)
        # The final approach is a noisy random walk around the target (a 1 m step
        # against 1 m of noise per axis); the tolerance widens with every step
        # spent near it, up to twice arrive_tol, while the AR stays within r_link
        # of the backbone AR it is attached to.
        near_t = final & at_end & (d <= 4.0 * rg.tol)
        for i in np.flatnonzero(near_t):
            goal[i] = self._aim(step, node, int(movers[i]))
        gap = goal - x
        dv = np.linalg.norm(gap, axis=1)
        plan.approach[movers] = np.where(near_t, plan.approach[movers] + 1, 0)
        tol = rg.tol * np.minimum(rg.widen, 1.0 + plan.approach[movers] / 10.0)
        attached = legs.euclid_x[ridx, legs.anchor] <= rg.r_link
        arrived = at_end & final & (d <= tol) & attached
        if np.any(arrived):
            ai = np.flatnonzero(arrived)
            good = self._landing_ok(step, node, movers[ai], x[ai])
            # Give up being choosy after a long approach: stopping ends the noise.
            good |= plan.approach[movers[ai]] > rg.patience
            arrived[ai[~good]] = False
        parked = at_end & legs.wait & (d <= rg.tol)
        go = ~arrived & ~parked
        sl = step.step_len[legs.rows]
        v = np.zeros_like(gap)
        v[go] = gap[go] / np.maximum(np.maximum(dv[go], sl[go]), 1e-12)[:, None]
        self._tailgate(legs, v, sl)
        self._keep_train_links(legs, v, sl)
        step.velocity[legs.rows] = v
        step.sensor[legs.rows[arrived]] = 1.0

    def _routes(self, bb_slots: np.ndarray, bb_pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """All-pairs shortest routes through the backbone, cached while it is unchanged.

        Any two backbone ARs whose lens ``B(a, r_place) ∩ B(b, r_place - tol)``
        is fat (at most ``r_route`` apart) can be a leg: the mover stays within
        ``r_link`` of one end throughout.
        """
        key = bb_slots.tobytes()
        if self._route_key != key:
            g = graph(bb_pos, self.ranges.r_route, strict=False).tocsr()
            self._route = dijkstra(g, directed=False, return_predecessors=True)
            self._route_key = key
        return self._route

    def _entrusted(self, step: Step, node: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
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
        plan, rg = self.plan, self.ranges
        key = (m, *plan.key())
        hit = self._trust_cache.get(key)
        if hit is not None:
            return hit
        r, reach, t = rg.r, rg.r * (1.0 + COVER_TOL), node[m]
        dep_rows = step.deployed_rows()
        dep_pos = step.pos[dep_rows]
        fr_rows, fr_q = np.nonzero(step.obs["frontier_mask"][dep_rows] > 0.5)
        pend = np.flatnonzero(plan.pending)
        others = pend[pend != m]
        centres = np.concatenate([dep_pos, node[others]])
        # Candidate points, each with the index (in centres) of the AR it lies on.
        pts, owner = [dep_pos[fr_rows] + r * rg.dirs[fr_q]], [fr_rows]
        for j, k in enumerate(others):
            if np.linalg.norm(node[k] - t) <= 2.0 * r:
                qk = np.flatnonzero(self.shape.inside(node[k]))
                pts.append(node[k] + r * rg.dirs[qk])
                owner.append(np.full(len(qk), len(dep_pos) + j))
        pts, owner = np.concatenate(pts), np.concatenate(owner)
        sel = np.linalg.norm(pts - t, axis=1) <= rg.r_claim
        pts, owner = pts[sel], owner[sel]
        if len(pts):
            d = np.linalg.norm(pts[:, None, :] - centres[None, :, :], axis=2)
            d[np.arange(len(pts)), owner] = np.inf  # a point lies on its own AR's sphere
            pts = pts[d.min(axis=1) > reach]
        self._trust_cache = {key: (pts, dep_pos)}
        return pts, dep_pos

    def _landing_ok(self, step: Step, node: np.ndarray, movers: np.ndarray, xs: np.ndarray) -> np.ndarray:
        """(m,) bool: may each mover switch its sensor on at ``xs`` rather than its exact target?

        A landing a little off the target must not leave work the plan did not
        foresee (it would be found late, far from the idle ARs): every point
        entrusted to the AR (:meth:`_entrusted`) must be within ``r_sc`` of
        ``xs``, and its own frontierPts at ``xs`` must be among those it would
        have at its target.
        """
        out = np.ones(len(movers), dtype=bool)
        reach = self.ranges.r * (1.0 + COVER_TOL)
        pend = np.flatnonzero(self.plan.pending)
        for i, (m, x) in enumerate(zip(movers, xs)):
            pts, dep_pos = self._entrusted(step, node, int(m))
            if len(pts) and np.any(np.linalg.norm(pts - x, axis=1) > reach):
                out[i] = False
                continue
            others = node[pend[pend != m]]
            out[i] = not np.any(self._free(x, dep_pos, others) & ~self._free(node[m], dep_pos, others))
        return out

    def _aim(self, step: Step, node: np.ndarray, m: int) -> np.ndarray:
        """Where to aim the last steps: the point near the target with the most slack.

        Process noise scatters the landing about the aim by ~1 m per axis. The
        entrusted points must stay within ``r_sc``; aiming at the point of the
        ball ``B(target, arrive_tol)`` that maximises the smallest slack
        ``r_sc - |aim - p|`` makes an acceptable landing likelier.
        """
        pts, _ = self._entrusted(step, node, m)
        t = node[m]
        if len(pts) == 0:
            return t
        cand = t + self.ranges.tol * self._aim_offsets
        slack = self.ranges.r - np.linalg.norm(cand[:, None, :] - pts[None, :, :], axis=2).max(axis=1)
        return cand[int(np.argmax(slack))]

    def _free(self, c: np.ndarray, dep_pos: np.ndarray, pend_pos: np.ndarray) -> np.ndarray:
        """(q,) bool: senseSphere points of an AR at ``c`` that would be frontierPts."""
        rg = self.ranges
        pts = c + rg.r * rg.dirs
        free = self.shape.env.shape.contains(pts)
        if len(dep_pos):
            d, _ = cKDTree(dep_pos).query(pts, distance_upper_bound=rg.r * (1.0 + COVER_TOL))
            free &= ~np.isfinite(d)
        if len(pend_pos):
            free &= ~np.any(np.linalg.norm(pts[:, None, :] - pend_pos[None], axis=2) <= rg.r_claim, axis=1)
        return free

    def _keep_train_links(self, legs: Legs, v: np.ndarray, sl: np.ndarray) -> None:
        """Keep every mover that hangs on its (moving) holder's link alone connected to it.

        A mover beyond ``r_hold`` of every backbone AR but linked to its holder
        -- a train's follower -- is connected through it only. Two rules, over
        every such mover (waiting or on its final approach alike):

        * brakes, deepest first: a holder whose step would stretch that link
          past ``r_brake`` (halfway from ``r_follow`` to ``r_sc``, less the
          follower's step) waits; at rest it feels no noise, and its own holder
          then sees it still, so a brake travels up the train;
        * a follower whose own step would end neither within ``r_follow`` of
          the holder's next position nor within ``r_link`` of a backbone AR
          closes in on the holder instead (turning back to the backbone would
          cut its only link).

        Without them a holder that turns, or a follower whose target becomes
        reachable from the backbone (its rule then routes it back), breaks the
        link on shapes the leader starts outside of (their trains are long).

        Parameters
        ----------
        legs : Legs
        v : (m, 3) float
            The movers' commands (edited in place).
        sl : (m,) float
            Their step lengths.
        """
        rg, plan, movers, x, bb_pos = self.ranges, self.plan, legs.movers, legs.x, legs.bb_pos
        if len(movers) < 2:
            return
        local = {int(m): i for i, m in enumerate(movers)}
        holder_row = np.array([local.get(int(h), -1) for h in plan.holder[movers]], dtype=np.intp)
        if len(bb_pos):
            near_bb = np.min(np.linalg.norm(x[:, None, :] - bb_pos[None, :, :], axis=2), axis=1)
        else:
            near_bb = np.full(len(movers), np.inf)
        linked = np.zeros(len(movers), dtype=bool)
        has = holder_row >= 0
        linked[has] = np.linalg.norm(x[has] - x[holder_row[has]], axis=1) < rg.r
        # (Between r_link and r_hold the backbone rule still holds the mover: noise
        # carried it a little out, it routes back.)
        hanging = np.flatnonzero(linked & (near_bb > rg.r_hold))
        if len(hanging) == 0:
            return
        r_brake = 0.5 * (rg.r_follow + rg.r)
        depth = plan.depth[movers[hanging]]
        for i in hanging[np.argsort(-depth, kind="stable")]:
            j = holder_row[i]
            if np.linalg.norm(x[j] + v[j] * sl[j] - x[i]) > r_brake - sl[i]:
                v[j] = 0.0
        for i in hanging[np.argsort(depth, kind="stable")]:
            j = holder_row[i]
            nxt = x[j] + v[j] * sl[j]
            p = x[i] + v[i] * sl[i]
            if np.linalg.norm(p - nxt) <= rg.r_follow or (
                    len(bb_pos) and np.min(np.linalg.norm(bb_pos - p, axis=1)) <= rg.r_link):
                continue
            gap = nxt - x[i]
            v[i] = gap / max(float(np.linalg.norm(gap)), sl[i], 1e-12)

    def _tailgate(self, legs: Legs, v: np.ndarray, sl: np.ndarray) -> None:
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
        rg, plan, movers, x, t = self.ranges, self.plan, legs.movers, legs.x, legs.t
        w = np.flatnonzero(legs.wait)
        if len(w) == 0:
            return
        local = {int(m): i for i, m in enumerate(movers)}
        for i in w[np.argsort(plan.depth[movers[w]], kind="stable")]:
            h = int(plan.holder[movers[i]])
            if h not in local:
                continue
            j = local[h]
            nxt = x[j] + v[j] * sl[j]  # the holder's commanded next position
            u = t[i] - nxt
            du = np.linalg.norm(u)
            goal = t[i] if du <= rg.r_follow else nxt + rg.r_follow * u / du
            gap = goal - x[i]
            dg = np.linalg.norm(gap)
            cand = np.zeros(3) if dg <= rg.tol else gap / max(dg, sl[i])
            p = x[i] + cand * sl[i]
            if np.linalg.norm(p - nxt) <= rg.r_follow or \
                    np.min(np.linalg.norm(legs.bb_pos - p, axis=1)) <= rg.r_link:
                v[i] = cand
