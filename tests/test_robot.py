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


def _contact_reference(m: CompliantMarker, tip, axis, board):  # type: ignore[no-untyped-def]
    """The marker contact in numpy (the formulation the float version replaced)."""
    centre, rot, half = board
    local = rot.T @ (tip - centre)
    a_local = rot.T @ axis
    depth = float(half[2] - local[2])
    inside = abs(local[0]) <= half[0] and abs(local[1]) <= half[1]
    if depth <= 0.0 or not inside or depth > 2.0 * half[2] + m.config.max_compression_m:
        return None
    az = float(a_local[2])
    s = depth / -az if az < -1e-6 else depth
    contact_local = local - s * a_local
    f = m.config.stiffness_n_m * min(s, m.config.max_compression_m)
    return s, -axis * f, centre + rot @ contact_local, contact_local


def test_marker_contact_matches_the_matrix_formulation_on_tilted_boards() -> None:
    from scipy.spatial.transform import Rotation

    m = CompliantMarker(MarkerConfig(stiffness_n_m=1000.0, max_compression_m=0.01))
    rng = np.random.default_rng(11)
    hits = 0
    for _ in range(500):
        rot = Rotation.from_rotvec(rng.normal(0, 0.15, 3)).as_matrix()
        centre = np.array([0.4, 0.0, 0.1]) + rng.uniform(-0.1, 0.1, 3)
        board = (centre, rot, np.array([0.15, 0.1, 0.005]))
        axis = Rotation.from_rotvec(rng.normal(0, 0.2, 3)).apply([0.0, 0.0, -1.0])
        tip = board[0] + rot @ np.array([*rng.uniform(-0.12, 0.12, 2), rng.uniform(-0.02, 0.01)])
        c = m.contact(tip, axis, board)
        ref = _contact_reference(m, tip, axis, board)
        assert c.in_contact is (ref is not None)
        if ref is not None:
            hits += 1
            s, f, world, local = ref
            assert c.compression_m == pytest.approx(s, abs=1e-12)
            np.testing.assert_allclose(c.force_n, f, atol=1e-9)
            np.testing.assert_allclose(c.tip_world_m, world, atol=1e-12)
            np.testing.assert_allclose(c.tip_board_m, local, atol=1e-12)
    assert hits > 100
