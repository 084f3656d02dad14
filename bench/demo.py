"""``teleop-bench demo`` (``make demo``): the main job, end to end, in about 30 s.

Starts ``teleop-remote``, the ``teleop-netem`` emulator (``5g-single`` by default) and
``teleop-operator`` as three processes on loopback (:class:`bench.live.LiveSession`: the
operator reaches the remote only through the emulator), lets the scripted operator draw the
square with its inscribed circle on the twin of the moving whiteboard while the robot draws
on the real one, shows a progress display, stops everything cleanly (SIGINT) and prints a
summary: drawing error (real ink against the operator's virtual ink, in the board frames),
loop latencies A/B/C, RTT, one-way delays, loss, jitter-buffer stats, monitor interventions,
loop rates and tick durations, the CPU each process used over the run
(:class:`bench.load.CpuMeter`), and where the recordings (two ``.rrd`` files) and a drawing
PNG were written (``runs/demo-<timestamp>/``).

It then checks itself: every target of :mod:`bench.targets` is printed beside its measured
figure with PASS or FAIL (a missing figure fails), the verdicts go into ``summary.json`` and
the command exits 1 when any target fails. ``--background-load N`` starts N processes that
keep a core busy before the daemons and stops them after (:class:`bench.load.BackgroundLoad`);
the loop-rate bound is then 990 Hz instead of 995 Hz.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from bench import targets as tg
from shared.realtime import DEFAULT_FIFO_PRIORITY

DEFAULT_DIR = Path("runs")


def _fmt(v: Any, unit: str = "", nd: int = 2) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if isinstance(v, float):
        return f"{v:.{nd}f}{unit}"
    return f"{v}{unit}"


def _operator_state(lines: list[str], flowing: bool) -> str:
    """The operator's state as its log shows it: ALARM after an "ALARM" line until "alarm
    over"; otherwise RUNNING once remote kinematics flow through the emulator, else WAITING
    (the daemon writes its exact state only to --stats-json, at exit)."""
    state = "RUNNING" if flowing else "WAITING"
    for line in lines:
        if "ALARM" in line:
            state = "ALARM"
        elif "alarm over" in line:
            state = "RUNNING"
    return state


def _proxy_progress(path: Path) -> tuple[str, bool]:
    """A one-line summary of the emulator's counters, and whether remote → operator
    packets flow."""
    try:
        snap = json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return "emulator: starting", False
    fwd = snap.get("forwarders", [])
    up = sum(f["a_to_b"]["packets"] for f in fwd)
    down = sum(f["b_to_a"]["packets"] for f in fwd)
    drop = sum(
        f[d]["dropped_loss"] + f[d]["dropped_queue"] for f in fwd for d in ("a_to_b", "b_to_a")
    )
    return f"packets op→remote {up}, remote→op {down}, dropped {drop}", down > 0


def plot_drawing(res: Any, pattern: np.ndarray, path: Path, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 5))
    ax.plot(pattern[:, 0] * 1e3, pattern[:, 1] * 1e3, color="0.8", lw=4, label="pattern")
    if len(res.virtual_xy):
        v = res.virtual_xy * 1e3
        ax.plot(v[:, 0], v[:, 1], ".", ms=1, color="tab:blue", label="virtual ink (twin)")
    if len(res.real_xy):
        w = res.real_xy * 1e3
        ax.plot(w[:, 0], w[:, 1], ".", ms=1, color="tab:red", label="real ink (robot)")
    ax.set_aspect("equal")
    ax.set_xlabel("board x (mm)")
    ax.set_ylabel("board y (mm)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="upper right", markerscale=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


#: demo targets the emulator's kinematic tap measures: through TLS it sees only ciphertext
TLS_UNMEASURED_TARGETS = ("remote_rx_p99", "operator_rx_p99")


def security_line(res: Any, tls: bool) -> str:
    """What secured the run's links (with ``tls``: the router's links as it saw them)."""
    if not tls:
        return "security: none (plain tcp/ + udp/ on loopback)"
    links = getattr(res, "router_links", None) or []
    protos = sorted({str(li["src"]).partition("/")[0] for li in links}) or ["no links seen"]
    return (
        "security: TLS + mTLS + ACL through teleop-router (kinematics ride the TLS TCP link: "
        f"UDP cannot carry TLS); router links {len(links)}, protocols {', '.join(protos)}"
    )


def summary_lines(res: Any, score: dict[str, float], loops: dict[str, float]) -> list[str]:
    """The demo's summary, one line per quantity (also what docs/e2e.md explains)."""
    op, rem = res.operator_stats, res.remote_stats
    proxy = res.proxy_stats or {}
    lines = [
        "drawing (real ink vs the operator's virtual ink, board frames):",
        f"  mean error {_fmt(score.get('mean_error_mm'), ' mm', 3)}, max "
        f"{_fmt(score.get('max_error_mm'), ' mm', 3)}, coverage within 2 mm "
        f"{_fmt(score.get('coverage_2mm_pct'), ' %', 1)}, vs the nominal pattern "
        f"{_fmt(score.get('pattern_error_mm'), ' mm', 3)}",
        f"  false contact {_fmt(score.get('false_contact_mm'), ' mm', 1)}, lost contact "
        f"{_fmt(score.get('lost_contact_mm'), ' mm', 1)}, force mean/peak "
        f"{_fmt(score.get('force_mean_n'), ' N')} / {_fmt(score.get('force_peak_n'), ' N')}",
        f"  paired with the virtual ink of the same operator sample: mean "
        f"{_fmt(score.get('paired_mean_error_mm'), ' mm', 3)}, p95 "
        f"{_fmt(score.get('paired_p95_error_mm'), ' mm', 3)} (along the stroke "
        f"{_fmt(score.get('along_mean_abs_mm'), ' mm', 3)}, across "
        f"{_fmt(score.get('across_mean_abs_mm'), ' mm', 3)}; "
        f"{_fmt(score.get('paired_pct'), ' %', 1)} of points paired)",
        f"  ink points: real {len(res.real_xy)}, virtual {len(res.virtual_xy)}",
        "loop latencies (p50 / p95 / p99):",
    ]
    for name, what in (
        ("a", "A device → force (operator)"),
        ("b", "B operator action → robot → twin updated"),
        ("c", "C object moves → robot controller sees it"),
    ):
        lines.append(
            f"  {what}: {_fmt(loops.get(f'loop_{name}_p50_ms'), '', 2)} / "
            f"{_fmt(loops.get(f'loop_{name}_p95_ms'), '', 2)} / "
            f"{_fmt(loops.get(f'loop_{name}_p99_ms'), ' ms', 2)}"
        )
    rtt = op.get("rtt_echo_ms", {})
    clock = op.get("clock", {})
    lines.append(
        f"RTT (echo of operator samples): p50 {_fmt(rtt.get('p50'), ' ms')}, p99 "
        f"{_fmt(rtt.get('p99'), ' ms')}; clock probe RTT {_fmt(clock.get('probe_rtt_ms'), ' ms')}, "
        f"offset {_fmt(clock.get('offset_ms'), ' ms', 3)}"
    )
    lines.append(
        f"one-way (split with the clock offset): operator → remote "
        f"{_fmt(loops.get('loop_b_op_send_to_remote_arrival_p50_ms'), ' ms')}, remote → operator "
        f"{_fmt(loops.get('loop_b_remote_publish_to_op_arrival_p50_ms'), ' ms')} (p50)"
    )
    for f in proxy.get("forwarders", []):
        for d, label in (("a_to_b", "op → remote"), ("b_to_a", "remote → op")):
            s = f[d]
            n = s["packets"] or 0
            dropped = (s["dropped_loss"] or 0) + (s["dropped_queue"] or 0)
            lines.append(
                f"emulator {proxy.get('profile')} {f['proto']} {label}: {n} packets, "
                f"lost {dropped} ({100.0 * dropped / n if n else 0.0:.1f} %), delay p50 "
                f"{_fmt(s.get('delay_p50_ms'), ' ms')} p99 {_fmt(s.get('delay_p99_ms'), ' ms')}"
            )
    for who, st in (("operator", op), ("remote", rem)):
        js = st.get("jitter", {})
        c = st.get("counters", {})
        lines.append(
            f"jitter buffer ({who}): released {js.get('released')}, lost {js.get('lost')}, "
            f"late {js.get('late')}, concealed {js.get('concealed')} (of which sender idle "
            f"{js.get('idle')}), skipped {js.get('skipped')}, target delay "
            f"{_fmt(js.get('target_delay_ms', (js.get('target_delay_ns') or math.nan) / 1e6), ' ms')}"
            f"; malformed {c.get('malformed_dropped')}, foreign {c.get('foreign_dropped')}"
        )
    rc = rem.get("counters", {})
    lines.append(
        f"state monitor: interventions {rc.get('monitor_interventions')}, codes "
        f"{rem.get('monitor', {}).get('counts') or {}}; watchdog holds {rc.get('watchdog_holds')}; "
        f"operator alarms {op.get('counters', {}).get('alarms')}"
    )
    lines.append(
        f"loop rates: operator {_fmt(loops.get('operator_rate_hz'), ' Hz', 1)} (period p99 "
        f"{_fmt(loops.get('operator_period_p99_ms'), ' ms')}), remote "
        f"{_fmt(loops.get('remote_rate_hz'), ' Hz', 1)} (p99 {_fmt(loops.get('remote_period_p99_ms'), ' ms')})"
    )
    op_p, rem_p = op.get("period") or {}, rem.get("period") or {}
    lines.append(
        f"tick (step duration) p50 / p99: operator {_fmt(op_p.get('step_p50_us'), '', 0)} / "
        f"{_fmt(op_p.get('step_p99_us'), ' µs', 0)}, remote {_fmt(rem_p.get('step_p50_us'), '', 0)}"
        f" / {_fmt(rem_p.get('step_p99_us'), ' µs', 0)}"
    )
    age = rem.get("state_age_ms") or {}
    lines.append(
        f"robot controller: {_fmt(rem.get('controller_rate_hz'), ' Hz', 1)} measured of "
        f"{_fmt(rem.get('controller_hz'), ' Hz', 0)}; its state when published p50 / p99 / max "
        f"{_fmt(age.get('p50'), '', 2)} / {_fmt(age.get('p99'), '', 2)} / "
        f"{_fmt(age.get('max'), ' ms', 2)} old (predicted to the send time)"
    )
    st = rem.get("stage_period") or {}
    if st:
        lines.append(
            f"stage process loop: {_fmt(st.get('rate_hz'), ' Hz', 1)}, period p99 / p99.9 / max "
            f"{_fmt(st.get('period_p99_ms'), '', 2)} / {_fmt(st.get('period_p999_ms'), '', 2)} / "
            f"{_fmt(st.get('period_max_ms'), ' ms', 1)}, step p50 / p99 "
            f"{_fmt(st.get('step_p50_us'), '', 0)} / {_fmt(st.get('step_p99_us'), ' µs', 0)}"
        )
    return lines


