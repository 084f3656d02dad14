"""``teleop-bench monitor`` (E6): the state monitor on the simulated robot the remote really
drives, against MoveIt Servo's laws, in the same run.

**Plant ≠ model** (spec 07). The plant is :class:`remote_daemon.robot.SimRobot` (pybullet_data
xArm6, 0.1 m marker of 1 cm radius; IK seeded with the current joints, per-joint speed and
acceleration limits, the 250 Hz controller, the tool-speed cap), stepped at 1 kHz. The command
reaches it through :class:`Pipeline`, the remote's command pipeline itself
(``remote_daemon.stage.command_pose``, what ``ControlStage._control`` runs) with a pluggable
safety stage (``remote_daemon.stage.SafetyStage``): the operator's target pose, the one
Cartesian rate limit (``max_speed_m_s`` = 0.25 m/s, so a target that ran ahead is caught up
at up to 0.25 m/s), the safety stage on the *measured* joints and the command's own twist over
the control period, the command pose integrated from the corrected twist, ``robot.command``;
the command stage runs 1 ms before each tick of the robot's controller schedule
(``robot.next_control_ns``), as in the remote. The monitor is configured as
the remote configures it (``RemoteConfig().monitor``: th_det 0.008, det_stop 0.001 for the
xArm6, d_stop 5 mm). Distances are measured with FCL on the robot's measured joints every
1 ms, so nothing the monitor predicts is used to score it.

The operator is a twist source (a function of the measured joints) integrated into a target
pose at 1 kHz; it keeps pushing while the robot is held back, as a hand on a haptic device
would.

Safety stages compared (only this stage differs between rows):

- ``monitor``: :class:`remote_daemon.monitor.StateMonitor`;
- ``servo-default``: MoveIt Servo's collision scaling at its defaults
  (``moveit_servo`` ``servo_parameters.yaml``: ``scene_collision_proximity_threshold``
  0.02 m, ``collision_check_rate`` 10 Hz): the whole command scaled by exp(k·(d − thr)),
  k = −ln(0.001)/thr, when the smallest distance d is below thr, 0 on collision; d and the
  scale are refreshed at the check rate and applied to every command in between. Its
  ``self_collision_proximity_threshold`` (0.01 m) is not modelled: these scenes have no
  self-collision;
- ``servo-monitor-thr``: the same law at the monitor's threshold th_dist(‖v‖) and checked
  every control tick, so only direction-blindness differs from the monitor;
- both Servo stages scale by Servo's condition-number law (lower 17, hard stop 30, both × 2
  when leaving: ``leaving_singularity_threshold_multiplier``), as Servo does;
- ``none``: no safety stage (the reference for leaving a singularity).

Scenarios:

- ``table`` / ``wall``: straight at a table top (down) / a wall (+x) from 0.15 m, at
  0.05 … 0.25 m/s; both zones (0.02 m and th_dist(0.25 m/s) = 0.10 m) start behind the tool;
- ``singularity``: ``elbow`` (toward q3 = −2.22 rad, just short of the elbow singularity) and
  ``wrist`` (toward the wrist-singular q5 ≈ −0.28 rad), in joint space mapped to a tool
  twist: minimum |det J|;
- ``leave-singularity``: the arm is first driven into the singular pose with no safety stage
  (the same start for every method), the operator re-engages (re-anchor) and drives back;
  the figure is the time until |det J| > th_det ("did not leave in N s" otherwise);
- ``slide``: along a wall at 0.05 … 0.25 m/s (the command's speed), tilted into it so that,
  unimpeded, the tool would reach the wall halfway along the 0.3 m; it starts outside both zones (the larger of
  0.02 m and th_dist(‖v‖), plus 5 mm). The figure is the time to cover 0.3 m along the wall; a
  stage that does not finish is reported as "did not finish in N s" (N: the cap, 5 × the
  ideal time, 3 × in ``--quick``), never extrapolated.

Rows (spec 08): ``{"target", "pose", "method", "speed_m_s", "min_distance_m", "contact",
"min_abs_det", …}``; metrics ``slide_time_s``, ``slide_time_baseline_s`` (Servo defaults at
0.1 m/s; null when it did not finish) and more.
"""

from __future__ import annotations

import datetime as _dt
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import fcl
import numpy as np
import typer
from numpy.typing import NDArray

from bench.results import make_result, percentiles, print_metrics, write_json
from remote_daemon.arm import ArmKinematics
from remote_daemon.config import RemoteConfig
from remote_daemon.monitor import MonitorConfig, Obstacle, StateMonitor, th_dist
from remote_daemon.robot import SimRobot, SimRobotConfig
from remote_daemon.stage import SafetyStage, command_pose
from shared import quat as qt

Vec = NDArray[np.float64]

