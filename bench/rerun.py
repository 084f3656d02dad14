"""``teleop-bench rerun``: does Rerun logging disturb the 1 kHz loop? (spec 08 "rerun")

One run, alternating segments with logging off and on (so slow drifts of the shared machine hit
both alike): a :class:`~shared.loop.DeadlineLoop` at 1 kHz runs the real
:class:`~operator_daemon.core.OperatorCore` on a :class:`~shared.transport.MemoryNetwork` node
plus the :class:`~shared.viz.VizSink` calls a core makes per tick (two object poses, device
point, proxy, force arrow, one ink point, six scalars). "Off" is a sink with ``mode = "none"``
(the daemons' default); "on" saves to a temporary ``.rrd`` at the default decimation
(30 Hz poses, 10 Hz scalars). Target: ``period_p99_ms_logging_on`` within 10 % of ``off``.
"""

from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from bench.results import make_result, print_metrics, write_json
from shared.loop import DeadlineLoop
from shared.viz import VizConfig, VizSink


def _viz_calls(sink: VizSink, now_ns: int) -> None:
    t = now_ns * 1e-9
    slide = 0.05 * math.sin(t)
    pen = (0.04 * math.cos(t), 0.04 * math.sin(t), 0.005)
    device = (0.35 + pen[0], slide + pen[1], 0.043)
    sink.object_pose("operator", 1, "table", (0.35, 0.0, -0.02), (0.0, 0.0, 0.0, 1.0), now_ns)
    sink.object_pose("operator", 2, "whiteboard", (0.35, slide, 0.04), (0.0, 0.0, 0.0, 1.0), now_ns)
    sink.point("operator/device", device, now_ns)
    sink.point("operator/proxy", (device[0], device[1], 0.045), now_ns)
    sink.arrow("operator/force", device, (0.0, 0.0, 0.05), now_ns)
    sink.ink("operator", pen, now_ns, object_id=2)
    sink.scalar("operator/rtt_ms", 20.0, now_ns)
    sink.scalar("operator/oneway_delay_ms", 10.0, now_ns)
    sink.scalar("operator/clock_offset_ms", 0.1, now_ns)
    sink.scalar("operator/jitter_depth_ms", 8.0, now_ns)
    sink.scalar("operator/loop_period_ms", 1.0, now_ns)
    sink.scalar("operator/twin_error_mm", 0.5, now_ns)


def _segment(sink: VizSink, seconds: float) -> np.ndarray:
    from operator_daemon.config import OperatorConfig
    from operator_daemon.core import OperatorCore
    from shared.transport import MemoryNetwork

    net = MemoryNetwork()
    core = OperatorCore(OperatorConfig(session="bench-rerun"), net.node("operator"))

    def step(now_ns: int) -> None:
        core.tick(now_ns)
        _viz_calls(sink, now_ns)

    loop = DeadlineLoop(1_000_000, step)
    loop.start("bench-rerun")
    time.sleep(seconds)
    loop.stop()
    core.close()
    if loop.error is not None:
        raise loop.error
    return loop.stats.periods_ms()


def measure(segments: int, segment_s: float, rrd_path: Path) -> dict[str, float]:
    """Alternate ``segments`` off/on pairs of ``segment_s`` seconds each; the metrics."""
    off: list[np.ndarray] = []
    on: list[np.ndarray] = []
    logged = dropped = 0
    sink_on = VizSink(VizConfig(mode="save", rrd_path=rrd_path), "bench-rerun")
    sink_off = VizSink(VizConfig(mode="none"), "bench-rerun")
    try:
        for _ in range(segments):
            off.append(_segment(sink_off, segment_s))
            on.append(_segment(sink_on, segment_s))
    finally:
        sink_on.close()
    logged, dropped = sink_on.logged, sink_on.dropped
    p_off, p_on = np.concatenate(off), np.concatenate(on)
    q_off = np.percentile(p_off, [50, 99, 99.9])
    q_on = np.percentile(p_on, [50, 99, 99.9])
    return {
        "period_p99_ms_logging_on": float(q_on[1]),
        "period_p99_ms_logging_off": float(q_off[1]),
        "period_p50_ms_logging_on": float(q_on[0]),
        "period_p50_ms_logging_off": float(q_off[0]),
        "period_p999_ms_logging_on": float(q_on[2]),
        "period_p999_ms_logging_off": float(q_off[2]),
        "period_p99_ratio_on_off": float(q_on[1] / q_off[1]),
        "rate_hz_logging_on": float(1e3 / p_on.mean()),
        "rate_hz_logging_off": float(1e3 / p_off.mean()),
        "items_logged": float(logged),
        "items_dropped": float(dropped),
        "rrd_bytes": float(rrd_path.stat().st_size) if rrd_path.exists() else 0.0,
    }


def register(app: typer.Typer) -> None:
    @app.command("rerun")
    def rerun_cmd(
        quick: Annotated[bool, typer.Option(help="4 s instead of 20 s per mode")] = False,
        json_path: Annotated[Path | None, typer.Option("--json", help="spec-08 JSON file")] = None,
    ) -> None:
        """Loop-period p99 of the operator core at 1 kHz with Rerun logging off and on."""
        segments, segment_s = (2, 2.0) if quick else (4, 5.0)
        with tempfile.TemporaryDirectory(prefix="bench-rerun-") as tmp:
            metrics = measure(segments, segment_s, Path(tmp) / "bench.rrd")
        result = make_result(
            "rerun",
            quick=quick,
            params={
                "rate_hz": 1000,
                "segments_per_mode": segments,
                "segment_s": segment_s,
                "pose_rate_hz": VizConfig().pose_rate_hz,
                "scalar_rate_hz": VizConfig().scalar_rate_hz,
                "step": "OperatorCore.tick on MemoryNetwork + 12 VizSink calls",
            },
            metrics=metrics,
        )
        print_metrics(result)
        ratio = metrics["period_p99_ratio_on_off"]
        typer.echo(f"p99 on/off = {ratio:.3f} ({'within' if ratio <= 1.10 else 'OVER'} 10 %)")
        write_json(result, json_path)
