"""Loop instrumentation rings: loop B's twin-in log across its wrap, loop A's summaries."""

from __future__ import annotations

import math

from operator_daemon.instrumentation import TwinInLog, loop_a_ms, loop_a_sample_ms


def test_twin_in_log_keeps_the_last_rows_oldest_first_across_the_wrap() -> None:
    log = TwinInLog(rows=4)
    assert log.rows() == []
    for k in range(3):
        log.add(10 * k, 10 * k + 1, 10 * k + 2)
    assert log.rows() == [[0, 1, 2], [10, 11, 12], [20, 21, 22]]
    for k in range(3, 7):
        log.add(10 * k, 10 * k + 1, 10 * k + 2)
    assert log.rows() == [[10 * k, 10 * k + 1, 10 * k + 2] for k in range(3, 7)]


def test_loop_a_summaries() -> None:
    assert all(math.isnan(v) for v in loop_a_ms([]).values())
    ms = loop_a_ms([1_000_000, 2_000_000, 3_000_000])
    assert ms["loop_a_p50_ms"] == 2.0 and 2.9 < ms["loop_a_p99_ms"] <= 3.0
    sample = loop_a_sample_ms(list(range(0, 10_000_000, 1000)), n=5)
    assert len(sample) == 5 and sample[0] == 0.0 and sample[-1] == 9.999
    assert loop_a_sample_ms([2_000_000], n=5) == [2.0]
