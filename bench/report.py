"""``teleop-bench report``: run the suites and regenerate ``docs/RESULTS.md`` with figures.

Each suite runs as its own ``teleop-bench SUITE --json docs/results/SUITE.json`` process (so a
suite that fails is reported as failed, not silently left out), then this module renders the
Markdown tables and PNG figures from those JSON files alone. ``docs/RESULTS.md`` is never
edited by hand: re-run ``teleop-bench report`` (``--from-json`` re-renders without re-running).
"""

from __future__ import annotations

import json
import math
import shlex
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import typer

from bench.results import git_commit, machine

# suite -> extra flags for the report run (E1–E6 of spec 07 plus the transport/rerun suites)
REPORT_SUITES: dict[str, list[str]] = {
    "transport": [],
    "netem": [],
    "loops": [],
    "drawing": ["--loss", "10,25,50", "--loss-model", "bernoulli,gilbert-elliott"],
    "monitor": [],
    "rerun": [],
    "operator": [],
}

TARGETS: dict[str, list[tuple[str, str, float, str]]] = {
    # suite: (metric, comparison, bound, what) — checked and printed, never hidden
    "netem": [
        ("ideal_added_p50_us", "<=", 100.0, "proxy adds ≤ 100 µs p50 (ideal)"),
        ("ideal_added_p99_us", "<=", 500.0, "proxy adds ≤ 500 µs p99 (ideal)"),
    ],
    "loops": [
        ("loop_b_p50_ms", "<=", 7.36, "loop B p50 below the published 7.36 ms"),
        ("loop_b_passthrough_p50_ms", "<=", 7.36, "loop B p50 (jitter buffers passthrough)"),
        ("loop_c_p50_ms", "<=", 5.12, "loop C p50 below the published 5.12 ms"),
    ],
    "operator": [
        ("operator_rate_hz", ">=", 999.0, "operator loop ≥ 999 Hz (60 s, real remote)"),
        ("operator_period_p99_ms", "<=", 1.5, "operator period p99 ≤ 1.5 ms"),
        ("operator_period_p999_ms", "<=", 3.0, "operator period p99.9 ≤ 3 ms"),
    ],
    "monitor": [
        ("monitor_contacts", "<=", 0.0, "no contact at any speed"),
        ("monitor_min_distance_m", ">=", 0.005, "minimum distance ≥ the 5 mm hard stop"),
        ("monitor_min_abs_det", ">=", 0.001, "|det J| never below the configured floor"),
    ],
    "rerun": [
        ("period_p99_ratio_on_off", "<=", 1.10, "period p99 with logging within 10 % of without"),
    ],
    "transport": [
        ("zenoh_over_udp_p50_ratio", "<=", 3.0, "Zenoh p50 ≤ 3 × raw UDP p50"),
        ("zenoh_oneway_p99_us", "<=", 1500.0, "Zenoh p99 ≤ 1.5 ms"),
        ("burst_p99_increase_us", "<=", 1000.0, "5 MB mesh raises kinematic p99 by ≤ 1 ms"),
        ("burst_mesh_bytes_lost", "<=", 0.0, "no mesh byte lost"),
        ("sample_bytes_1obj", "<=", 64.0, "1-object sample ≤ 64 B"),
    ],
}


def _run_suite(suite: str, out_dir: Path, quick: bool, log: Path) -> tuple[bool, float, str]:
    cmd = [sys.executable, "-m", "bench", suite, "--json", str(out_dir / f"{suite}.json")]
    if quick:
        cmd.append("--quick")
    cmd += REPORT_SUITES.get(suite, [])
    if suite == "drawing":
        cmd += ["--figures", str(out_dir.parent / "figures")]
    started = time.monotonic()
    with log.open("a") as fh:
        fh.write(f"$ {shlex.join(cmd)}\n")
        fh.flush()
        proc = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT, check=False)
    return proc.returncode == 0, time.monotonic() - started, shlex.join(cmd[3:])


# the columns shown per suite (the JSON keeps every field)
COLUMNS: dict[str, list[str]] = {
    "drawing": [
        "mode",
        "network_delay_ms",
        "measurement_delay_ms",
        "algorithm",
        "loss_pct",
        "loss_model",
        "mean_error_mm",
        "max_error_mm",
        "coverage_2mm_pct",
        "false_contact_mm",
        "lost_contact_mm",
        "pattern_error_mm",
        "force_mean_n",
        "force_peak_n",
    ],
}


