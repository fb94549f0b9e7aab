"""Algorithm 3 of the paper (Section 5) and the shape change (Section 6.1.2)."""

from __future__ import annotations

import numpy as np

from ..phases import Phase
from .algorithm1 import Algorithm1, frontier_holders
from .flocking import Flocking
from .rejoin import Rejoin
from .rendezvous import Rendezvous
from .state import Memory, Role, Step

__all__ = ["Algorithm3", "ShapeChange"]


class Algorithm3:
    """Phase :attr:`Phase.DONE`: the formation stands (or flocks) and holes are covered.

    When frontierPts reappear after failures, or new ARs are added, the new
    ARs rendezvous at the leader, which stays still (Algorithm 3, line 2; the
    rendezvous builds their tree, lines 4-5), and Algorithm 1's loop covers the
    holes with the spares (lines 6-16, Section 5). While flocking
    (Section 6.1) Algorithm 3 is suspended; afterwards the ARs re-localise.

    Parameters
    ----------
    memory : Memory
    rendezvous, algorithm1, rejoin, flocking
        The units it hands over to.
    """

    def __init__(self, memory: Memory, rendezvous: Rendezvous, algorithm1: Algorithm1,
                 rejoin: Rejoin, flocking: Flocking):
        self.mem, self.rendezvous, self.algorithm1 = memory, rendezvous, algorithm1
        self.rejoin, self.flocking = rejoin, flocking

    def step(self, step: Step) -> Phase:
        """Flock, gather new ARs (Algorithm 3, line 2), or cover the holes (lines 7-16), for one step."""
        flock = self.flocking
        if flock.auto:
            flock.auto = False
            flock.start(flock.default)
        if flock.active:
            return flock.step(step)
        if flock.relocalise:
            flock.relocalise_all(step)
        if self.mem.any_alive(Role.NEW):
            return self.rendezvous.regroup(step)
        if np.any(frontier_holders(step.obs)) and self.mem.any_alive(Role.REST):
            # Algorithm 3: frontierPts reappeared (failures) -- cover the holes with spares.
            step.note("algorithm 3")
            return self.algorithm1.step(step)
        self.rejoin.mark_cut_off(step)
        return Phase.DONE


class ShapeChange:
    """Section 6.1.2: the user gave a new shape.

    Every AR switches its sensor off, all rendezvous at the still leader, then
    Algorithm 1 runs on the new shape.

    Parameters
    ----------
    memory : Memory
    rendezvous, algorithm1, flocking
        The units whose state a new shape resets.
    """

    def __init__(self, memory: Memory, rendezvous: Rendezvous, algorithm1: Algorithm1,
                 flocking: Flocking):
        self.mem, self.rendezvous, self.algorithm1, self.flocking = (memory, rendezvous, algorithm1,
                                                                     flocking)

    def apply(self, step: Step) -> Phase:
        """Drop the old formation and start the rendezvous; returns :attr:`Phase.RENDEZVOUS`."""
        step.note("shape change")
        step.sensor[:] = -1.0
        self.algorithm1.trip.mover = None
        self.flocking.cancel()
        self.mem.forget_deployments()
        return self.rendezvous.begin(step, initial=True)
