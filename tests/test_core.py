"""OperatorCore on a MemoryNetwork against a fake remote: late join, gap recovery, alarm and
recovery, remote restart, clock probes, malformed/foreign input, virtual ink."""

from __future__ import annotations

import logging
import math
from dataclasses import replace

import pytest

from operator_daemon.config import OperatorConfig
from operator_daemon.core import OperatorCore, State
from operator_daemon.devices import DeviceState, HapticDevice, Workspace
from shared.config import validate
from shared.errors import ConfigError
from shared.keys import Keys
from shared.transport import DataClass, MemoryNetwork
from shared.viz import VizConfig, VizSink
from shared.wire.kinematic import decode_operator
from shared.wire.messages import GeometryUpdate, Impedance, ImpedanceUpdate, ObjectAdded, Primitive
from tests.fake_remote import FakeRemote
from tests.twin_fakes import IMP, ball, board

MS = 1_000_000
SESSION = "core-test"


def _setup(offset_ns: int = 0, **cfg):
    net = MemoryNetwork()
    remote = FakeRemote(
        net.node("remote"), SESSION, [board(version=3), ball(version=1)], clock_offset_ns=offset_ns
    )
    config = validate(
        OperatorConfig,
        {"session": SESSION, "jitter": {"mode": "fixed", "fixed_delay_ms": 2.0}, **cfg},
    )
    core = OperatorCore(config, net.node("operator"))
    return net, remote, core


def _run(net, remote, core, start_ms: int, ticks: int) -> None:
    for k in range(start_ms, start_ms + ticks):
        t = k * MS
        net.deliver_due(t)
        remote.tick(t)
        core.tick(t)


def test_late_join_rebuilds_the_twin_and_draws() -> None:
    net, remote, core = _setup(offset_ns=123 * MS)
    remote.start(epoch=1)
    _run(net, remote, core, 0, 3000)
    try:
        assert remote.snapshots_served == 1
        assert {o: core.twin.objects[o].version for o in core.twin.objects} == {1: 3, 2: 1}
        assert core.twin.objects[1].position_m == pytest.approx((0.35, 0.0, 0.05))
        assert core.state is State.RUNNING
        assert core.clock.has_estimate and core.clock.offset_ns == pytest.approx(123 * MS, abs=1000)
        assert core.ink.points, "the scripted pattern drew no virtual ink"
        forces = [p.force_n for p in core.ink.points[-200:]]
        assert sum(forces) / len(forces) == pytest.approx(1000.0 * 0.002, rel=0.1)  # k·press depth
        assert all(abs(p.x_m) <= 0.0501 and abs(p.y_m) <= 0.0501 for p in core.ink.points)
        last = decode_operator(remote.operator_samples[-1])
        assert last.objects[0].object_id == 1 and last.objects[0].version == 3
        assert (
            last.predicted_force_n[2] > 1.0 and last.ee_position_m[2] < 0.055
        )  # device point presses in
        st = core.stats()
        assert st["counters"]["published"] == 3000 and st["counters"]["malformed_dropped"] == 0
    finally:
        core.close()


def test_gap_recovery_after_a_lost_model_update() -> None:
    net, remote, core = _setup()
    _run(net, remote, core, 0, 200)
    remote.update(ImpedanceUpdate(1, 4, Impedance(500.0, 1.0, 0.1, 0.0)), lose=True)
    remote.update(GeometryUpdate(1, 5, Primitive.box(0.15, 0.10, 0.01)))
    _run(net, remote, core, 200, 200)
    try:
        assert core.counters["gaps"] == 1 and remote.snapshots_served == 2
        obj = core.twin.objects[1]
        assert obj.version == 5 and obj.impedance.stiffness_n_m == 500.0
        assert obj.geometry == Primitive.box(0.15, 0.10, 0.01)
        assert core.twin.rebuilds == 2
    finally:
        core.close()


