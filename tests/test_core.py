"""OperatorCore on a MemoryNetwork against a fake remote: late join, gap recovery, alarm and
recovery, remote restart, clock probes, malformed/foreign input, virtual ink."""

from __future__ import annotations

import pytest

from operator_daemon.config import OperatorConfig
from operator_daemon.core import OperatorCore, State
from shared.config import validate
from shared.errors import ConfigError
from shared.keys import Keys
from shared.transport import DataClass, MemoryNetwork
from shared.wire.kinematic import decode_operator
from shared.wire.messages import GeometryUpdate, Impedance, ImpedanceUpdate, Primitive
from tests.fake_remote import FakeRemote
from tests.twin_fakes import ball, board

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
    net, remote, core = _setup(alarm_timeout_ms=50.0)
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
