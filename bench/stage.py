"""``teleop-bench stage``: the remote's command stage in CPU time per 1 ms step, and its parts.

Two simulated drawing sessions (:class:`bench.sim.SimSession`: the default scene, the scripted
operator drawing the square-circle on the moving board, no network delay) on the simulated
clock, in one run:

- ``full``: the remote's defaults, the mismatch algorithm and the state monitor on;
- ``bare``, the baseline: both off, so what is left is the path every command takes anyway
  (the rate limit, the command pose, the robot's IK, joint limiter and 1 kHz state).

After ``warmup_s`` (the start-up: the snapshot over the link, the first strokes) each session
runs ``seconds`` of 1 ms ticks in ``segments`` alternating segments, so that drifts of the
machine (its clock frequency, a busy SMT sibling) hit both alike; the two stay in step on the
simulated clock and draw the same strokes. ``ControlStage.step`` and its named parts
(:data:`PARTS`) are timed in thread CPU time (``time.thread_time_ns``): a loaded machine
preempting the run does not inflate it, so the figures are the code's own cost, which the live
benches cannot tell from scheduling (``teleop-bench ticks``: the daemons' tick durations in
wall time; ``teleop-bench profile``: py-spy's shares of the live processes). The part timers
sit in both sessions alike (two clock reads per call, inside the step's figure).

Metrics, per session (``full_…``, ``bare_…``): the step's p50 / p99 / mean in µs on every step
(``step``), on the steps that ran a 250 Hz control tick (``control``) and on the others
(``other``); ``cpu_pct``, the mean step over the 1 ms period (the stage's share of one core);
the control ticks and commands counted. ``control_p50_ratio_full_bare`` and
``step_mean_ratio_full_bare``: the full stage over the baseline. Rows: one per session and
part, its calls and p50 / p99 / mean per call.

With ``profile_path``, one more segment of the full stage runs after the measured ones with
cProfile on around its steps only, written there; the measured figures do not include its
overhead.
"""

from __future__ import annotations

import cProfile
import datetime as _dt
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from bench.conditions import Condition, link_profile
from bench.results import make_result, percentiles, print_metrics, write_json
from bench.sim import STEP_NS, SimSession
from shared.errors import ConfigError

SESSIONS = ("full", "bare")
# the parts timed per call: the stage's attribute holding the object ("": the stage itself),
# and its methods (a robot driver without one is skipped)
PARTS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("", ("_control", "_observe")),
    ("robot", ("update", "_measure", "_control")),
    ("monitor", ("update",)),
    ("mapper", ("target",)),
)
DEFAULT_SECONDS = 10.0
QUICK_SECONDS = 3.0
DEFAULT_SEGMENTS = 5
DEFAULT_WARMUP_S = 1.5


@dataclass
class StageTimes:
    """One session's measured steps and part calls, in nanoseconds of thread CPU time.
    Only while ``recording``; ``profiler``, when set, runs around the stage's steps."""

    steps_ns: list[int] = field(default_factory=list)
    control: list[bool] = field(default_factory=list)  # the step ran a control tick
    parts_ns: dict[str, list[int]] = field(default_factory=dict)
    recording: bool = False
    profiler: cProfile.Profile | None = None
    counters: dict[str, int] = field(default_factory=dict)  # the stage's own (live) counters


def _wrap(obj: Any, name: str, sink: list[int], times: StageTimes) -> None:
    inner: Callable[..., Any] = getattr(obj, name)

    def timed(*args: Any, **kwargs: Any) -> Any:
        t0 = time.thread_time_ns()
        out = inner(*args, **kwargs)
        if times.recording:
            sink.append(time.thread_time_ns() - t0)
        return out

    setattr(obj, name, timed)


