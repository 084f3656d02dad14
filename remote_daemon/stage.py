"""The robot side of the remote: the command pipeline and the robot, at the controller's rate.

One pipeline (spec 02, 03), in one representation, the command's twist over the control
period: the released operator sample → :class:`MismatchMapper` (the twin poses it carries
against the observed real ones; off: the operator's pose) → the one Cartesian rate limit
(:func:`rate_limit`, ``max_speed_m_s``, also the re-anchoring after a hold) →
:class:`StateMonitor` on that twist, predicting with the robot's own controller
(:class:`remote_daemon.monitor.ControllerModel`) → the command pose integrated once from the
(corrected) twist (:func:`integrate`) → ``robot.command``; then the robot advances (its own IK
and joint limits). From the target to the command pose it is one pure function,
:func:`command_pose`, with the safety stage as its argument: here the monitor; the E6 bench
(:mod:`bench.monitor`) runs the same function with MoveIt Servo's laws in its place. One
speed limit: ``max_speed_m_s`` is the rate limit, the monitor's culling range and the robot's
tool speed cap (:meth:`ControlStage.set_speed_limit` lowers it at run time). One controller
schedule, the robot's (``robot.next_control_ns``): the command stage runs one 1 ms tick before
each of its ticks, so the two never load the same tick.

:class:`ControlStage` is pure (``now_ns`` in; no clock, no I/O): the remote core calls it in
its tick (``controller = "inline"``: simulated-clock sessions and the tests), or
:mod:`remote_daemon.stage_proc` runs it in a process of its own beside the daemon
(``controller = "process"``, the live default), so the 1 kHz receive/publish path never waits
for the IK, the monitor or the mismatch query: the same code either way.

The stage also runs the remote scene's observer (simulated motion capture) and the
object-state estimator every 1 ms tick, beside the world they observe: the command stage acts
on the newest estimate, and the network side publishes the stage's latest.

Inputs (:class:`StageInput`, the latest wins): the operator sample the jitter buffer released
(or None), its arrival and release times (loop B), and whether any hold reason holds. A rising
``holding`` holds the robot; a falling one resumes it with the command re-anchored at the held
pose. Outputs: the robot's measured state and the marker's contact, the observed (estimated)
objects and the force sensor's reading, the monitor's flags and values, the operator seq of
the command being executed.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from remote_daemon.arm import ArmKinematics
from remote_daemon.config import RemoteConfig
from remote_daemon.estimator import ObjectEstimator
from remote_daemon.mismatch import MismatchMapper, MismatchResult, Pose
from remote_daemon.monitor import (
    ControllerModel,
    MonitorResult,
    Obstacle,
    StateMonitor,
    StatusCode,
)
from remote_daemon.observer import Observation, Observer
from remote_daemon.robot import MarkerContact, RobotDriver, RobotState, SimRobot
from remote_daemon.scene import Scene, SceneConfig
from shared import quat as qt
from shared.deadband import FORGET_NS
from shared.errors import ConfigError
from shared.eventlog import EventLog
from shared.geometry import Shape, from_wire
from shared.wire.kinematic import OperatorSample
from shared.wire.messages import Geometry, Primitive

MS = 1_000_000
Vec3 = tuple[float, float, float]
EVENT_ROWS = 32_768  # ≈ 130 s of 250 Hz control ticks


class SceneWorld:
    """The board's true surface for the simulated marker (robot.ToolWorld)."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        # the true poses of this 1 ms tick, when the stage's world step has them already
        self.poses_ns: int | None = None
        self.poses: dict[int, tuple[qt.Vec3, qt.Quat]] = {}
        bid = scene.board_id
        self._half: np.ndarray | None = None
        if bid is not None:
            g = scene.objects[bid].geometry
            if isinstance(g, Primitive) and g.half_extents_m is not None:
                self._half = np.asarray(g.half_extents_m, dtype=float)

    def board_surface(self, now_ns: int) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        bid = self.scene.board_id
        if bid is None or self._half is None:
            return None
        pose = self.poses.get(bid) if now_ns == self.poses_ns else None
        pos, quat = pose if pose is not None else self.scene.pose_at(bid, now_ns)
        return np.asarray(pos), qt.matrix(quat), self._half


