"""The demonstration-mismatch algorithm against spec 02 (real python-fcl)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from remote_daemon.mismatch import (
    XI_THRESHOLD,
    MismatchConfig,
    MismatchMapper,
    Pose,
    blend,
    blend_slope,
    relative_pose_mapping,
)
from shared.errors import SceneError
from shared.geometry import Box, Capsule, Cylinder, Mesh, Plane, Sphere

BOARD = (0.30, 0.20, 0.01)
IDENT = (0.0, 0.0, 0.0, 1.0)
BOARD_SHAPE = Box([s / 2.0 for s in BOARD])


def board_mapper(**cfg: object) -> MismatchMapper:
    return MismatchMapper({1: BOARD_SHAPE}, MismatchConfig.model_validate(cfg))


def quat_about(axis: str, deg: float) -> tuple[float, float, float, float]:
    q = Rotation.from_euler(axis, deg, degrees=True).as_quat()
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


# ----------------------------------------------------------------------------- the blend f


def test_blend_end_values_and_threshold() -> None:
    assert blend(0.0) == 0.0
    assert blend(XI_THRESHOLD) == 1.0
    assert blend(10.0) == 1.0
    assert blend(math.inf) == 1.0
    assert blend(-1.0) == 0.0
    # the published "ξ ≤ 1" would give 20/27 just below 1 and 1 just above: not here
    assert blend(1.0) == pytest.approx(20 / 27)
    assert abs(blend(1.0 + 1e-9) - blend(1.0 - 1e-9)) < 1e-8


def test_blend_is_continuous_and_c1_with_max_slope_one() -> None:
    xs = np.linspace(0.0, 3.0, 300_001)
    fs = np.array([blend(x) for x in xs])
    step = xs[1] - xs[0]
    jumps = np.abs(np.diff(fs))
    assert jumps.max() <= 1.0 * step + 1e-12  # continuous, Lipschitz 1
    slopes = np.diff(fs) / step
    assert slopes.max() == pytest.approx(1.0, abs=1e-4)  # max slope exactly 1 ...
    assert xs[np.argmax(slopes)] == pytest.approx(0.75, abs=1e-3)  # ... at ξ = 3/4
    assert slopes.min() >= -1e-12  # monotone: the robot never moves against the device
    # C¹: the slope itself has no jump (in particular at 3/2, where it reaches 0)
    assert np.abs(np.diff(slopes)).max() < 1e-3
    analytic = np.array([blend_slope(x) for x in xs[:-1] + step / 2])
    assert np.abs(analytic - slopes).max() < 1e-6
    assert blend_slope(XI_THRESHOLD) == 0.0 and blend_slope(0.0) == 0.0


# ----------------------------------------------------------------------------- one object


def test_zero_mismatch_is_identity() -> None:
    m = board_mapper()
    pose = Pose((0.35, 0.0, 0.1), quat_about("x", 4.0))
    for pe in [(0.4, 0.01, 0.3), (0.4, 0.01, 0.1051), (0.4, 0.01, 0.1), (0.35, 0.0, 0.1)]:
        r = m.target(pe, IDENT, {1: pose}, {1: pose})
        assert np.allclose(r.position_m, pe, atol=1e-12)
        assert np.all(np.isfinite(r.position_m))


def test_at_contact_equals_relative_pose_mapping() -> None:
    m = board_mapper(orientation=True)
    twin = Pose((0.35, 0.00, 0.10), quat_about("x", 3.0))
    real = Pose((0.36, 0.03, 0.102), quat_about("y", -4.0))
    # on the twin surface, and pressed 2 mm into it (the scripted operator's device point)
    for depth in (0.0, 0.002):
        pe = np.array(twin.position_m) + Rotation.from_quat(twin.orientation_xyzw).apply(
            [0.05, -0.04, BOARD[2] / 2 - depth]
        )
        op_q = quat_about("z", 10.0)
        r = m.target(pe, op_q, {1: twin}, {1: real})
        pos, quat = relative_pose_mapping(pe, twin, real, op_q)
        assert np.allclose(r.position_m, pos, atol=1e-9)
        assert Rotation.from_quat(r.orientation_xyzw).approx_equal(Rotation.from_quat(quat), 1e-9)
        assert r.terms[0].distance_m == 0.0 and r.terms[0].f == 0.0


def test_far_away_is_absolute_position() -> None:
    m = board_mapper(orientation=True)
    twin = Pose((0.35, 0.0, 0.1))
    real = Pose((0.35, 0.02, 0.1), quat_about("x", 5.0))
    # mismatch at the nearest point is ≈ 2 cm; 10 cm away ξ ≫ 3/2
    pe = (0.40, 0.0, 0.105 + 0.10)
    r = m.target(pe, IDENT, {1: twin}, {1: real})
    assert np.array_equal(r.position_m, np.array(pe))
    assert r.terms[0].f == 1.0
    assert Rotation.from_quat(r.orientation_xyzw).approx_equal(Rotation.identity(), 1e-12)


def test_blend_region_follows_formula() -> None:
    m = board_mapper()
    twin = Pose((0.35, 0.0, 0.1))
    real = Pose((0.35, 0.01, 0.1))  # pure translation: mismatch 1 cm everywhere
    for h in (0.001, 0.005, 0.0075, 0.012, 0.0149):
        pe = np.array([0.40, 0.0, 0.105 + h])
        r = m.target(pe, IDENT, {1: twin}, {1: real})
        expected = pe + (1.0 - blend(h / 0.01)) * np.array([0.0, 0.01, 0.0])
        assert np.allclose(r.position_m, expected, atol=1e-12)
        assert r.terms[0].xi == pytest.approx(h / 0.01)


def test_target_continuous_while_descending_onto_surface() -> None:
    m = board_mapper(orientation=True)
    twin = Pose((0.35, 0.0, 0.1), quat_about("y", 2.0))
    real = Pose((0.34, 0.02, 0.104), quat_about("x", -3.0))
    zs = np.linspace(0.16, 0.09, 7001)  # from far away, through the surface, inside
    out = np.array([m.target((0.40, 0.02, z), IDENT, {1: twin}, {1: real}).position_m for z in zs])
    assert np.all(np.isfinite(out))
    steps = np.linalg.norm(np.diff(out, axis=0), axis=1)
    dz = zs[0] - zs[1]
    # the slope bound: the target moves at most ~(1 + mismatch slope) per device step
    assert steps.max() < 3.0 * dz


def test_rotated_board_is_handled() -> None:
    """A board tilted 5° about x in reality, level in the twin: ink lands on the same
    material point, and the point is on the real surface."""
    m = board_mapper()
    twin = Pose((0.35, 0.0, 0.1))
    real = Pose((0.35, 0.0, 0.1), quat_about("x", 5.0))
    local = np.array([0.02, 0.08, BOARD[2] / 2])
    pe = np.array(twin.position_m) + local
    r = m.target(pe, IDENT, {1: twin}, {1: real})
    in_real = (
        Rotation.from_quat(real.orientation_xyzw)
        .inv()
        .apply(r.position_m - np.array(real.position_m))
    )
    assert np.allclose(in_real, local, atol=1e-9)
    assert abs(r.position_m[2] - pe[2]) > 0.005  # the tilt lifts that corner by ~7 mm


# ----------------------------------------------------------------------------- several objects


def test_weights_of_several_objects() -> None:
    shapes = {1: Sphere(0.01), 2: Sphere(0.01)}
    m = MismatchMapper(shapes)
    twin = {1: Pose((0.0, 0.0, 0.0)), 2: Pose((0.3, 0.0, 0.0))}
    real = {1: Pose((0.0, 0.0, 0.5)), 2: Pose((0.3, 0.0, -0.5))}  # huge mismatch: f ≈ 0
    pe = (0.11, 0.0, 0.0)  # 0.10 from sphere 1, 0.18 from sphere 2
    r = m.target(pe, IDENT, twin, real)
    by_id = {t.object_id: t for t in r.terms}
    d1, d2 = by_id[1].distance_m, by_id[2].distance_m
    assert d1 == pytest.approx(0.10) and d2 == pytest.approx(0.18)
    w1 = (1 / d1) / (1 / d1 + 1 / d2)
    assert by_id[1].weight == pytest.approx(w1)
    assert by_id[2].weight == pytest.approx(1 - w1)
    expected = np.array(pe) + sum(
        by_id[i].weight * (1 - by_id[i].f) * (by_id[i].real_point_m - by_id[i].twin_point_m)
        for i in (1, 2)
    )
    assert np.allclose(r.position_m, expected)
    assert by_id[1].weight > by_id[2].weight  # nearer dominates


def test_contact_object_takes_all_weight() -> None:
    shapes = {1: BOARD_SHAPE, 2: Sphere(0.02)}
    m = MismatchMapper(shapes)
    twin = {1: Pose((0.35, 0.0, 0.1)), 2: Pose((0.35, 0.15, 0.13))}
    real = {1: Pose((0.35, 0.01, 0.1)), 2: Pose((0.35, 0.25, 0.13))}
    r = m.target((0.35, 0.05, 0.105), IDENT, twin, real)
    by_id = {t.object_id: t for t in r.terms}
    assert by_id[1].weight == 1.0 and by_id[2].weight == 0.0
    assert np.allclose(r.position_m, (0.35, 0.06, 0.105))


def test_objects_only_in_one_domain_are_skipped() -> None:
    shapes = {1: BOARD_SHAPE, 2: Sphere(0.02)}
    m = MismatchMapper(shapes)
    twin = {1: Pose((0.35, 0.0, 0.1)), 2: Pose((0.35, 0.0, 0.2)), 7: Pose((0.0, 0.0, 0.0))}
    real = {1: Pose((0.35, 0.01, 0.1)), 3: Pose((0.0, 0.0, 0.0))}
    r = m.target((0.35, 0.0, 0.105), IDENT, twin, real)
    assert [t.object_id for t in r.terms] == [1]
    assert r.skipped == (2, 3, 7)
    assert np.allclose(r.position_m, (0.35, 0.01, 0.105))
    empty = m.target((0.1, 0.2, 0.3), IDENT, {}, real)
    assert np.array_equal(empty.position_m, np.array([0.1, 0.2, 0.3]))


def test_switch_off_follows_operator() -> None:
    m = board_mapper(enabled=False, orientation=True)
    twin = {1: Pose((0.35, 0.0, 0.1))}
    real = {1: Pose((0.35, 0.05, 0.1), quat_about("x", 5.0))}
    r = m.target((0.35, 0.0, 0.105), quat_about("z", 30.0), twin, real)
    assert np.array_equal(r.position_m, np.array([0.35, 0.0, 0.105]))
    assert np.allclose(r.orientation_xyzw, quat_about("z", 30.0))
    assert not r.enabled and r.terms == ()


# ----------------------------------------------------------------------------- no NaN


def test_no_nan_for_coincident_points_zero_mismatch_and_inside() -> None:
    shapes = {
        1: BOARD_SHAPE,
        2: Sphere(0.05),
        3: Cylinder(0.03, 0.1),
    }
    m = MismatchMapper(shapes, MismatchConfig(orientation=True))
    same = {1: Pose((0.0, 0.0, 0.0)), 2: Pose((0.0, 0.0, 0.0)), 3: Pose((0.0, 0.0, 0.0))}
    moved = {1: Pose((0.0, 0.01, 0.0)), 2: Pose((0.0, 0.0, 0.0)), 3: Pose((0.01, 0.0, 0.0))}
    for real in (same, moved):
        for pe in [(0.0, 0.0, 0.0), (0.0, 0.0, 0.005), (0.05, 0.0, 0.0), (0.0, 0.0, 0.05)]:
            r = m.target(pe, IDENT, same, real)
            assert np.all(np.isfinite(r.position_m)) and np.all(np.isfinite(r.orientation_xyzw))
            # several objects in contact share the weight equally
            contact = [t for t in r.terms if t.distance_m == 0.0]
            for t in contact:
                assert t.weight == pytest.approx(1.0 / len(contact))
    r = m.target((0.0, 0.0, 0.0), IDENT, same, moved)  # inside all three
    assert np.allclose(r.position_m, [0.01 / 3, 0.01 / 3, 0.0])


def test_mesh_objects_inside_and_outside() -> None:
    cube = trimesh.creation.box((0.1, 0.1, 0.1))
    m = MismatchMapper({5: Mesh(cube.vertices, cube.faces)})
    twin = {5: Pose((0.5, 0.0, 0.0))}
    real = {5: Pose((0.5, 0.02, 0.0))}
    inside = m.target((0.52, 0.0, 0.01), IDENT, twin, real)
    assert inside.terms[0].distance_m == 0.0
    assert np.allclose(inside.position_m, (0.52, 0.02, 0.01))
    outside = m.target((0.5, 0.0, 0.06), IDENT, twin, real)
    assert outside.terms[0].distance_m == pytest.approx(0.01)
    assert np.allclose(outside.position_m, (0.5, 0.02 * (1 - blend(0.5)), 0.06))


@settings(max_examples=200, deadline=None)
@given(
    pe=st.tuples(*[st.floats(-0.3, 0.3)] * 3),
    dp=st.tuples(*[st.floats(-0.05, 0.05)] * 3),
    angle=st.floats(-20.0, 20.0),
)
def test_never_nan_and_shift_bounded_by_mismatch(
    pe: tuple[float, float, float], dp: tuple[float, float, float], angle: float
) -> None:
    m = MismatchMapper(
        {1: BOARD_SHAPE, 2: Sphere(0.04)},
        MismatchConfig(orientation=True),
    )
    twin = {1: Pose((0.0, 0.0, 0.0)), 2: Pose((0.1, 0.1, 0.05))}
    real = {
        1: Pose(dp, quat_about("x", angle)),
        2: Pose((0.1 + dp[0], 0.1, 0.05), quat_about("z", angle)),
    }
    r = m.target(pe, IDENT, twin, real)
    assert np.all(np.isfinite(r.position_m)) and np.all(np.isfinite(r.orientation_xyzw))
    biggest = max(np.linalg.norm(t.real_point_m - t.twin_point_m) for t in r.terms)
    assert np.linalg.norm(r.shift_m) <= biggest + 1e-12


# ----------------------------------------------------------------------------- broad phase


def test_many_objects_broad_phase_matches_exact_near_objects() -> None:
    rng = np.random.default_rng(3)
    n = 2000
    shapes = {i: Sphere(0.01) for i in range(n)}
    centres = rng.uniform(-2.0, 2.0, size=(n, 3))
    twin = {i: Pose(tuple(centres[i])) for i in range(n)}
    real = {i: Pose(tuple(centres[i] + [0.0, 0.002, 0.0])) for i in range(n)}
    pe = centres[17] + [0.0, 0.0, 0.0105]  # just above sphere 17
    exact = MismatchMapper(shapes).target(pe, IDENT, twin, real)
    fast = MismatchMapper(shapes, MismatchConfig(weights="broad_phase"))
    t0 = time.perf_counter()
    quick = fast.target(pe, IDENT, twin, real)
    elapsed_s = time.perf_counter() - t0
    assert quick.nearest_queries < 20 < exact.nearest_queries == n
    # the far objects only dilute the near one's weight a little: same target to 0.1 mm
    assert np.linalg.norm(quick.position_m - exact.position_m) < 1e-4
    assert np.linalg.norm(exact.shift_m) > 1e-4  # and the near object does shift it
    assert elapsed_s < 1.0  # generous: the broad phase is vectorised


def test_primitive_closest_points_are_exact() -> None:
    """Closed-form closest points (FCL's GJK on a point sphere is only ≈1 µm accurate and its
    capsule query was seen to hang): a rotated, translated capsule and cylinder."""
    pose = Pose((0.2, -0.1, 0.3), quat_about("y", 90.0))  # local z → world x
    m = MismatchMapper({1: Capsule(0.02, 0.10), 2: Cylinder(0.02, 0.10)})
    d, pt = m.closest_point(1, pose, (0.2 + 0.08, -0.1, 0.3))  # beyond the +x cap
    assert d == pytest.approx(0.08 - 0.07, abs=1e-12)
    assert np.allclose(pt, (0.27, -0.1, 0.3), atol=1e-12)
    d, pt = m.closest_point(2, pose, (0.2 + 0.01, -0.1, 0.3 + 0.05))  # above the side
    assert d == pytest.approx(0.03, abs=1e-12)
    assert np.allclose(pt, (0.21, -0.1, 0.32), atol=1e-12)
    assert m.closest_point(2, pose, (0.2, -0.1, 0.3))[0] == 0.0  # inside


def test_unbounded_shapes_are_refused_and_closest_points_are_world_points() -> None:
    with pytest.raises(SceneError, match="bounded"):
        MismatchMapper({1: Plane()})
    m = MismatchMapper({1: BOARD_SHAPE})
    pose = Pose((0.35, 0.0, 0.1), quat_about("z", 90.0))
    d, pt = m.closest_point(1, pose, (0.35, 0.2, 0.1))  # along world y: the board's local x
    assert d == pytest.approx(0.2 - BOARD[0] / 2, abs=1e-12)
    np.testing.assert_allclose(pt, (0.35, BOARD[0] / 2, 0.1), atol=1e-12)
    assert m.distance(1, pose, (0.35, 0.0, 0.1)) == 0.0
