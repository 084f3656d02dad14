"""``teleop-bench operator``: the operator daemon as a process against a remote on the same
machine — the in-daemon loop A (device sample in → force out) p50/p99 and the 1 kHz loop
period (spec 08 "loops" names: operator_rate_hz, operator_period_p99_ms,
operator_period_p999_ms, loop_a_p50_ms, loop_a_p99_ms).

The remote is ``teleop-remote run`` (the real remote daemon: simulated arm, scene, mismatch
algorithm, state monitor); with ``--standin`` the lighter stand-in of
:mod:`bench.standin_remote` (serves the snapshot, answers clock probes, publishes remote
kinematics at 1 kHz), which leaves more of a shared machine's CPU to the operator. Targets: rate ≥ 999 Hz, period p99 ≤ 1.5 ms,
p99.9 ≤ 3 ms.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Annotated

import typer

from bench.results import make_result, print_metrics, write_json
from shared.testing import loopback_endpoints


def measure(
    duration_s: float,
    session: str = "bench-operator",
    operator_args: tuple[str, ...] = (),
    standin: bool = False,
) -> tuple[dict[str, float], dict[str, object]]:
    endpoints = loopback_endpoints()
    listen = [a for e in endpoints for a in ("--listen", e)]
    connect = [a for e in endpoints for a in ("--connect", e)]
    with tempfile.TemporaryDirectory() as tmp:
        stats_path = Path(tmp) / "stats.json"
        # the stand-in prints "ready"; teleop-remote prints "running session ..."
        module, subcommand, ready = (
            ("bench.standin_remote", [], "ready")
            if standin
            else ("remote_daemon.cli", ["run"], "running session")
        )
        remote = subprocess.Popen(
            [
                sys.executable,
                "-m",
                module,
                *subcommand,
                *listen,
                "--session",
                session,
                "--duration-s",
                str(duration_s + 15),
            ],
            stdout=subprocess.PIPE,
            text=True,
        )
        try:
            assert remote.stdout is not None
            line = remote.stdout.readline()
            if ready not in line:
                raise RuntimeError(f"remote ({module}) did not start: {line!r}")
            op = subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "operator_daemon.cli",
                    "run",
                    *connect,
                    "--session",
                    session,
                    "--duration-s",
                    str(duration_s),
                    "--stats-json",
                    str(stats_path),
                    *operator_args,
                ],
                capture_output=True,
                text=True,
                timeout=duration_s + 60,
            )
            if op.returncode != 0:
                raise RuntimeError(f"teleop-operator failed ({op.returncode}): {op.stderr[-2000:]}")
            stats = json.loads(stats_path.read_text())
        finally:
            remote.terminate()
            remote.wait(timeout=10)
    period = stats.get("period", {})
    metrics = {
        "operator_rate_hz": period.get("rate_hz") or float("nan"),
        "operator_period_p50_ms": period.get("period_p50_ms") or float("nan"),
        "operator_period_p99_ms": period.get("period_p99_ms") or float("nan"),
        "operator_period_p999_ms": period.get("period_p999_ms") or float("nan"),
        "operator_period_max_ms": period.get("period_max_ms") or float("nan"),
        "operator_step_p99_us": period.get("step_p99_us") or float("nan"),
        "operator_missed": float(period.get("missed") or 0),
        "loop_a_p50_ms": stats["loop_a"]["loop_a_p50_ms"] or float("nan"),
        "loop_a_p99_ms": stats["loop_a"]["loop_a_p99_ms"] or float("nan"),
        "rtt_echo_p50_ms": stats["rtt_echo_ms"]["p50"] or float("nan"),
        "clock_probe_rtt_ms": stats["clock"]["probe_rtt_ms"],
        "alarms": float(stats["counters"]["alarms"]),
        "ink_points": float(stats["ink_points"]),
    }
    return metrics, stats


def register(app: typer.Typer) -> None:
    @app.command("operator")
    def operator_cmd(
        quick: Annotated[bool, typer.Option("--quick", help="10 s instead of 60 s.")] = False,
        duration_s: Annotated[
            float | None, typer.Option("--duration-s", help="Override the duration.")
        ] = None,
        json_path: Annotated[
            Path | None, typer.Option("--json", help="Write spec-08 JSON here.")
        ] = None,
        sched_fifo_priority: Annotated[
            int | None,
            typer.Option(
                "--sched-fifo-priority",
                help="Pass --sched-fifo-priority to teleop-operator (opt-in real-time thread).",
            ),
        ] = None,
        standin: Annotated[
            bool,
            typer.Option(
                "--standin", help="Use the light stand-in remote instead of teleop-remote run."
            ),
        ] = False,
        sched_fifo_scope: Annotated[
            str,
            typer.Option(
                "--sched-fifo-scope", help="loop or process (with --sched-fifo-priority)."
            ),
        ] = "process",
    ) -> None:
        """Operator daemon loop period and in-daemon loop A against a remote process."""
        started = time.time()
        dur = duration_s or (10.0 if quick else 60.0)
        extra: tuple[str, ...] = ()
        if sched_fifo_priority is not None:
            extra = ("--sched-fifo-priority", str(sched_fifo_priority))
            extra += ("--sched-fifo-scope", sched_fifo_scope)
        load_before = os.getloadavg()[0]
        metrics, _stats = measure(dur, operator_args=extra, standin=standin)
        result = make_result(
            "loops",
            quick=quick,
            params={
                "duration_s": dur,
                "remote": "standin" if standin else "teleop-remote",
                "suite_variant": "operator-only",
                "sched_fifo_priority": sched_fifo_priority,
                "sched_fifo_scope": sched_fifo_scope if sched_fifo_priority else None,
                "load_average_1min_before": load_before,
            },
            metrics=metrics,
        )
        print_metrics(result)
        ok = (
            metrics["operator_rate_hz"] >= 999
            and metrics["operator_period_p99_ms"] <= 1.5
            and metrics["operator_period_p999_ms"] <= 3.0
        )
        print(
            f"targets (rate ≥ 999 Hz, p99 ≤ 1.5 ms, p99.9 ≤ 3 ms): {'met' if ok else 'NOT met'} ({time.time() - started:.0f} s)"
        )
        write_json(result, json_path)