def test_alarm_when_the_remote_goes_silent_and_recovery_and_restart() -> None:
    # a restart is accepted once the old remote has been silent remote_takeover_ms
    net, remote, core = _setup(alarm_timeout_ms=50.0, remote_takeover_ms=80.0)
    remote.start(epoch=1)
    _run(net, remote, core, 0, 1500)
    try:
        assert core.state is State.RUNNING
        remote.silent = True
        _run(net, remote, core, 1500, 100)
        assert core.state is State.ALARM and core.counters["alarms"] == 1
        assert core.last_result is not None and core.last_result.force_n == (0.0, 0.0, 0.0)
        remote.silent = False
        remote.seq = 0  # the remote restarted: new epoch, sequence from 0, moved scene
        remote.move(1, (0.35, 0.02, 0.05))
        remote.start(epoch=2)
        _run(net, remote, core, 1600, 500)
        assert core.state is State.RUNNING
        assert core.counters["remote_restarts"] >= 1 and remote.snapshots_served >= 2
        assert core.twin.objects[1].position_m[1] == pytest.approx(0.02, abs=1e-3)
    finally:
        core.close()


def test_malformed_and_foreign_messages_are_counted_and_dropped() -> None:
    net, remote, core = _setup()
    other = FakeRemote(net.node("intruder"), "other-session", [board()])
    # the foreign remote publishes on OUR key (misconfigured bridge): tag mismatch
    other._kin = net.node("intruder").publisher(
        Keys(SESSION).remote_kinematics, DataClass.KINEMATIC
    )
    junk = net.node("junk")
    _run(net, remote, core, 0, 100)
    other.tick(100 * MS)
    junk.publisher(Keys(SESSION).remote_kinematics, DataClass.KINEMATIC).put(b"\x01\x02garbage")
    junk.publisher(Keys(SESSION).model_updates, DataClass.MODEL).put(b"\xc1")
    _run(net, remote, core, 100, 10)
    try:
        assert core.counters["foreign_dropped"] == 1
        assert core.counters["malformed_dropped"] == 2
        assert core.state is State.RUNNING
    finally:
        core.close()


def test_bad_config_names_the_field() -> None:
    with pytest.raises(ConfigError, match=r"rendering\.stiffness_n_m"):
        validate(OperatorConfig, {"rendering": {"stiffness_n_m": -5}})
    with pytest.raises(ConfigError, match="session"):
        validate(OperatorConfig, {"session": "a/b"})
    with pytest.raises(ConfigError, match=r"updater\.strategy"):
        validate(OperatorConfig, {"updater": {"strategy": "teleport"}})


# -- control modes, environment force, monitor status, view -----------------------------


class HandDevice(HapticDevice):
    """A device whose pose and engage the test sets by hand (unit-layer fake)."""

    def __init__(self, position=(0.0, 0.5, 0.4), engaged: bool = True) -> None:
        self.position = position
        self.engaged = engaged
        self.forces: list[tuple[float, float, float]] = []

    @property
    def max_force_n(self) -> float:
        return 10.0

    @property
    def workspace(self) -> Workspace:
        return Workspace((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0))

    def read(self, now_ns: int) -> DeviceState:
        return DeviceState(
            self.position, (0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0), 0, self.engaged, now_ns
        )

    def write_force(self, force_n, now_ns: int) -> None:
        self.forces.append(force_n)


def _setup_hand(objects=None, **cfg):
    net = MemoryNetwork()
    remote = FakeRemote(net.node("remote"), SESSION, objects or [board(version=3), ball()])
    config = validate(
        OperatorConfig,
        {"session": SESSION, "jitter": {"mode": "fixed", "fixed_delay_ms": 2.0}, **cfg},
    )
    dev = HandDevice()
    core = OperatorCore(config, net.node("operator"), dev)
    return net, remote, core, dev


def _last_ee(remote):
    return decode_operator(remote.operator_samples[-1])


