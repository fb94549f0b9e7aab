"""What the paper's controller and the concurrent one share: their phases and the leader's shape test.

Both controllers are split into phase units (``policies.paper``,
``baselines.concurrent``); each step the controller looks its current
:class:`Phase` up in a mapping to its unit and runs that unit, which answers
with the phase of the next step.
"""

from __future__ import annotations

from enum import Enum
from typing import Any, Protocol, TypeVar

import numpy as np

__all__ = ["Phase", "PhaseUnit", "leader_sees_shape"]

StepT = TypeVar("StepT", contravariant=True)


class Phase(str, Enum):
    """The phases of a formation controller (Kim 2022, Sections 4-6).

    A ``str`` enum: a phase compares equal to its name (``Phase.FORM == "form"``).
    """

    START = "start"
    """Nothing decided yet (the concurrent controller's first step)."""
    RENDEZVOUS = "rendezvous"
    """Section 4.2: the ARs gather at the leader until Eq. (7) holds."""
    APPROACH = "approach"
    """Section 4.2, last part: the leader creeps towards the shape, the others follow."""
    FORM = "form"
    """Algorithm 1 (and Algorithm 3, which reuses its loop): ARs are sent to frontierPts."""
    DONE = "done"
    """Formed: Algorithm 3 watches for holes; flocking (Section 6.1) may move the formation."""

    def __str__(self) -> str:
        return self.value

    def __format__(self, spec: str) -> str:
        return format(self.value, spec)


class PhaseUnit(Protocol[StepT]):
    """One phase of a controller: advances the swarm one step and names the next phase."""

    def step(self, step: StepT) -> Phase:
        """Write this phase's commands into ``step`` and return the phase of the next step."""
        ...


def leader_sees_shape(shape: Any, p: np.ndarray, r_sc: float, dirs: np.ndarray) -> bool:
    """Whether an AR at ``p`` has a shapePt in its senseSphere, or is inside the shape (A4).

    The second case covers shapes smaller than one coverage ball, which have no
    shapePt anywhere once the leader is inside them.

    Parameters
    ----------
    shape : Shape
        The user's shape (the leader's knowledge, A4).
    p : (3,) float
        The leader's global position.
    r_sc : float
        Sensing range: the radius of the senseSphere.
    dirs : (q, 3) float
        The senseSphere's unit directions (Section 3.1).
    """
    pts = np.vstack([p[None], p + r_sc * dirs])
    return bool(np.any(shape.contains(pts)))
