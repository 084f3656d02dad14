"""Quaternion arithmetic for the 1 kHz paths, on plain floats.

Quaternions are ``(x, y, z, w)`` as in PyBullet and scipy. One
``scipy.spatial.transform.Rotation`` construction costs about 10 µs and a numpy call on a
3-vector about 1 µs (spec 01, "Python realities at 1 kHz"); the same products written out on
floats cost well under a microsecond. Off the real-time paths (set-up, scoring, tests) scipy
stays the reference: ``tests/test_quat.py`` checks every function here against it.

Inputs are any sequences of floats (tuples, lists, numpy arrays); outputs are tuples, except
:func:`matrix`, which returns a 3×3 numpy array for matrix products.

This is the one rotation implementation of both daemons (``operator_daemon.frames`` re-exports
it for the operator's pose arithmetic); scipy's ``Rotation`` is not used on any per-tick path.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]
#: what the functions take: a tuple, list or 1-D numpy array of floats
Floats = Sequence[float] | NDArray[Any]

IDENTITY: Quat = (0.0, 0.0, 0.0, 1.0)


def mul(a: Floats, b: Floats) -> Quat:
    """The product a·b (apply b first, then a), as scipy's ``Rotation(a) * Rotation(b)``."""
    ax, ay, az, aw = float(a[0]), float(a[1]), float(a[2]), float(a[3])
    bx, by, bz, bw = float(b[0]), float(b[1]), float(b[2]), float(b[3])
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def conj(q: Floats) -> Quat:
    """The conjugate: the inverse of a unit quaternion."""
    return (-float(q[0]), -float(q[1]), -float(q[2]), float(q[3]))


def normalize(q: Floats) -> Quat:
    """``q`` scaled to unit length; raises ValueError for a zero or non-finite quaternion."""
    x, y, z, w = float(q[0]), float(q[1]), float(q[2]), float(q[3])
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not (n > 0.0 and math.isfinite(n)):
        raise ValueError(f"cannot normalise quaternion {tuple(q)!r}")
    return (x / n, y / n, z / n, w / n)


def rotate(q: Floats, v: Floats) -> Vec3:
    """``v`` rotated by the unit quaternion ``q`` (scipy's ``Rotation(q).apply(v)``)."""
    x, y, z, w = float(q[0]), float(q[1]), float(q[2]), float(q[3])
    vx, vy, vz = float(v[0]), float(v[1]), float(v[2])
    # t = 2 q_v × v ; v' = v + w t + q_v × t
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


def inv_rotate(q: Floats, v: Floats) -> Vec3:
    """``v`` rotated by the inverse of the unit quaternion ``q``."""
    return rotate(conj(q), v)


def transform(position: Floats, q: Floats, v: Floats) -> Vec3:
    """The point ``v`` of the frame (``position``, ``q``) in the parent frame: q·v + position."""
    x, y, z = rotate(q, v)
    return (x + position[0], y + position[1], z + position[2])


def inv_transform(position: Floats, q: Floats, v: Floats) -> Vec3:
    """The parent-frame point ``v`` in the frame (``position``, ``q``): q⁻¹·(v − position)."""
    return rotate(
        (-q[0], -q[1], -q[2], q[3]),
        (v[0] - position[0], v[1] - position[1], v[2] - position[2]),
    )


def matrix(q: Floats) -> NDArray[np.float64]:
    """The 3×3 rotation matrix of the unit quaternion ``q``."""
    x, y, z, w = float(q[0]), float(q[1]), float(q[2]), float(q[3])
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return np.array(
        [
            [1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy)],
            [2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx)],
            [2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy)],
        ]
    )


def to_rotvec(q: Floats) -> Vec3:
    """The rotation vector (axis · angle, angle in [0, π]) of the unit quaternion ``q``."""
    x, y, z, w = float(q[0]), float(q[1]), float(q[2]), float(q[3])
    if w < 0.0:  # the same rotation, the shorter way round
        x, y, z, w = -x, -y, -z, -w
    s = math.sqrt(x * x + y * y + z * z)
    angle = 2.0 * math.atan2(s, w)
    # angle / sin(angle / 2), with its series near zero
    k = angle / s if s > 1e-12 else 2.0 / w if w > 0.0 else 2.0
    return (x * k, y * k, z * k)


def from_rotvec(r: Floats) -> Quat:
    """The unit quaternion of the rotation vector ``r`` (axis · angle)."""
    rx, ry, rz = float(r[0]), float(r[1]), float(r[2])
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    half = 0.5 * angle
    # sin(angle / 2) / angle, with its series near zero
    k = math.sin(half) / angle if angle > 1e-8 else 0.5 - angle * angle / 48.0
    return (rx * k, ry * k, rz * k, math.cos(half))


def relative_rotvec(target: Floats, current: Floats) -> Vec3:
    """The rotation vector taking ``current`` to ``target``: to_rotvec(target · current⁻¹)."""
    return to_rotvec(mul(target, conj(current)))


def angle_between(a: Floats, b: Floats) -> float:
    """The angle (rad, in [0, π]) of the rotation between two unit quaternions (no float()
    conversions: the result is a plain float either way, and this runs per object per tick
    in the operator's model updater)."""
    d = abs(a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3])
    return 2.0 * math.acos(min(1.0, d))


def from_axis_angle(axis: Floats, angle_rad: float) -> Quat:
    """Rotation of ``angle_rad`` about ``axis`` (need not be unit; a zero axis: identity)."""
    ax, ay, az = float(axis[0]), float(axis[1]), float(axis[2])
    n = math.hypot(ax, ay, az)  # (no underflow for a tiny axis)
    if n == 0.0:
        return IDENTITY
    s = math.sin(0.5 * angle_rad)
    return (ax / n * s, ay / n * s, az / n * s, math.cos(0.5 * angle_rad))


def slerp(a: Floats, b: Floats, t: float) -> Quat:
    """Spherical interpolation from ``a`` (t = 0) to ``b`` (t = 1) along the short arc, as
    scipy's ``Slerp``; where the two rotations are within ~3.6° of each other (a·b > 0.9995)
    a normalised linear blend, within ~1e-6 rad of the true slerp, avoids the division by
    a small sin θ. Plain floats in, plain floats out (no conversions: it runs per object
    per tick in the operator's model updater; numpy scalars in give numpy scalars out)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    d = ax * bx + ay * by + az * bz + aw * bw
    if d < 0.0:
        bx, by, bz, bw = -bx, -by, -bz, -bw
        d = -d
    if d > 0.9995:
        return normalize(
            (ax + t * (bx - ax), ay + t * (by - ay), az + t * (bz - az), aw + t * (bw - aw))
        )
    theta = math.acos(d)
    s = math.sin(theta)
    wa = math.sin((1.0 - t) * theta) / s
    wb = math.sin(t * theta) / s
    return (wa * ax + wb * bx, wa * ay + wb * by, wa * az + wb * bz, wa * aw + wb * bw)
