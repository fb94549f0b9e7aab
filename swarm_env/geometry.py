"""Shapes, containment and senseSphere points (Kim 2022, Section 3.1).

A *shape* is the user-specified 3D region the swarm must cover. It is either an
analytic primitive (:class:`Sphere`, :class:`Box`), a :class:`Union` of shapes, or
any watertight triangle mesh that trimesh loads (:class:`MeshShape`). Obstacles
use the same classes: an obstacle blocks the segment between two ARs when the
segment passes through it.

Everything here works on arrays of points at once and knows nothing of
Gymnasium or PettingZoo. Every shape class lives in this one module because
they share one small interface -- containment, senseSphere points, bounds, a
mesh, segments blocked -- that no other class implements.
"""

from __future__ import annotations

import copy
import os
import sys
import warnings
from abc import ABC, abstractmethod
from collections.abc import Sequence
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from . import _kernels as _k

if TYPE_CHECKING:
    import trimesh

# trimesh (with the scipy and networkx parts it loads) is imported where a mesh is
# made or read, not with the package: it is about half of `import swarm_env`, and
# the primitives (the paper's shapes) never need it.

def _is_trimesh(obj: object) -> bool:
    """Whether ``obj`` is a ``trimesh.Trimesh`` (never true while trimesh is not imported)."""
    tm = sys.modules.get("trimesh")
    return tm is not None and isinstance(obj, tm.Trimesh)


__all__ = [
    "Shape",
    "Sphere",
    "Box",
    "Union",
    "MeshShape",
    "as_shape",
    "sense_sphere_directions",
    "n_distinct_sense_points",
    "sample_interior",
]

# Relative tolerance used when deciding whether two floating point senseSphere
# points coincide: the paper's construction produces exact duplicates up to
# round-off (~1e-16), far below this.
_DEDUP_DECIMALS = 9


def _as_points(points: np.ndarray) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim == 1 and pts.shape[0] == 3:
        pts = pts[None, :]
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (n, 3), got {np.shape(points)}")
    return pts


def _as_vec3(value, name: str) -> np.ndarray:
    vec = np.array(value, dtype=np.float64).reshape(-1)  # a copy: never the caller's array
    if vec.shape != (3,) or not np.all(np.isfinite(vec)):
        raise ValueError(f"{name} must be 3 finite numbers, got {value!r}")
    return vec


