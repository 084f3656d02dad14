"""The deadline loop and its statistics."""

from __future__ import annotations

import itertools
import threading
import time

import pytest

from shared.loop import DeadlineLoop, PeriodStats, overload_values


def test_period_stats_summary_from_known_periods() -> None:
    stats = PeriodStats()
    t = 0
    for i in range(1001):
        period = 2_000_000 if i == 500 else 1_000_000
        t += period
        stats.record(t, t + 50_000)
    s = stats.summary()
    assert s.steps == 1001
    assert s.period_p50_ms == pytest.approx(1.0)
    assert s.period_max_ms == pytest.approx(2.0)
    assert 999 < s.rate_hz < 1000
    assert s.step_p50_us == pytest.approx(50.0)


def test_period_stats_window_wraps_oldest_first_without_allocating() -> None:
    import tracemalloc

    stats = PeriodStats(window=100)
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        t = 0
        for i in range(1000):
            t += 1_000_000 + i  # periods grow by 1 ns a step: their order shows
            stats.record(t, t + i)
        grown = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    assert grown < 4096  # a few ints, not one per step
    periods = stats.periods_ms()
    assert (
        len(periods) == 100 and periods[0] == pytest.approx(1.000900) and periods[-1] > periods[0]
    )
    s = stats.summary()
    assert s.steps == 1000 and s.step_p50_us == pytest.approx(0.9495)
    with pytest.raises(ValueError, match="window >= 1, got 0"):
        PeriodStats(window=0)


def test_empty_stats_are_nan() -> None:
    s = PeriodStats().summary()
    assert s.steps == 0 and s.rate_hz != s.rate_hz


def test_loop_runs_steps_on_deadlines_and_stops() -> None:
    calls: list[int] = []
    done = threading.Event()

    def step(now_ns: int) -> None:
        calls.append(now_ns)
        if len(calls) >= 200:
            done.set()

    loop = DeadlineLoop(1_000_000, step)
    loop.start()
    assert done.wait(5.0), "the loop did not run 200 steps within 5 s"
    loop.stop()
    assert not loop.running
    periods = [b - a for a, b in itertools.pairwise(calls)][:199]
    # generous: a shared CI machine; the benchmark measures the real distribution
    assert sum(periods) / len(periods) < 3_000_000
    assert all(b >= a for a, b in itertools.pairwise(calls))


def test_loop_reanchors_after_a_long_overrun_instead_of_bursting() -> None:
    now = [0]

    def clock() -> int:
        return now[0]

    steps: list[int] = []
    loop: DeadlineLoop

    def step(t: int) -> None:
        steps.append(t)
        if len(steps) == 3:
            now[0] += 50_000_000  # a 50 ms stall
        if len(steps) == 6:
            loop.stop()
        now[0] += 1_000_000

    loop = DeadlineLoop(1_000_000, step, clock=clock, max_catchup_periods=5)
    loop.run()
    assert loop.stats.missed >= 40
    # after the stall the next steps follow at once, one period apart, not 50 at a time
    assert len(steps) == 6


def test_step_error_is_kept_and_stops_the_loop() -> None:
    def step(_: int) -> None:
        raise RuntimeError("boom")

    loop = DeadlineLoop(1_000_000, step)
    thread = loop.start()
    thread.join(2.0)
    assert isinstance(loop.error, RuntimeError)


def test_bad_period() -> None:
    with pytest.raises(ValueError, match="got 0"):
        DeadlineLoop(0, lambda t: None)


def test_sleep_based_wait_does_not_starve_other_threads() -> None:
    # another Python thread must keep running while the loop waits (no GIL-holding spin)
    counter = [0]
    stop = threading.Event()

    def worker() -> None:
        while not stop.is_set():
            counter[0] += 1
            time.sleep(0.0005)

    t = threading.Thread(target=worker)
    t.start()
    n = [0]
    loop: DeadlineLoop

    def step(_: int) -> None:
        n[0] += 1
        if n[0] >= 300:
            loop.stop()

    loop = DeadlineLoop(1_000_000, step)
    loop.run()
    stop.set()
    t.join()
    assert counter[0] > 50


def test_on_start_runs_first_on_the_loop_thread_and_its_error_stops_the_loop() -> None:
    seen: list[str] = []
    done = threading.Event()

    def step(_: int) -> None:
        seen.append("step")
        done.set()

    loop = DeadlineLoop(
        1_000_000, step, on_start=lambda: seen.append(threading.current_thread().name)
    )
    loop.start("on-start-test")
    assert done.wait(5.0)
    loop.stop()
    assert seen[0] == "on-start-test" and seen[1] == "step"

    def refuse() -> None:
        raise PermissionError("no")

    loop = DeadlineLoop(1_000_000, step, on_start=refuse)
    loop.start().join(2.0)
    assert isinstance(loop.error, PermissionError) and loop.stats.steps == 0


def test_overload_values_report_missed_deadlines_and_jitter_drops() -> None:
    stats = PeriodStats()
    stats.missed = 7
    v = overload_values(stats, 3_500_000, skipped=4, late=2, lost=1)
    assert v == {
        "loop_missed": 7.0,
        "loop_period_max_ms": 3.5,
        "kin_skipped": 4.0,
        "kin_late": 2.0,
        "kin_lost": 1.0,
    }
    assert overload_values(None, 0, skipped=0, late=0, lost=0)["loop_missed"] == 0.0
