"""Geometry: senseSphere points (Eqs. 2-4), containment, mesh files, segment blocking, sampling."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import trimesh

from swarm_env.geometry import (
    Box,
    MeshShape,
    Sphere,
    Union,
    as_shape,
    n_distinct_sense_points,
    sample_interior,
    sense_sphere_directions,
)

# The formats conftest.mesh_files writes (kept in step with it).
MESH_FORMATS = ("stl", "obj", "ply", "off", "glb")

# --------------------------------------------------------------------------- senseSphere


def _rot_y(theta: float) -> np.ndarray:
    """Eq. (2), exactly as printed in the paper."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(psi: float) -> np.ndarray:
    """Eq. (3)."""
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _paper_points(grid: int, r_sc: float = 1.0) -> np.ndarray:
    """Eq. (4) by a plain double loop: psi outer, theta inner, duplicates dropped in order."""
    angles = [2.0 * np.pi * k / grid for k in range(1, grid + 1)]
    raw = np.array([_rot_z(psi) @ _rot_y(theta) @ np.array([r_sc, 0.0, 0.0])
                    for psi in angles for theta in angles])
    # Greedy first-appearance deduplication: point k is kept unless an earlier
    # point lies within 1e-7 r_sc of it.
    d = np.linalg.norm(raw[:, None, :] - raw[None, :, :], axis=2)
    dup_of_earlier = np.tril(d < 1e-7 * r_sc, k=-1).any(axis=1)
    return raw[~dup_of_earlier]


@pytest.mark.parametrize("grid", [2, 3, 4, 5, 6, 8, 10, 12, 20, 24, 30])
def test_sense_sphere_directions_match_the_rotation_loop(grid):
    expected = _paper_points(grid)
    got = sense_sphere_directions(grid)
    assert got.shape == expected.shape
    # Same points in the same order (psi outer loop, theta inner loop).
    np.testing.assert_allclose(got, expected, atol=1e-12)


def test_paper_grid_gives_182_distinct_points():
    assert len(_paper_points(20)) == 182
    assert n_distinct_sense_points(20) == 182
    assert len(sense_sphere_directions(20)) == 182


def test_distinct_count_formula_matches_the_loop_for_many_grids():
    for grid in [*range(2, 33), 40]:
        n_loop = len(_paper_points(grid))
        assert n_distinct_sense_points(grid) == n_loop, grid
        assert len(sense_sphere_directions(grid)) == n_loop, grid


@pytest.mark.parametrize("grid", [2, 7, 20, 33, 48])
def test_sense_sphere_directions_are_distinct_unit_vectors(grid):
    dirs = sense_sphere_directions(grid)
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0, atol=1e-12)
    d = np.linalg.norm(dirs[:, None] - dirs[None], axis=2)
    np.fill_diagonal(d, np.inf)
    assert d.min() > 1e-6
    # Scaling by r_sc puts every point on the senseSphere of radius r_sc.
    np.testing.assert_allclose(np.linalg.norm(50.0 * dirs, axis=1), 50.0)


@pytest.mark.parametrize("grid", [1, 0, -3, 2.5])
def test_sense_sphere_grid_rejects_bad_values(grid):
    with pytest.raises(ValueError, match=r"grid must be an integer >= 2"):
        sense_sphere_directions(grid)


# --------------------------------------------------------------------------- containment


def test_sphere_contains_matches_the_distance_formula(rng):
    s = Sphere(7.5, (1.0, -2.0, 0.5))
    pts = rng.uniform(-10, 10, size=(20_000, 3))
    expected = np.sqrt(((pts - [1.0, -2.0, 0.5]) ** 2).sum(axis=1)) <= 7.5
    np.testing.assert_array_equal(s.contains(pts), expected)
    assert 0.05 < expected.mean() < 0.5  # both classes well represented
    # Closed ball: a boundary point is inside, one just beyond is not.
    assert s.contains(np.array([[8.5, -2.0, 0.5]]))[0]
    assert not s.contains(np.array([[8.5 + 1e-9, -2.0, 0.5]]))[0]


