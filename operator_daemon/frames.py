"""Rigid-body pose arithmetic on plain float tuples, for the 1 kHz hot path.

A pose is ``(position_m, orientation_xyzw)``; quaternions are (x, y, z, w) as in PyBullet and
the wire format. Plain tuples of floats are several times faster than numpy for 3-vectors
(no array allocation per operation), which matters at 1 kHz on a shared 2-core machine.

    transform_point(pose, p)        pose ∘ p        (a point in the pose's frame → world)
    inverse_transform_point(pose, p) pose⁻¹ ∘ p     (a world point → the pose's frame)
    compose(a, b)                    a ∘ b
    quat_mul, quat_conj, quat_rotate (shared.quat's), quat_angle, slerp, quat_from_axis_angle
"""

from __future__ import annotations

import math

from shared import quat as qt

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Pose = tuple[Vec3, Quat]

IDENTITY_Q: Quat = (0.0, 0.0, 0.0, 1.0)
IDENTITY_POSE: Pose = ((0.0, 0.0, 0.0), IDENTITY_Q)


# the quaternion products are shared.quat's (one implementation for both daemons)
quat_mul = qt.mul
quat_conj = qt.conj
quat_rotate = qt.rotate


def transform_point(pose: Pose, p: Vec3) -> Vec3:
    """A point given in the frame ``pose`` expressed in the parent (world) frame."""
    r = quat_rotate(pose[1], p)
    t = pose[0]
    return (r[0] + t[0], r[1] + t[1], r[2] + t[2])


def inverse_transform_point(pose: Pose, p: Vec3) -> Vec3:
    """A world point expressed in the frame ``pose``."""
    t = pose[0]
    return quat_rotate(quat_conj(pose[1]), (p[0] - t[0], p[1] - t[1], p[2] - t[2]))


def compose(a: Pose, b: Pose) -> Pose:
    """The pose ``a ∘ b`` (b given in a's frame)."""
    return transform_point(a, b[0]), quat_mul(a[1], b[1])


def quat_normalize(q: Quat) -> Quat:
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if n == 0.0:
        return IDENTITY_Q
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def quat_from_axis_angle(axis: Vec3, angle_rad: float) -> Quat:
    """Rotation of ``angle_rad`` about ``axis`` (need not be unit; zero axis → identity)."""
    n = math.sqrt(axis[0] ** 2 + axis[1] ** 2 + axis[2] ** 2)
    if n == 0.0:
        return IDENTITY_Q
    s = math.sin(0.5 * angle_rad) / n
    return (axis[0] * s, axis[1] * s, axis[2] * s, math.cos(0.5 * angle_rad))


def quat_angle(a: Quat, b: Quat) -> float:
    """The rotation angle (rad, 0..π) between two unit quaternions."""
    d = abs(a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3])
    return 2.0 * math.acos(min(1.0, d))


def slerp(a: Quat, b: Quat, t: float) -> Quat:
    """Spherical interpolation from ``a`` (t = 0) to ``b`` (t = 1) along the short arc."""
    d = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]
    if d < 0.0:
        b = (-b[0], -b[1], -b[2], -b[3])
        d = -d
    if d > 0.9995:
        return quat_normalize(
            (
                a[0] + t * (b[0] - a[0]),
                a[1] + t * (b[1] - a[1]),
                a[2] + t * (b[2] - a[2]),
                a[3] + t * (b[3] - a[3]),
            )
        )
    theta = math.acos(d)
    s = math.sin(theta)
    wa = math.sin((1.0 - t) * theta) / s
    wb = math.sin(t * theta) / s
    return (
        wa * a[0] + wb * b[0],
        wa * a[1] + wb * b[1],
        wa * a[2] + wb * b[2],
        wa * a[3] + wb * b[3],
    )


def rotation_vector(a: Quat, b: Quat) -> Vec3:
    """The rotation vector (axis·angle, rad) of ``b · a⁻¹`` (the rotation taking a to b)."""
    q = quat_mul(b, quat_conj(a))
    if q[3] < 0.0:
        q = (-q[0], -q[1], -q[2], -q[3])
    s = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2])
    if s < 1e-12:
        return (2.0 * q[0], 2.0 * q[1], 2.0 * q[2])
    angle = 2.0 * math.atan2(s, q[3])
    k = angle / s
    return (q[0] * k, q[1] * k, q[2] * k)


def integrate_rotation(q: Quat, omega_rad_s: Vec3, dt_s: float) -> Quat:
    """``q`` rotated by the angular velocity ``omega_rad_s`` (world frame) for ``dt_s``."""
    wx, wy, wz = omega_rad_s
    angle = math.sqrt(wx * wx + wy * wy + wz * wz) * dt_s
    if angle == 0.0:
        return q
    return quat_normalize(quat_mul(quat_from_axis_angle(omega_rad_s, angle), q))
