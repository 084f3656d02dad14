"""Continuous state monitor (spec 03): corrects every commanded Cartesian twist before it
reaches the robot controller.

:class:`StateMonitor` is pure: ``update(q, twist, dt_s)`` takes the joint state, the commanded
tool twist ``(vx, vy, vz, ωx, ωy, ωz)`` in the base/world frame and the control period, and
returns a :class:`MonitorResult` (the corrected twist, status codes, minimum distance, |det|).
It never reads a clock and does no I/O; obstacles are handed in with
:meth:`StateMonitor.set_obstacles` (the caller moves them as the scene changes).

**The robot's model.** J⁺ below is the joint-rate map of the controller the command goes to
(``model``, a :class:`ControllerModel`): :class:`remote_daemon.robot.SimRobot` gives the
documented first-order equivalent of its IK, which refines until the pose error is within its
tolerance and so solves J·Δq = Δx exactly: J⁻¹ for the 6-DoF arm. The one-step prediction is
q + J⁺·twist·dt with that map. (The controller's joint speed/acceleration limiter and tool cap
only slow the joints along the same step; predicting with the full IK + limiter step was
measured in E6 and let |det J| fall to 0.000999 below the 0.001 floor, the update's p99 twice
as long.) Without a model (an arm alone, the tests' fakes): the damped
J⁺ = Jᵀ(J·Jᵀ + λ²I)⁻¹ (λ = ``dls_damping``).

Mechanisms, each computed from the speed-capped command:

1. **Angular speed cap** — the angular speed is capped at ``max_angular_rad_s`` (code
   ``SPEED_LIMITED``). The Cartesian speed is limited once, before the monitor, by the
   command's rate limit (:func:`remote_daemon.stage.rate_limit`, ``RemoteConfig.max_speed_m_s``,
   lowerable at run time): the twist handed in already respects it. The monitor takes that
   limit only to size its culling range (``max_speed_m_s`` of :class:`StateMonitor`).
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
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import IntEnum
from functools import partial
from typing import Any, Literal, NamedTuple, Protocol, runtime_checkable

import fcl
import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray
from pydantic import Field, model_validator
from scipy.linalg import lapack

from remote_daemon.arm import ArmKinematics
from shared import quat as qt
from shared.config import Frozen
from shared.errors import ConfigError, SceneError
from shared.geometry import Box, Capsule, Cylinder, Mesh, Shape, Sphere

Vec = NDArray[np.float64]

TH_DIST_PUBLISHED = (1.0563, 0.079784, 0.015976)
#: The published maximum Cartesian speed (spec 03): th_dist's fit and the thresholds hold to it.
MAX_SPEED_M_S = 0.25


# ----------------------------------------------------------------------------- formulas


def speed_range_error(v_min_m_s: float, max_speed_m_s: float) -> str | None:
    """Why a Cartesian speed limit does not fit the monitor (the sigmoid needs v_min below
    it, the culling range is sized for at most :data:`MAX_SPEED_M_S`), or None. The one rule,
    for :class:`StateMonitor` and for the remote's configuration at start."""
    if v_min_m_s < max_speed_m_s <= MAX_SPEED_M_S:
        return None
    return (
        f"max_speed_m_s must be in (monitor.v_min_m_s={v_min_m_s}, {MAX_SPEED_M_S}] m/s, "
        f"got {max_speed_m_s}"
    )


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
    max_angular_rad_s: float = Field(default=1.0, gt=0.0)
    angular_length_m: float = Field(
        default=0.1, gt=0.0, description="length turning ‖ω‖ into a speed for scaling"
    )
    dls_damping: float = Field(default=1e-3, ge=0.0, description="damping of J⁺ (prediction)")
    cull_margin_m: float = Field(
        default=0.05, ge=0.0, description="pairs farther than th_dist(max) + this are skipped"
    )
    zones: tuple[ZoneConfig, ...] = ()

    @model_validator(mode="before")
    @classmethod
    def _removed(cls, data: object) -> object:
        if isinstance(data, dict) and "max_speed_m_s" in data:
            raise ValueError(
                f"monitor.max_speed_m_s = {data['max_speed_m_s']!r} was removed: the one "
                "Cartesian speed limit is the remote's max_speed_m_s (top level of the remote "
                "config), which the rate limit, the monitor and the robot's tool cap all use"
            )
        return data

    @model_validator(mode="after")
    def _check(self) -> MonitorConfig:
        if self.det_stop >= self.th_det:
            raise ValueError(f"det_stop must be below th_det={self.th_det}, got {self.det_stop}")
        if any(c < 0 for c in self.th_dist_coeffs):
            raise ValueError(f"th_dist_coeffs must be non-negative, got {self.th_dist_coeffs}")
        return self


# ----------------------------------------------------------------------------- geometry


