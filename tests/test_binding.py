"""One operator per session (issue 12, finding 1 and build item 2): the remote follows the
operator that announced itself first; a second operator, unannounced samples and stops from
anyone else change nothing; a hand-over is an explicit SessionStop."""

from __future__ import annotations

import numpy as np
import pytest

from remote_daemon.config import RemoteConfig
from remote_daemon.core import HOLD_UNBOUND, RemoteCore
from shared.binding import Announce, PeerBinding
from shared.keys import Keys, instance_tag, session_tag
from shared.transport import DataClass, FifoInbox
from shared.wire.kinematic import OperatorSample, encode_operator
from shared.wire.messages import ROLE_OPERATOR, SessionStop, Status, decode_message, encode_message
from tests.remote_fakes import MS, announce, network

SESSION = "bind"
S = 1_000_000_000


def test_binding_rules() -> None:
    b = PeerBinding(SESSION, timeout_ns=3 * S)
    assert not b.bound and not b.accepts(instance_tag(SESSION, 1))
    assert b.announce(1, 0) is Announce.BOUND
    assert b.accepts(instance_tag(SESSION, 1)) and not b.accepts(instance_tag(SESSION, 2))
    assert not b.accepts(session_tag(SESSION))  # the plain session tag is nobody's
    assert b.announce(1, S) is Announce.REFRESHED
    assert b.announce(2, S) is Announce.REJECTED and b.rejected == 1
    b.seen(3 * S)
    assert b.announce(2, 5 * S) is Announce.REJECTED  # seen 2 s ago: alive
    assert b.announce(2, 6 * S) is Announce.TAKEOVER and b.epoch == 2 and b.takeovers == 1
    assert not b.leave(1)  # the old one's stop no longer counts
    assert b.leave(2) and not b.bound
    assert b.announce(3, 6 * S) is Announce.BOUND


class Op:
    """A scripted operator instance on its own node: announce, send, leave."""

    def __init__(self, net: object, name: str, epoch: int) -> None:
        node = net.node(name)  # type: ignore[attr-defined]
        self.node, self.epoch, self.seq = node, epoch, 0
        self.kin = node.publisher(Keys(SESSION).operator_kinematics, DataClass.KINEMATIC)
        self.ctl = node.publisher(Keys(SESSION).operator_control, DataClass.CONTROL)
        self.tag = instance_tag(SESSION, epoch)

    def announce(self) -> None:
        announce(self.node, SESSION, self.epoch)

    def send(self, t: int, pos: tuple[float, float, float], tag: int | None = None) -> None:
        s = OperatorSample(
            self.tag if tag is None else tag,
            self.seq,
            t,
            pos,
            (0.0, 0.0, 0.0, 1.0),
            (0.0, 0.0, 0.0),
            (0.0, 0.0, 0.0),
            engaged=True,
        )
        self.kin.put(encode_operator(s))
        self.seq += 1

    def leave(self, epoch: int | None = None) -> None:
        stop = SessionStop(
            SESSION, ROLE_OPERATOR, "handover", self.epoch if epoch is None else epoch
        )
        self.ctl.put(encode_message(stop))


def make(**cfg: object) -> tuple[object, RemoteCore, FifoInbox]:
    net = network(0.0)
    base: dict[str, object] = {
        "session": SESSION,
        "epoch": 7,
        "jitter": {"mode": "fixed", "fixed_delay_ms": 2.0},
        "status_interval_ms": 10.0,
    }
    base.update(cfg)
    core = RemoteCore(RemoteConfig.model_validate(base), net.node("remote"))
    status = FifoInbox()
    net.node("viewer").subscribe(Keys(SESSION).remote_status, status)  # type: ignore[attr-defined]
    return net, core, status


def run(net: object, core: RemoteCore, t0_ms: int, n_ms: int, each) -> np.ndarray:  # type: ignore[no-untyped-def]
    path = []
    for k in range(t0_ms, t0_ms + n_ms):
        t = k * MS
        each(k, t)
        net.deliver_due(t)  # type: ignore[attr-defined]
        core.tick(t)
        path.append(core.robot.state().tool_position_m)
    return np.asarray(path)


