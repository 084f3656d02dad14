"""The remote world from a scene file: a table, a whiteboard on a lead screw and a tilting
platform, and any other rigid objects, each with its impedance and an optional motion law.

Pure: motion laws are functions of time (:meth:`Scene.pose_at`); nothing reads a clock.

A scene TOML (validated by :class:`SceneConfig`; :func:`load_scene` turns every problem into a
one-line :class:`~shared.errors.SceneError` naming the field and the value)::

    [[objects]]
    name = "table"
    shape = "box"                     # box | sphere | cylinder | capsule | mesh
    size_m = [0.8, 1.0, 0.04]         # box: full size; sphere/cylinder/capsule: radius_m, height_m
    position_m = [0.35, 0.0, -0.02]
    static = true
    obstacle = true                   # a collision object of the state monitor (links + tool)
    impedance = { stiffness_n_m = 5000.0, damping_n_s_m = 10.0, friction = 0.5, mass_kg = 0.0 }

    [[objects]]
    name = "whiteboard"
    shape = "box"
    size_m = [0.30, 0.20, 0.01]
    position_m = [0.35, 0.0, 0.05]
    board = true                      # the drawing surface: ink is recorded on it
    [objects.motion]
    lateral = { axis = [0, 1, 0], amplitude_m = 0.05, speed_m_s = 0.05, profile = "triangle" }
    tilt = { axis = [1, 0, 0], amplitude_deg = 5.0, period_s = 10.0, profile = "sine" }
    # or: file = "board_motion.csv"   (t_s,x_m,y_m,z_m,qx,qy,qz,qw; linear interpolation, looped)

Motion laws (lateral slide and tilt, both waves of :mod:`shared.motion`) are converted to a
:class:`shared.motion.MotionLaw` whose wire form travels in ``ObjectAdded.motion``, with
``epoch_ns`` = the remote clock instant the scene started (:meth:`Scene.start`), so the
operator predicts exactly the law the remote plays. A motion *file* cannot be expressed in that
schema: such an object is sent with ``motion = None`` (the operator cannot predict it).

Frames: an object's pose is its centre; a board's frame has x/y in the board plane and +z the
outward normal of the drawing surface, which is at z = +size_m[2]/2 (architecture notes).
Object ids are u16 assigned in file order from 1; versions are u32 starting at 1.
"""

from __future__ import annotations

import bisect
import csv
import io
import math
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import trimesh
from pydantic import Field, ValidationError, model_validator

from shared.config import Frozen, format_validation_error
from shared.errors import SceneError
from shared.files import check_position_m, read_text
from shared.motion import Lateral, MotionLaw, Tilt
from shared.wire.messages import (
    Geometry,
    Impedance,
    ImpedanceUpdate,
    ObjectAdded,
    Primitive,
    SceneSnapshot,
    TriangleMesh,
)

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Shape = Literal["box", "sphere", "cylinder", "capsule", "mesh"]

#: The default scene shipped as package data.
DEFAULT_SCENE = Path(__file__).parent / "scenes" / "whiteboard.toml"


class ImpedanceConfig(Frozen):
    stiffness_n_m: float = Field(default=2000.0, ge=0.0)
    damping_n_s_m: float = Field(default=5.0, ge=0.0)
    friction: float = Field(default=0.3, ge=0.0)
    mass_kg: float = Field(default=0.0, ge=0.0)

    def to_wire(self) -> Impedance:
        return Impedance(self.stiffness_n_m, self.damping_n_s_m, self.friction, self.mass_kg)


class LateralConfig(Frozen):
    """Lead screw: a wave along ``axis`` (world) of ``amplitude_m`` and peak speed ``speed_m_s``."""

    axis: tuple[float, float, float] = (0.0, 1.0, 0.0)
    amplitude_m: float = Field(default=0.05, ge=0.0, le=1.0)
    speed_m_s: float = Field(default=0.05, gt=0.0, le=1.0)
    profile: Literal["triangle", "sine"] = "triangle"
    phase_s: float = 0.0


class TiltConfig(Frozen):
    """Tilting platform: a rotation about ``axis`` (world, through the object's centre)."""

    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    amplitude_deg: float = Field(default=5.0, ge=-45.0, le=45.0)
    period_s: float = Field(default=10.0, gt=0.0)
    profile: Literal["triangle", "sine"] = "sine"
    phase_s: float = 0.0