def test_box_contains_matches_per_axis_test(rng):
    b = Box((4.0, 2.0, 6.0), (1.0, 1.0, -1.0))
    pts = rng.uniform(-5, 5, size=(20_000, 3))
    expected = ((np.abs(pts[:, 0] - 1.0) <= 2.0) & (np.abs(pts[:, 1] - 1.0) <= 1.0)
                & (np.abs(pts[:, 2] + 1.0) <= 3.0))
    np.testing.assert_array_equal(b.contains(pts), expected)
    assert 0.02 < expected.mean() < 0.5
    assert b.contains(np.array([3.0, 2.0, 2.0]))[0]  # a corner is inside (closed box)
    np.testing.assert_array_equal(b.bounds, [[-1.0, 0.0, -4.0], [3.0, 2.0, 2.0]])


def test_union_contains_is_the_or_of_its_members(rng):
    a = Sphere(3.0, (0.0, 0.0, 0.0))
    b = Box((2.0, 8.0, 2.0), (2.5, 0.0, 0.0))
    u = Union([a, b])
    pts = rng.uniform(-5, 5, size=(20_000, 3))
    in_a = np.linalg.norm(pts, axis=1) <= 3.0
    in_b = (np.abs(pts[:, 0] - 2.5) <= 1.0) & (np.abs(pts[:, 1]) <= 4.0) & (np.abs(pts[:, 2]) <= 1.0)
    np.testing.assert_array_equal(u.contains(pts), in_a | in_b)
    assert np.any(in_a & ~in_b) and np.any(in_b & ~in_a)
    np.testing.assert_array_equal((a | b).contains(pts), in_a | in_b)
    np.testing.assert_allclose(u.bounds, [[-3.0, -4.0, -3.0], [3.5, 4.0, 3.0]])


def test_volumes_match_analytic_formulas():
    assert Sphere(2.0).volume == pytest.approx(4.0 / 3.0 * np.pi * 8.0)
    assert Box((1.0, 2.0, 3.0)).volume == pytest.approx(6.0)
    # Two overlapping boxes: inclusion-exclusion, 8 + 8 - 2 (overlap 1 x 2 x 1).
    u = Union([Box((2.0, 2.0, 2.0)), Box((2.0, 2.0, 2.0), (1.0, 0.0, 0.0))])
    assert u.volume == pytest.approx(12.0, rel=1e-6)


def test_translated_shapes_move_their_points(rng):
    pts = rng.uniform(-6, 6, size=(5000, 3))
    off = np.array([1.5, -2.0, 0.25])
    for shape in (Sphere(3.0), Box((2.0, 3.0, 4.0)), Union([Sphere(2.0), Box((5.0, 1.0, 1.0))])):
        np.testing.assert_array_equal(shape.translated(off).contains(pts + off), shape.contains(pts))


@pytest.mark.parametrize("call, match", [
    (lambda: Sphere(0.0), r"radius must be a finite number > 0"),
    (lambda: Sphere(-1.0), r"radius must be a finite number > 0"),
    (lambda: Sphere(float("nan")), r"radius must be a finite number > 0"),
    (lambda: Sphere(1.0, (0.0, 0.0)), r"center must be 3 finite numbers"),
    (lambda: Box((1.0, 0.0, 1.0)), r"extents must all be > 0"),
    (lambda: Box((1.0, 1.0)), r"extents must be 3 finite numbers"),
    (lambda: Union([]), r"Union needs at least one shape"),
    (lambda: Union([Sphere(1.0), "box"]), r"Union members must be Shape objects"),
    (lambda: Sphere(1.0).contains(np.zeros((4, 2))), r"points must have shape \(n, 3\)"),
])
def test_shape_constructors_reject_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()


# --------------------------------------------------------------------------- mesh files


