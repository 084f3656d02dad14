"""The PyBullet twin, built only from model messages, with per-object version rules."""

from __future__ import annotations

from dataclasses import replace

import pybullet as p
import pytest

from operator_daemon.twin import ApplyResult, Twin
from shared.wire.messages import (
    GeometryUpdate,
    Impedance,
    ImpedanceUpdate,
    ObjectRemoved,
    Primitive,
    SceneSnapshot,
    TriangleMesh,
)
from tests.twin_fakes import ball, board


@pytest.fixture
def twin():
    t = Twin()
    yield t
    t.close()


def _ray_z(twin: Twin, x: float, y: float) -> float | None:
    hit = p.rayTest((x, y, 1.0), (x, y, -1.0), physicsClientId=twin.client)[0]
    return None if hit[0] < 0 else hit[3][2]


def test_objects_appear_move_and_go(twin: Twin) -> None:
    assert twin.apply(board()) is ApplyResult.APPLIED
    assert _ray_z(twin, 0.35, 0.0) == pytest.approx(0.055)
    assert twin.surface_frame(1)[0] == pytest.approx((0.35, 0.0, 0.055))
    twin.set_pose(1, (0.35, 0.02, 0.06), (0.0, 0.0, 0.0, 1.0))
    assert _ray_z(twin, 0.35, 0.0) == pytest.approx(0.065)
    assert twin.apply(ObjectRemoved(1, 2)) is ApplyResult.APPLIED
    assert _ray_z(twin, 0.35, 0.0) is None and not twin.objects


def test_version_rules(twin: Twin) -> None:
    twin.apply(board(version=5))
    assert twin.apply(board(version=5)) is ApplyResult.STALE
    assert twin.apply(ImpedanceUpdate(1, 5, Impedance(1.0, 0.0, 0.0, 0.0))) is ApplyResult.STALE
    assert twin.apply(ImpedanceUpdate(1, 7, Impedance(1.0, 0.0, 0.0, 0.0))) is ApplyResult.GAP
    assert twin.apply(GeometryUpdate(9, 1, Primitive.sphere(0.1))) is ApplyResult.GAP
    assert twin.apply(ImpedanceUpdate(1, 6, Impedance(1.0, 0.0, 0.0, 0.0))) is ApplyResult.APPLIED
    assert twin.objects[1].impedance.stiffness_n_m == 1.0
    assert twin.apply(GeometryUpdate(1, 7, Primitive.box(0.15, 0.10, 0.02))) is ApplyResult.APPLIED
    assert _ray_z(twin, 0.35, 0.0) == pytest.approx(0.07)
    assert twin.objects[1].version == 7 and len(twin.by_body) == 1


def test_snapshot_rebuilds_from_scratch(twin: Twin) -> None:
    twin.apply(board())
    twin.apply(ball(position=(0.0, 0.0, 0.3)))
    snap = SceneSnapshot(42, (board(version=3, position=(0.35, 0.05, 0.05)),))
    twin.load_snapshot(snap)
    assert set(twin.objects) == {1} and twin.objects[1].version == 3 and twin.scene_version == 42
    assert p.getNumBodies(physicsClientId=twin.client) == 1
    assert _ray_z(twin, 0.0, 0.0) is None  # the ball is gone
    assert _ray_z(twin, 0.35, 0.12) == pytest.approx(0.055)


def test_mesh_objects_and_nearest(twin: Twin) -> None:
    tet = TriangleMesh.from_arrays(
        [[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]],
        [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
    )
    from shared.wire.messages import ObjectAdded

    twin.apply(
        ObjectAdded(
            3, 1, "tet", tet, board().impedance, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), True
        )
    )
    twin.apply(board())
    assert _ray_z(twin, 1.01, 0.01) == pytest.approx(0.08, abs=1e-6)
    assert [o.object_id for o in twin.nearest((0.35, 0.0, 0.1), 2)] == [1, 3]
    assert twin.find("tet") is twin.objects[3]


def _rss_kb() -> int:
    import os

    with open(f"/proc/{os.getpid()}/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") // 1024


def test_rebuilds_keep_unchanged_bodies_and_do_not_grow(twin: Twin) -> None:
    """Issue finding: every rebuild leaked (PyBullet never frees a shape once a body used
    it: 'Don't remove collision shape: it is used'), RSS 129 -> 477 MB in a snapshot storm.
    A rebuild now keeps the bodies whose geometry is unchanged; only changed ones are new."""
    snap = SceneSnapshot(1, (board(version=3), ball(version=1)))
    twin.load_snapshot(snap)
    bodies = {o: twin.objects[o].body_id for o in twin.objects}
    shapes = {o: twin.objects[o].shape_id for o in twin.objects}
    start = _rss_kb()
    for k in range(2000):
        moved = board(version=3 + k, position=(0.35, 0.001 * (k % 10), 0.05))
        twin.load_snapshot(SceneSnapshot(1 + k, (moved, ball(version=1))))
    grown_kb = _rss_kb() - start
    assert {o: twin.objects[o].body_id for o in twin.objects} == bodies
    assert {o: twin.objects[o].shape_id for o in twin.objects} == shapes
    assert twin.objects[1].version == 2002 and twin.objects[1].position_m[1] == pytest.approx(0.009)
    assert p.getNumBodies(physicsClientId=twin.client) == 2
    assert grown_kb < 1024, grown_kb  # it was ~3.8 kB per object and rebuild: 15 MB here
    # a changed geometry still gets a new body, where the ray sees it
    bigger = replace(board(version=9000), geometry=Primitive.box(0.15, 0.10, 0.02))
    twin.load_snapshot(SceneSnapshot(9000, (bigger, ball(version=1))))
    assert twin.objects[1].shape_id != shapes[1] and twin.objects[2].shape_id == shapes[2]
    assert _ray_z(twin, 0.35, 0.0) == pytest.approx(0.07)
    assert len(twin.by_body) == 2 and p.getNumBodies(physicsClientId=twin.client) == 2