class Shape(ABC):
    """A closed region of 3D space with vectorised containment."""

    @abstractmethod
    def contains(self, points: np.ndarray) -> np.ndarray:
        """Which points lie inside (or on the boundary of) the shape.

        Parameters
        ----------
        points : (n, 3) float
            Points in the inertial frame, metres.

        Returns
        -------
        inside : (n,) bool
        """

    def contains_sense_points(self, pos: np.ndarray, rows: np.ndarray, dirs: np.ndarray,
                              r: float) -> np.ndarray:
        """Which senseSphere points ``pos[i] + r * dirs`` of the ARs ``rows`` lie inside.

        Parameters
        ----------
        pos : (n, 3) float64
            AR positions.
        rows : (c,) int
            The ARs to test.
        dirs : (q, 3) float64
            Unit senseSphere directions.
        r : float
            Sense radius (r_sc).

        Returns
        -------
        inside : (c, q) bool
            The same as :meth:`contains` on the points; a primitive
            (:meth:`compiled_form`) tests them without building the point array.
        """
        form = self.compiled_form()
        if form is not None:
            return _k.sense_in_shape(pos, rows, dirs, r, *form)
        pts = _k.sense_points(pos, np.asarray(rows, dtype=np.int64), dirs, r)
        return self.contains(pts).reshape(len(rows), len(dirs))

    def compiled_form(self) -> tuple[int, np.ndarray, np.ndarray] | None:
        """``(kind, a, b)`` of a primitive whose containment the frontier kernel
        tests itself (:func:`~swarm_env._kernels.frontier_update`), or None."""
        return None

    @property
    @abstractmethod
    def bounds(self) -> np.ndarray:
        """(2, 3) float: axis-aligned bounding box ``[min, max]``."""

    @abstractmethod
    def to_trimesh(self) -> trimesh.Trimesh:
        """A watertight triangle mesh of the shape (for rendering and unions)."""

    @abstractmethod
    def translated(self, offset: Sequence[float]) -> Shape:
        """A copy of the shape moved by ``offset`` (3,) metres."""

    @property
    def volume(self) -> float:
        """Volume in cubic metres."""
        return float(self.to_trimesh().volume)

    def segments_blocked(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Whether each segment ``a[k] -> b[k]`` passes through the shape.

        Used for obstacles: two ARs sense and communicate only when the segment
        between them is not blocked (Section 3.1).

        Parameters
        ----------
        a, b : (m, 3) float
            Segment end points.

        Returns
        -------
        blocked : (m,) bool
        """
        a = _as_points(a)
        b = _as_points(b)
        if len(a) == 0:
            return np.zeros(0, dtype=bool)
        return _mesh_segments_blocked(self._ray_mesh, a, b) | self.contains(a) | self.contains(b)

    @cached_property
    def _ray_mesh(self) -> trimesh.Trimesh:
        return self.to_trimesh()

    def __or__(self, other: Shape) -> Union:
        return Union([self, other])


def _mesh_segments_blocked(mesh: trimesh.Trimesh, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = b - a
    length = np.linalg.norm(d, axis=1)
    blocked = np.zeros(len(a), dtype=bool)
    ok = length > 0
    if not np.any(ok):
        return blocked
    dirs = d[ok] / length[ok, None]
    locs, ray_idx, _ = mesh.ray.intersects_location(a[ok], dirs, multiple_hits=False)
    if len(ray_idx):
        hit_dist = np.linalg.norm(locs - a[ok][ray_idx], axis=1)
        sub = np.zeros(int(ok.sum()), dtype=bool)
        sub[ray_idx[hit_dist < length[ok][ray_idx]]] = True
        blocked[np.flatnonzero(ok)] = sub
    return blocked


class Sphere(Shape):
    """Ball of ``radius`` metres centred at ``center`` (3,)."""

    def __init__(self, radius: float, center: Sequence[float] = (0.0, 0.0, 0.0)):
        if not np.isfinite(radius) or radius <= 0:
            raise ValueError(f"Sphere radius must be a finite number > 0, got {radius!r}")
        self.radius = float(radius)
        self.center = _as_vec3(center, "Sphere center")

    def contains(self, points: np.ndarray) -> np.ndarray:
        pts = np.ascontiguousarray(_as_points(points))
        return _k.in_sphere(pts, self.center, self.radius**2)

    def compiled_form(self) -> tuple[int, np.ndarray, np.ndarray]:
        return 1, self.center, np.array([self.radius**2, 0.0, 0.0])

    @property
    def bounds(self) -> np.ndarray:
        return np.stack([self.center - self.radius, self.center + self.radius])

    @property
    def volume(self) -> float:
        return 4.0 / 3.0 * np.pi * self.radius**3

    def to_trimesh(self) -> trimesh.Trimesh:
        import trimesh

        mesh = trimesh.creation.icosphere(subdivisions=3, radius=self.radius)
        mesh.apply_translation(self.center)
        return mesh

    def translated(self, offset: Sequence[float]) -> Sphere:
        return Sphere(self.radius, self.center + _as_vec3(offset, "offset"))

    def segments_blocked(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        a = _as_points(a)
        b = _as_points(b)
        d = b - a
        dd = np.einsum("ij,ij->i", d, d)
        t = np.where(dd > 0, np.einsum("ij,ij->i", self.center - a, d) / np.where(dd > 0, dd, 1), 0)
        closest = a + np.clip(t, 0.0, 1.0)[:, None] * d
        diff = closest - self.center
        return np.einsum("ij,ij->i", diff, diff) <= self.radius**2

    def __repr__(self) -> str:
        return f"Sphere(radius={self.radius:g}, center={self.center.tolist()})"


class Box(Shape):
    """Axis-aligned box with side lengths ``extents`` (3,) centred at ``center`` (3,)."""

    def __init__(self, extents: Sequence[float], center: Sequence[float] = (0.0, 0.0, 0.0)):
        ext = _as_vec3(extents, "Box extents")
        if np.any(ext <= 0):
            raise ValueError(f"Box extents must all be > 0, got {ext.tolist()}")
        self.extents = ext
        self.center = _as_vec3(center, "Box center")

    @property
    def bounds(self) -> np.ndarray:
        half = self.extents / 2.0
        return np.stack([self.center - half, self.center + half])

    @property
    def volume(self) -> float:
        return float(np.prod(self.extents))

    def contains(self, points: np.ndarray) -> np.ndarray:
        pts = np.ascontiguousarray(_as_points(points))
        lo, hi = self.bounds
        return _k.in_box(pts, lo, hi)

    def compiled_form(self) -> tuple[int, np.ndarray, np.ndarray]:
        lo, hi = self.bounds
        return 2, np.ascontiguousarray(lo), np.ascontiguousarray(hi)

    def to_trimesh(self) -> trimesh.Trimesh:
        import trimesh

        return trimesh.creation.box(
            extents=self.extents, transform=trimesh.transformations.translation_matrix(self.center)
        )

    def translated(self, offset: Sequence[float]) -> Box:
        return Box(self.extents, self.center + _as_vec3(offset, "offset"))

    def segments_blocked(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        # Slab test: the segment a + t (b - a), t in [0, 1], meets the box.
        a = _as_points(a)
        b = _as_points(b)
        lo, hi = self.bounds
        d = b - a
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / d
            t1 = (lo - a) * inv
            t2 = (hi - a) * inv
        tmin = np.where(d == 0, np.where((a >= lo) & (a <= hi), -np.inf, np.inf), np.minimum(t1, t2))
        tmax = np.where(d == 0, np.where((a >= lo) & (a <= hi), np.inf, -np.inf), np.maximum(t1, t2))
        enter = np.max(tmin, axis=1)
        leave = np.min(tmax, axis=1)
        return (enter <= leave) & (leave >= 0.0) & (enter <= 1.0)

    def __repr__(self) -> str:
        return f"Box(extents={self.extents.tolist()}, center={self.center.tolist()})"


class Union(Shape):
    """Union of shapes; a point is inside when it is inside any member."""

    def __init__(self, shapes: Sequence[Shape]):
        shapes = list(shapes)
        if not shapes:
            raise ValueError("Union needs at least one shape")
        for s in shapes:
            if not isinstance(s, Shape):
                raise ValueError(f"Union members must be Shape objects, got {type(s).__name__}")
        self.shapes = shapes

    def contains(self, points: np.ndarray) -> np.ndarray:
        pts = _as_points(points)
        inside = np.zeros(len(pts), dtype=bool)
        for s in self.shapes:
            inside |= s.contains(pts)
        return inside

    @property
    def bounds(self) -> np.ndarray:
        b = np.stack([s.bounds for s in self.shapes])
        return np.stack([b[:, 0].min(axis=0), b[:, 1].max(axis=0)])

    @cached_property
    def _union_mesh(self) -> trimesh.Trimesh:
        import trimesh

        meshes = [s.to_trimesh() for s in self.shapes]
        if len(meshes) == 1:
            return meshes[0]
        return trimesh.boolean.union(meshes, engine="manifold")

    def to_trimesh(self) -> trimesh.Trimesh:
        return self._union_mesh.copy()

    @property
    def volume(self) -> float:
        return float(self._union_mesh.volume)

    def translated(self, offset: Sequence[float]) -> Union:
        return Union([s.translated(offset) for s in self.shapes])

    def segments_blocked(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        a = _as_points(a)
        b = _as_points(b)
        blocked = np.zeros(len(a), dtype=bool)
        for s in self.shapes:
            blocked |= s.segments_blocked(a, b)
        return blocked

    def __repr__(self) -> str:
        return f"Union({self.shapes!r})"


# trimesh merges vertices by rounding coordinates / trimesh.tol.merge (1e-8) to
# int64: beyond 2**63 * 1e-8 ~ 9.2e10 m that overflows and every vertex merges
# with unrelated ones. 1e10 m leaves a margin (and is far beyond any swarm).
MAX_MESH_COORD = 1e10


def _check_coordinates(mesh: trimesh.Trimesh, label: str) -> None:
    """Refuse vertex coordinates that are not finite or beyond :data:`MAX_MESH_COORD`."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    if not np.all(np.isfinite(v)):
        raise ValueError(f"shape {label!r} has non-finite vertex coordinates (NaN or inf)")
    mag = float(np.abs(v).max())
    if mag > MAX_MESH_COORD:
        lo, hi = v.min(axis=0), v.max(axis=0)
        raise ValueError(
            f"shape {label!r} has vertex coordinates up to {mag:.3g} m (bounds "
            f"[{', '.join(f'{x:.3g}' for x in lo)}] .. [{', '.join(f'{x:.3g}' for x in hi)}]): "
            f"beyond {MAX_MESH_COORD:.0e} m they are too large for float precision (its corners "
            "cannot be told apart and joined into a closed surface); scale the mesh to metres "
            "or move it near the origin"
        )


def _degenerate_hint(mesh: trimesh.Trimesh) -> str:
    """Why a mesh is open when its corners collapsed: coordinates large for their precision."""
    f = np.asarray(mesh.faces)
    repeated = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])
    degenerate = int(np.count_nonzero(repeated | (mesh.area_faces <= 0.0)))
    if not degenerate:
        return ""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    mag = float(np.abs(v).max())
    span = float(np.ptp(v, axis=0).max())
    hint = f"; {degenerate} of {len(f)} faces are degenerate (corners coincide)"
    # A mesh far from the origin for its size: the file's numbers (float32 in
    # STL, GLB and binary PLY: 7 digits) could not keep its corners apart.
    if mag > 1e4 * span:
        hint += (f": its coordinates reach {mag:.3g} m while it spans {span:.3g} m, too large for "
                 "the precision of the file's numbers; move the mesh near the origin")
    return hint