class MotionConfig(Frozen):
    lateral: LateralConfig | None = None
    tilt: TiltConfig | None = None
    file: Path | None = Field(
        default=None, description="CSV t_s,x_m,y_m,z_m,qx,qy,qz,qw (absolute poses, looped)"
    )

    @model_validator(mode="after")
    def _one_kind(self) -> MotionConfig:
        if self.file is not None and (self.lateral is not None or self.tilt is not None):
            raise ValueError("give either a motion file or lateral/tilt laws, not both")
        for law, name in ((self.lateral, "lateral"), (self.tilt, "tilt")):
            if law is not None and math.hypot(*law.axis) < 1e-9:
                raise ValueError(f"{name}.axis = {list(law.axis)}: must be non-zero")
        return self


class ObjectConfig(Frozen):
    name: str = Field(min_length=1, max_length=256)
    shape: Shape = "box"
    size_m: tuple[float, float, float] | None = Field(default=None, description="box full size")
    radius_m: float | None = Field(default=None, gt=0.0)
    height_m: float | None = Field(default=None, gt=0.0)
    mesh_file: Path | None = None
    mesh_scale: float = Field(default=1.0, gt=0.0)
    position_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    orientation_xyzw: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    impedance: ImpedanceConfig = ImpedanceConfig()
    static: bool = False
    obstacle: bool = Field(default=False, description="a state-monitor collision object")
    board: bool = Field(default=False, description="the drawing surface (ink is recorded on it)")
    motion: MotionConfig | None = None

    @model_validator(mode="after")
    def _check_shape(self) -> ObjectConfig:
        s = self.shape
        if s == "box" and (self.size_m is None or min(self.size_m) <= 0.0):
            raise ValueError(f"a box needs size_m = three sizes > 0, got {self.size_m}")
        if s == "sphere" and self.radius_m is None:
            raise ValueError("a sphere needs radius_m")
        if s in ("cylinder", "capsule") and (self.radius_m is None or self.height_m is None):
            raise ValueError(f"a {s} needs radius_m and height_m")
        if s == "mesh" and self.mesh_file is None:
            raise ValueError("a mesh needs mesh_file")
        if s != "box" and self.size_m is not None:
            raise ValueError(f"size_m is for boxes only (shape = {s!r})")
        if self.board and s != "box":
            raise ValueError(f"a board must be a box, got shape = {s!r}")
        n = math.sqrt(sum(c * c for c in self.orientation_xyzw))
        if abs(n - 1.0) > 1e-3:
            raise ValueError(
                f"orientation_xyzw = {list(self.orientation_xyzw)}: not a unit quaternion"
            )
        if self.static and self.motion is not None:
            raise ValueError("a static object cannot have a motion law")
        return self


class SceneConfig(Frozen):
    objects: tuple[ObjectConfig, ...] = Field(min_length=1)

    @model_validator(mode="after")
    def _check(self) -> SceneConfig:
        names = [o.name for o in self.objects]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"object names must be unique, repeated: {dup}")
        if sum(o.board for o in self.objects) > 1:
            raise ValueError("at most one object can be the board")
        if len(self.objects) > 0xFFFF:
            raise ValueError(f"at most 65535 objects, got {len(self.objects)}")
        return self


def load_scene(path: Path) -> SceneConfig:
    """Read and validate a scene TOML; every problem is a one-line SceneError."""
    try:
        with Path(path).open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise SceneError(f"scene file {str(path)!r} does not exist") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise SceneError(f"scene file {str(path)!r} is not valid TOML: {err}") from None
    except OSError as err:
        raise SceneError(f"scene file {str(path)!r} cannot be read: {err}") from None
    try:
        cfg = SceneConfig.model_validate(data)
    except ValidationError as err:
        raise SceneError(f"{path}: {format_validation_error(err)}") from None
    return _resolve_paths(cfg, Path(path).parent)


def _resolve_paths(cfg: SceneConfig, base: Path) -> SceneConfig:
    """Relative mesh/motion files are relative to the scene file."""
    out = []
    for o in cfg.objects:
        if o.mesh_file is not None and not o.mesh_file.is_absolute():
            o = o.model_copy(update={"mesh_file": base / o.mesh_file})
        if o.motion is not None and o.motion.file is not None and not o.motion.file.is_absolute():
            o = o.model_copy(
                update={"motion": o.motion.model_copy(update={"file": base / o.motion.file})}
            )
        out.append(o)
    return cfg.model_copy(update={"objects": tuple(out)})


