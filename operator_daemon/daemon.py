"""The operator daemon's thin shell: Zenoh transport, the optional Rerun sink, the core on a
DeadlineLoop thread, signals / duration / loop error, outputs, clean shutdown (architecture
notes).

Real-time set-up (``cfg.realtime``): after start-up the heap is collected once and frozen
(``gc.freeze()``: the tens of thousands of module/PyBullet/zenoh objects never take part in a
collection again) and the generation-0 threshold is raised, so no multi-millisecond full
collection lands in the 1 kHz loop; ``sys.setswitchinterval`` is lowered so a thread that
holds the GIL gives it up quickly when the loop wakes. Opt-in for deployments: the loop thread
pinned to CPUs (``cpu_affinity``) and/or in SCHED_FIFO (``sched_fifo_priority``; needs
CAP_SYS_NICE — without it a warning is logged and the loop runs normally). SCHED_FIFO goes to
every thread of the process by default (``sched_fifo_scope = "process"``): with only the loop
thread real-time, a zenoh thread holding the GIL is preempted by ordinary load and the loop
waits for it (measured on the shared 2 cores under load: period max 118 ms with "loop" vs
2.8 ms with "process"). The interpreter
settings are restored when ``run`` returns.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import json
import logging
import math
import os
import signal
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from operator_daemon.config import OperatorConfig, RealtimeConfig
from operator_daemon.core import OperatorCore
from shared.errors import DeviceError
from shared.loop import DeadlineLoop
from shared.viz import VizSink
from shared.zenoh_transport import ZenohTransport

log = logging.getLogger(__name__)


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_outputs(core: OperatorCore, cfg: OperatorConfig) -> None:
    out = cfg.outputs
    if out.virtual_ink_csv is not None:
        core.ink.write_csv(out.virtual_ink_csv)
    if out.device_record_csv is not None and core.recorder is not None:
        core.recorder.write_csv(out.device_record_csv)
    if out.stats_json is not None:
        path: Path = out.stats_json
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(_jsonable(core.stats()), indent=2) + "\n")


def loop_thread_setup(rt: RealtimeConfig) -> None:
    """Runs on the 1 kHz thread before its first step: the opt-in affinity and SCHED_FIFO
    (for that thread only). A refusal by the OS is logged, never fatal."""
    if rt.cpu_affinity is not None:
        try:
            os.sched_setaffinity(0, rt.cpu_affinity)
            log.info("1 kHz thread pinned to CPUs %s", sorted(rt.cpu_affinity))
        except (OSError, ValueError) as err:
            log.warning("realtime.cpu_affinity = %s refused: %s", list(rt.cpu_affinity), err)
    if rt.sched_fifo_priority is not None:
        try:
            param = os.sched_param(rt.sched_fifo_priority)
            os.sched_setscheduler(0, os.SCHED_FIFO, param)
            others = 0
            if rt.sched_fifo_scope == "process":
                for tid in os.listdir("/proc/self/task"):
                    with contextlib.suppress(ProcessLookupError):
                        os.sched_setscheduler(int(tid), os.SCHED_FIFO, param)
                        others += 1
            log.info(
                "1 kHz thread in SCHED_FIFO, priority %d%s",
                rt.sched_fifo_priority,
                f" (and {others - 1} other threads)" if others else "",
            )
        except (OSError, AttributeError) as err:
            log.warning(
                "realtime.sched_fifo_priority = %d refused: %s", rt.sched_fifo_priority, err
            )


@contextlib.contextmanager
def interpreter_tuning(rt: RealtimeConfig) -> Iterator[None]:
    """GC freeze / threshold and the GIL switch interval for the run; restored afterwards."""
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
        sys.setswitchinterval(old_switch)
        gc.set_threshold(*old_threshold)
        if frozen:
            gc.unfreeze()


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