def cpu_lines(cpu: Mapping[str, Mapping[str, Any]], background_load: int) -> list[str]:
    """CPU of each process over the run (from :class:`bench.load.CpuMeter`) and the load."""
    parts = []
    for name in ("operator", "remote", "emulator", *(("router",) if "router" in cpu else ())):
        c = cpu.get(name) or {}
        parts.append(
            f"{name} {_fmt(c.get('cpu_pct'), ' %', 1)} ({_fmt(c.get('cpu_s'), ' s', 1)} in "
            f"{_fmt(c.get('window_s'), ' s', 1)})"
        )
    lines = ["CPU over the run (% of one core, with children): " + ", ".join(parts)]
    loads = [cpu[k].get("cpu_pct") for k in cpu if k.startswith("load")]
    if background_load:
        lines.append(
            f"background load: {background_load} busy process(es) on {os.cpu_count()} CPUs, "
            f"each {', '.join(_fmt(v, ' %', 0) for v in loads) or '–'} of a core"
        )
    else:
        lines.append("background load: none")
    return lines


def demo_options(
    *,
    profile: str = "5g-single",
    delay_ms: float = 0.0,
    loss_pct: float | None = None,
    algorithm: bool = True,
    measurement_delay_ms: float = 0.0,
    drawing_speed_m_s: float = 0.03,
    side_m: float = 0.10,
    duration_s: float | None = None,
    seed: int = 1,
    viz_rrd: bool = True,
    sched_fifo_priority: int | None = DEFAULT_FIFO_PRIORITY,
    controller: str | None = None,
    stage_sched_fifo: int | None = None,
    tls: bool = False,
) -> Any:
    """The demo's :class:`bench.live.LiveOptions` (also what ``teleop-bench profile`` runs)."""
    from bench.conditions import BoardMotion
    from bench.live import LiveOptions, drawing_duration_s

    return LiveOptions(
        profile=profile,
        delay_ms=delay_ms,
        loss_pct=loss_pct,
        seed=seed,
        algorithm=algorithm,
        measurement_delay_ms=measurement_delay_ms,
        duration_s=duration_s or drawing_duration_s(side_m, drawing_speed_m_s),
        board=BoardMotion(),
        side_m=side_m,
        drawing_speed_m_s=drawing_speed_m_s,
        session="demo",
        viz_rrd=viz_rrd,
        sched_fifo_priority=sched_fifo_priority,
        remote_args=(() if controller is None else ("--controller", controller))
        + (() if stage_sched_fifo is None else ("--stage-sched-fifo", str(stage_sched_fifo))),
        tls=tls,
    )