class Kinematics(Protocol):
    """What the monitor needs from an arm (remote_daemon.arm.ArmKinematics satisfies it).

    Optional, for speed: ``fk(q) -> (position, quaternion)`` of the point whose Jacobian
    ``jacobian(q)`` is; with it, the monitor derives point Jacobians from the tool Jacobian
    instead of asking ``point_jacobian`` for each (see ``_PointKinematics``). The bodies'
    ``obj`` are moved by ``link_collision_objects`` and must keep their identity between calls
    for the monitor's memory of far pairs to apply (a new object is simply measured afresh)."""

    n_dof: int

    def jacobian(self, q: ArrayLike) -> NDArray[np.float64]: ...

    def abs_det(self, q: ArrayLike) -> float: ...

    def point_jacobian(
        self, q: ArrayLike, link: int, point_world: ArrayLike
    ) -> NDArray[np.float64]: ...

    def link_collision_objects(self, q: ArrayLike) -> Sequence[_BodyLike]: ...


@runtime_checkable
class ControllerModel(Protocol):
    """The robot controller the command goes to, as the monitor predicts with it
    (:class:`remote_daemon.robot.SimRobot` implements it)."""

    def joint_rates(self, jac: NDArray[np.float64]) -> NDArray[np.float64]:
        """n×6 M: the joint rates q̇ = M·twist the controller resolves a tool twist to, to
        first order, at the joints whose tool Jacobian is ``jac``."""
        ...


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


class Obstacle:
    """A collision object of the scene (or a restricted zone): a
    :class:`shared.geometry.Shape` placed in the world frame.

    Build from any bounded shape (``Obstacle("ball", Sphere(0.1), pos)``), or a box from its
    full size with :meth:`box` (as in :class:`ZoneConfig`); move with :meth:`move`
    (which bumps ``version``, so the monitor knows to refresh what it caches about the
    obstacle). :meth:`contains` and :meth:`normal_at` are the shape's, in world coordinates
    (the normal is used when FCL's nearest points coincide).

    ``bound_center``/``bound_half``/``bound_inflate`` are the shape's broad-phase bound, in the
    obstacle's own frame: a box (centre, half extents) that, grown by a ball of radius
    ``bound_inflate``, contains the shape. The monitor's broad phase measures robot bounding
    spheres against it."""

    def __init__(
        self,
        name: str,
        shape: Shape,
        pos: ArrayLike = (0.0, 0.0, 0.0),
        quat: ArrayLike = (0.0, 0.0, 0.0, 1.0),
    ) -> None:
        if not shape.bounded:
            raise SceneError(f"obstacle {name!r}: the monitor needs a bounded shape, got {shape}")
        self.name = name
        self.shape = shape
        self.obj = fcl.CollisionObject(shape.collision_geometry())
        self.bound_center = np.array(shape.bound_center, dtype=float)
        self.bound_half = np.array(shape.bound_half, dtype=float)
        self.bound_inflate = float(shape.bound_inflate)
        self.version = 0
        self.move(pos, quat)

    @property
    def kind(self) -> str:
        return self.shape.kind

    def __repr__(self) -> str:
        return f"Obstacle({self.name!r}, {self.shape!r}, pos={self._pos})"

    @classmethod
    def box(
        cls,
        name: str,
        size_m: ArrayLike,
        pos: ArrayLike = (0, 0, 0),
        quat: ArrayLike = (0, 0, 0, 1),
    ) -> Obstacle:
        size = np.asarray(size_m, dtype=float).reshape(3)
        return cls(name, Box(size / 2.0), pos, quat)

    @classmethod
    def from_zone(cls, zone: ZoneConfig) -> Obstacle:
        size = zone.size_m
        shape: Shape
        if zone.shape == "box":
            shape = Box(np.asarray(size, dtype=float) / 2.0)
        elif zone.shape == "sphere":
            shape = Sphere(size[0])
        elif zone.shape == "cylinder":
            shape = Cylinder(size[0], size[1])
        elif zone.shape == "capsule":
            shape = Capsule(size[0], size[1])
        else:
            try:
                loaded = trimesh.load(str(zone.mesh_path), force="mesh", process=False)
            except (OSError, ValueError) as err:
                raise SceneError(
                    f"zone {zone.name!r}: cannot load mesh {zone.mesh_path!r}: {err}"
                ) from None
            if not isinstance(loaded, trimesh.Trimesh):
                raise SceneError(f"zone {zone.name!r}: {zone.mesh_path!r} is not a triangle mesh")
            shape = Mesh(np.asarray(loaded.vertices, dtype=float) * np.asarray(size), loaded.faces)
        return cls(zone.name, shape, zone.pos_m, zone.quat_xyzw)

    def move(self, pos: ArrayLike, quat: ArrayLike) -> None:
        """Place the obstacle at world ``pos`` with orientation ``quat`` (xyzw, normalised
        here as scipy's from_quat would)."""
        p = np.asarray(pos, dtype=float).reshape(3)
        q = qt.normalize(np.asarray(quat, dtype=float).reshape(4))
        self.pos, self.rot, self.quat = p.copy(), qt.matrix(q), q
        self._pos = (float(p[0]), float(p[1]), float(p[2]))
        self.obj.setTransform(fcl.Transform(self.rot, self.pos))
        self.version += 1

    def contains(self, point: qt.Floats) -> bool:
        """Whether a world point lies inside the (closed) shape."""
        return self.shape.contains(qt.inv_transform(self._pos, self.quat, point))

    def normal_at(self, point: qt.Floats) -> Vec:
        """Outward unit normal of the surface part nearest to the world ``point``."""
        local = qt.inv_transform(self._pos, self.quat, point)
        return np.array(qt.rotate(self.quat, self.shape.normal(local)))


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


