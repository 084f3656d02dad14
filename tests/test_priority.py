"""Tests of shared.priority: send order, chunking, replacement, token bucket, reassembly."""

from __future__ import annotations

import dataclasses
import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.errors import ConfigError, WireError
from shared.priority import (
    Assembled,
    Chunk,
    ChunkAssembler,
    Incomplete,
    ModelSendQueue,
    PutResult,
)

MS = 1_000_000
S = 1_000_000_000


def drain(q: ModelSendQueue, now_ns: int = 0) -> list[Chunk]:
    return q.pop_ready(now_ns)


def big_queue() -> ModelSendQueue:
    return ModelSendQueue(budget_bytes_per_s=1e12, burst_bytes=10**9, chunk_bytes=100)


def test_order_hint_then_contact_then_distance_then_size() -> None:
    q = big_queue()
    q.put(1, 1, b"x" * 50)  # far
    q.put(2, 1, b"x" * 50)  # near
    q.put(3, 1, b"x" * 50)  # touched, but far
    q.put(4, 1, b"x" * 10)  # distance unknown, small
    q.put(5, 1, b"x" * 60)  # same distance as 2, larger
    q.put(6, 1, b"x" * 90, priority_hint=-1)  # e.g. an object removal: before everything
    q.update_priorities({3}, {1: 2.0, 2: 0.1, 3: 5.0, 5: 0.1, 6: 9.0})
    assert [c.object_id for c in drain(q)] == [6, 3, 2, 5, 1, 4]
    assert len(q) == 0 and q.pending_bytes == 0


def test_contact_set_is_replaced_distances_merged() -> None:
    q = big_queue()
    q.update_priorities({1}, {1: 1.0, 2: 2.0})
    q.update_priorities({2}, {1: 3.0})
    q.put(1, 1, b"a")
    q.put(2, 1, b"b")
    q.put(3, 1, b"c")
    assert [c.object_id for c in drain(q)] == [2, 1, 3]


def test_large_payload_is_chunked_and_a_small_urgent_one_overtakes_it() -> None:
    chunk = 1000
    q = ModelSendQueue(budget_bytes_per_s=100_000, burst_bytes=chunk, chunk_bytes=chunk)
    mesh = bytes(random.Random(0).randbytes(50_000))
    assert q.put(7, 1, mesh) is PutResult.QUEUED
    q.update_priorities((), {7: 0.5, 8: 0.05})
    now = 0
    sent: list[Chunk] = drain(q, now)
    assert [(c.index, c.count, len(c.data)) for c in sent] == [(0, 50, chunk)]
    # one chunk per 10 ms of budget; an urgent update arrives mid-mesh
    for _ in range(5):
        now = q.next_ready_ns(now) or now
        sent += q.pop_ready(now)
    q.put(8, 3, b"impedance")
    urgent_at = now
    now = q.next_ready_ns(now) or now
    nxt = q.pop_ready(now)
    assert nxt[0].object_id == 8 and nxt[0].data == b"impedance"
    assert now - urgent_at <= 10 * MS  # waited at most for one chunk's worth of budget
    sent += nxt
    while (t := q.next_ready_ns(now)) is not None:
        now = t
        sent += q.pop_ready(now)
    assert b"".join(c.data for c in sent if c.object_id == 7) == mesh
    assert all(c.total_bytes == len(mesh) for c in sent if c.object_id == 7)


