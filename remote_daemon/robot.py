"""The robot behind a small contract, and the simulated arm with a compliant marker.

:class:`RobotDriver` is what the remote core talks to (connect, state, command, hold, resume,
update, close). A real arm (e.g. an xArm through xarm-python-sdk: ``set_mode(1)`` servo mode
and ``set_servo_cartesian`` at its own controller rate) implements the same methods; the
controller never sees which one it has.

:class:`SimRobot` is a kinematic simulation on :class:`remote_daemon.arm.ArmKinematics` (any
URDF, default the xArm 6 of ``pybullet_data``):

- Cartesian target → IK (seeded with the current joints, so no branch jumps) → joint rates
  through a *kinematic limiter* (per-joint speed and acceleration limits, braking so a far
  target is approached without overshoot), at ``controller_hz`` (default 250 Hz; 60 Hz works;
  up to 1 kHz). Between controller ticks the joints move at the rate chosen at the last tick
  (a joint-velocity servo), so :meth:`SimRobot.state` is continuous at 1 kHz.
- Tracking: a target moving at constant speed would be reached one controller period late; the
  simulator extrapolates the target by its rate over the last period (feed-forward), so a
  steadily moving target is tracked with no lag (only its acceleration shows as error). The
  limiter turns any remaining step into motion within the joint limits.
- Tool speed cap: the joint rates of a controller tick are scaled down so the tool's own
  Cartesian speed (J·q̇) stays within ``tool_speed_limit_m_s`` (the command is rate-limited
  too, but catching up a lag would otherwise move the tool faster than its command).
- Compliant marker tool (~0.1 m, pointing down): :class:`CompliantMarker`. When the
  uncompressed tip would be below the board surface the marker compresses along its axis;
  force = k_tool · compression (capped at ``max_compression_m``; beyond it the marker is
  bottomed out and the force stays at its cap). The board's true pose comes from a
  :class:`ToolWorld` (the remote scene), so the measured tool force is the simulated sensor.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field

from remote_daemon.arm import DEFAULT_URDF, ArmKinematics, solve_or_none
from shared import quat as qt
from shared.config import Frozen
from shared.errors import DeviceError

Vec = NDArray[np.float64]
Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
#: Tool pointing straight down (180° about x): the tool link's +z is world −z.
TOOL_DOWN_XYZW: Quat = (1.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class RobotState:
    """The robot as measured: joints, tool-tip pose and velocity (world), tool wrench."""

    now_ns: int
    q: Vec
    tool_position_m: Vec3
    tool_orientation_xyzw: Quat
    tool_velocity_m_s: Vec3
    force_n: Vec3
    torque_nm: Vec3
    holding: bool
    in_contact: bool = False


class RobotDriver(ABC):
    """The contract between the remote controller and a robot.

    Targets are Cartesian tool-tip poses in the world frame (robot base at the origin); the
    driver owns IK, its own controller rate and its limits. Every method takes the remote
    clock ``now_ns`` where time matters; no method blocks for long.
    """

    @abstractmethod
    def connect(self, now_ns: int) -> None:
        """Open the connection / start the controller; the robot stays where it is."""

    @abstractmethod
    def state(self) -> RobotState:
        """The latest measured state (cheap: called every 1 ms)."""

    @abstractmethod
    def command(self, position_m: ArrayLike, orientation_xyzw: ArrayLike, now_ns: int) -> None:
        """Servo toward this tool pose (the latest command wins)."""

    @abstractmethod
    def hold(self, now_ns: int) -> None:
        """Stop: commanded speed zero from now on, holding the current pose; commands are
        ignored until :meth:`resume`."""

    @abstractmethod
    def resume(self, now_ns: int) -> None:
        """Accept commands again (the caller re-anchors so the first command is no jump)."""

    def update(self, now_ns: int) -> None:  # noqa: B027 - optional hook
        """Called every core tick: a simulation advances to ``now_ns``; a real driver may
        poll its feedback here (default: nothing)."""

    @property
    @abstractmethod
    def holding(self) -> bool:
        """True between :meth:`hold` and :meth:`resume`."""

    @property
    @abstractmethod
    def control_period_ns(self) -> int:
        """The robot controller's period."""

    @property
    @abstractmethod
    def next_control_ns(self) -> int:
        """When the robot's controller next acts on the latest command (remote clock; valid
        after :meth:`connect`). The one controller schedule: the remote's command stage runs
        one 1 ms tick before it (a real arm: its servo clock as the driver tracks it)."""

    @abstractmethod
    def set_tool_speed_limit(self, max_speed_m_s: float) -> None:
        """Cap the tool's own Cartesian speed (the remote's one speed limit, lowerable at run
        time): the robot never moves its tool faster, whatever its IK does to catch up."""

    @abstractmethod
    def close(self) -> None:
        """Stop and release the robot. Idempotent."""