MS = 1_000_000
SPEEDS_M_S = (0.05, 0.10, 0.15, 0.20, 0.25)
Q0 = np.array([0.0, -0.5, -0.8, 0.0, 1.3, 0.0])
Q_WRIST = np.array([0.0, -0.5, -0.8, 0.0, -0.28, 0.0])
# just short of the elbow singularity nearest Q0 along q3 (|det J| ≈ 6e-4, zero at −2.25):
# driving the tool straight out does not get there on this plant (with the tool held down the
# IK runs out of reach first, |det J| > 0.03 all the way)
Q_ELBOW = np.array([0.0, -0.5, -2.22, 0.0, 1.3, 0.0])
SINGULAR_POSES = {"elbow": Q_ELBOW, "wrist": Q_WRIST}
MAX_SPEED_M_S = RemoteConfig().max_speed_m_s  # the one Cartesian speed limit (0.25 m/s)
APPROACH_GAP_M = 0.15
SLIDE_LENGTH_M = 0.3
SLIDE_SPEED_M_S = 0.1  # the speed of the headline slide metrics
SLIDE_MARGIN_M = 0.005  # the slide starts this far outside the larger zone
# MoveIt Servo defaults (moveit_servo/config/servo_parameters.yaml)
SERVO_SCENE_THRESHOLD_M = 0.02
SERVO_COLLISION_CHECK_HZ = 10.0
SERVO_KAPPA_LOW, SERVO_KAPPA_HARD = 17.0, 30.0
SERVO_LEAVING_MULTIPLIER = 2.0
SERVO_DLS_DAMPING = 0.01  # the baseline's own one-step prediction of κ


def monitor_config() -> MonitorConfig:
    """The monitor as the remote configures it."""
    return RemoteConfig().monitor


def min_distance(arm: ArmKinematics, obstacles: Sequence[Obstacle], q: Vec) -> float:
    """Smallest FCL distance between any robot body and any obstacle (no culling); 0 when
    any pair is in contact or penetrates (FCL's signed distance between a link mesh and a
    penetrating box can crash, so an unsigned query whose result ≤ 0 means contact)."""
    best = math.inf
    request = fcl.DistanceRequest()
    for body in arm.link_collision_objects(q):
        for obstacle in obstacles:
            d = float(fcl.distance(body.obj, obstacle.obj, request, fcl.DistanceResult()))
            best = min(best, max(d, 0.0))
    return best


# ----------------------------------------------------------------------------- stages


def servo_collision_scale(distance_m: float, threshold_m: float) -> float:
    """MoveIt Servo's collision velocity scale: exp(k·(d − thr)), k = −ln(0.001)/thr, below
    thr (1 at thr, 0.001 at contact), 1 above it, 0 in collision (d ≤ 0)."""
    if distance_m <= 0.0:
        return 0.0
    if distance_m >= threshold_m:
        return 1.0
    return math.exp(-math.log(0.001) / threshold_m * (distance_m - threshold_m))


def servo_singularity_scale(
    kappa: float,
    toward: bool,
    lower: float = SERVO_KAPPA_LOW,
    hard: float = SERVO_KAPPA_HARD,
    leaving_multiplier: float = SERVO_LEAVING_MULTIPLIER,
) -> float:
    """MoveIt Servo's condition-number scale: linear from 1 at ``lower`` to 0 at ``hard``,
    0 beyond; when moving away both thresholds are multiplied by ``leaving_multiplier``."""
    if not toward:
        lower, hard = lower * leaving_multiplier, hard * leaving_multiplier
    if kappa >= hard:
        return 0.0
    if kappa > lower:
        return 1.0 - (kappa - lower) / (hard - lower)
    return 1.0


class ServoStage:
    """MoveIt Servo's laws as a safety stage (module docstring). ``threshold_m`` None: the
    monitor's th_dist(‖v‖); ``check_hz`` None: every call."""

    def __init__(
        self,
        arm: ArmKinematics,
        obstacles: Sequence[Obstacle],
        *,
        threshold_m: float | None = SERVO_SCENE_THRESHOLD_M,
        check_hz: float | None = SERVO_COLLISION_CHECK_HZ,
        max_speed_m_s: float = MAX_SPEED_M_S,
        distance: Callable[[Vec], float] | None = None,
    ) -> None:
        self.arm, self.obstacles = arm, list(obstacles)
        self.threshold_m, self.max_speed = threshold_m, max_speed_m_s
        self._check_ns = None if check_hz is None else round(1e9 / check_hz)
        self._distance = distance or (lambda q: min_distance(self.arm, self.obstacles, q))
        self._next_check_ns: int | None = None
        self._scale = 1.0
        self.checks = 0

    def __call__(self, q: qt.Floats, twist: qt.Floats, dt_s: float, now_ns: int) -> list[float]:
        q = np.asarray(q, dtype=float)
        out = np.array(twist, dtype=float)
        lin = float(np.linalg.norm(out[:3]))
        if lin > self.max_speed:
            out[:3] *= self.max_speed / lin
            lin = self.max_speed
        if self.obstacles:
            due = self._check_ns is None or self._next_check_ns is None
            due = due or now_ns >= (self._next_check_ns or 0)
            if due:
                self.checks += 1
                d = self._distance(q)
                thr = self.threshold_m if self.threshold_m is not None else th_dist(lin)
                self._scale = servo_collision_scale(d, thr)
                if self._check_ns is not None:
                    self._next_check_ns = now_ns + self._check_ns
            out *= self._scale
        jac = self.arm.jacobian(q)
        kappa = float(np.linalg.cond(jac))
        if kappa > SERVO_KAPPA_LOW and float(np.linalg.norm(out)) > 0.0:
            step = jac.T @ np.linalg.solve(jac @ jac.T + SERVO_DLS_DAMPING**2 * np.eye(6), out)
            toward = float(np.linalg.cond(self.arm.jacobian(q + step * dt_s))) > kappa
            out *= servo_singularity_scale(kappa, toward)
        return out.tolist()


