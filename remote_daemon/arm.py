"""Arm kinematics for any URDF, on its own PyBullet DIRECT client.

:class:`ArmKinematics` loads a URDF with a fixed base into a private physics client (so several
instances coexist with each other and with any simulation client) and answers kinematic
questions for a joint vector ``q`` passed in by the caller:

- joint limits of the movable joints (``lower``, ``upper``),
- forward kinematics of the *tool point* (a configurable offset from the last link's URDF
  frame, e.g. a 0.1 m marker along its z axis): :meth:`ArmKinematics.fk`,
- the 6×n geometric Jacobian of the tool point (rows: linear xyz, angular xyz, base frame)
  and of any point on any link: :meth:`ArmKinematics.jacobian`,
  :meth:`ArmKinematics.point_jacobian`,
- manipulability √det(J·Jᵀ) and, for a square Jacobian, |det J|:
  :meth:`ArmKinematics.manipulability`, :meth:`ArmKinematics.abs_det`,
- inverse kinematics (PyBullet's damped IK as first guess, refined by damped least squares on
  the exact tool point): :meth:`ArmKinematics.ik`,
- collision geometry of every moving link plus the tool as python-fcl objects placed at ``q``:
  :meth:`ArmKinematics.link_collision_objects`.

Quaternions are ``(x, y, z, w)`` as in PyBullet. Everything is expressed in the world frame of
the private client, where the base sits at ``base_pos``/``base_quat``.

PyBullet details worth knowing (checked against finite differences in tests/test_arm.py):
collision shapes from ``getCollisionShapeData`` are expressed in a link's *inertial* (centre of
mass) frame, while ``calculateJacobian``'s ``localPosition`` is measured in the link's *URDF*
frame (pybullet 3.2.7, despite its documentation saying "around its center of mass").
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import fcl
import numpy as np
import pybullet as p
import pybullet_data
import trimesh
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import lapack
from scipy.spatial.transform import Rotation

from shared import quat as qt
from shared.errors import ConfigError, SceneError

DEFAULT_URDF = "xarm/xarm6_robot.urdf"
TOOL_NAME = "tool"

Vec = NDArray[np.float64]
Vec3f = tuple[float, float, float]
Quatf = tuple[float, float, float, float]


@dataclass(frozen=True)
class _Shape:
    """One collision shape of a link, relative to the link's inertial frame."""

    geometry: fcl.CollisionGeometry
    local_pos: Vec
    local_rot: Vec  # 3×3
    radius_m: float  # bounding-sphere radius about local_pos


class CollisionBody(NamedTuple):
    """One collision shape of a robot body, placed at the last ``q`` asked for (a named tuple:
    seven are made per monitor update, and a frozen dataclass's ``__init__`` costs 5× one).

    ``link`` is the PyBullet link index (``-1`` for the base, ``n_links`` for the tool);
    ``name`` the URDF link name or ``"tool"``. The ``obj`` is reused between calls and
    moved in place by :meth:`ArmKinematics.link_collision_objects`.
    """

    name: str
    link: int
    obj: fcl.CollisionObject
    center: Vec  # world bounding-sphere centre (the FCL object's translation)
    radius_m: float
    quat_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)  # its orientation


def _as_vec(x: ArrayLike, n: int, what: str) -> Vec:
    arr = np.asarray(x, dtype=float).reshape(-1)
    if arr.shape != (n,):
        raise ValueError(f"{what} must have {n} elements, got shape {np.shape(x)}")
    return arr