# ----------------------------------------------------------------------------- motion


class MotionFile:
    """Absolute poses from a CSV, linearly interpolated (slerp-free nlerp), looped."""

    def __init__(self, path: Path) -> None:
        rows: list[list[float]] = []
        text = read_text(path, "motion file", SceneError)
        try:
            for i, row in enumerate(csv.reader(io.StringIO(text, newline=""))):
                if not row or row[0].strip().startswith("#"):
                    continue
                try:
                    vals = [float(x) for x in row]
                except ValueError:
                    if i == 0:
                        continue  # header
                    raise SceneError(f"{path}:{i + 1}: not numbers: {row}") from None
                if len(vals) != 8 or not all(math.isfinite(v) for v in vals):
                    raise SceneError(f"{path}:{i + 1}: expected 8 finite values, got {row}")
                where = f"motion file {str(path)!r} line {i + 1}"
                for col, name in ((1, "x_m"), (2, "y_m"), (3, "z_m")):
                    check_position_m(vals[col], name, where, SceneError)
                if math.hypot(*vals[4:]) < 1e-9:
                    raise SceneError(f"{path}:{i + 1}: the quaternion is zero, got {row}")
                rows.append(vals)
        except csv.Error as err:
            raise SceneError(f"motion file {str(path)!r}: {err}") from None
        if len(rows) < 2:
            raise SceneError(f"motion file {str(path)!r}: needs at least two rows")
        arr = np.array(rows)
        if np.any(np.diff(arr[:, 0]) <= 0.0):
            raise SceneError(f"motion file {str(path)!r}: t_s must increase")
        self.t_s = [float(t) for t in arr[:, 0]]
        self.poses = arr[:, 1:]

    def pose_at(self, t_s: float) -> tuple[Vec3, Quat]:
        t0, t1 = self.t_s[0], self.t_s[-1]
        t = t0 + (t_s - t0) % (t1 - t0) if t_s > t1 else max(t_s, t0)
        k = min(max(bisect.bisect_right(self.t_s, t) - 1, 0), len(self.t_s) - 2)
        a = (t - self.t_s[k]) / (self.t_s[k + 1] - self.t_s[k])
        p = (1.0 - a) * self.poses[k] + a * self.poses[k + 1]
        q = p[3:]
        if float(np.dot(self.poses[k, 3:], self.poses[k + 1, 3:])) < 0.0:
            q = (1.0 - a) * self.poses[k, 3:] - a * self.poses[k + 1, 3:]
        q = q / np.linalg.norm(q)
        return (float(p[0]), float(p[1]), float(p[2])), (
            float(q[0]),
            float(q[1]),
            float(q[2]),
            float(q[3]),
        )


def motion_law(obj: ObjectConfig, epoch_ns: int) -> MotionLaw | None:
    """The object's lateral/tilt law in :mod:`shared.motion` form (None: no law or a file)."""
    m = obj.motion
    if m is None or m.file is not None or (m.lateral is None and m.tilt is None):
        return None
    lat = tilt = None
    if m.lateral is not None:
        ax = np.asarray(m.lateral.axis, dtype=float)
        ax = ax / np.linalg.norm(ax)
        lat = Lateral(
            (float(ax[0]), float(ax[1]), float(ax[2])),
            m.lateral.amplitude_m,
            m.lateral.speed_m_s,
            m.lateral.profile,
            m.lateral.phase_s,
        )
    if m.tilt is not None:
        ax = np.asarray(m.tilt.axis, dtype=float)
        ax = ax / np.linalg.norm(ax)
        tilt = Tilt(
            (float(ax[0]), float(ax[1]), float(ax[2])),
            math.radians(m.tilt.amplitude_deg),
            m.tilt.period_s,
            m.tilt.profile,
            m.tilt.phase_s,
        )
    return MotionLaw(lat, tilt, epoch_ns, obj.position_m, obj.orientation_xyzw)


# ----------------------------------------------------------------------------- geometry


