"""The concurrent controller's first phases: whether to gather, and the gathering (Section 4.2)."""

from __future__ import annotations

import numpy as np

from ...policies.phases import Phase, PhaseUnit
from .state import Ranges, ShapeView, Step

__all__ = ["Start", "Gather"]


class Start:
    """Phase :attr:`Phase.START`: gather at the leader first, or form at once.

    Parameters
    ----------
    shape : ShapeView
    rendezvous : bool or None
        The constructor's choice; None gathers only if the leader's senseSphere
        holds no shapePt.
    gather, form : PhaseUnit
        The units this step goes on with.
    """

    def __init__(self, shape: ShapeView, rendezvous: bool | None, gather: PhaseUnit[Step],
                 form: PhaseUnit[Step]):
        self.shape, self.rendezvous, self.gather, self.form = shape, rendezvous, gather, form

    def step(self, step: Step) -> Phase:
        """Decide, then run this step in the chosen phase."""
        gather = self.rendezvous
        if gather is None:
            gather = not self.shape.seen_from(step.pos[step.lead])
        return self.gather.step(step) if gather else self.form.step(step)


class Gather:
    """Phase :attr:`Phase.RENDEZVOUS`: Section 4.2 all at once; the leader approaches the shape.

    Every AR flies straight at full speed towards the leader and stops within
    ``0.75 eps`` (equal-speed motion towards a common point never lengthens a
    link), sensor off. While the leader's senseSphere holds no shapePt it creeps
    towards the nearest point of the shape sample at ``leader_speed``. Once it
    senses and Eq. (7) holds, everybody stops at that instant and the formation
    starts in the same step.

    Parameters
    ----------
    ranges : Ranges
    shape : ShapeView
    form : PhaseUnit
        The formation unit, run in the step Eq. (7) comes to hold.
    """

    def __init__(self, ranges: Ranges, shape: ShapeView, form: PhaseUnit[Step]):
        self.ranges, self.shape, self.form = ranges, shape, form

    def step(self, step: Step) -> Phase:
        """One step of the gathering (and the leader's approach)."""
        rg, lead, sensing, velocity, sensor = (self.ranges, step.lead, step.sensing, step.velocity,
                                               step.sensor)
        lp = step.pos[lead]
        ready = self.shape.seen_from(lp)
        if ready:
            if not sensing[lead]:
                sensor[lead] = 1.0
        else:
            sensor[lead] = -1.0
            samples = self.shape.samples
            d = samples[np.argmin(np.linalg.norm(samples - lp, axis=1))] - lp
            velocity[lead] = rg.leader_speed * d / max(np.linalg.norm(d), 1e-12)
        others = step.ok.copy()
        others[lead] = False
        gap = lp - step.pos
        dist = np.linalg.norm(gap, axis=1)
        far = others & (dist > rg.eps_stop)
        velocity[far] = gap[far] / np.maximum(np.maximum(dist[far], step.step_len[far]), 1e-12)[:, None]
        sensor[others & sensing] = -1.0
        # Eq. (7) holds once every AR is within epsilon: stop everyone at that
        # instant, so that later moves are formation moves only.
        if ready and sensing[lead] and np.all(dist[others] < rg.eps * (1.0 - 1e-9)):
            velocity[others] = 0.0
            return self.form.step(step)
        return Phase.RENDEZVOUS
