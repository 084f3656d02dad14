"""The in-memory transport and the hand-off inboxes (unit layer; Zenoh is tested separately)."""

from __future__ import annotations

import random

import pytest

from shared.errors import TransportError
from shared.transport import DataClass, FifoInbox, MemoryNetwork, Received, RingInbox, key_matches


class LossyDelay:
    """A seeded fake link direction: fixed delay, Bernoulli loss, optional duplication."""

    def __init__(self, delay_ns: int, loss: float = 0.0, dup: float = 0.0, seed: int = 0) -> None:
        self.delay_ns, self.loss, self.dup = delay_ns, loss, dup
        self.rng = random.Random(seed)

    def submit(self, size_bytes: int, now_ns: int) -> list[int]:
        if self.rng.random() < self.loss:
            return []
        times = [now_ns + self.delay_ns]
        if self.rng.random() < self.dup:
            times.append(now_ns + 2 * self.delay_ns)
        return times


@pytest.mark.parametrize(
    ("expr", "key", "ok"),
    [
        ("a/b", "a/b", True),
        ("a/*", "a/b", True),
        ("a/*", "a/b/c", False),
        ("a/**", "a", True),
        ("a/**", "a/b/c", True),
        ("a/**/c", "a/c", True),
        ("a/**/c", "a/x/y/c", True),
        ("a/b", "a/c", False),
        ("teleop/s1/**", "teleop/s2/kin/operator", False),
    ],
)
def test_key_matches(expr: str, key: str, ok: bool) -> None:
    assert key_matches(expr, key) is ok


def test_publish_is_delivered_after_link_delay_in_simulated_time() -> None:
    net = MemoryNetwork()
    a, b = net.node("a"), net.node("b")
    net.set_link("a", "b", LossyDelay(5_000_000))
    inbox = FifoInbox()
    b.subscribe("k/**", inbox)
    a.publisher("k/x", DataClass.KINEMATIC).put(b"hello")
    net.deliver_due(4_999_999)
    assert inbox.drain() == []
    net.deliver_due(5_000_000)
    assert inbox.drain() == [Received("k/x", b"hello", 5_000_000)]


def test_sender_does_not_hear_itself_and_non_matching_keys_are_not_delivered() -> None:
    net = MemoryNetwork()
    a, b = net.node("a"), net.node("b")
    mine, theirs = FifoInbox(), FifoInbox()
    a.subscribe("k/**", mine)
    b.subscribe("other/**", theirs)
    a.publisher("k/x", DataClass.CONTROL).put(b"1")
    net.deliver_due(1)
    assert mine.drain() == [] and theirs.drain() == []


def test_best_effort_is_lost_but_reliable_is_retransmitted_in_order() -> None:
    net = MemoryNetwork(retransmit_ns=10_000_000)
    a, b = net.node("a"), net.node("b")
    net.set_link("a", "b", LossyDelay(1_000_000, loss=0.5, seed=3))
    kin, model = FifoInbox(), FifoInbox()
    b.subscribe("kin", kin)
    b.subscribe("model", model)
    kp, mp = a.publisher("kin", DataClass.KINEMATIC), a.publisher("model", DataClass.MODEL)
    for i in range(200):
        kp.put(bytes([i]))
        mp.put(bytes([i]))
    net.deliver_due(10**12)
    got_kin = [r.payload[0] for r in kin.drain()]
    got_model = [r.payload[0] for r in model.drain()]
    assert 60 < len(got_kin) < 140  # about half lost
    assert got_model == list(range(200))  # none lost, in order
    assert net.dropped > 0


def test_duplicates_are_delivered_twice_for_best_effort_only() -> None:
    net = MemoryNetwork()
    a, b = net.node("a"), net.node("b")
    net.set_link("a", "b", LossyDelay(1_000, dup=1.0))
    kin, ctl = FifoInbox(), FifoInbox()
    b.subscribe("kin", kin)
    b.subscribe("ctl", ctl)
    a.publisher("kin", DataClass.KINEMATIC).put(b"x")
    a.publisher("ctl", DataClass.CONTROL).put(b"y")
    net.deliver_due(10_000)
    assert len(kin.drain()) == 2
    assert len(ctl.drain()) == 1


def test_partition_cuts_both_directions_until_restored() -> None:
    net = MemoryNetwork()
    a, b = net.node("a"), net.node("b")
    inbox = FifoInbox()
    b.subscribe("k", inbox)
    pub = a.publisher("k", DataClass.KINEMATIC)
    net.partition("a", "b")
    pub.put(b"lost")
    net.deliver_due(1)
    assert inbox.drain() == []
    net.partition("a", "b", cut=False)
    pub.put(b"ok")
    net.deliver_due(2)
    assert [r.payload for r in inbox.drain()] == [b"ok"]


def test_request_reaches_queryable_and_replies_travel_back_with_delay() -> None:
    net = MemoryNetwork()
    op, remote = net.node("op"), net.node("remote")
    net.set_link("op", "remote", LossyDelay(3_000_000))
    net.set_link("remote", "op", LossyDelay(4_000_000))
    remote.queryable("snap", lambda req: b"reply:" + req)
    results: list[list[bytes]] = []
    op.request("snap", b"q", results.append, timeout_s=1.0)
    net.deliver_due(6_999_999)
    assert results == []
    net.deliver_due(7_000_000)
    assert results == [[b"reply:q"]]
    net.deliver_due(2_000_000_000)
    assert len(results) == 1  # completes exactly once


def test_request_without_queryable_completes_empty() -> None:
    net = MemoryNetwork()
    op = net.node("op")
    net.node("remote")
    results: list[list[bytes]] = []
    op.request("snap", b"q", results.append)
    net.deliver_due(0)
    assert results == [[]]


def test_request_times_out_when_reply_is_too_late() -> None:
    net = MemoryNetwork()
    op, remote = net.node("op"), net.node("remote")
    net.set_link("remote", "op", LossyDelay(2_000_000_000))
    remote.queryable("snap", lambda req: b"late")
    results: list[list[bytes]] = []
    op.request("snap", b"", results.append, timeout_s=0.5)
    net.deliver_due(600_000_000)
    assert results == [[]]


def test_undeclare_and_close() -> None:
    net = MemoryNetwork()
    a, b = net.node("a"), net.node("b")
    inbox = FifoInbox()
    sub = b.subscribe("k", inbox)
    pub = a.publisher("k", DataClass.KINEMATIC)
    sub.undeclare()
    pub.put(b"x")
    net.deliver_due(1)
    assert inbox.drain() == []
    a.close()
    with pytest.raises(TransportError):
        pub.put(b"y")
    with pytest.raises(TransportError):
        b.publisher("k/*", DataClass.MODEL)


def test_ring_inbox_keeps_newest_and_counts_overwrites() -> None:
    ring = RingInbox(maxlen=3)
    for i in range(5):
        ring(Received("k", bytes([i]), i))
    assert [r.payload[0] for r in ring.drain()] == [2, 3, 4]
    assert ring.overwritten == 2 and ring.received == 5
    assert ring.drain() == []
    with pytest.raises(ValueError, match="got 0"):
        RingInbox(0)


def test_fifo_inbox_wakes_consumer() -> None:
    calls = []
    inbox = FifoInbox(wakeup=lambda: calls.append(1))
    inbox(Received("k", b"a", 1))
    inbox(Received("k", b"b", 2))
    assert len(inbox) == 2 and len(calls) == 2
    assert [r.payload for r in inbox.drain()] == [b"a", b"b"]