def session_pids(session: Any) -> dict[str, int]:
    """The pids of a started :class:`bench.live.LiveSession`'s processes, by role."""
    out = {}
    for name, child in (
        ("operator", session.operator),
        ("remote", session.remote),
        ("emulator", session.proxy),
        ("router", getattr(session, "router", None)),
    ):
        if child is not None:
            out[name] = int(child.proc.pid)
    return out


def run_session(
    session: Any,
    console: Any,
    *,
    extra_pids: Mapping[str, int] | None = None,
    on_started: Callable[[Mapping[str, int]], Mapping[str, int] | None] | None = None,
) -> tuple[Any, dict[str, dict[str, Any]]]:
    """Start ``session`` (a :class:`bench.live.LiveSession`), show progress until the
    operator ends its run, stop everything; (its result, CPU per process over the run: the
    daemons, the emulator and ``extra_pids``, each from the moment all three are up until
    the operator has exited — its own shutdown included — or the process ended, if
    earlier). ``on_started`` gets the daemons' pids once all three are up (e.g. to attach
    py-spy) and may return more pids to measure."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from bench.load import CpuMeter

    dur = session.opts.duration_s
    t0 = time.monotonic()
    meter: CpuMeter | None = None
    try:
        with console.status(
            "starting the router, the remote, the emulator and the operator…"
            if getattr(session, "router_tls", 0)
            else "starting the remote, the emulator and the operator…"
        ):
            session.start()
        console.print(f"  started in {time.monotonic() - t0:.1f} s")
        pids = session_pids(session)
        meter = CpuMeter({**pids, **(extra_pids or {})}).start()
        if on_started is not None:
            for name, pid in (on_started(pids) or {}).items():
                meter.add(name, pid)
        with Progress(
            TextColumn("[bold]{task.fields[state]}[/]"),
            BarColumn(),
            TimeElapsedColumn(),
            TextColumn("{task.fields[net]}"),
            console=console,
            transient=False,
        ) as progress:
            task = progress.add_task("draw", total=dur, state="WAITING", net="")
            run_t0 = time.monotonic()
            while session.operator_running():
                assert session.operator is not None
                net, flowing = _proxy_progress(session.files["proxy_stats"])
                state = _operator_state(session.operator.stderr_lines, flowing)
                progress.update(
                    task,
                    completed=min(dur, time.monotonic() - run_t0),
                    state=f"{state:8s}",
                    net=net,
                )
                time.sleep(0.25)
            progress.update(task, completed=dur)
        meter.stop()  # the run is over: the shutdown below is not counted
        session.wait_operator(timeout_s=30.0)
        with console.status("stopping…"):
            session.stop()
        res = session.result()
    finally:
        if meter is not None:
            meter.stop()
        session.stop()
    assert meter is not None
    return res, meter.result()


def conclude(
    res: Any,
    opts: Any,
    cpu: Mapping[str, Mapping[str, Any]],
    out_dir: Path,
    console: Any,
    *,
    background_load: int = 0,
) -> int:
    """Score a finished demo run, write ``summary.json`` and ``drawing.png``, print the
    summary and the targets (PASS/FAIL beside each measured figure); the exit code (0 only
    when every target passed)."""
    from bench.conditions import Condition, pattern_polyline
    from bench.loops import analyse
    from bench.scoring import score_drawing

    cond = Condition(side_m=opts.side_m, drawing_speed_m_s=opts.drawing_speed_m_s)
    pattern = pattern_polyline(cond)
    score = score_drawing(
        res.real_xy,
        res.virtual_xy,
        pattern,
        res.real_force_n,
        real_seq=getattr(res, "real_seq", None),
        virtual_seq=getattr(res, "virtual_seq", None),
    ).as_dict()
    loops, _rows = analyse(res.operator_stats, res.remote_stats)
    cpu_pct = {k: v.get("cpu_pct") for k, v in cpu.items()}
    figures = tg.demo_figures(
        res.operator_stats, res.remote_stats, score, loops, cpu_pct, res.proxy_tap
    )
    tls = bool(getattr(opts, "tls", False))
    targets = tg.demo_targets(background_load)
    if tls:
        targets = tuple(t for t in targets if t.name not in TLS_UNMEASURED_TARGETS)
    verdicts = tg.evaluate(targets, figures)
    code = tg.exit_code(verdicts)
    rate_hz = tg.LOADED_RATE_HZ if background_load > 0 else tg.RATE_HZ
    out_dir.mkdir(parents=True, exist_ok=True)
    png = plot_drawing(
        res,
        pattern,
        out_dir / "drawing.png",
        f"{opts.profile}: mean error {_fmt(score.get('mean_error_mm'), ' mm', 3)}, coverage "
        f"{_fmt(score.get('coverage_2mm_pct'), ' %', 1)}",
    )
    summary = {
        "profile": opts.profile,
        "duration_s": opts.duration_s,
        "background_load": background_load,
        "cpus": os.cpu_count(),
        "score": score,
        "loops": loops,
        "cpu": {k: dict(v) for k, v in cpu.items()},
        "figures": figures,
        "rate_target_hz": rate_hz,
        "scheduling": dict(getattr(res, "scheduling", None) or {}),
        "targets": [v.as_dict() for v in verdicts],
        "passed": code == 0,
    }
    if tls:
        summary["security"] = security_line(res, tls)
        summary["router_links"] = getattr(res, "router_links", None)
        summary["targets_not_measured"] = list(TLS_UNMEASURED_TARGETS)
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    logs = [("remote", res.remote_log), ("operator", res.operator_log)]
    if tls:
        logs.append(("router", list(getattr(res, "router_log", None) or [])))
    for who, lines in logs:
        (out_dir / f"{who}.log").write_text("".join(f"{line}\n" for line in lines))
    console.rule("summary")
    sched = getattr(res, "scheduling", None) or {}
    sched_line = "scheduling: " + ", ".join(f"{k} {v}" for k, v in sched.items())
    for line in [
        *summary_lines(res, score, loops),
        *cpu_lines(cpu, background_load),
        sched_line,
        *((security_line(res, tls),) if tls else ()),
    ]:
        console.print(line, highlight=False, markup=False)
    console.rule("targets")
    note = (
        f"loop rates ≥ {rate_hz:g} Hz: background load {background_load} (≥ {tg.RATE_HZ:g} Hz without)"
        if background_load > 0
        else f"loop rates ≥ {rate_hz:g} Hz (no background load)"
    )
    console.print(f"  {note}", highlight=False, markup=False)
    if tls:
        console.print(
            f"  not measured through TLS (the emulator's kinematic tap sees ciphertext): "
            f"{', '.join(TLS_UNMEASURED_TARGETS)}",
            highlight=False,
            markup=False,
        )
    for line in tg.table_lines(verdicts, figures):
        console.print(line, highlight=False, markup=False, soft_wrap=True)
    console.rule("files")
    console.print(f"outputs: {out_dir}", highlight=False)
    console.print(f"drawing image: {png}", highlight=False)
    recs = " ".join(str(p) for p in res.recordings)
    if res.recordings:
        console.print(f"recordings: {recs}", highlight=False)
        console.print(f"open them with: .venv/bin/rerun {recs}", highlight=False)
    return code


def register(app: typer.Typer) -> None:
    @app.command("demo")
    def demo(
        profile: Annotated[
            str, typer.Option(help="emulator profile (name or .toml)")
        ] = "5g-single",
        delay_ms: Annotated[float, typer.Option(help="extra one-way delay (ms)")] = 0.0,
        loss_pct: Annotated[
            float | None, typer.Option(help="replace the profile's loss (%)")
        ] = None,
        no_algorithm: Annotated[
            bool, typer.Option("--no-algorithm", help="mismatch algorithm off")
        ] = False,
        measurement_delay_ms: Annotated[float, typer.Option(help="observer delay (ms)")] = 0.0,
        drawing_speed_m_s: Annotated[float, typer.Option(help="operator drawing speed")] = 0.03,
        side_m: Annotated[float, typer.Option(help="side of the square (m)")] = 0.10,
        duration_s: Annotated[
            float | None, typer.Option(help="operator run time (default: the pattern + 3 s)")
        ] = None,
        seed: Annotated[int, typer.Option(help="emulator and observer seed")] = 1,
        background_load: Annotated[
            int,
            typer.Option(
                min=0,
                help="processes that each keep a core busy, from before the daemons start "
                f"until they stop (the rate target is then {tg.LOADED_RATE_HZ:g} Hz)",
            ),
        ] = 0,
        sched_fifo: Annotated[
            int,
            typer.Option(
                min=0,
                max=99,
                help="both daemons' SCHED_FIFO priority (every thread of each process; the "
                "emulator one above; needs root or CAP_SYS_NICE, else the normal class with "
                "a warning); 0: the normal class",
            ),
        ] = DEFAULT_FIFO_PRIORITY,
        controller: Annotated[
            str | None,
            typer.Option(
                help="teleop-remote --controller: process (its default) or inline (the command "
                "pipeline and robot in the daemon's own tick)"
            ),
        ] = None,
        stage_sched_fifo: Annotated[
            int | None,
            typer.Option(
                min=0,
                max=99,
                help="teleop-remote --stage-sched-fifo: the controller process's SCHED_FIFO "
                "priority (default: its own, 0, the normal class)",
            ),
        ] = None,
        tls: Annotated[
            bool,
            typer.Option(
                "--tls",
                help="through teleop-router with TLS + mTLS + the access control (certificates "
                "made in the output directory; kinematics then ride the TLS TCP link)",
            ),
        ] = False,
        out: Annotated[
            Path | None, typer.Option(help="output directory (default runs/demo-<timestamp>)")
        ] = None,
    ) -> None:
        """Remote + emulator + operator live on loopback: the drawing task, a progress
        display, a summary and every target marked PASS or FAIL (exit status 1 if any
        fails)."""
        from rich.console import Console

        from bench.live import LiveSession
        from bench.load import BackgroundLoad

        console = Console()
        stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
        out_dir = (out or DEFAULT_DIR / f"demo-{stamp}").resolve()
        opts = demo_options(
            profile=profile,
            delay_ms=delay_ms,
            loss_pct=loss_pct,
            algorithm=not no_algorithm,
            measurement_delay_ms=measurement_delay_ms,
            drawing_speed_m_s=drawing_speed_m_s,
            side_m=side_m,
            duration_s=duration_s,
            seed=seed,
            sched_fifo_priority=sched_fifo,
            controller=controller,
            stage_sched_fifo=stage_sched_fifo,
            tls=tls,
        )
        console.print(
            f"[bold]teleop demo[/]: remote + teleop-netem ({profile}"
            f"{f' +{delay_ms:g} ms' if delay_ms else ''}) + operator on loopback, "
            f"algorithm {'off' if no_algorithm else 'on'}, {opts.duration_s:.0f} s"
            f"{f', background load {background_load}' if background_load else ''}"
            f"{', TLS through teleop-router' if tls else ''} → {out_dir}"
        )
        t0 = time.monotonic()
        with BackgroundLoad(background_load) as load:
            load_pids = {f"load {i + 1}": pid for i, pid in enumerate(load.pids)}
            res, cpu = run_session(LiveSession(opts, out_dir), console, extra_pids=load_pids)
        code = conclude(res, opts, cpu, out_dir, console, background_load=background_load)
        console.print(f"done in {time.monotonic() - t0:.0f} s", highlight=False)
        if code:
            raise typer.Exit(code)
