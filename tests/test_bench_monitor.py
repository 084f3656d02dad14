"""``teleop-bench monitor`` (E6): MoveIt Servo's laws, the command pipeline around the real
``SimRobot``, the slide geometry and the reporting, on inputs with known answers."""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from bench.monitor import (
    MS,
    SERVO_SCENE_THRESHOLD_M,
    SLIDE_LENGTH_M,
    MonitorStage,
    Pipeline,
    ServoStage,
    constant,
    make_arm,
    make_robot,
    markdown_lines,
    min_distance,
    monitor_config,
    servo_collision_scale,
    servo_singularity_scale,
    slide_check_lines,
    slide_geometry,
    slide_time_text,
    suite_metrics,
    time_to_regain_s,
)
from remote_daemon.arm import ArmKinematics
from remote_daemon.monitor import Obstacle, th_dist


@pytest.fixture(scope="module")
def arm() -> Iterator[ArmKinematics]:
    a = make_arm()
    yield a
    a.close()


def test_servo_collision_scale_is_1_at_the_threshold_0_001_at_contact_and_0_in_collision() -> None:
    thr = SERVO_SCENE_THRESHOLD_M
    assert servo_collision_scale(thr, thr) == pytest.approx(1.0)
    assert servo_collision_scale(0.05, thr) == 1.0
    assert servo_collision_scale(1e-12, thr) == pytest.approx(0.001, rel=1e-6)
    assert servo_collision_scale(thr / 2, thr) == pytest.approx(math.sqrt(0.001))
    assert servo_collision_scale(0.0, thr) == 0.0


def test_servo_singularity_scale_is_linear_17_to_30_and_doubled_when_leaving() -> None:
    assert servo_singularity_scale(10.0, True) == 1.0
    assert servo_singularity_scale(23.5, True) == pytest.approx(0.5)
    assert servo_singularity_scale(30.0, True) == 0.0
    # leaving: thresholds 34 and 60
    assert servo_singularity_scale(30.0, False) == 1.0
    assert servo_singularity_scale(47.0, False) == pytest.approx(0.5)
    assert servo_singularity_scale(700.0, False) == 0.0


def test_servo_default_checks_distance_at_10_hz_and_holds_the_scale_between(
    arm: ArmKinematics,
) -> None:
    calls: list[int] = []
    distances = iter([0.01, 0.5] * 100)

    def distance(q: Any) -> float:
        calls.append(1)
        return next(distances)

    box = Obstacle.box("b", (0.1, 0.1, 0.1), (2.0, 0.0, 0.0))
    stage = ServoStage(arm, [box], distance=distance)
    q = np.array([0.0, -0.5, -0.8, 0.0, 1.3, 0.0])
    tw = np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
    outs = [stage(q, tw, 0.004, k * 4 * MS)[0] for k in range(250)]  # 1 s of 4 ms ticks
    assert stage.checks == len(calls) == 10
    first = servo_collision_scale(0.01, SERVO_SCENE_THRESHOLD_M) * 0.1
    assert outs[:25] == pytest.approx([first] * 25)  # held for 100 ms
    assert outs[25:50] == pytest.approx([0.1] * 25)  # the next check: far, scale 1


def test_servo_at_the_monitor_threshold_checks_every_call(arm: ArmKinematics) -> None:
    box = Obstacle.box("b", (0.1, 0.1, 0.1), (2.0, 0.0, 0.0))
    d = th_dist(0.1) / 2
    stage = ServoStage(arm, [box], threshold_m=None, check_hz=None, distance=lambda q: d)
    q = np.array([0.0, -0.5, -0.8, 0.0, 1.3, 0.0])
    out = stage(q, np.array([0.1, 0, 0, 0, 0, 0.0]), 0.004, 0)
    assert out[0] == pytest.approx(0.1 * math.sqrt(0.001))
    for k in range(1, 5):
        stage(q, np.array([0.1, 0, 0, 0, 0, 0.0]), 0.004, k * MS)
    assert stage.checks == 5


def test_time_to_regain_is_the_first_sample_above_th_det() -> None:
    times = [0.001 * k for k in range(10)]
    dets = [0.001, 0.002, 0.004, 0.007, 0.0081, 0.009, 0.007, 0.01, 0.02, 0.03]
    assert time_to_regain_s(times, dets, 0.008) == pytest.approx(0.004)
    assert math.isnan(time_to_regain_s(times, [0.001] * 10, 0.008))


@pytest.mark.parametrize("speed", [0.05, 0.1, 0.25])
def test_the_slide_starts_outside_both_zones_and_would_reach_the_wall_halfway(
    speed: float,
) -> None:
    along, into, gap = slide_geometry(speed)
    assert math.hypot(along, into) == pytest.approx(speed)
    assert gap > SERVO_SCENE_THRESHOLD_M
    assert gap > th_dist(speed)
    assert into * (SLIDE_LENGTH_M / 2 / along) == pytest.approx(gap)


