"""The demonstration-mismatch algorithm of spec 02: where the robot must go so that it does,
on the *real* objects, what the operator felt on the *twin* objects.

Pure: object poses in, robot target out; nothing here reads a clock or the network.

For every object i present in both domains (twin pose (p̂_i, R̂_i) from the operator sample,
real pose (p_i, R_i) from the observer) and the operator end-effector p̂_e::

    ô_i = closest point of the twin object to p̂_e         (python-fcl, nearest points)
    o_i = R_i R̂_iᵀ (ô_i − p̂_i) + p_i                       (same material point, real object)
    ξ_i = ‖p̂_e − ô_i‖ / ‖ô_i − o_i‖
    f(ξ) = 3 s² − 2 s³ with s = 2ξ/3 for ξ ≤ 3/2, else 1    (continuous, C¹, max slope 1)
    w_i = ‖p̂_e − ô_i‖⁻¹ / Σ_j ‖p̂_e − ô_j‖⁻¹
    p_e = p̂_e + Σ_i w_i (1 − f(ξ_i)) (o_i − ô_i)

Edge cases (no NaN, no jumps):

- zero mismatch (‖ô_i − o_i‖ = 0): the object's term is zero (its weight still counts, as the
  formula says: standing on an object that has not moved keeps the robot where the operator is);
- spheres are answered in closed form (FCL's sphere–sphere distance does not return for
  coincident centres); every other shape goes to FCL;
- end-effector on or inside a surface (FCL signed distance ≤ 0, or for a triangle mesh the point
  is behind the nearest face): the closest point of a *solid* to a point inside it is the point
  itself, so ô_i = p̂_e and the distance is 0. Objects at distance 0 share all the weight
  equally (one object: all of it) and get the full shift, which makes p_e equal the
  relative-pose mapping of that object. Approaching from outside, ô_i → p̂_e continuously;
- objects that exist in only one domain (or whose geometry is unknown) have no corresponding
  material point: they are left out of the sum and of the weights, and counted in
  :attr:`MismatchResult.skipped`;
- closest points: primitives (box, sphere, cylinder, capsule) in closed form (exact);
  triangle meshes with python-fcl (BVH distance with nearest points against a 1 µm query
  sphere — never a zero-radius sphere, on which ``fcl.distance`` hangs);
- many objects: a broad phase (world AABBs in numpy, vectorised) bounds every object's distance
  from below and its mismatch from above (‖o − ô‖ ≤ 2 sin(θ/2)·r + ‖p − p̂‖, θ the rotation
  between the twin and real poses, r the shape's radius about its origin). An object with
  ``lower_bound ≥ 3/2 · mismatch_bound`` has f = 1 and shifts nothing, so it needs no nearest
  points. Its distance still enters the weight normalisation: ``weights="exact"`` (default)
  asks FCL for it, ``weights="broad_phase"`` uses the AABB lower bound instead (an
  approximation that only changes how much the far objects dilute the near ones, for scenes
  with thousands of objects).

The orientation extension (``orientation=True``): the end-effector orientation is rotated by the
same weighted blend of the per-object rotations R_i R̂_iᵀ (in rotation-vector form), so at
contact it is the relative-pose mapping's orientation too, and far away the operator's own.

Switch it off (``enabled=False``) and the target is simply the operator's pose.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import fcl
import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field
from scipy.spatial.transform import Rotation

from shared import quat as qt
from shared.config import Frozen

Vec = NDArray[np.float64]

#: The blend threshold: f reaches 1 (fully absolute) at ξ = 3/2 (spec 02, continuous form).
XI_THRESHOLD = 1.5
#: Distances at or below this count as contact (m).
CONTACT_EPS_M = 1e-9
#: Radius of the point-sized FCL query sphere for meshes (never 0: FCL hangs on a 0 radius).
QUERY_RADIUS_M = 1e-6


def _primitive_closest(kind: str, dims: Vec, q: Vec) -> tuple[bool, Vec]:
    """Closed-form closest point of a primitive (in its own frame) to the local point ``q``:
    (inside or on it, closest surface point). Exact, unlike FCL's GJK on a point-sized sphere
    (≈1 µm) — and FCL's capsule/point query was seen to hang."""
    if kind == "box":
        near = np.clip(q, -dims, dims)
        return bool(np.all(np.abs(q) <= dims)), near
    if kind == "sphere":
        r = float(dims[0])
        n = float(np.linalg.norm(q))
        if n <= r:
            return True, q.copy()
        return False, q * (r / n)
    r, hl = float(dims[0]), float(dims[1])
    if kind == "capsule":
        axis_pt = np.array([0.0, 0.0, min(max(float(q[2]), -hl), hl)])
        d = q - axis_pt
        n = float(np.linalg.norm(d))
        if n <= r:
            return True, q.copy()
        return False, axis_pt + d * (r / n)
    # cylinder along z
    rho = float(np.hypot(q[0], q[1]))
    z = float(q[2])
    if rho <= r and abs(z) <= hl:
        return True, q.copy()
    scale = min(1.0, r / rho) if rho > 0.0 else 1.0
    return False, np.array([q[0] * scale, q[1] * scale, min(max(z, -hl), hl)])


