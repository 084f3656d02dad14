"""The operator daemon's thin shell: Zenoh transport, the optional Rerun sink, the core on a
DeadlineLoop thread, signals / duration / loop error, outputs, clean shutdown (architecture
notes).

Real-time set-up (``cfg.realtime``) is :mod:`shared.realtime`, shared with the remote shell.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import signal
import time
from pathlib import Path
from typing import Any

from operator_daemon.config import OperatorConfig
from operator_daemon.core import OperatorCore
from shared.errors import DeviceError
from shared.loop import DeadlineLoop
from shared.realtime import interpreter_tuning, jsonable, loop_thread_setup
from shared.viz import VizSink
from shared.zenoh_transport import ZenohTransport

log = logging.getLogger(__name__)


def write_outputs(core: OperatorCore, cfg: OperatorConfig) -> None:
    out = cfg.outputs
    if out.virtual_ink_csv is not None:
        core.ink.write_csv(out.virtual_ink_csv)
    if out.device_record_csv is not None and core.recorder is not None:
        core.recorder.write_csv(out.device_record_csv)
    if out.stats_json is not None:
        path: Path = out.stats_json
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(jsonable(core.stats()), indent=2) + "\n")


def _setup_logging() -> None:
    root = logging.getLogger()
    if not root.handlers:
        logging.basicConfig(level=logging.INFO, format="teleop-operator: %(message)s")


async def run(cfg: OperatorConfig, *, ready: asyncio.Event | None = None) -> OperatorCore:
    """Run until SIGINT/SIGTERM, ``cfg.duration_s``, or an error in the loop; returns the core."""
    _setup_logging()
    transport = ZenohTransport(cfg.zenoh, direct_callbacks=cfg.realtime.direct_callbacks)
    viz: VizSink | None = None
    try:
        viz = VizSink(cfg.viz, cfg.session, recording_name=f"teleop {cfg.session} (operator)")
        core = OperatorCore(cfg, transport, perf_clock=time.monotonic_ns, viz=viz)
        loop_ = DeadlineLoop(1_000_000, core.tick, on_start=lambda: loop_thread_setup(cfg.realtime))
        core.period_stats = loop_.stats
        with interpreter_tuning(cfg.realtime):
            await _run_loop(cfg, loop_, ready)
        viz.close()
        write_outputs(core, cfg)
        core.close()
        if loop_.error is not None:
            raise DeviceError(
                f"the 1 kHz loop stopped: {type(loop_.error).__name__}: {loop_.error}"
            )
        return core
    finally:
        if viz is not None:
            viz.close()
        transport.close()


async def _run_loop(cfg: OperatorConfig, loop_: DeadlineLoop, ready: asyncio.Event | None) -> None:
    """Wait for a signal, the duration or the loop thread's end without polling: a main
    thread that woke every 100 ms would take the GIL from the 1 kHz thread each time (and,
    when the OS preempts it while it holds the GIL, stall the loop for milliseconds)."""
    stop = asyncio.Event()
    aloop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            aloop.add_signal_handler(sig, stop.set)
    thread = loop_.start("operator-1khz")
    print(f"teleop-operator: running session {cfg.session!r}", flush=True)
    if ready is not None:
        ready.set()
    stopped = asyncio.ensure_future(stop.wait())
    ended = aloop.run_in_executor(None, thread.join)  # a blocked join holds no GIL
    try:
        waits: set[asyncio.Future[Any]] = {stopped, ended}
        await asyncio.wait(waits, timeout=cfg.duration_s, return_when=asyncio.FIRST_COMPLETED)
    finally:
        loop_.stop()
        stopped.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await stopped
        await ended
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                aloop.remove_signal_handler(sig)