class MonitorStage:
    """:class:`StateMonitor` as a safety stage; collects its update times (µs)."""

    def __init__(
        self,
        arm: ArmKinematics,
        obstacles: Sequence[Obstacle],
        config: MonitorConfig | None = None,
        timings_us: list[float] | None = None,
    ) -> None:
        self.monitor = StateMonitor(arm, config or monitor_config(), max_speed_m_s=MAX_SPEED_M_S)
        self.monitor.set_obstacles(obstacles)
        self.timings_us = timings_us

    def __call__(self, q: qt.Floats, twist: qt.Floats, dt_s: float, now_ns: int) -> list[float]:
        t0 = time.perf_counter()
        out = self.monitor.update(q, twist, dt_s).twist
        if self.timings_us is not None:
            self.timings_us.append((time.perf_counter() - t0) * 1e6)
        return out.tolist()


# ----------------------------------------------------------------------------- pipeline


@dataclass
class Run:
    min_distance_m: float
    contact: bool
    min_abs_det: float
    travelled_m: float  # along ``along`` (or straight-line) from the start of the run
    sim_time_s: float
    max_tool_speed_m_s: float
    done: bool  # the stop condition was met before the time ran out
    final_abs_det: float
    start_abs_det: float


Operator = Callable[[Vec], Vec]  # measured joints -> commanded twist (world frame)


class Pipeline:
    """The remote's command pipeline (:func:`remote_daemon.stage.command_pose`, on the
    command stage's schedule) around a :class:`SimRobot`, with ``stage`` as its safety stage
    (None: none); see the module docstring."""

    def __init__(
        self,
        robot: SimRobot,
        stage: SafetyStage | None,
        obstacles: Sequence[Obstacle] = (),
        *,
        max_speed_m_s: float = MAX_SPEED_M_S,
    ) -> None:
        self.robot, self.obstacles = robot, list(obstacles)
        self.set_stage(stage)
        self.max_speed = max_speed_m_s
        self.now_ns = 0
        robot.connect(0)
        self._period_ns = robot.control_period_ns
        self._commanded_tick_ns: int | None = None
        self.reanchor()

    def set_stage(self, stage: SafetyStage | None) -> None:
        """The safety stage; the monitor predicts with this robot's controller (as the
        remote's stage hands it its robot)."""
        self.stage = stage
        if isinstance(stage, MonitorStage):
            stage.monitor.model = self.robot

    def reanchor(self) -> None:
        """Operator target and command at the measured pose (deadman released and pressed)."""
        st = self.robot.state()
        pos = np.asarray(st.tool_position_m, dtype=float)
        quat = np.asarray(st.tool_orientation_xyzw, dtype=float)
        self.target_pos, self.target_quat = pos.copy(), quat.copy()
        self.cmd_pos, self.cmd_quat = pos.copy(), quat.copy()

    def distance(self, q: Vec) -> float:
        return min_distance(self.robot.arm, self.obstacles, q) if self.obstacles else math.inf

    def _control(self, now_ns: int, dt_s: float) -> None:
        """One command: the remote's pipeline (rate limit → the safety stage on the measured
        joints → the integrated command pose), then ``robot.command``."""
        pos, quat = command_pose(
            self.target_pos,
            self.target_quat,
            self.cmd_pos,
            self.cmd_quat,
            self.max_speed,
            dt_s,
            safety=self.stage,
            q=self.robot.state().q,
            now_ns=now_ns,
        )
        self.cmd_pos, self.cmd_quat = np.array(pos), np.array(quat)
        self.robot.command(self.cmd_pos, self.cmd_quat, now_ns)

    def run(
        self,
        operator: Operator,
        duration_s: float,
        *,
        along: Vec | None = None,
        stop_after_m: float | None = None,
        until: Callable[[Vec], bool] | None = None,
    ) -> Run:
        """Step 1 ms ticks for ``duration_s`` (or until ``stop_after_m`` travelled along
        ``along`` / ``until(q)``), recording the extremes on the measured state."""
        arm = self.robot.arm
        st = self.robot.state()
        q = np.asarray(st.q, dtype=float)
        start = np.asarray(st.tool_position_m, dtype=float)
        dmin = self.distance(q)
        det0 = det_min = arm.abs_det(q)
        det = det0
        travelled = vmax = 0.0
        done = False
        t0_ns = self.now_ns
        for _ in range(round(duration_s * 1000)):
            self.now_ns += MS
            now = self.now_ns
            tw = operator(q)
            self.target_pos = self.target_pos + tw[:3] * 1e-3
            self.target_quat = np.array(qt.mul(qt.from_rotvec(tw[3:] * 1e-3), self.target_quat))
            # the robot's schedule, as the remote's stage follows it: 1 ms before its tick
            tick_ns = self.robot.next_control_ns
            if now >= tick_ns - MS and tick_ns != self._commanded_tick_ns:
                self._commanded_tick_ns = tick_ns
                self._control(now, self._period_ns / 1e9)
            self.robot.update(now)
            st = self.robot.state()
            q = np.asarray(st.q, dtype=float)
            dmin = min(dmin, self.distance(q))
            det = arm.abs_det(q)
            det_min = min(det_min, det)
            vmax = max(vmax, float(np.linalg.norm(st.tool_velocity_m_s)))
            delta = np.asarray(st.tool_position_m, dtype=float) - start
            travelled = float(delta @ along) if along is not None else float(np.linalg.norm(delta))
            if stop_after_m is not None and travelled >= stop_after_m:
                done = True
                break
            if until is not None and until(q):
                done = True
                break
        t = (self.now_ns - t0_ns) / 1e9
        return Run(dmin, dmin <= 0.0, det_min, travelled, t, vmax, done, det, det0)