HOME = (0.40, 0.0, 0.25)
AWAY = (0.40, 0.15, 0.25)


def test_a_second_operator_is_rejected_and_moves_the_robot_0_mm() -> None:
    net, core, status = make()
    a, b = Op(net, "a", 1), Op(net, "b", 2)
    a.announce()
    run(net, core, 0, 600, lambda k, t: a.send(t, HOME))
    start = np.array(core.robot.state().tool_position_m)

    def both(k: int, t: int) -> None:
        if k % 100 == 0:
            b.announce()
        a.send(t, HOME)
        b.send(t, AWAY)  # the second operator's stream, at the same rate
        b.send(t, AWAY, tag=session_tag(SESSION))  # and an unannounced one

    path = run(net, core, 600, 1500, both)
    assert float(np.max(np.linalg.norm(path - start, axis=1))) < 1e-3
    c = core.counters
    assert c["operators_rejected"] == 15 and c["operators_bound"] == 1
    assert c["foreign_dropped"] >= 2 * 1500 - 5
    sts = [decode_message(r.payload) for r in status.drain()]
    last = sts[-1]
    assert isinstance(last, Status)
    assert last.codes["operators_rejected"] == 15
    assert int(last.values["bound_instance_tag"]) == a.tag != b.tag
    core.close()


def test_samples_before_any_operator_announced_itself_move_nothing() -> None:
    """Issue finding 1: a third peer's own 1 kHz stream took the robot 0.5 m to its target."""
    net, core, _ = make()
    spoof = Op(net, "spoof", 9)
    start = np.array(core.robot.state().tool_position_m)

    def both(k: int, t: int) -> None:
        spoof.send(t, AWAY)  # its own tag, never announced
        spoof.send(t, AWAY, tag=session_tag(SESSION))  # the tag every sample carried before

    path = run(net, core, 0, 2000, both)
    assert float(np.max(np.linalg.norm(path - start, axis=1))) < 1e-6
    assert core.counters["unbound_dropped"] == 4000 and core.counters["operator_samples"] == 0
    core.close()


def test_a_stop_from_anyone_else_changes_nothing_and_a_handover_is_explicit() -> None:
    net, core, _ = make()
    a, b = Op(net, "a", 1), Op(net, "b", 2)
    a.announce()
    run(net, core, 0, 500, lambda k, t: a.send(t, HOME))
    # b forges a stop with its own epoch, then with a guess: a stays bound
    b.leave()
    b.leave(epoch=12345)
    run(net, core, 500, 50, lambda k, t: a.send(t, HOME))
    assert core.binding.epoch == 1 and not core.holding
    # a hands over: the robot holds; b's samples before it announces move nothing
    a.leave()
    held = np.array(core.robot.state().tool_position_m)
    path = run(net, core, 550, 300, lambda k, t: b.send(t, AWAY))
    assert core.holding and HOLD_UNBOUND in core.stats()["watchdog"]["hold_reasons"]
    assert float(np.max(np.linalg.norm(path - held, axis=1))) < 1e-6
    # b announces: bound, the robot follows b from where it held, within the rate limit
    b.announce()
    core.max_command_step_m = 0.0
    path = run(net, core, 850, 1500, lambda k, t: b.send(t, AWAY))
    assert core.binding.epoch == 2 and not core.holding
    dt_s = core.robot.control_period_ns / 1e9
    assert core.max_command_step_m <= core.config.max_speed_m_s * dt_s + 1e-9
    assert np.linalg.norm(path[-1] - np.array(AWAY)) < 2e-3
    core.close()


