"""The remote's command pipeline (remote_daemon.stage): the one rate limit, the twist
integrated once into the robot's pose, the one controller schedule (the robot's), the one speed
limit, and the monitor predicting with the robot's controller."""

from __future__ import annotations

import math

import numpy as np
import pytest

from remote_daemon.config import RemoteConfig
from remote_daemon.robot import SimRobot
from remote_daemon.scene import DEFAULT_SCENE, Scene, load_scene
from remote_daemon.stage import (
    ControlStage,
    StageInput,
    Twist,
    command_pose,
    integrate,
    rate_limit,
)
from shared import quat as qt
from shared.config import validate
from shared.errors import ConfigError
from shared.wire.kinematic import OperatorSample

MS = 1_000_000


def _sample(seq: int, now_ns: int, pos: tuple[float, float, float]) -> OperatorSample:
    return OperatorSample(
        1, seq, now_ns, pos, (0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), engaged=True
    )


def test_rate_limit_caps_the_speed_and_keeps_the_direction() -> None:
    v = rate_limit((0.3, 0.4, 0.0), (0.0, 0.0, 0.0), 0.25, 0.004)
    assert math.hypot(*v) == pytest.approx(0.25)
    assert v[0] / v[1] == pytest.approx(0.75)
    # a step within the limit is taken in one period
    v = rate_limit((0.0005, 0.0, 0.0), (0.0, 0.0, 0.0), 0.25, 0.004)
    assert v == pytest.approx((0.125, 0.0, 0.0))


def test_integrate_is_the_inverse_of_the_twist_toward_a_pose() -> None:
    start, target = (0.4, 0.0, 0.2), (0.4005, -0.0002, 0.2001)
    q0 = qt.from_axis_angle((0.0, 0.0, 1.0), 0.3)
    q1 = qt.mul(qt.from_axis_angle((1.0, 0.0, 0.0), 0.002), q0)
    lin = rate_limit(target, start, 0.25, 0.004)
    ang = [w / 0.004 for w in qt.relative_rotvec(q1, q0)]
    pos, quat = integrate(start, q0, (*lin, *ang), 0.004)
    assert pos == pytest.approx(target, abs=1e-15)
    assert quat == pytest.approx(q1, abs=1e-15)


def test_command_pose_is_the_rate_limited_twist_integrated_once() -> None:
    start, q0 = (0.4, 0.0, 0.2), qt.from_axis_angle((0.0, 0.0, 1.0), 0.3)
    q1 = qt.mul(qt.from_axis_angle((1.0, 0.0, 0.0), 0.002), q0)
    # a target within one period's step is reached in that period
    near = (0.4005, -0.0002, 0.2001)
    pos, quat = command_pose(near, q1, start, q0, 0.25, 0.004)
    assert pos == pytest.approx(near, abs=1e-15)
    assert quat == pytest.approx(q1, abs=1e-15)
    # one further away is approached at the speed limit, in its direction
    pos, _ = command_pose((0.5, 0.0, 0.2), q0, start, q0, 0.25, 0.004)
    assert pos == pytest.approx((0.4 + 0.25 * 0.004, 0.0, 0.2), abs=1e-15)


def test_command_pose_integrates_what_the_safety_stage_returns() -> None:
    seen: list[tuple[object, Twist, float, int]] = []

    def halve(q: qt.Floats, twist: Twist, dt_s: float, now_ns: int) -> list[float]:
        seen.append((q, twist, dt_s, now_ns))
        return [0.5 * w for w in twist]

    start, q0 = (0.4, 0.0, 0.2), (0.0, 0.0, 0.0, 1.0)
    joints = (0.0, -0.5, -0.8, 0.0, 1.3, 0.0)
    pos, quat = command_pose(
        (0.5, 0.0, 0.2), q0, start, q0, 0.25, 0.004, safety=halve, q=joints, now_ns=7 * MS
    )
    # the stage saw the rate-limited twist, the measured joints and the time
    assert seen == [(joints, pytest.approx((0.25, 0.0, 0.0, 0.0, 0.0, 0.0)), 0.004, 7 * MS)]
    assert pos == pytest.approx((0.4 + 0.5 * 0.25 * 0.004, 0.0, 0.2), abs=1e-15)
    assert quat == pytest.approx(q0)
    # a stage that stops the command holds the command pose where it is
    stop = command_pose(
        (0.5, 0.0, 0.2), q0, start, q0, 0.25, 0.004, safety=lambda q, t, d, n: [0.0] * 6
    )
    assert stop == (start, pytest.approx(q0))