# ----------------------------------------------------------------------------- scenarios


def make_arm() -> ArmKinematics:
    return ArmKinematics(tool_offset_m=0.1, tool_radius_m=0.01)


def make_robot(arm: ArmKinematics, q0: Vec = Q0) -> SimRobot:
    """A :class:`SimRobot` (default limits and controller rate) starting at ``q0``'s pose."""
    pos, quat = arm.fk(q0)
    cfg = SimRobotConfig(
        initial_tool_position_m=(float(pos[0]), float(pos[1]), float(pos[2])),
        initial_tool_orientation_xyzw=(
            float(quat[0]),
            float(quat[1]),
            float(quat[2]),
            float(quat[3]),
        ),
    )
    return SimRobot(cfg, arm=arm, tool_speed_limit_m_s=MAX_SPEED_M_S)


METHODS = ("monitor", "servo-default", "servo-monitor-thr")


def make_stage(
    method: str,
    arm: ArmKinematics,
    obstacles: Sequence[Obstacle],
    timings_us: list[float] | None = None,
) -> SafetyStage | None:
    if method == "monitor":
        return MonitorStage(arm, obstacles, timings_us=timings_us)
    if method == "servo-default":
        return ServoStage(arm, obstacles)
    if method == "servo-monitor-thr":
        return ServoStage(arm, obstacles, threshold_m=None, check_hz=None)
    if method == "none":
        return None
    raise ValueError(f"unknown method {method!r}; known: {', '.join((*METHODS, 'none'))}")


def constant(twist: Sequence[float]) -> Operator:
    tw = np.asarray(twist, dtype=float)
    return lambda q: tw


def joint_target(arm: ArmKinematics, q_goal: Vec, speed_m_s: float) -> Operator:
    """The twist J(q)·(q_goal − q) scaled to ``speed_m_s`` (angular counted over 0.1 m),
    slowing proportionally (5 /s) in the last ``speed_m_s``/5 so it settles on the goal."""

    def command(q: Vec) -> Vec:
        tw = arm.jacobian(q) @ (q_goal - q)
        s = math.hypot(float(np.linalg.norm(tw[:3])), 0.1 * float(np.linalg.norm(tw[3:])))
        return tw * min(speed_m_s / s, 5.0) if s > 1e-9 else np.zeros(6)

    return command


def pose_travel_m(arm: ArmKinematics, q_from: Vec, q_to: Vec) -> float:
    """‖Δp‖ + 0.1 m · Δangle between two joint states' tool poses (the speed measure of
    :func:`joint_target`)."""
    p0, r0 = arm.fk(q_from)
    p1, r1 = arm.fk(q_to)
    return float(np.linalg.norm(p1 - p0)) + 0.1 * qt.angle_between(r0, r1)