class MismatchConfig(Frozen):
    """The imitation controller's mismatch correction."""

    enabled: bool = Field(default=True, description="off: the robot follows p̂_e directly")
    orientation: bool = Field(
        default=False, description="also rotate the end-effector by the weighted R_i R̂_iᵀ"
    )
    weights: Literal["exact", "broad_phase"] = Field(
        default="exact",
        description="distance of far objects in the weight sum: exact FCL, or the AABB bound",
    )


def blend(xi: float) -> float:
    """f(ξ) = 3(2ξ/3)² − 2(2ξ/3)³ for 0 ≤ ξ ≤ 3/2, else 1 (negative ξ is clamped to 0)."""
    if not xi < XI_THRESHOLD:  # also catches +inf
        return 1.0
    if xi <= 0.0:
        return 0.0
    s = xi / XI_THRESHOLD
    return s * s * (3.0 - 2.0 * s)


def blend_slope(xi: float) -> float:
    """f'(ξ) = 4s(1 − s) with s = 2ξ/3 on [0, 3/2], else 0; its maximum is 1 at ξ = 3/4."""
    if not 0.0 < xi < XI_THRESHOLD:
        return 0.0
    s = xi / XI_THRESHOLD
    return 4.0 * s * (1.0 - s)


@dataclass(frozen=True, slots=True)
class Pose:
    """A rigid pose: position (m) and orientation quaternion (x, y, z, w)."""

    position_m: tuple[float, float, float]
    orientation_xyzw: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)

    def rotation(self) -> NDArray[np.float64]:
        return qt.matrix(self.orientation_xyzw)

    @staticmethod
    def of(position: ArrayLike, quat: ArrayLike = (0.0, 0.0, 0.0, 1.0)) -> Pose:
        p = np.asarray(position, dtype=float).reshape(3)
        q = np.asarray(quat, dtype=float).reshape(4)
        return Pose(
            (float(p[0]), float(p[1]), float(p[2])),
            (float(q[0]), float(q[1]), float(q[2]), float(q[3])),
        )


