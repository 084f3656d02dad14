"""Real-time set-up of a daemon shell: the interpreter (GC, GIL switch interval) and the
1 kHz thread (SCHED_FIFO when the OS permits it, opt-in CPU affinity). Both daemons' shells
use it.

SCHED_FIFO is on by default (priority :data:`DEFAULT_FIFO_PRIORITY`), as in any real-time
robot stack (ros2_control, libfranka): the two daemons, the emulator and a user's browser
share two cores, and in the normal class the kernel preempts a daemon mid-tick for whatever
else is runnable. Measured with ``teleop-bench demo`` on the 2-core VM (5g-single): remote
loop 980-994 Hz in the normal class, 998 Hz with SCHED_FIFO; with one core kept busy by
another process, 809 Hz vs ≥ 995 Hz. The loop sleeps between ticks, and the kernel's
real-time throttling (``sched_rt_runtime_us``, 95 % by default) keeps a runaway from freezing
the machine. Without the privilege (not root, no CAP_SYS_NICE or rtprio limit) the daemon
logs a warning and runs in the normal class; ``sched_fifo_priority = 0`` turns it off.

After start-up the heap is collected once and frozen (``gc.freeze()``: the tens of thousands of
module/PyBullet/zenoh objects never take part in a collection again) and the generation-0
threshold is raised, so no multi-millisecond full collection lands in the 1 kHz loop;
``sys.setswitchinterval`` is lowered so a thread that holds the GIL gives it up quickly when
the loop wakes. SCHED_FIFO goes to every thread of the process by default
(``sched_fifo_scope = "process"``): with only the loop thread real-time, a zenoh thread holding
the GIL is preempted by ordinary load and the loop waits for it (measured on the shared 2 cores
under load: period max 118 ms with "loop" vs 2.8 ms with "process"). The interpreter settings
are restored when the daemon's run returns.
"""

from __future__ import annotations

import contextlib
import gc
import logging
import math
import os
import sys
import threading
from collections.abc import Iterator
from typing import Any, Literal

from pydantic import Field

from shared.config import Frozen

log = logging.getLogger(__name__)

# SCHED_RESET_ON_FORK: a process these threads start (a Rerun viewer, a browser, a helper)
# begins in the normal class, never inherits real-time priority
_FIFO = os.SCHED_FIFO | getattr(os, "SCHED_RESET_ON_FORK", 0)
_RAISED: set[int] = set()  # native ids of the threads loop_thread_setup made SCHED_FIFO

# the default real-time priority of both daemons' threads: low among real-time tasks (the
# kernel's own threads and a robot driver's run above it), above every ordinary process
DEFAULT_FIFO_PRIORITY = 10


class RealtimeConfig(Frozen):
    """How the daemon shell sets up the 1 kHz thread and the interpreter (all opt-in except
    the GC handling, which only moves start-up objects out of the collector's way)."""

    gc_freeze: bool = Field(
        default=True, description="gc.freeze() after start-up: no full-GC pass over them"
    )
    gc_threshold0: int | None = Field(
        default=50_000, ge=100, description="generation-0 threshold (None: Python's 700)"
    )
    switch_interval_ms: float | None = Field(
        default=0.5, gt=0.0, le=100.0, description="sys.setswitchinterval (None: 5 ms)"
    )
    direct_callbacks: bool = Field(
        default=True,
        description="zenoh sinks on zenoh's RX thread (False: zenoh's indirect Python thread)",
    )
    cpu_affinity: tuple[int, ...] | None = Field(
        default=None, description="pin the 1 kHz thread to these CPUs"
    )
    sched_fifo_priority: int | None = Field(
        default=DEFAULT_FIFO_PRIORITY,
        ge=0,
        le=99,
        description="SCHED_FIFO priority (1-99) when the OS permits it (root, CAP_SYS_NICE or "
        "an rtprio limit; else a warning and the normal class); 0 or None: the normal class",
    )
    sched_fifo_scope: Literal["loop", "process"] = Field(
        default="process",
        description="SCHED_FIFO for every thread of the process existing at loop start "
        "(zenoh's too: a GIL holder is then never preempted by other load), or for the 1 kHz "
        "thread only (measured: GIL priority inversion, stalls up to 118 ms under load)",
    )


def jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def loop_thread_setup(rt: RealtimeConfig) -> bool:
    """Runs on the 1 kHz thread before its first step: the opt-in affinity and SCHED_FIFO
    (for that thread, or the whole process). A refusal by the OS is logged, never fatal.
    Returns whether the thread now runs in SCHED_FIFO."""
    fifo = False
    if rt.cpu_affinity is not None:
        try:
            os.sched_setaffinity(0, rt.cpu_affinity)
            log.info("1 kHz thread pinned to CPUs %s", sorted(rt.cpu_affinity))
        except (OSError, ValueError) as err:
            log.warning("realtime.cpu_affinity = %s refused: %s", list(rt.cpu_affinity), err)
    if rt.sched_fifo_priority:
        try:
            param = os.sched_param(rt.sched_fifo_priority)
            os.sched_setscheduler(0, _FIFO, param)
            _RAISED.add(threading.get_native_id())
            others = 0
            if rt.sched_fifo_scope == "process":
                for tid in os.listdir("/proc/self/task"):
                    with contextlib.suppress(ProcessLookupError):
                        os.sched_setscheduler(int(tid), _FIFO, param)
                        _RAISED.add(int(tid))
                        others += 1
            fifo = True
            log.info(
                "1 kHz thread in SCHED_FIFO, priority %d%s",
                rt.sched_fifo_priority,
                f" (and {others - 1} other threads)" if others else "",
            )
        except (OSError, AttributeError) as err:
            log.warning(
                "realtime.sched_fifo_priority = %d refused (%s): the 1 kHz loop runs in the "
                "normal scheduling class and may miss deadlines when the machine is busy; "
                "run as root, grant CAP_SYS_NICE or an rtprio limit, or set it to 0 to "
                "silence this",
                rt.sched_fifo_priority,
                err,
            )
    return fifo


def raise_new_threads(rt: RealtimeConfig) -> int:
    """SCHED_FIFO for the threads of this process started since :func:`loop_thread_setup`
    (scope ``"process"`` only; returns how many). Zenoh starts a link's TX and RX threads when
    the link comes up, which for a listening daemon is after its loop started; they are
    spawned by threads carrying SCHED_RESET_ON_FORK and so begin in the normal class, where
    the other real-time processes on two cores starve them (measured in the demo: the
    remote's RX threads in the normal class, operator → remote receive latency p99 6 ms
    against 0.6 ms the other way). The daemon shell calls this once a second."""
    if not (rt.sched_fifo_priority and rt.sched_fifo_scope == "process" and _RAISED):
        return 0
    param = os.sched_param(rt.sched_fifo_priority)
    raised = 0
    for name in os.listdir("/proc/self/task"):
        tid = int(name)
        if tid in _RAISED:
            continue
        with contextlib.suppress(OSError):
            os.sched_setscheduler(tid, _FIFO, param)
            _RAISED.add(tid)
            raised += 1
    return raised


def restore_scheduling() -> None:
    """Every thread :func:`loop_thread_setup` raised back to the normal class (the daemon's
    run is over: an in-process caller, a test or an embedding program, goes on as before)."""
    normal = os.sched_param(0)
    while _RAISED:
        tid = _RAISED.pop()
        with contextlib.suppress(OSError):
            os.sched_setscheduler(tid, os.SCHED_OTHER, normal)


@contextlib.contextmanager
def interpreter_tuning(rt: RealtimeConfig) -> Iterator[None]:
    """GC freeze / threshold and the GIL switch interval for the run; restored afterwards,
    and every thread the loop set-up made SCHED_FIFO returned to the normal class."""
    old_threshold = gc.get_threshold()
    old_switch = sys.getswitchinterval()
    frozen = False
    try:
        if rt.gc_freeze:
            gc.collect()
            gc.freeze()
            frozen = True
        if rt.gc_threshold0 is not None:
            gc.set_threshold(rt.gc_threshold0, *old_threshold[1:])
        if rt.switch_interval_ms is not None:
            sys.setswitchinterval(rt.switch_interval_ms / 1e3)
        yield
    finally:
        restore_scheduling()
        sys.setswitchinterval(old_switch)
        gc.set_threshold(*old_threshold)
        if frozen:
            gc.unfreeze()
