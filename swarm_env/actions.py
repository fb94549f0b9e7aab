"""The action dict that controllers hand back, carrying the array its values are rows of."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["ActionDict"]

_FLOATS = (np.dtype(np.float32), np.dtype(np.float64))


class ActionDict(dict):
    """``{agent: (5,) float32}``, the PettingZoo action dict, built over one (m, 5) array.

    Its values are the rows of :attr:`array`, in the order of the keys, so
    consumers that want the stacked actions (the ParallelEnv's parser,
    :class:`~swarm_env.policies.VectorPolicy`) read the array instead of
    re-stacking m small ones. Editing a row in place edits the array too;
    any change through the dict API (setting, deleting, ``update``, ...)
    sets :attr:`array` to None, and readers then take the dict's values, so
    the two never disagree.

    Parameters
    ----------
    agents : sequence of str
        The keys, one per row.
    array : (m, 5) float32
        The actions; kept, not copied.

    Attributes
    ----------
    array : (m, 5) float32 or None
    """

    __slots__ = ("array",)

    def __init__(self, agents: Sequence[str], array: np.ndarray):
        array = np.asarray(array)
        if array.ndim != 2 or array.shape[0] != len(agents):
            raise ValueError(f"array has shape {array.shape}; expected ({len(agents)}, 5)")
        super().__init__(zip(agents, array))
        self.array: np.ndarray | None = array if len(self) == len(agents) else None

    def stacked(self) -> np.ndarray | None:
        """:attr:`array` if it still holds the dict's values in key order (float32 or float64,
        as numpy would stack them), else None."""
        arr = self.array
        return arr if arr is not None and arr.dtype in _FLOATS else None

    # Every way the dict API changes a dict: the array no longer matches it.
    def __setitem__(self, key: Any, value: Any) -> None:
        self.array = None
        super().__setitem__(key, value)

    def __delitem__(self, key: Any) -> None:
        self.array = None
        super().__delitem__(key)

    def __ior__(self, other: Any) -> ActionDict:
        self.array = None
        return super().__ior__(other)

    def clear(self) -> None:
        self.array = None
        super().clear()

    def pop(self, *args: Any) -> Any:
        self.array = None
        return super().pop(*args)

    def popitem(self) -> tuple:
        self.array = None
        return super().popitem()

    def setdefault(self, key: Any, default: Any = None) -> Any:
        if key not in self:
            self.array = None
        return super().setdefault(key, default)

    def update(self, *args: Any, **kwargs: Any) -> None:
        self.array = None
        super().update(*args, **kwargs)

    def __reduce__(self):
        # (As a plain dict's items, rebuilt with the array: a pickled copy keeps the fast path.)
        arr = self.array
        if arr is None:
            return _from_items, (list(self.items()),)
        return ActionDict, (list(self), arr)


def _from_items(items: list) -> ActionDict:
    out = ActionDict([], np.zeros((0, 5), np.float32))
    out.update(items)
    return out