# ----------------------------------------------------------------------------- marker


class MarkerConfig(Frozen):
    length_m: float = Field(default=0.1, gt=0.0, le=0.5, description="flange to tip")
    radius_m: float = Field(default=0.01, gt=0.0, description="collision capsule radius")
    stiffness_n_m: float = Field(default=1000.0, gt=0.0, description="k_tool")
    max_compression_m: float = Field(default=0.01, gt=0.0, description="spring travel")


class ToolWorld(Protocol):
    """Where the drawing surface really is (the remote scene)."""

    def board_surface(self, now_ns: int) -> tuple[Vec, Vec, Vec] | None:
        """(centre position, 3×3 rotation, half extents) of the board, or None."""


@dataclass(frozen=True, slots=True)
class MarkerContact:
    in_contact: bool
    compression_m: float
    force_n: Vec3  # on the tool, world frame (pushing it back along the axis)
    tip_world_m: Vec3  # the (compressed) tip
    tip_board_m: Vec3  # the tip in the board frame (z = surface height when in contact)
    bottomed_out: bool = False


class CompliantMarker:
    """A spring-loaded marker: force = k · compression along its axis (module docstring)."""

    def __init__(self, config: MarkerConfig) -> None:
        self.config = config

    def contact(
        self,
        tip_m: qt.Floats,
        axis: qt.Floats,
        board: tuple[Vec, Vec, Vec] | None,
    ) -> MarkerContact:
        """Contact of the uncompressed tip ``tip_m`` (``axis``: unit, flange → tip) with the
        board surface (z = +half thickness in the board frame)."""
        tip = (float(tip_m[0]), float(tip_m[1]), float(tip_m[2]))
        if board is None:
            return MarkerContact(False, 0.0, (0.0, 0.0, 0.0), tip, (math.nan,) * 3)
        centre, rot, half = board
        # plain floats: this runs every 1 ms tick (numpy on 3-vectors costs ~1 µs a call)
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rot.tolist()
        cx, cy, cz = float(centre[0]), float(centre[1]), float(centre[2])
        hx, hy, hz = float(half[0]), float(half[1]), float(half[2])
        dx, dy, dz = tip[0] - cx, tip[1] - cy, tip[2] - cz
        lx = r00 * dx + r10 * dy + r20 * dz  # local = Rᵀ (tip − centre)
        ly = r01 * dx + r11 * dy + r21 * dz
        lz = r02 * dx + r12 * dy + r22 * dz
        ax, ay, az = float(axis[0]), float(axis[1]), float(axis[2])
        alz = r02 * ax + r12 * ay + r22 * az  # the axis along the board normal
        depth = hz - lz  # below the surface along the normal
        inside_xy = abs(lx) <= hx and abs(ly) <= hy
        # below the surface but not through the board (a tip under the board is not contact)
        if depth <= 0.0 or not inside_xy or depth > 2.0 * hz + self.config.max_compression_m:
            return MarkerContact(False, 0.0, (0.0, 0.0, 0.0), tip, (lx, ly, lz))
        # compress along the axis until the tip is on the surface
        s = depth / -alz if alz < -1e-6 else depth
        bottomed = s > self.config.max_compression_m
        s_eff = min(s, self.config.max_compression_m)
        alx = r00 * ax + r10 * ay + r20 * az
        aly = r01 * ax + r11 * ay + r21 * az
        px, py, pz = lx - s * alx, ly - s * aly, lz - s * alz  # the contact, board frame
        world = (
            cx + r00 * px + r01 * py + r02 * pz,
            cy + r10 * px + r11 * py + r12 * pz,
            cz + r20 * px + r21 * py + r22 * pz,
        )
        f = self.config.stiffness_n_m * s_eff
        return MarkerContact(True, s, (-ax * f, -ay * f, -az * f), world, (px, py, pz), bottomed)