def collision_shape(geometry: Geometry) -> Shape | None:
    """The shape of a wire geometry for the mismatch algorithm and the monitor (None for a
    plane: they measure bounded shapes only)."""
    shape = from_wire(geometry)
    return shape if shape.bounded else None


def monitor_obstacle(name: str, geometry: Geometry) -> Obstacle | None:
    """The monitor's obstacle of a wire geometry, at the origin (None for a plane)."""
    shape = collision_shape(geometry)
    return None if shape is None else Obstacle(name, shape)


def rate_limit(target_m: qt.Floats, cmd_m: qt.Floats, max_speed_m_s: float, dt_s: float) -> Vec3:
    """The one Cartesian rate limit (spec 03's maximum speed): the command's linear velocity
    toward ``target_m`` from ``cmd_m`` over one control period ``dt_s``, at most
    ``max_speed_m_s`` (direction kept)."""
    dx = float(target_m[0]) - float(cmd_m[0])
    dy = float(target_m[1]) - float(cmd_m[1])
    dz = float(target_m[2]) - float(cmd_m[2])
    n = math.sqrt(dx * dx + dy * dy + dz * dz)
    max_step = max_speed_m_s * dt_s
    k = (max_step / n if n > max_step else 1.0) / dt_s
    return (dx * k, dy * k, dz * k)


def integrate(
    position_m: qt.Floats, orientation_xyzw: qt.Floats, twist: Sequence[float], dt_s: float
) -> tuple[Vec3, qt.Quat]:
    """The pose a (linear, angular) twist held for ``dt_s`` reaches from the given pose (the
    robot's next command)."""
    vx, vy, vz, wx, wy, wz = twist
    pos = (
        float(position_m[0]) + vx * dt_s,
        float(position_m[1]) + vy * dt_s,
        float(position_m[2]) + vz * dt_s,
    )
    quat = qt.mul(qt.from_rotvec((wx * dt_s, wy * dt_s, wz * dt_s)), orientation_xyzw)
    return pos, quat


Twist = tuple[float, float, float, float, float, float]
_QUIET = (StatusCode.NO_WARNING,)  # the monitor's codes when nothing acted


class SafetyStage(Protocol):
    """The command pipeline's safety stage: the twist to command, for the rate-limited
    ``twist`` (linear m/s, angular rad/s, world frame) over the control period ``dt_s``, at
    the measured joints ``q`` and the time ``now_ns``. The remote's is the state monitor
    (:meth:`ControlStage._monitored`); the E6 bench's baselines are MoveIt Servo's laws."""

    def __call__(self, q: qt.Floats, twist: Twist, dt_s: float, now_ns: int) -> Sequence[float]: ...


def command_pose(
    target_m: qt.Floats,
    target_xyzw: qt.Floats,
    cmd_m: qt.Floats,
    cmd_xyzw: qt.Floats,
    max_speed_m_s: float,
    dt_s: float,
    *,
    safety: SafetyStage | None = None,
    q: qt.Floats = (),
    now_ns: int = 0,
) -> tuple[Vec3, qt.Quat]:
    """One control period of the command pipeline, in one representation (the command's
    twist over ``dt_s``), from the last command pose (``cmd_m``, ``cmd_xyzw``) toward the
    target: the twist toward it (the one Cartesian rate limit, :func:`rate_limit`, at
    ``max_speed_m_s``, and the rotation to the target's orientation over the period) →
    ``safety`` at the measured joints ``q`` and ``now_ns`` (None: none) → the next command
    pose, integrated once from the (corrected) twist (:func:`integrate`)."""
    vx, vy, vz = rate_limit(target_m, cmd_m, max_speed_m_s, dt_s)
    rx, ry, rz = qt.relative_rotvec(target_xyzw, cmd_xyzw)
    twist: Twist = (vx, vy, vz, rx / dt_s, ry / dt_s, rz / dt_s)
    out = twist if safety is None else safety(q, twist, dt_s, now_ns)
    return integrate(cmd_m, cmd_xyzw, out, dt_s)


@dataclass(frozen=True, slots=True)
class StageInput:
    """What the network side hands the stage each tick (the latest wins)."""

    op: OperatorSample | None = None
    op_arrival_ns: int = 0  # the released sample's arrival (remote clock), for loop B
    op_release_ns: int = 0  # and its release by the jitter buffer
    holding: bool = False


