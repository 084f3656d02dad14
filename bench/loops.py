"""``teleop-bench loops``: E1 — the software-path latencies of loops A, B and C with both
daemons live on this machine and no added delay (spec 07, spec 08 "loops").

Both daemons run as processes (:class:`bench.live.LiveSession`) drawing the pattern on the
moving board; by default the operator reaches the remote through the ``teleop-netem`` proxy
with the ``ideal`` profile (no added delay; the proxy's own forwarding cost is included —
``--direct`` connects the operator to the remote without it). Every hop is timestamped by the
daemon it happens in (exported in their ``--stats-json``):

- **A** (device → force, operator only): device sample read → force written to the device,
  each tick (``OperatorCore.loop_a_ns``, one clock).
- **B** (operator action → robot executes → observer → twin updated), from real events, one
  row per operator sample *s* the remote released while the robot followed: *s* sent
  (operator clock) → arrives at the remote → released by its jitter buffer → the first
  command stage at or after the release that uses it or a newer sample (the 250 Hz
  controller takes the newest, so the wait for it is measured: 0 … 4 ms) → the robot's own
  controller tick acting on that command (its IK; the joints move toward it from there) →
  the first remote sample published from then on that the operator's jitter buffer releases
  into the twin → twin updated. Logs: ``loop_b_released`` (remote core), ``loop_b_commands``
  and ``loop_b_executed`` (the remote's command stage, remote_daemon.stage) and the
  operator's ``twin_in_rows``. The total is on the operator clock alone; the network hops
  are split with the clock-probe offset. Reported as mean (compared with the published mean)
  and p50 / p95 / p99.
- **C** (object moves → robot controller sees it, remote only), from real events: every
  world step that moved an object while the controller was acting (the remote core's
  ``world_log``: the scene's motion law evaluated at that tick) → the first command stage
  acting on an observation that shows it (the stage's ``uses_log``): the measurement delay
  plus the wait for the next 250 Hz command stage (``RemoteCore.loop_c_ns()``).

Rows: one per loop ``{"loop": "A"|"B"|"C", "latencies_ms": [...], "p50_ms", "p95_ms",
"p99_ms", "count"}`` (at most 2000 values each, spread evenly over the run, for CDFs) and one
per loop-B hop. ``--jitter both`` (the default) also runs a second session with both jitter
buffers in passthrough mode (the spec's "configurable down to zero") and reports its loop B
as ``loop_b_passthrough_p50_ms`` / ``_p95_ms`` / ``_p99_ms`` and its hops as
``loop_b_passthrough_<hop>_p50_ms`` (rows labelled ``"jitter": "passthrough"``); ``--jitter
adaptive`` or ``--jitter passthrough`` runs only that one. ``--operator-only`` runs the older operator-loop measurement
(:func:`bench.operator.measure`: the operator against the remote, no drawing).
"""

from __future__ import annotations

import datetime as _dt
import math
import time
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from bench.results import make_result, print_metrics, write_json

SAMPLE_VALUES = 2000
MAX_JOIN_GAP_NS = 50_000_000  # a command with no twin input within 50 ms is not counted
HOPS = (
    ("op_send_to_remote_arrival", "operator sample sent → arrives at the remote (network)"),
    ("remote_jitter", "remote arrival → remote jitter-buffer release"),
    ("remote_to_command", "remote release → the first command stage that uses it (250 Hz)"),
    ("command_to_robot", "command → the robot's controller tick acting on it (its IK)"),
    (
        "remote_publish_to_op_arrival",
        "robot acting → the first remote sample from then on arrives at the operator (network)",
    ),
    ("operator_jitter_to_twin", "operator arrival → jitter release → twin updated"),
)


def _pcts(values: np.ndarray) -> dict[str, float]:
    if len(values) == 0:
        return {"p50_ms": math.nan, "p95_ms": math.nan, "p99_ms": math.nan}
    p50, p95, p99 = np.percentile(values, [50, 95, 99])
    return {"p50_ms": float(p50), "p95_ms": float(p95), "p99_ms": float(p99)}


def _spread(values: np.ndarray, n: int = SAMPLE_VALUES) -> list[float]:
    if len(values) > n:
        values = values[np.linspace(0, len(values) - 1, n).astype(np.int64)]
    return [round(float(v), 4) for v in values]