def test_the_pipeline_drives_simrobot_at_the_commanded_speed(arm: ArmKinematics) -> None:
    """No safety stage, free space: 0.1 m/s along x for 1 s moves the tool 0.1 m, less the
    acceleration ramp and the controller's period (known answer for the plumbing)."""
    p = Pipeline(make_robot(arm), None)
    r = p.run(constant([0.1, 0, 0, 0, 0, 0]), 1.0, along=np.array([1.0, 0.0, 0.0]))
    assert r.sim_time_s == pytest.approx(1.0)
    assert 0.1 - 0.006 <= r.travelled_m <= 0.1 + 1e-3
    # the limiter catches up the start-up lag faster than commanded, never beyond the cap
    assert 0.1 <= r.max_tool_speed_m_s <= 0.25


def test_the_pipeline_caps_a_runaway_target_at_the_rate_limit(arm: ArmKinematics) -> None:
    p = Pipeline(make_robot(arm), None)
    r = p.run(constant([1.0, 0, 0, 0, 0, 0]), 0.4, along=np.array([1.0, 0.0, 0.0]))
    assert r.max_tool_speed_m_s <= 0.25 + 1e-6
    assert r.travelled_m == pytest.approx(0.1, abs=0.01)  # 0.4 s at 0.25 m/s


def test_the_safety_stage_gets_the_rate_limited_twist_on_the_measured_joints(
    arm: ArmKinematics,
) -> None:
    """The bench's pipeline is the remote's (remote_daemon.stage.command_pose): the safety
    stage sees the rate-limited twist, once per controller tick, and what it returns is what
    the command integrates (here: a stop, so the tool stays put)."""
    calls: list[tuple[np.ndarray, tuple[float, ...], float, int]] = []

    def stop(q: Any, twist: Any, dt_s: float, now_ns: int) -> list[float]:
        calls.append((np.array(q), tuple(twist), dt_s, now_ns))
        return [0.0] * 6

    robot = make_robot(arm)
    p = Pipeline(robot, stop)
    start = np.array(robot.state().tool_position_m)
    q_start = np.array(robot.state().q)
    r = p.run(constant([1.0, 0, 0, 0, 0, 0]), 0.1)
    period_s = robot.control_period_ns / 1e9
    assert len(calls) == round(0.1 / period_s)
    for q, twist, dt_s, now_ns in calls:
        assert dt_s == period_s
        assert math.hypot(*twist[:3]) == pytest.approx(0.25)  # the one rate limit
        assert now_ns % MS == 0
        np.testing.assert_allclose(q, q_start)  # measured: held still by the stage
    assert np.allclose(p.cmd_pos, start)
    assert r.travelled_m < 1e-4


def test_the_monitor_stops_the_real_plant_before_a_wall(arm: ArmKinematics) -> None:
    tip, _ = arm.fk(np.array([0.0, -0.5, -0.8, 0.0, 1.3, 0.0]))
    wall = Obstacle.box("wall", (0.1, 2.0, 2.0), (tip[0] + 0.08 + 0.05, 0.0, 0.5))
    d0 = min_distance(arm, [wall], np.array([0.0, -0.5, -0.8, 0.0, 1.3, 0.0]))
    p = Pipeline(make_robot(arm), MonitorStage(arm, [wall]), [wall])
    r = p.run(constant([0.1, 0, 0, 0, 0, 0]), d0 / 0.1 + 0.5)
    assert not r.contact
    assert r.min_distance_m >= monitor_config().d_stop_m - 1e-3


def _slide(method: str, finished: bool, t: float | None, cap: float = 15.0) -> dict[str, Any]:
    return {
        "target": "slide",
        "pose": "",
        "method": method,
        "speed_m_s": 0.1,
        "min_distance_m": 0.004,
        "contact": False,
        "min_abs_det": 0.03,
        "finished": finished,
        "slide_time_s": t,
        "cap_s": cap,
        "start_gap_m": 0.04,
        "ideal_time_s": 3.0,
    }


def test_a_slide_that_does_not_finish_is_said_so_never_extrapolated() -> None:
    assert slide_time_text(_slide("servo-default", False, None)) == "did not finish in 15 s"
    assert slide_time_text(_slide("monitor", True, 3.04)) == "3.04 s"
    rows = [
        _slide("monitor", True, 3.04),
        _slide("servo-default", False, None),
        _slide("servo-monitor-thr", True, 2.9),
    ]
    lines = slide_check_lines({"rows": rows})
    assert "servo-default did not finish in 15 s → **met**" in lines[0]
    assert "**MISSED**" in lines[1]  # a baseline faster than the monitor is not hidden
    metrics = suite_metrics(rows, [], monitor_config())
    assert metrics["slide_time_s"] == pytest.approx(3.04)
    assert math.isnan(metrics["slide_time_baseline_s"])
    assert metrics["slide_baseline_completed"] == 0.0
    assert metrics["slide_baseline_cap_s"] == 15.0
    md = "\n".join(markdown_lines({"rows": rows, "params": {}}))
    assert "did not finish in 15 s" in md


def test_an_unfinished_monitor_slide_misses() -> None:
    rows = [_slide("monitor", False, None), _slide("servo-default", False, None)]
    assert "**MISSED**" in slide_check_lines({"rows": rows})[0]
