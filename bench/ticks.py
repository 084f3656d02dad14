"""``teleop-bench ticks``: each daemon's loop rate, tick duration and CPU in the demo set-up.

Runs the demo's live session (:func:`bench.demo.demo_options`: ``teleop-remote``, the
``teleop-netem`` emulator with ``5g-single`` and ``teleop-operator`` on loopback, the drawing
task, both daemons recording to ``.rrd`` files) for ``--duration-s`` (20 s), once per
``--background-load`` count (``0,1``: the quiet machine, then one process keeping a core
busy, :class:`bench.load.BackgroundLoad`). Per run it records:

- the machine: ``os.getloadavg()`` just before the run (before the background load starts)
  and the number of cores;
- per daemon, from its ``--stats-json`` period statistics: the loop rate, the tick (step
  duration) p50/p99, the period p99 and the missed deadlines;
- per process, from :class:`bench.load.CpuMeter` (from the moment all three are up until the
  operator has exited): each daemon's CPU in % of one core with its children (the Rerun
  worker included), the emulator's and each background-load process's.

Each daemon's figures are judged against the demo's targets (:mod:`bench.targets`, defined
once there): remote tick p50 ≤ 150 µs and p99 ≤ 400 µs, operator ≤ 100 / 300 µs, each
daemon ≤ 50 % of one core, loop rate ≥ 995 Hz (≥ 990 Hz under background load). The JSON
keeps the figures; :func:`markdown_lines` (``teleop-bench report``) evaluates the targets
from them when it renders, so a missing figure is MISSED. The command exits 1 only when a
run failed, not when a target is missed (the report shows those).
"""

from __future__ import annotations

import datetime as _dt
import os
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any

import typer

from bench import targets as tg
from bench.results import make_result, print_metrics, write_json
from shared.errors import ConfigError, TeleopError

DAEMONS = ("remote", "operator")
DEFAULT_DURATION_S = 20.0
QUICK_DURATION_S = 8.0
# per daemon, the demo targets this suite judges: (column, target name)
COLUMNS: tuple[tuple[str, str], ...] = (
    ("loop rate", "rate"),
    ("tick p50", "tick_p50"),
    ("tick p99", "tick_p99"),
    ("CPU (one core, with children)", "cpu"),
)


def tick_targets(background_load: int = 0) -> tuple[tg.Target, ...]:
    """The rate, tick and CPU targets of both daemons (:func:`bench.targets.demo_targets`,
    so the rate bound is 990 Hz under background load)."""
    by_name = {t.name: t for t in tg.demo_targets(background_load)}
    return tuple(by_name[f"{d}_{what}"] for d in DAEMONS for _, what in COLUMNS)


def run_label(background_load: int) -> str:
    return "quiet" if background_load <= 0 else f"background load {background_load}"


def run_row(
    operator_stats: Mapping[str, Any],
    remote_stats: Mapping[str, Any],
    cpu: Mapping[str, Mapping[str, Any]],
    *,
    background_load: int,
    loadavg_before: Sequence[float],
    cpus: int | None,
) -> dict[str, Any]:
    """One run's row: the machine's load, each daemon's figures (the keys the targets read)
    and the CPU of the emulator and of the background load; a figure the run did not
    produce is None."""
    cpu_pct = {k: v.get("cpu_pct") for k, v in cpu.items()}
    figures = tg.demo_figures(operator_stats, remote_stats, {}, {}, cpu_pct)
    row: dict[str, Any] = {
        "run": run_label(background_load),
        "background_load": background_load,
        "cpus": cpus,
        "loadavg_1m_before": loadavg_before[0] if len(loadavg_before) > 0 else None,
        "loadavg_5m_before": loadavg_before[1] if len(loadavg_before) > 1 else None,
        "loadavg_15m_before": loadavg_before[2] if len(loadavg_before) > 2 else None,
    }
    for who, stats in (("remote", remote_stats), ("operator", operator_stats)):
        period = stats.get("period") or {}
        row[f"{who}_rate_hz"] = figures.get(f"{who}_rate_hz")
        row[f"{who}_tick_p50_us"] = figures.get(f"{who}_tick_p50_us")
        row[f"{who}_tick_p99_us"] = figures.get(f"{who}_tick_p99_us")
        row[f"{who}_cpu_pct"] = figures.get(f"{who}_cpu_pct")
        row[f"{who}_period_p99_ms"] = tg.finite(period.get("period_p99_ms"))
        row[f"{who}_steps"] = period.get("steps")
        row[f"{who}_missed"] = period.get("missed")
    row["emulator_cpu_pct"] = tg.finite(cpu_pct.get("emulator"))
    loads = [tg.finite(v) for k, v in cpu_pct.items() if k.startswith("load")]
    row["background_cpu_pct"] = [v for v in loads if v is not None] if loads else []
    row["cpu_window_s"] = tg.finite((cpu.get("remote") or {}).get("window_s"))
    return row


