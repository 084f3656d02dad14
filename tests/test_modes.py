"""Control modes: direct, proportional, velocity; deadman; re-anchoring; axis locks."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from operator_daemon.modes import AxisLock, ControlMode, ModeMapper, ModesConfig

IDENT = (0.0, 0.0, 0.0, 1.0)
MS = 1_000_000


def quat_z(angle: float) -> np.ndarray:
    return Rotation.from_euler("z", angle).as_quat()


def test_direct_follows_the_device_absolutely() -> None:
    m = ModeMapper(ModesConfig(), initial_pos=(0.3, 0, 0.2))
    pos, quat, active = m.update((0.1, 0.2, 0.3), quat_z(0.2), True, 0)
    assert active
    np.testing.assert_allclose(pos, [0.1, 0.2, 0.3])
    np.testing.assert_allclose(np.abs(quat), np.abs(quat_z(0.2)), atol=1e-12)


def test_deadman_holds_the_target_while_released() -> None:
    for mode in ControlMode:
        m = ModeMapper(ModesConfig(mode=mode), initial_pos=(0.3, 0, 0.2))
        m.update((0, 0, 0), IDENT, True, 0)
        held, _, _ = m.update((0.01, 0, 0), IDENT, True, 1 * MS)
        for k in range(2, 10):
            pos, _, active = m.update((0.01 + 0.01 * k, 0.05, 0), quat_z(0.1 * k), False, k * MS)
            assert not active
            np.testing.assert_allclose(pos, held)


def test_proportional_is_relative_to_the_engage_anchor_and_clutches() -> None:
    m = ModeMapper(ModesConfig(mode=ControlMode.PROPORTIONAL), initial_pos=(0.3, 0, 0.2))
    pos, _, _ = m.update((1.0, 1.0, 1.0), IDENT, True, 0)
    np.testing.assert_allclose(pos, [0.3, 0, 0.2])  # no jump at engage
    pos, _, _ = m.update((1.05, 1.0, 0.98), IDENT, True, MS)
    np.testing.assert_allclose(pos, [0.35, 0, 0.18])
    m.update((2.0, 2.0, 2.0), IDENT, False, 2 * MS)  # release, move the device far away
    pos, _, _ = m.update((2.0, 2.0, 2.0), IDENT, True, 3 * MS)  # re-engage: clutch, no jump
    np.testing.assert_allclose(pos, [0.35, 0, 0.18])
    pos, _, _ = m.update((2.0, 2.01, 2.0), IDENT, True, 4 * MS)
    np.testing.assert_allclose(pos, [0.35, 0.01, 0.18])


def test_proportional_scale_and_rotation() -> None:
    m = ModeMapper(
        ModesConfig(mode=ControlMode.PROPORTIONAL, proportional_scale=0.5), (0, 0, 0), quat_z(1.0)
    )
    m.update((0, 0, 0), IDENT, True, 0)
    pos, quat, _ = m.update((0.1, 0, 0), quat_z(0.4), True, MS)
    np.testing.assert_allclose(pos, [0.05, 0, 0])
    assert Rotation.from_quat(quat).as_euler("xyz")[2] == pytest.approx(1.2)


def test_velocity_mode_moves_only_by_the_last_step() -> None:
    m = ModeMapper(ModesConfig(mode=ControlMode.VELOCITY, velocity_gain=0.5), (0.3, 0, 0.2))
    pos, _, _ = m.update((5, 5, 5), IDENT, True, 0)
    np.testing.assert_allclose(pos, [0.3, 0, 0.2])
    pos, _, _ = m.update((5.02, 5, 5), IDENT, True, MS)
    np.testing.assert_allclose(pos, [0.31, 0, 0.2])
    pos, _, _ = m.update((5.02, 5, 5), IDENT, True, 2 * MS)  # device still: robot still
    np.testing.assert_allclose(pos, [0.31, 0, 0.2])
    pos, _, _ = m.update((5.12, 5, 5), IDENT, True, 500 * MS)  # after a long gap: ignored
    np.testing.assert_allclose(pos, [0.31, 0, 0.2])


def test_velocity_deadband_ignores_tremor() -> None:
    m = ModeMapper(
        ModesConfig(mode=ControlMode.VELOCITY, velocity_gain=1.0, velocity_deadband_m=1e-3)
    )
    m.update((0, 0, 0), IDENT, True, 0)
    pos, _, _ = m.update((5e-4, 0, 0), IDENT, True, MS)
    np.testing.assert_allclose(pos, 0)
    pos, _, _ = m.update((5e-3, 0, 0), IDENT, True, 2 * MS)
    np.testing.assert_allclose(pos, [4.5e-3, 0, 0])


@pytest.mark.parametrize("first", list(ControlMode))
@pytest.mark.parametrize("second", list(ControlMode))
def test_switching_mode_while_engaged_never_jumps(first: ControlMode, second: ControlMode) -> None:
    m = ModeMapper(ModesConfig(mode=first), (0.3, 0, 0.2), quat_z(0.3))
    m.update((0.0, 0.1, 0.2), quat_z(-0.5), True, 0)
    before, qb, _ = m.update((0.02, 0.1, 0.2), quat_z(-0.4), True, MS)
    m.set_mode(second, 2 * MS)
    after, qa, _ = m.update((0.02, 0.1, 0.2), quat_z(-0.4), True, 2 * MS)
    np.testing.assert_allclose(after, before, atol=1e-12)
    assert Rotation.from_quat(qa).inv() * Rotation.from_quat(qb) is not None
    assert (Rotation.from_quat(qa).inv() * Rotation.from_quat(qb)).magnitude() < 1e-9
    # and the new mode then follows the device from there
    nxt, _, _ = m.update((0.03, 0.1, 0.2), quat_z(-0.4), True, 3 * MS)
    gain = 0.5 if second == ControlMode.VELOCITY else 1.0
    np.testing.assert_allclose(nxt - after, [0.01 * gain, 0, 0], atol=1e-9)


def test_switch_while_released_does_not_jump_at_engage() -> None:
    m = ModeMapper(ModesConfig(mode=ControlMode.PROPORTIONAL), (0.3, 0, 0.2))
    m.update((0, 0, 0), IDENT, True, 0)
    held, _, _ = m.update((0.05, 0, 0), IDENT, True, MS)
    m.update((0.05, 0, 0), IDENT, False, 2 * MS)
    m.set_mode(ControlMode.DIRECT, 3 * MS)
    pos, _, _ = m.update((0.9, 0.9, 0.9), IDENT, True, 4 * MS)
    np.testing.assert_allclose(pos, held)


def test_translation_only_lock_keeps_orientation() -> None:
    m = ModeMapper(
        ModesConfig(mode=ControlMode.PROPORTIONAL, lock=AxisLock.TRANSLATION_ONLY),
        (0, 0, 0),
        quat_z(0.2),
    )
    m.update((0, 0, 0), IDENT, True, 0)
    pos, quat, _ = m.update((0.1, 0.0, 0.0), quat_z(1.0), True, MS)
    np.testing.assert_allclose(pos, [0.1, 0, 0])
    assert Rotation.from_quat(quat).as_euler("xyz")[2] == pytest.approx(0.2)


def test_rotation_only_lock_keeps_position() -> None:
    m = ModeMapper(
        ModesConfig(mode=ControlMode.PROPORTIONAL, lock=AxisLock.ROTATION_ONLY), (0.3, 0, 0.2)
    )
    m.update((0, 0, 0), IDENT, True, 0)
    pos, quat, _ = m.update((0.1, 0.1, 0.1), quat_z(0.7), True, MS)
    np.testing.assert_allclose(pos, [0.3, 0, 0.2])
    assert Rotation.from_quat(quat).as_euler("xyz")[2] == pytest.approx(0.7)


def test_tool_z_lock_moves_only_along_the_tool_axis() -> None:
    # tool z pointing down (180° about x)
    down = Rotation.from_euler("x", np.pi).as_quat()
    m = ModeMapper(
        ModesConfig(mode=ControlMode.PROPORTIONAL, lock=AxisLock.TOOL_Z_ONLY), (0.3, 0, 0.2), down
    )
    m.update((0, 0, 0), IDENT, True, 0)
    pos, quat, _ = m.update((0.05, 0.02, -0.03), quat_z(0.5), True, MS)
    np.testing.assert_allclose(pos, [0.3, 0, 0.17], atol=1e-12)
    np.testing.assert_allclose(np.abs(quat), np.abs(down), atol=1e-12)


def test_releasing_a_lock_does_not_jump() -> None:
    m = ModeMapper(ModesConfig(mode=ControlMode.DIRECT, lock=AxisLock.ROTATION_ONLY), (0.3, 0, 0.2))
    m.update((0.3, 0, 0.2), IDENT, True, 0)
    before, _, _ = m.update((0.5, 0.1, 0.2), IDENT, True, MS)  # translation locked away
    m.set_lock(AxisLock.NONE)
    after, _, _ = m.update((0.5, 0.1, 0.2), IDENT, True, 2 * MS)
    np.testing.assert_allclose(after, before)
    nxt, _, _ = m.update((0.51, 0.1, 0.2), IDENT, True, 3 * MS)
    np.testing.assert_allclose(nxt - after, [0.01, 0, 0], atol=1e-12)