@pytest.mark.parametrize("fmt", MESH_FORMATS)
def test_mesh_files_agree_with_the_primitive_away_from_the_boundary(fmt, mesh_files, primitive_twins,
                                                                    rng):
    for name in ("sphere", "box"):
        shape = MeshShape.from_file(mesh_files[name][fmt])
        twin = primitive_twins[name]
        lo, hi = twin.bounds
        pts = rng.uniform(lo - 2.0, hi + 2.0, size=(6000, 3))
        if name == "sphere":
            # The icosphere is inscribed: its faces sag at most ~0.03 m below r = 10.
            margin = np.abs(np.linalg.norm(pts - twin.center, axis=1) - twin.radius)
        else:
            # Distance to the nearest face plane of the box.
            margin = np.min(np.abs(np.abs(pts - twin.center) - twin.extents / 2), axis=1)
        far = margin > 0.1
        inside = shape.contains(pts)
        np.testing.assert_array_equal(inside[far], twin.contains(pts[far]))
        assert 0.1 < inside[far].mean() < 0.9
        assert shape.volume == pytest.approx(twin.volume, rel=5e-3)
        np.testing.assert_allclose(shape.bounds, twin.bounds, atol=1e-3)


def test_mesh_shape_accepted_as_a_path_and_a_trimesh(mesh_files):
    via_path = as_shape(mesh_files["box"]["stl"])
    assert isinstance(via_path, MeshShape)
    via_mesh = as_shape(trimesh.creation.box(extents=(1.0, 1.0, 1.0)))
    assert isinstance(via_mesh, MeshShape) and via_mesh.volume == pytest.approx(1.0)


def test_inside_out_mesh_is_flipped_not_rejected():
    mesh = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    mesh.invert()
    assert mesh.volume < 0
    shape = MeshShape(mesh)
    assert shape.volume == pytest.approx(8.0)
    np.testing.assert_array_equal(shape.contains(np.array([[0, 0, 0], [3, 0, 0]])), [True, False])


def test_mesh_shape_pickles(mesh_files, rng):
    shape = MeshShape.from_file(mesh_files["sphere"]["ply"])
    pts = rng.uniform(-10, 12, size=(2000, 3))
    before = shape.contains(pts)
    clone = pickle.loads(pickle.dumps(shape))
    np.testing.assert_array_equal(clone.contains(pts), before)


@pytest.fixture
def bad_mesh_files(tmp_path):
    open_box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    open_box = trimesh.Trimesh(open_box.vertices, open_box.faces[:-2])  # two triangles missing
    open_path = tmp_path / "open.stl"
    open_box.export(open_path)
    empty = tmp_path / "empty.stl"
    empty.write_bytes(b"")
    garbage = tmp_path / "garbage.stl"
    garbage.write_bytes(np.random.default_rng(0).bytes(300))
    unknown = tmp_path / "shape.notamesh"
    unknown.write_text("1 2 3\n")
    return dict(open=str(open_path), empty=str(empty), garbage=str(garbage), unknown=str(unknown),
                missing=str(tmp_path / "nowhere.stl"))


@pytest.mark.parametrize("kind, match", [
    ("open", r"is not watertight"),
    ("empty", r"is empty \(0 bytes\)"),
    ("garbage", r"could not be read as a mesh"),
    ("unknown", r"could not be read as a mesh"),
    ("missing", r"does not exist"),
])
def test_bad_mesh_files_are_rejected_with_a_clear_error(kind, match, bad_mesh_files):
    with pytest.raises(ValueError, match=match):
        MeshShape.from_file(bad_mesh_files[kind])
    # Through the config, the message also names the parameter.
    with pytest.raises(ValueError, match=r"^shape: .*" + match):
        as_shape(bad_mesh_files[kind], "shape")


def test_bad_in_memory_meshes_are_rejected():
    with pytest.raises(ValueError, match=r"empty mesh"):
        MeshShape(trimesh.Trimesh())
    box = trimesh.creation.box()
    with pytest.raises(ValueError, match=r"not watertight"):
        MeshShape(trimesh.Trimesh(box.vertices, box.faces[:-1]))
    with pytest.raises(ValueError, match=r"needs a trimesh.Trimesh"):
        MeshShape("box.stl")
    with pytest.raises(ValueError, match=r"shape must be a Shape"):
        as_shape(42, "shape")