def test_direct_mode_is_the_identity_and_a_switch_to_proportional_does_not_jump() -> None:
    net, remote, core, dev = _setup_hand()
    try:
        _run(net, remote, core, 0, 300)
        assert core.stats()["modes"] == {"mode": "direct", "lock": "none", "identity": True}
        _run(net, remote, core, 300, 5)
        assert _last_ee(remote).ee_position_m == pytest.approx(dev.position, abs=1e-4)
        core.set_mode("proportional", 305 * MS)
        _run(net, remote, core, 305, 5)
        assert _last_ee(remote).ee_position_m == pytest.approx((0.0, 0.5, 0.4), abs=1e-4)
        dev.position = (0.02, 0.5, 0.41)  # the hand moves: the target follows the displacement
        _run(net, remote, core, 310, 5)
        assert _last_ee(remote).ee_position_m == pytest.approx((0.02, 0.5, 0.41), abs=1e-4)
        # clutch: release, move the hand back, re-engage → the target stays, then follows again
        dev.engaged = False
        _run(net, remote, core, 315, 5)
        assert not _last_ee(remote).engaged
        dev.position = (0.0, 0.5, 0.4)
        _run(net, remote, core, 320, 5)
        assert _last_ee(remote).ee_position_m == pytest.approx((0.02, 0.5, 0.41), abs=1e-4)
        dev.engaged = True
        _run(net, remote, core, 325, 5)
        assert _last_ee(remote).ee_position_m == pytest.approx((0.02, 0.5, 0.41), abs=1e-4)
        dev.position = (0.0, 0.53, 0.4)
        _run(net, remote, core, 330, 5)
        ee = _last_ee(remote)
        assert ee.engaged and ee.ee_position_m == pytest.approx((0.02, 0.53, 0.41), abs=1e-4)
        assert core.counters["mode_switches"] == 1
        assert core.stats()["modes"]["identity"] is False
    finally:
        core.close()


def test_velocity_mode_and_translation_lock_and_direct_again_without_jump() -> None:
    net, remote, core, dev = _setup_hand(modes={"velocity_gain": 0.5})
    try:
        _run(net, remote, core, 0, 300)
        core.set_mode("velocity", 300 * MS)
        _run(net, remote, core, 300, 3)
        start = _last_ee(remote).ee_position_m
        for k in range(10):  # the hand moves 1 mm per tick along x for 10 ticks
            dev.position = (0.001 * (k + 1), 0.5, 0.4)
            _run(net, remote, core, 303 + k, 1)
        _run(net, remote, core, 313, 2)  # the last sample reaches the remote a tick later
        moved = _last_ee(remote).ee_position_m[0] - start[0]
        assert moved == pytest.approx(0.005, abs=2e-4)  # gain 0.5 × 10 mm
        core.set_lock("translation")
        core.set_mode("direct", 315 * MS)
        _run(net, remote, core, 315, 3)
        here = _last_ee(remote).ee_position_m
        assert here == pytest.approx((start[0] + 0.005, 0.5, 0.4), abs=2e-4)  # no jump back
        assert core.stats()["modes"] == {"mode": "direct", "lock": "translation", "identity": False}
    finally:
        core.close()


def _obstacle(top_z: float = 0.3):
    return ObjectAdded(
        7,
        1,
        "obstacle_block",
        Primitive.box(0.05, 0.05, 0.05),
        IMP,
        (0.0, 0.5, top_z - 0.05),
        (0.0, 0.0, 0.0, 1.0),
        True,
    )


