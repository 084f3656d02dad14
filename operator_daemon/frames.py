"""Rigid-body pose arithmetic on plain float tuples, for the 1 kHz hot path.

A pose is ``(position_m, orientation_xyzw)``; quaternions are (x, y, z, w) as in PyBullet and
the wire format. Plain tuples of floats are several times faster than numpy for 3-vectors
(no array allocation per operation), which matters at 1 kHz on a shared 2-core machine.

    transform_point(pose, p)        pose ∘ p        (a point in the pose's frame → world)
    inverse_transform_point(pose, p) pose⁻¹ ∘ p     (a world point → the pose's frame)
    compose(a, b)                    a ∘ b
    cap_norm(v, limit)               v scaled down (direction kept) to a norm ≤ limit

The rotations are :mod:`shared.quat`'s (one implementation for both daemons), under the
names the operator's modules use: quat_mul, quat_conj, quat_rotate, quat_angle, slerp,
quat_from_axis_angle.
"""

from __future__ import annotations

import math

from shared import quat as qt

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Pose = tuple[Vec3, Quat]

IDENTITY_Q: Quat = qt.IDENTITY
IDENTITY_POSE: Pose = ((0.0, 0.0, 0.0), IDENTITY_Q)

quat_mul = qt.mul
quat_conj = qt.conj
quat_rotate = qt.rotate
quat_angle = qt.angle_between
quat_from_axis_angle = qt.from_axis_angle
slerp = qt.slerp


def transform_point(pose: Pose, p: Vec3) -> Vec3:
    """A point given in the frame ``pose`` expressed in the parent (world) frame
    (``shared.quat.transform`` on a pose tuple, one call fewer on the 1 kHz path)."""
    r = quat_rotate(pose[1], p)
    t = pose[0]
    return (r[0] + t[0], r[1] + t[1], r[2] + t[2])


def inverse_transform_point(pose: Pose, p: Vec3) -> Vec3:
    """A world point expressed in the frame ``pose`` (``shared.quat.inv_transform``)."""
    t, q = pose
    return quat_rotate((-q[0], -q[1], -q[2], q[3]), (p[0] - t[0], p[1] - t[1], p[2] - t[2]))


def compose(a: Pose, b: Pose) -> Pose:
    """The pose ``a ∘ b`` (b given in a's frame)."""
    return transform_point(a, b[0]), quat_mul(a[1], b[1])


def cap_norm(v: Vec3, limit: float) -> Vec3:
    """``v`` scaled down (direction kept) to a norm of at most ``limit`` (a force against the
    device's cap, a velocity against a speed limit)."""
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if n <= limit:
        return v
    s = limit / n
    return (v[0] * s, v[1] * s, v[2] * s)