class ArmKinematics:
    """Kinematics of a fixed-base arm loaded from ``urdf_path`` (see module docstring).

    ``tool_offset_m`` is either a distance along the last link's z axis or an xyz offset in
    that link's URDF frame. ``tool_radius_m`` is the radius of the tool's collision capsule,
    which runs from the last link's origin to the tool point (no capsule when the offset is 0).
    ``tool_link`` selects the link carrying the tool (default: the last link).
    """

    def __init__(
        self,
        urdf_path: str = DEFAULT_URDF,
        tool_offset_m: float | Sequence[float] = 0.0,
        *,
        tool_radius_m: float = 0.01,
        tool_link: int | None = None,
        base_pos: Sequence[float] = (0.0, 0.0, 0.0),
        base_quat: Sequence[float] = (0.0, 0.0, 0.0, 1.0),
        ik_damping: float = 0.05,
        ik_iterations: int = 60,
        ik_tolerance_m: float = 1e-5,
        ik_local_radius_m: float = 0.02,
    ) -> None:
        self._cid = p.connect(p.DIRECT)
        try:
            p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=self._cid)
            try:
                self._body = p.loadURDF(
                    urdf_path,
                    basePosition=list(base_pos),
                    baseOrientation=list(base_quat),
                    useFixedBase=True,
                    physicsClientId=self._cid,
                )
            except p.error as err:
                raise SceneError(f"cannot load URDF {urdf_path!r}: {err}") from None
            self._setup(tool_offset_m, tool_radius_m, tool_link)
        except BaseException:
            p.disconnect(self._cid)
            raise
        self.ik_damping = float(ik_damping)
        self.ik_iterations = int(ik_iterations)
        self.ik_tolerance_m = float(ik_tolerance_m)
        self.ik_local_radius_m = float(ik_local_radius_m)
        self._q_set: tuple[float, ...] | None = None

    # ---------------------------------------------------------------- setup

    def _setup(
        self, tool_offset_m: float | Sequence[float], tool_radius_m: float, tool_link: int | None
    ) -> None:
        cid, body = self._cid, self._body
        self.n_links = p.getNumJoints(body, physicsClientId=cid)
        movable: list[int] = []
        lower: list[float] = []
        upper: list[float] = []
        names: list[str] = []
        parents: list[int] = []
        for j in range(self.n_links):
            info = p.getJointInfo(body, j, physicsClientId=cid)
            names.append(info[12].decode())
            parents.append(int(info[16]))
            if info[2] in (p.JOINT_REVOLUTE, p.JOINT_PRISMATIC):
                movable.append(j)
                lo, hi = float(info[8]), float(info[9])
                if hi < lo:  # unlimited joint
                    lo, hi = -np.pi * 2, np.pi * 2
                lower.append(lo)
                upper.append(hi)
        if not movable:
            raise SceneError("the URDF has no movable joints")
        self.joint_indices: tuple[int, ...] = tuple(movable)
        self._joint_list = list(movable)
        self.n_dof = len(movable)
        self.lower: Vec = np.array(lower)
        self.upper: Vec = np.array(upper)
        self.link_names: tuple[str, ...] = tuple(names)
        # a link moves if a movable joint lies between it and the base
        moving = [False] * self.n_links
        for j in range(self.n_links):
            moving[j] = j in movable or (parents[j] >= 0 and moving[parents[j]])
        self.moving_links: tuple[int, ...] = tuple(j for j in range(self.n_links) if moving[j])

        self.tool_link = self.n_links - 1 if tool_link is None else int(tool_link)
        if not 0 <= self.tool_link < self.n_links:
            raise ConfigError(f"tool_link must be in [0, {self.n_links}), got {tool_link}")
        if isinstance(tool_offset_m, int | float):
            offset = np.array([0.0, 0.0, float(tool_offset_m)])
        else:
            offset = _as_vec(tool_offset_m, 3, "tool_offset_m")
        self.tool_offset_m: Vec = offset
        self._tool_offset = (float(offset[0]), float(offset[1]), float(offset[2]))
        self._zeros = [0.0] * self.n_dof
        self.tool_radius_m = float(tool_radius_m)

        # inertial frame of every link in its URDF frame (for COM <-> link frame conversion)
        self._inertial: dict[int, tuple[Vec, Vec]] = {}
        for j in range(self.n_links):
            st = p.getLinkState(body, j, physicsClientId=cid)
            self._inertial[j] = (np.array(st[2]), np.array(st[3]))
        ipos, iquat = self._inertial[self.tool_link]
        r_i = Rotation.from_quat(iquat)

        self._shapes: dict[int, list[_Shape]] = {j: self._link_shapes(j) for j in self.moving_links}
        length = float(np.linalg.norm(offset))
        self._tool_shape: _Shape | None = None
        if length > 0.0:
            # capsule along the offset direction, from the link origin to the tool point,
            # expressed in the tool link's inertial frame
            axis = offset / length
            rot = _rotation_z_to(axis)
            centre_link = offset / 2.0
            local_pos = r_i.inv().apply(centre_link - ipos)
            local_rot = r_i.inv().as_matrix() @ rot
            self._tool_shape = _Shape(
                fcl.Capsule(self.tool_radius_m, length),
                local_pos,
                local_rot,
                length / 2.0 + self.tool_radius_m,
            )
        self._bodies: list[tuple[int, str, _Shape, fcl.CollisionObject]] = []
        for j in self.moving_links:
            for shape in self._shapes[j]:
                self._bodies.append(
                    (j, self.link_names[j], shape, fcl.CollisionObject(shape.geometry))
                )
        if self._tool_shape is not None:
            self._bodies.append(
                (
                    self.n_links,
                    TOOL_NAME,
                    self._tool_shape,
                    fcl.CollisionObject(self._tool_shape.geometry),
                )
            )
        self._make_collision_plan()

    def _link_shapes(self, link: int) -> list[_Shape]:
        shapes: list[_Shape] = []
        for data in p.getCollisionShapeData(self._body, link, physicsClientId=self._cid):
            geom_type, dims, fname = data[2], data[3], data[4]
            pos, quat = np.array(data[5]), np.array(data[6])
            rot = Rotation.from_quat(quat).as_matrix()
            geom: fcl.CollisionGeometry
            if geom_type == p.GEOM_BOX:
                geom, radius = fcl.Box(*dims), float(np.linalg.norm(dims)) / 2.0
            elif geom_type == p.GEOM_SPHERE:
                geom, radius = fcl.Sphere(dims[0]), float(dims[0])
            elif geom_type == p.GEOM_CAPSULE:
                geom, radius = fcl.Capsule(dims[1], dims[0]), dims[0] / 2.0 + dims[1]
            elif geom_type == p.GEOM_CYLINDER:
                geom, radius = fcl.Cylinder(dims[1], dims[0]), float(np.hypot(dims[0] / 2, dims[1]))
            elif geom_type == p.GEOM_MESH:
                geom, radius = _mesh_bvh(fname.decode(), np.asarray(dims, dtype=float))
            else:
                continue  # planes/heightfields are never robot links
            shapes.append(_Shape(geom, pos, rot, radius))
        return shapes

    def close(self) -> None:
        """Disconnect the private physics client (idempotent)."""
        if self._cid >= 0:
            p.disconnect(self._cid)
            self._cid = -1

    def __enter__(self) -> ArmKinematics:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---------------------------------------------------------------- state

    def clip(self, q: ArrayLike) -> Vec:
        """``q`` clipped to the joint limits (np.clip's result; its dispatch costs 3× this)."""
        return np.minimum(np.maximum(_as_vec(q, self.n_dof, "q"), self.lower), self.upper)

    def _set(self, q: ArrayLike) -> Vec:
        qv = _as_vec(q, self.n_dof, "q")
        key = tuple(qv.tolist())
        if key != self._q_set:
            # one call for every joint (3 µs here, against 11 µs for six resetJointState)
            p.resetJointStatesMultiDof(
                self._body, self._joint_list, [[v] for v in key], physicsClientId=self._cid
            )
            self._q_set = key
        return qv

    def _com_pose(self, link: int) -> tuple[Vec, Vec]:
        """World pose (pos, quat) of a link's inertial frame at the current state."""
        st = p.getLinkState(
            self._body, link, computeForwardKinematics=True, physicsClientId=self._cid
        )
        return np.array(st[0]), np.array(st[1])

    def link_pose(self, q: ArrayLike, link: int) -> tuple[Vec, Vec]:
        """World pose (pos, quat xyzw) of a link's URDF frame at ``q``."""
        self._set(q)
        st = p.getLinkState(
            self._body, link, computeForwardKinematics=True, physicsClientId=self._cid
        )
        return np.array(st[4]), np.array(st[5])

    def link_positions(self, q: ArrayLike, links: tuple[int, ...]) -> list[tuple[float, ...]]:
        """World positions of several links' URDF frames at ``q``, in one PyBullet call (one
        forward-kinematics pass; ``link_pose`` per link repeats it for each)."""
        self._set(q)
        states = p.getLinkStates(
            self._body, list(links), computeForwardKinematics=True, physicsClientId=self._cid
        )
        return [tuple(st[4]) for st in states]

    def fk(self, q: ArrayLike) -> tuple[Vec, Vec]:
        """World pose of the tool point at ``q``: position (3,), quaternion xyzw (4,).

        The tool frame has the tool link's orientation."""
        pos, quat = self.fk_floats(q)
        return np.array(pos), np.array(quat)

    def fk_floats(self, q: ArrayLike) -> tuple[Vec3f, Quatf]:
        """:meth:`fk` as plain floats (the 1 kHz loops' form: no array per call)."""
        self._set(q)
        st = p.getLinkState(
            self._body, self.tool_link, computeForwardKinematics=True, physicsClientId=self._cid
        )
        lpos, lquat = st[4], st[5]
        ox, oy, oz = qt.rotate(lquat, self._tool_offset)
        return (lpos[0] + ox, lpos[1] + oy, lpos[2] + oz), lquat

    # ---------------------------------------------------------------- Jacobians

    def _jac_local(self, q: Vec, link: int, local_link: qt.Floats) -> NDArray[np.float64]:
        """Jacobian of a point given in ``link``'s URDF frame."""
        zeros = self._zeros
        lin, ang = p.calculateJacobian(
            self._body,
            link,
            (float(local_link[0]), float(local_link[1]), float(local_link[2])),
            q.tolist(),
            zeros,
            zeros,
            physicsClientId=self._cid,
        )
        return np.array((*lin, *ang))

    def jacobian(self, q: ArrayLike) -> NDArray[np.float64]:
        """6×n geometric Jacobian of the tool point at ``q`` (rows: v_xyz, ω_xyz).

        PyBullet's calculateJacobian takes ``q`` itself and leaves the body's state alone
        (bit-identical whatever the state: tests/test_arm.py), so no state is set here."""
        return self._jac_local(_as_vec(q, self.n_dof, "q"), self.tool_link, self._tool_offset)

    def point_jacobian(
        self, q: ArrayLike, link: int, point_world: ArrayLike
    ) -> NDArray[np.float64]:
        """6×n Jacobian of a point fixed to ``link`` that is at ``point_world`` at ``q``.

        ``link == n_links`` means the tool (same as the tool link). A static link (the base)
        gives zeros."""
        qv = self._set(q)
        if link >= self.n_links:
            link = self.tool_link
        if link < 0 or link not in self.moving_links:
            return np.zeros((6, self.n_dof))
        st = p.getLinkState(
            self._body, link, computeForwardKinematics=True, physicsClientId=self._cid
        )
        lpos, lquat = st[4], st[5]
        pw = _as_vec(point_world, 3, "point_world")
        local = qt.inv_rotate(
            lquat, (float(pw[0]) - lpos[0], float(pw[1]) - lpos[1], float(pw[2]) - lpos[2])
        )
        return self._jac_local(qv, link, local)

    def manipulability(self, q: ArrayLike) -> float:
        """Yoshikawa manipulability √det(J·Jᵀ) of the tool Jacobian."""
        jac = self.jacobian(q)
        return float(np.sqrt(max(np.linalg.det(jac @ jac.T), 0.0)))

    def abs_det(self, q: ArrayLike) -> float:
        """|det J| for a square (6×6) Jacobian, else the manipulability √det(J·Jᵀ)."""
        jac = self.jacobian(q)
        if jac.shape[0] == jac.shape[1]:
            return float(abs(np.linalg.det(jac)))
        return float(np.sqrt(max(np.linalg.det(jac @ jac.T), 0.0)))

    # ---------------------------------------------------------------- IK

    def ik(
        self,
        target_pos: ArrayLike,
        target_quat: ArrayLike | None = None,
        q_seed: ArrayLike | None = None,
    ) -> Vec:
        """Joint vector placing the tool point at ``target_pos`` (and orientation
        ``target_quat`` if given), near ``q_seed`` (default: the middle of the limits).

        A seed already within ``ik_local_radius_m`` (and 0.2 rad) of the target is refined
        directly (the controller's case: a 250 Hz target moves millimetres per tick, so one
        or two iterations converge and no guess is needed). Otherwise PyBullet's damped IK on
        the tool link gives a first guess, and whichever of the seed and the guess is closer
        starts the damped-least-squares refinement on the exact tool point, so small target
        steps never jump to another branch. The result is clipped to the joint limits; an
        unreachable target returns the best effort (check with :meth:`fk`)."""
        tpos = _as_vec(target_pos, 3, "target_pos")
        tquat = None if target_quat is None else _as_vec(target_quat, 4, "target_quat")
        seed = (self.lower + self.upper) / 2.0 if q_seed is None else self.clip(q_seed)
        err = self._error_vec(seed, tpos, tquat)
        q = seed
        if _err_norm(err, 0) > self.ik_local_radius_m or _err_norm(err, 3) > 0.2:
            q_guess = self._pybullet_guess(seed, tpos, tquat)
            err_guess = self._error_vec(q_guess, tpos, tquat)
            if _pose_score(err_guess) < _pose_score(err):
                q, err = q_guess, err_guess
        lam2 = self.ik_damping**2
        rows = 6 if tquat is not None else 3
        damping = lam2 * np.eye(rows)
        for _ in range(self.ik_iterations):
            if _err_norm(err, 0) < self.ik_tolerance_m and (
                tquat is None or _err_norm(err, 3) < 1e-4
            ):
                break
            jac = self.jacobian(q)[:rows]
            dq = jac.T @ _solve(jac @ jac.T + damping, err[:rows])
            q = self.clip(q + dq)
            err = self._error_vec(q, tpos, tquat)
        return q

    def _pybullet_guess(self, seed: Vec, tpos: Vec, tquat: Vec | None) -> Vec:
        """PyBullet's damped IK of the tool link for the tool-point target (a first guess)."""
        self._set(seed)
        extra: list[list[float]] = []
        if tquat is None:
            _, cur_quat = self.fk(seed)
            off = qt.rotate(cur_quat, self._tool_offset)
        else:
            off = qt.rotate(tquat, self._tool_offset)
            extra = [tquat.tolist()]
        link_target = [float(tpos[i]) - off[i] for i in range(3)]
        guess = p.calculateInverseKinematics(
            self._body,
            self.tool_link,
            link_target,
            *extra,
            lowerLimits=list(self.lower),
            upperLimits=list(self.upper),
            jointRanges=list(self.upper - self.lower),
            restPoses=list(seed),
            jointDamping=[self.ik_damping] * self.n_dof,
            currentPositions=list(seed),
            maxNumIterations=50,
            physicsClientId=self._cid,
        )
        return self.clip(np.asarray(guess[: self.n_dof], dtype=float))

    def _error_vec(self, q: Vec, tpos: Vec, tquat: Vec | None) -> Vec:
        """(position error, rotation-vector error) of the tool at ``q`` toward the target."""
        pos, quat = self.fk_floats(q)
        rx = ry = rz = 0.0
        if tquat is not None:
            rx, ry, rz = qt.relative_rotvec(tquat, quat)
        return np.array((tpos[0] - pos[0], tpos[1] - pos[1], tpos[2] - pos[2], rx, ry, rz))

    # ---------------------------------------------------------------- collision

    def link_collision_objects(self, q: ArrayLike, *, place: bool = True) -> list[CollisionBody]:
        """FCL collision objects of every moving link (one per collision shape) and of the
        tool capsule, placed at ``q``. The fixed base is left out (it is bolted to whatever
        it stands on). The objects are reused and moved in place on every call.

        One ``getLinkStates`` call for all carrying links and float quaternion products per
        body (this runs in the state monitor's every controller tick). ``place=False`` leaves
        the FCL objects where they were: each body still carries its pose (``center``,
        ``quat_wxyz``), and :meth:`place` moves one object there when it is to be measured
        (the monitor measures only the bodies its broad phase keeps)."""
        self._set(q)
        carriers, plan = self._collision_plan
        states = p.getLinkStates(
            self._body, carriers, computeForwardKinematics=True, physicsClientId=self._cid
        )
        out: list[CollisionBody] = []
        for ci, link, name, obj, local_pos, local_quat, radius in plan:
            st = states[ci]
            cpos, cquat = st[0], st[1]
            ox, oy, oz = qt.rotate(cquat, local_pos)
            wpos = np.array((cpos[0] + ox, cpos[1] + oy, cpos[2] + oz))
            x, y, z, w = qt.mul(cquat, local_quat)
            body = CollisionBody(name, link, obj, wpos, radius, (w, x, y, z))  # fcl's order
            if place:
                self.place(body)
            out.append(body)
        return out

    @staticmethod
    def place(body: CollisionBody) -> None:
        """Move the body's FCL object to the body's pose (the two setters are one Transform's
        work without making one)."""
        body.obj.setTranslation(body.center)
        body.obj.setQuatRotation(np.array(body.quat_wxyz))

    def _make_collision_plan(self) -> None:
        """Per collision body: its carrying link's index in one getLinkStates call and its
        pose in that link's inertial frame as (position, quaternion) floats."""
        carriers: list[int] = []
        plan: list[tuple[int, int, str, fcl.CollisionObject, Vec3f, Quatf, float]] = []
        for link, name, shape, obj in self._bodies:
            carrier = self.tool_link if link == self.n_links else link
            if carrier not in carriers:
                carriers.append(carrier)
            lq = Rotation.from_matrix(shape.local_rot).as_quat()
            lp = shape.local_pos
            plan.append(
                (
                    carriers.index(carrier),
                    link,
                    name,
                    obj,
                    (float(lp[0]), float(lp[1]), float(lp[2])),
                    (float(lq[0]), float(lq[1]), float(lq[2]), float(lq[3])),
                    shape.radius_m,
                )
            )
        self._collision_plan = (carriers, plan)


