"""The one way a wrapper reaches the swarm under it: its read-only :class:`SwarmView`."""

from __future__ import annotations

from typing import Any

from ..engine.view import SwarmView, find_view

__all__ = ["view_of"]


def view_of(env: Any, who: str) -> SwarmView:
    """The :class:`SwarmView` of a SwarmEnv or of any wrapper of one.

    Raises ``TypeError`` naming ``who`` (the wrapper asking) for anything else.
    """
    view = find_view(env)
    if view is None:
        raise TypeError(f"{who} needs a SwarmEnv (or a wrapper of one), got "
                        f"{type(getattr(env, 'unwrapped', env)).__name__}")
    return view