def test_newer_version_replaces_queued_older_even_half_sent() -> None:
    q = ModelSendQueue(budget_bytes_per_s=1000, burst_bytes=100, chunk_bytes=100)
    assert q.put(1, 1, b"a" * 300) is PutResult.QUEUED
    first = q.pop_ready(0)
    assert [(c.version, c.index) for c in first] == [(1, 0)]
    assert q.put(1, 2, b"b" * 150) is PutResult.REPLACED
    assert q.put(1, 2, b"c") is PutResult.STALE
    assert q.put(1, 1, b"d") is PutResult.STALE
    assert q.replaced == 1 and q.pending_bytes == 150
    rest: list[Chunk] = []
    now = 0
    while (t := q.next_ready_ns(now)) is not None:
        now = t
        rest += q.pop_ready(now)
    assert [(c.version, c.index, c.count) for c in rest] == [(2, 0, 2), (2, 1, 2)]
    # the receiver drops the half of v1 and reassembles v2
    a = ChunkAssembler()
    assert a.add(first[0], 0) is None
    assert a.add(rest[0], 1) is None
    done = a.add(rest[1], 2)
    assert done == Assembled(1, 2, b"b" * 150, 0)
    assert a.superseded == 1


def test_discard_and_empty_payload() -> None:
    q = big_queue()
    assert q.next_ready_ns(5) is None
    q.put(1, 1, b"")
    q.put(2, 1, b"zz")
    assert q.discard(2) and not q.discard(2)
    (c,) = drain(q)
    assert (c.object_id, c.count, c.total_bytes, c.data) == (1, 1, 0, b"")
    a = ChunkAssembler()
    assert a.add(c, 0) == Assembled(1, 1, b"", 0)


def test_token_bucket_rate_and_next_ready_time() -> None:
    q = ModelSendQueue(
        budget_bytes_per_s=10_000, burst_bytes=3000, chunk_bytes=1000, chunk_overhead_bytes=24
    )
    q.put(1, 1, b"m" * 10_000)
    assert q.next_ready_ns(0) == 0  # a full bucket: now
    burst = q.pop_ready(0)
    assert len(burst) == 2  # 3000 tokens buy two 1024-byte chunks
    assert q.sent_bytes == 2048
    # 952 tokens left; 72 more needed at 10 kB/s: 7.2 ms
    assert q.next_ready_ns(0) == 7_200_000
    assert q.pop_ready(7_199_999) == []
    assert len(q.pop_ready(7_200_000)) == 1
    # a clock that goes backwards refills nothing and breaks nothing
    assert q.pop_ready(1_000) == []
    # over a long quiet spell tokens cap at the burst
    assert len(q.pop_ready(100 * S)) == 2


@settings(max_examples=60, deadline=None)
@given(
    sizes=st.lists(st.integers(0, 5000), min_size=1, max_size=12),
    rate=st.floats(1e3, 1e6),
    chunk=st.integers(1, 2000),
    extra_burst=st.integers(0, 5000),
    step_ns=st.integers(1, 50 * MS),
)
def test_property_budget_never_exceeded_and_everything_delivered(
    sizes: list[int], rate: float, chunk: int, extra_burst: int, step_ns: int
) -> None:
    burst = chunk + extra_burst
    q = ModelSendQueue(budget_bytes_per_s=rate, burst_bytes=burst, chunk_bytes=chunk)
    rng = random.Random(len(sizes))
    payloads = {i: rng.randbytes(n) for i, n in enumerate(sizes)}
    for i, p in payloads.items():
        q.put(i, 1, p)
    now = 0
    sent: list[tuple[int, Chunk]] = []
    while len(q):
        for c in q.pop_ready(now):
            sent.append((now, c))
        nxt = q.next_ready_ns(now)
        if nxt is None:
            break
        assert nxt > now  # pop_ready took all the budget allowed
        now = nxt + rng.choice((0, step_ns))  # the caller's timer may fire late
    # token bucket: bytes handed out in [0, t] never exceed burst + rate·t
    total = 0
    for t, c in sent:
        total += len(c.data)
        assert total <= burst + rate * t / S + 1e-6
    a = ChunkAssembler()
    got = {}
    for _, c in sent:
        r = a.add(c, 0)
        if r is not None:
            got[r.object_id] = r.payload
    assert got == payloads