def _first_at_or_after(
    times: np.ndarray, seqs: np.ndarray, t: np.ndarray, seq: np.ndarray
) -> np.ndarray:
    """For each (t[i], seq[i]): the index of the first row of the time-sorted log with
    ``times >= t[i]`` and ``seqs >= seq[i]`` (the first controller use of a sample is the first
    tick at or after its release that acts on it or on a newer one), or -1."""
    # the running maximum of the seqs makes "first row from j on with seq >= s" a search
    run_max = np.maximum.accumulate(seqs) if len(seqs) else seqs
    out = np.full(len(t), -1, dtype=np.int64)
    j0 = np.searchsorted(times, t, side="left")
    for i in range(len(t)):
        j = int(j0[i])
        if j >= len(times):
            continue
        # the first k >= j with run_max[k] >= seq[i] (run_max is non-decreasing)
        k = int(np.searchsorted(run_max, seq[i], side="left"))
        k = max(k, j)
        while k < len(times) and seqs[k] < seq[i]:
            k += 1
        if k < len(times):
            out[i] = k
    return out


def loop_b_hops(
    operator_stats: dict[str, Any], remote_stats: dict[str, Any]
) -> dict[str, np.ndarray]:
    """Loop B per operator sample the remote released (while the robot followed: one held by
    the watchdog or a disengaged operator is never commanded), from real events: its send, arrival
    and release; the first command stage at or after the release that uses it (or a newer
    sample: the controller takes the newest); the robot's first controller tick acting on that
    command; the first remote sample published from then on that the operator's twin takes.
    Every hop and the total, in ms (remote times mapped to the operator clock with the clock
    probes' offset)."""
    empty = {k: np.zeros(0) for k, _ in HOPS} | {"total": np.zeros(0)}
    if not remote_stats.get("loop_b_released"):
        return empty
    rel = np.asarray(remote_stats["loop_b_released"], dtype=np.int64)
    if rel.shape[1] > 4:  # samples released while the robot was held are never commanded
        rel = rel[rel[:, 4] == 0][:, :4]
    cmd = np.asarray(remote_stats.get("loop_b_commands") or [], dtype=np.int64).reshape(-1, 2)
    exe = np.asarray(remote_stats.get("loop_b_executed") or [], dtype=np.int64).reshape(-1, 2)
    op = np.asarray(operator_stats.get("twin_in_rows") or [], dtype=np.int64).reshape(-1, 3)
    if len(rel) == 0 or len(cmd) == 0 or len(exe) == 0 or len(op) == 0:
        return empty
    # sequence numbers wrap at 2^32: unwrap each log against its own first row
    base = int(rel[0, 0])

    def unwrap(seq: np.ndarray) -> np.ndarray:
        d = (seq - base) % (1 << 32)
        return np.where(d >= 1 << 31, d - (1 << 32), d)

    cmd = cmd[np.argsort(cmd[:, 1], kind="stable")]
    exe = exe[np.argsort(exe[:, 1], kind="stable")]
    op = op[np.argsort(op[:, 0], kind="stable")]
    s_rel = unwrap(rel[:, 0])
    ic = _first_at_or_after(cmd[:, 1], unwrap(cmd[:, 0]), rel[:, 3], s_rel)
    ok = ic >= 0
    ie = np.full(len(rel), -1, dtype=np.int64)
    ie[ok] = _first_at_or_after(exe[:, 1], unwrap(exe[:, 0]), cmd[ic[ok], 1], s_rel[ok])
    ok &= ie >= 0
    r, ic, ie = rel[ok], ic[ok], ie[ok]
    t_cmd, t_exe = cmd[ic, 1], exe[ie, 1]
    j = np.searchsorted(op[:, 0], t_exe, side="left")
    ok = j < len(op)
    j = np.where(ok, j, 0)
    ok &= (op[j, 0] - t_exe) <= MAX_JOIN_GAP_NS
    if not ok.any():
        return empty
    r, t_cmd, t_exe, o = r[ok], t_cmd[ok], t_exe[ok], op[j[ok]]
    offset_ns = float(operator_stats.get("clock", {}).get("offset_ms") or 0.0) * 1e6
    op_send, r_arr, r_rel = r[:, 1], r[:, 2], r[:, 3]
    o_arr, o_twin = o[:, 1], o[:, 2]
    return {
        "op_send_to_remote_arrival": (r_arr - offset_ns - op_send) / 1e6,
        "remote_jitter": (r_rel - r_arr) / 1e6,
        "remote_to_command": (t_cmd - r_rel) / 1e6,
        "command_to_robot": (t_exe - t_cmd) / 1e6,
        "remote_publish_to_op_arrival": (o_arr - (t_exe - offset_ns)) / 1e6,
        "operator_jitter_to_twin": (o_twin - o_arr) / 1e6,
        "total": (o_twin - op_send) / 1e6,
    }


