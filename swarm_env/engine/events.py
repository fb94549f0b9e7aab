"""World events made between steps (Section 5, Section 6.1.2): checked here, before any change.

One validator per input, shared by every adapter: the ParallelEnv's
``destroy`` / ``add_agents`` and the vector env's ``destroy(k, ...)`` /
``add_agents(k, ...)`` reach the engine only through these functions, so an
event with a bad argument raises before the swarm is touched.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .view import SwarmView

__all__ = ["destroy_slots", "add_count"]


def _is_int(x: Any) -> bool:
    # int() would turn True or 1.5 into slot 1 (u_2).
    return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))


def destroy_slots(view: SwarmView, agents: Any) -> list[int]:
    """The slots of the ARs a ``destroy`` names, checked against the swarm ``view``.

    Parameters
    ----------
    view : SwarmView
    agents : str, int, or a sequence (or 1-D array) of them
        Agent names (``"u_2"``) or slot indices.

    Returns
    -------
    list of int
        The slots, in the order given.

    Raises
    ------
    RuntimeError
        Before the first episode.
    TypeError, ValueError
        For anything but names and indices of slots that hold (or held) an AR.
    """
    if not view.started:
        raise RuntimeError("destroy() called before the first episode: call reset() first")
    n = view.n_slots
    if isinstance(agents, str) or _is_int(agents):
        agents = [agents]
    elif not ((isinstance(agents, Sequence) and not isinstance(agents, (str, bytes)))
              or (isinstance(agents, np.ndarray) and agents.ndim == 1)):
        raise TypeError(f"destroy() takes an agent name, a slot index or a sequence of them, "
                        f"got {type(agents).__name__}")
    mapping = view.agent_name_mapping
    slots = []
    for a in agents:
        if isinstance(a, str):
            if a not in mapping:
                raise ValueError(f"unknown agent {a!r}; agents are 'u_1'..'u_{n}'")
            slots.append(mapping[a])
        elif _is_int(a):
            if not 0 <= a < n:
                raise ValueError(f"AR index out of range 1..{n - 1}: {a}")
            slots.append(int(a))
        else:
            raise TypeError(f"destroy(): agents are names ('u_2') or slot indices (int), "
                            f"got {a!r} ({type(a).__name__})")
    alive, destroyed = view.alive, view.destroyed
    unused = [view.possible_agents[i] for i in slots if not (alive[i] or destroyed[i])]
    if unused:
        # Destroying a reserve slot never added would silently use it up.
        raise ValueError(f"cannot destroy {unused}: reserve slots never added with add_agents()")
    return slots


def add_count(view: SwarmView, m: Any) -> int:
    """The number of reserve ARs an ``add_agents(m)`` adds, checked (an int, inside an episode)."""
    if view.done:
        raise RuntimeError("add_agents() called outside an episode: call reset() first")
    # int() would accept 1.5, True or "1" and add one AR.
    if not _is_int(m):
        raise TypeError(f"add_agents(m): m must be an int (ARs to add), got {m!r} "
                        f"({type(m).__name__})")
    return int(m)
