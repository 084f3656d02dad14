"""Bottlenecks: rate limit throughput and drop-tail queue, Mahimahi trace replay timing."""

from __future__ import annotations

from pathlib import Path

import pytest

from netem.config import RateConfig
from netem.rate import MahimahiLink, RateLimiter, read_mahimahi
from shared.errors import ProfileError

MS = 1_000_000


def test_rate_limit_throughput_under_overload() -> None:
    # offer 2× the 8 Mbit/s rate for 1 s: departures run at exactly the rate
    lim = RateLimiter(RateConfig(rate_bit_s=8e6, queue_limit_packets=100_000))
    departs = []
    for i in range(2000):  # 1000 B every 0.5 ms = 16 Mbit/s
        d = lim.enqueue(1000, i * MS // 2)
        assert d is not None
        departs.append(d)
    span_s = (departs[-1] - departs[0]) / 1e9
    throughput = 8 * 1000 * (len(departs) - 1) / span_s
    assert throughput == pytest.approx(8e6, rel=1e-6)


def test_rate_limit_drop_tail_keeps_throughput_and_bounds_delay() -> None:
    lim = RateLimiter(RateConfig(rate_bit_s=8e6, queue_limit_packets=10))
    sent = dropped = 0
    worst_ns = 0
    for i in range(10_000):  # 20 Mbit/s offered for 5 s
        now = i * MS // 2
        d = lim.enqueue(1250, now)
        if d is None:
            dropped += 1
        else:
            sent += 1
            worst_ns = max(worst_ns, d - now)
    # 8 Mbit/s of 1250 B = 800 pkt/s over 5 s = 4000 (+ the queue)
    assert sent == pytest.approx(4000, abs=12)
    assert dropped == 10_000 - sent
    # the queue bounds the delay: at most 10 packets × 1.25 ms
    assert worst_ns <= 10 * 1.25 * MS + 1


def test_rate_overhead_and_byte_limit() -> None:
    lim = RateLimiter(RateConfig(rate_bit_s=8e6, overhead_bytes=100, queue_limit_bytes=3000))
    assert lim.enqueue(900, 0) == 1 * MS  # (900 + 100) B at 1 B/µs
    assert lim.enqueue(900, 0) == 2 * MS
    assert lim.enqueue(900, 0) == 3 * MS
    assert lim.enqueue(900, 0) is None  # 3600 B > 3000 B
    assert lim.backlog(0) == 3
    assert lim.backlog(2 * MS) == 1


def test_mahimahi_replay_timing_and_waste() -> None:
    # opportunities at 0, 10, 20, 30 ms (period 30 ms: 0 and 30 coincide with the wrap)
    link = MahimahiLink([10, 20, 30], queue_limit_packets=100)
    t0 = 1000 * MS
    # first packet at t0: next opportunity is t0 + 10 ms
    assert link.enqueue(1500, t0) == t0 + 10 * MS
    # three at once: one per opportunity (20, 30, then 40 = 30 + 10 after the wrap)
    assert [link.enqueue(1500, t0 + MS) for _ in range(3)] == [
        t0 + 20 * MS,
        t0 + 30 * MS,
        t0 + 40 * MS,
    ]
    # idle until 101 ms: the opportunities in between are wasted; with the 30 ms wrap they
    # fall at 0, 10, 20 (mod 30), so the next one after 101 is 110
    assert link.enqueue(1500, t0 + 101 * MS) == t0 + 110 * MS


def test_mahimahi_small_packets_share_an_opportunity() -> None:
    link = MahimahiLink([5, 10], queue_limit_packets=100)
    got = [link.enqueue(500, 0) for _ in range(4)]
    assert got == [5 * MS, 5 * MS, 5 * MS, 10 * MS]
    # a 2000 B packet spans two opportunities
    assert link.enqueue(2000, 0) == 15 * MS  # 1000 B left at 10 ms, the rest at 15 (= 10 + 5)


def test_mahimahi_throughput_matches_trace() -> None:
    # one opportunity per ms = 12 Mbit/s; offered 24 Mbit/s for 2 s with a big queue
    link = MahimahiLink([1], queue_limit_packets=10_000)
    departs = [link.enqueue(1500, i * MS // 2) for i in range(4000)]
    assert all(d is not None for d in departs)
    last = departs[-1]
    assert last is not None
    assert last == pytest.approx(4000 * MS, abs=2 * MS)


def test_mahimahi_queue_drop_tail() -> None:
    link = MahimahiLink([10], queue_limit_packets=2)
    assert link.enqueue(1500, 0) is not None
    assert link.enqueue(1500, 0) is not None
    assert link.enqueue(1500, 0) is None


def test_read_mahimahi(tmp_path: Path) -> None:
    f = tmp_path / "t.up"
    f.write_text("1\n1\n5\n\n9\n")
    assert read_mahimahi(f) == [1, 1, 5, 9]
    for text, match in [
        ("1\nx\n", "line 2"),
        ("5\n3\n", "decrease"),
        ("", "no delivery"),
        ("0\n", "> 0"),
    ]:
        f.write_text(text)
        with pytest.raises(ProfileError, match=match):
            read_mahimahi(f)
    with pytest.raises(ProfileError, match="cannot read"):
        read_mahimahi(tmp_path / "missing")