def test_operator_feels_the_environment_force_ramp_near_a_twin_obstacle() -> None:
    """F = F_max·exp(λ_F·d): 0.25 N at d_f, F_max at contact, along the obstacle normal; the
    board is not an obstacle and the published predicted force excludes the env force."""
    net, remote, core, dev = _setup_hand(
        objects=[board(version=3), _obstacle()],
        env_force={"F_max_n": 3.3, "d_f_m": 0.1, "query_interval_ms": 5.0},
    )
    try:
        _run(net, remote, core, 0, 300)
        t = 300
        lam = math.log(0.25 / 3.3) / 0.1
        for d in (0.15, 0.0995, 0.06, 0.03, 0.01, 0.0):
            dev.position = (0.0, 0.5, 0.3 + d)
            _run(net, remote, core, t, 12)
            t += 12
            fx, fy, fz = dev.forces[-1]
            want = 0.0 if d > 0.1 else 3.3 * math.exp(lam * d)
            assert fz == pytest.approx(want, rel=0.02, abs=1e-3), d
            assert abs(fx) < 1e-6 and abs(fy) < 1e-6
            assert _last_ee(remote).predicted_force_n == (0.0, 0.0, 0.0)
        assert core.counters["env_queries"] > 0
        # the whiteboard (being drawn on) never pushes: hover 1 cm above it (the hand is
        # lifted off the device to get there, so the proxy does not drag along the block)
        dev.engaged = False
        _run(net, remote, core, t, 3)
        dev.position = (0.35, 0.0, 0.065)
        _run(net, remote, core, t + 3, 3)
        dev.engaged = True
        _run(net, remote, core, t + 6, 12)
        assert dev.forces[-1] == (0.0, 0.0, 0.0)
        # disabled: nothing
    finally:
        core.close()
    net, remote, core, dev = _setup_hand(
        objects=[board(version=3), _obstacle()], env_force={"enabled": False}
    )
    try:
        dev.position = (0.0, 0.5, 0.31)
        _run(net, remote, core, 0, 300)
        assert dev.forces[-1] == (0.0, 0.0, 0.0)
    finally:
        core.close()


def test_environment_force_is_capped_at_the_device_maximum_with_two_obstacles() -> None:
    other = ObjectAdded(
        8,
        1,
        "pillar",
        Primitive.box(0.05, 0.05, 0.05),
        IMP,
        (0.0, 0.5, 0.3 + 0.02 + 0.05 + 0.001),  # just above the device point
        (0.0, 0.0, 0.0, 1.0),
        True,
    )
    net, remote, core, dev = _setup_hand(
        objects=[board(version=3), _obstacle(), other],
        env_force={"F_max_n": 9.0, "obstacle_names": ["pillar"]},
    )
    try:
        dev.position = (0.005, 0.5, 0.3005)  # 0.5 mm above the block, 20 mm below the pillar
        _run(net, remote, core, 0, 300)
        f = dev.forces[-1]
        assert math.sqrt(sum(c * c for c in f)) <= 10.0 + 1e-9
        assert f[2] > 0.0  # the nearer block wins
        assert len(core.obstacles.nearest) == 2
    finally:
        core.close()


def test_an_operator_the_remote_does_not_follow_is_in_alarm_not_running() -> None:
    # finding 7: a restarted operator said "running" (and sent engaged samples) for ~2 s
    # while the remote still followed the old one's tag and held the robot
    from shared.wire.messages import Status, encode_message

    net, remote, core = _setup()
    remote.start(epoch=1)
    _run(net, remote, core, 0, 1500)
    try:
        assert core.state is State.RUNNING
        other = {"bound_instance_tag": float((core.instance_tag + 1) & 0xFFFF)}
        remote._status.put(encode_message(Status("remote", 0, {}, other, "")))
        _run(net, remote, core, 1500, 20)
        assert core.bound_elsewhere and core.state is State.ALARM
        assert core.last_result is not None and core.last_result.force_n == (0.0, 0.0, 0.0)
        mine = {"bound_instance_tag": float(core.instance_tag)}
        remote._status.put(encode_message(Status("remote", 0, {}, mine, "")))
        _run(net, remote, core, 1520, 20)
        assert not core.bound_elsewhere and core.state is State.RUNNING
    finally:
        core.close()