def _two_bodies(a: trimesh.Trimesh, b: trimesh.Trimesh) -> trimesh.Trimesh:
    return trimesh.util.concatenate([a, b])


@pytest.mark.parametrize("fmt", ["stl", "obj"])
def test_overlapping_bodies_in_a_mesh_file_are_united(fmt, tmp_path, rng):
    # Two 40 m cubes overlapping by half: ray parity alone counts the overlap
    # (here the leader's start, the origin) as outside and the volume twice.
    a = trimesh.creation.box(extents=(40.0, 40.0, 40.0))
    b = trimesh.creation.box(extents=(40.0, 40.0, 40.0))
    b.apply_translation((20.0, 0.0, 0.0))
    path = tmp_path / f"two.{fmt}"
    _two_bodies(a, b).export(path)
    shape = as_shape(str(path), "shape")
    assert shape.volume == pytest.approx(60.0 * 40.0 * 40.0)
    twin = Box((60.0, 40.0, 40.0), center=(10.0, 0.0, 0.0))
    pts = rng.uniform(-30.0, 50.0, (4000, 3))
    away = np.abs(_sdf_box(pts, np.array([10.0, 0.0, 0.0]), np.array([60.0, 40.0, 40.0]))) > 1e-6
    np.testing.assert_array_equal(shape.contains(pts[away]), twin.contains(pts[away]))
    assert shape.contains(np.zeros((1, 3)))[0]
    # Crossing bars (no corner of one inside the other) are found too.
    plus = MeshShape(_two_bodies(trimesh.creation.box(extents=(60.0, 4.0, 4.0)),
                                 trimesh.creation.box(extents=(4.0, 60.0, 4.0))))
    assert plus.volume == pytest.approx(2 * 60.0 * 16.0 - 64.0)
    assert plus.contains(np.zeros((1, 3)))[0]


def test_disjoint_bodies_and_cavities_are_kept_as_they_are():
    outer = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    inner = trimesh.creation.icosphere(subdivisions=3, radius=5.0)
    inner.invert()  # a cavity: ray parity is right for it
    hollow = MeshShape(_two_bodies(outer, inner))
    assert hollow.volume == pytest.approx(outer.volume - abs(inner.volume))
    np.testing.assert_array_equal(hollow.contains(np.array([[0.0, 0, 0], [7.0, 0, 0]])), [False, True])
    far = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    far.apply_translation((50.0, 0.0, 0.0))
    pair = MeshShape(_two_bodies(outer, far))
    assert pair.volume == pytest.approx(outer.volume + 8.0)
    assert len(pair.mesh.faces) == len(outer.faces) + len(far.faces)  # the file's own mesh
    # Overlapping bodies next to a cavity have no clear union: refused, naming the parameter.
    bar = trimesh.creation.box(extents=(30.0, 2.0, 2.0))
    bar.apply_translation((20.0, 0.0, 0.0))
    with pytest.raises(ValueError, match=r"^obstacles: shape 'mesh' holds overlapping bodies and "
                                         r"inside-out ones"):
        as_shape(trimesh.util.concatenate([outer, inner, bar]), "obstacles")


@pytest.mark.parametrize("fmt", ["stl", "obj", "off", "ply", "glb"])
def test_corrupt_mesh_files_are_named_corrupt(fmt, tmp_path):
    # (Not "No module named 'charset_normalizer'": trimesh's decoder of non-UTF-8 text.)
    for k, data in enumerate((np.random.default_rng(1).bytes(300), b"\x00\xff" * 100 + b"solid \xfe")):
        path = tmp_path / f"bad{k}.{fmt}"
        path.write_bytes(data)
        with pytest.raises(ValueError) as err:
            as_shape(str(path), "shape")
        msg = str(err.value)
        assert msg.startswith(f"shape: shape file {str(path)!r} could not be read as a mesh: it is corrupt")
        assert fmt.upper() in msg and "charset_normalizer" not in msg and "No module" not in msg