def _merge_overlapping_bodies(mesh: trimesh.Trimesh, label: str) -> trimesh.Trimesh:
    """One solid for a mesh whose closed bodies overlap (their union, by manifold3d).

    Ray parity counts a point inside two overlapping bodies as outside (and the
    mesh volume counts the overlap twice). Disjoint bodies and inside-out bodies
    nested in others (cavities) are left as they are: parity is right for them.
    """
    import trimesh

    if mesh.body_count < 2:
        return mesh
    bodies = mesh.split(only_watertight=False)
    solids = [b for b in bodies if b.volume > 0]
    if len(solids) < 2:
        return mesh
    total = sum(float(b.volume) for b in solids)
    try:
        union = trimesh.boolean.union(solids, engine="manifold")
    except Exception as exc:  # manifold3d refuses some inputs (self-intersecting bodies)
        raise ValueError(f"shape {label!r} holds {len(bodies)} bodies that could not be joined into "
                         f"one solid ({type(exc).__name__}: {exc}); merge them into one closed "
                         "surface") from None
    if float(union.volume) >= total * (1.0 - 1e-9):
        return mesh  # no overlap
    if len(solids) < len(bodies):
        raise ValueError(f"shape {label!r} holds overlapping bodies and inside-out ones (cavities): "
                         "their union is ambiguous; merge them into one closed surface")
    return union


