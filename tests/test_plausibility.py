"""Received samples are bounded by physics before they can move the robot or the twin
(issue 12, build item 3; spec 06): outside the workspace, faster than a hand, or with an
impossible force, a sample is dropped and counted."""

from __future__ import annotations

import numpy as np
import pytest

from shared.config import validate
from shared.errors import ConfigError
from shared.plausibility import (
    REASON_FORCE,
    REASON_SPEED,
    REASON_WORKSPACE,
    PlausibilityConfig,
    PlausibilityGate,
)
from tests.test_binding import AWAY, HOME, Op, make, run

MS = 1_000_000


def test_gate_workspace_speed_force_and_recovery() -> None:
    g = PlausibilityGate(PlausibilityConfig(max_speed_m_s=2.0))
    assert g.check((0.4, 0.0, 0.25), 0, 0) is None
    assert g.check((0.4, 0.001, 0.25), MS, MS) is None  # 1 m/s
    assert g.check((5.0, 0.0, 0.25), 2 * MS, 2 * MS) == REASON_WORKSPACE
    assert (
        g.check((0.4, 0.0, 0.25), 2 * MS, 2 * MS, objects=[(1, (0.0, 0.0, 1e300))])
        == REASON_WORKSPACE
    )
    assert g.check((0.4, 0.0, 0.25), 2 * MS, 2 * MS, force_n=(0, 0, 1e4)) == REASON_FORCE
    # one sample 0.5 m away 1 ms later: 500 m/s
    assert g.check((0.4, 0.5, 0.25), 3 * MS, 3 * MS) == REASON_SPEED
    # the reference stays the last accepted sample: the next genuine one passes
    assert g.check((0.4, 0.002, 0.25), 4 * MS, 4 * MS) is None
    # a sender that really is 0.5 m away is accepted once 0.5 m / 2 m/s = 250 ms have passed
    assert g.check((0.4, 0.5, 0.25), 100 * MS, 100 * MS) == REASON_SPEED
    assert g.check((0.4, 0.5, 0.25), 260 * MS, 260 * MS) is None
    assert g.rejected == {REASON_WORKSPACE: 2, REASON_FORCE: 1, REASON_SPEED: 2}


def test_a_forged_future_send_time_cannot_freeze_the_stream() -> None:
    g = PlausibilityGate(PlausibilityConfig(max_speed_m_s=2.0))
    assert g.check((0.4, 0.0, 0.25), 0, 0) is None
    # sent "10 s later", 0.1 m away: plausible on its own send time, so it becomes the
    # reference; the genuine stream (send times now in its past) passes again as soon as the
    # receiver's own clock makes the 0.1 m back plausible (50 ms), not after 10 s
    assert g.check((0.4, 0.1, 0.25), 10_000 * MS, MS) is None
    assert g.check((0.4, 0.0, 0.25), 2 * MS, 2 * MS) == REASON_SPEED
    assert g.check((0.4, 0.0, 0.25), 52 * MS, 52 * MS) is None


def test_a_bad_workspace_names_the_field() -> None:
    with pytest.raises(ConfigError, match="workspace_min_m"):
        validate(
            PlausibilityConfig,
            {"workspace_min_m": [1.0, 0.0, 0.0], "workspace_max_m": [0.0, 1.0, 1.0]},
        )


def test_the_robot_never_follows_an_implausible_operator_sample() -> None:
    """A sample far outside the workspace, and a single 0.15 m jump between two samples,
    move the robot 0 mm; the stream around them is followed as usual."""
    net, core, _ = make()
    a = Op(net, "a", 1)
    a.announce()
    run(net, core, 0, 600, lambda k, t: a.send(t, HOME))
    start = np.array(core.robot.state().tool_position_m)

    def bad(k: int, t: int) -> None:
        a.send(t, HOME)
        if k % 10 == 0:
            a.send(t, (4.0, 0.0, 0.25))  # outside the workspace
        if k % 10 == 5:
            a.send(t, AWAY)  # 0.15 m in 1 ms

    path = run(net, core, 600, 1000, bad)
    assert float(np.max(np.linalg.norm(path - start, axis=1))) < 1e-3
    assert core.counters["implausible_dropped"] == 200
    core.close()


def test_the_twin_never_takes_an_implausible_remote_sample() -> None:
    """One remote sample that has the board 0.3 m away (a spoof with the right tag, or a
    corrupted observer) does not move the twin board; the stream around it does."""
    from operator_daemon.config import OperatorConfig
    from operator_daemon.core import OperatorCore
    from shared.transport import MemoryNetwork
    from tests.fake_remote import FakeRemote
    from tests.twin_fakes import board

    net = MemoryNetwork()
    remote = FakeRemote(net.node("remote"), "gate", [board(version=3)])
    cfg = validate(
        OperatorConfig, {"session": "gate", "jitter": {"mode": "fixed", "fixed_delay_ms": 2.0}}
    )
    core = OperatorCore(cfg, net.node("operator"))
    try:
        ys = []
        for k in range(2000):
            t = k * MS
            net.deliver_due(t)
            remote.move(1, (0.35, 0.30 if k % 100 == 50 else 0.0, 0.05))
            remote.tick(t)
            core.tick(t)
            if 1 in core.twin.objects:
                ys.append(core.twin.objects[1].position_m[1])
        assert ys and max(abs(y) for y in ys) < 1e-6
        assert core.counters["implausible_dropped"] == 20
    finally:
        core.close()


def test_an_object_a_sample_left_out_is_judged_over_the_time_since_it_was_seen() -> None:
    """Samples carry an unchanged object only at its refresh (shared.deadband): a board
    absent for 100 ms that moved 5 mm meanwhile (0.05 m/s) is plausible, though 5 mm in the
    1 ms since the previous sample would not be; a 5 mm jump between consecutive samples
    that both carry it still is implausible. (Judged against the previous sample, every
    sample after such an absence was rejected, and the operator never followed again.)"""
    from shared.plausibility import PlausibilityConfig, PlausibilityGate

    gate = PlausibilityGate(PlausibilityConfig())
    ms = 1_000_000
    tool = (0.4, 0.0, 0.3)
    assert gate.check(tool, 0, 0, objects=[(2, (0.5, 0.0, 0.05))]) is None
    for k in range(1, 100):  # the board left out for 99 samples
        assert gate.check(tool, k * ms, k * ms) is None
    assert gate.check(tool, 100 * ms, 100 * ms, objects=[(2, (0.505, 0.0, 0.05))]) is None
    reason = gate.check(tool, 101 * ms, 101 * ms, objects=[(2, (0.510, 0.0, 0.05))])
    assert reason == "faster than max_speed_m_s"
