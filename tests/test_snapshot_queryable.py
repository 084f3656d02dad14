"""The remote's model_snapshot queryable (issue 12, finding 8 / Build item 5): a few queries
per second with a small burst are answered, more are counted and not answered; a payload that
is not a SnapshotRequest, or is larger than a small bound, is counted and not answered (the
finding: every query, even 10 MB of garbage, got the full scene). Also shared.ratelimit."""

from __future__ import annotations

import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from remote_daemon.config import RemoteConfig
from remote_daemon.core import RemoteCore
from shared.keys import Keys
from shared.ratelimit import TokenBucket, TokenBucketConfig
from shared.transport import MemoryNetwork
from shared.wire.messages import (
    ClockProbe,
    SceneSnapshot,
    SnapshotRequest,
    decode_message,
    encode_message,
)
from tests.remote_fakes import MS, network

SESSION = "sq"
S = 1_000_000_000
REQUEST = encode_message(SnapshotRequest(None))


def make(**cfg: object) -> tuple[MemoryNetwork, RemoteCore]:
    net = network(0.0)
    base: dict[str, object] = {"session": SESSION, "epoch": 1}
    base.update(cfg)
    return net, RemoteCore(RemoteConfig.model_validate(base), net.node("remote"))


def ask(net: MemoryNetwork, payload: bytes, at_ns: int) -> list[bytes]:
    """One query from another node at network time ``at_ns``; its replies (maybe none),
    gathered until ``at_ns`` + 1 ms (the query's timeout)."""
    net.deliver_due(at_ns)
    out: list[list[bytes]] = []
    net.node("asker").request(Keys(SESSION).model_snapshot, payload, out.append, timeout_s=1e-3)
    for t in (at_ns, at_ns, at_ns + MS):  # the query, its answer, else the timeout
        net.deliver_due(t)
    assert len(out) == 1  # answered or timed out: the callback always fires once
    return out[0]


def test_a_well_formed_request_gets_the_scene() -> None:
    net, core = make()
    replies = ask(net, REQUEST, 0)
    assert len(replies) == 1 and isinstance(decode_message(replies[0]), SceneSnapshot)
    ids = encode_message(SnapshotRequest((1, 2)))
    assert len(ask(net, ids, 2 * S)) == 1
    assert core.counters["snapshots_served"] == 2
    assert core.counters["snapshot_queries_malformed"] == 0
    core.close()


@pytest.mark.parametrize(
    "payload",
    [
        b"",
        b"\x00" * 3,
        random.Random(8).randbytes(200),
        encode_message(ClockProbe(1, 2)),  # valid message, wrong kind
        REQUEST + b"\x00" * 10_000,  # a valid request padded past the size bound
        b"\xff" * 10_000_000,  # the finding's 10 MB of garbage
    ],
    ids=["empty", "short", "random", "other-kind", "padded", "10MB"],
)
def test_malformed_or_oversized_queries_are_counted_and_not_answered(payload: bytes) -> None:
    net, core = make()
    assert core._serve_snapshot(payload) is None  # the handler itself declines
    assert ask(net, payload, 0) == []  # and over the transport: no reply at all
    c = core.counters
    assert c["snapshot_queries_malformed"] == 2 and c["malformed_dropped"] == 2
    assert c["snapshots_served"] == 0
    # garbage does not use up the rate limit: the operator's request is still answered
    assert len(ask(net, REQUEST, 2 * S)) == 1
    core.close()


def test_queries_beyond_the_rate_are_counted_and_not_answered() -> None:
    """The default limit (5 per second, burst 5): 50 queries in 100 ms get 5 answers; once
    the bucket refilled (2 s later) the burst is back."""
    net, core = make()
    answered = sum(bool(ask(net, REQUEST, 2 * k * MS)) for k in range(50))
    assert answered == 5
    assert core.counters["snapshots_rate_limited"] == 45
    assert core.counters["snapshots_served"] == 5
    answered = sum(bool(ask(net, REQUEST, 2 * S + k * MS)) for k in range(10))
    assert answered == 5
    core.close()


def test_sustained_flood_is_held_to_the_configured_rate() -> None:
    """1000 queries/s for 10 s are answered at ~rate_per_s (plus the initial burst); a client
    retrying every 500 ms (the operator's snapshot_retry_ms) alone is always answered."""
    net, core = make(snapshot_rate={"rate_per_s": 2.0, "burst": 3})
    for k in range(10_000):
        core._serve_snapshot(REQUEST)
        net.deliver_due(k * MS)
    assert core.counters["snapshots_served"] == pytest.approx(3 + 2 * 10, abs=1)
    quiet_net, quiet = make()
    assert all(ask(quiet_net, REQUEST, 3 * S + k * S // 2) for k in range(20))
    core.close()
    quiet.close()


# ------------------------------------------------------------------ shared.ratelimit


def test_token_bucket_burst_then_rate() -> None:
    b = TokenBucket(TokenBucketConfig(rate_per_s=10.0, burst=3))
    assert [b.allow(0) for _ in range(4)] == [True, True, True, False]
    assert not b.allow(50 * MS)  # half a token
    assert b.allow(100 * MS) and not b.allow(100 * MS)
    assert b.tokens(10 * S) == 3.0  # refills to the burst, no further


def test_token_bucket_clock_going_backwards_adds_nothing() -> None:
    b = TokenBucket(TokenBucketConfig(rate_per_s=1.0, burst=1))
    assert b.allow(10 * S) and not b.allow(10 * S)
    assert not b.allow(-(10**18))  # far in the past: no refill
    assert not b.allow(10 * S + S // 2)  # still measured from 10 s
    assert b.allow(11 * S)


@settings(max_examples=60, deadline=None)
@given(
    rate=st.floats(0.1, 1000.0),
    burst=st.integers(1, 20),
    times=st.lists(st.integers(-(2**62), 2**62), min_size=1, max_size=200),
)
def test_token_bucket_never_exceeds_burst_plus_rate_times_span(
    rate: float, burst: int, times: list[int]
) -> None:
    """Whatever the clock does, the events allowed up to any point are at most burst plus
    rate × (the furthest time reached − the first time)."""
    b = TokenBucket(TokenBucketConfig(rate_per_s=rate, burst=burst))
    allowed, reached = 0, times[0]
    for t in times:
        reached = max(reached, t)
        allowed += b.allow(t)
        assert allowed <= burst + rate * (reached - times[0]) / S + 1e-6
        assert 0.0 <= b.tokens(t) <= burst
