"""Clock offset, one-way delay and round-trip time estimation (spec 06). Pure: time is an argument.

Conventions (all integers in nanoseconds unless the name says otherwise):

- *local* is this daemon's monotonic clock, *remote* the peer's.
- ``offset_ns`` is ``remote_clock − local_clock``: ``remote = local + offset``.
- A clock probe has four timestamps: ``t1`` sent (local), ``t2`` received (remote),
  ``t3`` replied (remote), ``t4`` reply received (local).

Public interface::

    ntp_sample(t1_ns, t2_ns, t3_ns, t4_ns) -> (offset_ns, delay_ns)
    ClockFilter(size=8)
        .add(t1_ns, t2_ns, t3_ns, t4_ns) -> bool           # False: rejected (negative delay)
        .offset_ns / .delay_ns / .has_estimate
        .to_local(remote_ns) / .to_remote(local_ns)
        .incoming_delay_ns(remote_send_ns, local_arrival_ns)  # peer → us
        .outgoing_delay_ns(local_send_ns, remote_arrival_ns)  # us → peer
    RttEstimator(window=256)
        .update(rtt_ns); .srtt_ns / .rttvar_ns / .min_ns / .last_ns / .count
        .rto_ns(granularity_ns=1_000_000, min_rto_ns=0); .percentile_ns(q)
    EchoRtt(capacity=1024, estimator=None)
        .on_sent(seq, send_ns); .on_echo(seq, hold_us, arrival_ns) -> rtt_ns | None

One-way delays in the two directions differ on cellular links (uplink waits for a grant), so
they are measured separately with the offset of the best probe rather than taken as RTT/2.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

SEQ_MODULUS = 1 << 32
"""Sequence numbers are u32 on the wire."""


def ntp_sample(t1_ns: int, t2_ns: int, t3_ns: int, t4_ns: int) -> tuple[int, int]:
    """Offset θ = ½[(T2−T1)+(T3−T4)] and round trip δ = (T4−T1)−(T3−T2) of one probe.

    θ is ``remote − local`` (rounded towards −∞ to the nanosecond). δ excludes the peer's
    hold time ``T3 − T2``; it is negative only for corrupt timestamps.
    """
    offset_ns = ((t2_ns - t1_ns) + (t3_ns - t4_ns)) // 2
    delay_ns = (t4_ns - t1_ns) - (t3_ns - t2_ns)
    return offset_ns, delay_ns


@dataclass(frozen=True, slots=True)
class ClockSample:
    """One probe's result; ``local_ns`` is T4, when it was taken."""

    offset_ns: int
    delay_ns: int
    local_ns: int


class ClockFilter:
    """NTP clock filter: keep the last ``size`` probes, trust the one with the smallest delay.

    The probe with the least round trip had the least queueing, so its midpoint assumption
    (equal delay both ways) is the least wrong; its error is bounded by ``delay_ns / 2``.
    """

    def __init__(self, size: int = 8) -> None:
        if size < 1:
            raise ValueError(f"clock filter size must be >= 1, got {size}")
        self._samples: deque[ClockSample] = deque(maxlen=size)
        self._best: ClockSample | None = None

    def add(self, t1_ns: int, t2_ns: int, t3_ns: int, t4_ns: int) -> bool:
        """Add one probe. Returns False (and ignores it) if its delay is negative or the
        reply came back before it was sent (corrupt or mismatched timestamps)."""
        offset_ns, delay_ns = ntp_sample(t1_ns, t2_ns, t3_ns, t4_ns)
        if delay_ns < 0 or t4_ns < t1_ns or t3_ns < t2_ns:
            return False
        self._samples.append(ClockSample(offset_ns, delay_ns, t4_ns))
        # The newest wins ties: it reflects the current drift.
        self._best = min(reversed(self._samples), key=lambda s: s.delay_ns)
        return True

    @property
    def has_estimate(self) -> bool:
        return self._best is not None

    @property
    def best(self) -> ClockSample | None:
        """The trusted probe, or None before the first one."""
        return self._best

    @property
    def offset_ns(self) -> int:
        """Estimated ``remote − local``; 0 before the first probe (check ``has_estimate``)."""
        return self._best.offset_ns if self._best is not None else 0

    @property
    def delay_ns(self) -> int:
        """Round trip of the trusted probe; 0 before the first probe."""
        return self._best.delay_ns if self._best is not None else 0

    @property
    def error_bound_ns(self) -> int:
        """Worst-case error of ``offset_ns``: half the trusted probe's round trip."""
        return self.delay_ns // 2

    def to_local(self, remote_ns: int) -> int:
        """A remote-clock time expressed on the local clock."""
        return remote_ns - self.offset_ns

    def to_remote(self, local_ns: int) -> int:
        """A local-clock time expressed on the remote clock."""
        return local_ns + self.offset_ns

    def incoming_delay_ns(self, remote_send_ns: int, local_arrival_ns: int) -> int:
        """One-way delay peer → us of a sample stamped ``remote_send_ns`` by the peer and
        received at ``local_arrival_ns``."""
        return local_arrival_ns - self.to_local(remote_send_ns)

    def outgoing_delay_ns(self, local_send_ns: int, remote_arrival_ns: int) -> int:
        """One-way delay us → peer of a sample we sent at ``local_send_ns`` that the peer
        reports having received at ``remote_arrival_ns`` (its clock)."""
        return self.to_local(remote_arrival_ns) - local_send_ns


