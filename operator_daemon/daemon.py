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
from shared.realtime import jsonable
from shared.shell import serve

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
    return await serve(
        "operator",
        cfg.session,
        zenoh=cfg.zenoh,
        realtime=cfg.realtime,
        viz=cfg.viz,
        duration_s=cfg.duration_s,
        make_core=lambda t, v: OperatorCore(cfg, t, perf_clock=time.monotonic_ns, viz=v),
        finish=lambda core: write_outputs(core, cfg),
        ready=ready,
    )