def test_remote_monitor_status_is_kept_and_intervening_is_logged(caplog) -> None:
    net, remote, core, _dev = _setup_hand()
    try:
        _run(net, remote, core, 0, 300)
        remote.status(300 * MS, {"HALT_FOR_COLLISION": 3, "DECELERATE_FOR_COLLISION": 1}, "wall")
        remote.intervening = True
        with caplog.at_level(logging.INFO, logger="operator_daemon.core"):
            _run(net, remote, core, 300, 50)
            st = core.stats()["monitor"]
            assert st["intervening"] is True
            assert st["codes"] == {"HALT_FOR_COLLISION": 3, "DECELERATE_FOR_COLLISION": 1}
            assert st["status_text"] == "wall"
            remote.intervening = False
            remote.holding = True
            _run(net, remote, core, 350, 50)
        msgs = [r.getMessage() for r in caplog.records]
        assert any(
            "intervening (DECELERATE_FOR_COLLISION=1, HALT_FOR_COLLISION=3)" in m for m in msgs
        )
        assert any("stopped intervening" in m for m in msgs)
        assert core.stats()["monitor"]["holding"] is True
        assert core.counters["monitor_interventions"] == 1
        assert core.counters["status_messages"] == 1
    finally:
        core.close()


class RecordingViz:
    """Records the VizSink calls the core makes (unit-layer fake of shared.viz.VizSink)."""

    enabled = True

    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def __getattr__(self, name):
        def record(*args, **kwargs):
            self.calls.append((name, args, kwargs))

        return record

    def names(self, kind: str) -> list[tuple]:
        return [c for c in self.calls if c[0] == kind]


def test_core_hands_the_view_poses_geometry_ink_scalars_and_alarms() -> None:
    net = MemoryNetwork()
    remote = FakeRemote(net.node("remote"), SESSION, [board(version=3), ball()])
    config = validate(
        OperatorConfig,
        {
            "session": SESSION,
            "jitter": {"mode": "fixed", "fixed_delay_ms": 2.0},
            "alarm_timeout_ms": 50.0,
        },
    )
    viz = RecordingViz()
    core = OperatorCore(config, net.node("operator"), viz=viz)  # type: ignore[arg-type]
    try:
        remote.start(epoch=1)
        _run(net, remote, core, 0, 3000)
        geoms = {c[1][1]: c[1][2] for c in viz.names("object_geometry")}
        assert geoms == {1: board().geometry, 2: ball().geometry}
        poses = viz.names("object_pose")
        assert {c[1][1] for c in poses} == {1, 2} and len(poses) >= 2 * 100
        assert viz.names("point") and viz.names("arrow")
        assert len(viz.names("ink")) == len(core.ink) > 0
        scalars = {c[1][0] for c in viz.names("scalar")}
        for name in (
            "rtt_ms",
            "oneway_delay_ms",
            "clock_offset_ms",
            "jitter_depth_ms",
            "jitter_target_ms",
            "loss_pct",
            "loop_period_ms",
            "twin_error_mm",
        ):
            assert f"operator/{name}" in scalars, name
        remote.silent = True
        _run(net, remote, core, 3000, 100)
        assert any("ALARM" in c[1][1] for c in viz.names("event"))
        assert viz.names("pen_up")  # the alarm lifted the proxy off the board
    finally:
        core.close()


def test_core_with_a_real_sink_saves_a_recording(tmp_path) -> None:
    net, remote, _ = _setup()[0:3]
    cfg = VizConfig(mode="save", rrd_path=tmp_path / "op.rrd", pose_rate_hz=200.0)
    sink = VizSink(cfg, SESSION, wall_offset_ns=0)
    config = validate(OperatorConfig, {"session": SESSION, "viz": cfg.model_dump()})
    core = OperatorCore(config, net.node("operator2"), viz=sink)
    try:
        _run(net, remote, core, 0, 1000)
    finally:
        core.close()
        sink.close()
    assert sink.error is None and sink.logged > 10
    assert (tmp_path / "op.rrd").stat().st_size > 1000