def test_the_monitors_own_speed_field_is_gone_with_a_message_naming_it() -> None:
    with pytest.raises(ConfigError, match=r"monitor\.max_speed_m_s = 0\.2 was removed"):
        validate(RemoteConfig, {"monitor": {"max_speed_m_s": 0.2}})
    with pytest.raises(ConfigError, match=r"max_speed_m_s = 0\.3"):
        validate(RemoteConfig, {"max_speed_m_s": 0.3})


def _stage(**cfg: object) -> ControlStage:
    return ControlStage(validate(RemoteConfig, cfg), Scene(load_scene(DEFAULT_SCENE)))


def test_one_schedule_the_command_runs_one_ms_before_each_robot_tick() -> None:
    stage = _stage()
    robot = stage.robot
    assert isinstance(robot, SimRobot)
    start = robot.state().tool_position_m
    target = (start[0] + 0.05, start[1], start[2])
    stage.connect(0)
    commands: list[int] = []
    ticks: list[int] = []
    seen = robot.ticks
    for k in range(1, 41):
        now = k * MS
        stage.set_input(StageInput(_sample(k, now, target), now, now, False))
        before = stage.counters["commands"]
        stage.step(now)
        if stage.counters["commands"] != before:
            commands.append(now)
        if robot.ticks != seen:
            seen = robot.ticks
            ticks.append(now)
    period = robot.control_period_ns
    assert ticks == [period * j for j in range(1, 11)]
    assert commands == [t - MS for t in ticks]
    stage.close()


def test_one_speed_limit_lowered_at_run_time_bounds_command_and_tool() -> None:
    stage = _stage(max_speed_m_s=0.2)
    robot = stage.robot
    assert isinstance(robot, SimRobot)
    assert robot.tool_speed_limit_m_s == 0.2
    assert stage.monitor.max_speed_m_s == 0.2
    stage.set_speed_limit(0.1)
    assert robot.tool_speed_limit_m_s == 0.1
    with pytest.raises(ConfigError, match="speed limit"):
        stage.set_speed_limit(0.25)
    x, y, z = robot.state().tool_position_m
    target = (x, y + 0.15, z)
    path = []
    for k in range(1, 1201):
        now = k * MS
        stage.set_input(StageInput(_sample(k, now, target), now, now, False))
        stage.step(now)
        path.append(robot.state().tool_position_m)
    dt_s = robot.control_period_ns / 1e9
    assert stage.max_command_step_m <= 0.1 * dt_s + 1e-12
    speed = np.linalg.norm(np.diff(np.array(path), axis=0), axis=1) / 1e-3
    assert 0.05 < float(speed.max()) <= 0.1 * 1.01
    stage.close()


def test_the_stages_safety_stage_passes_the_twist_unless_the_monitor_acts() -> None:
    stage = _stage()
    q = np.asarray(stage.robot.state().q)
    free: Twist = (0.01, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert stage._monitored(q, free, 0.004, 0) is free
    assert not stage.intervening
    assert stage.counters["monitor_interventions"] == 0
    # an angular speed beyond the monitor's cap: it acts, and the intervention is counted once
    fast: Twist = (0.0, 0.0, 0.0, 0.0, 0.0, 100.0)
    for k in range(3):
        out = stage._monitored(q, fast, 0.004, k * 4 * MS)
        assert abs(out[5]) < 100.0
    assert stage.intervening
    assert stage.counters["monitor_interventions"] == 1
    assert stage.monitor_counts["SPEED_LIMITED"] == 3
    stage.close()


def test_the_monitor_predicts_with_the_robots_controller() -> None:
    stage = _stage()
    robot = stage.robot
    assert isinstance(robot, SimRobot)
    assert stage.monitor.model is robot
    q = np.asarray(robot.state().q)
    jac = robot.arm.jacobian(q)
    # first order: the converged IK resolves a twist exactly (J·M = I)
    np.testing.assert_allclose(jac @ robot.joint_rates(jac), np.eye(6), atol=1e-9)
    # and it reaches what the controller's IK reaches with one period's step, within the
    # IK's own tolerance (1e-5 m, 1e-4 rad) plus the step's second order
    twist = np.array([0.2, -0.1, 0.1, 0.0, 0.0, 0.5])
    dt = 0.004
    pos, quat = robot.arm.fk(q)
    aim_pos = pos + twist[:3] * dt
    aim_q = qt.mul(qt.from_rotvec(tuple(twist[3:] * dt)), quat)
    q_ik = robot.arm.ik(aim_pos, aim_q, q)
    q_fo = q + robot.joint_rates(jac) @ twist * dt
    for q_end in (q_ik, q_fo):
        p_end, r_end = robot.arm.fk(q_end)
        assert np.linalg.norm(p_end - aim_pos) < 3e-5
        assert qt.angle_between(r_end, aim_q) < 3e-4
    assert np.linalg.norm(q_fo - q_ik) < 0.05 * np.linalg.norm(q_ik - q)
    stage.close()