@settings(max_examples=100, deadline=None)
@given(payload=st.binary(max_size=3000), chunk=st.integers(1, 700), seed=st.integers(0, 10**6))
def test_property_reassembly_in_any_order_with_duplicates(
    payload: bytes, chunk: int, seed: int
) -> None:
    q = ModelSendQueue(budget_bytes_per_s=1e9, burst_bytes=10**7, chunk_bytes=chunk)
    q.put(9, 4, payload)
    chunks = q.pop_ready(0)
    assert len(chunks) == max(1, -(-len(payload) // chunk))
    rng = random.Random(seed)
    shuffled = chunks + rng.sample(chunks, k=min(3, len(chunks)))
    rng.shuffle(shuffled)
    a = ChunkAssembler()
    results = [a.add(c, 0) for c in shuffled]
    done = [r for r in results if r is not None]
    assert done == [Assembled(9, 4, payload, 0)]
    assert a.last_version(9) == 4


def test_assembler_reports_gaps_stale_and_timeouts() -> None:
    a = ChunkAssembler(timeout_ns=100)
    assert a.add(Chunk(1, 1, 0, 1, 1, b"a"), 0) == Assembled(1, 1, b"a", 0)
    # v2, v3 were replaced at the sender: v4 arrives, 2 versions skipped -> fetch a snapshot
    assert a.add(Chunk(1, 4, 0, 1, 1, b"d"), 5) == Assembled(1, 4, b"d", 2)
    assert a.add(Chunk(1, 3, 0, 1, 1, b"c"), 6) is None  # older than completed
    assert a.stale_chunks == 1
    # a partial v6, then an old v5 chunk: ignored as stale
    assert a.add(Chunk(1, 6, 0, 2, 2, b"f"), 10) is None
    assert a.add(Chunk(1, 5, 0, 1, 1, b"e"), 11) is None
    assert a.stale_chunks == 2
    assert a.next_expiry_ns() == 111
    assert a.expire(110) == []
    assert a.expire(111) == [Incomplete(1, 6, 1, 2)]
    assert a.expire(10**6) == [] and a.next_expiry_ns() is None
    assert a.last_version(1) == 4 and a.last_version(2) is None


@pytest.mark.parametrize(
    "chunk",
    [
        Chunk(1, 1, 2, 2, 10, b"x"),  # index out of range
        Chunk(1, 1, -1, 2, 10, b"x"),
        Chunk(1, 1, 0, 1, 1, b"xx"),  # more data than the total
        Chunk(1, 1, 0, 1, 3, b"xx"),  # complete but short
    ],
)
def test_assembler_rejects_inconsistent_chunks(chunk: Chunk) -> None:
    with pytest.raises(WireError, match="object 1"):
        ChunkAssembler().add(chunk, 0)


def test_assembler_rejects_siblings_that_disagree_and_forgets_them() -> None:
    a = ChunkAssembler()
    a.add(Chunk(1, 1, 0, 3, 30, b"x" * 10), 0)
    with pytest.raises(WireError, match="differs from 3/30"):
        a.add(Chunk(1, 1, 1, 2, 30, b"x" * 10), 0)
    assert a.expire(10**12) == []  # the partial was dropped with the error


def test_chunk_is_a_plain_frozen_dataclass() -> None:
    c = Chunk(1, 2, 0, 1, 3, b"abc")
    assert dataclasses.astuple(c) == (1, 2, 0, 1, 3, b"abc")
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.index = 1  # type: ignore[misc]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"budget_bytes_per_s": 0.0}, "got 0.0"),
        ({"budget_bytes_per_s": float("nan")}, "got nan"),
        ({"chunk_bytes": 0}, "chunk_bytes must be >= 1, got 0"),
        ({"burst_bytes": 999}, "got 999"),
        ({"chunk_overhead_bytes": -1}, "got -1"),
    ],
)
def test_queue_rejects_bad_parameters(kwargs: dict[str, float], message: str) -> None:
    args: dict[str, float] = {"budget_bytes_per_s": 1e6, "burst_bytes": 1000, "chunk_bytes": 1000}
    args.update(kwargs)
    with pytest.raises(ConfigError, match=message):
        ModelSendQueue(**args)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="got 0"):
        ChunkAssembler(timeout_ns=0)