def slide_geometry(speed_m_s: float) -> tuple[float, float, float]:
    """(along, into the wall, start gap) of the slide at commanded speed ``speed_m_s``: it
    starts outside Servo's 0.02 m and th_dist(‖v‖) (plus a margin), and the command is tilted
    into the wall so that, unimpeded, it would reach the wall halfway along the slide."""
    gap = max(SERVO_SCENE_THRESHOLD_M, th_dist(speed_m_s)) + SLIDE_MARGIN_M
    angle = math.atan2(gap, SLIDE_LENGTH_M / 2.0)
    return speed_m_s * math.cos(angle), speed_m_s * math.sin(angle), gap


def time_to_regain_s(times_s: Sequence[float], dets: Sequence[float], th_det: float) -> float:
    """The first time at which |det| exceeds ``th_det`` (NaN if never)."""
    for t, d in zip(times_s, dets, strict=True):
        if d > th_det:
            return float(t)
    return math.nan


def _round(value: float, nd: int) -> float | None:
    return None if not math.isfinite(value) else round(value, nd)


def _row(target: str, pose: str, method: str, speed: float, run: Run) -> dict[str, Any]:
    return {
        "target": target,
        "pose": pose,
        "method": method,
        "speed_m_s": speed,
        "min_distance_m": _round(run.min_distance_m, 6),
        "contact": bool(run.contact),
        "min_abs_det": round(run.min_abs_det, 7),
        "travelled_m": round(run.travelled_m, 4),
        "max_tool_speed_m_s": round(run.max_tool_speed_m_s, 4),
        "sim_time_s": round(run.sim_time_s, 3),
    }


def run_suite(quick: bool) -> dict[str, Any]:
    started = _dt.datetime.now(_dt.UTC)
    arm = make_arm()
    mcfg = monitor_config()
    tip0, _ = arm.fk(Q0)
    # the table stands in front of the base (x from 0.2 m), its top 0.15 m below the tool tip
    table = Obstacle.box("table", (1.0, 2.0, 0.1), (0.7, 0.0, tip0[2] - APPROACH_GAP_M - 0.05))
    wall_x = tip0[0] + APPROACH_GAP_M
    wall = Obstacle.box("wall", (0.1, 2.0, 2.0), (wall_x + 0.05, 0.0, 0.5))
    dwell_s = 1.0 if quick else 2.0
    speeds = (0.05, 0.25) if quick else SPEEDS_M_S
    rows: list[dict[str, Any]] = []
    timings: list[float] = []

    def pipeline(method: str, obstacles: Sequence[Obstacle], q0: Vec = Q0) -> Pipeline:
        stage = make_stage(method, arm, obstacles, timings)
        return Pipeline(make_robot(arm, q0), stage, obstacles)

    approaches = (("table", table, (0.0, 0.0, -1.0)), ("wall", wall, (1.0, 0.0, 0.0)))
    for target, obstacle, direction in approaches:
        for v in speeds:
            for method in METHODS:
                p = pipeline(method, [obstacle])
                r = p.run(
                    constant([*(v * np.array(direction)), 0, 0, 0]), APPROACH_GAP_M / v + dwell_s
                )
                rows.append(_row(target, "", method, v, r))

    # singular poses: the approach (min |det|), then leaving from one common singular start
    sing_methods = ("monitor", "servo-default")
    leave_cap_s = 3.0 if quick else 5.0
    sing_speeds = (0.1, 0.25) if quick else SPEEDS_M_S
    for pose, goal in SINGULAR_POSES.items():
        travel = pose_travel_m(arm, Q0, goal)
        for v in sing_speeds:
            duration = 1.3 * travel / v + dwell_s
            for method in sing_methods:
                r = pipeline(method, []).run(joint_target(arm, goal, v), duration)
                rows.append(_row("singularity", pose, method, v, r))
            for method in ("monitor", "servo-default", "none"):
                p = Pipeline(make_robot(arm), None)
                p.run(joint_target(arm, goal, v), duration)  # into the singular pose, unguarded
                p.set_stage(make_stage(method, arm, [], timings))
                p.reanchor()
                r = p.run(
                    joint_target(arm, Q0, v),
                    leave_cap_s,
                    until=lambda q: arm.abs_det(q) > mcfg.th_det,
                )
                row = _row("leave-singularity", pose, method, v, r)
                row["start_abs_det"] = round(r.start_abs_det, 7)
                row["time_to_th_det_s"] = round(r.sim_time_s, 3) if r.done else None
                row["cap_s"] = leave_cap_s
                rows.append(row)

    # sliding along a wall (normal −y), pushing into it, from outside both zones
    cap_factor = 3.0 if quick else 5.0
    slide_speeds = (SLIDE_SPEED_M_S, 0.25) if quick else SPEEDS_M_S
    d0_q0 = None
    for v in slide_speeds:
        v_along, v_into, gap = slide_geometry(v)
        slide_wall = Obstacle.box("slide_wall", (2.0, 0.1, 2.0), (0.0, 0.2, 0.5))
        if d0_q0 is None:
            d0_q0 = min_distance(arm, [slide_wall], Q0)
        slide_wall.move((0.0, 0.2 - (d0_q0 - gap), 0.5), (0, 0, 0, 1))
        ideal = SLIDE_LENGTH_M / v_along
        cap_s = cap_factor * ideal
        for method in METHODS:
            p = pipeline(method, [slide_wall])
            r = p.run(
                constant([v_along, v_into, 0, 0, 0, 0]),
                cap_s,
                along=np.array([1.0, 0.0, 0.0]),
                stop_after_m=SLIDE_LENGTH_M,
            )
            row = _row("slide", "", method, v, r)
            row |= {
                "start_gap_m": round(gap, 4),
                "along_m_s": round(v_along, 4),
                "into_wall_m_s": round(v_into, 4),
                "finished": r.done,
                "slide_time_s": round(r.sim_time_s, 3) if r.done else None,
                "ideal_time_s": round(ideal, 3),
                "cap_s": round(cap_s, 3),
            }
            rows.append(row)
    arm.close()
    return make_result(
        "monitor",
        quick=quick,
        params={
            "plant": "SimRobot (remote_daemon.robot), 1 kHz steps, defaults",
            "arm": "xarm/xarm6_robot.urdf",
            "tool_offset_m": 0.1,
            "controller_hz": SimRobotConfig().controller_hz,
            "joint_speed_limit_rad_s": SimRobotConfig().joint_speed_limit_rad_s,
            "joint_accel_limit_rad_s2": SimRobotConfig().joint_accel_limit_rad_s2,
            "max_speed_m_s": MAX_SPEED_M_S,
            "speeds_m_s": list(speeds),
            "th_det": mcfg.th_det,
            "det_stop": mcfg.det_stop,
            "d_stop_m": mcfg.d_stop_m,
            "approach_gap_m": APPROACH_GAP_M,
            "dwell_s": dwell_s,
            "slide_length_m": SLIDE_LENGTH_M,
            "slide_speeds_m_s": list(slide_speeds),
            "slide_cap_factor": cap_factor,
            "leave_cap_s": leave_cap_s,
            "servo": (
                f"exp(k(d-thr)), k=-ln(0.001)/thr; servo-default thr={SERVO_SCENE_THRESHOLD_M} m "
                f"checked at {SERVO_COLLISION_CHECK_HZ:g} Hz; servo-monitor-thr thr=th_dist(|v|) "
                f"every tick; condition number {SERVO_KAPPA_LOW:g}..{SERVO_KAPPA_HARD:g} "
                f"(x{SERVO_LEAVING_MULTIPLIER:g} leaving)"
            ),
        },
        metrics=suite_metrics(rows, timings, mcfg),
        rows=rows,
        started_at=started,
    )