@dataclass(frozen=True)
class CollisionShape:
    """An object's collision geometry in its own frame, for exact closest-point queries.

    ``half_extents_m`` is the half size of the shape's AABB about the frame origin (the frame
    origin is the AABB centre for every primitive); ``radius_m`` bounds ‖x‖ over the shape.
    ``face_normals`` (meshes only) tell inside from outside at the nearest triangle.
    """

    kind: Literal["box", "sphere", "cylinder", "capsule", "mesh"]
    dims: Vec  # box half extents; sphere (r,); cylinder / capsule (r, half length)
    half_extents_m: Vec
    center_m: Vec
    radius_m: float
    geometry: fcl.CollisionGeometry | None = None  # meshes only
    face_normals: Vec | None = None
    sphere_radius_m: float | None = None

    @staticmethod
    def box(size_m: Sequence[float]) -> CollisionShape:
        size = np.asarray(size_m, dtype=float).reshape(3)
        if not np.all(size > 0.0):
            raise ValueError(f"box size must be > 0, got {list(size)}")
        return CollisionShape(
            "box", size / 2.0, size / 2.0, np.zeros(3), float(np.linalg.norm(size) / 2.0)
        )

    @staticmethod
    def sphere(radius_m: float) -> CollisionShape:
        r = float(radius_m)
        if not r > 0.0:
            raise ValueError(f"sphere radius must be > 0, got {r}")
        return CollisionShape("sphere", np.array([r]), np.full(3, r), np.zeros(3), r)

    @staticmethod
    def cylinder(radius_m: float, length_m: float) -> CollisionShape:
        """A cylinder along its local z axis, centred on the origin."""
        r, h = float(radius_m), float(length_m)
        if not (r > 0.0 and h > 0.0):
            raise ValueError(f"cylinder radius and length must be > 0, got {r}, {h}")
        return CollisionShape(
            "cylinder",
            np.array([r, h / 2.0]),
            np.array([r, r, h / 2.0]),
            np.zeros(3),
            float(np.hypot(r, h / 2)),
        )

    @staticmethod
    def capsule(radius_m: float, length_m: float) -> CollisionShape:
        """A capsule along its local z axis: ``length_m`` between the cap centres."""
        r, h = float(radius_m), float(length_m)
        if not (r > 0.0 and h >= 0.0):
            raise ValueError(f"capsule radius must be > 0 and length >= 0, got {r}, {h}")
        return CollisionShape(
            "capsule",
            np.array([r, h / 2.0]),
            np.array([r, r, h / 2.0 + r]),
            np.zeros(3),
            h / 2.0 + r,
        )

    @staticmethod
    def mesh(vertices_m: ArrayLike, faces: ArrayLike) -> CollisionShape:
        """A triangle mesh (vertices in the object frame). Inside/outside is judged by the
        normal of the nearest triangle, so the mesh should be closed and outward-oriented."""
        verts = np.asarray(vertices_m, dtype=float).reshape(-1, 3)
        tris = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        model = fcl.BVHModel()
        model.beginModel(len(verts), len(tris))
        model.addSubModel(verts, tris)
        model.endModel()
        lo, hi = verts.min(axis=0), verts.max(axis=0)
        normals = np.cross(
            verts[tris[:, 1]] - verts[tris[:, 0]], verts[tris[:, 2]] - verts[tris[:, 0]]
        )
        norms = np.linalg.norm(normals, axis=1, keepdims=True)
        normals = np.divide(normals, norms, out=np.zeros_like(normals), where=norms > 0)
        return CollisionShape(
            "mesh",
            (hi - lo) / 2.0,
            (hi - lo) / 2.0,
            (hi + lo) / 2.0,
            float(np.max(np.linalg.norm(verts, axis=1))),
            model,
            normals,
        )


@dataclass(frozen=True, slots=True)
class ObjectTerm:
    """One object's part in the target (for diagnostics and tests)."""

    object_id: int
    distance_m: float  # ‖p̂_e − ô_i‖ (0 on or inside)
    twin_point_m: Vec  # ô_i
    real_point_m: Vec  # o_i
    xi: float  # ξ_i (inf for zero mismatch)
    f: float
    weight: float
    exact: bool  # False when the broad phase skipped the nearest-point query


@dataclass(frozen=True, slots=True)
class MismatchResult:
    """The robot target and how it was made."""

    position_m: Vec
    orientation_xyzw: Vec
    shift_m: Vec  # p_e − p̂_e
    terms: tuple[ObjectTerm, ...] = ()
    skipped: tuple[int, ...] = ()  # objects in only one domain (or without geometry)
    nearest_queries: int = 0
    enabled: bool = True
    extra: dict[str, float] = field(default_factory=dict)


def relative_pose_mapping(
    ee_position_m: ArrayLike,
    twin: Pose,
    real: Pose,
    ee_orientation_xyzw: ArrayLike | None = None,
) -> tuple[Vec, Vec]:
    """Spec 02's one-object mapping: p_e = R R̂ᵀ (p̂_e − p̂) + p (and R_e = R R̂ᵀ R̂_e).

    Returns (position, quaternion xyzw); the quaternion is the identity-rotated operator
    orientation (identity if none is given)."""
    pe = np.asarray(ee_position_m, dtype=float).reshape(3)
    rel = (
        Rotation.from_quat(real.orientation_xyzw) * Rotation.from_quat(twin.orientation_xyzw).inv()
    )
    pos = rel.apply(pe - np.asarray(twin.position_m)) + np.asarray(real.position_m)
    q_op = (
        Rotation.identity()
        if ee_orientation_xyzw is None
        else Rotation.from_quat(ee_orientation_xyzw)
    )
    return pos, (rel * q_op).as_quat()


