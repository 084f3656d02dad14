"""Solid shapes in their own frame: closest points, signed distance, containment and surface
normals, for the mismatch algorithm, the state monitor and the haptic renderer alike.

A shape is a closed solid described in its object frame (PyBullet's and the wire format's
conventions: cylinders and capsules along local z, centred on the origin; a capsule's
``length_m`` is the distance between its cap centres; a plane is the half space z ≤ 0 of
its frame). Build one from the wire geometry with :func:`from_wire` (the only conversion),
or directly: :class:`Box`, :class:`Sphere`, :class:`Cylinder`, :class:`Capsule`,
:class:`Plane`, :class:`Mesh`.

Every query takes a point in the shape's frame as three floats (a tuple, list or numpy
row) and answers in plain float tuples (a few hundred nanoseconds for a primitive; the
renderer asks at 1 kHz, the mismatch algorithm and the monitor at 250 Hz)::

    shape.contains(p)   p in the closed solid
    shape.closest(p)    (distance ≥ 0, closest point of the solid): (0, p) on or inside
    shape.surface(p)    (signed distance, nearest surface point, outward unit normal there);
                        negative inside
    shape.normal(p)     the outward normal of the surface part nearest to p
    shape.push_out(p)   strictly inside: (nearest surface point, outward normal), else None
    shape.ray(a, b)     first entry of the segment a → b: (fraction, outward normal) or None;
                        only where ``exact_ray`` (box, sphere, plane; the renderer asks its
                        physics engine for the others)

Primitives are answered in closed form, exactly. Inside a box or a cylinder the nearest
surface part is the face (cap) with the least penetration, z first, then x, then y (the cap
before the side) on a tie; on the axis of a cylinder, and of a capsule's segment between its
ends, the normal is +x (at or beyond a capsule segment's ends, ±z). Outside, the normal is
the direction from the nearest surface point to p (the gradient of the signed distance).

Triangle meshes (:class:`Mesh`) go through python-fcl: a BVH distance query against a 1 µm
sphere at the point gives the nearest point and triangle (a point within 1 µm of the surface,
where that sphere touches it, is measured against every triangle instead; within 1e-12 m it
is on the surface). Inside or outside is the sign of the offset from the nearest point along
the angle-weighted pseudo-normal of the nearest face, edge or vertex (Bærentzen & Aanæs
2005): exact for a closed, consistently counter-clockwise (outward) mesh, at no cost beyond
the BVH query. A mesh's normal is the normal of its nearest triangle. A :class:`Mesh` reuses
one FCL query object: use it from one thread at a time.

Each shape also gives what a broad phase needs (``bound_center``, ``bound_half``,
``bound_inflate``: a box in the shape's frame that, grown by a ball of radius
``bound_inflate``, contains the shape; ``radius_m``: the largest distance of a point of the
shape from the frame origin) and its FCL geometry for shape–shape distances
(:meth:`Shape.collision_geometry`).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import Any, ClassVar

import fcl
import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray

from shared.errors import SceneError
from shared.wire.messages import Geometry, Primitive, TriangleMesh

Vec3 = tuple[float, float, float]
#: what the queries take: a tuple, list or 1-D numpy array of three floats
Point = Sequence[float] | NDArray[Any]
#: (signed distance, nearest surface point, outward unit normal)
Surface = tuple[float, Vec3, Vec3]

#: Radius of the point-sized FCL query sphere for meshes (never 0: FCL hangs on a 0 radius).
QUERY_RADIUS_M = 1e-6
#: A point this near a mesh's triangles is on its surface (rounding decides nothing there).
ON_MESH_M = 1e-12
_ZERO: Vec3 = (0.0, 0.0, 0.0)
_UP: Vec3 = (0.0, 0.0, 1.0)


def _positive(value: float | None, what: str) -> float:
    v = float("nan") if value is None else float(value)
    if not (v > 0.0 and math.isfinite(v)):
        raise SceneError(f"{what} must be a finite number > 0, got {value!r}")
    return v


class Shape(ABC):
    """A closed solid in its own frame (see the module docstring for the queries)."""

    __slots__ = ("bound_center", "bound_half", "bound_inflate", "radius_m")

    kind: ClassVar[str]
    #: whether :meth:`ray` is answered (box, sphere, plane)
    exact_ray: ClassVar[bool] = False
    #: False for the plane: no finite bound, no place in a broad phase
    bounded: ClassVar[bool] = True

    bound_center: Vec3
    bound_half: Vec3
    bound_inflate: float
    radius_m: float

    @abstractmethod
    def contains(self, p: Point) -> bool:
        """Whether ``p`` lies in the closed solid."""

    @abstractmethod
    def surface(self, p: Point) -> Surface:
        """(signed distance, nearest surface point, outward unit normal there)."""

    def closest(self, p: Point) -> tuple[float, Vec3]:
        """(distance, closest point of the solid); on or inside: (0, ``p``)."""
        sd, point, _ = self.surface(p)
        if sd <= 0.0:
            return 0.0, (float(p[0]), float(p[1]), float(p[2]))
        return sd, point

    def push_out(self, p: Point) -> tuple[Vec3, Vec3] | None:
        """Strictly inside: (nearest surface point, outward normal); otherwise None."""
        sd, c, n = self.surface(p)
        return (c, n) if sd < 0.0 else None

    @abstractmethod
    def collision_geometry(self) -> fcl.CollisionGeometry:
        """The shape as python-fcl geometry (a new object for a primitive; a mesh's BVH)."""

    def normal(self, p: Point) -> Vec3:
        """The outward unit normal of the surface part nearest to ``p``."""
        return self.surface(p)[2]

    def signed_distance(self, p: Point) -> float:
        """Distance to the surface, negative inside."""
        return self.surface(p)[0]

    def ray(self, a: Point, b: Point) -> tuple[float, Vec3] | None:
        """First entry of the segment a → b into the solid: (fraction in [0, 1], outward
        normal), or None (no hit, or ``a`` already inside). Only where ``exact_ray``."""
        raise NotImplementedError(f"no exact ray test for a {self.kind}")

    def bound_aabb(self) -> tuple[Vec3, Vec3]:
        """(centre, half extents) of a box in the shape's frame that contains it."""
        h, r = self.bound_half, self.bound_inflate
        return self.bound_center, (h[0] + r, h[1] + r, h[2] + r)


# ----------------------------------------------------------------------------- primitives


class _Faceted(Shape):
    """A shape whose surface inside is the face of least penetration (:meth:`_face`) and,
    outside, the closest point (:meth:`closest`) with the gradient direction."""

    __slots__ = ()

    @abstractmethod
    def _face(self, x: float, y: float, z: float) -> Surface:
        """The surface part nearest to a point on or inside the shape."""

    def surface(self, p: Point) -> Surface:
        x, y, z = float(p[0]), float(p[1]), float(p[2])
        d, (cx, cy, cz) = self.closest((x, y, z))
        if d == 0.0:
            return self._face(x, y, z)
        return d, (cx, cy, cz), ((x - cx) / d, (y - cy) / d, (z - cz) / d)


class Box(_Faceted):
    """A box centred on the origin, with half extents ``half_extents_m`` along x, y, z."""

    __slots__ = ("half_extents", "hx", "hy", "hz")
    kind = "box"
    exact_ray = True

    def __init__(self, half_extents_m: Point) -> None:
        if len(half_extents_m) != 3:
            raise SceneError(f"a box needs three half extents, got {tuple(half_extents_m)!r}")
        self.hx, self.hy, self.hz = (_positive(h, "box half extent") for h in half_extents_m)
        self.half_extents: Vec3 = (self.hx, self.hy, self.hz)
        self.bound_center, self.bound_half, self.bound_inflate = _ZERO, self.half_extents, 0.0
        self.radius_m = math.sqrt(self.hx * self.hx + self.hy * self.hy + self.hz * self.hz)

    def __repr__(self) -> str:
        return f"Box({self.half_extents!r})"

    def contains(self, p: Point) -> bool:
        x, y, z = float(p[0]), float(p[1]), float(p[2])
        return abs(x) <= self.hx and abs(y) <= self.hy and abs(z) <= self.hz

    def closest(self, p: Point) -> tuple[float, Vec3]:
        x, y, z = float(p[0]), float(p[1]), float(p[2])
        hx, hy, hz = self.hx, self.hy, self.hz
        cx = -hx if x < -hx else hx if x > hx else x
        cy = -hy if y < -hy else hy if y > hy else y
        cz = -hz if z < -hz else hz if z > hz else z
        dx, dy, dz = x - cx, y - cy, z - cz
        if dx == 0.0 and dy == 0.0 and dz == 0.0:
            return 0.0, (x, y, z)
        return math.sqrt(dx * dx + dy * dy + dz * dz), (cx, cy, cz)

    def _face(self, x: float, y: float, z: float) -> Surface:
        """The face of least penetration h − |p| (z, then x, then y on a tie)."""
        hx, hy, hz = self.hx, self.hy, self.hz
        dx, dy, dz = hx - abs(x), hy - abs(y), hz - abs(z)
        if dz <= dx and dz <= dy:
            s = 1.0 if z >= 0.0 else -1.0
            return -dz, (x, y, s * hz), (0.0, 0.0, s)
        if dx <= dy:
            s = 1.0 if x >= 0.0 else -1.0
            return -dx, (s * hx, y, z), (s, 0.0, 0.0)
        s = 1.0 if y >= 0.0 else -1.0
        return -dy, (x, s * hy, z), (0.0, s, 0.0)

    def push_out(self, p: Point) -> tuple[Vec3, Vec3] | None:
        x, y, z = p
        if abs(x) >= self.hx or abs(y) >= self.hy or abs(z) >= self.hz:
            return None
        _, c, n = self._face(x, y, z)
        return c, n

    def ray(self, a: Point, b: Point) -> tuple[float, Vec3] | None:
        dx, dy, dz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
        t0, t1 = 0.0, 1.0
        axis, sign = -1, 0.0
        for i, (o, d, h) in enumerate(zip(a, (dx, dy, dz), self.half_extents, strict=True)):
            if abs(d) < 1e-15:
                if o < -h or o > h:
                    return None
                continue
            ta, tb = (-h - o) / d, (h - o) / d
            s = -1.0
            if ta > tb:
                ta, tb, s = tb, ta, 1.0
            if ta > t0:
                t0, axis, sign = ta, i, s
            t1 = min(t1, tb)
            if t0 > t1:
                return None
        if axis < 0:
            return None  # starts inside
        n = [0.0, 0.0, 0.0]
        n[axis] = sign
        return t0, (n[0], n[1], n[2])

    def collision_geometry(self) -> fcl.CollisionGeometry:
        return fcl.Box(2.0 * self.hx, 2.0 * self.hy, 2.0 * self.hz)


class Sphere(Shape):
    """A ball of radius ``radius_m`` about the origin."""

    __slots__ = ("r",)
    kind = "sphere"
    exact_ray = True

    def __init__(self, radius_m: float) -> None:
        self.r = _positive(radius_m, "sphere radius")
        self.bound_center, self.bound_half, self.bound_inflate = _ZERO, _ZERO, self.r
        self.radius_m = self.r

    def __repr__(self) -> str:
        return f"Sphere({self.r!r})"

    def contains(self, p: Point) -> bool:
        x, y, z = float(p[0]), float(p[1]), float(p[2])
        return math.sqrt(x * x + y * y + z * z) <= self.r

    def surface(self, p: Point) -> Surface:
        x, y, z = float(p[0]), float(p[1]), float(p[2])
        r = self.r
        d = math.sqrt(x * x + y * y + z * z)
        n = _UP if d < 1e-12 else (x / d, y / d, z / d)
        return d - r, (n[0] * r, n[1] * r, n[2] * r), n

    def ray(self, a: Point, b: Point) -> tuple[float, Vec3] | None:
        dx, dy, dz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
        r = self.r
        qa = dx * dx + dy * dy + dz * dz
        if qa < 1e-30:
            return None
        qb = 2.0 * (a[0] * dx + a[1] * dy + a[2] * dz)
        qc = a[0] * a[0] + a[1] * a[1] + a[2] * a[2] - r * r
        if qc < 0.0:
            return None  # starts inside
        disc = qb * qb - 4.0 * qa * qc
        if disc < 0.0:
            return None
        t = (-qb - math.sqrt(disc)) / (2.0 * qa)
        if not 0.0 <= t <= 1.0:
            return None
        x, y, z = a[0] + t * dx, a[1] + t * dy, a[2] + t * dz
        return t, (x / r, y / r, z / r)

    def collision_geometry(self) -> fcl.CollisionGeometry:
        return fcl.Sphere(self.r)


class Cylinder(_Faceted):
    """A cylinder of radius ``radius_m`` along z, ``length_m`` long, centred on the origin."""

    __slots__ = ("hl", "length_m", "r")
    kind = "cylinder"

    def __init__(self, radius_m: float, length_m: float) -> None:
        self.r = _positive(radius_m, "cylinder radius")
        self.length_m = _positive(length_m, "cylinder length")
        self.hl = self.length_m / 2.0
        self.bound_center, self.bound_half = _ZERO, (self.r, self.r, self.hl)
        self.bound_inflate = 0.0
        self.radius_m = math.hypot(self.r, self.hl)

    def __repr__(self) -> str:
        return f"Cylinder({self.r!r}, {self.length_m!r})"

    def contains(self, p: Point) -> bool:
        x, y, z = float(p[0]), float(p[1]), float(p[2])
        return math.hypot(x, y) <= self.r and abs(z) <= self.hl

    def closest(self, p: Point) -> tuple[float, Vec3]:
        x, y, z = float(p[0]), float(p[1]), float(p[2])
        r, hl = self.r, self.hl
        rho = math.hypot(x, y)
        if rho <= r and abs(z) <= hl:
            return 0.0, (x, y, z)
        scale = min(1.0, r / rho) if rho > 0.0 else 1.0
        cx, cy, cz = x * scale, y * scale, min(max(z, -hl), hl)
        dx, dy, dz = x - cx, y - cy, z - cz
        return math.sqrt(dx * dx + dy * dy + dz * dz), (cx, cy, cz)

    def _face(self, x: float, y: float, z: float) -> Surface:
        """The cap or side of least penetration (the cap on a tie)."""
        r, h2 = self.r, self.hl
        rho = math.hypot(x, y)
        dr, dz = r - rho, h2 - abs(z)
        if dz <= dr:
            s = 1.0 if z >= 0.0 else -1.0
            return -dz, (x, y, s * h2), (0.0, 0.0, s)
        n = (1.0, 0.0, 0.0) if rho < 1e-12 else (x / rho, y / rho, 0.0)
        return -dr, (n[0] * r, n[1] * r, z), n

    def push_out(self, p: Point) -> tuple[Vec3, Vec3] | None:
        x, y, z = p
        if math.hypot(x, y) >= self.r or abs(z) >= self.hl:
            return None
        _, c, n = self._face(x, y, z)
        return c, n

    def collision_geometry(self) -> fcl.CollisionGeometry:
        return fcl.Cylinder(self.r, self.length_m)


class Capsule(Shape):
    """The segment z ∈ [−``length_m``/2, ``length_m``/2] of the z axis swept by a ball of
    radius ``radius_m`` (``length_m`` between the cap centres, as in PyBullet and FCL)."""

    __slots__ = ("hl", "length_m", "r")
    kind = "capsule"

    def __init__(self, radius_m: float, length_m: float) -> None:
        self.r = _positive(radius_m, "capsule radius")
        length = float(length_m)
        if not (length >= 0.0 and math.isfinite(length)):
            raise SceneError(f"capsule length must be a finite number >= 0, got {length_m!r}")
        self.length_m = length
        self.hl = length / 2.0
        self.bound_center, self.bound_half = _ZERO, (0.0, 0.0, self.hl)
        self.bound_inflate = self.r
        self.radius_m = self.hl + self.r

    def __repr__(self) -> str:
        return f"Capsule({self.r!r}, {self.length_m!r})"

    def contains(self, p: Point) -> bool:
        x, y, z = float(p[0]), float(p[1]), float(p[2])
        hl = self.hl
        dz = z - (-hl if z < -hl else hl if z > hl else z)
        return math.sqrt(x * x + y * y + dz * dz) <= self.r

    def surface(self, p: Point) -> Surface:
        x, y, z = float(p[0]), float(p[1]), float(p[2])
        r, h2 = self.r, self.hl
        cz = max(-h2, min(h2, z))
        d = math.sqrt(x * x + y * y + (z - cz) ** 2)
        n = _capsule_axis_normal(z, h2) if d < 1e-12 else (x / d, y / d, (z - cz) / d)
        return d - r, (n[0] * r, n[1] * r, cz + n[2] * r), n

    def collision_geometry(self) -> fcl.CollisionGeometry:
        return fcl.Capsule(self.r, self.length_m)


def _capsule_axis_normal(z: float, half_length: float) -> Vec3:
    """The normal chosen for a point on a capsule's axis segment: ±z at or beyond its ends,
    +x along it (every radial direction is as near; the caps are farther)."""
    if z >= half_length:
        return _UP
    if z <= -half_length:
        return (0.0, 0.0, -1.0)
    return (1.0, 0.0, 0.0)


class Plane(Shape):
    """The half space z ≤ 0 (surface z = 0, outward normal +z)."""

    __slots__ = ()
    kind = "plane"
    exact_ray = True
    bounded = False

    def __init__(self) -> None:
        inf = math.inf
        self.bound_center, self.bound_half, self.bound_inflate = _ZERO, (inf, inf, 0.0), 0.0
        self.radius_m = inf

    def __repr__(self) -> str:
        return "Plane()"

    def contains(self, p: Point) -> bool:
        return float(p[2]) <= 0.0

    def surface(self, p: Point) -> Surface:
        x, y, z = float(p[0]), float(p[1]), float(p[2])
        return z, (x, y, 0.0), _UP

    def ray(self, a: Point, b: Point) -> tuple[float, Vec3] | None:
        if a[2] < 0.0 or b[2] >= 0.0:
            return None
        return a[2] / (a[2] - b[2]), _UP

    def collision_geometry(self) -> fcl.CollisionGeometry:
        return fcl.Plane(np.array([0.0, 0.0, 1.0]), 0.0)


# ----------------------------------------------------------------------------- meshes


class Mesh(Shape):
    """A closed triangle mesh (vertices in metres, counter-clockwise seen from outside),
    measured with python-fcl (module docstring)."""

    __slots__ = (
        "_edge_normals",
        "_face_normals",
        "_obj",
        "_probe",
        "_request",
        "_tris",
        "_vertex_normals",
        "bvh",
        "face_normals",
        "faces",
        "triangles",
        "vertices",
    )
    kind = "mesh"

    def __init__(self, vertices_m: ArrayLike, faces: ArrayLike) -> None:
        verts = np.asarray(vertices_m, dtype=float).reshape(-1, 3)
        tris = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        if len(verts) == 0 or len(tris) == 0:
            raise SceneError(
                f"a mesh needs vertices and triangles, got {len(verts)} and {len(tris)}"
            )
        if int(tris.min()) < 0 or int(tris.max()) >= len(verts):
            raise SceneError(
                f"mesh indices must lie in [0, {len(verts)}), got "
                f"[{int(tris.min())}, {int(tris.max())}]"
            )
        if not np.all(np.isfinite(verts)):
            raise SceneError("mesh vertices must be finite")
        self.vertices, self.faces = verts, tris
        self.bvh = fcl.BVHModel()
        self.bvh.beginModel(len(verts), len(tris))
        self.bvh.addSubModel(verts, tris)
        self.bvh.endModel()
        # the mesh at the identity: queries are made in its own frame
        self._obj = fcl.CollisionObject(self.bvh, fcl.Transform())
        self._probe = fcl.CollisionObject(fcl.Sphere(QUERY_RADIUS_M), fcl.Transform())
        self._request = fcl.DistanceRequest(enable_nearest_points=True)
        self.triangles = verts[tris]
        a, b, c = self.triangles[:, 0], self.triangles[:, 1], self.triangles[:, 2]
        normals = np.cross(b - a, c - a)
        norms = np.linalg.norm(normals, axis=1, keepdims=True)
        self.face_normals = np.divide(normals, norms, out=np.zeros_like(normals), where=norms > 0)
        self._vertex_normals, self._edge_normals = _pseudo_normals(
            verts, tris, self.triangles, self.face_normals
        )
        self._tris = self.triangles.tolist()
        self._face_normals = [tuple(n) for n in self.face_normals.tolist()]
        lo, hi = verts.min(axis=0), verts.max(axis=0)
        c0, h0 = (hi + lo) / 2.0, (hi - lo) / 2.0
        self.bound_center = (float(c0[0]), float(c0[1]), float(c0[2]))
        self.bound_half = (float(h0[0]), float(h0[1]), float(h0[2]))
        self.bound_inflate = 0.0
        self.radius_m = float(np.max(np.linalg.norm(verts, axis=1)))

    def __repr__(self) -> str:
        return f"Mesh({len(self.vertices)} vertices, {len(self.faces)} triangles)"

    def nearest(self, p: Point) -> tuple[float, Vec3, int]:
        """(distance, nearest surface point, its triangle) of the point ``p``."""
        x, y, z = float(p[0]), float(p[1]), float(p[2])
        self._probe.setTranslation(np.array((x, y, z)))
        result = fcl.DistanceResult()
        dist = float(fcl.distance(self._obj, self._probe, self._request, result))
        k = int(result.b1)
        if dist > 1e-9 and 0 <= k < len(self._tris):
            c = result.nearest_points[0]
            cx, cy, cz = float(c[0]), float(c[1]), float(c[2])
            dx, dy, dz = x - cx, y - cy, z - cz
            d = math.sqrt(dx * dx + dy * dy + dz * dz)
            # FCL's answer when the query sphere touches the surface is not to be trusted
            # (uninitialised nearest points): it must agree with its own nearest point
            if abs(d - QUERY_RADIUS_M - dist) <= 1e-9 + 1e-7 * dist:
                return d, (cx, cy, cz), k
        near = trimesh.triangles.closest_point(
            self.triangles, np.broadcast_to(np.array((x, y, z)), (len(self._tris), 3))
        )
        d2 = ((near - (x, y, z)) ** 2).sum(axis=1)
        k = int(np.argmin(d2))
        cx, cy, cz = (float(v) for v in near[k])
        dx, dy, dz = x - cx, y - cy, z - cz
        return math.sqrt(dx * dx + dy * dy + dz * dz), (cx, cy, cz), k

    def _outside(self, p: Vec3, c: Vec3, k: int) -> bool:
        """Whether ``p`` is outside, from its nearest point ``c`` on triangle ``k``: the sign
        along the pseudo-normal of the face, edge or vertex ``c`` lies on."""
        (ax, ay, az), (bx, by, bz), (qx, qy, qz) = self._tris[k]
        # barycentric coordinates of c (Ericson, Real-Time Collision Detection 3.4)
        e0 = (bx - ax, by - ay, bz - az)
        e1 = (qx - ax, qy - ay, qz - az)
        e2 = (c[0] - ax, c[1] - ay, c[2] - az)
        d00 = e0[0] * e0[0] + e0[1] * e0[1] + e0[2] * e0[2]
        d01 = e0[0] * e1[0] + e0[1] * e1[1] + e0[2] * e1[2]
        d11 = e1[0] * e1[0] + e1[1] * e1[1] + e1[2] * e1[2]
        d20 = e2[0] * e0[0] + e2[1] * e0[1] + e2[2] * e0[2]
        d21 = e2[0] * e1[0] + e2[1] * e1[1] + e2[2] * e1[2]
        den = d00 * d11 - d01 * d01
        if den > 0.0:
            v = (d11 * d20 - d01 * d21) / den
            w = (d00 * d21 - d01 * d20) / den
            bary = (1.0 - v - w, v, w)
        else:  # a degenerate triangle: its face normal is zero, take its vertex
            bary = (1.0, 0.0, 0.0)
        tol = 1e-9
        small = [i for i in range(3) if bary[i] < tol]
        if len(small) >= 2:  # at a vertex: the one whose weight is not small
            i = next(i for i in range(3) if i not in small)
            n = self._vertex_normals[int(self.faces[k, i])]
        elif len(small) == 1:  # on the edge opposite the small weight
            n = self._edge_normals[k][(small[0] + 1) % 3]
        else:
            n = self._face_normals[k]
        return (p[0] - c[0]) * n[0] + (p[1] - c[1]) * n[1] + (p[2] - c[2]) * n[2] > 0.0

    def contains(self, p: Point) -> bool:
        x, y, z = float(p[0]), float(p[1]), float(p[2])
        d, c, k = self.nearest((x, y, z))
        return d <= ON_MESH_M or not self._outside((x, y, z), c, k)

    def surface(self, p: Point) -> Surface:
        x, y, z = float(p[0]), float(p[1]), float(p[2])
        d, c, k = self.nearest((x, y, z))
        n = self._face_normals[k]
        if d <= ON_MESH_M:
            return 0.0, c, n
        return (d if self._outside((x, y, z), c, k) else -d), c, n

    def collision_geometry(self) -> fcl.CollisionGeometry:
        return self.bvh


def _pseudo_normals(
    verts: NDArray[np.float64],
    faces: NDArray[np.int64],
    triangles: NDArray[np.float64],
    face_normals: NDArray[np.float64],
) -> tuple[list[tuple[float, ...]], list[list[tuple[float, ...]]]]:
    """Angle-weighted vertex normals and, per triangle, the normals of its three edges
    (edge j from corner j to corner j + 1: the sum of the normals of the faces sharing it)."""
    vertex = np.zeros_like(verts)
    for j in range(3):
        u = triangles[:, (j + 1) % 3] - triangles[:, j]
        w = triangles[:, (j + 2) % 3] - triangles[:, j]
        nu = np.linalg.norm(u, axis=1)
        nw = np.linalg.norm(w, axis=1)
        ok = (nu > 0) & (nw > 0)
        cos = np.ones(len(faces))
        cos[ok] = (u[ok] * w[ok]).sum(axis=1) / (nu[ok] * nw[ok])
        angle = np.arccos(np.clip(cos, -1.0, 1.0))
        np.add.at(vertex, faces[:, j], angle[:, None] * face_normals)
    pairs = np.sort(np.stack([faces, np.roll(faces, -1, axis=1)], axis=2).reshape(-1, 2), axis=1)
    _, inverse = np.unique(pairs, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    sums = np.zeros((int(inverse.max()) + 1, 3))
    np.add.at(sums, inverse, np.repeat(face_normals, 3, axis=0))
    edges = sums[inverse].reshape(-1, 3, 3)
    return [tuple(n) for n in vertex.tolist()], [[tuple(e) for e in t] for t in edges.tolist()]


# ----------------------------------------------------------------------------- the wire


def from_wire(geometry: Geometry) -> Shape:
    """The shape of a wire geometry (:class:`~shared.wire.messages.Primitive` or
    :class:`~shared.wire.messages.TriangleMesh`). Raises SceneError when it cannot be built
    (a missing or non-positive size, an empty mesh)."""
    if isinstance(geometry, TriangleMesh):
        return Mesh(geometry.vertices_array().astype(float), geometry.indices_array())
    g: Primitive = geometry
    if g.shape == "box":
        if g.half_extents_m is None:
            raise SceneError("a box geometry without half_extents_m")
        return Box(g.half_extents_m)
    if g.shape == "sphere":
        return Sphere(_positive(g.radius_m, "sphere radius_m"))
    if g.shape == "cylinder":
        return Cylinder(
            _positive(g.radius_m, "cylinder radius_m"), _positive(g.height_m, "cylinder height_m")
        )
    if g.shape == "capsule":
        return Capsule(
            _positive(g.radius_m, "capsule radius_m"), _positive(g.height_m, "capsule height_m")
        )
    if g.shape == "plane":
        return Plane()
    raise SceneError(f"unknown geometry shape {g.shape!r}")