def analyse(
    operator_stats: dict[str, Any], remote_stats: dict[str, Any]
) -> tuple[dict[str, float], list[dict[str, Any]]]:
    """Spec-08 "loops" metrics and rows from the two daemons' stats JSONs."""
    a = np.asarray(operator_stats.get("loop_a_sample_ms") or [], dtype=float)
    c = np.asarray(remote_stats.get("loop_c_ms", {}).get("sample") or [], dtype=float)
    hops = loop_b_hops(operator_stats, remote_stats)
    b = hops["total"]
    rows: list[dict[str, Any]] = []
    metrics: dict[str, float] = {}
    for name, values in (("A", a), ("B", b), ("C", c)):
        pc = _pcts(values)
        rows.append({"loop": name, "count": len(values), **pc, "latencies_ms": _spread(values)})
        low = name.lower()
        metrics[f"loop_{low}_p50_ms"] = pc["p50_ms"]
        metrics[f"loop_{low}_p95_ms"] = pc["p95_ms"]
        metrics[f"loop_{low}_p99_ms"] = pc["p99_ms"]
        metrics[f"loop_{low}_count"] = float(len(values))
        metrics[f"loop_{low}_mean_ms"] = float(values.mean()) if len(values) else math.nan
    # loop A over the whole run (the sample is spread over it; these use every tick)
    la = operator_stats.get("loop_a", {})
    if la.get("loop_a_p50_ms") is not None:
        metrics["loop_a_p50_ms"] = float(la["loop_a_p50_ms"])
        metrics["loop_a_p99_ms"] = float(la["loop_a_p99_ms"])
    for key, what in HOPS:
        pc = _pcts(hops[key])
        rows.append({"loop": "B", "hop": key, "what": what, "count": len(hops[key]), **pc})
        metrics[f"loop_b_{key}_p50_ms"] = pc["p50_ms"]
    op_p = operator_stats.get("period") or {}
    rem_p = remote_stats.get("period") or {}
    nan = math.nan
    metrics.update(
        {
            "operator_rate_hz": float(op_p.get("rate_hz") or nan),
            "operator_period_p99_ms": float(op_p.get("period_p99_ms") or nan),
            "operator_period_p999_ms": float(op_p.get("period_p999_ms") or nan),
            "remote_rate_hz": float(rem_p.get("rate_hz") or nan),
            "remote_period_p99_ms": float(rem_p.get("period_p99_ms") or nan),
            "remote_period_p999_ms": float(rem_p.get("period_p999_ms") or nan),
            "clock_offset_ms": float(operator_stats.get("clock", {}).get("offset_ms") or nan),
            "clock_probe_rtt_ms": float(operator_stats.get("clock", {}).get("probe_rtt_ms") or nan),
            "rtt_echo_p50_ms": float(operator_stats.get("rtt_echo_ms", {}).get("p50") or nan),
        }
    )
    return metrics, rows


def measure_live(
    duration_s: float,
    *,
    direct: bool = False,
    profile: str = "ideal",
    jitter_mode: str | None = None,
) -> tuple[dict[str, float], list[dict[str, Any]], dict[str, Any]]:
    """Run both daemons live for ``duration_s`` (the drawing task) and analyse them;
    ``jitter_mode`` overrides both daemons' jitter-buffer mode (None: their configs)."""
    from bench.conditions import BoardMotion
    from bench.live import LiveOptions, LiveSession

    opts = LiveOptions(
        profile=profile,
        duration_s=duration_s,
        board=BoardMotion(),
        session="bench-loops",
        direct=direct,
        jitter_mode=jitter_mode,
    )
    with LiveSession(opts) as live:
        live.wait_operator()
        live.stop()
        res = live.result()
    metrics, rows = analyse(res.operator_stats, res.remote_stats)
    metrics["wall_s"] = res.wall_s
    proxy = res.proxy_stats or {}
    return metrics, rows, proxy