def instrument(sim: SimSession) -> StageTimes:
    """Timers around the session's ``ControlStage.step`` and its :data:`PARTS` (instance
    attributes: the session's own objects only), recording while ``recording`` is set."""
    stage = sim.remote.stage.inline
    if stage is None:
        raise ConfigError("teleop-bench stage: the session's command stage is not in-process")
    times = StageTimes(counters=stage.counters)
    for attr, names in PARTS:
        owner = getattr(stage, attr) if attr else stage
        for name in names:
            if hasattr(owner, name):
                sink: list[int] = []
                times.parts_ns[f"{type(owner).__name__}.{name}"] = sink
                _wrap(owner, name, sink, times)
    inner = stage.step
    counters = times.counters

    def step(now_ns: int) -> None:
        before = counters["control_ticks"]
        prof = times.profiler
        if prof is not None:
            prof.enable()
        t0 = time.thread_time_ns()
        inner(now_ns)
        dt_ns = time.thread_time_ns() - t0
        if prof is not None:
            prof.disable()
        if times.recording:
            times.steps_ns.append(dt_ns)
            times.control.append(counters["control_ticks"] != before)

    setattr(stage, "step", step)  # noqa: B010 (an instance attribute, on purpose)
    return times


def bare_session(full: SimSession) -> SimSession:
    """``full``'s set-up with the mismatch algorithm and the state monitor off (the baseline)."""
    cfg = full.remote_config
    remote = cfg.model_copy(
        update={
            "mismatch": cfg.mismatch.model_copy(update={"enabled": False}),
            "monitor": cfg.monitor.model_copy(update={"enabled": False}),
        }
    )
    return SimSession(
        full.operator_config, remote, full.scene, full.profile, full.seed, full.duration_s
    )


def _run_ns(sim: SimSession, duration_ns: int) -> None:
    end = sim.now_ns + duration_ns
    while sim.now_ns < end:
        sim.step()


def stats_us(values_ns: Sequence[int]) -> dict[str, float]:
    """p50 / p99 / mean in µs of ``values_ns`` (NaN when empty)."""
    a = np.asarray(values_ns, dtype=float) / 1e3
    p = percentiles(a, (50, 99))
    return {
        "p50_us": p["p50"],
        "p99_us": p["p99"],
        "mean_us": float(a.mean()) if a.size else np.nan,
    }


def measure(
    seconds: float,
    segments: int,
    warmup_s: float = DEFAULT_WARMUP_S,
    profile_path: Path | None = None,
) -> tuple[dict[str, float], list[dict[str, Any]]]:
    """Both sessions (module docstring): the metrics and the per-part rows."""
    if not seconds > 0.0:
        raise ConfigError(f"seconds must be > 0, got {seconds}")
    if segments < 1:
        raise ConfigError(f"segments must be ≥ 1, got {segments}")
    if warmup_s < 0.0:
        raise ConfigError(f"warmup_s must be ≥ 0, got {warmup_s}")
    segment_ns = max(STEP_NS, round(seconds * 1e9 / segments))
    cond = Condition(network_delay_ms=0.0, algorithm=True)
    with (
        SimSession.for_drawing(cond, link_profile(cond)) as full,
        bare_session(full) as bare,
    ):
        sessions = {"full": full, "bare": bare}
        for sim in sessions.values():
            _run_ns(sim, round(warmup_s * 1e9))
        times = {name: instrument(sim) for name, sim in sessions.items()}
        counts0 = {name: dict(t.counters) for name, t in times.items()}
        for _ in range(segments):
            for name, sim in sessions.items():
                times[name].recording = True
                _run_ns(sim, segment_ns)
                times[name].recording = False
        counts = {
            name: {k: v - counts0[name][k] for k, v in t.counters.items()}
            for name, t in times.items()
        }
        if profile_path is not None:
            prof = times["full"].profiler = cProfile.Profile()
            _run_ns(full, segment_ns)
            times["full"].profiler = None
            profile_path.parent.mkdir(parents=True, exist_ok=True)
            prof.dump_stats(str(profile_path))
    return summarise(times, counts)


