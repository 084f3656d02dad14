"""``teleop-bench rerun``: does Rerun logging disturb the 1 kHz loop? (spec 08 "rerun")

One run, alternating segments with logging off and on (so slow drifts of the shared machine hit
both alike): a :class:`~shared.loop.DeadlineLoop` at 1 kHz steps the real
:class:`~operator_daemon.core.OperatorCore` and :class:`~remote_daemon.core.RemoteCore`
(drawing on the moving board) over a :class:`~shared.transport.MemoryNetwork`, each core handing
its own poses, ink, force arrows and scalars to the :class:`~shared.viz.VizSink` as it does in
the daemons. "Off" is a sink with ``mode = "none"``
(the daemons' default); "on" saves to a temporary ``.rrd`` at the default decimation
(30 Hz poses, 10 Hz scalars). Target: ``period_p99_ms_logging_on`` within 10 % of ``off``.

CPU, in % of one core over each segment's loop run: ``process_cpu_pct_*`` is this process (all
its threads, user + system: what the viz costs the daemon's own process and GIL), and
``worker_cpu_pct_logging_on`` the sink's Rerun worker process (``utime + stime`` from
``/proc/<pid>/stat``), where the Rerun calls happen. ``gil_wait_*``: a probe thread standing
for Zenoh's receive-callback thread sleeps 1 ms at a time and stamps how late it runs again
(mostly its wait for the GIL: what delays a sample's arrival stamp in the daemons).
"""

from __future__ import annotations

import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from bench.load import clock_ticks_per_s, parse_stat
from bench.results import make_result, print_metrics, write_json
from shared.loop import DeadlineLoop, lower_timer_slack
from shared.viz import VizConfig, VizSink


def _worker_cpu_s(sink: VizSink) -> float:
    """CPU seconds the sink's Rerun worker has used so far (0 without a worker)."""
    pid = sink.worker_pid
    if pid is None:
        return 0.0
    try:
        own, _ = parse_stat(Path(f"/proc/{pid}/stat").read_text())
    except OSError:
        return 0.0
    return own / clock_ticks_per_s()


@dataclass(frozen=True)
class Segment:
    """One segment's figures (arrays: the start-up fifth left out)."""

    periods_ms: np.ndarray
    gil_wait_ms: np.ndarray  # how late the probe thread got the GIL back after each 1 ms sleep
    cpu_s_per_s: float  # this process, all threads, user + system
    worker_cpu_s_per_s: float  # the sink's Rerun worker process


class _GilProbe:
    """A thread that stands for Zenoh's receive-callback thread: it sleeps 1 ms and stamps
    how late it runs again, which is mostly the wait for the GIL (as a sample's arrival
    stamp would be)."""

    def __init__(self) -> None:
        self.late_ns: list[int] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="gil-probe", daemon=True)

    def _run(self) -> None:
        lower_timer_slack()
        while not self._stop.is_set():
            t0 = time.perf_counter_ns()
            time.sleep(0.001)
            self.late_ns.append(time.perf_counter_ns() - t0 - 1_000_000)

    def __enter__(self) -> _GilProbe:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def _segment(sink: VizSink, seconds: float) -> Segment:
    """Both real cores, wired to the sink exactly as the daemons wire theirs, stepped by one
    1 kHz deadline loop over an in-memory network on the real clock, beside a GIL probe."""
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
    with _GilProbe() as probe:
        cpu0, worker0, wall0 = time.process_time(), _worker_cpu_s(sink), time.monotonic()
        time.sleep(seconds)
        wall_s = time.monotonic() - wall0
        cpu_s_per_s = (time.process_time() - cpu0) / wall_s
        worker_s_per_s = (_worker_cpu_s(sink) - worker0) / wall_s
    loop.stop()
    operator.close()
    remote.close()
    if loop.error is not None:
        raise loop.error
    periods = loop.stats.periods_ms()
    late_ms = np.asarray(probe.late_ns, dtype=float) / 1e6
    return Segment(
        periods_ms=periods[len(periods) // 5 :],  # without the start-up (snapshot, twin)
        gil_wait_ms=late_ms[len(late_ms) // 5 :],
        cpu_s_per_s=cpu_s_per_s,
        worker_cpu_s_per_s=worker_s_per_s,
    )


def measure(segments: int, segment_s: float, rrd_path: Path) -> dict[str, float]:
    """Alternate ``segments`` off/on pairs of ``segment_s`` seconds each; the metrics."""
    off: list[Segment] = []
    on: list[Segment] = []
    sink_on = VizSink(VizConfig(mode="save", rrd_path=rrd_path), "bench-rerun")
    sink_off = VizSink(VizConfig(mode="none"), "bench-rerun")
    try:
        for _ in range(segments):
            off.append(_segment(sink_off, segment_s))
            on.append(_segment(sink_on, segment_s))
    finally:
        sink_on.close()
    logged, dropped = sink_on.logged, sink_on.dropped
    p_off = np.concatenate([s.periods_ms for s in off])
    p_on = np.concatenate([s.periods_ms for s in on])
    q_off = np.percentile(p_off, [50, 99, 99.9])
    q_on = np.percentile(p_on, [50, 99, 99.9])
    g_off = np.percentile(np.concatenate([s.gil_wait_ms for s in off]), [50, 99])
    g_on = np.percentile(np.concatenate([s.gil_wait_ms for s in on]), [50, 99])
    return {
        "period_p99_ms_logging_on": float(q_on[1]),
        "period_p99_ms_logging_off": float(q_off[1]),
        "period_p50_ms_logging_on": float(q_on[0]),
        "period_p50_ms_logging_off": float(q_off[0]),
        "period_p999_ms_logging_on": float(q_on[2]),
        "period_p999_ms_logging_off": float(q_off[2]),
        "period_p99_ratio_on_off": float(q_on[1] / q_off[1]),
        "gil_wait_p50_ms_logging_on": float(g_on[0]),
        "gil_wait_p50_ms_logging_off": float(g_off[0]),
        "gil_wait_p99_ms_logging_on": float(g_on[1]),
        "gil_wait_p99_ms_logging_off": float(g_off[1]),
        "process_cpu_pct_logging_on": 100.0 * float(np.mean([s.cpu_s_per_s for s in on])),
        "process_cpu_pct_logging_off": 100.0 * float(np.mean([s.cpu_s_per_s for s in off])),
        "worker_cpu_pct_logging_on": 100.0 * float(np.mean([s.worker_cpu_s_per_s for s in on])),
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
