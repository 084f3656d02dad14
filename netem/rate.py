"""Bottleneck with a bounded drop-tail queue: a rate limit, or a Mahimahi trace.

Both are pure: ``enqueue(size_bytes, now_ns)`` returns the departure time in ns (when the
last byte leaves the bottleneck), or ``None`` when the queue is full (drop-tail). Calls must
come in non-decreasing ``now_ns``.
"""

from __future__ import annotations

import bisect
import collections
from collections.abc import Sequence
from pathlib import Path

from netem.config import MahimahiTraceConfig, RateConfig
from shared.errors import ProfileError
from shared.files import decode_utf8

MTU_BYTES = 1500


class RateLimiter:
    """Serialises packets at ``rate_bit_s``; the queue counts every packet not yet departed."""

    def __init__(self, cfg: RateConfig) -> None:
        self._cfg = cfg
        self._ns_per_byte = 8e9 / cfg.rate_bit_s
        self._free_at_ns = 0
        self._queue: collections.deque[tuple[int, int]] = collections.deque()  # (depart, bytes)
        self._queued_bytes = 0

    def _expire(self, now_ns: int) -> None:
        q = self._queue
        while q and q[0][0] <= now_ns:
            self._queued_bytes -= q.popleft()[1]

    def backlog(self, now_ns: int) -> int:
        """Packets in the queue at ``now_ns`` (including the one being serialised)."""
        self._expire(now_ns)
        return len(self._queue)

    def enqueue(self, size_bytes: int, now_ns: int, *, bounded: bool = True) -> int | None:
        self._expire(now_ns)
        cfg = self._cfg
        if bounded and (
            len(self._queue) >= cfg.queue_limit_packets
            or (
                cfg.queue_limit_bytes is not None
                and self._queued_bytes + size_bytes > cfg.queue_limit_bytes
            )
        ):
            return None
        start = max(now_ns, self._free_at_ns)
        depart = start + round((size_bytes + cfg.overhead_bytes) * self._ns_per_byte)
        self._free_at_ns = depart
        self._queue.append((depart, size_bytes))
        self._queued_bytes += size_bytes
        return depart


def read_mahimahi(path: Path) -> list[int]:
    """Parse a Mahimahi trace: one non-negative integer (ms) per line, non-decreasing."""
    try:
        text = decode_utf8(path.read_bytes(), "mahimahi trace", path, ProfileError)
    except OSError as err:
        raise ProfileError(f"mahimahi trace {str(path)!r}: cannot read: {err.strerror}") from None
    out: list[int] = []
    for lineno, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s:
            continue
        if not s.isdigit():
            raise ProfileError(
                f"mahimahi trace {str(path)!r} line {lineno}: {s!r} is not a whole number of ms"
            )
        out.append(int(s))
    check_mahimahi(out, str(path))
    return out


def check_mahimahi(opportunities_ms: Sequence[int], name: str = "<inline>") -> None:
    if not opportunities_ms:
        raise ProfileError(f"mahimahi trace {name!r} has no delivery opportunities")
    for i in range(1, len(opportunities_ms)):
        if opportunities_ms[i] < opportunities_ms[i - 1]:
            raise ProfileError(
                f"mahimahi trace {name!r}: timestamps decrease at entry {i + 1} "
                f"({opportunities_ms[i - 1]} then {opportunities_ms[i]})"
            )
    if opportunities_ms[0] < 0 or opportunities_ms[-1] <= 0:
        raise ProfileError(f"mahimahi trace {name!r}: the last timestamp (its period) must be > 0")


def load_mahimahi(cfg: MahimahiTraceConfig) -> list[int]:
    if cfg.opportunities_ms is not None:
        check_mahimahi(cfg.opportunities_ms)
        return list(cfg.opportunities_ms)
    assert cfg.path is not None  # guaranteed by MahimahiTraceConfig
    return read_mahimahi(cfg.path)


class MahimahiLink:
    """Trace-driven bottleneck: each opportunity serves up to 1500 bytes of the FIFO queue.

    A packet departs at the opportunity that serves its last byte. An opportunity that finds
    the queue empty is wasted. The trace starts at the first packet's ``now_ns`` and wraps
    with period = its last timestamp (Mahimahi's convention).
    """

    def __init__(self, opportunities_ms: Sequence[int], queue_limit_packets: int) -> None:
        check_mahimahi(opportunities_ms)
        self._ops_ns = [int(t) * 1_000_000 for t in opportunities_ms]
        self._period_ns = self._ops_ns[-1]
        self._limit = queue_limit_packets
        self._origin_ns: int | None = None
        self._k = 0  # global index of the opportunity currently serving
        self._credit = 0  # bytes left in opportunity k
        self._queue: collections.deque[int] = collections.deque()  # departure times

    def _time_of(self, k: int) -> int:
        wrap, i = divmod(k, len(self._ops_ns))
        assert self._origin_ns is not None
        return self._origin_ns + wrap * self._period_ns + self._ops_ns[i]

    def _first_at_or_after(self, t_ns: int) -> int:
        assert self._origin_ns is not None
        rel = t_ns - self._origin_ns
        wrap = rel // self._period_ns
        i = bisect.bisect_left(self._ops_ns, rel - wrap * self._period_ns)
        return wrap * len(self._ops_ns) + i  # i == len wraps naturally

    def backlog(self, now_ns: int) -> int:
        q = self._queue
        while q and q[0] <= now_ns:
            q.popleft()
        return len(q)

    def enqueue(self, size_bytes: int, now_ns: int, *, bounded: bool = True) -> int | None:
        if self._origin_ns is None:
            self._origin_ns = now_ns
            self._k = self._first_at_or_after(now_ns)
            self._credit = MTU_BYTES
        if bounded and self.backlog(now_ns) >= self._limit:
            return None
        if self._time_of(self._k) < now_ns:
            # the current opportunity passed: its unused bytes are wasted
            self._k = self._first_at_or_after(now_ns)
            self._credit = MTU_BYTES
        elif self._credit == 0:
            self._k += 1
            self._credit = MTU_BYTES
        remaining = max(1, size_bytes)
        while remaining > self._credit:
            remaining -= self._credit
            self._k += 1
            self._credit = MTU_BYTES
        self._credit -= remaining
        depart = self._time_of(self._k)
        self._queue.append(depart)
        return depart
