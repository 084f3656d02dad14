"""shared.geometry: primitives against closed-form signed distances, meshes against the
primitives and a winding-number reference, the queries against each other, FCL and the
wire conversion."""

from __future__ import annotations

import math

import fcl
import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.errors import SceneError
from shared.geometry import (
    Box,
    Capsule,
    Cylinder,
    Mesh,
    Plane,
    Shape,
    Sphere,
    from_wire,
)
from shared.wire.messages import Primitive, TriangleMesh

Vec3 = tuple[float, float, float]

coord = st.floats(-0.3, 0.3, allow_nan=False)
points = st.tuples(coord, coord, coord)

BOX = Box((0.1, 0.05, 0.02))
SPHERE = Sphere(0.07)
CYLINDER = Cylinder(0.05, 0.2)
CAPSULE = Capsule(0.04, 0.12)
PRIMITIVES: list[Shape] = [BOX, SPHERE, CYLINDER, CAPSULE]


def reference_sd(shape: Shape, p: Vec3) -> float:
    """Textbook signed distance functions (Quílez), written independently of the module."""
    x, y, z = p
    if isinstance(shape, Box):
        q = np.abs(p) - np.array(shape.half_extents)
        return float(np.linalg.norm(np.maximum(q, 0.0)) + min(q.max(), 0.0))
    if isinstance(shape, Sphere):
        return math.sqrt(x * x + y * y + z * z) - shape.r
    if isinstance(shape, Cylinder):
        d = np.array([math.hypot(x, y) - shape.r, abs(z) - shape.hl])
        return float(min(d.max(), 0.0) + np.linalg.norm(np.maximum(d, 0.0)))
    if isinstance(shape, Capsule):
        cz = min(max(z, -shape.hl), shape.hl)
        return math.sqrt(x * x + y * y + (z - cz) ** 2) - shape.r
    raise AssertionError(shape)


def winding_inside(mesh: trimesh.Trimesh, p: Vec3) -> bool:
    """Generalised winding number (van Oosterom–Strackee solid angles) > 1/2."""
    tri = np.asarray(mesh.triangles) - np.asarray(p)
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    la, lb, lc = (np.linalg.norm(v, axis=1) for v in (a, b, c))
    det = (a * np.cross(b, c)).sum(axis=1)
    div = la * lb * lc + (a * b).sum(1) * lc + (a * c).sum(1) * lb + (b * c).sum(1) * la
    return bool(abs(np.arctan2(det, div).sum()) / (2.0 * math.pi) > 0.5)


# ----------------------------------------------------------------------------- primitives


@settings(max_examples=400, deadline=None)
@given(points)
def test_primitive_queries_are_exact_and_agree(p: Vec3) -> None:
    for shape in PRIMITIVES:
        sd, c, n = shape.surface(p)
        assert sd == pytest.approx(reference_sd(shape, p), abs=1e-12), shape
        assert math.isclose(math.sqrt(sum(v * v for v in n)), 1.0, abs_tol=1e-12)
        # the surface point is on the surface, and p lies along the normal from it (within
        # 1e-12 of a sphere's centre the normal is a fixed choice, so p is found at |p| ≤
        # 1e-12 along it: hypothesis found p = (0, 0, -6e-13), off by 1.2e-12)
        assert reference_sd(shape, c) == pytest.approx(0.0, abs=1e-12), shape
        np.testing.assert_allclose(np.add(c, np.multiply(sd, n)), p, atol=2.5e-12)
        assert shape.contains(p) == (sd <= 0.0)
        d, q = shape.closest(p)
        if sd <= 0.0:
            assert d == 0.0 and q == p
        else:
            assert d == pytest.approx(sd, abs=1e-15)
            np.testing.assert_allclose(q, c, atol=1e-15)
        out = shape.push_out(p)
        if sd < 0.0:
            assert out is not None
            np.testing.assert_allclose(out[0], c, atol=1e-15)
            np.testing.assert_allclose(out[1], n, atol=1e-15)
        else:
            assert out is None
        assert shape.normal(p) == n and shape.signed_distance(p) == sd


@settings(max_examples=300, deadline=None)
@given(points)
def test_normal_is_the_gradient_of_the_signed_distance(p: Vec3) -> None:
    h = 1e-7
    for shape in PRIMITIVES:
        sd, _, n = shape.surface(p)
        grad = [
            (
                reference_sd(shape, tuple(np.add(p, e)))
                - reference_sd(shape, tuple(np.subtract(p, e)))
            )
            / (2 * h)
            for e in np.eye(3) * h
        ]
        # away from the creases, where the distance has one nearest part
        if all(
            abs(reference_sd(shape, tuple(np.add(p, e))) - sd - float(np.dot(n, e))) < 1e-9
            for e in np.vstack([np.eye(3), -np.eye(3)]) * 1e-6
        ):
            np.testing.assert_allclose(grad, n, atol=1e-5)