@dataclass(frozen=True, slots=True)
class StageOutput:
    """What the stage hands back each tick (the latest wins)."""

    now_ns: int
    state: RobotState
    contact: MarkerContact | None
    intervening: bool
    cmd_seq: int  # the operator sample of the command being executed (-1: none yet)
    monitor_values: dict[str, float]
    mismatch_shift_m: tuple[float, float, float]
    monitor_counts: dict[str, int]
    # the scene as the observer sees it (estimated objects) and the force sensor's reading
    observed: dict[int, Observation] = field(default_factory=dict)
    measured_force_n: tuple[float, float, float] = (0.0, 0.0, 0.0)


class ControlStage:
    """The command pipeline and the robot (module docstring). ``robot`` defaults to a
    :class:`SimRobot` on ``scene``."""

    def __init__(self, cfg: RemoteConfig, scene: Scene, robot: RobotDriver | None = None) -> None:
        self.config = cfg
        self.scene = scene
        self.world = SceneWorld(scene)
        self.robot: RobotDriver = robot or SimRobot(
            cfg.robot,
            self.world,
            tool_speed_limit_m_s=cfg.max_speed_m_s,
        )
        # the one Cartesian speed limit (run-time lowerable: set_speed_limit)
        self.speed_limit_m_s = cfg.max_speed_m_s
        arm = getattr(self.robot, "arm", None)
        self._own_arm = not isinstance(arm, ArmKinematics)
        self.arm: ArmKinematics = (
            arm
            if isinstance(arm, ArmKinematics)
            else ArmKinematics(
                cfg.robot.urdf, cfg.robot.marker.length_m, tool_radius_m=cfg.robot.marker.radius_m
            )
        )
        self.mapper = MismatchMapper(config=cfg.mismatch)
        # the monitor predicts with the controller the command goes to (a driver that offers
        # no model of its controller: the monitor's damped J⁺)
        model = self.robot if isinstance(self.robot, ControllerModel) else None
        self.monitor = StateMonitor(
            self.arm, cfg.monitor, max_speed_m_s=cfg.max_speed_m_s, model=model
        )
        self.obstacles: dict[int, Obstacle] = {}
        for oid, s in scene.objects.items():
            shape = collision_shape(s.geometry)
            if shape is not None:
                self.mapper.set_shape(oid, shape)
            if s.config.obstacle and not s.config.board:
                obs = monitor_obstacle(s.config.name, s.geometry)
                if obs is not None:
                    # placed at its configured pose (moving ones follow the observer)
                    obs.move(*scene.pose_at(oid, 0))
                    self.obstacles[oid] = obs
        self.monitor.set_obstacles(list(self.obstacles.values()))
        # the remote scene's observer (simulated motion capture: measurement delay, noise)
        # and the object-state estimator, beside the world they observe: every 1 ms tick, so
        # the command stage acts on the newest estimate with no hand-off between them
        self.observer = Observer(cfg.observer)
        self.estimator = ObjectEstimator(cfg.estimator, cfg.observer)
        self.observed: dict[int, Observation] = {}
        self.measured_force_n: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._moving = frozenset(oid for oid in scene.objects if scene.moving(oid))
        # loop C from real events: every world step that moved an object (its instant: the
        # scene's motion law evaluated then), the true instant of the observation it produced
        # (its measurement delay behind), and 1 while no controller acts (held, or no operator
        # sample yet); bench.loops joins it with the command stage's uses_log
        self.world_log = EventLog(3, cfg.loop_c_capacity)
        self.input = StageInput()
        # the operator's twin poses by object, with when each was last carried
        self._twin: dict[int, tuple[Pose, int]] = {}
        self._twin_seq: int | None = None
        self._twin_swept_ns = 0
        self._holding = False
        self._connected = False
        self._commanded_tick_ns: int | None = None  # the controller tick last commanded for
        self._cmd_pos: Vec3 | None = None
        self._cmd_quat: qt.Quat | None = None
        self.cmd_seq = -1
        self.intervening = False
        self.last_monitor: MonitorResult | None = None
        self.last_mismatch: MismatchResult | None = None
        self.monitor_counts: Counter[str] = Counter()
        self.max_command_step_m = 0.0
        self.counters: dict[str, int] = dict.fromkeys(
            ("control_ticks", "commands", "monitor_interventions"), 0
        )
        # loop C from real events: per command stage, (its time, the true instant of the
        # newest moving-object observation it used); the core logs the scene's motion steps
        self.uses_log = EventLog(2, cfg.loop_c_capacity)
        # loop B from real events (bench.loops joins them with the core's released samples
        # and the operator's twin inputs): every command the stage sent (operator seq, time)
        # and every robot controller tick that acted on one (the seq in force, time)
        self.commands_log = EventLog(2, EVENT_ROWS)
        self.executed_log = EventLog(2, EVENT_ROWS)
        self._robot_ticks = -1

    @property
    def control_period_ns(self) -> int:
        return self.robot.control_period_ns

    def connect(self, now_ns: int) -> None:
        """Connect the robot (its controller's schedule starts here)."""
        self.robot.connect(now_ns)
        self._connected = True

    def set_input(self, inp: StageInput) -> None:
        self.input = inp

    def _observe(self, now_ns: int) -> None:
        """The world step: true poses from the scene's motion laws → the observer (delay,
        noise) → the estimator (filtered, predicted to now); moving obstacles follow."""
        scene = self.scene
        poses = {oid: scene.pose_at(oid, now_ns) for oid in scene.objects}
        self.world.poses, self.world.poses_ns = poses, now_ns  # the marker's board, this tick
        self.observer.record(now_ns, poses)
        observed = self.estimator.update(now_ns, self.observer.observe(now_ns))
        self.observed = observed
        shown = -1
        for oid in self._moving:
            obs = observed.get(oid)
            if obs is None:
                continue
            shown = max(shown, obs.true_ns)
            o = self.obstacles.get(oid)
            if o is not None:
                o.move(obs.position_m, obs.orientation_xyzw)
        if shown >= 0:
            inp = self.input
            self.world_log.add(now_ns, shown, int(inp.holding or inp.op is None))

    def step(self, now_ns: int) -> None:
        """One 1 ms tick: the world step (observer, estimator), hold/resume on a change of
        ``holding``, the command stage when due, then the robot.

        One controller schedule, the robot's (``robot.next_control_ns``): the command stage
        runs 1 ms before each of its ticks, so mismatch + monitor and the robot's IK never
        share a 1 ms tick and the command is 1 ms old when the controller acts on it."""
        if not self._connected:
            self.connect(now_ns)
        self._observe(now_ns)
        robot = self.robot
        if self.input.holding != self._holding:
            self._holding = self.input.holding
            if self._holding:
                robot.hold(now_ns)
            elif robot.holding:
                robot.resume(now_ns)
                # re-anchored at the held pose: it moves on no faster than the rate limit
                st = robot.state()
                self._cmd_pos = st.tool_position_m
                self._cmd_quat = st.tool_orientation_xyzw
        tick_ns = robot.next_control_ns
        if now_ns >= tick_ns - MS and tick_ns != self._commanded_tick_ns:
            self._commanded_tick_ns = tick_ns
            self._control(now_ns, robot.control_period_ns / 1e9)
        robot.update(now_ns)
        st = robot.state()
        self.measured_force_n = self.observer.measure_force(st.force_n)
        # the robot's own controller tick (its IK on the latest command) happened in this
        # update: the command is being executed from now (a driver without a tick count: the
        # command time stands for it)
        ticks = getattr(robot, "ticks", None)
        if ticks is not None and ticks != self._robot_ticks:
            self._robot_ticks = ticks
            if self.cmd_seq >= 0 and not self._holding:
                self.executed_log.add(self.cmd_seq, now_ns)

    # -- what the network side reads every tick -------------------------------------------

    @property
    def inline(self) -> ControlStage:
        return self

    def state(self) -> RobotState:
        return self.robot.state()

    def contact(self) -> MarkerContact | None:
        return getattr(self.robot, "marker_contact", None)

    def observed_objects(self) -> dict[int, Observation]:
        return self.observed

    def measured_force(self) -> tuple[float, float, float]:
        return self.measured_force_n

    def monitor_values(self) -> dict[str, float]:
        values: dict[str, float] = {}
        m = self.last_monitor
        if m is not None:
            if math.isfinite(m.min_distance_m):
                values["min_distance_m"] = float(m.min_distance_m)
            values["abs_det"] = float(m.abs_det)
            values["speed_scale"] = float(m.speed_scale)
        return values

    def mismatch_shift_m(self) -> tuple[float, float, float]:
        if self.last_mismatch is None:
            return (0.0, 0.0, 0.0)
        s = self.last_mismatch.shift_m
        return (float(s[0]), float(s[1]), float(s[2]))

    def reset_max_command_step(self, value: float = 0.0) -> None:
        self.max_command_step_m = value

    def output(self, now_ns: int) -> StageOutput:
        """The latest state as one plain record (what the stage's own process hands back)."""
        return StageOutput(
            now_ns,
            self.robot.state(),
            self.contact(),
            self.intervening,
            self.cmd_seq,
            self.monitor_values(),
            self.mismatch_shift_m(),
            dict(self.monitor_counts),
            self.observed,
            self.measured_force_n,
        )

    def set_speed_limit(self, max_speed_m_s: float) -> None:
        """Lower (or restore) the one Cartesian speed limit at run time: the rate limit and
        the robot's tool speed cap (never above the configured ``max_speed_m_s``)."""
        if not 0.0 < max_speed_m_s <= self.config.max_speed_m_s:
            raise ConfigError(
                f"speed limit must be in (0, {self.config.max_speed_m_s}] m/s, got {max_speed_m_s}"
            )
        self.speed_limit_m_s = float(max_speed_m_s)
        self.robot.set_tool_speed_limit(self.speed_limit_m_s)

    def _control(self, now_ns: int, dt_s: float) -> None:
        """The command pipeline, in one representation (the command's twist over this control
        period): mismatch target → rate limit → monitor → the command pose integrated from
        the twist → ``robot.command``."""
        c = self.counters
        c["control_ticks"] += 1
        inp = self.input
        op = inp.op
        if op is None or inp.holding:
            return
        cfg = self.config
        observed = self.observed
        # operator orientation → tool orientation
        tool_q = cfg.tool_orientation_xyzw
        q_in = qt.mul(op.ee_orientation_xyzw, tool_q) if cfg.follow_orientation else tool_q
        twin = self._twin_poses(op, now_ns)
        real: dict[int, Pose] = {}
        used = -1  # loop C: the newest true instant of a moving object this stage acts on
        moving = self._moving
        for oid in twin:
            obs = observed.get(oid)
            if obs is not None:
                real[oid] = Pose(obs.position_m, obs.orientation_xyzw)
                if oid in moving and obs.true_ns > used:
                    used = obs.true_ns
        res = self.mapper.target(op.ee_position_m, q_in, twin, real)
        self.last_mismatch = res
        if used >= 0:
            self.uses_log.add(now_ns, used)
        st = self.robot.state()
        if self._cmd_pos is None or self._cmd_quat is None:
            self._cmd_pos = st.tool_position_m
            self._cmd_quat = st.tool_orientation_xyzw
        prev_pos, prev_q = self._cmd_pos, self._cmd_quat
        # the one Cartesian rate limit (also the re-anchoring after a hold) → the monitor →
        # the command pose integrated from the (corrected) twist
        cmd, quat = command_pose(
            res.position_m,
            res.orientation_xyzw,
            prev_pos,
            prev_q,
            self.speed_limit_m_s,
            dt_s,
            safety=self._monitored if cfg.monitor.enabled else None,
            q=st.q,
            now_ns=now_ns,
        )
        dx, dy, dz = cmd[0] - prev_pos[0], cmd[1] - prev_pos[1], cmd[2] - prev_pos[2]
        step = math.sqrt(dx * dx + dy * dy + dz * dz)
        if step > self.max_command_step_m:
            self.max_command_step_m = step
        self._cmd_pos = cmd
        self._cmd_quat = quat
        self.robot.command(cmd, quat, now_ns)
        self.cmd_seq = op.seq
        self.commands_log.add(op.seq, now_ns)
        if getattr(self.robot, "ticks", None) is None:
            self.executed_log.add(op.seq, now_ns)
        c["commands"] += 1

    def _monitored(self, q: qt.Floats, twist: Twist, dt_s: float, now_ns: int) -> Sequence[float]:
        """The state monitor as the pipeline's safety stage (:class:`SafetyStage`): its
        corrected twist while it acts (``twist`` itself otherwise), counting what acted and
        each intervention that starts."""
        mres = self.monitor.update(q, np.array(twist), dt_s)
        self.last_monitor = mres
        codes = mres.codes
        # the usual tick: nothing acted (NO_WARNING alone), nothing to filter
        acted = () if codes == _QUIET else [c for c in codes if c is not StatusCode.NO_WARNING]
        for code in acted:
            self.monitor_counts[code.name] += 1
        intervening = bool(acted)
        if intervening and not self.intervening:
            self.counters["monitor_interventions"] += 1
        self.intervening = intervening
        return mres.twist.tolist() if intervening else twist

    def _twin_poses(self, op: OperatorSample, now_ns: int) -> dict[int, Pose]:
        """The twin poses the operator rendered against: the ones its sample carries, and the
        last of each it left out as unchanged (shared.deadband); an object not heard of for
        FORGET_NS has left the twin."""
        cache = self._twin
        if op.seq != self._twin_seq:
            self._twin_seq = op.seq
            for o in op.objects:
                cache[o.object_id] = (Pose(o.position_m, o.orientation_xyzw), now_ns)
            if now_ns - self._twin_swept_ns >= FORGET_NS:
                self._twin_swept_ns = now_ns
                for oid in [k for k, (_, t) in cache.items() if now_ns - t > FORGET_NS]:
                    del cache[oid]
        return {oid: pose for oid, (pose, _) in cache.items()}

    def results(self) -> dict[str, Any]:
        """Everything the core's stats need from the stage (plain data: it crosses a pipe)."""
        return {
            "counters": dict(self.counters),
            "monitor_counts": dict(self.monitor_counts),
            "intervening": self.intervening,
            "max_command_step_m": self.max_command_step_m,
            "loop_b_commands": self.commands_log.rows(),
            "loop_b_executed": self.executed_log.rows(),
            "loop_c_uses": self.uses_log.rows(),
            "loop_c_world": self.world_log.rows(),
            "estimator_resets": self.estimator.resets,
            "controller_hz": 1e9 / self.robot.control_period_ns,
        }

    def close(self) -> None:
        self.robot.close()
        if self._own_arm:
            self.arm.close()


