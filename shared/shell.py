"""What both daemon shells do around their core: run the 1 kHz loop thread until a signal,
the duration or the loop's own end, without polling.

A main thread that woke every 100 ms would take the GIL from the 1 kHz thread each time (and,
when the OS preempts it while it holds the GIL, stall the loop for milliseconds), so the wait
is on an event and on ``thread.join`` in an executor (a blocked join holds no GIL).
"""

from __future__ import annotations

import asyncio
import contextlib
import signal
from typing import Any

from shared.loop import DeadlineLoop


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