# ----------------------------------------------------------------------------- kinematics


def _abs_det_of(jac: NDArray[np.float64]) -> float:
    """|det J| for a square Jacobian, else √det(J·Jᵀ) (ArmKinematics.abs_det's formula)."""
    if jac.shape[0] == jac.shape[1]:
        return float(abs(np.linalg.det(jac)))
    return float(np.sqrt(max(np.linalg.det(jac @ jac.T), 0.0)))


class _Tick:
    """What one update shares between its mechanisms: q, the tool Jacobian J and the capped
    twist; J⁺ (damped) and q̇ = J⁺·twist are computed on first use (free motion far from
    obstacles and singularities needs neither)."""

    __slots__ = ("_damping", "_jpinv", "_model", "_qdot", "jac", "q", "twist")

    def __init__(
        self,
        q: Vec,
        jac: NDArray[np.float64],
        twist: Vec,
        damping: NDArray[np.float64],
        model: ControllerModel | None = None,
    ) -> None:
        """``damping``: λ²·I (6×6; rebuilt for another row count from its first element);
        ``model``: the robot controller's, whose joint-rate map replaces the damped J⁺."""
        self.q, self.jac, self.twist, self._damping = q, jac, twist, damping
        self._model = model
        self._jpinv: NDArray[np.float64] | None = None
        self._qdot: Vec | None = None

    @property
    def jpinv(self) -> NDArray[np.float64]:
        """n×6 joint rates of a tool twist: the robot controller's first-order map when the
        monitor has its model, else the damped pseudo-inverse J⁺ = Jᵀ(J·Jᵀ + λ²I)⁻¹."""
        if self._jpinv is None and self._model is not None:
            self._jpinv = self._model.joint_rates(self.jac)
        if self._jpinv is None:
            jac = self.jac
            gram = jac @ jac.T
            if self._damping.shape != gram.shape:
                self._damping = self._damping[0, 0] * np.eye(gram.shape[0])
            gram += self._damping
            # (J·Jᵀ + λ²I)⁻¹·J by Cholesky (LAPACK dposv: ~1 µs, numpy's inv ~8 µs); the
            # matrix is symmetric, so J⁺ is the transpose. Not positive definite (λ = 0 at a
            # singularity): numpy's inverse, as before.
            _, solved, info = lapack.dposv(gram, jac)
            self._jpinv = solved.T if info == 0 else jac.T @ np.linalg.inv(gram)
        return self._jpinv

    @property
    def qdot(self) -> Vec:
        if self._qdot is None:
            self._qdot = self.jpinv @ self.twist
        return self._qdot