def register(app: typer.Typer) -> None:
    @app.command("loops")
    def loops_cmd(
        quick: Annotated[bool, typer.Option("--quick", help="12 s instead of 30 s.")] = False,
        duration_s: Annotated[
            float | None, typer.Option("--duration-s", help="Override the duration.")
        ] = None,
        direct: Annotated[
            bool, typer.Option("--direct", help="Operator → remote without the ideal proxy.")
        ] = False,
        operator_only: Annotated[
            bool,
            typer.Option(
                "--operator-only", help="Only the operator loop (bench.operator.measure)."
            ),
        ] = False,
        json_path: Annotated[
            Path | None, typer.Option("--json", help="Write spec-08 JSON here.")
        ] = None,
        jitter: Annotated[
            str,
            typer.Option(
                "--jitter",
                help="both: the configured (adaptive) buffers, then a second run with both "
                "in passthrough; adaptive / passthrough: only that run.",
            ),
        ] = "both",
    ) -> None:
        """E1: loops A, B, C with both daemons live, no added delay (p50/p95/p99 and CDF rows)."""
        started = _dt.datetime.now(_dt.UTC)
        t0 = time.monotonic()
        dur = duration_s or (12.0 if quick else 30.0)
        rows: list[dict[str, Any]] = []
        if operator_only:
            from bench.operator import measure

            metrics, _ = measure(dur)
            path = "operator-only (teleop-remote, direct)"
        else:
            if jitter not in ("both", "adaptive", "passthrough"):
                raise typer.BadParameter(
                    f"--jitter must be both, adaptive or passthrough: {jitter}"
                )
            metrics, rows = {}, []
            if jitter in ("both", "adaptive"):
                metrics, rows, _proxy = measure_live(dur, direct=direct)
            if jitter in ("both", "passthrough"):
                pm, prow, _proxy = measure_live(dur, direct=direct, jitter_mode="passthrough")
                metrics.update(passthrough_metrics(pm))
                rows += [{**r, "jitter": "passthrough"} for r in prow if r.get("loop") == "B"]
                if jitter == "passthrough":
                    metrics.update(pm)
            path = "direct" if direct else "through teleop-netem proxy, profile ideal"
            path += f"; jitter buffers: {jitter}"
        result = make_result(
            "loops",
            quick=quick,
            params={"duration_s": dur, "path": path, "task": "drawing on the moving board"},
            metrics=metrics,
            rows=rows,
            started_at=started,
        )
        print_metrics(result)
        for line in targets(metrics):
            typer.echo(line)
        typer.echo(f"({time.monotonic() - t0:.0f} s, {path})")
        write_json(result, json_path)


def passthrough_metrics(metrics: dict[str, float]) -> dict[str, float]:
    """Loop B (total and hops) of a passthrough run, renamed ``loop_b_passthrough_*``, and
    that run's loop rates."""
    out = {
        "loop_b_passthrough" + k[len("loop_b") :]: v
        for k, v in metrics.items()
        if k.startswith("loop_b_")
    }
    for k in ("remote_rate_hz", "remote_period_p99_ms", "operator_period_p99_ms"):
        out[f"passthrough_{k}"] = metrics.get(k, math.nan)
    return out


def targets(metrics: dict[str, float]) -> list[str]:
    out = []
    for key, bound in (
        ("loop_b_p50_ms", 7.36),
        ("loop_b_passthrough_p50_ms", 7.36),
        ("loop_c_p50_ms", 5.12),
    ):
        if key not in metrics:
            continue
        v = metrics[key]
        ok = v <= bound
        out.append(f"{key} = {v:.3f} ms (published mean {bound} ms) → {'met' if ok else 'MISSED'}")
    return out