def _row_checks(suite: str, rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Targets that are judged on rows rather than on one metric."""
    if suite == "drawing":
        from bench.drawing import check_targets

        return [f"- {line}" for line in check_targets(rows)]
    return []


def _relational_checks(suite: str, metrics: Mapping[str, Any]) -> list[str]:
    if suite == "monitor" and "slide_time_s" in metrics:
        ok = (metrics["slide_time_s"] or math.inf) < (metrics.get("slide_time_baseline_s") or 0)
        return [
            f"- sliding 0.2 m along the wall: {_fmt(metrics['slide_time_s'])} s vs baseline "
            f"{_fmt(metrics.get('slide_time_baseline_s'))} s → **{'met' if ok else 'MISSED'}**"
        ]
    return []


def _fmt(value: Any) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if math.isnan(value):
            return "–"
        return f"{value:.3g}" if abs(value) < 1000 else f"{value:.0f}"
    if value is None:
        return "–"
    return str(value)


def _table(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    if not rows:
        return []
    cols = list(rows[0].keys())
    for row in rows[1:]:
        cols += [c for c in row if c not in cols]
    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in rows:
        out.append("| " + " | ".join(_fmt(row.get(c)) for c in cols) + " |")
    return out


def _check(metrics: Mapping[str, Any], suite: str) -> list[str]:
    lines = []
    for metric, op, bound, what in TARGETS.get(suite, []):
        value = metrics.get(metric)
        if value is None:
            lines.append(f"- {what}: **not measured** (`{metric}` missing)")
            continue
        ok = value <= bound if op == "<=" else value >= bound
        lines.append(f"- {what}: {_fmt(value)} → **{'met' if ok else 'MISSED'}**")
    return lines


def _figures(suite: str, result: Mapping[str, Any], fig_dir: Path, stamp: str) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result.get("rows") or []
    made: list[str] = []
    if suite == "drawing" and rows:
        fig, ax = plt.subplots(figsize=(7, 4))
        groups: dict[tuple[Any, Any], list[Mapping[str, Any]]] = {}
        for r in rows:
            if r.get("loss_pct", 0) == 0 and r.get("mode", "sim") == "sim":
                groups.setdefault((r["algorithm"], r["measurement_delay_ms"]), []).append(r)
        for (alg, md), rs in sorted(groups.items(), key=lambda kv: (not kv[0][0], kv[0][1])):
            rs = sorted(rs, key=lambda r: r["network_delay_ms"])
            ax.plot(
                [r["network_delay_ms"] for r in rs],
                [r["mean_error_mm"] for r in rs],
                marker="o",
                linestyle="-" if alg else "--",
                label=f"algorithm {'on' if alg else 'off'}, measurement delay {md} ms",
            )
        ax.set_xlabel("added one-way network delay (ms)")
        ax.set_ylabel("mean ink error, board frame (mm)")
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
        ax.set_title("E2: drawing error vs network delay", fontsize=10)
        fig.text(0.01, 0.01, stamp, fontsize=6)
        path = fig_dir / "drawing_error_vs_delay.png"
        fig.tight_layout(rect=(0, 0.03, 1, 1))
        fig.savefig(path, dpi=110)
        plt.close(fig)
        made.append(path.name)
    if suite == "netem" and rows:
        fig, ax = plt.subplots(figsize=(7, 3.5))
        labels = [f"{r['profile']}\n{r['size_bytes']} B" for r in rows]
        ax.bar(range(len(rows)), [r["rtt_mean_ms"] for r in rows], label="mean")
        ax.scatter(
            range(len(rows)), [r["rtt_p99_ms"] for r in rows], color="k", label="p99", zorder=3
        )
        ax.set_xticks(range(len(rows)), labels, fontsize=7)
        ax.set_ylabel("RTT through the emulator (ms)")
        ax.legend(fontsize=7)
        ax.set_title("E3: RTT per profile and packet size", fontsize=10)
        fig.text(0.01, 0.01, stamp, fontsize=6)
        path = fig_dir / "netem_rtt.png"
        fig.tight_layout(rect=(0, 0.04, 1, 1))
        fig.savefig(path, dpi=110)
        plt.close(fig)
        made.append(path.name)
    if suite == "loops":
        cdfs = {r["loop"]: r["latencies_ms"] for r in rows if "latencies_ms" in r}
        if cdfs:
            fig, ax = plt.subplots(figsize=(7, 3.5))
            for name, vals in sorted(cdfs.items()):
                vals = sorted(vals)
                n = len(vals)
                ax.plot(vals, [(i + 1) / n for i in range(n)], label=f"loop {name}")
            ax.set_xlabel("latency (ms)")
            ax.set_ylabel("CDF")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7)
            ax.set_title("E1: software-path loop latencies", fontsize=10)
            fig.text(0.01, 0.01, stamp, fontsize=6)
            path = fig_dir / "loops_cdf.png"
            fig.tight_layout(rect=(0, 0.04, 1, 1))
            fig.savefig(path, dpi=110)
            plt.close(fig)
            made.append(path.name)
    return made


def render(docs: Path, runs: Mapping[str, tuple[bool, float, str]] | None = None) -> Path:
    """Write ``docs/RESULTS.md`` from ``docs/results/*.json``."""
    results_dir = docs / "results"
    fig_dir = docs / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    commit = git_commit() or "unknown"
    mach = machine()
    lines = [
        "# Results",
        "",
        "Generated by `teleop-bench report` — do not edit by hand. "
        f"Commit `{commit[:12]}`, machine: {mach['cpus']} CPUs, Python {mach['python']}, "
        f"{mach['platform']}.",
        "",
        "Timings on a shared 2-core machine are noisy: read medians and ratios, not single "
        "numbers. Every baseline is measured in the same run as what it is compared with.",
        "",
    ]
    for suite in REPORT_SUITES:
        path = results_dir / f"{suite}.json"
        run = (runs or {}).get(suite)
        lines.append(f"## {suite}")
        lines.append("")
        if run is not None:
            ok, seconds, cmd = run
            lines.append(
                f"Command: `teleop-bench {cmd}` ({seconds:.0f} s, {'ok' if ok else 'FAILED'})"
            )
            lines.append("")
        if not path.exists():
            lines += [
                "No result: the suite did not produce a JSON file (see docs/results/report.log).",
                "",
            ]
            continue
        result = json.loads(path.read_text())
        stamp = (
            f"teleop-bench {suite}{' --quick' if result.get('quick') else ''} · commit "
            f"{(result.get('commit') or 'unknown')[:12]} · {result['machine'].get('cpus')} CPUs "
            f"{result['machine'].get('platform', '')} · {result.get('started_at')}"
        )
        lines.append(
            f"Started {result.get('started_at')}, quick={result.get('quick')}, "
            f"params: `{json.dumps(result.get('params', {}))}`"
        )
        lines.append("")
        checks = (
            _check(result.get("metrics", {}), suite)
            + _row_checks(suite, result.get("rows", []))
            + _relational_checks(suite, result.get("metrics", {}))
        )
        if checks:
            lines += ["Targets:", "", *checks, ""]
        metrics = result.get("metrics", {})
        if metrics:
            lines += ["| metric | value |", "|---|---|"]
            lines += [f"| `{k}` | {_fmt(v)} |" for k, v in metrics.items()]
            lines.append("")
        cols = COLUMNS.get(suite)
        rows = [
            {
                k: v
                for k, v in r.items()
                if not isinstance(v, list | dict) and (cols is None or k in cols)
            }
            for r in result.get("rows", [])
        ]
        if rows:
            lines += _table(rows)
            lines.append("")
        for fig in _figures(suite, result, fig_dir, stamp):
            lines += [f"![{suite}](figures/{fig})", ""]
        drawings = sorted(fig_dir.glob("drawing_*.png")) if suite == "drawing" else []
        for fig_path in drawings:
            if fig_path.name != "drawing_error_vs_delay.png":
                lines += [f"![{fig_path.stem}](figures/{fig_path.name})", ""]
    out = docs / "RESULTS.md"
    out.write_text("\n".join(lines) + "\n")
    return out


def register(app: typer.Typer) -> None:
    @app.command("report")
    def report(
        quick: bool = typer.Option(False, "--quick", help="run every suite in its quick form"),
        docs: Path = typer.Option(Path("docs"), help="where RESULTS.md, results/ and figures/ go"),
        only: list[str] = typer.Option([], "--only", help="run only these suites (repeatable)"),
        from_json: bool = typer.Option(
            False, "--from-json", help="do not run anything; re-render from docs/results/*.json"
        ),
    ) -> None:
        """Run E1–E6 (transport, netem, loops, drawing, monitor, rerun) and regenerate
        docs/RESULTS.md with tables and PNG figures."""
        results_dir = docs / "results"
        results_dir.mkdir(parents=True, exist_ok=True)
        runs: dict[str, tuple[bool, float, str]] = {}
        if not from_json:
            log = results_dir / "report.log"
            log.write_text("")
            for suite in only or list(REPORT_SUITES):
                typer.echo(f"running {suite} …")
                runs[suite] = _run_suite(suite, results_dir, quick, log)
                ok, seconds, _ = runs[suite]
                typer.echo(f"  {suite}: {'ok' if ok else 'FAILED'} in {seconds:.0f} s")
        runs_file = results_dir / "runs.json"
        known: dict[str, Any] = json.loads(runs_file.read_text()) if runs_file.exists() else {}
        known.update({k: list(v) for k, v in runs.items()})
        runs_file.write_text(json.dumps(known, indent=2) + "\n")
        out = render(docs, {k: (bool(v[0]), float(v[1]), str(v[2])) for k, v in known.items()})
        typer.echo(f"wrote {out}")