class _PointKinematics:
    """Velocities of points on robot bodies under one tick's joint rates q̇ (and the
    Jacobians behind them), with as few arm calls as possible.

    Column by column, the linear Jacobian of a point p on a link is
    J_lin(p) = J_lin(p_ref) + J_ang × (p − p_ref) (a joint turns every point of a link it moves
    about the same axis), so one 6×n reference Jacobian of a link serves every point on it.
    When the arm has ``fk`` (ArmKinematics: the tool point, where ``jacobian`` is taken), the
    reference of a link whose moving joints all move the tool too is the tool Jacobian with the
    other joints' columns zeroed: no arm call at all. Which joints move a link is read once,
    from the zero columns of one ``point_jacobian``. Any other arm or link asks
    ``point_jacobian`` at every point, as the monitor always did. (PyBullet's own numbers
    agree to ~1e-8: its Jacobian at ``fk``'s point differs that much from its tool Jacobian.)
    """

    def __init__(self, arm: Kinematics) -> None:
        self.arm = arm
        fk = getattr(arm, "fk", None)
        self._fk = fk if callable(fk) else None
        self._masks: dict[int, NDArray[np.float64] | None] = {}  # None: ask point_jacobian
        self._tool_moved_by: NDArray[np.bool_] | None = None
        self._tick: _Tick | None = None
        self._tool: tuple[float, float, float] | None = None
        self._velocities: dict[int, tuple[float, ...]] = {}

    def begin(self, tick: _Tick) -> None:
        """Start a tick: its q, tool Jacobian and (on first use) q̇."""
        self._tick, self._tool = tick, None
        self._velocities.clear()

    def _mask(self, tick: _Tick, link: int, point: Vec) -> NDArray[np.float64] | None:
        if link in self._masks:
            return self._masks[link]
        mask: NDArray[np.float64] | None = None
        jac = tick.jac
        if self._fk is not None and jac.ndim == 2 and jac.shape[0] == 6:
            if self._tool_moved_by is None:
                self._tool_moved_by = np.any(jac != 0.0, axis=0)
            moved_by = np.any(self.arm.point_jacobian(tick.q, link, point) != 0.0, axis=0)
            if moved_by.shape == self._tool_moved_by.shape and not np.any(
                moved_by & ~self._tool_moved_by
            ):
                mask = moved_by.astype(float)
        self._masks[link] = mask
        return mask

    def at(self, link: int, point: Vec) -> _PointJacobian:
        """The Jacobian of a point on ``link`` and its velocity under the tick's q̇."""
        tick = self._tick
        if tick is None:
            raise RuntimeError("_PointKinematics.at before begin")
        mask = self._mask(tick, link, point)
        if mask is None:
            jp = self.arm.point_jacobian(tick.q, link, point)
            vx, vy, vz = (jp[:3] @ tick.qdot).tolist()
            return jp, None, 0.0, 0.0, 0.0, vx, vy, vz
        vel = self._velocities.get(link)
        if vel is None:  # (linear velocity at the tool point, angular velocity) of the link
            vel = tuple((tick.jac @ (mask * tick.qdot)).tolist())
            self._velocities[link] = vel
        ux, uy, uz, wx, wy, wz = vel
        if self._tool is None:
            assert self._fk is not None  # a mask is only made when fk exists
            pos = self._fk(tick.q)[0]
            self._tool = (float(pos[0]), float(pos[1]), float(pos[2]))
        tx, ty, tz = self._tool
        rx, ry, rz = float(point[0]) - tx, float(point[1]) - ty, float(point[2]) - tz
        return (
            tick.jac,
            mask,
            rx,
            ry,
            rz,
            ux + (wy * rz - wz * ry),
            uy + (wz * rx - wx * rz),
            uz + (wx * ry - wy * rx),
        )


# (J_ref 6×n, column mask or None, r = point − reference point, v = J_lin(point)·q̇):
# column by column J_lin(point) = mask·(J_ref,lin + J_ref,ang × r)
_PointJacobian = tuple[
    NDArray[np.float64], NDArray[np.float64] | None, float, float, float, float, float, float
]


# ----------------------------------------------------------------------------- monitor


@dataclass(frozen=True)
class _Bounds:
    """The targets' bounding boxes for the broad phase, stacked: for target t, rotation R_t,
    box centre m_t and half extents h_t in its own frame, grown by ``inflate[t]``."""

    rot_cols: NDArray[np.float64]  # 3×3T, [R₁ R₂ …]: c·rot_cols gives every R_tᵀc
    offset: NDArray[np.float64]  # T×3, R_tᵀp_t + m_t
    half: NDArray[np.float64]  # T×3
    inflate: NDArray[np.float64]  # T

    @classmethod
    def of(cls, obstacles: Sequence[Obstacle]) -> _Bounds:
        rot = np.array([o.rot for o in obstacles], dtype=float).reshape(-1, 3, 3)
        pos = np.array([o.pos for o in obstacles], dtype=float).reshape(-1, 3)
        centre = np.array([o.bound_center for o in obstacles], dtype=float).reshape(-1, 3)
        return cls(
            rot_cols=np.concatenate(list(rot), axis=1) if len(rot) else np.zeros((3, 0)),
            offset=np.einsum("tj,tji->ti", pos, rot) + centre,
            half=np.array([o.bound_half for o in obstacles], dtype=float).reshape(-1, 3),
            inflate=np.array([o.bound_inflate for o in obstacles], dtype=float),
        )


class _NearPair(NamedTuple):
    """A body/target pair within the culling range, as FCL measured it at one q."""

    body: str
    link: int
    obstacle: Obstacle
    zone: ZoneConfig | None
    distance_m: float
    point: Vec  # nearest point on the body
    normal: tuple[float, float, float]  # unit, from the obstacle towards the body
    inside: bool  # a zone's allowed body inside it


@dataclass
class _FarPair:
    """A body/obstacle pair last found beyond the culling range, with the body's pose then."""

    distance_m: float
    center: tuple[float, float, float]
    quat: tuple[float, ...]  # the body's orientation (FCL's quaternion order)
    obj: fcl.CollisionObject
    version: int


