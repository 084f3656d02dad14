"""What both daemon shells do around their core (:func:`serve`): open Zenoh and the Rerun
sink, run the 1 kHz loop thread until a signal, the duration or the loop's own end, without
polling (:func:`run_loop`), then write outputs and close everything.

A main thread that woke every 100 ms would take the GIL from the 1 kHz thread each time (and,
when the OS preempts it while it holds the GIL, stall the loop for milliseconds), so the wait
is on an event and on ``thread.join`` in an executor (a blocked join holds no GIL).
"""

from __future__ import annotations

import asyncio
import contextlib
import signal
from collections.abc import Callable
from typing import Any, Protocol, TypeVar

from shared.config import ZenohConfig
from shared.errors import DeviceError
from shared.loop import DeadlineLoop, PeriodStats
from shared.realtime import (
    RealtimeConfig,
    interpreter_tuning,
    loop_thread_setup,
    raise_new_threads,
)
from shared.viz import VizConfig, VizSink
from shared.zenoh_transport import ZenohTransport

RESCAN_TICKS = 1000  # how often (ticks) new threads are brought into the loop's class


async def run_loop(
    role: str,
    session: str,
    loop_: DeadlineLoop,
    *,
    duration_s: float | None,
    ready: asyncio.Event | None = None,
) -> None:
    """Start ``loop_`` on its thread, print the readiness line, and return once SIGINT or
    SIGTERM arrives, ``duration_s`` passes, or the loop thread ends (the loop is stopped and
    joined before returning; the signal handlers are removed)."""
    stop = asyncio.Event()
    aloop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            aloop.add_signal_handler(sig, stop.set)
    thread = loop_.start(f"{role}-1khz")
    print(f"teleop-{role}: running session {session!r}", flush=True)
    if ready is not None:
        ready.set()
    stopped = asyncio.ensure_future(stop.wait())
    ended = aloop.run_in_executor(None, thread.join)
    try:
        waits: set[asyncio.Future[Any]] = {stopped, ended}
        await asyncio.wait(waits, timeout=duration_s, return_when=asyncio.FIRST_COMPLETED)
    finally:
        loop_.stop()
        stopped.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await stopped
        await ended
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                aloop.remove_signal_handler(sig)


class Core(Protocol):
    """What :func:`serve` needs of a daemon's core."""

    period_stats: PeriodStats | None

    def tick(self, now_ns: int) -> None: ...

    def close(self) -> None: ...


C = TypeVar("C", bound=Core)


async def serve(
    role: str,
    session: str,
    *,
    zenoh: ZenohConfig,
    realtime: RealtimeConfig,
    viz: VizConfig,
    duration_s: float | None,
    make_core: Callable[[ZenohTransport, VizSink], C],
    finish: Callable[[C], None],
    ready: asyncio.Event | None = None,
) -> C:
    """A daemon's whole life: open the Zenoh transport and the Rerun sink, build the core,
    run it on the 1 kHz deadline loop under the real-time set-up until a signal, the
    duration or a loop error, then flush the sink, ``finish(core)`` (write outputs), close
    everything. A loop error becomes a DeviceError after the outputs are written."""
    transport = ZenohTransport(zenoh, direct_callbacks=realtime.direct_callbacks)
    sink: VizSink | None = None
    try:
        sink = VizSink(viz, session, recording_name=f"teleop {session} ({role})")
        core = make_core(transport, sink)

        def on_start() -> None:
            if loop_thread_setup(realtime):
                loop_.coarse_margin_ns = 0  # a FIFO sleep ends on time: no short sleeps

        tick = core.tick
        ticks = 0

        def step(now_ns: int) -> None:
            nonlocal ticks
            tick(now_ns)
            ticks += 1
            if ticks % RESCAN_TICKS == 0:  # threads zenoh started for a new link
                raise_new_threads(realtime)

        loop_ = DeadlineLoop(1_000_000, step, on_start=on_start)
        core.period_stats = loop_.stats
        with interpreter_tuning(realtime):
            await run_loop(role, session, loop_, duration_s=duration_s, ready=ready)
        sink.close()
        finish(core)
        core.close()
        if loop_.error is not None:
            raise DeviceError(
                f"the 1 kHz loop stopped: {type(loop_.error).__name__}: {loop_.error}"
            )
        return core
    finally:
        if sink is not None:
            sink.close()
        transport.close()