def _slide_row(rows: Sequence[Mapping[str, Any]], method: str) -> Mapping[str, Any] | None:
    for r in rows:
        if r["target"] == "slide" and r["method"] == method and r["speed_m_s"] == SLIDE_SPEED_M_S:
            return r
    return None


def suite_metrics(
    rows: Sequence[Mapping[str, Any]], timings_us: Sequence[float], mcfg: MonitorConfig
) -> dict[str, float]:
    """The suite's metrics from its rows (a slide that did not finish has a null time and
    ``*_completed`` 0: never an extrapolation)."""

    def of(method: str, targets: Sequence[str]) -> list[Mapping[str, Any]]:
        return [r for r in rows if r["method"] == method and r["target"] in targets]

    metrics: dict[str, float] = {}
    for key, name, method in (
        ("slide_time_s", "slide", "monitor"),
        ("slide_time_baseline_s", "slide_baseline", "servo-default"),
        ("slide_time_baseline_monitor_thr_s", "slide_baseline_monitor_thr", "servo-monitor-thr"),
    ):
        r = _slide_row(rows, method)
        metrics[key] = math.nan if r is None or r["slide_time_s"] is None else r["slide_time_s"]
        if r is not None:
            metrics[f"{name}_completed"] = float(bool(r["finished"]))
            metrics[f"{name}_cap_s"] = float(r["cap_s"])
    mon_dist = [r["min_distance_m"] for r in of("monitor", ("table", "wall", "slide"))]
    mon_det = [r["min_abs_det"] for r in of("monitor", ("singularity",))]
    metrics["monitor_contacts"] = float(sum(r["contact"] for r in rows if r["method"] == "monitor"))
    for method in ("servo-default", "servo-monitor-thr"):
        key = method.replace("-", "_")
        metrics[f"{key}_contacts"] = float(
            sum(r["contact"] for r in of(method, ("table", "wall", "slide")))
        )
        metrics[f"{key}_slides_unfinished"] = float(
            sum(not r["finished"] for r in of(method, ("slide",)))
        )
    metrics["monitor_slides_unfinished"] = float(
        sum(not r["finished"] for r in of("monitor", ("slide",)))
    )
    metrics["monitor_min_distance_m"] = min(
        (d for d in mon_dist if d is not None), default=math.nan
    )
    metrics["monitor_min_abs_det"] = min(mon_det, default=math.nan)
    leave = of("monitor", ("leave-singularity",))
    times = [r["time_to_th_det_s"] for r in leave]
    metrics["monitor_leave_unfinished"] = float(sum(t is None for t in times))
    metrics["monitor_leave_time_max_s"] = max((t for t in times if t is not None), default=math.nan)
    for method in ("servo-default", "none"):
        ts = [r["time_to_th_det_s"] for r in of(method, ("leave-singularity",))]
        metrics[f"{method.replace('-', '_')}_leave_unfinished"] = float(sum(t is None for t in ts))
    metrics["det_floor"] = mcfg.det_stop
    metrics["th_det"] = mcfg.th_det
    metrics["d_stop_m"] = mcfg.d_stop_m
    tim = percentiles(timings_us)
    metrics["monitor_update_p50_us"] = tim["p50"]
    metrics["monitor_update_p99_us"] = tim["p99"]
    return metrics


