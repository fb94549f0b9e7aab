"""Partitions after failures (not in the paper): cut-off ARs find their way back to the leader."""

from __future__ import annotations

import numpy as np

from swarm_env.schema import CLOSE_HOPS, SELF

from .._paper_nav import speed_limited
from ..phases import Phase
from .rendezvous import Rendezvous
from .state import Memory, Role, Settings, Step

__all__ = ["Rejoin"]


class Rejoin:
    """Deployed ARs that failures cut off from the leader's network rejoin it.

    They know it locally: the BFS of Section 4.1 no longer reaches them (hop
    count -1). Such an AR, once it sees a connected closeAR (A1), switches its
    sensor off, moves to it and, when the BFS reaches it again, rendezvouses at
    the leader as a spare; Algorithm 3 covers its post. This runs beside every
    phase.

    Parameters
    ----------
    settings : Settings
    memory : Memory
    rendezvous : Rendezvous
        Replanned when a rejoining AR is back during a rendezvous.
    """

    def __init__(self, settings: Settings, memory: Memory, rendezvous: Rendezvous):
        self.cfg, self.mem, self.rendezvous = settings, memory, rendezvous

    def mark_cut_off(self, step: Step) -> None:
        """Deployed ARs that the leader's BFS no longer reaches give up their posts."""
        mem, ids = self.mem, step.ids
        cut = (step.own[:, SELF.hops_leader] < 0) & (mem.role[ids] == Role.DEPLOYED)
        if np.any(cut):
            slots = ids[cut]
            mem.role[slots] = Role.REJOIN
            mem.anchored[slots] = False
            mem.deploy_anchor[slots] = -1
            step.note(f"rejoin {slots.tolist()}")

    def active(self, step: Step) -> bool:
        """Whether any present AR is on its way back."""
        return bool(np.any(self.mem.role[step.ids] == Role.REJOIN))

    def guide(self, step: Step, phase: Phase) -> None:
        """Move the cut-off ARs towards a closeAR that is connected (A1 + BFS hops)."""
        mem, obs = self.mem, step.obs
        rows = mem.rows(step, mem.role == Role.REJOIN)
        back = step.own[rows, SELF.hops_leader] >= 0
        if np.any(back):
            mem.role[step.ids[rows[back]]] = Role.NEW
            if phase == Phase.RENDEZVOUS:
                self.rendezvous.replan(step)
        rows = rows[~back]
        if len(rows) == 0:
            return
        seen = (obs["close_hops"][rows, :, CLOSE_HOPS.leader] >= 0) & (obs["close_id"][rows] >= 0)
        has = seen.any(axis=1)
        k = np.argmax(seen, axis=1)
        rel = obs["close_rel"][rows, k].astype(np.float64)
        go = rows[has]
        # Only an AR that sees the way back gives up its post; the others keep covering.
        step.sensor[go] = -1.0
        step.velocity[go] = speed_limited(rel[has], self.cfg.dt,
                                          step.own[go, SELF.max_speed].astype(np.float64))
