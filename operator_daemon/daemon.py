"""The operator daemon's thin shell: Zenoh transport, the core on a DeadlineLoop thread,
signals / duration / loop error, outputs, clean shutdown (architecture notes)."""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import signal
import time
from pathlib import Path
from typing import Any

from operator_daemon.config import OperatorConfig
from operator_daemon.core import OperatorCore
from shared.errors import DeviceError
from shared.loop import DeadlineLoop
from shared.zenoh_transport import ZenohTransport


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


async def run(cfg: OperatorConfig, *, ready: asyncio.Event | None = None) -> OperatorCore:
    """Run until SIGINT/SIGTERM, ``cfg.duration_s``, or an error in the loop; returns the core."""
    transport = ZenohTransport(cfg.zenoh)
    try:
        core = OperatorCore(cfg, transport, perf_clock=time.monotonic_ns)
        loop_ = DeadlineLoop(1_000_000, core.tick)
        core.period_stats = loop_.stats
        stop = asyncio.Event()
        aloop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                aloop.add_signal_handler(sig, stop.set)
        thread = loop_.start("operator-1khz")
        print(f"teleop-operator: running session {cfg.session!r}", flush=True)
        if ready is not None:
            ready.set()
        deadline = None if cfg.duration_s is None else aloop.time() + cfg.duration_s
        try:
            while not stop.is_set() and thread.is_alive():
                timeout = 0.1 if deadline is None else min(0.1, max(0.0, deadline - aloop.time()))
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(stop.wait(), timeout)
                if deadline is not None and aloop.time() >= deadline:
                    break
        finally:
            loop_.stop()
            for sig in (signal.SIGINT, signal.SIGTERM):
                with contextlib.suppress(NotImplementedError, RuntimeError):
                    aloop.remove_signal_handler(sig)
        write_outputs(core, cfg)
        core.close()
        if loop_.error is not None:
            raise DeviceError(
                f"the 1 kHz loop stopped: {type(loop_.error).__name__}: {loop_.error}"
            )
        return core
    finally:
        transport.close()
