"""Pose arithmetic on float tuples, checked against PyBullet's own transforms."""

from __future__ import annotations

import math

import pybullet as p
import pytest

from operator_daemon import frames as f
from shared import quat as qt


def test_transforms_match_pybullet() -> None:
    q = f.quat_from_axis_angle((0.3, -0.2, 1.0), 0.7)
    pose = ((0.1, -0.2, 0.3), q)
    pt = (0.05, 0.02, -0.01)
    ref, _ = p.multiplyTransforms(pose[0], pose[1], pt, (0, 0, 0, 1))
    assert f.transform_point(pose, pt) == pytest.approx(ref, abs=1e-6)  # pybullet: float32
    assert f.inverse_transform_point(pose, f.transform_point(pose, pt)) == pytest.approx(pt)
    q2 = f.quat_from_axis_angle((1.0, 0.0, 0.0), 0.4)
    _, ref_q = p.multiplyTransforms((0, 0, 0), q, (0, 0, 0), q2)
    assert f.quat_mul(q, q2) == pytest.approx(ref_q, abs=1e-6)


def test_angles_slerp_and_compose() -> None:
    a = f.IDENTITY_Q
    b = f.quat_from_axis_angle((0.0, 0.0, 1.0), 0.5)
    assert f.quat_angle(a, b) == pytest.approx(0.5)
    assert f.quat_angle(a, f.slerp(a, b, 0.5)) == pytest.approx(0.25)
    assert f.compose(f.IDENTITY_POSE, ((1.0, 2.0, 3.0), b))[0] == (1.0, 2.0, 3.0)
    assert math.isclose(sum(c * c for c in f.slerp(a, b, 0.3)), 1.0)


def test_rotations_are_shared_quat() -> None:
    """The operator's quaternion names are shared.quat's functions, not copies."""
    assert f.quat_mul is qt.mul and f.quat_conj is qt.conj and f.quat_rotate is qt.rotate
    assert f.quat_angle is qt.angle_between and f.slerp is qt.slerp
    assert f.quat_from_axis_angle is qt.from_axis_angle
