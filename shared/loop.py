"""The deadline-based periodic loop that runs each daemon's 1 kHz step, and its statistics.

asyncio timers and epoll have millisecond granularity, so an asyncio-only 1 kHz loop jitters by a
full period (spec 01, "Python realities at 1 kHz"). This loop runs on its own thread against
absolute deadlines ``start + k·period``: it sleeps (releasing the GIL, so Zenoh's callback thread
keeps delivering) for most of the wait and finishes with short sleeps, never a spin that holds
the GIL. The thread's timer slack is lowered to 1 µs where the OS allows it, so a sleep ends
close to when it was asked to.

Overruns: a step that ends late is followed at once by the next one (catching up), up to
``max_catchup_periods``; beyond that the schedule is re-anchored at now and the skipped
deadlines are counted as ``missed``, instead of bursting through them.

:class:`PeriodStats` is pure (periods in, percentiles out) and exported by both daemons.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys
import threading
import time
from array import array
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

_PR_SET_TIMERSLACK = 29


def lower_timer_slack(slack_ns: int = 1_000) -> bool:
    """Ask Linux for a small timer slack on the calling thread. Returns whether it worked."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return int(libc.prctl(_PR_SET_TIMERSLACK, slack_ns, 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False


@dataclass(frozen=True, slots=True)
class PeriodSummary:
    """Achieved loop timing over the statistics window."""

    steps: int
    missed: int
    rate_hz: float
    period_p50_ms: float
    period_p99_ms: float
    period_p999_ms: float
    period_max_ms: float
    step_p50_us: float
    step_p99_us: float


class PeriodStats:
    """Periods between step starts and step durations, over a sliding window.

    The window is two rings of int64 allocated up front (2 × 8 B × ``window``: 1.9 MB at the
    default): recording is two stores and never allocates. Two deques of Python ints held
    the same window in about 40 B per value and filled over its first two minutes at 1 kHz,
    a daemon's memory growing by 9.2 MB meanwhile (tracemalloc; read as a leak by the soak,
    finding 9)."""

    def __init__(self, window: int = 120_000) -> None:
        if window < 1:
            raise ValueError(f"PeriodStats needs window >= 1, got {window}")
        self._window = window
        self._periods_ns = array("q", bytes(8 * window))
        self._steps_ns = array("q", bytes(8 * window))
        self._n_periods = 0
        self._last_start_ns: int | None = None
        self.steps = 0
        self.missed = 0

    def record(self, start_ns: int, end_ns: int) -> None:
        if self._last_start_ns is not None:
            self._periods_ns[self._n_periods % self._window] = start_ns - self._last_start_ns
            self._n_periods += 1
        self._last_start_ns = start_ns
        self._steps_ns[self.steps % self._window] = end_ns - start_ns
        self.steps += 1

    def _ordered(self, ring: array[int], n: int) -> np.ndarray:
        """The ring's last ``min(n, window)`` values, oldest first, as float64."""
        values = np.frombuffer(ring, dtype=np.int64)
        if n <= self._window:
            return values[:n].astype(float)
        k = n % self._window
        return np.concatenate([values[k:], values[:k]]).astype(float)

    def periods_ms(self) -> np.ndarray:
        return self._ordered(self._periods_ns, self._n_periods) / 1e6

    def summary(self) -> PeriodSummary:
        periods = self._ordered(self._periods_ns, self._n_periods)
        steps = self._ordered(self._steps_ns, self.steps)
        if periods.size == 0:
            nan = float("nan")
            return PeriodSummary(self.steps, self.missed, nan, nan, nan, nan, nan, nan, nan)
        p50, p99, p999 = np.percentile(periods, [50, 99, 99.9]) / 1e6
        s50, s99 = np.percentile(steps, [50, 99]) / 1e3
        return PeriodSummary(
            steps=self.steps,
            missed=self.missed,
            rate_hz=float(1e9 / periods.mean()),
            period_p50_ms=float(p50),
            period_p99_ms=float(p99),
            period_p999_ms=float(p999),
            period_max_ms=float(periods.max() / 1e6),
            step_p50_us=float(s50),
            step_p99_us=float(s99),
        )


