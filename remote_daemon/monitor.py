"""Continuous state monitor (spec 03): corrects every commanded Cartesian twist before it
reaches the robot controller.

:class:`StateMonitor` is pure: ``update(q, twist, dt_s)`` takes the joint state, the commanded
tool twist ``(vx, vy, vz, ωx, ωy, ωz)`` in the base/world frame and the control period, and
returns a :class:`MonitorResult` (the corrected twist, status codes, minimum distance, |det|).
It never reads a clock and does no I/O; obstacles are handed in with
:meth:`StateMonitor.set_obstacles` (the caller moves them as the scene changes).

Mechanisms, each computed from the speed-capped command:

1. **Speed cap** — the linear speed is capped at ``max_speed_m_s`` (0.25 m/s, lowerable at run
   time with :meth:`StateMonitor.set_speed_limit`), the angular speed at
   ``max_angular_rad_s``. Code ``SPEED_LIMITED``.
2. **Singularity prevention** — with s = √(‖v‖² + (L·‖ω‖)²) (L = ``angular_length_m``), when
   |det J| < ``th_det`` *and* the one-step prediction q + J⁺·twist·dt has a smaller |det|, the
   whole twist is scaled to :func:`sigmoid_speed` (s, |det|, th_det, v_min) / s
   (``DECELERATE_FOR_SINGULARITY``). When the prediction would fall below ``det_stop`` the
   twist is dropped (``HALT_FOR_SINGULARITY``). Moving away is never slowed.
3. **Collision prevention** — for every robot body (each moving link's collision shapes and the
   tool capsule) and every obstacle, FCL gives the distance d and the nearest points; the normal
   n points from the obstacle's point to the body's point (from the obstacle's geometry when the
   points coincide or penetrate). The velocity of the body's nearest point under the command is
   v_pt = G·twist with G = J_pt,lin·J⁺. Only its approaching part a = −n·v_pt > 0 is touched:
   when d < th_dist(‖v_pt‖) it is rescaled to a' = sigmoid_speed(a, d, th_dist, v_min), and if
   the prediction d − a'·dt would come closer than ``d_stop_m`` then a' = 0 (the normal component
   is dropped, ``HALT_FOR_COLLISION``; otherwise ``DECELERATE_FOR_COLLISION``). The twist is
   corrected along g = −Gᵀn by the least change making g·twist = a'. For the tool point of a
   6-DoF arm with no rotation commanded this is exactly spec 03's p/r split: r = v − p
   untouched, p rescaled. Several constraints are met by cyclic projection.
4. **Restricted zones** — for bodies not in a zone's ``allowed`` list the zone is an obstacle
   (mechanism 3). For allowed bodies: inside the zone the linear speed is capped at
   ``v_restricted_m_s``; outside but approaching within th_dist, the approach speed is slowed
   with the sigmoid law but never below min(a, v_restricted), so a body enters at
   v_restricted. Code ``RESTRICTED_ZONE``.

**Combining** (spec 03: "take, axis by axis, the smallest velocity magnitude any of them
allows"): for each of the six twist components, the candidate with the smallest magnitude is
taken; a candidate whose sign differs from the capped command on that axis allows 0 on that
axis. Because an axis-wise minimum of individually safe commands is not always safe for a
slanted normal, the collision and zone constraints are then enforced once more on the combined
twist by cyclic projection (which only removes approaching components); if that fails to
converge the linear and angular motion is dropped (``HALT_FOR_COLLISION``). Finally the
singularity floor is checked once more on the result.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Literal, Protocol

import fcl
import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray
from pydantic import Field, model_validator
from scipy.spatial.transform import Rotation

from shared.config import Frozen
from shared.errors import ConfigError, SceneError

Vec = NDArray[np.float64]

TH_DIST_PUBLISHED = (1.0563, 0.079784, 0.015976)


# ----------------------------------------------------------------------------- formulas


def sigmoid_speed(speed: float, value: float, threshold: float, v_min: float) -> float:
    """Spec 03's sigmoid law: the speed allowed for ``speed`` at ``value`` (|det| or distance)
    below ``threshold``.

    A = ln(2‖v‖/(2‖v‖ − v_min) − 1), v_pushback = 2‖v‖/(1 + exp(−A·x + A)) − ‖v‖ with
    x = value/threshold, result ‖v‖ − v_pushback. Unchanged at x ≥ 1, v_min at x ≤ 0; speeds at
    or below v_min pass unchanged (A is undefined there)."""
    if speed <= v_min or value >= threshold:
        return speed
    x = max(value, 0.0) / threshold
    a = math.log(2.0 * speed / (2.0 * speed - v_min) - 1.0)
    pushback = 2.0 * speed / (1.0 + math.exp(-a * x + a)) - speed
    return speed - pushback


def th_dist(speed_m_s: float, coeffs: Sequence[float] = TH_DIST_PUBLISHED) -> float:
    """Speed-dependent distance threshold a·v² + b·v + c (published fit, metres, m/s)."""
    a, b, c = coeffs
    return a * speed_m_s * speed_m_s + b * speed_m_s + c


# ----------------------------------------------------------------------------- status


class StatusCode(IntEnum):
    """Why the monitor changed a command (in the spirit of MoveIt Servo's status codes)."""

    NO_WARNING = 0
    SPEED_LIMITED = 1
    DECELERATE_FOR_SINGULARITY = 2
    HALT_FOR_SINGULARITY = 3
    DECELERATE_FOR_COLLISION = 4
    HALT_FOR_COLLISION = 5
    RESTRICTED_ZONE = 6
    INVALID_COMMAND = 7


_SEVERITY = {
    StatusCode.NO_WARNING: 0,
    StatusCode.SPEED_LIMITED: 1,
    StatusCode.RESTRICTED_ZONE: 2,
    StatusCode.DECELERATE_FOR_SINGULARITY: 3,
    StatusCode.DECELERATE_FOR_COLLISION: 4,
    StatusCode.HALT_FOR_SINGULARITY: 5,
    StatusCode.HALT_FOR_COLLISION: 6,
    StatusCode.INVALID_COMMAND: 7,
}


# ----------------------------------------------------------------------------- config

ZoneShape = Literal["box", "sphere", "cylinder", "capsule", "mesh"]


class ZoneConfig(Frozen):
    """A restricted zone. ``size_m``: box full extents (x, y, z); sphere (radius,);
    cylinder/capsule (radius, length along local z); mesh: scale (x, y, z)."""

    name: str
    shape: ZoneShape = "box"
    size_m: tuple[float, ...] = (0.1, 0.1, 0.1)
    pos_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat_xyzw: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    mesh_path: str | None = None
    allowed: tuple[str, ...] = Field(
        default=("tool",), description="robot bodies (URDF link names or 'tool') allowed inside"
    )
    v_restricted_m_s: float = Field(default=0.02, gt=0.0)

    @model_validator(mode="after")
    def _check_shape(self) -> ZoneConfig:
        need = {"box": 3, "sphere": 1, "cylinder": 2, "capsule": 2, "mesh": 3}[self.shape]
        if len(self.size_m) != need or any(s <= 0 for s in self.size_m):
            raise ValueError(
                f"zone {self.name!r}: a {self.shape} needs {need} positive size_m values, "
                f"got {self.size_m}"
            )
        if self.shape == "mesh" and not self.mesh_path:
            raise ValueError(f"zone {self.name!r}: a mesh zone needs mesh_path")
        return self


class MonitorConfig(Frozen):
    """State-monitor parameters (spec 03). ``th_det``/``det_stop`` are in the units of the
    arm's |det J| (or manipulability); the published th_det = 0.05 is for the published arm."""

    enabled: bool = True
    speed_limit_enabled: bool = True
    singularity_enabled: bool = True
    collision_enabled: bool = True
    zones_enabled: bool = True
    th_det: float = Field(default=0.05, gt=0.0)
    det_stop: float = Field(default=0.005, ge=0.0, description="|det| floor: halt below it")
    v_min_m_s: float = Field(default=0.001, gt=0.0)
    d_stop_m: float = Field(default=0.005, ge=0.0)
    th_dist_coeffs: tuple[float, float, float] = TH_DIST_PUBLISHED
    max_speed_m_s: float = Field(default=0.25, gt=0.0, le=0.25)
    max_angular_rad_s: float = Field(default=1.0, gt=0.0)
    angular_length_m: float = Field(
        default=0.1, gt=0.0, description="length turning ‖ω‖ into a speed for scaling"
    )
    dls_damping: float = Field(default=1e-3, ge=0.0, description="damping of J⁺ (prediction)")
    cull_margin_m: float = Field(
        default=0.05, ge=0.0, description="pairs farther than th_dist(max) + this are skipped"
    )
    zones: tuple[ZoneConfig, ...] = ()

    @model_validator(mode="after")
    def _check(self) -> MonitorConfig:
        if self.det_stop >= self.th_det:
            raise ValueError(f"det_stop must be below th_det={self.th_det}, got {self.det_stop}")
        if self.v_min_m_s >= self.max_speed_m_s:
            raise ValueError(
                f"v_min_m_s must be below max_speed_m_s={self.max_speed_m_s}, got {self.v_min_m_s}"
            )
        if any(c < 0 for c in self.th_dist_coeffs):
            raise ValueError(f"th_dist_coeffs must be non-negative, got {self.th_dist_coeffs}")
        return self


# ----------------------------------------------------------------------------- geometry


class Kinematics(Protocol):
    """What the monitor needs from an arm (remote_daemon.arm.ArmKinematics satisfies it)."""

    n_dof: int

    def jacobian(self, q: ArrayLike) -> NDArray[np.float64]: ...

    def abs_det(self, q: ArrayLike) -> float: ...

    def point_jacobian(
        self, q: ArrayLike, link: int, point_world: ArrayLike
    ) -> NDArray[np.float64]: ...

    def link_collision_objects(self, q: ArrayLike) -> Sequence[_BodyLike]: ...


class _BodyLike(Protocol):
    """A robot collision body (remote_daemon.arm.CollisionBody)."""

    @property
    def name(self) -> str: ...
    @property
    def link(self) -> int: ...
    @property
    def obj(self) -> fcl.CollisionObject: ...
    @property
    def center(self) -> Vec: ...
    @property
    def radius_m(self) -> float: ...


@dataclass
class Obstacle:
    """A collision object of the scene (or a restricted zone), in the world frame.

    Build with :meth:`box`, :meth:`sphere`, :meth:`cylinder`, :meth:`capsule` or :meth:`mesh`;
    move with :meth:`move`. ``normal_at`` gives the outward surface normal nearest to a point
    (used when FCL's nearest points coincide)."""

    name: str
    kind: ZoneShape
    dims: Vec  # box half extents; sphere (r,); cylinder/capsule (r, half length)
    geometry: fcl.CollisionGeometry
    local_verts: Vec  # points whose hull bounds the shape (for the AABB)
    pos: Vec = field(default_factory=lambda: np.zeros(3))
    rot: Vec = field(default_factory=lambda: np.eye(3))
    obj: fcl.CollisionObject = field(init=False)
    aabb_lo: Vec = field(init=False)
    aabb_hi: Vec = field(init=False)
    trimesh_: trimesh.Trimesh | None = None

    def __post_init__(self) -> None:
        self.obj = fcl.CollisionObject(self.geometry)
        self.move(self.pos, Rotation.from_matrix(self.rot).as_quat())

    @classmethod
    def box(
        cls,
        name: str,
        size_m: ArrayLike,
        pos: ArrayLike = (0, 0, 0),
        quat: ArrayLike = (0, 0, 0, 1),
    ) -> Obstacle:
        size = np.asarray(size_m, dtype=float)
        h = size / 2.0
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
        return cls(name, "box", h, fcl.Box(*size), corners, *_pose(pos, quat))

    @classmethod
    def sphere(cls, name: str, radius_m: float, pos: ArrayLike = (0, 0, 0)) -> Obstacle:
        r = float(radius_m)
        return cls(
            name,
            "sphere",
            np.array([r]),
            fcl.Sphere(r),
            np.array([[-r] * 3, [r] * 3]),
            *_pose(pos, (0, 0, 0, 1)),
        )

    @classmethod
    def cylinder(
        cls,
        name: str,
        radius_m: float,
        length_m: float,
        pos: ArrayLike = (0, 0, 0),
        quat: ArrayLike = (0, 0, 0, 1),
    ) -> Obstacle:
        r, hl = float(radius_m), float(length_m) / 2
        box = np.array(
            [[sx * r, sy * r, sz * hl] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
        )
        return cls(
            name, "cylinder", np.array([r, hl]), fcl.Cylinder(r, length_m), box, *_pose(pos, quat)
        )

    @classmethod
    def capsule(
        cls,
        name: str,
        radius_m: float,
        length_m: float,
        pos: ArrayLike = (0, 0, 0),
        quat: ArrayLike = (0, 0, 0, 1),
    ) -> Obstacle:
        r, hl = float(radius_m), float(length_m) / 2
        box = np.array(
            [[sx * r, sy * r, sz * (hl + r)] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
        )
        return cls(
            name, "capsule", np.array([r, hl]), fcl.Capsule(r, length_m), box, *_pose(pos, quat)
        )

    @classmethod
    def mesh(
        cls,
        name: str,
        vertices: ArrayLike,
        faces: ArrayLike,
        pos: ArrayLike = (0, 0, 0),
        quat: ArrayLike = (0, 0, 0, 1),
    ) -> Obstacle:
        verts = np.asarray(vertices, dtype=float)
        tris = np.asarray(faces, dtype=np.int64)
        model = fcl.BVHModel()
        model.beginModel(len(verts), len(tris))
        model.addSubModel(verts, tris)
        model.endModel()
        tm = trimesh.Trimesh(verts, tris, process=False)
        return cls(name, "mesh", np.zeros(0), model, verts, *_pose(pos, quat), trimesh_=tm)

    @classmethod
    def from_zone(cls, zone: ZoneConfig) -> Obstacle:
        if zone.shape == "box":
            return cls.box(zone.name, zone.size_m, zone.pos_m, zone.quat_xyzw)
        if zone.shape == "sphere":
            return cls.sphere(zone.name, zone.size_m[0], zone.pos_m)
        if zone.shape == "cylinder":
            return cls.cylinder(
                zone.name, zone.size_m[0], zone.size_m[1], zone.pos_m, zone.quat_xyzw
            )
        if zone.shape == "capsule":
            return cls.capsule(
                zone.name, zone.size_m[0], zone.size_m[1], zone.pos_m, zone.quat_xyzw
            )
        try:
            loaded = trimesh.load(str(zone.mesh_path), force="mesh", process=False)
        except (OSError, ValueError) as err:
            raise SceneError(
                f"zone {zone.name!r}: cannot load mesh {zone.mesh_path!r}: {err}"
            ) from None
        if not isinstance(loaded, trimesh.Trimesh):
            raise SceneError(f"zone {zone.name!r}: {zone.mesh_path!r} is not a triangle mesh")
        verts = np.asarray(loaded.vertices, dtype=float) * np.asarray(zone.size_m)
        return cls.mesh(zone.name, verts, loaded.faces, zone.pos_m, zone.quat_xyzw)

    def move(self, pos: ArrayLike, quat: ArrayLike) -> None:
        """Place the obstacle at world ``pos`` with orientation ``quat`` (xyzw)."""
        self.pos, self.rot = _pose(pos, quat)
        self.obj.setTransform(fcl.Transform(self.rot, self.pos))
        world = self.local_verts @ self.rot.T + self.pos
        self.aabb_lo, self.aabb_hi = world.min(axis=0), world.max(axis=0)

    def contains(self, point: ArrayLike) -> bool:
        """Whether a world point lies inside the (closed) shape."""
        local = self.rot.T @ (np.asarray(point, dtype=float) - self.pos)
        if self.kind == "box":
            return bool(np.all(np.abs(local) <= self.dims))
        if self.kind == "sphere":
            return bool(np.linalg.norm(local) <= self.dims[0])
        if self.kind == "cylinder":
            return bool(
                np.hypot(local[0], local[1]) <= self.dims[0] and abs(local[2]) <= self.dims[1]
            )
        if self.kind == "capsule":
            z = float(np.clip(local[2], -self.dims[1], self.dims[1]))
            return bool(np.linalg.norm(local - np.array([0, 0, z])) <= self.dims[0])
        if self.trimesh_ is None:
            return False
        return bool(self.trimesh_.contains(local[None, :])[0])

    def normal_at(self, point: ArrayLike) -> Vec:
        """Outward unit normal of the surface part nearest to the world ``point``."""
        local = self.rot.T @ (np.asarray(point, dtype=float) - self.pos)
        n = np.zeros(3)
        if self.kind == "box":
            k = int(np.argmax(np.abs(local) - self.dims))
            n[k] = 1.0 if local[k] >= 0 else -1.0
        elif self.kind == "sphere":
            n = local
        elif self.kind in ("cylinder", "capsule"):
            r, hl = self.dims
            radial = np.array([local[0], local[1], 0.0])
            if self.kind == "capsule":
                z = float(np.clip(local[2], -hl, hl))
                n = local - np.array([0.0, 0.0, z])
            elif abs(local[2]) - hl > np.linalg.norm(radial) - r:
                n[2] = 1.0 if local[2] >= 0 else -1.0
            else:
                n = radial
        elif self.trimesh_ is not None:
            _, _, tri = trimesh.proximity.closest_point(self.trimesh_, local[None, :])
            n = np.asarray(self.trimesh_.face_normals[int(tri[0])], dtype=float)
        norm = float(np.linalg.norm(n))
        if norm < 1e-12:
            n, norm = np.array([0.0, 0.0, 1.0]), 1.0
        return self.rot @ (n / norm)

    def aabb_distance(self, center: Vec) -> float:
        """Distance from a world point to the obstacle's axis-aligned bounding box."""
        gap = np.maximum(np.maximum(self.aabb_lo - center, center - self.aabb_hi), 0.0)
        return float(np.linalg.norm(gap))


def _pose(pos: ArrayLike, quat: ArrayLike) -> tuple[Vec, Vec]:
    return np.asarray(pos, dtype=float).reshape(3).copy(), Rotation.from_quat(
        np.asarray(quat, dtype=float)
    ).as_matrix()


# ----------------------------------------------------------------------------- results


@dataclass(frozen=True)
class Proximity:
    """One robot body / obstacle pair within the culling range."""

    body: str
    obstacle: str
    distance_m: float
    normal: Vec  # unit, from the obstacle towards the body
    point_body: Vec
    approach_m_s: float  # −n·v_pt of the (capped) command; > 0 approaching


@dataclass(frozen=True)
class MonitorResult:
    """The corrected command and why it was changed."""

    twist: Vec  # (6,) corrected twist: linear m/s, angular rad/s, world frame
    codes: tuple[StatusCode, ...]  # every mechanism that acted (NO_WARNING alone if none)
    min_distance_m: float  # over all pairs in range (inf when none)
    nearest: tuple[str, str] | None  # (body, obstacle) of the minimum distance
    abs_det: float
    speed_scale: float  # ‖v_out‖ / ‖v_in‖ (1 when the input is still)
    proximities: tuple[Proximity, ...] = ()

    @property
    def status(self) -> StatusCode:
        """The most severe code."""
        return max(self.codes, key=lambda c: _SEVERITY[c])

    @property
    def halted(self) -> bool:
        return (
            StatusCode.HALT_FOR_COLLISION in self.codes
            or StatusCode.HALT_FOR_SINGULARITY in self.codes
        )


@dataclass(frozen=True)
class _Constraint:
    g: Vec  # (6,) approach speed = g·twist
    allowed_m_s: float  # ≥ 0


# ----------------------------------------------------------------------------- monitor


class StateMonitor:
    """Pure continuous state monitor (see the module docstring)."""

    def __init__(self, arm: Kinematics, config: MonitorConfig | None = None) -> None:
        self.arm = arm
        self.config = config or MonitorConfig()
        self.counts: Counter[StatusCode] = Counter()
        self._speed_limit_m_s = self.config.max_speed_m_s
        self._obstacles: list[Obstacle] = []
        self._zones: list[tuple[ZoneConfig, Obstacle]] = [
            (z, Obstacle.from_zone(z)) for z in self.config.zones
        ]

    # ----------------------------------------------------------- run-time settings

    @property
    def speed_limit_m_s(self) -> float:
        return self._speed_limit_m_s

    def set_speed_limit(self, max_speed_m_s: float) -> None:
        """Lower (or restore) the Cartesian speed cap; never above the configured maximum."""
        if not 0.0 < max_speed_m_s <= self.config.max_speed_m_s:
            raise ConfigError(
                f"speed limit must be in (0, {self.config.max_speed_m_s}] m/s, got {max_speed_m_s}"
            )
        self._speed_limit_m_s = float(max_speed_m_s)

    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """The scene's collision objects (moved in place by the caller as the scene moves)."""
        self._obstacles = list(obstacles)

    @property
    def obstacles(self) -> tuple[Obstacle, ...]:
        return tuple(self._obstacles)

    # ----------------------------------------------------------- helpers

    def _qdot_map(self, jac: NDArray[np.float64]) -> NDArray[np.float64]:
        """n×6 damped pseudo-inverse J⁺ (joint rates of a tool twist)."""
        lam2 = self.config.dls_damping**2
        return jac.T @ np.linalg.inv(jac @ jac.T + lam2 * np.eye(jac.shape[0]))

    def _det_after(self, q: Vec, jpinv: NDArray[np.float64], twist: Vec, dt_s: float) -> float:
        return self.arm.abs_det(q + jpinv @ twist * dt_s)

    def _speed(self, twist: Vec) -> float:
        lin = float(np.linalg.norm(twist[:3]))
        ang = float(np.linalg.norm(twist[3:])) * self.config.angular_length_m
        return math.hypot(lin, ang)

    # ----------------------------------------------------------- main entry

    def update(self, q: ArrayLike, twist: ArrayLike, dt_s: float) -> MonitorResult:
        """Correct ``twist`` (6,) for joint state ``q`` and control period ``dt_s``."""
        cfg = self.config
        qv = np.asarray(q, dtype=float).reshape(-1)
        cmd = np.asarray(twist, dtype=float).reshape(-1)
        jac = self.arm.jacobian(qv)
        det = self.arm.abs_det(qv)
        if (
            cmd.shape != (6,)
            or not np.all(np.isfinite(cmd))
            or not np.all(np.isfinite(qv))
            or dt_s <= 0
        ):
            return self._finish(
                np.zeros(6), {StatusCode.INVALID_COMMAND}, cmd, math.inf, None, det, ()
            )
        if not cfg.enabled:
            return self._finish(cmd.copy(), set(), cmd, math.inf, None, det, ())
        codes: set[StatusCode] = set()

        # 1. speed cap
        capped = cmd.copy()
        if cfg.speed_limit_enabled:
            lin = float(np.linalg.norm(capped[:3]))
            if lin > self._speed_limit_m_s:
                capped[:3] *= self._speed_limit_m_s / lin
                codes.add(StatusCode.SPEED_LIMITED)
            ang = float(np.linalg.norm(capped[3:]))
            if ang > cfg.max_angular_rad_s:
                capped[3:] *= cfg.max_angular_rad_s / ang
                codes.add(StatusCode.SPEED_LIMITED)
        jpinv = self._qdot_map(jac)
        candidates = [capped]

        # 2. singularity
        if cfg.singularity_enabled:
            sing = self._singularity(qv, jpinv, capped, det, dt_s, codes)
            if sing is not None:
                candidates.append(sing)

        # 3./4. collision and zones
        constraints: list[_Constraint] = []
        caps: list[float] = []
        proximities: list[Proximity] = []
        if cfg.collision_enabled or (cfg.zones_enabled and self._zones):
            constraints, caps, proximities = self._proximity(qv, jpinv, capped, dt_s, codes)
            if constraints:
                projected, ok = _project(capped, constraints)
                candidates.append(projected if ok else np.zeros(6))
                if not ok:
                    codes.add(StatusCode.HALT_FOR_COLLISION)
            if caps:
                cap = min(caps)
                lin = float(np.linalg.norm(capped[:3]))
                if lin > cap:
                    zone = capped.copy()
                    zone[:3] *= cap / lin
                    candidates.append(zone)

        out = _axis_min(capped, candidates)
        if constraints:
            out, ok = _project(out, constraints)
            if not ok:
                out = np.zeros(6)
                codes.add(StatusCode.HALT_FOR_COLLISION)
        if cfg.singularity_enabled and det < cfg.th_det and np.any(out != 0.0):
            after = self._det_after(qv, jpinv, out, dt_s)
            if after < det and after < cfg.det_stop:
                out = np.zeros(6)
                codes.add(StatusCode.HALT_FOR_SINGULARITY)
        dmin, nearest = math.inf, None
        for prox in proximities:
            if prox.distance_m < dmin:
                dmin, nearest = prox.distance_m, (prox.body, prox.obstacle)
        return self._finish(out, codes, cmd, dmin, nearest, det, tuple(proximities))

    def _finish(
        self,
        out: Vec,
        codes: set[StatusCode],
        cmd: Vec,
        dmin: float,
        nearest: tuple[str, str] | None,
        det: float,
        proximities: tuple[Proximity, ...],
    ) -> MonitorResult:
        ordered = tuple(sorted(codes)) or (StatusCode.NO_WARNING,)
        for code in ordered:
            self.counts[code] += 1
        vin = float(np.linalg.norm(cmd[:3])) if cmd.shape == (6,) else 0.0
        scale = float(np.linalg.norm(out[:3])) / vin if vin > 0 else 1.0
        return MonitorResult(out, ordered, dmin, nearest, det, scale, proximities)

    # ----------------------------------------------------------- mechanisms

    def _singularity(
        self,
        q: Vec,
        jpinv: NDArray[np.float64],
        twist: Vec,
        det: float,
        dt_s: float,
        codes: set[StatusCode],
    ) -> Vec | None:
        cfg = self.config
        if det >= cfg.th_det or not np.any(twist != 0.0):
            return None
        qdot = jpinv @ twist
        norm = float(np.linalg.norm(qdot))
        if norm == 0.0:
            return None
        # direction test with a small probe step (the full step can jump across a narrow dip)
        probe = self.arm.abs_det(q + qdot * (min(norm * dt_s, 1e-4) / norm))
        if probe >= det and self._det_after(q, jpinv, twist, dt_s) >= det:
            return None  # moving away from the singularity is never slowed
        speed = self._speed(twist)
        allowed = sigmoid_speed(speed, det, cfg.th_det, cfg.v_min_m_s)
        scaled = twist * (allowed / speed) if speed > 0 else twist
        after_scaled = self._det_after(q, jpinv, scaled, dt_s)
        if after_scaled < cfg.det_stop:
            codes.add(StatusCode.HALT_FOR_SINGULARITY)
            return np.zeros(6)
        if allowed < speed:
            codes.add(StatusCode.DECELERATE_FOR_SINGULARITY)
        return scaled

    def _proximity(
        self, q: Vec, jpinv: NDArray[np.float64], twist: Vec, dt_s: float, codes: set[StatusCode]
    ) -> tuple[list[_Constraint], list[float], list[Proximity]]:
        cfg = self.config
        cull = th_dist(self.config.max_speed_m_s, cfg.th_dist_coeffs) + cfg.cull_margin_m
        targets: list[tuple[Obstacle, ZoneConfig | None]] = []
        if cfg.collision_enabled:
            targets += [(o, None) for o in self._obstacles]
        if cfg.zones_enabled:
            targets += [(o, z) for z, o in self._zones]
        constraints: list[_Constraint] = []
        caps: list[float] = []
        proximities: list[Proximity] = []
        request = fcl.DistanceRequest(enable_nearest_points=True, enable_signed_distance=True)
        for body in self.arm.link_collision_objects(q):
            for obstacle, zone in targets:
                if obstacle.aabb_distance(body.center) - body.radius_m > cull:
                    continue
                result = fcl.DistanceResult()
                dist = float(fcl.distance(body.obj, obstacle.obj, request, result))
                p_body = np.asarray(result.nearest_points[0], dtype=float)
                p_obs = np.asarray(result.nearest_points[1], dtype=float)
                gap = p_body - p_obs
                if dist > 1e-6 and np.linalg.norm(gap) > 1e-9:
                    normal = gap / np.linalg.norm(gap)
                else:
                    normal = obstacle.normal_at(p_body)
                jp = self.arm.point_jacobian(q, body.link, p_body)[:3] @ jpinv  # 3×6
                g = -(jp.T @ normal)
                approach = float(g @ twist)
                proximities.append(
                    Proximity(body.name, obstacle.name, dist, normal, p_body, approach)
                )
                if zone is not None and body.name in zone.allowed:
                    inside = dist <= 0.0 or obstacle.contains(body.center)
                    self._zone_rule(
                        zone,
                        inside,
                        dist,
                        approach,
                        float(np.linalg.norm(jp @ twist)),
                        g,
                        constraints,
                        caps,
                        codes,
                    )
                    continue
                if approach <= 0.0 or float(g @ g) < 1e-12:
                    continue
                speed_pt = float(np.linalg.norm(jp @ twist))
                threshold = th_dist(speed_pt, cfg.th_dist_coeffs)
                allowed = approach
                if dist < threshold:
                    allowed = min(approach, sigmoid_speed(approach, dist, threshold, cfg.v_min_m_s))
                if dist - allowed * dt_s < cfg.d_stop_m:
                    allowed = 0.0
                    codes.add(StatusCode.HALT_FOR_COLLISION)
                elif allowed < approach:
                    codes.add(StatusCode.DECELERATE_FOR_COLLISION)
                if allowed < approach:
                    constraints.append(_Constraint(g, allowed))
        return constraints, caps, proximities

    def _zone_rule(
        self,
        zone: ZoneConfig,
        inside: bool,
        dist: float,
        approach: float,
        speed_pt: float,
        g: Vec,
        constraints: list[_Constraint],
        caps: list[float],
        codes: set[StatusCode],
    ) -> None:
        cfg = self.config
        if inside:
            caps.append(zone.v_restricted_m_s)
            codes.add(StatusCode.RESTRICTED_ZONE)
            return
        if approach <= zone.v_restricted_m_s or float(g @ g) < 1e-12:
            return
        threshold = th_dist(speed_pt, cfg.th_dist_coeffs)
        if dist >= threshold:
            return
        allowed = max(
            sigmoid_speed(approach, dist, threshold, cfg.v_min_m_s), zone.v_restricted_m_s
        )
        if allowed < approach:
            constraints.append(_Constraint(g, allowed))
            codes.add(StatusCode.RESTRICTED_ZONE)


def _project(twist: Vec, constraints: Sequence[_Constraint], passes: int = 20) -> tuple[Vec, bool]:
    """Cyclic projection onto {g·t ≤ allowed}; only approaching parts are removed."""
    out = twist.copy()
    for _ in range(passes):
        worst = 0.0
        for c in constraints:
            excess = float(c.g @ out) - c.allowed_m_s
            if excess > 1e-12:
                out = out - (excess / float(c.g @ c.g)) * c.g
                worst = max(worst, excess)
        if worst <= 1e-9:
            return out, True
    ok = all(float(c.g @ out) - c.allowed_m_s <= 1e-7 for c in constraints)
    return out, ok


def _axis_min(reference: Vec, candidates: Sequence[Vec]) -> Vec:
    """Axis by axis, the smallest magnitude any candidate allows, with the reference's sign
    (a candidate of the opposite sign on an axis allows 0 there)."""
    stack = np.vstack(candidates)
    sign = np.sign(reference)
    agree = np.sign(stack) == sign
    mags = np.where(agree, np.abs(stack), 0.0)
    return sign * mags.min(axis=0)
