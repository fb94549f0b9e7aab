"""The leader's approach to the shape (Section 4.2, last part)."""

from __future__ import annotations

import numpy as np

from swarm_env.schema import SELF

from .._paper_nav import measured_rel, speed_limited
from ..phases import Phase
from .rendezvous import Rendezvous
from .state import LEADER, LeaderShape, Memory, Role, Settings, Step

__all__ = ["Approach"]


class Approach:
    """Phase :attr:`Phase.APPROACH`: the leader creeps towards the shape, the others follow.

    While no senseSphere point of the leader lies in the shape (and the leader is
    not inside it), the leader heads for the nearest of 2048 quasi-random interior
    points of the shape at ``leader_speed * S_1``; the following ARs aim at its
    next position, measured directly (A1). Once it senses the shape they settle
    on it again with a rendezvous.

    Parameters
    ----------
    settings : Settings
    memory : Memory
    leader : LeaderShape
    rendezvous : Rendezvous
        Settles the followers on the leader when it stops.
    """

    def __init__(self, settings: Settings, memory: Memory, leader: LeaderShape,
                 rendezvous: Rendezvous):
        self.cfg, self.mem, self.leader, self.rendezvous = settings, memory, leader, rendezvous

    def step(self, step: Step) -> Phase:
        """One step of the leader towards the shape, and of its followers after it."""
        cfg, mem = self.cfg, self.mem
        if self.leader.sees(mem.g_leader, cfg):
            return self.rendezvous.regroup(step)  # settle on the now still leader
        aim = self.leader.nearest_interior(mem.g_leader)
        lead_row = step.row_of[LEADER]
        s1 = float(step.own[lead_row, SELF.max_speed])
        v_l = speed_limited((aim - mem.g_leader)[None], cfg.dt, np.array([cfg.leader_speed * s1]))[0]
        step.velocity[lead_row] = v_l
        rows = mem.rows(step, mem.role == Role.FOLLOW)
        if len(rows):
            slots = step.ids[rows]
            rel, ok = measured_rel(step.obs, rows, np.zeros(len(rows), dtype=np.intp))
            e = mem.track(slots, mem.g_leader - rel, ok, cfg.dt)
            goal = mem.g_leader + v_l * cfg.dt
            s_i = step.own[rows, SELF.max_speed].astype(np.float64)
            step.velocity[rows] = speed_limited(goal - e, cfg.dt, s_i)
        return Phase.APPROACH
