"""The remote daemon's thin shell: Zenoh transport, optional Rerun sink, the core on a
DeadlineLoop thread (1 kHz), signals / duration / loop error, outputs (ink CSV, stats JSON),
clean shutdown (architecture notes).

Real-time set-up is shared with the operator shell (:func:`shared.realtime.interpreter_tuning`:
gc.collect + gc.freeze after start-up, a raised generation-0 threshold, a lowered GIL switch
interval; opt-in CPU affinity / SCHED_FIFO for the loop thread), restored on return.
"""

from __future__ import annotations

import asyncio
import json
import logging

from remote_daemon.config import RemoteConfig
from remote_daemon.core import RemoteCore
from remote_daemon.scene import DEFAULT_SCENE, load_scene
from shared.realtime import jsonable
from shared.shell import serve

log = logging.getLogger(__name__)


def write_outputs(core: RemoteCore, cfg: RemoteConfig) -> None:
    out = cfg.outputs
    if out.ink_csv is not None:
        core.ink.write_csv(out.ink_csv)
    if out.stats_json is not None:
        out.stats_json.parent.mkdir(parents=True, exist_ok=True)
        out.stats_json.write_text(json.dumps(jsonable(core.stats()), indent=2) + "\n")


async def run(cfg: RemoteConfig, *, ready: asyncio.Event | None = None) -> RemoteCore:
    """Run until SIGINT/SIGTERM, ``cfg.duration_s`` or an error in the loop; returns the core."""
    if not logging.getLogger().handlers:
        logging.basicConfig(level=logging.INFO, format="teleop-remote: %(message)s")
    scene = load_scene(cfg.scene_file or DEFAULT_SCENE)  # a bad scene fails before Zenoh opens
    if "controller" not in cfg.model_fields_set:
        # the daemon's default: the command pipeline and the robot in a process of their
        # own, so the 1 kHz receive/publish path never waits for them (remote_daemon.stage_proc)
        cfg = cfg.model_copy(update={"controller": "process"})
    return await serve(
        "remote",
        cfg.session,
        zenoh=cfg.zenoh,
        realtime=cfg.realtime,
        viz=cfg.viz,
        duration_s=cfg.duration_s,
        make_core=lambda t, v: RemoteCore(cfg, t, viz=v, scene=scene),
        finish=lambda core: write_outputs(core, cfg),
        ready=ready,
    )