@pytest.mark.parametrize("silent_ms, taken_over", [(1000, False), (3500, True)])
def test_a_silent_operator_is_replaced_only_after_the_takeover_time(
    silent_ms: int, taken_over: bool
) -> None:
    net, core, _ = make(operator_takeover_ms=3000.0)
    a, b = Op(net, "a", 1), Op(net, "b", 2)
    a.announce()
    run(net, core, 0, 300, lambda k, t: a.send(t, HOME))
    run(net, core, 300, silent_ms, lambda k, t: None)  # a crashed: the watchdog holds
    assert core.holding

    def b_drives(k: int, t: int) -> None:
        if k % 1000 == 300 + silent_ms % 1000:
            b.announce()
        b.send(t, AWAY)

    run(net, core, 300 + silent_ms, 1200, b_drives)
    assert (core.binding.epoch == 2) is taken_over
    assert (core.counters["operators_rejected"] > 0) is not taken_over
    moved = np.linalg.norm(np.array(core.robot.state().tool_position_m) - np.array(HOME))
    assert bool(moved > 0.05) is taken_over
    core.close()


# -- the operator's side: one remote per session (issue 12, finding 4) -------------------


def test_a_forged_remote_moves_nothing_in_the_twin_and_restarts_nothing() -> None:
    """Issue finding 4: fake SessionStart messages caused 49 "remote restarts" in 10 s and
    spoofed remote samples moved the twin board 0.30 m. A second remote's announcements and
    samples (the board 0.30 m away) are rejected while the real remote is alive."""
    from operator_daemon.config import OperatorConfig
    from operator_daemon.core import OperatorCore
    from shared.config import validate
    from shared.transport import MemoryNetwork
    from tests.fake_remote import FakeRemote
    from tests.twin_fakes import board

    net = MemoryNetwork()
    real = FakeRemote(net.node("remote"), SESSION, [board(version=3)])
    forged = FakeRemote(net.node("forger"), SESSION, [board(version=3)])
    forged.move(1, (0.35, 0.30, 0.05))
    cfg = validate(
        OperatorConfig, {"session": SESSION, "jitter": {"mode": "fixed", "fixed_delay_ms": 2.0}}
    )
    core = OperatorCore(cfg, net.node("operator"))
    try:
        real.start(epoch=1)
        for k in range(3000):
            t = k * MS
            if k >= 1000 and k % 200 == 0:
                forged.start(epoch=1000 + k)  # a new "restart" five times a second
            net.deliver_due(t)
            real.tick(t)
            if k >= 1000:
                forged.tick(t)  # its samples, at 1 kHz, with its own tag (a peer that
                # copies the real remote's tag is what TLS + access control stop)
            core.tick(t)
        c = core.counters
        assert c["remote_restarts"] == 0 and c["remotes_rejected"] == 10
        assert c["foreign_dropped"] >= 1900
        y = core.twin.objects[1].position_m[1]
        assert abs(y) < 1e-3, y  # the twin board stayed where the real remote sees it
    finally:
        core.close()


def test_admit_decodes_then_keeps_the_bound_peers_samples_only() -> None:
    """Each drain's first steps: malformed → counted and dropped; before any peer announced
    → unbound; another instance's tag → foreign; the bound peer's → the decoded sample."""
    from collections import Counter

    from shared.wire.kinematic import OperatorSample, decode_operator, encode_operator

    b = PeerBinding("s", timeout_ns=10**9)
    c: Counter[str] = Counter()

    def sample(epoch: int) -> bytes:
        s = OperatorSample(
            instance_tag("s", epoch), 1, 5, (0.1, 0.0, 0.2), (0.0, 0.0, 0.0, 1.0),
            (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), engaged=True,
        )  # fmt: skip
        return encode_operator(s)

    assert b.admit(b"\x00garbage", decode_operator, c) is None
    assert b.admit(sample(7), decode_operator, c) is None  # nobody announced yet
    b.announce(7, 0)
    assert b.admit(sample(8), decode_operator, c) is None  # another instance's tag
    got = b.admit(sample(7), decode_operator, c)
    assert got is not None and got.seq == 1 and got.ee_position_m == pytest.approx((0.1, 0.0, 0.2))
    assert c == {"malformed_dropped": 1, "unbound_dropped": 1, "foreign_dropped": 1}