def object_geometry(obj: ObjectConfig) -> Geometry:
    """The wire geometry of an object (meshes loaded with trimesh, scaled)."""
    if obj.shape == "box":
        assert obj.size_m is not None  # validated
        sx, sy, sz = obj.size_m
        return Primitive.box(sx / 2.0, sy / 2.0, sz / 2.0)
    if obj.shape == "sphere":
        assert obj.radius_m is not None
        return Primitive.sphere(obj.radius_m)
    if obj.shape in ("cylinder", "capsule"):
        assert obj.radius_m is not None and obj.height_m is not None
        if obj.shape == "cylinder":
            return Primitive.cylinder(obj.radius_m, obj.height_m)
        return Primitive.capsule(obj.radius_m, obj.height_m)
    assert obj.mesh_file is not None
    try:
        mesh = trimesh.load(str(obj.mesh_file), force="mesh")
    except (OSError, ValueError) as err:
        raise SceneError(
            f"object {obj.name!r}: cannot load mesh {str(obj.mesh_file)!r}: {err}"
        ) from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise SceneError(f"object {obj.name!r}: mesh {str(obj.mesh_file)!r} has no triangles")
    return TriangleMesh.from_arrays(np.asarray(mesh.vertices) * obj.mesh_scale, mesh.faces)


@dataclass(frozen=True)
class SceneObject:
    object_id: int
    config: ObjectConfig
    geometry: Geometry
    version: int
    law: MotionLaw | None
    motion_file: MotionFile | None


class Scene:
    """The remote world: object poses as pure functions of the remote clock, and the versioned
    model messages describing it (module docstring)."""

    def __init__(self, config: SceneConfig) -> None:
        self.config = config
        self.epoch_ns = 0
        self.scene_version = 1
        self.objects: dict[int, SceneObject] = {}
        for i, o in enumerate(config.objects, start=1):
            mf = MotionFile(o.motion.file) if o.motion is not None and o.motion.file else None
            self.objects[i] = SceneObject(i, o, object_geometry(o), 1, motion_law(o, 0), mf)
        self.board_id: int | None = next(
            (i for i, s in self.objects.items() if s.config.board), None
        )
        self._snapshot: bytes | None = None

    def start(self, epoch_ns: int) -> None:
        """Start the motion laws at ``epoch_ns`` (law time 0) on the remote clock."""
        self.epoch_ns = int(epoch_ns)
        for oid, s in self.objects.items():
            self.objects[oid] = replace(s, law=motion_law(s.config, self.epoch_ns))

    def by_name(self, name: str) -> SceneObject | None:
        return next((s for s in self.objects.values() if s.config.name == name), None)

    def pose_at(self, object_id: int, now_ns: int) -> tuple[Vec3, Quat]:
        """True pose of an object at remote time ``now_ns``."""
        s = self.objects[object_id]
        t_s = (now_ns - self.epoch_ns) / 1e9
        if s.law is not None:
            return s.law.pose_at(t_s)
        if s.motion_file is not None:
            return s.motion_file.pose_at(t_s)
        return s.config.position_m, s.config.orientation_xyzw

    def moving(self, object_id: int) -> bool:
        s = self.objects[object_id]
        return s.law is not None or s.motion_file is not None

    def added(self, object_id: int, now_ns: int | None = None) -> ObjectAdded:
        """The ObjectAdded of an object (pose at ``now_ns``, default its configured pose)."""
        s = self.objects[object_id]
        pos, quat = (
            (s.config.position_m, s.config.orientation_xyzw)
            if now_ns is None
            else self.pose_at(object_id, now_ns)
        )
        return ObjectAdded(
            object_id,
            s.version,
            s.config.name,
            s.geometry,
            s.config.impedance.to_wire(),
            pos,
            quat,
            s.config.static,
            s.law.to_dict() if s.law is not None else None,
        )

    def model_messages(self) -> list[ObjectAdded]:
        return [self.added(oid) for oid in self.objects]

    def snapshot(self) -> SceneSnapshot:
        return SceneSnapshot(self.scene_version, tuple(self.model_messages()))

    def set_impedance(self, object_id: int, impedance: ImpedanceConfig) -> ImpedanceUpdate:
        """Change an object's impedance: bumps its version and the scene version; returns the
        update to publish."""
        s = self.objects[object_id]
        new_cfg = s.config.model_copy(update={"impedance": impedance})
        self.objects[object_id] = replace(s, config=new_cfg, version=s.version + 1)
        self.scene_version += 1
        return ImpedanceUpdate(object_id, s.version + 1, impedance.to_wire())

    def describe(self) -> dict[str, Any]:
        return {
            "objects": [
                {
                    "id": oid,
                    "name": s.config.name,
                    "shape": s.config.shape,
                    "board": s.config.board,
                    "obstacle": s.config.obstacle,
                    "moving": self.moving(oid),
                    "predictable": s.law is not None,
                }
                for oid, s in self.objects.items()
            ]
        }
