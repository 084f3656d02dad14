"""Event rings (shared.eventlog): EventLog's rows, and IntRing against the deque it replaces."""

from __future__ import annotations

import random
from collections import deque

import numpy as np
import pytest

from operator_daemon.instrumentation import loop_a_ms, loop_a_sample_ms
from shared.eventlog import EventLog, IntRing


def test_event_log_keeps_the_last_rows_oldest_first() -> None:
    log = EventLog(2, 300)
    for k in range(1000):
        log.add(k, -k)
    rows = log.rows()
    assert log.total == 1000 and rows.shape == (300, 2)
    assert rows[0].tolist() == [700, -700] and rows[-1].tolist() == [999, -999]


def test_int_ring_is_a_bounded_deque() -> None:
    rng = random.Random(5)
    for cap in (1, 2, 7, 64):
        ring, ref = IntRing(cap), deque[int](maxlen=cap)
        for _ in range(rng.randrange(0, 300)):
            v = rng.randrange(-(2**40), 2**40)
            ring.append(v)
            ref.append(v)
            assert list(ring) == list(ref) and len(ring) == len(ref)
        if ref:
            assert ring[0] == ref[0] and ring[-1] == ref[-1] and ring[1:3] == list(ref)[1:3]
        assert np.asarray(ring, dtype=float).tolist() == [float(v) for v in ref]
    with pytest.raises(IndexError):
        IntRing(3)[0]
    with pytest.raises(ValueError, match="capacity >= 1, got 0"):
        IntRing(0)


def test_int_ring_feeds_the_loop_a_summaries() -> None:
    ring = IntRing(1000)
    assert loop_a_ms(ring)["loop_a_p50_ms"] != loop_a_ms(ring)["loop_a_p50_ms"]  # NaN, empty
    for k in range(3000):
        ring.append(1_000_000 + k)  # the last 1000: 1.002-1.003 ms
    assert loop_a_ms(ring)["loop_a_p50_ms"] == pytest.approx(1.0025, abs=1e-6)
    sample = loop_a_sample_ms(ring, 10)
    assert len(sample) == 10 and sample[0] == 1.002 and sample[-1] == 1.002999


def test_event_log_takes_any_64_bit_value() -> None:
    """A u64 wire field (a forged send time) above the int64 range is kept by its bits, not
    raised as OverflowError in the daemon's tick (found by teleop-bench faults)."""
    log = EventLog(2, 256)
    for k in range(200):  # past one chunk copy
        log.add(k, 2**64 - 1 if k == 3 else k)
    log.add(2**63, -(2**63))
    rows = log.rows()
    assert rows[3].tolist() == [3, -1] and rows[-1].tolist() == [-(2**63), -(2**63)]
    assert rows[4].tolist() == [4, 4] and log.total == 201
