"""CPU load around a live run: making it (:class:`BackgroundLoad`) and measuring it
(:class:`CpuMeter`).

- :class:`BackgroundLoad` starts N processes that each keep one core busy (a busy Python
  loop; it holds no lock anything else needs), and stops them (SIGTERM, then SIGKILL).
  ``teleop-bench demo --background-load N`` starts them before the daemons and stops them
  after.
- :class:`CpuMeter` samples, every ``interval_s`` on a background thread, the CPU time
  Linux accounts to each watched process: ``utime + stime`` from ``/proc/<pid>/stat``, plus
  ``cutime + cstime`` (children it has reaped) and the same of its live descendants (from
  ``/proc/<pid>/task/*/children``). A process's average CPU over the run is its CPU time
  between its first and its last sample over the wall time between them, in % of one core
  (it may exceed 100 % with several busy threads). A process that has exited keeps its last
  sample, so a daemon that ends by itself is measured up to (at most ``interval_s`` before)
  its exit. :meth:`CpuMeter.sample` takes the time as an argument; the thread passes
  ``time.monotonic()``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Self

PROC = Path("/proc")
BUSY_LOOP = "while True:\n    pass\n"


def clock_ticks_per_s() -> int:
    try:
        return int(os.sysconf("SC_CLK_TCK"))
    except (ValueError, OSError, AttributeError):
        return 100


def parse_stat(text: str) -> tuple[int, int]:
    """(own utime + stime, reaped children's cutime + cstime) in clock ticks from the text of
    ``/proc/<pid>/stat`` (the command name in parentheses may hold spaces and parentheses)."""
    fields = text[text.rindex(")") + 2 :].split()
    # fields[0] is the state (stat field 3); utime, stime, cutime, cstime are fields 14-17
    utime, stime, cutime, cstime = (int(x) for x in fields[11:15])
    return utime + stime, cutime + cstime


def _children(pid: int, proc: Path) -> list[int]:
    out: list[int] = []
    try:
        tasks = list((proc / str(pid) / "task").iterdir())
    except OSError:
        return out
    for task in tasks:
        try:
            out.extend(int(x) for x in (task / "children").read_text().split())
        except (OSError, ValueError):
            continue
    return out


def process_tree_ticks(pid: int, proc: Path = PROC) -> int | None:
    """CPU clock ticks of ``pid``, its reaped children and its live descendants; None when
    ``pid`` does not exist (any more)."""
    try:
        own, reaped = parse_stat((proc / str(pid) / "stat").read_text())
    except (OSError, ValueError, IndexError):
        return None
    total = own + reaped
    for child in _children(pid, proc):
        sub = process_tree_ticks(child, proc)
        total += sub or 0
    return total


@dataclass
class _Track:
    first_s: float
    first_ticks: int
    last_s: float
    last_ticks: int


class CpuMeter:
    """Average CPU of named processes over a run (see the module docstring)."""

    def __init__(
        self,
        pids: Mapping[str, int],
        *,
        interval_s: float = 0.1,
        read_ticks: Callable[[int], int | None] = process_tree_ticks,
        ticks_per_s: int | None = None,
    ) -> None:
        self.pids = dict(pids)
        self.interval_s = interval_s
        self._read = read_ticks
        self._hz = ticks_per_s or clock_ticks_per_s()
        self._tracks: dict[str, _Track] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def add(self, name: str, pid: int) -> None:
        with self._lock:
            self.pids[name] = pid

    def sample(self, now_s: float) -> None:
        """Read every watched process once at ``now_s``."""
        with self._lock:
            pids = dict(self.pids)
        for name, pid in pids.items():
            ticks = self._read(pid)
            if ticks is None:
                continue
            with self._lock:
                tr = self._tracks.get(name)
                if tr is None:
                    self._tracks[name] = _Track(now_s, ticks, now_s, ticks)
                else:
                    tr.last_s, tr.last_ticks = now_s, ticks

    def _run(self) -> None:
        while not self._stop.is_set():
            self.sample(time.monotonic())
            self._stop.wait(self.interval_s)

    def start(self) -> Self:
        self.sample(time.monotonic())
        self._thread = threading.Thread(target=self._run, name="cpu-meter", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop sampling, after one last sample of the processes still there (a second call
        does nothing)."""
        if self._stop.is_set():
            return
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        self.sample(time.monotonic())

    def result(self) -> dict[str, dict[str, Any]]:
        """Per name: ``cpu_pct`` (None with fewer than two samples), ``cpu_s``, ``window_s``."""
        out: dict[str, dict[str, Any]] = {}
        with self._lock:
            names = list(self.pids)
            tracks = dict(self._tracks)
        for name in names:
            tr = tracks.get(name)
            if tr is None:
                out[name] = {"cpu_pct": None, "cpu_s": None, "window_s": 0.0}
                continue
            window = tr.last_s - tr.first_s
            cpu_s = (tr.last_ticks - tr.first_ticks) / self._hz
            pct = 100.0 * cpu_s / window if window > 0 else None
            out[name] = {"cpu_pct": pct, "cpu_s": cpu_s, "window_s": window}
        return out

    def percent(self) -> dict[str, float | None]:
        return {k: v["cpu_pct"] for k, v in self.result().items()}

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()


class BackgroundLoad:
    """``n`` processes each keeping a core busy, from :meth:`start` to :meth:`stop`, each in
    a session of its own as another application on the machine is (a browser started from
    the desktop): with the kernel's autogroup scheduling a session is a scheduling group,
    so load in the demo's own session would be gentler than a user's (the nice values of
    the demo's processes apply within their group only)."""

    def __init__(self, n: int) -> None:
        if n < 0:
            raise ValueError(f"background load must be >= 0 processes, got {n}")
        self.n = n
        self.procs: list[subprocess.Popen[bytes]] = []

    @property
    def pids(self) -> list[int]:
        return [p.pid for p in self.procs]

    def start(self) -> Self:
        for _ in range(self.n - len(self.procs)):
            self.procs.append(
                subprocess.Popen(
                    [sys.executable, "-c", BUSY_LOOP],
                    stdin=subprocess.DEVNULL,
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                    start_new_session=True,
                )
            )
        return self

    def running(self) -> int:
        return sum(1 for p in self.procs if p.poll() is None)

    def stop(self, timeout_s: float = 5.0) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.terminate()
        for p in self.procs:
            try:
                p.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        self.procs.clear()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()