class RttEstimator:
    """RFC 6298 smoothed round trip: first sample SRTT = R, RTTVAR = R/2; then
    RTTVAR ← ¾·RTTVAR + ¼·|SRTT − R| and SRTT ← ⅞·SRTT + ⅛·R (RTTVAR first, as the RFC says).

    Also keeps the minimum, the last value and a window of recent samples for percentiles.
    """

    ALPHA = 1 / 8
    BETA = 1 / 4

    def __init__(self, window: int = 256) -> None:
        if window < 1:
            raise ValueError(f"RTT window must be >= 1, got {window}")
        self._srtt: float | None = None
        self._rttvar = 0.0
        self._min: int | None = None
        self._last: int | None = None
        self._count = 0
        self._window: deque[int] = deque(maxlen=window)

    def update(self, rtt_ns: int) -> None:
        """Feed one round-trip measurement. Negative values are not measurements: ValueError."""
        if rtt_ns < 0:
            raise ValueError(f"round-trip time must be >= 0 ns, got {rtt_ns}")
        if self._srtt is None:
            self._srtt = float(rtt_ns)
            self._rttvar = rtt_ns / 2
        else:
            self._rttvar = (1 - self.BETA) * self._rttvar + self.BETA * abs(self._srtt - rtt_ns)
            self._srtt = (1 - self.ALPHA) * self._srtt + self.ALPHA * rtt_ns
        self._min = rtt_ns if self._min is None else min(self._min, rtt_ns)
        self._last = rtt_ns
        self._count += 1
        self._window.append(rtt_ns)

    @property
    def has_estimate(self) -> bool:
        return self._srtt is not None

    @property
    def count(self) -> int:
        return self._count

    @property
    def srtt_ns(self) -> float:
        """Smoothed RTT; 0.0 before the first sample."""
        return self._srtt if self._srtt is not None else 0.0

    @property
    def rttvar_ns(self) -> float:
        return self._rttvar

    @property
    def min_ns(self) -> int | None:
        return self._min

    @property
    def last_ns(self) -> int | None:
        return self._last

    def rto_ns(self, granularity_ns: int = 1_000_000, min_rto_ns: int = 0) -> float:
        """RFC 6298 timeout SRTT + max(G, 4·RTTVAR), at least ``min_rto_ns``; a deadline
        for "this reply is not coming", e.g. for clock probes and snapshot fetches."""
        return max(float(min_rto_ns), self.srtt_ns + max(granularity_ns, 4 * self._rttvar))

    def percentile_ns(self, q: float) -> float | None:
        """Linear-interpolated percentile (``q`` in [0, 100]) of the recent window."""
        if not 0 <= q <= 100:
            raise ValueError(f"percentile must be in [0, 100], got {q}")
        if not self._window:
            return None
        ordered = sorted(self._window)
        pos = (len(ordered) - 1) * q / 100
        lo = math.floor(pos)
        hi = min(lo + 1, len(ordered) - 1)
        return ordered[lo] + (ordered[hi] - ordered[lo]) * (pos - lo)


class EchoRtt:
    """Round trip from echoed sequence numbers of our own kinematic samples.

    We remember ``seq → send_ns`` for the last ``capacity`` samples we sent. The peer echoes
    the last of our sequence numbers it received and its hold time (µs between receiving it and
    sending the echo). RTT = arrival − send − hold. Each sequence number yields at most one
    measurement (the peer echoes the same number until a newer one arrives; counting those again
    would weigh stalls twice). Sequence numbers are u32 and may wrap.
    """

    def __init__(self, capacity: int = 1024, estimator: RttEstimator | None = None) -> None:
        if capacity < 1:
            raise ValueError(f"echo ring capacity must be >= 1, got {capacity}")
        self._capacity = capacity
        # slot -> (seq, send_ns, already_measured)
        self._ring: list[tuple[int, int, bool] | None] = [None] * capacity
        self.estimator = estimator

    def on_sent(self, seq: int, send_ns: int) -> None:
        """Record that our sample ``seq`` (u32) left at ``send_ns`` (local clock)."""
        seq %= SEQ_MODULUS
        self._ring[seq % self._capacity] = (seq, send_ns, False)

    def on_echo(self, seq: int, hold_us: int, arrival_ns: int) -> int | None:
        """An echo of ``seq`` arrived at ``arrival_ns`` (local clock) after the peer held our
        sample ``hold_us`` µs. Returns the RTT in ns (and feeds the estimator, if any), or None
        when ``seq`` is unknown, too old (overwritten in the ring), already measured, or the
        result would be negative (inconsistent hold time)."""
        seq %= SEQ_MODULUS
        index = seq % self._capacity
        entry = self._ring[index]
        if entry is None or entry[0] != seq or entry[2]:
            return None
        rtt_ns = arrival_ns - entry[1] - hold_us * 1000
        if rtt_ns < 0 or hold_us < 0:
            return None
        self._ring[index] = (entry[0], entry[1], True)
        if self.estimator is not None:
            self.estimator.update(rtt_ns)
        return rtt_ns