def test_ties_and_degenerate_points_follow_the_documented_rules() -> None:
    cube = Box((0.1, 0.1, 0.1))
    assert cube.surface((0.0, 0.0, 0.0)) == (-0.1, (0.0, 0.0, 0.1), (0.0, 0.0, 1.0))  # z first
    assert cube.surface((0.05, 0.0, -0.05))[2] == (0.0, 0.0, -1.0)  # z before x
    assert cube.surface((0.0, 0.05, -0.05))[2] == (0.0, 0.0, -1.0)
    assert cube.surface((0.05, -0.05, 0.0))[2] == (1.0, 0.0, 0.0)  # x before y
    long = Cylinder(0.05, 1.0)
    assert long.surface((0.0, 0.0, 0.0)) == (-0.05, (0.05, 0.0, 0.0), (1.0, 0.0, 0.0))  # axis: +x
    squat = Cylinder(0.05, 0.1)
    assert squat.surface((0.0, 0.0, 0.0))[2] == (0.0, 0.0, 1.0)  # tie: the cap
    assert SPHERE.surface((0.0, 0.0, 0.0)) == (-0.07, (0.0, 0.0, 0.07), (0.0, 0.0, 1.0))
    # on a capsule's axis: radial (+x) along the segment, ±z at and beyond its ends
    assert CAPSULE.surface((0.0, 0.0, -0.01)) == (-0.04, (0.04, 0.0, -0.01), (1.0, 0.0, 0.0))
    assert CAPSULE.surface((0.0, 0.0, -0.06))[2] == (0.0, 0.0, -1.0)
    assert CAPSULE.surface((0.0, 0.0, 0.07))[2] == (0.0, 0.0, 1.0)
    # on the surface: inside (closed), nothing to push out, distance 0
    for shape, on in [(cube, (0.1, 0.03, 0.0)), (SPHERE, (0.0, 0.07, 0.0)), (long, (0, 0, 0.5))]:
        assert shape.contains(on) and shape.push_out(on) is None
        assert shape.closest(on) == (0.0, on) and shape.surface(on)[0] == 0.0


@pytest.mark.parametrize(
    ("geometry", "point", "surface", "normal"),
    [
        (Primitive.box(0.1, 0.2, 0.01), (0.05, 0.0, 0.008), (0.05, 0.0, 0.01), (0, 0, 1)),
        (Primitive.sphere(0.1), (0.0, 0.05, 0.0), (0.0, 0.1, 0.0), (0, 1, 0)),
        (Primitive.cylinder(0.05, 0.2), (0.04, 0.0, 0.0), (0.05, 0.0, 0.0), (1, 0, 0)),
        (Primitive.capsule(0.05, 0.2), (0.0, 0.0, 0.14), (0.0, 0.0, 0.15), (0, 0, 1)),
        (Primitive.plane(), (1.0, 2.0, -0.1), (1.0, 2.0, 0.0), (0, 0, 1)),
    ],
)
def test_push_out_of_wire_primitives(
    geometry: Primitive, point: Vec3, surface: Vec3, normal: Vec3
) -> None:
    shape = from_wire(geometry)
    got = shape.push_out(point)
    assert got is not None
    assert got[0] == pytest.approx(surface) and got[1] == pytest.approx(normal)
    assert shape.push_out((5.0, 5.0, 5.0)) is None


def test_plane_is_the_lower_half_space() -> None:
    plane = Plane()
    assert plane.surface((1.0, 2.0, 0.3)) == (0.3, (1.0, 2.0, 0.0), (0.0, 0.0, 1.0))
    assert plane.closest((1.0, 2.0, -0.3)) == (0.0, (1.0, 2.0, -0.3))
    assert plane.closest((1.0, 2.0, 0.3)) == (0.3, (1.0, 2.0, 0.0))
    assert plane.contains((0.0, 0.0, 0.0)) and not plane.contains((0.0, 0.0, 1e-12))
    assert not plane.bounded and math.isinf(plane.radius_m)


# ----------------------------------------------------------------------------- rays


def _first_entry(shape: Shape, a: Vec3, b: Vec3, steps: int) -> float | None:
    """The first of ``steps`` + 1 evenly spaced points of a → b inside the shape."""
    ts = np.linspace(0.0, 1.0, steps + 1)
    pts = np.asarray(a) + ts[:, None] * (np.asarray(b) - np.asarray(a))
    if isinstance(shape, Box):
        inside = np.all(np.abs(pts) <= shape.half_extents, axis=1)
    elif isinstance(shape, Sphere):
        inside = np.linalg.norm(pts, axis=1) <= shape.r
    else:
        inside = pts[:, 2] <= 0.0
    hits = np.flatnonzero(inside)
    return float(ts[hits[0]]) if len(hits) else None


