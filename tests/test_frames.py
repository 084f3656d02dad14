"""Pose arithmetic on float tuples, checked against PyBullet's own transforms."""

from __future__ import annotations

import math

import pybullet as p
import pytest

from operator_daemon import frames as f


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


def test_angles_slerp_and_rotation_vector() -> None:
    a = f.IDENTITY_Q
    b = f.quat_from_axis_angle((0.0, 0.0, 1.0), 0.5)
    assert f.quat_angle(a, b) == pytest.approx(0.5)
    assert f.quat_angle(a, f.slerp(a, b, 0.5)) == pytest.approx(0.25)
    assert f.rotation_vector(a, b) == pytest.approx((0.0, 0.0, 0.5))
    assert f.quat_angle(f.integrate_rotation(a, (0.0, 0.0, 1.0), 0.5), b) == pytest.approx(
        0.0, abs=1e-7
    )
    assert f.compose(f.IDENTITY_POSE, ((1.0, 2.0, 3.0), b))[0] == (1.0, 2.0, 3.0)
    assert math.isclose(sum(c * c for c in f.slerp(a, b, 0.3)), 1.0)
