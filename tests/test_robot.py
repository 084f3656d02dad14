"""SimRobot: tracking with feed-forward, joint limits, hold/resume; the compliant marker."""

from __future__ import annotations

import numpy as np
import pytest

from remote_daemon.robot import CompliantMarker, MarkerConfig, SimRobot, SimRobotConfig

MS = 1_000_000


def test_marker_force_and_contact_point_in_board_frame() -> None:
    m = CompliantMarker(MarkerConfig(stiffness_n_m=1000.0, max_compression_m=0.005))
    board = (np.array([0.4, 0.0, 0.1]), np.eye(3), np.array([0.15, 0.1, 0.005]))
    down = np.array([0.0, 0.0, -1.0])
    c = m.contact(np.array([0.42, 0.01, 0.103]), down, board)  # 2 mm below the surface
    assert c.in_contact and c.compression_m == pytest.approx(0.002)
    assert c.force_n[2] == pytest.approx(2.0)
    assert c.tip_board_m == pytest.approx((0.02, 0.01, 0.005))
    free = m.contact(np.array([0.42, 0.01, 0.106]), down, board)
    assert not free.in_contact and free.force_n == (0.0, 0.0, 0.0)
    off_board = m.contact(np.array([0.60, 0.01, 0.103]), down, board)
    assert not off_board.in_contact
    deep = m.contact(np.array([0.42, 0.01, 0.095]), down, board)
    assert deep.bottomed_out and deep.force_n[2] == pytest.approx(5.0)


@pytest.mark.parametrize("hz", [60.0, 250.0, 1000.0])
def test_tracks_a_moving_target_without_lag(hz: float) -> None:
    robot = SimRobot(SimRobotConfig(controller_hz=hz))
    start = np.array(robot.state().tool_position_m)
    quat = robot.state().tool_orientation_xyzw
    errs = []
    for k in range(1500):
        t = k * MS
        target = start + np.array([0.0, 0.05 * k / 1000, 0.0])  # 0.05 m/s
        robot.command(target, quat, t)
        robot.update(t)
        if k > 500:
            errs.append(np.linalg.norm(np.array(robot.state().tool_position_m) - target))
    # a 60 Hz servo without feed-forward would lag 0.05 · 16.7 ms ≈ 0.8 mm
    assert max(errs) < (0.2e-3 if hz >= 250 else 0.9e-3)
    assert robot.max_joint_step_rad <= robot.config.joint_speed_limit_rad_s / hz + 1e-12
    robot.close()


def test_hold_stops_commands_and_respects_limits() -> None:
    robot = SimRobot(SimRobotConfig(controller_hz=250.0))
    quat = robot.state().tool_orientation_xyzw
    far = np.array(robot.state().tool_position_m) + np.array([0.0, 0.3, -0.1])
    qd_max = 0.0
    for k in range(200):
        robot.command(far, quat, k * MS)
        robot.update(k * MS)
        qd_max = max(qd_max, robot.max_joint_step_rad)
    assert qd_max * 250.0 <= np.pi + 1e-9
    robot.hold(200 * MS)
    for k in range(200, 600):
        robot.command(far, quat, k * MS)  # ignored while holding
        robot.update(k * MS)
    assert robot.commanded_speed_m_s == 0.0 and robot.holding
    assert np.linalg.norm(robot.state().tool_velocity_m_s) < 1e-4  # settled at the hold pose
    robot.close()
