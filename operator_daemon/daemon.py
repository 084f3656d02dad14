"""The operator daemon's thin shell: Zenoh transport, the optional Rerun sink, the core on a
DeadlineLoop thread, signals / duration / loop error, outputs, clean shutdown (architecture
notes).

Real-time set-up (``cfg.realtime``) is :mod:`shared.realtime`, shared with the remote shell.
"""

from __future__ import annotations

import asyncio
import json
import logging
import time
from pathlib import Path

from operator_daemon.config import OperatorConfig
from operator_daemon.core import OperatorCore
from shared.errors import DeviceError
from shared.loop import DeadlineLoop
from shared.realtime import interpreter_tuning, jsonable, loop_thread_setup
from shared.shell import run_loop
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
            await run_loop("operator", cfg.session, loop_, duration_s=cfg.duration_s, ready=ready)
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
