"""Haptic devices: scripted (moving board frame), CSV, record/replay and the Zenoh-key bridge."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from operator_daemon.bridge import ExampleBridgeDriver
from operator_daemon.devices import (
    BridgeDevice,
    DeviceConfig,
    DeviceRecorder,
    ReplayDevice,
    ScriptedDevice,
    make_device,
)
from operator_daemon.frames import Pose, inverse_transform_point, quat_from_axis_angle
from operator_daemon.patterns import Pattern, PatternConfig
from shared.config import validate
from shared.errors import ConfigError
from shared.keys import Keys
from shared.transport import MemoryNetwork

MS = 1_000_000


def test_scripted_device_follows_the_pattern_in_the_moving_board_frame() -> None:
    pattern = Pattern.from_config(PatternConfig(press_depth_m=0.002, start_delay_s=0.0))
    board: list[Pose] = [((0.35, 0.0, 0.05), (0.0, 0.0, 0.0, 1.0))]
    dev = ScriptedDevice(pattern, lambda: board[0])
    for k in range(3000):
        t = k * MS
        y = 0.05 * math.sin(2 * math.pi * t / 4e9)  # the board slides and tilts
        board[0] = (
            (0.35, y, 0.05),
            quat_from_axis_angle((1.0, 0.0, 0.0), math.radians(5) * math.sin(t / 1e9)),
        )
        s = dev.read(t)
        if dev.start_ns is None:  # the glide from home to the first point, disengaged
            assert not s.engaged
            continue
        local = inverse_transform_point(board[0], s.position_m)
        want = pattern.sample(dev.path_time_s(t))
        assert local == pytest.approx((want.x_m, want.y_m, want.z_m), abs=1e-9)
        assert s.engaged
    # home (0.35, 0, 0.20) to the first point (a corner of the square, on the board): 0.16 m
    # at 0.25 m/s
    assert dev.start_ns is not None and 0.5e9 < dev.start_ns < 0.75e9


def test_scripted_device_waits_for_a_board() -> None:
    pattern = Pattern.from_config(PatternConfig())
    frame: list[Pose | None] = [None]
    dev = ScriptedDevice(pattern, lambda: frame[0], home_position_m=(0.3, 0.0, 0.2))
    s = dev.read(5 * MS)
    assert (s.position_m, s.engaged, dev.start_ns) == ((0.3, 0.0, 0.2), False, None)
    frame[0] = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
    s = dev.read(7 * MS)  # the glide to the first point starts, disengaged
    assert not s.engaged and dev.start_ns is None
    t, last = 7 * MS, s.position_m
    while dev.start_ns is None:
        t += MS
        s = dev.read(t)
        assert math.dist(s.position_m, last) <= 0.25e-3 + 1e-12  # ≤ 0.25 m/s, never a jump
        last = s.position_m
    assert s.engaged and t - 7 * MS == pytest.approx(
        math.dist((0.3, 0.0, 0.2), s.position_m) / 0.25 * 1e9, abs=2 * MS
    )


def test_csv_device_in_world_frame_with_engage_column(tmp_path: Path) -> None:
    f = tmp_path / "p.csv"
    f.write_text("t_s,x_m,y_m,z_m,engage\n0,0.3,0,0.1,1\n1,0.4,0,0.1,0\n")
    cfg = validate(DeviceConfig, {"kind": "csv", "csv_path": str(f)})
    net = MemoryNetwork()
    dev = make_device(cfg, transport=net.node("op"), keys=Keys("t"), board_frame=None)
    s0, s1 = dev.read(0), dev.read(500 * MS)
    assert s0.engaged and s1.position_m == pytest.approx((0.35, 0.0, 0.1))
    assert s1.velocity_m_s[0] == pytest.approx(0.1)
    assert not dev.read(1500 * MS).engaged


def test_device_config_validation_names_the_field() -> None:
    with pytest.raises(ConfigError, match="csv_path"):
        validate(DeviceConfig, {"kind": "csv"})
    with pytest.raises(ConfigError, match="max_force_n"):
        validate(DeviceConfig, {"max_force_n": -1})


def test_record_then_replay_reproduces_the_session(tmp_path: Path) -> None:
    pattern = Pattern.from_config(PatternConfig(start_delay_s=0.0))
    dev = ScriptedDevice(pattern, None)
    rec = DeviceRecorder()
    originals = []
    for k in range(0, 2000, 2):
        s = dev.read(10 * MS + k * MS)
        rec.record(s)
        originals.append(s)
    f = tmp_path / "session.csv"
    rec.write_csv(f)
    replay = ReplayDevice.load(f)
    assert replay.duration_s == pytest.approx(1.998)
    for k, orig in zip(range(0, 2000, 2), originals, strict=True):
        got = replay.read(777 * MS + k * MS)
        assert got.position_m == pytest.approx(orig.position_m, abs=1e-12)
        assert got.engaged == orig.engaged
    replay2 = ReplayDevice.load(f)
    replay2.read(0)
    mid = replay2.read(1 * MS)  # between two recorded rows: interpolated
    halfway = [
        0.5 * (a + b) for a, b in zip(originals[0].position_m, originals[1].position_m, strict=True)
    ]
    assert mid.position_m == pytest.approx(halfway, abs=1e-12)
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x\n")
    with pytest.raises(ConfigError, match="header"):
        ReplayDevice.load(bad)


def test_bridge_device_with_the_example_driver_over_memory_transport() -> None:
    net = MemoryNetwork()
    keys = Keys("bridge-test")
    driver = ExampleBridgeDriver(net.node("driver"), keys)
    dev = BridgeDevice(net.node("op"), keys, offset_m=(0.0, 0.0, -0.05), stale_timeout_ms=20.0)
    assert not dev.read(0).engaged  # nothing yet
    for k in range(1, 50):
        t = k * MS
        net.deliver_due(t)
        driver.step(t)
        net.deliver_due(t)
        s = dev.read(t)
        want = driver.position_at(t / 1e9)
        assert s.position_m == pytest.approx((want[0], want[1], want[2] - 0.05), abs=1e-6)
        assert s.engaged and s.sample_ns == t
        dev.write_force((0.0, 0.0, 1.5), t)
    net.deliver_due(50 * MS)
    driver.step(50 * MS)
    assert len(driver.forces) == 49
    assert driver.forces[-1].force_n == pytest.approx((0.0, 0.0, 1.5))
    assert driver.forces[-1].echo_seq == 48
    # a malformed state is counted and dropped; a silent driver makes the device disengage
    net.node("x").publisher(
        keys.device_state,
        __import__("shared.transport", fromlist=["DataClass"]).DataClass.KINEMATIC,
    ).put(b"junk")
    net.deliver_due(51 * MS)
    assert dev.read(51 * MS).engaged and dev.malformed == 1
    assert not dev.read(200 * MS).engaged and dev.stale
