"""Flocking of the formed swarm (Sections 1 and 6.1): the leader's velocity, broadcast (A4)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from swarm_env.schema import SELF

from .._paper_nav import ancestor_chains, localise, speed_limited
from ..phases import Phase
from .state import LEADER, Memory, Settings, Step

__all__ = ["Formation", "Flocking", "check_velocity"]


def check_velocity(v: Sequence[float]) -> np.ndarray:
    """(3,) float: a flock velocity (m/s); ``ValueError`` unless 3 finite numbers."""
    arr = np.asarray(v, dtype=np.float64).reshape(-1)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"flock velocity={v!r} is invalid: allowed 3 finite numbers (m/s)")
    return arr


@dataclass
class Formation:
    """The formation as it was when the flock started, by slot.

    Attributes
    ----------
    depth : (n,) int
        Depth in the formation tree (each AR's ``u_f``; the leader for the others).
    parent : (n,) int
        Parent in that tree (-1: the leader, dead ARs).
    offset : (n, 3) float
        Each AR's offset from the leader, measured through the tree.
    p_ref : (3,) float
        The leader's reference track ``p0 + v t``.
    paused : bool
        Whether the flock is repairing stretched edges.
    edge0 : (n,) float
        Each tree edge's length at the start.
    """

    depth: np.ndarray
    parent: np.ndarray
    offset: np.ndarray
    p_ref: np.ndarray
    paused: bool
    edge0: np.ndarray


class Flocking:
    """Flocking, run within phase :attr:`Phase.DONE` (Section 6.1).

    The leader broadcasts its velocity with message ``1`` (> 0.5 means *flock*);
    every AR applies it (A4) and corrects its own noise drift towards its place
    in the formation. The flock pauses whenever a formation edge reaches
    ``r_sc - flock_slack`` and resumes once every edge is back within
    ``max(r_sc - 2 flock_slack, start + sigma)``.

    Parameters
    ----------
    settings : Settings
    memory : Memory
    default : (3,) float or None
        Velocity to flock with as soon as the shape is formed (``flock_velocity``).
    """

    def __init__(self, settings: Settings, memory: Memory, default: np.ndarray | None):
        self.cfg, self.mem, self.default = settings, memory, default
        self.velocity: np.ndarray | None = None
        self.formation: Formation | None = None
        self.auto = default is not None
        self.relocalise = False

    @property
    def active(self) -> bool:
        """Whether the swarm flocks."""
        return self.velocity is not None

    def start(self, velocity: Sequence[float]) -> None:
        """Flock with ``velocity`` (m/s, ``|v| <= 0.5 S_1``) from the next formed step."""
        v = check_velocity(velocity)
        s1 = self.cfg.s1
        if np.linalg.norm(v) > 0.5 * s1 + 1e-12:
            raise ValueError(f"velocity={velocity!r} is invalid: allowed |v| <= 0.5 S_1 "
                             f"({0.5 * s1:g} m/s), leaving room for drift corrections")
        self.velocity = v
        self.formation = None  # recorded at the first flocking step

    def cancel(self) -> None:
        """Stop flocking without re-localising (a new shape follows)."""
        self.velocity = None
        self.formation = None

    def stop(self) -> None:
        """Stop the flock; the ARs re-localise from their measured vectors at the next step."""
        self.cancel()
        self.relocalise = True

    def step(self, step: Step) -> Phase:
        """All ARs apply the leader's broadcast velocity (A4) and correct their own drift.

        Each AR's reference is its offset from the leader when the flock started (measured
        through the formation tree) plus the leader's reference track ``p0 + v t``; the
        correction is capped at ``S_i - |v|`` so the formation's velocity is kept exactly.
        """
        cfg, mem, ids = self.cfg, self.mem, step.ids
        v_l = self.velocity
        if self.formation is None:
            self.formation = self._record(step)
            step.note("flocking")
        fr = self.formation
        cur = self._localise_tree(step, fr.depth)
        gap = fr.p_ref + fr.offset[ids] - cur[ids]
        s = step.own[:, SELF.max_speed].astype(np.float64)
        # Formation-tree edge lengths, from the positions just localised (measured vectors).
        par = fr.parent[ids]
        has = par >= 0
        edge = np.zeros(len(ids))
        edge[has] = np.linalg.norm(cur[ids[has]] - cur[par[has]], axis=1)
        # An edge is stretched near r_sc - flock_slack; repaired once back below the larger of
        # r_sc - 2 flock_slack and its length at the start plus sigma.
        relaxed = np.maximum(cfg.r_sc - 2.0 * cfg.flock_slack, fr.edge0[ids] + cfg.sigma)
        if fr.paused:
            fr.paused = bool(np.any(edge > relaxed))
        else:
            fr.paused = bool(np.any(edge > cfg.r_sc - cfg.flock_slack))
        if fr.paused:
            self._repair(step, cur, relaxed, s)
        else:
            err = gap * (cfg.flock_gain / cfg.dt)
            room = np.maximum(s - np.linalg.norm(v_l), 0.0)
            emag = np.linalg.norm(err, axis=1)
            err *= np.where(emag > room, room / np.maximum(emag, 1e-300), 1.0)[:, None]
            step.velocity[:] = v_l[None, :] + err
            fr.p_ref = fr.p_ref + v_l * cfg.dt
        mem.gk[ids] = cur[ids] + step.velocity * cfg.dt  # dead-reckoned until measured again
        step.message = 1.0
        return Phase.DONE

    def relocalise_all(self, step: Step) -> None:
        """After flocking: every AR re-localises top-down from its measured vectors."""
        self.relocalise = False
        _, depth = self._tree()
        cur = self._localise_tree(step, depth)
        self.mem.gk[self.mem.alive] = cur[self.mem.alive]

    def _record(self, step: Step) -> Formation:
        """The formation tree, its edges and every AR's offset from the leader, now."""
        mem, n = self.mem, self.cfg.n
        par, depth = self._tree()
        cur = self._localise_tree(step, depth)
        edge0 = np.zeros(n)
        has = mem.alive & (par >= 0)
        edge0[has] = np.linalg.norm(cur[has] - cur[par[has]], axis=1)
        return Formation(depth=depth, parent=par, offset=cur - mem.g_leader,
                         p_ref=mem.g_leader.copy(), paused=False, edge0=edge0)

    def _tree(self) -> tuple[np.ndarray, np.ndarray]:
        """Formation parent of every alive AR (the u_f it was placed from; the leader for the
        others) and its depth in that tree."""
        mem, n = self.mem, self.cfg.n
        par = np.full(n, -1, dtype=np.intp)
        dep = mem.alive & (mem.deploy_anchor >= 0)
        par[dep] = mem.deploy_anchor[dep]
        bad = dep & ~mem.alive[np.maximum(par, 0)]
        par[bad] = -1
        others = mem.alive & (par < 0) & (np.arange(n) != LEADER)
        par[others] = LEADER
        anc = ancestor_chains(par)
        return par, (anc >= 0).sum(axis=1)

    def _localise_tree(self, step: Step, depth: np.ndarray) -> np.ndarray:
        """Positions of all ARs now, localised level by level from the leader (A4) down.

        Level ``d`` uses the measured vectors (A1) to ARs of the levels above, already placed
        this step; an AR that measures none of them keeps its dead-reckoned position.
        """
        mem = self.mem
        cur = mem.gk.copy()
        known = np.zeros(self.cfg.n, dtype=bool)
        known[LEADER] = True
        cur[LEADER] = mem.g_leader
        for d in range(1, int(depth.max(initial=0)) + 1):
            sel = np.flatnonzero(mem.alive & (depth == d))
            if len(sel) == 0:
                continue
            e, ok = localise(step.obs, step.row_of[sel], known, cur)
            cur[sel[ok]] = e[ok]
            known[sel] = True
        return cur

    def _repair(self, step: Step, cur: np.ndarray, relaxed: np.ndarray, s: np.ndarray) -> None:
        """Pause of the flock: restore stretched formation edges, top-down.

        The leader stands still. Level by level, an AR whose edge to its parent is (or,
        after the parent's move this step, would be) longer than ``relaxed`` heads for its
        place next to where its parent will be; every other AR commands zero velocity, so
        no process noise acts on it.
        """
        mem, fr, ids, n = self.mem, self.formation, step.ids, self.cfg.n
        disp = np.zeros((n, 3))
        lim = np.zeros(n)
        lim[ids] = relaxed
        smax = np.zeros(n)
        smax[ids] = s
        for d in range(1, int(fr.depth.max(initial=0)) + 1):
            sel = np.flatnonzero(mem.alive & (fr.depth == d))
            if len(sel) == 0:
                continue
            p = fr.parent[sel]
            there = cur[p] + disp[p]
            move = np.linalg.norm(cur[sel] - there, axis=1) > lim[sel]
            sel, p, there = sel[move], p[move], there[move]
            if len(sel):
                place = there + fr.offset[sel] - fr.offset[p]
                disp[sel] = speed_limited(place - cur[sel], self.cfg.dt, smax[sel]) * self.cfg.dt
        step.velocity[:] = disp[ids] / self.cfg.dt