@settings(max_examples=150, deadline=None)
@given(points, points)
def test_rays_find_the_first_entry(a: Vec3, b: Vec3) -> None:
    for shape in (BOX, SPHERE, Plane()):
        assert shape.exact_ray
        hit = shape.ray(a, b)
        if shape.contains(a):  # starts inside: the renderer's un-trap step handles it
            assert hit is None or shape.surface(a)[0] == 0.0  # (on the surface: either)
            continue
        steps = 20_000
        ref = _first_entry(shape, a, b, steps)
        if hit is None:  # no entry, or the segment only touches the surface
            if ref is not None:
                touch = tuple(np.add(a, np.multiply(ref, np.subtract(b, a))))
                assert shape.surface(touch)[0] == pytest.approx(0.0, abs=1e-12)
            continue
        t, n = hit
        assert 0.0 <= t <= 1.0
        entry = tuple(np.add(a, np.multiply(t, np.subtract(b, a))))
        assert shape.surface(entry)[0] == pytest.approx(0.0, abs=1e-12)
        assert float(np.dot(n, np.subtract(b, a))) <= 1e-12  # entering against the normal
        if ref is not None:  # the first sampled point inside is at or just after the entry
            assert ref - 1.0 / steps - 1e-12 <= t <= ref + 1e-12


def test_shapes_without_an_exact_ray_say_so() -> None:
    for shape in (CYLINDER, CAPSULE, Mesh(*_cube_arrays())):
        assert not shape.exact_ray
        with pytest.raises(NotImplementedError):
            shape.ray((0.0, 0.0, 1.0), (0.0, 0.0, -1.0))


# ----------------------------------------------------------------------------- meshes


def _cube_arrays() -> tuple[np.ndarray, np.ndarray]:
    m = trimesh.creation.box((0.2, 0.1, 0.04))
    return np.asarray(m.vertices), np.asarray(m.faces)


@settings(max_examples=300, deadline=None)
@given(points)
def test_a_box_mesh_measures_like_the_box(p: Vec3) -> None:
    mesh = Mesh(*_cube_arrays())
    box = Box((0.1, 0.05, 0.02))
    sd, c, _ = mesh.surface(p)
    ref_sd, ref_c, _ = box.surface(p)
    assert sd == pytest.approx(ref_sd, abs=1e-9)
    assert mesh.contains(p) == box.contains(p) or abs(ref_sd) < 1e-9
    d, q = mesh.closest(p)
    ref_d, ref_q = box.closest(p)
    assert d == pytest.approx(ref_d, abs=1e-9)
    # the point itself to 10 nm: FCL's closest point on a face carries ~1e-9 m of round-off
    # across the face's triangles (found by CI: p = (0, 0.25, 1.06e-9) read z = 4.1e-11)
    np.testing.assert_allclose(q, ref_q, atol=1e-8)
    if ref_sd > 0:
        np.testing.assert_allclose(c, ref_c, atol=1e-8)
    assert (mesh.push_out(p) is None) == (sd >= 0.0)


@pytest.mark.parametrize(
    "tm",
    [
        trimesh.creation.icosphere(subdivisions=1, radius=0.08),
        trimesh.creation.annulus(r_min=0.05, r_max=0.1, height=0.04),  # concave: reflex edges
        trimesh.creation.box((0.1, 0.1, 0.1)),
    ],
    ids=["icosphere", "annulus", "cube"],
)
def test_mesh_containment_matches_the_winding_number(tm: trimesh.Trimesh) -> None:
    mesh = Mesh(tm.vertices, tm.faces)
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.12, 0.12, (1500, 3))
    # and points that meet vertices and edges: scaled copies of the vertices and edge midpoints
    verts = np.asarray(tm.vertices)
    mids = verts[tm.edges_unique].mean(axis=1)
    for near in (verts, mids):
        pts = np.vstack([pts, near * 1.05, near * 0.95, near + np.array([0.0, 0.0, 0.003])])
    for p in pts:
        if abs(mesh.surface(p)[0]) > 1e-12:  # (on the surface, rounding decides)
            assert mesh.contains(p) == winding_inside(tm, tuple(p)), p
    # the vertices themselves: on the surface, inside (closed), at distance 0
    for v in verts:
        assert mesh.contains(v) and mesh.closest(v)[0] == 0.0