# ----------------------------------------------------------------------------- sim robot

#: The cap is applied to J(q_tick)·q̇, the tool velocity to first order; the arc the tool
#: really follows within one 4 ms controller period is a little longer, so keep 2 % in hand.
_CAP_MARGIN = 0.98


class SimRobotConfig(Frozen):
    urdf: str = DEFAULT_URDF
    controller_hz: float = Field(default=250.0, ge=10.0, le=1000.0)
    joint_speed_limit_rad_s: float = Field(default=math.pi, gt=0.0)
    joint_accel_limit_rad_s2: float = Field(default=20.0, gt=0.0)
    feed_forward: bool = Field(
        default=True, description="extrapolate the target by its rate over the last period"
    )
    initial_tool_position_m: tuple[float, float, float] = (0.40, 0.0, 0.25)
    initial_tool_orientation_xyzw: tuple[float, float, float, float] = TOOL_DOWN_XYZW
    marker: MarkerConfig = MarkerConfig()


class SimRobot(RobotDriver):
    """Kinematic xArm-like simulation (module docstring). ``world`` gives the board's true
    pose for the marker contact (None: free space, no force)."""

    def __init__(
        self,
        config: SimRobotConfig | None = None,
        world: ToolWorld | None = None,
        arm: ArmKinematics | None = None,
        *,
        tool_speed_limit_m_s: float = 0.25,
    ) -> None:
        self.config = cfg = config or SimRobotConfig()
        self.set_tool_speed_limit(tool_speed_limit_m_s)
        self.arm = arm or ArmKinematics(
            cfg.urdf, cfg.marker.length_m, tool_radius_m=cfg.marker.radius_m
        )
        self._own_arm = arm is None
        self.world = world
        self.marker = CompliantMarker(cfg.marker)
        self._period_ns = round(1e9 / cfg.controller_hz)
        self._eye = np.eye(6)
        self._dt_s = self._period_ns / 1e9
        n = self.arm.n_dof
        self._q = self.arm.ik(cfg.initial_tool_position_m, cfg.initial_tool_orientation_xyzw)
        self._qd = np.zeros(n)
        self._q_tick = self._q.copy()  # joints at the last controller tick
        self._t_tick_ns: int | None = None
        self._q_des_prev: Vec | None = None
        self._target: tuple[Vec, Vec] | None = None
        self._target_prev: tuple[Vec, Vec] | None = None
        self._holding = False
        self._hold_pose: tuple[Vec, Vec] | None = None
        self._closed = False
        self._now_ns = 0
        self._jac_lin: Vec | None = None
        self._state = self._measure(0)
        self.ticks = 0
        self.commanded_speed_m_s = 0.0  # Cartesian speed of the command the servo acts on
        self.max_joint_step_rad = 0.0
        self.speed_capped_ticks = 0  # controller ticks whose joint rates the tool cap scaled

    # --------------------------------------------------------------- contract

    @property
    def control_period_ns(self) -> int:
        return self._period_ns

    @property
    def next_control_ns(self) -> int:
        if self._t_tick_ns is None:
            raise DeviceError("SimRobot: next_control_ns before connect")
        return self._t_tick_ns + self._period_ns

    def set_tool_speed_limit(self, max_speed_m_s: float) -> None:
        if not 0.0 < max_speed_m_s <= 1.0:
            raise ValueError(f"tool_speed_limit_m_s must be in (0, 1], got {max_speed_m_s}")
        self.tool_speed_limit_m_s = float(max_speed_m_s)

    @property
    def holding(self) -> bool:
        return self._holding

    def connect(self, now_ns: int) -> None:
        self._t_tick_ns = now_ns
        self._now_ns = now_ns
        self._state = self._measure(now_ns)

    def state(self) -> RobotState:
        return self._state

    def command(self, position_m: ArrayLike, orientation_xyzw: ArrayLike, now_ns: int) -> None:
        if self._closed:
            raise DeviceError("SimRobot: command after close")
        if self._holding:
            return
        pos = np.array(position_m, dtype=float).reshape(3)
        quat = np.array(orientation_xyzw, dtype=float).reshape(4)
        if not all(map(math.isfinite, (*pos.tolist(), *quat.tolist()))):
            raise DeviceError(f"SimRobot: non-finite target {pos}, {quat}")
        self._target = (pos, quat / np.linalg.norm(quat))

    def hold(self, now_ns: int) -> None:
        if self._holding:
            return
        self._holding = True
        st = self._state
        self._hold_pose = (
            np.asarray(st.tool_position_m, dtype=float),
            np.asarray(st.tool_orientation_xyzw, dtype=float),
        )
        self._target = self._hold_pose
        self._target_prev = None  # no feed-forward while holding

    def resume(self, now_ns: int) -> None:
        self._holding = False
        self._target_prev = None

    def update(self, now_ns: int) -> None:
        """Advance to ``now_ns``: controller ticks that are due, then the 1 kHz state."""
        if self._t_tick_ns is None:
            self.connect(now_ns)
        assert self._t_tick_ns is not None
        while now_ns >= self._t_tick_ns + self._period_ns:
            self._t_tick_ns += self._period_ns
            # joints reach the end of the last period at the rate chosen then
            self._q = self.arm.clip(self._q_tick + self._qd * self._dt_s)
            self._q_tick = self._q.copy()
            self._control()
        frac_s = (now_ns - self._t_tick_ns) / 1e9
        self._q = self.arm.clip(self._q_tick + self._qd * frac_s)
        self._now_ns = now_ns
        self._state = self._measure(now_ns)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            if self._own_arm:
                self.arm.close()

    # --------------------------------------------------------------- internals

    def _control(self) -> None:
        """One controller tick: IK on the (extrapolated) target, then the joint limiter."""
        self.ticks += 1
        dt = self._dt_s
        target = self._target
        if target is None:
            self._qd = np.zeros_like(self._qd)
            self.commanded_speed_m_s = 0.0
            return
        pos, quat = target
        prev = self._target_prev
        speed = 0.0
        if prev is not None:
            speed = float(np.linalg.norm(pos - prev[0])) / dt
        self.commanded_speed_m_s = speed
        aim_pos, aim_quat = pos, quat
        if self.config.feed_forward and prev is not None and not self._holding:
            aim_pos = pos + (pos - prev[0])
            rel = qt.mul(quat, qt.conj(prev[1]))
            aim_quat = np.array(qt.mul(rel, quat))
        self._target_prev = (pos.copy(), quat.copy())
        # seeded with the last solution: the target moved a few millimetres since, so one or
        # two refinement steps converge (the measured joints lag it by the limiter's braking)
        seed = self._q if self._q_des_prev is None or self._holding else self._q_des_prev
        q_des = self.arm.ik(aim_pos, aim_quat, seed)
        prev_des = None if self._holding else self._q_des_prev
        self._q_des_prev = q_des.copy()
        qd = self._limit(q_des, self._q, self._qd, dt, prev_des)
        # the tool's linear Jacobian at this tick's joints: between controller ticks the
        # joints move at the constant rate chosen here, so J(q_tick)·q̇ is the tool velocity
        # to first order (one Jacobian per controller tick instead of one per 1 ms state)
        self._jac_lin = jac = self.arm.jacobian(self._q)[:3]
        qd, capped = self._cap(jac, qd)
        self.speed_capped_ticks += capped
        self._qd = qd
        self.max_joint_step_rad = max(self.max_joint_step_rad, float(np.abs(self._qd).max() * dt))

    # --------------------------------------------------------------- the controller's model

    def joint_rates(self, jac: NDArray[np.float64]) -> NDArray[np.float64]:
        """The first-order equivalent of this controller's IK, for the state monitor: n×6
        M with q̇ = M·twist. The controller's damped-least-squares refinement runs until the
        tool pose error is below its tolerance, so for a full-pose target it solves
        J·Δq = Δx itself, not a damped version of it: M = J⁻¹ for a square Jacobian (the
        minimum-norm least-squares inverse J⁺ otherwise, or at an exact singularity)."""
        if jac.shape[0] == jac.shape[1]:
            inv = solve_or_none(jac, self._eye)
            if inv is not None:
                return inv
        return np.asarray(np.linalg.pinv(jac), dtype=float)

    def _cap(self, jac_lin: NDArray[np.float64], qd: Vec) -> tuple[Vec, bool]:
        """The tool speed cap: it holds on the tool's own motion (J·q̇), not only on the
        command: catching up a lag (feed-forward, braking, a re-anchor) would otherwise move
        it faster. Returns the joint rates and whether the cap scaled them."""
        v = jac_lin @ qd
        speed = math.sqrt(float(v[0]) ** 2 + float(v[1]) ** 2 + float(v[2]) ** 2)
        cap = self.tool_speed_limit_m_s * _CAP_MARGIN
        if speed > cap:
            return qd * (cap / speed), True
        return qd, False

    def _limit(self, q_des: Vec, q: Vec, qd_prev: Vec, dt: float, prev_des: Vec | None) -> Vec:
        """Joint rates toward ``q_des`` within the speed and acceleration limits.

        The part of the step that the target's own motion explains (its rate since the last
        tick, the feed-forward) passes; the rest is braked with the discrete stopping law
        v ≤ a·dt·(√(1/4 + 2|e|/(a·dt²)) − 1/2), the fastest speed from which the joint still
        stops within |e| when it may shed a·dt per tick, so large steps arrive without
        overshoot; then the acceleration and speed clips."""
        vmax = self.config.joint_speed_limit_rad_s
        amax = self.config.joint_accel_limit_rad_s2
        prev = prev_des
        adt = amax * dt
        adt_dt = adt * dt
        des = q_des.tolist()
        # per joint on plain floats: the same IEEE operations as numpy's, without its per-call
        # cost on 6-vectors
        ffs = (
            [0.0] * len(des)
            if prev is None
            else ([(a - b) / dt for a, b in zip(des, prev.tolist(), strict=True)])
        )
        out: list[float] = []
        for d, qj, ff, vp in zip(des, q.tolist(), ffs, qd_prev.tolist(), strict=True):
            ff = min(max(ff, -vmax), vmax)
            rel = d - qj - ff * dt
            brake = adt * (math.sqrt(0.25 + 2.0 * abs(rel) / adt_dt) - 0.5)
            v = ff + min(max(rel / dt, -brake), brake)
            v = min(max(v, vp - adt), vp + adt)
            out.append(min(max(v, -vmax), vmax))
        return np.array(out)

    def _measure(self, now_ns: int) -> RobotState:
        # plain floats: this runs every 1 ms tick (numpy on 3-vectors costs ~1 µs a call)
        pos, quat = self.arm.fk_floats(self._q)
        axis = qt.rotate(quat, (0.0, 0.0, 1.0))  # flange → tip (the tool link's +z)
        if self._jac_lin is None:
            self._jac_lin = self.arm.jacobian(self._q)[:3]
        vx, vy, vz = (self._jac_lin @ self._qd).tolist()
        board = self.world.board_surface(now_ns) if self.world is not None else None
        c = self.marker.contact(pos, axis, board)
        self._contact = c
        return RobotState(
            now_ns,
            self._q.copy(),
            pos,
            (quat[0], quat[1], quat[2], quat[3]),
            (vx, vy, vz),
            c.force_n,
            (0.0, 0.0, 0.0),
            self._holding,
            c.in_contact,
        )

    @property
    def marker_contact(self) -> MarkerContact:
        """The marker's contact at the last :meth:`update`."""
        return self._contact
