"""Distributed rendezvous at the leader (Section 4.2, Algorithm 2 of the paper's ref. [9])."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarm_env.schema import SELF

from .._paper_nav import ancestor_chains, localise, speed_limited, tree_parents
from ..phases import Phase
from .state import LEADER, LeaderShape, Memory, Role, Settings, Step

__all__ = ["Tree", "Rendezvous"]


@dataclass
class Tree:
    """Each AR's memory of the spanning tree T of a rendezvous (Section 4.1), by slot.

    Attributes
    ----------
    parent : (n,) int
        Parent in T (-1: the leader, or not in T).
    relp : (n, 3) float
        Measured vector to the parent when T was built (A1).
    anc : (n, D) int
        Ancestors in T, parent first (-1 past the leader).
    idx : (n,) int
        Index into ``anc`` of the ancestor being visited.
    met : (n,) int
        Descendants that have met the AR so far.
    ndesc : (n,) int
        Descendants taking part in the rendezvous.
    steps : int
        Steps spent in the current rendezvous (including the leader approach).
    """

    parent: np.ndarray
    relp: np.ndarray
    anc: np.ndarray
    idx: np.ndarray
    met: np.ndarray
    ndesc: np.ndarray
    steps: int = 0

    @classmethod
    def empty(cls, n: int) -> Tree:
        """No tree yet, for ``n`` slots."""
        return cls(parent=np.full(n, -1, dtype=np.intp), relp=np.zeros((n, 3)),
                   anc=np.full((n, 1), -1, dtype=np.intp), idx=np.zeros(n, dtype=np.intp),
                   met=np.zeros(n, dtype=np.int64), ndesc=np.zeros(n, dtype=np.int64))


class Rendezvous:
    """Phase :attr:`Phase.RENDEZVOUS`: every AR in T meets the leader (Section 4.2; Algorithm 1, line 1).

    A leaf visits its ancestors in turn with Eq. (8); an AR that has met all its
    descendants starts doing the same; it stops within ``rendezvous_tol`` of the
    leader, so that Eq. (7) holds at the end.

    Parameters
    ----------
    settings : Settings
    memory : Memory
        The ARs' shared memories.
    leader : LeaderShape
        The leader's shape, to decide whether it must approach it first.
    """

    def __init__(self, settings: Settings, memory: Memory, leader: LeaderShape):
        self.cfg, self.mem, self.leader = settings, memory, leader
        self.tree = Tree.empty(settings.n)

    def begin(self, step: Step, initial: bool = False) -> Phase:
        """Build T and each AR's ancestor list (Section 4.1).

        ``initial``: every non-leader AR takes part (start, shape change);
        otherwise only the unsettled ones (new ARs, spares, followers).
        """
        mem = self.mem
        if initial:
            part = mem.alive & (np.arange(self.cfg.n) != LEADER)
            self.tree.steps = 0
        else:
            part = mem.alive & np.isin(mem.role, (Role.NEW, Role.WAIT, Role.MOVE, Role.FOLLOW))
        self._plan(step, part)
        return Phase.RENDEZVOUS

    def regroup(self, step: Step) -> Phase:
        """Gather the unsettled ARs at the still leader, starting this step."""
        self.begin(step)
        return self.step(step)

    def replan(self, step: Step) -> None:
        """Rebuild T for the ARs still on their way (an AR died or appeared)."""
        self._plan(step, self.mem.alive & np.isin(self.mem.role, (Role.NEW, Role.WAIT, Role.MOVE)))

    def _plan(self, step: Step, part: np.ndarray) -> None:
        mem, tree, ids = self.mem, self.tree, step.ids
        rows_all = step.row_of[np.flatnonzero(mem.alive & (np.arange(self.cfg.n) != LEADER))]
        rows_all = rows_all[step.own[rows_all, SELF.hops_leader] >= 0]
        unreachable = mem.alive.copy()
        unreachable[ids[rows_all]] = False
        unreachable[LEADER] = False
        part = part & ~unreachable
        mem.role[part] = Role.WAIT
        lost = unreachable & (mem.role != Role.DEPLOYED)
        mem.role[lost] = Role.REJOIN
        mem.anchored[lost] = False
        parent, relp = tree_parents(step.obs, rows_all, self.cfg.tree_parent)
        tree.parent[:] = -1
        tree.parent[ids[rows_all]] = parent
        tree.relp[ids[rows_all]] = relp
        anc = ancestor_chains(tree.parent)
        depth = (anc >= 0).sum(axis=1)
        for d in range(1, anc.shape[1] + 1):
            sel = np.flatnonzero(part & (depth == d))
            if len(sel):
                # Positions composed from measured tree edges: the frame of the leader (A4).
                mem.gk[sel] = mem.gk[tree.parent[sel]] - tree.relp[sel]
        mem.anchored[part] = True
        ndesc = np.zeros(self.cfg.n, dtype=np.int64)
        up = anc[part[:, None] & (anc >= 0)]
        np.add.at(ndesc, up[part[up]], 1)
        tree.anc = anc
        tree.ndesc = ndesc
        tree.met[part] = 0
        tree.idx[part] = 0

    def step(self, step: Step) -> Phase:
        """One step of every moving AR towards its current ancestor (Eq. 8)."""
        cfg, mem, tree = self.cfg, self.mem, self.tree
        wait = mem.alive & (mem.role == Role.WAIT) & (tree.met >= tree.ndesc)
        # An AR that has met all its descendants starts visiting its ancestors.
        mem.role[wait] = Role.MOVE
        mem.anchored[wait] = False
        mem.est[wait] = mem.gk[wait]
        rows = mem.rows(step, mem.role == Role.MOVE)
        if len(rows):
            slots = step.ids[rows]
            e, ok = localise(step.obs, rows, mem.anchored, mem.gk)
            e = mem.track(slots, e, ok, cfg.dt)
            a = tree.anc[slots]
            valid = a >= 0
            g = mem.gk[np.where(valid, a, 0)]
            dist = np.linalg.norm(g - e[:, None, :], axis=2)
            i0 = tree.idx[slots]
            k = np.arange(a.shape[1])[None, :]
            r = np.arange(len(rows))
            # Meeting the current ancestor (within waypoint_tol) moves on to the next one.
            i1 = i0 + ((dist[r, i0] < cfg.waypoint_tol) & (a[r, i0] != LEADER))
            if cfg.lookahead:
                cond = valid & (k >= i0[:, None]) & (dist < cfg.r_safe)
                has = cond.any(axis=1)
                last = a.shape[1] - 1 - np.argmax(cond[:, ::-1], axis=1)
                i1 = np.where(has, np.maximum(last, i1), i1)
            passed = valid & (k >= i0[:, None]) & (k < i1[:, None])
            np.add.at(tree.met, a[passed], 1)
            tree.idx[slots] = i1
            tgt = a[r, i1]
            arrived = (tgt == LEADER) & (dist[r, i1] < cfg.rendezvous_tol)
            go = ~arrived
            step.velocity[rows[go]] = speed_limited(
                g[r, i1][go] - e[go], cfg.dt, step.own[rows[go], SELF.max_speed].astype(np.float64))
            done = slots[arrived]
            mem.role[done] = Role.REST
            mem.anchored[done] = True
            mem.gk[done] = e[arrived]
        if not mem.any_alive(Role.WAIT, Role.MOVE):
            return self._complete(step)
        return Phase.RENDEZVOUS

    def _complete(self, step: Step) -> Phase:
        """Eq. (7) holds: every alive AR in T is within rendezvous_eps of the leader.

        Unless the leader senses the shape (or senses already), it now approaches it
        (Section 4.2, last part) with the resting ARs following; else Algorithm 1 starts.
        """
        mem = self.mem
        step.note("rendezvous complete")
        leader_on = step.own[step.row_of[LEADER], SELF.sensing] > 0.5
        if leader_on or self.leader.sees(mem.g_leader, self.cfg):
            return Phase.FORM
        rest = mem.alive & (mem.role == Role.REST)
        mem.role[rest] = Role.FOLLOW
        mem.anchored[rest] = False
        mem.est[rest] = mem.gk[rest]
        step.note("leader approaches the shape")
        return Phase.APPROACH
