"""The digital twin: a PyBullet world built only from the remote's model messages.

Each :class:`Twin` owns its own ``p.connect(p.DIRECT)`` client (several twins and the remote's
simulation coexist in one process in the drawing benchmark's sim mode) and passes
``physicsClientId`` to every call. Twin objects are kinematic: mass-0 bodies whose poses the
model updater sets (:meth:`Twin.set_pose`); the twin is never stepped, it is only queried
(ray tests, closest points) by the haptic rendering.

Versions are per object (spec 06). :meth:`Twin.apply` returns an :class:`ApplyResult`:

- ``ObjectAdded``: always applied (it is the object's complete description), unless its
  version is not newer than the twin's copy (``STALE``).
- ``GeometryUpdate`` / ``ImpedanceUpdate`` / ``ObjectRemoved``: applied when the version is
  exactly the twin's + 1; not newer → ``STALE`` (a duplicate); newer by more than one, or about
  an unknown object → ``GAP`` (an update was lost: the caller fetches a snapshot).

:meth:`Twin.load_snapshot` removes every body and rebuilds the twin from a
:class:`~shared.wire.messages.SceneSnapshot` (late join, gap recovery, remote restart).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import pybullet as p

from operator_daemon.frames import Pose, Quat, Vec3, transform_point
from shared.errors import SceneError
from shared.wire.messages import (
    Geometry,
    GeometryUpdate,
    Impedance,
    ImpedanceUpdate,
    ObjectAdded,
    ObjectRemoved,
    Primitive,
    SceneSnapshot,
    TriangleMesh,
)

ModelMessage = ObjectAdded | ObjectRemoved | GeometryUpdate | ImpedanceUpdate


class ApplyResult(Enum):
    APPLIED = "applied"
    STALE = "stale"
    GAP = "gap"


@dataclass(slots=True)
class TwinObject:
    """One object of the twin. ``position_m``/``orientation_xyzw`` are the twin pose (what the
    model updater last set); ``observed_*`` the pose the model message carried."""

    object_id: int
    version: int
    name: str
    geometry: Geometry
    impedance: Impedance
    static: bool
    motion: dict[str, Any] | None
    body_id: int
    position_m: Vec3
    orientation_xyzw: Quat
    bound_radius_m: float
    shape_id: int
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def pose(self) -> Pose:
        return (self.position_m, self.orientation_xyzw)

    @property
    def surface_offset_m(self) -> float:
        """Height of the drawing surface above the object origin along its +z (the top of a
        box, sphere or cylinder; 0 for planes and meshes)."""
        g = self.geometry
        if isinstance(g, Primitive):
            if g.shape == "box" and g.half_extents_m is not None:
                return g.half_extents_m[2]
            if g.shape == "sphere" and g.radius_m is not None:
                return g.radius_m
            if g.shape == "cylinder" and g.radius_m is not None and g.height_m is not None:
                return 0.5 * g.height_m
            if g.shape == "capsule" and g.radius_m is not None and g.height_m is not None:
                return 0.5 * g.height_m + g.radius_m
        return 0.0


def bound_radius(geometry: Geometry) -> float:
    """Radius of a sphere around the object origin that contains the geometry (inf: plane)."""
    if isinstance(geometry, TriangleMesh):
        v = geometry.vertices_array()
        return float((v.astype(float) ** 2).sum(axis=1).max() ** 0.5) if len(v) else 0.0
    g = geometry
    if g.shape == "box" and g.half_extents_m is not None:
        return math.sqrt(sum(h * h for h in g.half_extents_m))
    if g.shape == "sphere" and g.radius_m is not None:
        return g.radius_m
    if g.shape in ("cylinder", "capsule") and g.radius_m is not None and g.height_m is not None:
        extra = g.radius_m if g.shape == "capsule" else 0.0
        return math.hypot(g.radius_m, 0.5 * g.height_m + extra) + extra
    return math.inf


class Twin:
    """The operator's copy of the remote scene, in its own PyBullet DIRECT client."""

    def __init__(self) -> None:
        self.client = p.connect(p.DIRECT)
        self.objects: dict[int, TwinObject] = {}
        self.by_body: dict[int, TwinObject] = {}
        self.scene_version: int | None = None
        self.rebuilds = 0
        self.generation = 0  # +1 whenever bodies are created or removed
        self._closed = False

    # -- building ------------------------------------------------------------------------

    def _shape(self, geometry: Geometry, where: str) -> int:
        c = self.client
        if isinstance(geometry, TriangleMesh):
            verts = geometry.vertices_array().astype(float).tolist()
            idx = geometry.indices_array().reshape(-1).astype(int).tolist()
            if not verts or not idx:
                raise SceneError(f"{where}: an empty triangle mesh")
            sid = p.createCollisionShape(
                p.GEOM_MESH, vertices=verts, indices=idx, physicsClientId=c
            )
        else:
            g = geometry
            if g.shape == "box":
                sid = p.createCollisionShape(
                    p.GEOM_BOX, halfExtents=list(g.half_extents_m or ()), physicsClientId=c
                )
            elif g.shape == "sphere":
                sid = p.createCollisionShape(p.GEOM_SPHERE, radius=g.radius_m, physicsClientId=c)
            elif g.shape == "cylinder":
                sid = p.createCollisionShape(
                    p.GEOM_CYLINDER, radius=g.radius_m, height=g.height_m, physicsClientId=c
                )
            elif g.shape == "capsule":
                sid = p.createCollisionShape(
                    p.GEOM_CAPSULE, radius=g.radius_m, height=g.height_m, physicsClientId=c
                )
            else:
                sid = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=c)
        if sid < 0:
            raise SceneError(f"{where}: PyBullet could not create the collision shape")
        return int(sid)

    def _create(self, msg: ObjectAdded) -> TwinObject:
        where = f"object {msg.object_id} ({msg.name!r})"
        sid = self._shape(msg.geometry, where)
        body = p.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=sid,
            basePosition=list(msg.position_m),
            baseOrientation=list(msg.orientation_xyzw),
            physicsClientId=self.client,
        )
        self.generation += 1
        return TwinObject(
            object_id=msg.object_id,
            version=msg.version,
            name=msg.name,
            geometry=msg.geometry,
            impedance=msg.impedance,
            static=msg.static,
            motion=msg.motion,
            body_id=int(body),
            position_m=tuple(msg.position_m),  # type: ignore[arg-type]
            orientation_xyzw=tuple(msg.orientation_xyzw),  # type: ignore[arg-type]
            bound_radius_m=bound_radius(msg.geometry),
            shape_id=sid,
        )

    def _remove_body(self, obj: TwinObject) -> None:
        # PyBullet (3.2.7) never frees a collision shape once a body used it:
        # removeCollisionShape after removeBody only warns "it is used" and "Remove body
        # failed", and every create/remove of a body keeps ~1-4 kB. So the shape is left
        # alone here, and rebuilds keep the bodies whose geometry did not change.
        p.removeBody(obj.body_id, physicsClientId=self.client)
        self.by_body.pop(obj.body_id, None)
        self.generation += 1

    def _add(self, msg: ObjectAdded) -> None:
        old = self.objects.get(msg.object_id)
        if old is not None:
            self._remove_body(old)
        obj = self._create(msg)
        self.objects[obj.object_id] = obj
        self.by_body[obj.body_id] = obj

    def apply(self, msg: ModelMessage) -> ApplyResult:
        """Fold one model message into the twin (see the module doc for the version rules)."""
        obj = self.objects.get(msg.object_id)
        if isinstance(msg, ObjectAdded):
            if obj is not None and msg.version <= obj.version:
                return ApplyResult.STALE
            self._add(msg)
            return ApplyResult.APPLIED
        if obj is None:
            return ApplyResult.GAP
        if msg.version <= obj.version:
            return ApplyResult.STALE
        if msg.version != obj.version + 1:
            return ApplyResult.GAP
        if isinstance(msg, ObjectRemoved):
            self._remove_body(obj)
            del self.objects[msg.object_id]
        elif isinstance(msg, GeometryUpdate):
            pose = obj.pose
            self._remove_body(obj)
            new = self._create(
                ObjectAdded(
                    obj.object_id,
                    msg.version,
                    obj.name,
                    msg.geometry,
                    obj.impedance,
                    pose[0],
                    pose[1],
                    obj.static,
                    obj.motion,
                )
            )
            self.objects[new.object_id] = new
            self.by_body[new.body_id] = new
        else:
            obj.impedance = msg.impedance
            obj.version = msg.version
        return ApplyResult.APPLIED

    def clear(self) -> None:
        """Remove every object."""
        for obj in list(self.objects.values()):
            self._remove_body(obj)
        self.objects.clear()
        self.by_body.clear()
        self.scene_version = None

    def load_snapshot(self, snapshot: SceneSnapshot) -> None:
        """Rebuild the twin: exactly the snapshot's objects, versions and poses. An object
        whose geometry is unchanged keeps its PyBullet body (moved, its other fields
        replaced); the others are removed and created anew."""
        kept: dict[int, TwinObject] = {}
        for msg in snapshot.objects:
            old = self.objects.get(msg.object_id)
            if old is None or old.geometry != msg.geometry or msg.object_id in kept:
                continue
            old.version, old.name, old.impedance = msg.version, msg.name, msg.impedance
            old.static, old.motion = msg.static, msg.motion
            kept[msg.object_id] = old
            self.set_pose(msg.object_id, tuple(msg.position_m), tuple(msg.orientation_xyzw))  # type: ignore[arg-type]
        for oid, obj in list(self.objects.items()):
            if oid not in kept:
                self._remove_body(obj)
                del self.objects[oid]
        self.by_body = {o.body_id: o for o in kept.values()}
        for msg in snapshot.objects:
            if msg.object_id not in kept:
                self._add(msg)
        self.generation += 1
        self.scene_version = snapshot.scene_version
        self.rebuilds += 1

    # -- poses ---------------------------------------------------------------------------

    def set_pose(self, object_id: int, position_m: Vec3, orientation_xyzw: Quat) -> None:
        """Move a twin object (the model updater's output). Unknown ids are ignored."""
        obj = self.objects.get(object_id)
        if obj is None:
            return
        obj.position_m = position_m
        obj.orientation_xyzw = orientation_xyzw
        p.resetBasePositionAndOrientation(
            obj.body_id, position_m, orientation_xyzw, physicsClientId=self.client
        )

    def pose(self, object_id: int) -> Pose | None:
        obj = self.objects.get(object_id)
        return None if obj is None else obj.pose

    def find(self, name: str) -> TwinObject | None:
        """The first object called ``name`` (lowest id), or None."""
        for oid in sorted(self.objects):
            if self.objects[oid].name == name:
                return self.objects[oid]
        return None

    def surface_frame(self, object_id: int) -> Pose | None:
        """The object's drawing-surface frame: its pose shifted to z = surface offset."""
        obj = self.objects.get(object_id)
        if obj is None:
            return None
        return transform_point(obj.pose, (0.0, 0.0, obj.surface_offset_m)), obj.orientation_xyzw

    def nearest(self, point_m: Vec3, count: int) -> list[TwinObject]:
        """Up to ``count`` objects ordered by the distance from ``point_m`` to their bounding
        sphere (planes and static objects last)."""

        def key(o: TwinObject) -> float:
            if math.isinf(o.bound_radius_m):
                return math.inf
            return max(0.0, math.dist(point_m, o.position_m) - o.bound_radius_m)

        return sorted(self.objects.values(), key=key)[:count]

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            p.disconnect(physicsClientId=self.client)
