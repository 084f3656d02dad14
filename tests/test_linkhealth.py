"""LinkHealth on its own: the WAITING / RUNNING / ALARM state, clock probes and replies, the
remote's announcements (bind, restart, a second remote rejected) and its status."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

from operator_daemon.config import OperatorConfig
from operator_daemon.linkhealth import LinkHealth, State
from shared.binding import PeerBinding
from shared.clock import ClockFilter
from shared.jitter import JitterBuffer, JitterConfig
from shared.transport import FifoInbox, Received
from shared.wire.messages import (
    ROLE_REMOTE,
    ClockProbe,
    ClockReply,
    SessionStart,
    SessionStop,
    Status,
    decode_message,
    encode_message,
)

MS = 1_000_000


@dataclass
class FakeTwin:
    scene_version: int | None = None
    objects: dict[int, Any] = field(default_factory=dict)


class FakePublisher:
    def __init__(self) -> None:
        self.sent: list[Any] = []

    def put(self, payload: bytes) -> None:
        self.sent.append(decode_message(payload))


def _health(**cfg: Any) -> tuple[LinkHealth, dict[str, Any]]:
    config = OperatorConfig(session="lh", **cfg)
    counters: defaultdict[str, int] = defaultdict(int)
    bound: list[tuple[bool, int]] = []
    parts: dict[str, Any] = {
        "twin": FakeTwin(),
        "clock": ClockFilter(),
        "binding": PeerBinding("lh", int(config.remote_takeover_ms * MS)),
        "control": FifoInbox(),
        "status": FifoInbox(),
        "ctl": FakePublisher(),
        "stat": FakePublisher(),
        "counters": counters,
        "bound": bound,
    }
    health = LinkHealth(
        config,
        counters,
        parts["twin"],
        parts["clock"],
        parts["binding"],
        JitterBuffer(JitterConfig()),
        parts["control"],
        parts["status"],
        parts["ctl"],
        parts["stat"],
        None,
        lambda restarted, now_ns: bound.append((restarted, now_ns)),
    )
    return health, parts


def _in(inbox: FifoInbox, msg: Any, arrival_ns: int = 0) -> None:
    inbox(Received("k", encode_message(msg), arrival_ns))


def test_state_waiting_then_alarm_when_silent_running_with_samples() -> None:
    health, parts = _health(alarm_timeout_ms=250.0)
    assert health.update_state(0, None) is State.WAITING
    parts["twin"].scene_version = 1
    assert health.update_state(1 * MS, None) is State.ALARM  # none yet after start-up
    assert health.update_state(2 * MS, 2 * MS) is State.RUNNING
    assert health.update_state(252 * MS, 2 * MS) is State.RUNNING  # exactly the timeout
    assert health.update_state(253 * MS, 2 * MS) is State.ALARM
    assert health.update_state(254 * MS, 2 * MS) is State.ALARM
    assert parts["counters"]["alarms"] == 2  # each entry once


def test_a_remote_following_another_operator_is_an_alarm() -> None:
    health, parts = _health()
    health.start(epoch=5, tag=77)
    parts["twin"].scene_version = 1
    assert health.update_state(MS, MS) is State.RUNNING
    _in(parts["status"], Status("remote", 0, {}, {"bound_instance_tag": 78.0}, ""))
    health.drain(2 * MS)
    assert health.bound_elsewhere and not health.bound_here
    assert health.update_state(2 * MS, 2 * MS) is State.ALARM
    _in(parts["status"], Status("remote", 0, {"X": 1}, {"bound_instance_tag": 77.0}, "ok"))
    health.drain(3 * MS)
    assert health.bound_here and health.monitor_codes == {"X": 1}
    assert health.update_state(3 * MS, 3 * MS) is State.RUNNING


def test_clock_probes_and_their_replies_feed_the_filter() -> None:
    health, parts = _health(clock_probe_interval_ms=200.0)
    health.start(epoch=1, tag=1)
    health.control(10 * MS, 1, None)  # tick 1 probes
    probe = next(m for m in parts["ctl"].sent if isinstance(m, ClockProbe))
    _in(parts["control"], ClockReply(probe.probe_id + 1, probe.t1_ns, 0, 0), 11 * MS)
    _in(parts["control"], ClockReply(probe.probe_id, probe.t1_ns, 5 * MS, 5 * MS), 12 * MS)
    health.drain(12 * MS)
    assert parts["counters"]["clock_replies"] == 1 and parts["clock"].has_estimate


def test_announcements_bind_a_remote_accept_its_restart_and_reject_a_second() -> None:
    health, parts = _health()
    health.start(epoch=1, tag=1)
    _in(parts["control"], SessionStart("lh", ROLE_REMOTE, 100))
    _in(parts["control"], SessionStart("lh", ROLE_REMOTE, 100))  # refresh
    _in(parts["control"], SessionStart("lh", ROLE_REMOTE, 200))  # second, while 100 lives
    _in(parts["control"], SessionStart("other", ROLE_REMOTE, 300))
    health.drain(MS)
    assert parts["bound"] == [(False, MS)]
    assert parts["counters"]["remotes_rejected"] == 1
    assert parts["counters"]["foreign_dropped"] == 1
    _in(parts["control"], SessionStop("lh", ROLE_REMOTE, "bye", 100))
    _in(parts["control"], SessionStart("lh", ROLE_REMOTE, 200))
    health.drain(2 * MS)
    assert parts["bound"][-1] == (True, 2 * MS) and parts["counters"]["remote_restarts"] == 1


def test_heartbeat_carries_the_state_and_a_status_the_longest_period() -> None:
    health, parts = _health(heartbeat_interval_ms=100.0)
    health.start(epoch=1, tag=1)
    for tick in range(1, 101):
        now = tick * MS + (3 * MS if tick == 50 else 0)  # one late tick
        health.control(now, tick, None)
    status = parts["stat"].sent[-1]
    assert isinstance(status, Status) and status.text == "waiting"
    assert status.values["loop_period_max_ms"] == 4.0
