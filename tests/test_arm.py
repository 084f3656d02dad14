"""ArmKinematics on the real pybullet_data xArm6 URDF and real FCL geometry."""

from __future__ import annotations

from collections.abc import Iterator

import fcl
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from remote_daemon.arm import TOOL_NAME, ArmKinematics
from shared.errors import SceneError

Q0 = np.array([0.0, -0.5, -0.8, 0.0, 1.3, 0.0])


@pytest.fixture(scope="module")
def arm() -> Iterator[ArmKinematics]:
    with ArmKinematics(tool_offset_m=0.1, tool_radius_m=0.01) as a:
        yield a


def test_joints_and_limits(arm: ArmKinematics) -> None:
    assert arm.n_dof == 6
    assert np.all(arm.lower < arm.upper)
    assert arm.lower[1] == pytest.approx(-2.059) and arm.upper[2] == pytest.approx(0.19198)
    assert "link_base" not in [arm.link_names[j] for j in arm.moving_links]
    np.testing.assert_allclose(arm.clip([10, 10, 10, 10, 10, 10]), arm.upper)


def test_tool_point_is_offset_along_last_link_z(arm: ArmKinematics) -> None:
    pos, quat = arm.fk(Q0)
    lpos, lquat = arm.link_pose(Q0, arm.tool_link)
    np.testing.assert_allclose(quat, lquat)
    np.testing.assert_allclose(pos, lpos + Rotation.from_quat(lquat).apply([0, 0, 0.1]), atol=1e-9)


def test_jacobian_matches_finite_differences(arm: ArmKinematics) -> None:
    rng = np.random.default_rng(1)
    for _ in range(3):
        q = Q0 + rng.normal(scale=0.3, size=6)
        jac = arm.jacobian(q)
        assert jac.shape == (6, 6)
        eps = 1e-3  # PyBullet link positions are float32-accurate: keep eps large
        num = np.zeros((3, 6))
        for i in range(6):
            dq = np.zeros(6)
            dq[i] = eps
            num[:, i] = (arm.fk(q + dq)[0] - arm.fk(q - dq)[0]) / (2 * eps)
        np.testing.assert_allclose(jac[:3], num, atol=2e-4)


def test_point_jacobian_of_tool_point_equals_tool_jacobian(arm: ArmKinematics) -> None:
    pos, _ = arm.fk(Q0)
    np.testing.assert_allclose(
        arm.point_jacobian(Q0, arm.tool_link, pos), arm.jacobian(Q0), atol=1e-9
    )
    np.testing.assert_allclose(arm.point_jacobian(Q0, -1, pos), 0)


def test_manipulability_and_det(arm: ArmKinematics) -> None:
    jac = arm.jacobian(Q0)
    assert arm.abs_det(Q0) == pytest.approx(abs(np.linalg.det(jac)))
    assert arm.manipulability(Q0) == pytest.approx(arm.abs_det(Q0), rel=1e-9)  # square J
    # wrist singularity: joint 5 turns the axes of joints 4 and 6 into line near q5 = -0.28
    dets = []
    for v in np.linspace(-0.6, 0.0, 601):
        wrist = Q0.copy()
        wrist[4] = v
        dets.append(arm.abs_det(wrist))
    assert min(dets) < 1e-4 < 1e-2 < arm.abs_det(Q0)
    assert arm.abs_det(Q0) > 30 * min(dets)


def test_ik_round_trip_position_and_orientation(arm: ArmKinematics) -> None:
    pos, quat = arm.fk(Q0)
    for delta in ([0.05, 0.02, -0.03], [-0.04, 0.06, 0.05]):
        target = pos + np.array(delta)
        q = arm.ik(target, quat, Q0)
        got_pos, got_quat = arm.fk(q)
        np.testing.assert_allclose(got_pos, target, atol=1e-4)
        rot_err = (Rotation.from_quat(got_quat) * Rotation.from_quat(quat).inv()).magnitude()
        assert rot_err < 1e-3
        assert np.linalg.norm(q - Q0) < 1.0  # stayed on the seed's branch
    q = arm.ik(pos + np.array([0.02, 0, 0]), None, Q0)
    np.testing.assert_allclose(arm.fk(q)[0], pos + np.array([0.02, 0, 0]), atol=1e-4)