class StateMonitor:
    """Pure continuous state monitor (see the module docstring).

    Per update, the link–obstacle distances cost: one vectorised broad phase (every body's
    bounding sphere against every obstacle's local bounding box, see
    :attr:`Obstacle.bound_center`), then FCL only for pairs the broad phase cannot rule out;
    a pair that FCL found beyond the culling range is skipped while the body cannot have moved
    close enough since (the distance drops by at most the motion of the body's points, bounded
    by its centre's displacement plus its radius times its rotation's chord). Jacobian work is
    done only for pairs within the culling range, and without an arm call per pair (see
    ``_PointKinematics``). While q and the obstacles stay exactly as they are, nothing is
    measured again."""

    def __init__(
        self,
        arm: Kinematics,
        config: MonitorConfig | None = None,
        *,
        max_speed_m_s: float = MAX_SPEED_M_S,
        model: ControllerModel | None = None,
    ) -> None:
        """``max_speed_m_s``: the command's Cartesian speed limit (``RemoteConfig.max_speed_m_s``;
        the twists handed in respect it), which sizes the culling range. ``model``: the robot
        controller the command goes to (:class:`remote_daemon.robot.SimRobot`), so the
        monitor predicts with what the robot does (None: the damped J⁺ of ``dls_damping``)."""
        self.arm = arm
        self.model = model
        self.config = config or MonitorConfig()
        why = speed_range_error(self.config.v_min_m_s, max_speed_m_s)
        if why is not None:
            raise ConfigError(why)
        self.max_speed_m_s = float(max_speed_m_s)
        self.counts: Counter[StatusCode] = Counter()
        self._obstacles: list[Obstacle] = []
        self._zones: list[tuple[ZoneConfig, Obstacle]] = [
            (z, Obstacle.from_zone(z)) for z in self.config.zones
        ]
        cfg = self.config
        self._cull_m = th_dist(self.max_speed_m_s, cfg.th_dist_coeffs) + cfg.cull_margin_m
        self._request = fcl.DistanceRequest(enable_nearest_points=True, enable_signed_distance=True)
        self._det_from_jacobian = type(arm).abs_det is ArmKinematics.abs_det
        self._lazy_bodies = type(arm).link_collision_objects is ArmKinematics.link_collision_objects
        self._points = _PointKinematics(arm)
        self._damping = cfg.dls_damping**2 * np.eye(6)  # λ²·I of J⁺
        self._targets: list[tuple[Obstacle, ZoneConfig | None]] = []
        self._bounds_key: tuple[int, ...] | None = None
        self._bounds: _Bounds | None = None
        self._radii: list[float] = []
        self._reach2_rows: list[list[float]] = []
        self._bounds_floats: list[tuple[Any, ...]] = []
        self._far: dict[int, _FarPair] = {}
        self._far_shape = (0, 0)
        self._near_key: tuple[bytes, tuple[int, ...]] | None = None
        self._near: list[_NearPair] = []
        self._rebuild_targets()

    # ----------------------------------------------------------- run-time settings

    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """The scene's collision objects (moved in place by the caller as the scene moves)."""
        self._obstacles = list(obstacles)
        self._rebuild_targets()

    @property
    def obstacles(self) -> tuple[Obstacle, ...]:
        return tuple(self._obstacles)

    # ----------------------------------------------------------- helpers

    def _rebuild_targets(self) -> None:
        cfg = self.config
        targets: list[tuple[Obstacle, ZoneConfig | None]] = []
        if cfg.collision_enabled:
            targets += [(o, None) for o in self._obstacles]
        if cfg.zones_enabled:
            targets += [(o, z) for z, o in self._zones]
        self._targets = targets
        self._bounds_key, self._bounds = None, None
        self._far.clear()
        self._near_key = None

    def _target_bounds(self) -> _Bounds:
        """The targets' broad-phase data, rebuilt only when one of them has moved."""
        key = tuple(o.version for o, _ in self._targets)
        if self._bounds is None or key != self._bounds_key:
            self._bounds = bounds = _Bounds.of([o for o, _ in self._targets])
            self._bounds_key = key
            self._radii = []
            # per target: Rᵀ's rows (R's columns), R ᵀp + m and the half extents, as floats
            frames = []
            for t in range(len(self._targets)):
                cols = bounds.rot_cols[:, 3 * t : 3 * t + 3].T.tolist()
                o0, o1, o2 = bounds.offset[t].tolist()
                h0, h1, h2 = bounds.half[t].tolist()
                frames.append(
                    (tuple(cols[0]), tuple(cols[1]), tuple(cols[2]), o0, o1, o2, h0, h1, h2)
                )
            self._bounds_floats = frames
        return self._bounds

    def _abs_det(self, q: Vec, jac: NDArray[np.float64]) -> float:
        if self._det_from_jacobian:
            return _abs_det_of(jac)  # the same number, without a second Jacobian
        return self.arm.abs_det(q)

    def _det_after(self, tick: _Tick, twist: Vec, dt_s: float, memo: dict[bytes, float]) -> float:
        key = twist.tobytes()
        after = memo.get(key)
        if after is None:
            after = self.arm.abs_det(tick.q + tick.jpinv @ twist * dt_s)
            memo[key] = after
        return after

    def _speed(self, twist: Vec) -> float:
        vx, vy, vz, wx, wy, wz = twist.tolist()
        lin = math.sqrt(vx * vx + vy * vy + vz * vz)
        ang = math.sqrt(wx * wx + wy * wy + wz * wz) * self.config.angular_length_m
        return math.hypot(lin, ang)

    # ----------------------------------------------------------- main entry

    def update(self, q: ArrayLike, twist: ArrayLike, dt_s: float) -> MonitorResult:
        """Correct ``twist`` (6,) for joint state ``q`` and control period ``dt_s``."""
        cfg = self.config
        qv = np.asarray(q, dtype=float).reshape(-1)
        cmd = np.asarray(twist, dtype=float).reshape(-1)
        jac = self.arm.jacobian(qv)
        det = self._abs_det(qv, jac)
        values = cmd.tolist()
        if (
            cmd.shape != (6,)
            or not all(map(math.isfinite, values))
            or not all(map(math.isfinite, qv.tolist()))
            or dt_s <= 0
        ):
            return self._finish(
                np.zeros(6), {StatusCode.INVALID_COMMAND}, cmd, math.inf, None, det, ()
            )
        if not cfg.enabled:
            return self._finish(cmd.copy(), set(), cmd, math.inf, None, det, ())
        codes: set[StatusCode] = set()

        # 1. angular speed cap (the linear speed was limited before: stage.rate_limit)
        capped = cmd.copy()
        if cfg.speed_limit_enabled:
            wx, wy, wz = values[3:]
            ang = math.sqrt(wx * wx + wy * wy + wz * wz)
            if ang > cfg.max_angular_rad_s:
                capped[3:] *= cfg.max_angular_rad_s / ang
                codes.add(StatusCode.SPEED_LIMITED)
        tick = _Tick(qv, jac, capped, self._damping, self.model)
        candidates = [capped]

        # 3./4. collision and zones (first: the singularity predictions move the arm's state)
        constraints: list[_Constraint] = []
        caps: list[float] = []
        proximities: list[Proximity] = []
        if self._targets:
            constraints, caps, proximities = self._proximity(tick, dt_s, codes)
            if constraints:
                projected, ok = _project(capped, constraints)
                candidates.append(projected if ok else np.zeros(6))
                if not ok:
                    codes.add(StatusCode.HALT_FOR_COLLISION)
            if caps:
                cap = min(caps)
                lin = _norm3(capped)
                if lin > cap:
                    zone = capped.copy()
                    zone[:3] *= cap / lin
                    candidates.append(zone)

        # 2. singularity
        det_memo: dict[bytes, float] = {}
        if cfg.singularity_enabled:
            sing = self._singularity(tick, det, dt_s, codes, det_memo)
            if sing is not None:
                candidates.append(sing)

        out = _axis_min(capped, candidates) if len(candidates) > 1 else capped
        if constraints:
            out, ok = _project(out, constraints)
            if not ok:
                out = np.zeros(6)
                codes.add(StatusCode.HALT_FOR_COLLISION)
        if cfg.singularity_enabled and det < cfg.th_det and np.any(out != 0.0):
            after = self._det_after(tick, out, dt_s, det_memo)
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
        vin = _norm3(cmd) if cmd.shape == (6,) else 0.0
        scale = _norm3(out) / vin if vin > 0 else 1.0
        return MonitorResult(out, ordered, dmin, nearest, det, scale, proximities)

    # ----------------------------------------------------------- mechanisms

    def _singularity(
        self,
        tick: _Tick,
        det: float,
        dt_s: float,
        codes: set[StatusCode],
        memo: dict[bytes, float],
    ) -> Vec | None:
        cfg = self.config
        twist = tick.twist
        if det >= cfg.th_det or not np.any(twist != 0.0):
            return None
        qdot = tick.qdot
        norm = float(np.sqrt(qdot @ qdot))
        if norm == 0.0:
            return None
        # direction test with a small probe step (the full step can jump across a narrow dip)
        probe = self.arm.abs_det(tick.q + qdot * (min(norm * dt_s, 1e-4) / norm))
        if probe >= det and self._det_after(tick, twist, dt_s, memo) >= det:
            return None  # moving away from the singularity is never slowed
        speed = self._speed(twist)
        allowed = sigmoid_speed(speed, det, cfg.th_det, cfg.v_min_m_s)
        scaled = twist * (allowed / speed) if speed > 0 else twist
        after_scaled = self._det_after(tick, scaled, dt_s, memo)
        if after_scaled < cfg.det_stop:
            codes.add(StatusCode.HALT_FOR_SINGULARITY)
            return np.zeros(6)
        if allowed < speed:
            codes.add(StatusCode.DECELERATE_FOR_SINGULARITY)
        return scaled

    def _candidate_pairs(self, bodies: Sequence[_BodyLike]) -> list[int]:
        """Indices b·T + t of the (body, target) pairs the broad phase cannot rule out: the
        distance from the body's bounding-sphere centre to the target's bounding box (in the
        target's frame), less both radii, is a lower bound on their distance. Plain floats:
        a few bodies against a few targets (numpy's per-call cost was most of it)."""
        bounds = self._target_bounds()
        radii = [b.radius_m for b in bodies]
        if radii != self._radii:
            # squared (cull + inflate + radius): the comparison needs no square root
            base = self._cull_m + 1e-9
            self._radii = radii
            self._reach2_rows = [
                [(base + inflate + r) ** 2 for inflate in bounds.inflate.tolist()] for r in radii
            ]
        frames = self._bounds_floats
        out: list[int] = []
        k = 0
        for body, reach2 in zip(bodies, self._reach2_rows, strict=True):
            c = body.center
            cx, cy, cz = float(c[0]), float(c[1]), float(c[2])
            for (r0, r1, r2, o0, o1, o2, h0, h1, h2), limit in zip(frames, reach2, strict=True):
                # the centre in the target's frame, less the box's half extents (0 inside)
                gx = abs(cx * r0[0] + cy * r0[1] + cz * r0[2] - o0) - h0
                gy = abs(cx * r1[0] + cy * r1[1] + cz * r1[2] - o1) - h1
                gz = abs(cx * r2[0] + cy * r2[1] + cz * r2[2] - o2) - h2
                gap2 = 0.0
                if gx > 0.0:
                    gap2 += gx * gx
                if gy > 0.0:
                    gap2 += gy * gy
                if gz > 0.0:
                    gap2 += gz * gz
                if gap2 <= limit:
                    out.append(k)
                k += 1
        return out

    def _still_far(self, k: int, body: _BodyLike, obstacle: Obstacle) -> bool:
        """Whether pair ``k``, found beyond the culling range before, is provably still there:
        no point of the body has moved by more than |Δcentre| + radius·‖ΔR‖₂ since (the
        distance falls by at most that)."""
        far = self._far.get(k)
        if far is None or far.obj is not body.obj or far.version != obstacle.version:
            return False
        c = body.center
        dx, dy, dz = (
            float(c[0]) - far.center[0],
            float(c[1]) - far.center[1],
            float(c[2]) - far.center[2],
        )
        qa, qb, qc, qd = _quat_of(body)
        e, f, g, h = far.quat
        # ‖R − R₀‖₂ = 2·sin(θ/2), and cos(θ/2) = |q·q₀| for unit quaternions
        cos_half = min(abs(qa * e + qb * f + qc * g + qd * h), 1.0)
        chord = 2.0 * math.sqrt(1.0 - cos_half * cos_half)
        moved = math.sqrt(dx * dx + dy * dy + dz * dz) + float(body.radius_m) * chord
        return far.distance_m - moved - 1e-7 > self._cull_m  # 1e-7: rounding of the chord

    def _near_pairs(self, q: Vec) -> list[_NearPair]:
        """Every (body, target) pair within the culling range at ``q``, with FCL's distance,
        nearest point and normal. Kept while q and every target stay exactly as they are (a
        robot holding still costs no collision query at all)."""
        key = (q.tobytes(), tuple(o.version for o, _ in self._targets))
        if key == self._near_key:
            return self._near
        cull = self._cull_m
        targets = self._targets
        # ArmKinematics itself: the bodies' FCL objects are placed only when measured
        lazy = self._lazy_bodies
        bodies = (
            self.arm.link_collision_objects(q, place=False)  # type: ignore[call-arg]
            if lazy
            else self.arm.link_collision_objects(q)
        )
        n_targets = len(targets)
        if (len(bodies), n_targets) != self._far_shape:
            self._far.clear()
            self._far_shape = (len(bodies), n_targets)
        request = self._request
        near: list[_NearPair] = []
        for k in self._candidate_pairs(bodies):
            b, t = divmod(k, n_targets)
            body = bodies[b]
            obstacle, zone = targets[t]
            if k in self._far and self._still_far(k, body, obstacle):
                continue
            if lazy:
                ArmKinematics.place(body)  # type: ignore[arg-type]
            result = fcl.DistanceResult()
            dist = float(fcl.distance(body.obj, obstacle.obj, request, result))
            if dist > cull:
                c = body.center
                self._far[k] = _FarPair(
                    dist,
                    (float(c[0]), float(c[1]), float(c[2])),
                    _quat_of(body),
                    body.obj,
                    obstacle.version,
                )
                continue
            self._far.pop(k, None)
            pb, po = result.nearest_points
            bx, by, bz = float(pb[0]), float(pb[1]), float(pb[2])
            gx, gy, gz = bx - float(po[0]), by - float(po[1]), bz - float(po[2])
            gap = math.sqrt(gx * gx + gy * gy + gz * gz)
            p_body = np.array((bx, by, bz))
            if dist > 1e-6 and gap > 1e-9:
                normal = (gx / gap, gy / gap, gz / gap)
            else:
                nx, ny, nz = obstacle.normal_at(p_body).tolist()
                normal = (nx, ny, nz)
            inside = False
            if zone is not None and body.name in zone.allowed:
                inside = dist <= 0.0 or obstacle.contains(body.center)
            near.append(
                _NearPair(body.name, body.link, obstacle, zone, dist, p_body, normal, inside)
            )
        self._near_key, self._near = key, near
        return near

    def _proximity(
        self, tick: _Tick, dt_s: float, codes: set[StatusCode]
    ) -> tuple[list[_Constraint], list[float], list[Proximity]]:
        cfg = self.config
        constraints: list[_Constraint] = []
        caps: list[float] = []
        proximities: list[Proximity] = []
        near = self._near_pairs(tick.q)
        if not near:
            return constraints, caps, proximities
        points = self._points
        points.begin(tick)
        for pair in near:
            dist, p_body, obstacle, zone = pair.distance_m, pair.point, pair.obstacle, pair.zone
            nx, ny, nz = pair.normal
            jref, mask, rx, ry, rz, vx, vy, vz = points.at(pair.link, p_body)
            approach = -(nx * vx + ny * vy + nz * vz)
            proximities.append(
                Proximity(
                    pair.body, obstacle.name, dist, np.array(pair.normal), p_body.copy(), approach
                )
            )
            speed_pt = math.sqrt(vx * vx + vy * vy + vz * vz)
            if zone is not None and pair.body in zone.allowed:
                g_of = partial(_approach_row, jref, mask, (rx, ry, rz), pair.normal, tick)
                self._zone_rule(
                    zone, pair.inside, dist, approach, speed_pt, g_of, constraints, caps, codes
                )
                continue
            if approach <= 0.0:
                continue
            threshold = th_dist(speed_pt, cfg.th_dist_coeffs)
            allowed = approach
            if dist < threshold:
                allowed = min(approach, sigmoid_speed(approach, dist, threshold, cfg.v_min_m_s))
            halt = dist - allowed * dt_s < cfg.d_stop_m
            if halt:
                allowed = 0.0
            if allowed < approach:  # (always when halting: approach > 0)
                g = _approach_row(jref, mask, (rx, ry, rz), pair.normal, tick)
                if float(g @ g) < 1e-12:
                    continue  # the command cannot move this point: nothing to correct
                codes.add(
                    StatusCode.HALT_FOR_COLLISION if halt else StatusCode.DECELERATE_FOR_COLLISION
                )
                constraints.append(_Constraint(g, allowed))
        return constraints, caps, proximities

    def _zone_rule(
        self,
        zone: ZoneConfig,
        inside: bool,
        dist: float,
        approach: float,
        speed_pt: float,
        g_of: Callable[[], Vec],
        constraints: list[_Constraint],
        caps: list[float],
        codes: set[StatusCode],
    ) -> None:
        cfg = self.config
        if inside:
            caps.append(zone.v_restricted_m_s)
            codes.add(StatusCode.RESTRICTED_ZONE)
            return
        if approach <= zone.v_restricted_m_s:
            return
        threshold = th_dist(speed_pt, cfg.th_dist_coeffs)
        if dist >= threshold:
            return
        allowed = max(
            sigmoid_speed(approach, dist, threshold, cfg.v_min_m_s), zone.v_restricted_m_s
        )
        if allowed < approach:
            g = g_of()
            if float(g @ g) < 1e-12:
                return
            constraints.append(_Constraint(g, allowed))
            codes.add(StatusCode.RESTRICTED_ZONE)