@pytest.mark.parametrize("where", ["offset", "scaled"])
@pytest.mark.parametrize("fmt", ["stl", "obj"])
def test_mesh_coordinates_too_large_are_named(where, fmt, tmp_path):
    cube = trimesh.creation.box(extents=(4.0, 4.0, 4.0))
    if where == "offset":
        cube.apply_translation((1e15, 0.0, 0.0))
    else:
        cube.apply_scale(1e30)
    path = tmp_path / f"far.{fmt}"
    cube.export(path)
    with pytest.raises(ValueError, match=r"^shape: shape '.*far\." + fmt + r"' has vertex coordinates "
                                         r"up to [12]e\+(15|30) m \(bounds .*too large for float precision"):
        as_shape(str(path), "shape")
    with pytest.raises(ValueError, match=r"has vertex coordinates up to"):
        MeshShape(cube)


def test_corners_merged_by_float32_precision_are_explained(tmp_path):
    # A 4 m cube 1e9 m away, in STL's float32 (64 m apart there): its corners coincide.
    cube = trimesh.creation.box(extents=(4.0, 4.0, 4.0))
    cube.apply_translation((1e9, 0.0, 0.0))
    path = tmp_path / "far.stl"
    cube.export(path)
    with pytest.raises(ValueError, match=r"^shape: shape '.*far\.stl' is not watertight.* faces are "
                                         r"degenerate .*coordinates reach 1e\+09 m while it spans 4 m"):
        as_shape(str(path), "shape")


def test_mesh_paths_that_are_not_regular_files_are_named(tmp_path):
    with pytest.raises(ValueError, match=r"^shape: shape file '/dev/null' is not a regular file"):
        as_shape("/dev/null", "shape")
    with pytest.raises(ValueError, match=r"^obstacles: shape file '.*' is a directory, not a mesh file"):
        as_shape(str(tmp_path), "obstacles")
    (tmp_path / "empty.obj").write_bytes(b"")
    with pytest.raises(ValueError, match=r"^shape: shape file '.*empty\.obj' is empty \(0 bytes\)"):
        as_shape(tmp_path / "empty.obj", "shape")


# --------------------------------------------------------------------------- segments


def _sdf_sphere(pts, center, radius):
    return np.linalg.norm(pts - center, axis=-1) - radius


def _sdf_box(pts, center, extents):
    q = np.abs(pts - center) - extents / 2
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
    inside = np.minimum(q.max(axis=-1), 0.0)
    return outside + inside


def _oracle_blocked(a, b, sdf, slack):
    """Dense sampling of each segment with a signed distance function.

    Returns ``(blocked, decided)``: sdf is 1-Lipschitz, so with n samples the true
    minimum along the segment is within half a spacing of the sampled one; cases
    within that band (plus ``slack``) are undecided and skipped.
    """
    n = 2001
    t = np.linspace(0.0, 1.0, n)
    pts = a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]
    m = sdf(pts).min(axis=1)
    band = np.linalg.norm(b - a, axis=1) / (2 * (n - 1)) + slack
    return m <= 0.0, np.abs(m) > band


def _segments(rng, lo, hi, n=600):
    a = rng.uniform(lo, hi, size=(n, 3))
    b = rng.uniform(lo, hi, size=(n, 3))
    return a, b