def failed_row(
    background_load: int, loadavg_before: Sequence[float], err: Exception
) -> dict[str, Any]:
    """The row of a run whose session failed: every figure missing, the error."""
    row = run_row(
        {},
        {},
        {},
        background_load=background_load,
        loadavg_before=loadavg_before,
        cpus=os.cpu_count(),
    )
    row["error"] = f"{type(err).__name__}: {err}"[:500]
    return row


def row_verdicts(row: Mapping[str, Any]) -> list[tg.Verdict]:
    """The row's figures against :func:`tick_targets` of its background load."""
    return tg.evaluate(tick_targets(int(row.get("background_load") or 0)), row)


def _num(v: Any, nd: int = 1) -> str:
    f = tg.finite(v)
    return "–" if f is None else f"{f:.{nd}f}"


def _cell(verdict: tg.Verdict) -> str:
    t = verdict.target
    value = "missing" if verdict.value is None else f"{verdict.value:.1f} {t.unit}"
    return f"{value} ({t.rule()}) **{'met' if verdict.passed else 'MISSED'}**"


def markdown_lines(result: Mapping[str, Any]) -> list[str]:
    """The report's section body: per run and daemon, each figure beside its target (met /
    MISSED), then per run the emulator's CPU, the background load and the machine's load."""
    from bench.report import table_text

    rows = result.get("rows") or []
    if not rows:
        return ["No run in the result.", ""]
    lines = [
        "Per run and daemon, each figure beside its target from `bench/targets.py` "
        "(a missing figure is MISSED). CPU is the average over the run in % of one core, the "
        "daemon's children (its Rerun worker) included.",
        "",
        "| run | daemon | " + " | ".join(c for c, _ in COLUMNS) + " | period p99 | missed |",
        "|---|---|" + "---|" * len(COLUMNS) + "---|---|",
    ]
    met = total = 0
    for row in rows:
        verdicts = {v.target.name: v for v in row_verdicts(row)}
        for who in DAEMONS:
            cells = [_cell(verdicts[f"{who}_{what}"]) for _, what in COLUMNS]
            met += sum(verdicts[f"{who}_{what}"].passed for _, what in COLUMNS)
            total += len(COLUMNS)
            lines.append(
                f"| {row.get('run')} | {who} | "
                + " | ".join(cells)
                + f" | {_num(row.get(f'{who}_period_p99_ms'), 2)} ms | {row.get(f'{who}_missed', '–')} |"
            )
    lines += [
        "",
        f"{met} of {total} targets met.",
        "",
        "| run | emulator CPU | background load CPU | load average before (1 / 5 / 15 min) "
        "| cores | CPU window | error |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        bg = row.get("background_cpu_pct") or []
        lines.append(
            f"| {row.get('run')} | {_num(row.get('emulator_cpu_pct'))} % | "
            f"{', '.join(f'{_num(v, 0)} %' for v in bg) or '–'} | "
            f"{_num(row.get('loadavg_1m_before'), 2)} / {_num(row.get('loadavg_5m_before'), 2)} / "
            f"{_num(row.get('loadavg_15m_before'), 2)} | {row.get('cpus') or '–'} | "
            f"{_num(row.get('cpu_window_s'))} s | {table_text(row.get('error'))} |"
        )
    lines.append("")
    return lines


def _runs(text: str) -> list[int]:
    try:
        out = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ConfigError(f"--background-load takes counts like 0,1; got {text!r}") from None
    if not out or any(n < 0 for n in out):
        raise ConfigError(f"--background-load takes counts ≥ 0 like 0,1; got {text!r}")
    return out


def run_once(
    background_load: int,
    *,
    duration_s: float,
    profile: str,
    viz_rrd: bool,
    out_dir: Path | None,
    console: Any,
) -> dict[str, Any]:
    """One live demo session with ``background_load`` busy processes; its row."""
    from bench.demo import demo_options, run_session
    from bench.live import LiveSession
    from bench.load import BackgroundLoad

    loadavg = list(os.getloadavg())
    opts = demo_options(profile=profile, duration_s=duration_s, viz_rrd=viz_rrd)
    started = time.monotonic()
    session = LiveSession(opts, out_dir)
    try:
        with BackgroundLoad(background_load) as load:
            load_pids = {f"load {i + 1}": pid for i, pid in enumerate(load.pids)}
            res, cpu = run_session(session, console, extra_pids=load_pids)
    finally:
        session.close()
    row = run_row(
        res.operator_stats,
        res.remote_stats,
        cpu,
        background_load=background_load,
        loadavg_before=loadavg,
        cpus=os.cpu_count(),
    )
    row["recordings"] = len(res.recordings)
    row["wall_s"] = round(time.monotonic() - started, 1)
    return row


def register(app: typer.Typer) -> None:
    @app.command("ticks")
    def ticks(
        quick: Annotated[
            bool, typer.Option("--quick", help=f"{QUICK_DURATION_S:g} s runs instead")
        ] = False,
        duration_s: Annotated[
            float, typer.Option(help="the operator's run time per run (s)")
        ] = DEFAULT_DURATION_S,
        background_load: Annotated[
            str,
            typer.Option(
                help="one run per count of busy background processes, comma-separated "
                "(0: the quiet machine)"
            ),
        ] = "0,1",
        profile: Annotated[
            str, typer.Option(help="emulator profile (name or .toml)")
        ] = "5g-single",
        no_recording: Annotated[
            bool, typer.Option("--no-recording", help="the daemons do not record .rrd files")
        ] = False,
        settle_s: Annotated[float, typer.Option(help="pause between runs (s)")] = 5.0,
        out: Annotated[
            Path | None,
            typer.Option(help="keep each run's files in OUT/load<N> (default: a temporary dir)"),
        ] = None,
        json_path: Annotated[
            Path | None, typer.Option("--json", help="write the spec-08 result here")
        ] = None,
    ) -> None:
        """Per daemon: loop rate, tick p50/p99 and CPU (% of one core) in the live demo
        set-up (5g-single, recording on), on the quiet machine and under background load,
        each beside its target."""
        from rich.console import Console

        loads = _runs(background_load)
        duration = QUICK_DURATION_S if quick else duration_s
        console = Console(highlight=False)
        started = _dt.datetime.now(_dt.UTC)
        rows: list[dict[str, Any]] = []
        failed = 0
        for i, n in enumerate(loads):
            if i:
                time.sleep(settle_s)
            console.print(f"[bold]ticks[/]: {run_label(n)}, {profile}, {duration:g} s")
            try:
                row = run_once(
                    n,
                    duration_s=duration,
                    profile=profile,
                    viz_rrd=not no_recording,
                    out_dir=None if out is None else out / f"load{n}",
                    console=console,
                )
            except TeleopError as err:  # a failed run is reported, the next one still runs
                failed += 1
                console.print(f"  FAILED: {err}", markup=False)
                row = failed_row(n, list(os.getloadavg()), err)
            rows.append(row)
            for line in tg.table_lines(row_verdicts(row), row):
                console.print(line, markup=False, soft_wrap=True)
            console.print(
                f"  emulator CPU {_num(row.get('emulator_cpu_pct'))} %, load average before "
                f"{_num(row.get('loadavg_1m_before'), 2)} on {row.get('cpus')} cores",
                markup=False,
            )
        metrics: dict[str, float] = {"runs": float(len(rows)), "runs_failed": float(failed)}
        met = total = 0
        for row in rows:
            prefix = f"load{row['background_load']}"
            for who in DAEMONS:
                for key in ("rate_hz", "tick_p50_us", "tick_p99_us", "cpu_pct"):
                    value = tg.finite(row.get(f"{who}_{key}"))
                    metrics[f"{prefix}_{who}_{key}"] = float("nan") if value is None else value
            emu = tg.finite(row.get("emulator_cpu_pct"))
            metrics[f"{prefix}_emulator_cpu_pct"] = float("nan") if emu is None else emu
            verdicts = row_verdicts(row)
            met += sum(v.passed for v in verdicts)
            total += len(verdicts)
        metrics["targets_met"] = float(met)
        metrics["targets_checked"] = float(total)
        result = make_result(
            "ticks",
            quick=quick,
            params={
                "profile": profile,
                "duration_s": duration,
                "background_load": loads,
                "recording": not no_recording,
                "settle_s": settle_s,
                "set_up": "bench.demo.demo_options: remote + teleop-netem + operator, drawing",
                "cpu": "bench.load.CpuMeter, % of one core with children, all three up → "
                "operator exited",
            },
            metrics=metrics,
            rows=rows,
            started_at=started,
        )
        print_metrics(result)
        write_json(result, json_path)
        if failed:
            raise typer.Exit(1)