class MeshShape(Shape):
    """A watertight triangle mesh, from a :class:`trimesh.Trimesh` or a file.

    Containment uses :meth:`trimesh.Trimesh.contains` (ray parity, exact for
    watertight meshes; accelerated by Embree when ``embreex`` is installed).
    """

    def __init__(self, mesh: trimesh.Trimesh, source: str | None = None):
        if not _is_trimesh(mesh):
            raise ValueError(f"MeshShape needs a trimesh.Trimesh, got {type(mesh).__name__}")
        label = source or "mesh"
        if len(mesh.faces) == 0 or len(mesh.vertices) == 0:
            raise ValueError(f"shape {label!r} is an empty mesh (no faces)")
        _check_coordinates(mesh, label)
        if not mesh.is_watertight:
            raise ValueError(
                f"shape {label!r} is not watertight: containment is undefined for open meshes; "
                "repair it (e.g. trimesh.repair.fill_holes) or use a primitive" + _degenerate_hint(mesh)
            )
        if mesh.volume < 0:
            mesh = mesh.copy()
            mesh.invert()
        mesh = _merge_overlapping_bodies(mesh, label)
        if not mesh.volume > 0:
            raise ValueError(f"shape {label!r} encloses no volume")
        self.mesh = mesh
        self.source = source

    @classmethod
    def from_file(cls, path: str | os.PathLike) -> MeshShape:
        """Load any mesh file trimesh reads (STL, OBJ, PLY, GLB, OFF, ...).

        Raises
        ------
        ValueError
            Naming the file and what is wrong: missing, not a regular file,
            empty, corrupt or unreadable in its format, or a mesh that is no
            closed surface (see :class:`MeshShape`).
        """
        import trimesh

        path = os.fspath(path)
        if not os.path.exists(path):
            raise ValueError(f"shape file {path!r} does not exist")
        if os.path.isdir(path):
            raise ValueError(f"shape file {path!r} is a directory, not a mesh file")
        if not os.path.isfile(path):
            raise ValueError(f"shape file {path!r} is not a regular file (a device, pipe or socket): "
                             "give the path of a mesh file")
        if os.path.getsize(path) == 0:
            raise ValueError(f"shape file {path!r} is empty (0 bytes): no mesh in it")
        fmt = os.path.splitext(path)[1].lstrip(".").upper() or "mesh"
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                loaded = trimesh.load(path, force="mesh")
        except (ImportError, UnicodeError):
            # trimesh decodes bytes that are not UTF-8 with charset_normalizer when
            # installed (and raises ImportError when not): either way the file is garbage.
            what = ("neither binary STL (its size does not fit the triangle count in its header) "
                    "nor ASCII STL (not UTF-8 text)") if fmt == "STL" else \
                f"{fmt} is a text format and these bytes are not UTF-8 text"
            raise ValueError(f"shape file {path!r} could not be read as a mesh: it is corrupt, "
                             f"{what}") from None
        except OSError as exc:
            raise ValueError(f"shape file {path!r} could not be read as a mesh: "
                             f"{exc.strerror or exc}") from None
        except Exception as exc:  # trimesh raises many types for unreadable files
            raise ValueError(f"shape file {path!r} could not be read as a mesh: it is corrupt or not "
                             f"a valid {fmt} file ({type(exc).__name__}: {exc})") from None
        if isinstance(loaded, trimesh.Trimesh) and len(loaded.vertices) \
                and not np.abs(loaded.vertices).max() <= MAX_MESH_COORD:
            # Vertex merging overflowed (the warnings caught say so): report the
            # coordinates as written, not the merged ones.
            _check_coordinates(trimesh.load(path, force="mesh", process=False), path)
        for w in caught:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno, source=w.source)
        if not isinstance(loaded, trimesh.Trimesh):
            raise ValueError(f"shape file {path!r} holds no triangle mesh")
        if len(loaded.faces) == 0:
            # Bytes that decode as text but hold no facet (with charset_normalizer
            # installed, trimesh reads garbage so instead of raising).
            raise ValueError(f"shape file {path!r} could not be read as a mesh: it is corrupt, "
                             f"or not a {fmt} file (no triangle in it)")
        return cls(loaded, source=path)

    def contains(self, points: np.ndarray) -> np.ndarray:
        pts = _as_points(points)
        if len(pts) == 0:
            return np.zeros(0, dtype=bool)
        lo, hi = self.bounds
        inside = np.all((pts >= lo) & (pts <= hi), axis=1)
        if np.any(inside):
            inside[inside] = self.mesh.contains(pts[inside])
        return inside

    @property
    def bounds(self) -> np.ndarray:
        return np.asarray(self.mesh.bounds, dtype=np.float64)

    @property
    def volume(self) -> float:
        return float(self.mesh.volume)

    def to_trimesh(self) -> trimesh.Trimesh:
        return self.mesh.copy()

    def translated(self, offset: Sequence[float]) -> MeshShape:
        mesh = self.mesh.copy()
        mesh.apply_translation(_as_vec3(offset, "offset"))
        return MeshShape(mesh, source=self.source)

    def __getstate__(self):
        # trimesh caches ray intersectors holding C pointers; pickle the geometry only.
        return {"vertices": np.asarray(self.mesh.vertices), "faces": np.asarray(self.mesh.faces),
                "source": self.source}

    def __setstate__(self, state):
        import trimesh

        mesh = trimesh.Trimesh(state["vertices"], state["faces"], process=False)
        self.__init__(mesh, source=state["source"])

    def __repr__(self) -> str:
        return f"MeshShape(source={self.source!r}, faces={len(self.mesh.faces)})"