def test_collision_objects_cover_links_and_tool(arm: ArmKinematics) -> None:
    bodies = arm.link_collision_objects(Q0)
    names = {b.name for b in bodies}
    assert names == {"link1", "link2", "link3", "link4", "link5", "link6", TOOL_NAME}
    tool = next(b for b in bodies if b.name == TOOL_NAME)
    tip, _ = arm.fk(Q0)
    # a table top 5 cm below the tool tip: the capsule's end cap (radius 1 cm) is 4 cm away
    table = fcl.CollisionObject(
        fcl.Box(2, 2, 0.1), fcl.Transform(np.array([0, 0, tip[2] - 0.05 - 0.05]))
    )
    result = fcl.DistanceResult()
    d = fcl.distance(tool.obj, table, fcl.DistanceRequest(enable_nearest_points=True), result)
    assert d == pytest.approx(0.04, abs=1e-4)
    np.testing.assert_allclose(result.nearest_points[0][:2], tip[:2], atol=1e-3)
    # the link meshes are real: every link sits well above a table at z = 0 in this pose
    floor = fcl.CollisionObject(fcl.Box(2, 2, 0.1), fcl.Transform(np.array([0, 0, -0.05])))
    for body in bodies:
        assert fcl.distance(body.obj, floor, fcl.DistanceRequest(), fcl.DistanceResult()) > 0.1
    # moving q moves the objects in place
    q2 = Q0.copy()
    q2[0] = 1.0
    moved = arm.link_collision_objects(q2)
    assert moved[-1].obj is tool.obj
    np.testing.assert_allclose(
        moved[-1].center[:2], Rotation.from_euler("z", 1.0).apply(tool.center)[:2], atol=1e-6
    )


def test_instances_coexist_and_bad_urdf_raises() -> None:
    with ArmKinematics(tool_offset_m=0.0) as a, ArmKinematics(tool_offset_m=0.2) as b:
        assert a.fk(Q0)[0][2] - b.fk(Q0)[0][2] == pytest.approx(0.2, abs=1e-6)  # tool points down
        assert TOOL_NAME not in {x.name for x in a.link_collision_objects(Q0)}
    with pytest.raises(SceneError):
        ArmKinematics("no/such/robot.urdf")


def test_collision_objects_placed_as_the_link_inertial_frames_say(arm: ArmKinematics) -> None:
    """The batched placement (one getLinkStates, float quaternions) against the per-link
    PyBullet query and scipy, on random joint vectors."""
    import pybullet as pb
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.uniform(arm.lower, arm.upper)
        bodies = arm.link_collision_objects(q)
        for body, (_, _, shape, _) in zip(bodies, arm._bodies, strict=True):
            carrier = arm.tool_link if body.link == arm.n_links else body.link
            st = pb.getLinkState(
                arm._body, carrier, computeForwardKinematics=True, physicsClientId=arm._cid
            )
            r = Rotation.from_quat(st[1])
            want_pos = np.asarray(st[0]) + r.apply(shape.local_pos)
            want_rot = r.as_matrix() @ shape.local_rot
            np.testing.assert_allclose(body.center, want_pos, atol=1e-9)
            np.testing.assert_allclose(body.obj.getTranslation(), want_pos, atol=1e-9)
            np.testing.assert_allclose(body.obj.getRotation(), want_rot, atol=1e-9)


def test_link_positions_in_one_call_match_link_pose_per_link(arm: ArmKinematics) -> None:
    q = Q0 + 0.1
    got = arm.link_positions(q, arm.moving_links)
    want = [tuple(arm.link_pose(q, j)[0]) for j in arm.moving_links]
    np.testing.assert_allclose(got, want, atol=1e-12)