# ----------------------------------------------------------------------------- reporting


def slide_time_text(row: Mapping[str, Any] | None) -> str:
    """``2.5 s``, or ``did not finish in 15 s`` (never an extrapolation)."""
    if row is None:
        return "not measured"
    if row.get("finished") and row.get("slide_time_s") is not None:
        return f"{row['slide_time_s']:.3g} s"
    return f"did not finish in {row['cap_s']:g} s"


def leave_time_text(row: Mapping[str, Any] | None) -> str:
    if row is None:
        return "not measured"
    if row.get("time_to_th_det_s") is not None:
        return f"{row['time_to_th_det_s']:.3g} s"
    return f"did not leave in {row['cap_s']:g} s"


def _mm(value: Any) -> str:
    return "–" if value is None else f"{1000 * value:.2f}"


def _yes(value: Any) -> str:
    return "**yes**" if value else "no"


def markdown_lines(result: Mapping[str, Any]) -> list[str]:
    """The E6 section of docs/RESULTS.md: per-scenario tables, every method side by side."""
    rows = result.get("rows") or []
    params = result.get("params") or {}
    if not rows or "method" not in rows[0] or rows[0].get("method") == "baseline":
        return ["Result from an older `teleop-bench monitor` (no per-method rows).", ""]
    methods = [m for m in METHODS if any(r["method"] == m for r in rows)]
    by = {(r["target"], r["pose"], r["method"], r["speed_m_s"]): r for r in rows}
    lines = [
        "Simulated: the plant is `SimRobot` (IK, joint speed and acceleration limits, "
        f"{params.get('controller_hz', 250):g} Hz controller) behind the remote's "
        "command stage (its rate limit and integration); only the safety stage differs between columns. `servo-default`: "
        "MoveIt Servo's collision scaling at its defaults (0.02 m, checked at 10 Hz); "
        "`servo-monitor-thr`: the same law at the monitor's th_dist(‖v‖), checked every tick.",
        "",
    ]

    def speeds(target: str, pose: str = "") -> list[float]:
        return sorted({r["speed_m_s"] for r in rows if r["target"] == target and r["pose"] == pose})

    for target in ("table", "wall"):
        sp = speeds(target)
        if not sp:
            continue
        lines += [
            f"Approach the {target} (from {params.get('approach_gap_m', 0.15):g} m): minimum "
            "distance (mm) and contact.",
            "",
            "| speed (m/s) | " + " | ".join(f"{m} min d | {m} contact" for m in methods) + " |",
            "|---|" + "---|---|" * len(methods),
        ]
        for v in sp:
            cells = []
            for m in methods:
                r = by.get((target, "", m, v)) or {}
                cells += [_mm(r.get("min_distance_m")), _yes(r.get("contact"))]
            lines.append(f"| {v:g} | " + " | ".join(cells) + " |")
        lines.append("")
    sing = [
        m
        for m in ("monitor", "servo-default")
        if any(r["target"] == "singularity" and r["method"] == m for r in rows)
    ]
    if sing:
        lines += [
            f"Singular poses: minimum |det J| (th_det {params.get('th_det')}, floor "
            f"{params.get('det_stop')}).",
            "",
            "| pose | speed (m/s) | " + " | ".join(sing) + " |",
            "|---|---|" + "---|" * len(sing),
        ]
        for pose in ("elbow", "wrist"):
            for v in speeds("singularity", pose):
                cells = [
                    f"{(by.get(('singularity', pose, m, v)) or {}).get('min_abs_det', math.nan):.5f}"
                    for m in sing
                ]
                lines.append(f"| {pose} | {v:g} | " + " | ".join(cells) + " |")
        lines.append("")
    leave_methods = [
        m
        for m in ("monitor", "servo-default", "none")
        if any(r["target"] == "leave-singularity" and r["method"] == m for r in rows)
    ]
    if leave_methods:
        lines += [
            "Leaving a singularity: from the same singular start (reached with no safety stage), "
            "the time until |det J| > th_det driving back (`none`: no safety stage).",
            "",
            "| pose | speed (m/s) | start abs det | " + " | ".join(leave_methods) + " |",
            "|---|---|---|" + "---|" * len(leave_methods),
        ]
        for pose in ("elbow", "wrist"):
            for v in speeds("leave-singularity", pose):
                first = by.get(("leave-singularity", pose, leave_methods[0], v)) or {}
                cells = [
                    leave_time_text(by.get(("leave-singularity", pose, m, v)))
                    for m in leave_methods
                ]
                lines.append(
                    f"| {pose} | {v:g} | {first.get('start_abs_det', math.nan):.5f} | "
                    + " | ".join(cells)
                    + " |"
                )
        lines.append("")
    sp = speeds("slide")
    if sp:
        lines += [
            f"Sliding {params.get('slide_length_m', SLIDE_LENGTH_M):g} m along a wall, pushing "
            "into it (unimpeded it would reach the wall halfway), starting outside both zones: "
            "time, minimum distance (mm), contact.",
            "",
            "| speed (m/s) | start gap (mm) | ideal (s) | "
            + " | ".join(f"{m} time | {m} min d | {m} contact" for m in methods)
            + " |",
            "|---|---|---|" + "---|---|---|" * len(methods),
        ]
        for v in sp:
            first = by.get(("slide", "", methods[0], v)) or {}
            cells = []
            for m in methods:
                r = by.get(("slide", "", m, v))
                cells += [
                    slide_time_text(r),
                    _mm((r or {}).get("min_distance_m")),
                    _yes((r or {}).get("contact")),
                ]
            lines.append(
                f"| {v:g} | {_mm(first.get('start_gap_m'))} | {first.get('ideal_time_s', math.nan):g} | "
                + " | ".join(cells)
                + " |"
            )
        lines.append("")
    return lines