@pytest.mark.parametrize("case", ["sphere", "box", "union", "mesh_box", "mesh_sphere"])
def test_segments_blocked_matches_dense_sampling(case, rng, mesh_files):
    c_s, r_s = np.array([1.0, 2.0, 3.0]), 10.0
    c_b, e_b = np.array([-1.0, 0.0, 2.0]), np.array([4.0, 6.0, 8.0])
    slack = 0.0
    if case == "sphere":
        shape, sdf = Sphere(r_s, c_s), lambda p: _sdf_sphere(p, c_s, r_s)
    elif case == "box":
        shape, sdf = Box(e_b, c_b), lambda p: _sdf_box(p, c_b, e_b)
    elif case == "union":
        shape = Union([Sphere(3.0, (0.0, 0.0, 0.0)), Box(e_b, c_b + [6.0, 0.0, 0.0])])
        sdf = lambda p: np.minimum(_sdf_sphere(p, 0.0, 3.0), _sdf_box(p, c_b + [6.0, 0, 0], e_b))  # noqa: E731
    elif case == "mesh_box":
        shape, sdf = MeshShape.from_file(mesh_files["box"]["obj"]), lambda p: _sdf_box(p, c_b, e_b)
    else:
        shape, sdf = MeshShape.from_file(mesh_files["sphere"]["stl"]), lambda p: _sdf_sphere(p, c_s, r_s)
        slack = 0.05  # icosphere faces sag up to ~0.03 m inside the true sphere
    lo, hi = shape.bounds
    a, b = _segments(rng, lo - 8.0, hi + 8.0)
    expected, decided = _oracle_blocked(a, b, sdf, slack)
    got = shape.segments_blocked(a, b)
    assert got.shape == (len(a),) and got.dtype == bool
    assert decided.mean() > 0.95
    assert 0.1 < expected[decided].mean() < 0.9  # both outcomes exercised
    np.testing.assert_array_equal(got[decided], expected[decided])


def test_segments_blocked_edge_cases():
    box = Box((2.0, 2.0, 2.0))
    sph = Sphere(1.0)
    # Axis-parallel segments (zero direction components) passing by and through.
    a = np.array([[-5.0, 0.0, 0.0], [-5.0, 1.5, 0.0], [-5.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    b = np.array([[5.0, 0.0, 0.0], [5.0, 1.5, 0.0], [-2.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    np.testing.assert_array_equal(box.segments_blocked(a, b), [True, False, False, True])
    np.testing.assert_array_equal(sph.segments_blocked(a, b), [True, False, False, True])
    # A segment ending inside the obstacle is blocked; one stopping short is not.
    np.testing.assert_array_equal(
        box.segments_blocked(np.array([[3.0, 0, 0], [3.0, 0, 0]]), np.array([[0.5, 0, 0], [1.5, 0, 0]])),
        [True, False])
    assert box.segments_blocked(np.zeros((0, 3)), np.zeros((0, 3))).shape == (0,)


# --------------------------------------------------------------------------- sampling


@pytest.mark.parametrize("shape", [Sphere(5.0, (1.0, 1.0, 1.0)), Box((10.0, 1.0, 2.0)),
                                   Union([Box((20.0, 1.0, 1.0)), Box((1.0, 1.0, 20.0))])],
                         ids=["sphere", "box", "thin-union"])
def test_sample_interior_inside_and_reproducible(shape):
    pts = sample_interior(shape, 3000, np.random.default_rng(7))
    assert pts.shape == (3000, 3)
    assert shape.contains(pts).all()
    np.testing.assert_array_equal(pts, sample_interior(shape, 3000, np.random.default_rng(7)))
    assert not np.array_equal(pts, sample_interior(shape, 3000, np.random.default_rng(8)))


def test_sample_interior_is_uniform():
    # For a uniform sample of a ball, the inner ball of half the radius holds 1/8.
    pts = sample_interior(Sphere(4.0, (2.0, 0.0, 0.0)), 8000, np.random.default_rng(1))
    frac = np.mean(np.linalg.norm(pts - [2.0, 0.0, 0.0], axis=1) < 2.0)
    assert frac == pytest.approx(1 / 8, abs=0.012)
    np.testing.assert_allclose(pts.mean(axis=0), [2.0, 0.0, 0.0], atol=0.06)


def test_sample_interior_rejects_bad_n():
    with pytest.raises(ValueError, match=r"n must be >= 1"):
        sample_interior(Sphere(1.0), 0, np.random.default_rng(0))