def solve_or_none(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """``a⁻¹·b`` (``b`` a vector or a matrix) by LAPACK's dgesv directly (numpy's solve is the
    same LU at 5× the call cost; the two round differently in the last bit now and then); None
    when the LU meets an exactly zero pivot (a singular ``a``). dgesv's ``x`` is a float64
    array already, so it is returned as is (an ``np.asarray`` costs 0.1 µs, the whole call 1)."""
    x: NDArray[np.float64]
    _, _, x, info = lapack.dgesv(a, b)
    return x if info == 0 else None


def _solve(a: NDArray[np.float64], b: Vec) -> Vec:
    """:func:`solve_or_none`; a singular ``a``: numpy's solve (it raises)."""
    x = solve_or_none(a, b)
    return np.asarray(np.linalg.solve(a, b), dtype=float) if x is None else x


def _err_norm(err: Vec, start: int) -> float:
    """The norm of ``err[start:start + 3]`` (plain floats: cheaper than numpy on 3-vectors)."""
    a, b, c = float(err[start]), float(err[start + 1]), float(err[start + 2])
    return math.sqrt(a * a + b * b + c * c)


def _pose_score(err: Vec) -> float:
    """How far a pose is from its target: metres plus 0.1 m per radian."""
    return _err_norm(err, 0) + 0.1 * _err_norm(err, 3)


def _rotation_z_to(axis: Vec) -> NDArray[np.float64]:
    """A rotation matrix taking +z onto the unit vector ``axis``."""
    z = np.array([0.0, 0.0, 1.0])
    cross = np.cross(z, axis)
    if np.linalg.norm(cross) < 1e-12:
        return np.eye(3) if axis[2] > 0 else np.diag([1.0, -1.0, -1.0])
    angle = float(np.arccos(np.clip(np.dot(z, axis), -1.0, 1.0)))
    return Rotation.from_rotvec(cross / np.linalg.norm(cross) * angle).as_matrix()


_MESH_CACHE: dict[tuple[str, tuple[float, ...]], tuple[NDArray[np.float64], NDArray[np.int64]]] = {}


def mesh_arrays(
    path: str, scale: Sequence[float] = (1.0, 1.0, 1.0)
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Vertices (scaled) and triangle indices of a mesh file, all parts concatenated."""
    key = (path, tuple(float(s) for s in scale))
    if key not in _MESH_CACHE:
        if not os.path.exists(path):
            raise SceneError(f"collision mesh {path!r} does not exist")
        mesh = trimesh.load(path, force="mesh", process=False)
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            raise SceneError(f"collision mesh {path!r} has no triangles")
        _MESH_CACHE[key] = (
            np.asarray(mesh.vertices, dtype=float) * np.asarray(scale, dtype=float),
            np.asarray(mesh.faces, dtype=np.int64),
        )
    return _MESH_CACHE[key]


def bvh_from_arrays(verts: NDArray[np.float64], faces: NDArray[np.int64]) -> fcl.BVHModel:
    """An FCL BVH (OBBRSS) model of a triangle mesh."""
    model = fcl.BVHModel()
    model.beginModel(len(verts), len(faces))
    model.addSubModel(verts, faces)
    model.endModel()
    return model


def _mesh_bvh(path: str, scale: Vec) -> tuple[fcl.BVHModel, float]:
    verts, faces = mesh_arrays(path, tuple(scale))
    return bvh_from_arrays(verts, faces), float(np.max(np.linalg.norm(verts, axis=1)))