def _approach_row(
    jac: NDArray[np.float64],
    mask: NDArray[np.float64] | None,
    r: tuple[float, float, float],
    n: tuple[float, float, float],
    tick: _Tick,
) -> Vec:
    """g = −(J_pt,lin·J⁺)ᵀ·n, so that a point's approach speed along −n is g·twist.

    With the point's Jacobian given by a reference, a column mask and an offset r (see
    _PointKinematics.at), J_pt,linᵀ·n = mask·(J_linᵀ·n + J_angᵀ·(r × n))."""
    rx, ry, rz = r
    nx, ny, nz = n
    w = jac.T @ np.array((nx, ny, nz, ry * nz - rz * ny, rz * nx - rx * nz, rx * ny - ry * nx))
    if mask is not None:
        w *= mask
    return -(tick.jpinv.T @ w)


def _quat_of(body: _BodyLike) -> tuple[float, float, float, float]:
    """A body's orientation in FCL's (w, x, y, z): carried by ArmKinematics' bodies (whose
    objects may not be placed yet), else read from the object."""
    quat = getattr(body, "quat_wxyz", None)
    w, x, y, z = quat if quat is not None else body.obj.getQuatRotation().tolist()
    return (float(w), float(x), float(y), float(z))


def _norm3(v: Vec) -> float:
    """‖v[:3]‖ on floats (a numpy norm of a 3-vector costs ~1 µs)."""
    x, y, z = float(v[0]), float(v[1]), float(v[2])
    return math.sqrt(x * x + y * y + z * z)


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