def test_mesh_points_within_a_micrometre_of_the_surface() -> None:
    """Where FCL's 1 µm query sphere touches the surface, every triangle is measured."""
    mesh = Mesh(*_cube_arrays())
    for p, sd in [((0.1 + 3e-7, 0.0, 0.0), 3e-7), ((0.1 - 2e-7, 0.01, 0.0), -2e-7)]:
        got, c, n = mesh.surface(p)
        assert got == pytest.approx(sd, abs=1e-12) and n == pytest.approx((1.0, 0.0, 0.0))
        assert c == pytest.approx((0.1, p[1], 0.0), abs=1e-12)
    corner = (0.1 + 1e-7, 0.05 + 1e-7, 0.02 + 1e-7)
    assert mesh.surface(corner)[0] == pytest.approx(math.sqrt(3) * 1e-7, rel=1e-6)
    assert not mesh.contains(corner)


def test_mesh_normal_is_the_nearest_face_normal() -> None:
    mesh = Mesh(*_cube_arrays())
    np.testing.assert_allclose(mesh.normal((0.15, 0.0, 0.0)), (1, 0, 0), atol=1e-12)
    np.testing.assert_allclose(mesh.normal((0.0, 0.0, -0.5)), (0, 0, -1), atol=1e-12)
    np.testing.assert_allclose(mesh.normal((0.0, 0.04, 0.0)), (0, 1, 0), atol=1e-12)


# ----------------------------------------------------------------------------- bounds, FCL


@pytest.mark.parametrize("shape", [*PRIMITIVES, Mesh(*_cube_arrays())], ids=repr)
def test_bounds_contain_the_shape_and_fcl_agrees(shape: Shape) -> None:
    rng = np.random.default_rng(1)
    c, half = shape.bound_aabb()
    for p in rng.uniform(-0.3, 0.3, (400, 3)):
        s = shape.surface(p)[1]  # a point of the surface
        assert math.dist(s, (0.0, 0.0, 0.0)) <= shape.radius_m + 1e-12
        assert all(abs(s[i] - c[i]) <= half[i] + 1e-12 for i in range(3))
        # the core box grown by the inflation radius
        gap = np.maximum(np.abs(np.subtract(s, shape.bound_center)) - shape.bound_half, 0.0)
        assert float(np.linalg.norm(gap)) <= shape.bound_inflate + 1e-12
    obj = fcl.CollisionObject(shape.collision_geometry(), fcl.Transform())
    probe = fcl.CollisionObject(fcl.Sphere(0.001), fcl.Transform())
    request = fcl.DistanceRequest(enable_nearest_points=True)
    for p in ((0.5, 0.1, 0.0), (0.0, -0.4, 0.3), (0.2, 0.2, -0.35)):
        probe.setTranslation(np.array(p))
        d = fcl.distance(obj, probe, request, fcl.DistanceResult())
        assert d == pytest.approx(shape.closest(p)[0] - 0.001, abs=1e-6)


# ----------------------------------------------------------------------------- the wire


def test_from_wire_builds_every_kind() -> None:
    assert isinstance(box := from_wire(Primitive.box(0.1, 0.2, 0.3)), Box)
    assert box.half_extents == (0.1, 0.2, 0.3) and box.kind == "box"
    assert isinstance(s := from_wire(Primitive.sphere(0.1)), Sphere) and s.r == 0.1
    cyl = from_wire(Primitive.cylinder(0.05, 0.2))
    assert isinstance(cyl, Cylinder) and (cyl.r, cyl.length_m, cyl.hl) == (0.05, 0.2, 0.1)
    cap = from_wire(Primitive.capsule(0.05, 0.2))
    assert isinstance(cap, Capsule) and cap.radius_m == pytest.approx(0.15)
    assert isinstance(from_wire(Primitive.plane()), Plane)
    verts, faces = _cube_arrays()
    mesh = from_wire(TriangleMesh.from_arrays(verts, faces))
    assert isinstance(mesh, Mesh) and mesh.closest((0.3, 0.0, 0.0))[0] == pytest.approx(0.2)


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: Box((0.1, 0.0, 0.1)), "box half extent"),
        (lambda: Box((0.1, 0.1)), "three half extents"),
        (lambda: Sphere(-1.0), "sphere radius"),
        (lambda: Cylinder(0.1, math.inf), "cylinder length"),
        (lambda: Capsule(0.1, -0.1), "capsule length"),
        (lambda: Mesh(np.zeros((0, 3)), np.zeros((0, 3))), "vertices and triangles"),
        (lambda: Mesh(np.zeros((3, 3)), [[0, 1, 3]]), "indices"),
        (lambda: from_wire(Primitive("box")), "half_extents_m"),
        (lambda: from_wire(Primitive("cylinder", radius_m=0.1)), "height_m"),
    ],
)
def test_bad_geometry_is_a_scene_error(make: object, match: str) -> None:
    with pytest.raises(SceneError, match=match):
        make()  # type: ignore[operator]