def slide_check_lines(result: Mapping[str, Any]) -> list[str]:
    """The slide target: the monitor finishes, and faster than each Servo stage (a stage that
    did not finish is said so, with its cap)."""
    rows = result.get("rows") or []
    mon = _slide_row(rows, "monitor")
    if mon is None:
        return []
    out = []
    for method in ("servo-default", "servo-monitor-thr"):
        base = _slide_row(rows, method)
        if base is None:
            continue
        t_mon = mon["slide_time_s"] if mon.get("finished") else math.inf
        t_base = base["slide_time_s"] if base.get("finished") else math.inf
        ok = math.isfinite(t_mon) and t_mon < t_base
        out.append(
            f"- sliding {SLIDE_LENGTH_M:g} m along the wall at {SLIDE_SPEED_M_S:g} m/s: monitor "
            f"{slide_time_text(mon)} vs {method} {slide_time_text(base)} → "
            f"**{'met' if ok else 'MISSED'}**"
        )
    return out


def print_rows(rows: Sequence[Mapping[str, Any]]) -> None:
    print(
        f"{'target':<18}{'pose':<7}{'method':<19}{'v m/s':>6}{'min d mm':>10}{'contact':>9}"
        f"{'min|det|':>10}{'time s':>9}"
    )
    for r in rows:
        d = "-" if r["min_distance_m"] is None else f"{r['min_distance_m'] * 1000:.2f}"
        t = r.get("slide_time_s", r.get("time_to_th_det_s", r.get("sim_time_s")))
        ts = "dnf" if t is None else f"{t:.3f}"
        print(
            f"{r['target']:<18}{r['pose']:<7}{r['method']:<19}{r['speed_m_s']:>6.2f}{d:>10}"
            f"{r['contact']!s:>9}{r['min_abs_det']:>10.5f}{ts:>9}"
        )


def register(app: typer.Typer) -> None:
    @app.command("monitor")
    def monitor(
        quick: bool = typer.Option(
            False, "--quick", help="two speeds per scenario, shorter dwell and caps"
        ),
        json_path: Path | None = typer.Option(None, "--json", help="write spec-08 JSON here"),
    ) -> None:
        """E6: the state monitor vs MoveIt Servo's laws on the simulated robot the remote
        drives (table, wall, singular poses and leaving them, sliding along a wall)."""
        result = run_suite(quick)
        print_rows(result["rows"])
        print_metrics(result)
        write_json(result, json_path)
