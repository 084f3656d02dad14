"""``teleop-bench rerun``: does Rerun logging disturb the 1 kHz loop? (spec 08 "rerun")

One run, alternating segments with logging off and on (so slow drifts of the shared machine hit
both alike): a :class:`~shared.loop.DeadlineLoop` at 1 kHz steps the real
:class:`~operator_daemon.core.OperatorCore` and :class:`~remote_daemon.core.RemoteCore`
(drawing on the moving board) over a :class:`~shared.transport.MemoryNetwork`, each core handing
its own poses, ink, force arrows and scalars to the :class:`~shared.viz.VizSink` as it does in
the daemons. "Off" is a sink with ``mode = "none"``
(the daemons' default); "on" saves to a temporary ``.rrd`` at the default decimation
(30 Hz poses, 10 Hz scalars). Target: ``period_p99_ms_logging_on`` within 10 % of ``off``.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from bench.results import make_result, print_metrics, write_json
from shared.loop import DeadlineLoop
from shared.viz import VizConfig, VizSink


def _segment(sink: VizSink, seconds: float) -> np.ndarray:
    """Both real cores, wired to the sink exactly as the daemons wire theirs, stepped by one
    1 kHz deadline loop over an in-memory network on the real clock."""
    from operator_daemon.config import OperatorConfig
    from operator_daemon.core import OperatorCore
    from remote_daemon.config import RemoteConfig
    from remote_daemon.core import RemoteCore
    from shared.transport import MemoryNetwork

    net = MemoryNetwork(clock=time.monotonic_ns)
    viz = sink if sink.enabled else None
    remote = RemoteCore(RemoteConfig(session="bench-rerun"), net.node("remote"), viz=viz)
    operator = OperatorCore(OperatorConfig(session="bench-rerun"), net.node("operator"), viz=viz)

    def step(now_ns: int) -> None:
        net.deliver_due(now_ns)
        remote.tick(now_ns)
        operator.tick(now_ns)

    loop = DeadlineLoop(1_000_000, step)
    loop.start("bench-rerun")
    time.sleep(seconds)
    loop.stop()
    operator.close()
    remote.close()
    if loop.error is not None:
        raise loop.error
    periods = loop.stats.periods_ms()
    return periods[len(periods) // 5 :]  # leave out the start-up (snapshot, twin build)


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
        quick: Annotated[bool, typer.Option(help="6 s instead of 24 s per mode")] = False,
        json_path: Annotated[Path | None, typer.Option("--json", help="spec-08 JSON file")] = None,
    ) -> None:
        """Loop-period p99 of the operator core at 1 kHz with Rerun logging off and on."""
        segments, segment_s = (2, 3.0) if quick else (4, 6.0)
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
                "step": "OperatorCore.tick + RemoteCore.tick over MemoryNetwork, their own VizSink hand-off",
            },
            metrics=metrics,
        )
        print_metrics(result)
        ratio = metrics["period_p99_ratio_on_off"]
        typer.echo(f"p99 on/off = {ratio:.3f} ({'within' if ratio <= 1.10 else 'OVER'} 10 %)")
        write_json(result, json_path)
