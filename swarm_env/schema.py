"""The observation schema: one table that every view of an AR's observation comes from.

Each row of :data:`OBS_SCHEMA` declares one observation key: its shape in the
symbols ``K`` (closeARs kept, ``k_close``) and ``Q`` (distinct senseSphere
points), its columns (the last axis) with a name, a unit and bounds, and the
*block* it is computed in. From this table come

* the Gymnasium spaces (``swarm_env.env`` builds its ``Dict`` from
  :meth:`ObsLayout.bounds`),
* the offsets of each key inside the compiled kernels' row buffers
  (:meth:`ObsLayout.offsets`; the ``close`` block holds seven keys one after
  another in each AR's row),
* the flat layout and scaling of ``FlattenObservation`` (:func:`entry_scale`),
* the named columns :data:`SELF`, :data:`CLOSE_FLAG`, :data:`CLOSE_HOPS`,
  :data:`BROADCAST`, :data:`PARENT` (``obs["self"][..., SELF.hops_leader]``).

Bounds are written in the units of the configuration: ``r`` is ``r_sc``,
``p`` the number of AR slots. Lengths carry a small slack because a float32
distance just below a bound can round onto it. This module knows nothing of
Gymnasium or PettingZoo: plain tuples and numpy arrays.
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass

import numpy as np

__all__ = [
    "Column",
    "Field",
    "OBS_SCHEMA",
    "OBS_KEYS",
    "ObsLayout",
    "ObsArrays",
    "entry_scale",
    "SELF",
    "CLOSE_FLAG",
    "CLOSE_HOPS",
    "BROADCAST",
    "PARENT",
    "F32_MAX",
]

F32_MAX = float(np.finfo(np.float32).max)


@dataclass(frozen=True)
class Column:
    """One entry of a key's last axis.

    ``bound`` names the range: ``"len1"`` (+-r_sc), ``"len2"`` (+-2 r_sc),
    ``"unit"`` ([0, 1]), ``"id"`` ([-1, p - 1]), ``"hops"`` ([-1, p]),
    ``"speed"`` ([0, max float32]), ``"free"`` (any finite float32).
    ``scale`` is what ``FlattenObservation(scale=True)`` divides the entry by:
    ``"r_sc"`` (lengths), ``"max_speed"`` (the largest S_i) or ``""`` (kept).
    """

    name: str
    bound: str
    scale: str = ""


@dataclass(frozen=True)
class Field:
    """One observation key: ``shape`` ends with ``len(columns)``; ``K``/``Q`` are symbols."""

    key: str
    shape: tuple[str | int, ...]
    columns: tuple[Column, ...]
    block: str
    doc: str


def _cols(names: tuple[str, ...], bound: str, scale: str = "") -> tuple[Column, ...]:
    return tuple(Column(n, bound, scale) for n in names)


_XYZ = ("x", "y", "z")

OBS_SCHEMA: tuple[Field, ...] = (
    Field("close_rel", ("K", 3), _cols(_XYZ, "len2", "r_sc"), "close",
          "relative coordinates of the K nearest closeARs (distance < 2 r_sc, A1), metres, zero-padded"),
    Field("close_mask", ("K", 1), _cols(("real",), "unit"), "close",
          "1 for a real closeAR, 0 for padding"),
    Field("close_id", ("K", 1), _cols(("id",), "id"), "close",
          "communication id of each closeAR (slot index, ``u_{id+1}``), -1 padding"),
    Field("close_hops", ("K", 2), _cols(("leader", "frontier"), "hops"), "close",
          "their BFS hop counts (to the leader, to the nearest frontierPt holder), -1 unreachable/padding"),
    Field("close_flags", ("K", 5),
          _cols(("neighbor", "sensing", "leader_parent", "frontier_parent", "is_leader"), "unit"), "close",
          "neighbour (< r_sc and line of sight), sensor on, is my parent in the leader tree, is my parent "
          "towards the nearest frontier holder, is the leader"),
    Field("parents_rel", (2, 3), (Column("x", "len1", "r_sc"), Column("y", "len1", "r_sc"),
                                  Column("z", "len1", "r_sc")), "close",
          "relative coordinates of my BFS parents: in the spanning tree T rooted at the leader, and towards "
          "the nearest frontierPt holder (Algorithm 1, line 6); zero if none"),
    Field("parents_id", (2, 1), _cols(("id",), "id"), "close",
          "their ids, -1 if none (the leader and the holders themselves have none)"),
    Field("frontier_rel", ("Q", 3), _cols(_XYZ, "len1", "r_sc"), "frontier",
          "own frontierPts relative to the AR (A2), zero where not a frontierPt"),
    Field("frontier_mask", ("Q", 1), _cols(("frontier",), "unit"), "frontier",
          "1 where senseSphere point q is a frontierPt"),
    Field("self", (5,), (Column("hops_leader", "hops"), Column("hops_frontier", "hops"),
                         Column("sensing", "unit"), Column("is_leader", "unit"),
                         Column("max_speed", "speed")), "self",
          "own hops to leader, own hops to nearest frontier holder, sensor on, is leader, S_i (m/s)"),
    Field("broadcast", (4,), _cols(("vx", "vy", "vz"), "free", "max_speed") + (Column("message", "free"),),
          "broadcast",
          "the leader's velocity command (m/s) and message from the previous step (A4)"),
    Field("global_pos", (3,), _cols(_XYZ, "free", "r_sc"), "global",
          "the leader's global position; zeros for every other AR"),
)
"""The observation of one AR, key by key, in the order of the flat layout and the kernels."""

OBS_KEYS: tuple[str, ...] = tuple(f.key for f in OBS_SCHEMA)
_FIELDS = {f.key: f for f in OBS_SCHEMA}


def _named(name: str, key: str) -> type[enum.IntEnum]:
    return enum.IntEnum(name, [(c.name, i) for i, c in enumerate(_FIELDS[key].columns)])


SELF = _named("SELF", "self")
"""Columns of ``self``: ``SELF.hops_leader`` .. ``SELF.max_speed``."""
CLOSE_FLAG = _named("CLOSE_FLAG", "close_flags")
"""Columns of ``close_flags``: ``CLOSE_FLAG.neighbor`` .. ``CLOSE_FLAG.is_leader``."""
CLOSE_HOPS = _named("CLOSE_HOPS", "close_hops")
"""Columns of ``close_hops``: ``CLOSE_HOPS.leader``, ``CLOSE_HOPS.frontier``."""
BROADCAST = _named("BROADCAST", "broadcast")
"""Columns of ``broadcast``: ``BROADCAST.vx`` .. ``BROADCAST.message``."""


class PARENT(enum.IntEnum):
    """Rows of ``parents_rel`` / ``parents_id``: the leader-tree and the frontier-tree parent."""

    leader = 0
    frontier = 1


def entry_scale(key: str, shape: tuple[int, ...], r_sc: float, max_speed: float) -> np.ndarray:
    """(size,) float64: what every entry of ``key`` (of ``shape``, C order) is divided by
    when scaled (the columns' ``scale``)."""
    by = {"": 1.0, "r_sc": float(r_sc), "max_speed": float(max_speed)}
    cols = np.array([by[c.scale] for c in _FIELDS[key].columns])
    full = tuple(shape) if len(cols) > 1 else tuple(shape) + (1,)
    return np.broadcast_to(cols, full).reshape(-1).copy()


class ObsArrays(Mapping):
    """Every observation key as one read-only array, some built on first access.

    Parameters
    ----------
    arrays : dict of str to ndarray
        The keys computed already.
    lazy : dict of str to callable
        ``key -> make()`` for the others (each called once, when first read).
    """

    def __init__(self, arrays: dict[str, np.ndarray], lazy: dict[str, Callable[[], np.ndarray]]):
        self._arrays = arrays
        self._lazy = lazy

    def __getitem__(self, key: str) -> np.ndarray:
        arr = self._arrays.get(key)
        if arr is None:
            make = self._lazy.pop(key)  # KeyError for an unknown key, as a dict raises
            arr = make()
            arr.setflags(write=False)
            self._arrays[key] = arr
        return arr

    def __iter__(self) -> Iterator[str]:
        return iter(OBS_KEYS)

    def __len__(self) -> int:
        return len(OBS_KEYS)

    def __contains__(self, key: object) -> bool:
        return key in OBS_KEYS

    def __repr__(self) -> str:
        return f"{type(self).__name__}({list(OBS_KEYS)})"

    def __reduce__(self):
        # Pickled (e.g. sent to another process) as the plain dict of its arrays.
        return dict, (dict(self.items()),)


class ObsLayout:
    """The schema with its symbols bound: shapes, bounds and block offsets of one env.

    Parameters
    ----------
    k_close : int
        K, closeARs kept per AR.
    n_points : int
        Q, distinct senseSphere points.
    n_slots : int
        AR slots (the id and hop bounds).
    r_sc : float
        Coverage radius, metres (the length bounds).
    """

    def __init__(self, k_close: int, n_points: int, n_slots: int, r_sc: float):
        self.k, self.q, self.p, self.r = int(k_close), int(n_points), int(n_slots), float(r_sc)
        dims = {"K": self.k, "Q": self.q}
        self.shapes: dict[str, tuple[int, ...]] = {}
        for f in OBS_SCHEMA:
            shape = tuple(dims[d] if isinstance(d, str) else int(d) for d in f.shape)
            # A single column is a scalar per entry: (K, 1) is stored as (K,).
            self.shapes[f.key] = shape[:-1] if len(f.columns) == 1 and len(shape) > 1 else shape
        self.sizes = {key: int(np.prod(s)) for key, s in self.shapes.items()}
        self._offsets: dict[str, np.ndarray] = {}
        self._slices: dict[str, list] = {}

    def keys(self, block: str | None = None) -> tuple[str, ...]:
        """The keys (of ``block``, or all) in schema order."""
        return tuple(f.key for f in OBS_SCHEMA if block is None or f.block == block)

    def offsets(self, block: str) -> np.ndarray:
        """(m + 1,) int64: where each key of ``block`` starts in a row of the block, and its width.

        The kernels write a block as one row per AR, its keys one after another
        in schema order; key ``j`` occupies ``offsets[j]:offsets[j + 1]``.
        """
        cached = self._offsets.get(block)
        if cached is None:
            sizes = [self.sizes[key] for key in self.keys(block)]
            cached = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
            cached.setflags(write=False)
            # (key, start, stop, shape) per key, for views(): built once, used every step.
            self._slices[block] = [(key, int(cached[j]), int(cached[j + 1]), self.shapes[key])
                                   for j, key in enumerate(self.keys(block))]
            self._offsets[block] = cached
        return cached

    def views(self, buf: np.ndarray, block: str) -> dict[str, np.ndarray]:
        """The keys of ``block`` as views into ``buf`` (..., width) float32, shaped per key."""
        if block not in self._slices:
            self.offsets(block)
        lead = buf.shape[:-1]
        return {key: buf[..., a:b].reshape(lead + shape) for key, a, b, shape in self._slices[block]}

    def _bound(self, bound: str) -> tuple[float, float]:
        slack = 1e-4 * self.r + 1e-3
        return {
            "len1": (-self.r - slack, self.r + slack),
            "len2": (-2.0 * self.r - slack, 2.0 * self.r + slack),
            "unit": (0.0, 1.0),
            "id": (-1.0, self.p - 1.0),
            "hops": (-1.0, float(self.p)),
            "speed": (0.0, F32_MAX),
            "free": (-F32_MAX, F32_MAX),
        }[bound]

    def bounds(self, key: str) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) float32 arrays of ``key``'s shape."""
        cols = _FIELDS[key].columns
        lo = np.array([self._bound(c.bound)[0] for c in cols], np.float32)
        hi = np.array([self._bound(c.bound)[1] for c in cols], np.float32)
        shape = self.shapes[key]
        if len(cols) == 1:
            return np.full(shape, lo[0], np.float32), np.full(shape, hi[0], np.float32)
        return np.broadcast_to(lo, shape).copy(), np.broadcast_to(hi, shape).copy()

    def table(self) -> str:
        """The schema as a Markdown table (key, shape, named columns, content)."""
        rows = ["| key | shape | columns (last axis) | content |", "|---|---|---|---|"]
        for f in OBS_SCHEMA:
            dims = f.shape[:-1] if len(f.columns) == 1 else f.shape
            shape = "(" + ", ".join(str(d) for d in dims) + ("," if len(dims) == 1 else "") + ")"
            cols = ", ".join(c.name for c in f.columns) if len(f.columns) > 1 else "-"
            rows.append(f"| `{f.key}` | {shape} | {cols} | {f.doc.replace('``', '`')} |")
        return "\n".join(rows)