def _aabb_lower_bounds(point: Vec, centers: Vec, rots: Vec, half: Vec) -> NDArray[np.float64]:
    """Distance from ``point`` to each world AABB of a rotated local box (vectorised)."""
    world_half = np.einsum("nij,nj->ni", np.abs(rots), half)
    gap = np.maximum(np.abs(point[None, :] - centers) - world_half, 0.0)
    return np.linalg.norm(gap, axis=1)


class MismatchMapper:
    """Computes robot targets for a set of object geometries (see module docstring).

    The geometry registry changes only when the scene changes (:meth:`set_shape`,
    :meth:`remove_shape`); :meth:`target` is a pure function of the poses passed in
    (FCL objects are reused internally, their transforms set on every call).
    """

    def __init__(
        self,
        shapes: Mapping[int, CollisionShape] | None = None,
        config: MismatchConfig | None = None,
    ) -> None:
        self.config = config or MismatchConfig()
        self._shapes: dict[int, CollisionShape] = {}
        self._objs: dict[int, fcl.CollisionObject] = {}
        # A point-sized query sphere for meshes. Never radius 0: python-fcl's distance with
        # an fcl.Sphere(0.0) never returns (found by the lead); the radius is irrelevant
        # because the distance is recomputed from the nearest point.
        self._point = fcl.CollisionObject(fcl.Sphere(QUERY_RADIUS_M), fcl.Transform())
        self._request = fcl.DistanceRequest(enable_nearest_points=True)
        for oid, shape in (shapes or {}).items():
            self.set_shape(oid, shape)

    def set_shape(self, object_id: int, shape: CollisionShape) -> None:
        self._shapes[object_id] = shape
        if shape.geometry is not None:
            self._objs[object_id] = fcl.CollisionObject(shape.geometry, fcl.Transform())
        else:
            self._objs.pop(object_id, None)

    def remove_shape(self, object_id: int) -> None:
        self._shapes.pop(object_id, None)
        self._objs.pop(object_id, None)

    @property
    def object_ids(self) -> tuple[int, ...]:
        return tuple(self._shapes)

    # ------------------------------------------------------------------ queries

    def closest_point(self, object_id: int, pose: Pose, point_m: ArrayLike) -> tuple[float, Vec]:
        """(distance, closest point) of object ``object_id`` at ``pose`` to ``point_m``.

        On or inside the solid: (0, the point itself)."""
        pt = np.asarray(point_m, dtype=float).reshape(3)
        shape = self._shapes[object_id]
        rot = pose.rotation()
        origin = np.asarray(pose.position_m, dtype=float)
        if shape.kind != "mesh":
            local = rot.T @ (pt - origin)
            inside, near_local = _primitive_closest(shape.kind, shape.dims, local)
            if inside:
                return 0.0, pt.copy()
            nearest = rot @ near_local + origin
            return float(np.linalg.norm(pt - nearest)), nearest
        return self._mesh_closest(object_id, shape, rot, origin, pt)

    def _mesh_closest(
        self, object_id: int, shape: CollisionShape, rot: Vec, origin: Vec, pt: Vec
    ) -> tuple[float, Vec]:
        obj = self._objs[object_id]
        obj.setTransform(fcl.Transform(rot, origin))
        self._point.setTranslation(pt)
        result = fcl.DistanceResult()
        dist = float(fcl.distance(obj, self._point, self._request, result))
        if not np.isfinite(dist) or dist <= CONTACT_EPS_M:
            return 0.0, pt.copy()  # touching (FCL's nearest points are undefined then)
        raw = np.asarray(result.nearest_points[0], dtype=float)
        # python-fcl reports BVH nearest points in the mesh's local frame (primitives: world);
        # take whichever reading is consistent with the reported distance
        world = rot @ raw + origin
        expect = dist + QUERY_RADIUS_M
        if abs(np.linalg.norm(pt - raw) - expect) < abs(np.linalg.norm(pt - world) - expect):
            world = raw
        if shape.face_normals is not None and 0 <= result.b1 < len(shape.face_normals):
            normal_world = rot @ shape.face_normals[result.b1]
            if float(np.dot(pt - world, normal_world)) < 0.0:
                return 0.0, pt.copy()  # behind the nearest face: inside the mesh
        return float(np.linalg.norm(pt - world)), world

    def distance(self, object_id: int, pose: Pose, point_m: ArrayLike) -> float:
        return self.closest_point(object_id, pose, point_m)[0]

    # ------------------------------------------------------------------ target

    def target(
        self,
        ee_position_m: ArrayLike,
        ee_orientation_xyzw: ArrayLike,
        twin: Mapping[int, Pose],
        real: Mapping[int, Pose],
    ) -> MismatchResult:
        """The robot target for operator pose (p̂_e, R̂_e), twin poses Ŝ and real poses S."""
        pe = np.asarray(ee_position_m, dtype=float).reshape(3)
        qe = np.asarray(ee_orientation_xyzw, dtype=float).reshape(4)
        if not self.config.enabled:
            return MismatchResult(pe.copy(), qe.copy(), np.zeros(3), enabled=False)
        ids = [i for i in twin if i in real and i in self._shapes]
        skipped = tuple(
            sorted(set(twin) ^ set(real) | {i for i in twin if i in real and i not in self._shapes})
        )
        if not ids:
            return MismatchResult(pe.copy(), qe.copy(), np.zeros(3), skipped=skipped)

        n = len(ids)
        t_pos = np.array([twin[i].position_m for i in ids], dtype=float)
        r_pos = np.array([real[i].position_m for i in ids], dtype=float)
        t_q = [twin[i].orientation_xyzw for i in ids]
        r_q = [real[i].orientation_xyzw for i in ids]
        rel_q = [qt.mul(r, qt.conj(t)) for r, t in zip(r_q, t_q, strict=True)]  # R_i R̂_iᵀ
        t_mats = np.array([qt.matrix(q) for q in t_q])
        rel_mats = np.array([qt.matrix(q) for q in rel_q])
        half = np.array([self._shapes[i].half_extents_m for i in ids])
        local_c = np.array([self._shapes[i].center_m for i in ids])
        radius = np.array([self._shapes[i].radius_m for i in ids])
        centers = t_pos + np.einsum("nij,nj->ni", t_mats, local_c)
        lower = _aabb_lower_bounds(pe, centers, t_mats, half)
        angle = np.array([qt.angle_between(r, t) for r, t in zip(r_q, t_q, strict=True)])
        mismatch_bound = 2.0 * np.sin(np.minimum(angle, np.pi) / 2.0) * radius + np.linalg.norm(
            r_pos - t_pos, axis=1
        )
        near = (lower <= CONTACT_EPS_M) | (lower < XI_THRESHOLD * mismatch_bound)

        dist = np.empty(n)
        twin_pt = np.empty((n, 3))
        exact = np.zeros(n, dtype=bool)
        queries = 0
        for k, oid in enumerate(ids):
            if near[k] or self.config.weights == "exact" or lower[k] <= CONTACT_EPS_M:
                dist[k], twin_pt[k] = self.closest_point(oid, twin[oid], pe)
                exact[k] = True
                queries += 1
            else:
                dist[k], twin_pt[k] = lower[k], pe  # no shift: f = 1 guaranteed
        real_pt = np.einsum("nij,nj->ni", rel_mats, twin_pt - t_pos) + r_pos
        delta = real_pt - twin_pt
        mismatch = np.linalg.norm(delta, axis=1)

        contact = dist <= CONTACT_EPS_M
        if contact.any():
            weights = contact / float(contact.sum())
        else:
            inv = 1.0 / dist
            weights = inv / inv.sum()

        xi = np.full(n, np.inf)
        fs = np.ones(n)
        for k in range(n):
            if exact[k] and mismatch[k] > 0.0:
                xi[k] = dist[k] / mismatch[k]
                fs[k] = blend(float(xi[k]))
        gain = weights * (1.0 - fs)  # zero for zero mismatch (f = 1) and far objects
        shift = (gain[:, None] * delta).sum(axis=0)
        position = pe + shift

        if self.config.orientation:
            rotvecs = np.array([qt.to_rotvec(q) for q in rel_q])
            rotvec = (gain[:, None] * rotvecs).sum(axis=0)
            orientation = np.array(qt.mul(qt.from_rotvec(rotvec), qe))
        else:
            orientation = qe.copy()

        terms = tuple(
            ObjectTerm(
                oid,
                float(dist[k]),
                twin_pt[k].copy(),
                real_pt[k].copy(),
                float(xi[k]),
                float(fs[k]),
                float(weights[k]),
                bool(exact[k]),
            )
            for k, oid in enumerate(ids)
        )
        return MismatchResult(position, orientation, shift, terms, skipped, queries)