class DeadlineLoop:
    """Calls ``step(now_ns)`` every ``period_ns`` on absolute deadlines until stopped.

    ``coarse_margin_ns``: the wait is one ``time.sleep`` until this much before the deadline,
    then short sleeps of ``fine_sleep_s`` (each releases the GIL) until the deadline. Each
    short sleep is a syscall and a wake-up (about 60 µs each here, whatever was asked): with
    a 200 µs margin an empty loop cost 11.5 % of a core, with 100 µs 6-8 %, its start lateness
    p50 about 30 µs either way (2-core VM under load).
    In SCHED_FIFO a single sleep ends within tens of µs of its deadline, so the real-time
    set-up sets ``coarse_margin_ns`` to 0 (no short sleeps: an empty loop 4 % of a core instead
    of 7 %, period p99 1.03 ms instead of 1.13 ms, measured on the 2-core VM).
    ``on_start`` (optional) runs first on the loop's own thread (e.g. CPU affinity or a
    real-time scheduling class for that thread only); an exception from it stops the loop
    like one from ``step``.
    """

    def __init__(
        self,
        period_ns: int,
        step: Callable[[int], None],
        *,
        clock: Callable[[], int] = time.monotonic_ns,
        coarse_margin_ns: int = 100_000,
        fine_sleep_s: float = 20e-6,
        max_catchup_periods: int = 5,
        stats: PeriodStats | None = None,
        on_start: Callable[[], None] | None = None,
    ) -> None:
        if period_ns <= 0:
            raise ValueError(f"period_ns must be > 0, got {period_ns}")
        self.period_ns = period_ns
        self._step = step
        self._clock = clock
        self.coarse_margin_ns = coarse_margin_ns
        self._fine_sleep_s = fine_sleep_s
        self._max_catchup = max_catchup_periods
        self.stats = stats or PeriodStats()
        self._on_start = on_start
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None

    def run(self) -> None:
        """Run on the calling thread until :meth:`stop`. An exception from ``step`` stops
        the loop and is kept in ``error`` (and re-raised)."""
        lower_timer_slack()
        clock = self._clock
        try:
            if self._on_start is not None:
                self._on_start()
            deadline = clock()
            while not self._stop.is_set():
                now = self._wait_until(deadline)
                self._step(now)
                end = clock()
                self.stats.record(now, end)
                deadline += self.period_ns
                behind = end - deadline
                if behind > self._max_catchup * self.period_ns:
                    skipped = behind // self.period_ns
                    self.stats.missed += int(skipped)
                    deadline += skipped * self.period_ns
        except BaseException as err:
            self.error = err
            raise

    def _wait_until(self, deadline_ns: int) -> int:
        clock = self._clock
        now = clock()
        remaining = deadline_ns - now
        if remaining > self.coarse_margin_ns:
            time.sleep((remaining - self.coarse_margin_ns) / 1e9)
            now = clock()
        while now < deadline_ns and not self._stop.is_set():
            time.sleep(self._fine_sleep_s)
            now = clock()
        return now

    def start(self, name: str = "deadline-loop") -> threading.Thread:
        """Run the loop on a new daemon thread."""
        self._thread = threading.Thread(target=self._run_quietly, name=name, daemon=True)
        self._thread.start()
        return self._thread

    def _run_quietly(self) -> None:
        try:
            self.run()
        except BaseException:  # kept in self.error; the owner checks it after join()
            return

    def stop(self, join_timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(join_timeout_s)

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()


def overload_values(
    stats: PeriodStats | None, period_max_ns: int, *, skipped: int, late: int, lost: int
) -> dict[str, float]:
    """A daemon's overload figures for its ``Status`` message and its view: deadlines the
    loop skipped (re-anchored past), the longest period since the last report, and the
    kinematic samples its jitter buffer dropped as superseded (``skipped``), received after
    their slot (``late``) or never received (``lost``). Cumulative counts, so a lost status
    message loses nothing."""
    return {
        "loop_missed": float(stats.missed if stats is not None else 0),
        "loop_period_max_ms": period_max_ns / 1e6,
        "kin_skipped": float(skipped),
        "kin_late": float(late),
        "kin_lost": float(lost),
    }