def summarise(
    times: Mapping[str, StageTimes], counts: Mapping[str, Mapping[str, int]]
) -> tuple[dict[str, float], list[dict[str, Any]]]:
    """The metrics and rows of :func:`measure` from each session's timings and the stage
    counters' increase over the measured segments."""
    metrics: dict[str, float] = {}
    rows: list[dict[str, Any]] = []
    for name, t in times.items():
        ctl = [s for s, c in zip(t.steps_ns, t.control, strict=True) if c]
        other = [s for s, c in zip(t.steps_ns, t.control, strict=True) if not c]
        for kind, values in (("step", t.steps_ns), ("control", ctl), ("other", other)):
            for key, value in stats_us(values).items():
                metrics[f"{name}_{kind}_{key}"] = value
        metrics[f"{name}_cpu_pct"] = metrics[f"{name}_step_mean_us"] / (STEP_NS / 1e3) * 100.0
        metrics[f"{name}_steps"] = float(len(t.steps_ns))
        metrics[f"{name}_control_ticks"] = float(counts[name].get("control_ticks", 0))
        metrics[f"{name}_commands"] = float(counts[name].get("commands", 0))
        for part, values in t.parts_ns.items():
            rows.append({"session": name, "part": part, "calls": len(values), **stats_us(values)})
    if "full" in times and "bare" in times:
        for key in ("control_p50", "step_mean"):
            metrics[f"{key}_ratio_full_bare"] = (
                metrics[f"full_{key}_us"] / metrics[f"bare_{key}_us"]
            )
    return metrics, rows


def _row_line(row: Mapping[str, Any]) -> str:
    if not row["calls"]:
        return f"{row['session']:4s} {row['part']:24s}: n=     0"
    return (
        f"{row['session']:4s} {row['part']:24s}: n={row['calls']:6d}  p50 {row['p50_us']:7.1f}  "
        f"p99 {row['p99_us']:7.1f}  mean {row['mean_us']:7.1f} µs"
    )


def register(app: typer.Typer) -> None:
    @app.command("stage")
    def stage_cmd(
        quick: Annotated[
            bool,
            typer.Option(help=f"{QUICK_SECONDS:g} s per session instead of {DEFAULT_SECONDS:g}"),
        ] = False,
        seconds: Annotated[
            float | None, typer.Option(help="simulated seconds measured per session")
        ] = None,
        segments: Annotated[
            int, typer.Option(help="alternating segments per session")
        ] = DEFAULT_SEGMENTS,
        warmup_s: Annotated[
            float, typer.Option(help="simulated seconds run before measuring")
        ] = DEFAULT_WARMUP_S,
        profile: Annotated[
            Path | None,
            typer.Option(help="write a cProfile of one more segment of the full stage here"),
        ] = None,
        json_path: Annotated[Path | None, typer.Option("--json", help="spec-08 JSON file")] = None,
    ) -> None:
        """CPU time of the remote's command stage per 1 ms step (thread time, simulated
        drawing): the full stage against the baseline without mismatch and monitor."""
        started = _dt.datetime.now(_dt.UTC)
        secs = seconds if seconds is not None else QUICK_SECONDS if quick else DEFAULT_SECONDS
        metrics, rows = measure(secs, segments, warmup_s, profile)
        result = make_result(
            "stage",
            quick=quick,
            params={
                "seconds_per_session": secs,
                "segments": segments,
                "warmup_s": warmup_s,
                "clock": "time.thread_time_ns",
                "sessions": {
                    "full": "the remote's defaults (mismatch and monitor on)",
                    "bare": "mismatch and monitor off (the baseline)",
                },
            },
            metrics=metrics,
            rows=rows,
            started_at=started,
        )
        print_metrics(result)
        for row in rows:
            typer.echo(_row_line(row))
        typer.echo(
            f"control tick p50: full {metrics['full_control_p50_us']:.1f} µs, baseline "
            f"{metrics['bare_control_p50_us']:.1f} µs ({metrics['control_p50_ratio_full_bare']:.2f}×)"
        )
        if profile is not None:
            typer.echo(f"cProfile of the full stage's steps: {profile}")
        write_json(result, json_path)