class Stage(Protocol):
    """What the remote core needs of its stage: :class:`ControlStage` in-process, or
    :class:`remote_daemon.stage_proc.ProcessStage` in a process of its own."""

    @property
    def intervening(self) -> bool: ...

    @property
    def cmd_seq(self) -> int: ...

    @property
    def monitor_counts(self) -> Counter[str]: ...

    @property
    def inline(self) -> ControlStage | None: ...

    @property
    def control_period_ns(self) -> int: ...

    def connect(self, now_ns: int) -> None: ...

    def set_input(self, inp: StageInput) -> None: ...

    def step(self, now_ns: int) -> None: ...

    def state(self) -> RobotState: ...

    def contact(self) -> MarkerContact | None: ...

    def observed_objects(self) -> dict[int, Observation]: ...

    def measured_force(self) -> tuple[float, float, float]: ...

    def monitor_values(self) -> dict[str, float]: ...

    def mismatch_shift_m(self) -> tuple[float, float, float]: ...

    def reset_max_command_step(self, value: float = 0.0) -> None: ...

    def results(self) -> dict[str, Any]: ...

    def close(self) -> None: ...


def make_stage(
    cfg: RemoteConfig,
    scene: Scene,
    scene_config: SceneConfig | None = None,
    robot: RobotDriver | None = None,
) -> Stage:
    """The stage ``cfg.controller`` asks for: in this process (``"inline"``, or whenever a
    ``robot`` driver object is given), or in a process of its own (``"process"``: it builds
    the same scene from ``scene_config`` and a :class:`SimRobot`)."""
    if cfg.controller == "process" and robot is None:
        from remote_daemon.stage_proc import ProcessStage

        return ProcessStage(cfg, scene_config)
    return ControlStage(cfg, scene, robot)