def as_shape(spec, name: str = "shape") -> Shape:
    """Turn a user value into a :class:`Shape`.

    Parameters
    ----------
    spec : Shape, trimesh.Trimesh, str or os.PathLike
        A shape object, a mesh, or the path of a mesh file.
    name : str
        Parameter name used in error messages.
    """
    if isinstance(spec, MeshShape):
        # (Its mesh is read, never edited; a copy would cost its containment structures.)
        return spec
    if isinstance(spec, Shape):
        # A copy: the caller may change the object it passed afterwards.
        return copy.deepcopy(spec)
    if _is_trimesh(spec) or isinstance(spec, (str, os.PathLike)):
        try:
            return MeshShape(spec.copy()) if _is_trimesh(spec) else MeshShape.from_file(spec)
        except ValueError as exc:
            raise ValueError(f"{name}: {exc}") from None
    raise ValueError(
        f"{name} must be a Shape (Sphere, Box, Union, MeshShape), a trimesh.Trimesh or a mesh "
        f"file path, got {type(spec).__name__}"
    )


def sense_sphere_directions(grid: int = 20) -> np.ndarray:
    """Unit directions of the senseSphere points, Eqs. (2)-(4).

    ``theta`` (about the y axis) and ``psi`` (about the z axis) each take the
    values ``2 pi k / grid`` for ``k = 1 .. grid`` (the paper's grid = 20 gives
    ``pi/10, 2 pi/10, ..., 2 pi``), and ``fp(psi, theta) = R(psi) R(theta) [1, 0, 0]``.
    The raw construction has ``grid**2`` points (the paper's Q = 20 x 20) but
    repeats some: ``(theta, psi)`` and ``(pi - theta, psi + pi)`` coincide and
    the poles repeat for every ``psi``. Only distinct points are returned, in
    order of first appearance (``psi`` outer loop, ``theta`` inner loop); see
    :func:`n_distinct_sense_points` for the count (182 for grid = 20).

    Parameters
    ----------
    grid : int
        Number of angles per axis (>= 2).

    Returns
    -------
    dirs : (q, 3) float
        Unit vectors; multiply by ``r_sc`` for the senseSphere of radius r_sc.
    """
    if int(grid) != grid or grid < 2:
        raise ValueError(f"grid must be an integer >= 2, got {grid!r}")
    grid = int(grid)
    angles = 2.0 * np.pi * np.arange(1, grid + 1) / grid
    psi, theta = np.meshgrid(angles, angles, indexing="ij")
    psi = psi.ravel()
    theta = theta.ravel()
    # R(psi) R(theta) [1, 0, 0]^T written out: R(theta) e_x = (cos t, 0, -sin t).
    raw = np.stack(
        [np.cos(psi) * np.cos(theta), np.sin(psi) * np.cos(theta), -np.sin(theta)], axis=1
    )
    key = np.round(raw, _DEDUP_DECIMALS) + 0.0  # + 0.0 folds -0.0 into 0.0
    _, first = np.unique(key, axis=0, return_index=True)
    return raw[np.sort(first)]