def test_motion_laws_from_the_scene_reach_the_updater() -> None:
    law = {
        "type": "composite",
        "lateral": {"axis": [0, 1, 0], "amplitude_m": 0.05, "speed_m_s": 0.05},
    }
    moving = replace(board(version=3), motion=law)
    bad = replace(ball(), motion={"type": "orbit"})
    net = MemoryNetwork()
    remote = FakeRemote(net.node("remote"), SESSION, [moving, bad])
    config = validate(OperatorConfig, {"session": SESSION, "updater": {"prediction": "motion-law"}})
    core = OperatorCore(config, net.node("operator"))
    try:
        _run(net, remote, core, 0, 100)
        assert core.updater.motion(1) is not None and core.updater.motion(2) is None
        assert core.counters["motion_laws"] == 1 and core.counters["bad_motion_laws"] == 1
    finally:
        core.close()


def test_a_model_message_no_snapshot_can_close_starts_no_request_storm() -> None:
    """Issue finding: one message with a version gap started an endless storm (35 892
    snapshot requests in one run): it was re-buffered after every load. Now it is replayed
    once on top of the snapshot that answered, dropped, and gap requests back off."""
    net, remote, core = _setup()
    _run(net, remote, core, 0, 300)
    before = core.counters["snapshots_requested"]
    forged = net.node("intruder").publisher(Keys(SESSION).model_updates, DataClass.MODEL)
    from shared.wire.messages import encode_message

    # version 1000 of object 1: no snapshot (version 3) will ever reach it
    forged.put(encode_message(GeometryUpdate(1, 1000, Primitive.box(0.5, 0.5, 0.5))))
    _run(net, remote, core, 300, 5000)
    try:
        assert core.counters["snapshots_requested"] - before == 1
        assert core.counters["gaps_dropped"] == 1
        assert core.twin.objects[1].version == 3  # the forged geometry was never applied
        # again, and at once an ordinary gap (a lost update) inside the back-off: it is
        # recovered by the one request at the end of the back-off, the forgery dropped again
        forged.put(encode_message(GeometryUpdate(1, 2000, Primitive.box(0.5, 0.5, 0.5))))
        _run(net, remote, core, 5300, 100)
        remote.update(ImpedanceUpdate(1, 4, Impedance(500.0, 1.0, 0.1, 0.0)), lose=True)
        remote.update(GeometryUpdate(1, 5, Primitive.box(0.15, 0.10, 0.01)))
        _run(net, remote, core, 5400, 5000)
        assert core.twin.objects[1].version == 5
        assert core.counters["snapshots_requested"] - before == 3
        assert core.counters["gaps_dropped"] == 2
    finally:
        core.close()


def test_the_views_force_arrow_starts_at_the_proxy_on_the_surface() -> None:
    """operator_daemon.vizout: the device point, the proxy and the force arrow each frame; the
    arrow from the proxy (from the device point, inside the board in contact, it was hidden)."""
    net = MemoryNetwork()
    remote = FakeRemote(net.node("remote"), SESSION, [board(version=3)])
    config = validate(
        OperatorConfig, {"session": SESSION, "jitter": {"mode": "fixed", "fixed_delay_ms": 2.0}}
    )
    viz = RecordingViz()
    core = OperatorCore(config, net.node("operator"), viz=viz)  # type: ignore[arg-type]
    try:
        remote.start(epoch=1)
        _run(net, remote, core, 0, 3000)
    finally:
        core.close()
    markers = [c[1] for c in viz.calls if c[0] in ("point", "arrow")]
    proxies = [args[1] for args in markers if args[0] == "operator/proxy"]
    arrows = [args for args in markers if args[0] == "operator/force"]
    devices = [args[1] for args in markers if args[0] == "operator/device"]
    assert len(proxies) == len(arrows) == len(devices) > 100
    assert all(arrow[1] == proxy for arrow, proxy in zip(arrows, proxies, strict=True))
    assert any(math.hypot(*arrow[2]) > 0 for arrow in arrows)  # it touched the board
