"""The demonstration-mismatch algorithm of spec 02: where the robot must go so that it does,
on the *real* objects, what the operator felt on the *twin* objects.

Pure: object poses in, robot target out; nothing here reads a clock or the network.

For every object i present in both domains (twin pose (p̂_i, R̂_i) from the operator sample,
real pose (p_i, R_i) from the observer) and the operator end-effector p̂_e::

    ô_i = closest point of the twin object to p̂_e         (shared.geometry, exact)
    o_i = R_i R̂_iᵀ (ô_i − p̂_i) + p_i                       (same material point, real object)
    ξ_i = ‖p̂_e − ô_i‖ / ‖ô_i − o_i‖
    f(ξ) = 3 s² − 2 s³ with s = 2ξ/3 for ξ ≤ 3/2, else 1    (continuous, C¹, max slope 1)
    w_i = ‖p̂_e − ô_i‖⁻¹ / Σ_j ‖p̂_e − ô_j‖⁻¹
    p_e = p̂_e + Σ_i w_i (1 − f(ξ_i)) (o_i − ô_i)

Edge cases (no NaN, no jumps):

- zero mismatch (‖ô_i − o_i‖ = 0): the object's term is zero (its weight still counts, as the
  formula says: standing on an object that has not moved keeps the robot where the operator is);
- end-effector on or inside a surface: the closest point of a *solid* to a point inside it is
  the point itself, so ô_i = p̂_e and the distance is 0. Objects at distance 0 share all the weight
  equally (one object: all of it) and get the full shift, which makes p_e equal the
  relative-pose mapping of that object. Approaching from outside, ô_i → p̂_e continuously;
- objects that exist in only one domain (or whose geometry is unknown) have no corresponding
  material point: they are left out of the sum and of the weights, and counted in
  :attr:`MismatchResult.skipped`;
- closest points are :meth:`shared.geometry.Shape.closest` in the object's frame: primitives
  (box, sphere, cylinder, capsule) in closed form, triangle meshes with python-fcl (inside or
  outside by the pseudo-normal of the nearest feature);
- many objects: a broad phase (world AABBs in numpy, vectorised) bounds every object's distance
  from below and its mismatch from above (‖o − ô‖ ≤ 2 sin(θ/2)·r + ‖p − p̂‖, θ the rotation
  between the twin and real poses, r the shape's radius about its origin). An object with
  ``lower_bound ≥ 3/2 · mismatch_bound`` has f = 1 and shifts nothing, so it needs no nearest
  points. Its distance still enters the weight normalisation: ``weights="exact"`` (default)
  measures it, ``weights="broad_phase"`` uses the AABB lower bound instead (an
  approximation that only changes how much the far objects dilute the near ones, for scenes
  with thousands of objects).

The orientation extension (``orientation=True``): the end-effector orientation is rotated by the
same weighted blend of the per-object rotations R_i R̂_iᵀ (in rotation-vector form), so at
contact it is the relative-pose mapping's orientation too, and far away the operator's own.

Switch it off (``enabled=False``) and the target is simply the operator's pose.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field

from shared import quat as qt
from shared.config import Frozen
from shared.errors import SceneError
from shared.geometry import Shape

Vec = NDArray[np.float64]
Vec3 = tuple[float, float, float]

#: The blend threshold: f reaches 1 (fully absolute) at ξ = 3/2 (spec 02, continuous form).
XI_THRESHOLD = 1.5
#: Distances at or below this count as contact (m).
CONTACT_EPS_M = 1e-9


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
    rel = qt.mul(real.orientation_xyzw, qt.conj(twin.orientation_xyzw))
    tp, rp = twin.position_m, real.position_m
    x, y, z = qt.rotate(rel, (pe[0] - tp[0], pe[1] - tp[1], pe[2] - tp[2]))
    q_op = (
        qt.IDENTITY
        if ee_orientation_xyzw is None
        else qt.normalize(np.asarray(ee_orientation_xyzw, dtype=float).reshape(4))
    )
    return np.array((x + rp[0], y + rp[1], z + rp[2])), np.array(qt.mul(rel, q_op))


def closest_point_at(shape: Shape, pose: Pose, point_m: Vec3) -> tuple[float, Vec3]:
    """(distance, closest point) of ``shape`` placed at ``pose`` to the world point
    ``point_m``; on or inside the solid: (0, the point itself)."""
    d, c = shape.closest(qt.inv_transform(pose.position_m, pose.orientation_xyzw, point_m))
    if d <= 0.0:
        return 0.0, point_m
    return d, qt.transform(pose.position_m, pose.orientation_xyzw, c)


def _aabb_lower_bounds(point: Vec, centers: Vec, rots: Vec, half: Vec) -> NDArray[np.float64]:
    """Distance from ``point`` to each world AABB of a rotated local box (vectorised)."""
    world_half = np.einsum("nij,nj->ni", np.abs(rots), half)
    gap = np.maximum(np.abs(point[None, :] - centers) - world_half, 0.0)
    return np.linalg.norm(gap, axis=1)


class MismatchMapper:
    """Computes robot targets for a set of object geometries (see module docstring).

    The geometry registry changes only when the scene changes (:meth:`set_shape`,
    :meth:`remove_shape`); :meth:`target` is a pure function of the poses passed in.
    """

    def __init__(
        self,
        shapes: Mapping[int, Shape] | None = None,
        config: MismatchConfig | None = None,
    ) -> None:
        self.config = config or MismatchConfig()
        self._shapes: dict[int, Shape] = {}
        for oid, shape in (shapes or {}).items():
            self.set_shape(oid, shape)

    def set_shape(self, object_id: int, shape: Shape) -> None:
        """Register (or replace) an object's geometry; it must be bounded (not a plane)."""
        if not shape.bounded:
            raise SceneError(f"object {object_id}: the mismatch needs a bounded shape, got {shape}")
        self._shapes[object_id] = shape

    def remove_shape(self, object_id: int) -> None:
        self._shapes.pop(object_id, None)

    @property
    def object_ids(self) -> tuple[int, ...]:
        return tuple(self._shapes)

    # ------------------------------------------------------------------ queries

    def closest_point(self, object_id: int, pose: Pose, point_m: ArrayLike) -> tuple[float, Vec]:
        """(distance, closest point) of object ``object_id`` at ``pose`` to ``point_m``.

        On or inside the solid: (0, the point itself)."""
        pt = np.asarray(point_m, dtype=float).reshape(3)
        d, c = closest_point_at(
            self._shapes[object_id], pose, (float(pt[0]), float(pt[1]), float(pt[2]))
        )
        return d, np.array(c)

    def distance(self, object_id: int, pose: Pose, point_m: ArrayLike) -> float:
        return self.closest_point(object_id, pose, point_m)[0]

    def _far(
        self, pe: Vec, ids: list[int], twin: Mapping[int, Pose], real: Mapping[int, Pose]
    ) -> dict[int, float]:
        """The broad phase (``weights="broad_phase"``): objects whose AABB lower bound is at
        least 3/2 of their mismatch bound (f = 1: they shift nothing), with that bound."""
        t_q = [twin[i].orientation_xyzw for i in ids]
        r_q = [real[i].orientation_xyzw for i in ids]
        t_pos = np.array([twin[i].position_m for i in ids], dtype=float)
        r_pos = np.array([real[i].position_m for i in ids], dtype=float)
        t_mats = np.array([qt.matrix(q) for q in t_q])
        bounds = [self._shapes[i].bound_aabb() for i in ids]
        local_c = np.array([c for c, _ in bounds], dtype=float)
        half = np.array([h for _, h in bounds], dtype=float)
        radius = np.array([self._shapes[i].radius_m for i in ids])
        centers = t_pos + np.einsum("nij,nj->ni", t_mats, local_c)
        lower = _aabb_lower_bounds(pe, centers, t_mats, half)
        angle = np.array([qt.angle_between(r, t) for r, t in zip(r_q, t_q, strict=True)])
        mismatch_bound = 2.0 * np.sin(np.minimum(angle, np.pi) / 2.0) * radius + np.linalg.norm(
            r_pos - t_pos, axis=1
        )
        far = (lower > CONTACT_EPS_M) & (lower >= XI_THRESHOLD * mismatch_bound)
        return {k: float(lower[k]) for k in np.flatnonzero(far).tolist()}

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
        shapes = self._shapes
        ids = [i for i in twin if i in real and i in shapes]
        skipped = tuple(
            sorted(set(twin) ^ set(real) | {i for i in twin if i in real and i not in shapes})
        )
        if not ids:
            return MismatchResult(pe.copy(), qe.copy(), np.zeros(3), skipped=skipped)

        far = self._far(pe, ids, twin, real) if self.config.weights == "broad_phase" else {}
        px, py, pz = float(pe[0]), float(pe[1]), float(pe[2])
        # per object: (distance, ô, o, o − ô, ‖o − ô‖, R R̂ᵀ, exact)
        rows: list[tuple[float, Vec3, Vec3, Vec3, float, qt.Quat, bool]] = []
        queries = 0
        contacts = 0
        for k, oid in enumerate(ids):
            tw, rl = twin[oid], real[oid]
            (tx, ty, tz), tq = tw.position_m, tw.orientation_xyzw
            rx, ry, rz = rl.position_m
            rel = qt.mul(rl.orientation_xyzw, qt.conj(tq))  # R_i R̂_iᵀ
            lower = far.get(k)
            if lower is None:
                dist, (ox, oy, oz) = closest_point_at(shapes[oid], tw, (px, py, pz))
                queries += 1
            else:
                dist, (ox, oy, oz) = lower, (px, py, pz)  # no shift: f = 1 guaranteed
            ax, ay, az = qt.rotate(rel, (ox - tx, oy - ty, oz - tz))
            real_pt = (ax + rx, ay + ry, az + rz)
            dx, dy, dz = real_pt[0] - ox, real_pt[1] - oy, real_pt[2] - oz
            mismatch = math.sqrt(dx * dx + dy * dy + dz * dz)
            contacts += dist <= CONTACT_EPS_M
            rows.append((dist, (ox, oy, oz), real_pt, (dx, dy, dz), mismatch, rel, lower is None))

        if contacts:
            weights = [1.0 / contacts if r[0] <= CONTACT_EPS_M else 0.0 for r in rows]
        else:
            inv = [1.0 / r[0] for r in rows]
            total = sum(inv)
            weights = [w / total for w in inv]

        sx = sy = sz = 0.0
        gains: list[float] = []
        terms: list[ObjectTerm] = []
        for oid, w, (dist, twin_pt, real_pt, delta, mismatch, _, exact) in zip(
            ids, weights, rows, strict=True
        ):
            xi, f = math.inf, 1.0
            if exact and mismatch > 0.0:
                xi = dist / mismatch
                f = blend(xi)
            gain = w * (1.0 - f)  # zero for zero mismatch (f = 1) and far objects
            gains.append(gain)
            sx += gain * delta[0]
            sy += gain * delta[1]
            sz += gain * delta[2]
            terms.append(
                ObjectTerm(oid, dist, np.array(twin_pt), np.array(real_pt), xi, f, w, exact)
            )
        position = np.array((px + sx, py + sy, pz + sz))

        if self.config.orientation:
            vx = vy = vz = 0.0
            for gain, row in zip(gains, rows, strict=True):
                if gain != 0.0:
                    a, b, c = qt.to_rotvec(row[5])
                    vx, vy, vz = vx + gain * a, vy + gain * b, vz + gain * c
            orientation = np.array(qt.mul(qt.from_rotvec((vx, vy, vz)), qe))
        else:
            orientation = qe.copy()
        return MismatchResult(
            position, orientation, np.array((sx, sy, sz)), tuple(terms), skipped, queries
        )