def n_distinct_sense_points(grid: int) -> int:
    """Number of distinct senseSphere points of the paper's construction.

    With angles ``2 pi k / grid``: for odd ``grid`` no two points coincide
    (``grid**2``); for even ``grid`` each point pairs with ``(pi - theta, psi + pi)``
    (``grid**2 / 2``), and when ``grid`` is a multiple of 4 the two poles
    (``theta = pi/2, 3 pi/2``) each collapse ``grid`` points into one, giving
    ``(grid - 2) * grid / 2 + 2``.
    """
    if grid % 2:
        return grid * grid
    if grid % 4:
        return grid * grid // 2
    return (grid - 2) * grid // 2 + 2


def sample_interior(shape: Shape, n: int, rng: np.random.Generator) -> np.ndarray:
    """A scrambled-Sobol quasi-random sample of ``n`` points inside ``shape``.

    Points are drawn in the bounding box and kept when inside, until ``n`` are
    found. The scrambling seed comes from ``rng`` so the sample is reproducible.

    Returns
    -------
    points : (n, 3) float
    """
    from scipy.stats import qmc

    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    lo, hi = shape.bounds
    sampler = qmc.Sobol(d=3, scramble=True, rng=rng)
    kept: list[np.ndarray] = []
    total = 0
    frac = 0.5
    # A bound on the points tested, so that a shape with (almost) no inside -- a degenerate or
    # microscopic mesh, whose containment test fails at that scale -- ends with an error
    # instead of testing millions of points 64 times over.
    budget = max(2048 * n, 2**23)
    drawn = 0
    expected = _inside_fraction(shape, lo, hi)
    while total < n:
        m = int(np.ceil(np.log2(max(2 * (n - total) / max(frac, 1e-3), 64))))
        if drawn + 2**m > budget:
            raise ValueError(f"could not sample {n} points inside {shape!r}: {total} of {drawn} "
                             f"points drawn in its bounding box {lo.tolist()} - {hi.tolist()} were "
                             "inside. Is its volume (near) zero, or its mesh not watertight at "
                             "this scale?")
        pts = qmc.scale(sampler.random(2**m), lo, hi)
        drawn += 2**m
        inside = shape.contains(pts)
        frac = max(inside.mean(), 1e-3)
        kept.append(pts[inside])
        total += int(inside.sum())
        if expected is not None and drawn * expected >= 256 and total < drawn * expected / 8:
            # Its containment test disagrees with its volume (a mesh whose faces are too
            # small for trimesh's ray test finds nothing inside): the whole budget would
            # be drawn, millions of points, for the same error.
            raise ValueError(f"could not sample {n} points inside {shape!r}: its containment "
                             f"test finds {total} of {drawn} points of its bounding box "
                             f"{lo.tolist()} - {hi.tolist()} inside, where its volume "
                             f"({shape.volume:.3g} m^3) makes about {drawn * expected:.0f}. Is its "
                             "mesh not watertight at this scale (faces too small for the ray "
                             "test)? Scale it to metres")
    return np.concatenate(kept)[:n]


def _inside_fraction(shape: Shape, lo: np.ndarray, hi: np.ndarray) -> float | None:
    """The fraction of the bounding box ``lo`` - ``hi`` inside ``shape``, from its volume;
    None where that is not a finite number in (0, 1]."""
    try:
        volume = float(shape.volume)
    except Exception:  # a user's Shape need not know its volume
        return None
    with np.errstate(over="ignore", invalid="ignore"):
        fraction = volume / float(np.prod(hi - lo))
    return fraction if np.isfinite(fraction) and 0.0 < fraction <= 1.0 + 1e-9 else None
