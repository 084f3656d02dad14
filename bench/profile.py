"""``teleop-bench profile``: where the daemons' time goes, live, with py-spy.

Runs the demo's live session (:func:`bench.demo.demo_options`: remote, ``teleop-netem``,
operator on loopback, drawing) and, once the three processes are up, attaches ``py-spy
record -f raw --nonblocking --threads`` (200 Hz by default) to the remote and to the operator
daemon (their pids from the :class:`bench.live.LiveSession`'s child processes: both run as
``python -c "from … import main; main()"``) for most of the run. ``--nonblocking`` reads the
daemon without pausing it. Per daemon it writes:

- ``<out>/remote.raw.txt``, ``<out>/operator.raw.txt``: py-spy's collapsed stacks, one
  ``frame;frame;…;frame count`` line per distinct stack, the first frame the thread;
- ``<out>/remote.svg``, ``<out>/operator.svg``: those samples as a flame graph per function
  (an icicle, callers above callees; hover a frame for its name and share), drawn by
  :func:`flamegraph_svg`. One recorder per daemon feeds both: a second py-spy for its own
  SVG format would double the sampling cost, measured at 8-9 % of a core per recorder at
  200 Hz on our 2-core machines.

:func:`summarise` reads the raw stacks into the share of samples per thread and the top
functions by inclusive share (samples whose stack holds the function, any line of it) beside
their self share (samples where it is the innermost frame); :func:`markdown` writes them,
with the run's loop rates, tick durations and CPU (the recorders' own included), to
``<out>/profile.md``. py-spy leaves out idle threads (sleeping, waiting), so the shares are
of *active* samples; ``samples / (rate × seconds)`` is the average number of threads running
Python.

py-spy reads another process's memory: it needs root (or ``CAP_SYS_PTRACE``, or
``kernel.yama.ptrace_scope = 0`` for a child of the caller).
"""

from __future__ import annotations

import datetime as _dt
import html
import re
import shutil
import signal
import subprocess
import sys
import zlib
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import typer

from shared.errors import TeleopError

DAEMONS = ("remote", "operator")
CONTROLLER = "controller"  # the remote's controller process (remote_daemon.stage_proc)
# the recorders' SCHED_FIFO priority above the daemons' (when those run real-time): in the
# normal class py-spy itself waits behind the real-time processes and samples a daemon only
# when it blocks, so its profile over-counts what ends in a syscall (measured in the demo: a
# Zenoh put read 12 % of the remote's samples and 80 % of its tick, against 24 µs of a 219 µs
# tick timed in place; 430 samples of an expected 3 000)
RECORDER_FIFO_ABOVE = 5
DEFAULT_RATE_HZ = 200
DEFAULT_DURATION_S = 20.0
LEAD_OUT_S = 2.0  # stop recording this long before the operator's run ends
_LINENO = re.compile(r" \(([^()]*):\d+\)$")


class ProfileError(TeleopError):
    """py-spy is missing, could not attach, or wrote nothing."""


# ---------------------------------------------------------------------------- raw stacks


def parse_raw(text: str) -> list[tuple[tuple[str, ...], int]]:
    """``(frames outermost first, count)`` per line of py-spy's raw (collapsed) format;
    blank lines are skipped, a line without a trailing count is a ProfileError."""
    out = []
    for n, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line:
            continue
        stack, sep, count = line.rpartition(" ")
        if not sep or not count.isdigit():
            raise ProfileError(f"raw profile line {n}: no trailing sample count: {line[:80]!r}")
        out.append((tuple(stack.split(";")), int(count)))
    return out


def frame_key(frame: str) -> str:
    """A frame without its line number: ``tick (remote_daemon/core.py:412)`` →
    ``tick (remote_daemon/core.py)``."""
    return _LINENO.sub(r" (\1)", frame)


def _is_thread(frame: str) -> bool:
    return frame.startswith("thread (") or frame.startswith("process ")


@dataclass
class ProfileSummary:
    """Sample counts of one recording (see :func:`summarise`)."""

    total: int
    threads: list[tuple[str, int]]
    inclusive: list[tuple[str, int]]
    self_: dict[str, int] = field(default_factory=dict)

    def share(self, count: int) -> float:
        return 100.0 * count / self.total if self.total else 0.0


def summarise(stacks: Iterable[tuple[Sequence[str], int]], top: int = 25) -> ProfileSummary:
    """Per thread, and the ``top`` functions by inclusive share (each counted once per
    stack, whatever the recursion), with their self (innermost-frame) counts."""
    total = 0
    threads: Counter[str] = Counter()
    inclusive: Counter[str] = Counter()
    self_: Counter[str] = Counter()
    for frames, count in stacks:
        total += count
        thread = [f for f in frames if _is_thread(f)]
        threads[thread[-1] if thread else "(all threads)"] += count
        funcs = [frame_key(f) for f in frames if not _is_thread(f)]
        for f in set(funcs):
            inclusive[f] += count
        if funcs:
            self_[funcs[-1]] += count
    return ProfileSummary(
        total, threads.most_common(), inclusive.most_common(top), dict(self_.most_common())
    )


def markdown(
    summaries: Mapping[str, ProfileSummary],
    *,
    rate_hz: int,
    record_s: float,
    header: Sequence[str] = (),
    top: int = 25,
) -> str:
    """The ``profile.md`` text: ``header`` lines, then per daemon its threads and top frames."""
    lines = ["# py-spy profile of the live demo", "", *header, ""]
    for name, s in summaries.items():
        expected = rate_hz * record_s
        busy = s.total / expected if expected else 0.0
        lines += [
            f"## {name}",
            "",
            f"{s.total} active samples in {record_s:.1f} s at {rate_hz} Hz: {busy:.2f} threads "
            "running Python on average.",
            "",
            "| thread | share |",
            "|---|---:|",
            *(f"| `{t}` | {s.share(c):.1f} % |" for t, c in s.threads),
            "",
            f"Top {min(top, len(s.inclusive))} functions by inclusive share (self: innermost):",
            "",
            "| inclusive | self | function |",
            "|---:|---:|---|",
            *(
                f"| {s.share(c):.1f} % | {s.share(s.self_.get(f, 0)):.1f} % | `{f}` |"
                for f, c in s.inclusive[:top]
            ),
            "",
        ]
    return "\n".join(lines)


# ---------------------------------------------------------------------------- flame graph

SVG_WIDTH = 1200
ROW_PX = 16
MIN_WIDTH_PX = 0.3  # narrower frames (and their callees) are left out of the drawing


@dataclass
class _Node:
    count: int = 0
    children: dict[str, _Node] = field(default_factory=dict)


def _colour(name: str) -> str:
    h = zlib.crc32(name.encode())
    return f"rgb({205 + h % 50},{(h >> 8) % 180 + 40},{(h >> 16) % 55})"


def flamegraph_svg(stacks: Iterable[tuple[Sequence[str], int]], title: str) -> str:
    """A static flame graph of collapsed stacks: one row per stack depth, the root ("all")
    on top, each frame as wide as its samples; hovering shows name, samples and share.
    Frames are merged per function (:func:`frame_key`; the raw file keeps the lines)."""
    root = _Node()
    for frames, count in stacks:
        root.count += count
        node = root
        for f in frames:
            node = node.children.setdefault(frame_key(f), _Node())
            node.count += count
    total = root.count or 1
    scale = (SVG_WIDTH - 20) / total
    top = 40
    rects: list[str] = []
    depth_max = 0

    def draw(name: str, node: _Node, x: float, depth: int) -> None:
        nonlocal depth_max
        w = node.count * scale
        if w < MIN_WIDTH_PX:
            return
        depth_max = max(depth_max, depth)
        y = top + depth * ROW_PX
        tip = html.escape(f"{name} ({node.count} samples, {100.0 * node.count / total:.2f} %)")
        label = name if len(name) * 7 < w - 6 else name[: max(0, int((w - 6) / 7) - 2)] + ".."
        text = (
            f'<text x="{x + 3:.1f}" y="{y + 11.5:.1f}">{html.escape(label)}</text>'
            if w > 21
            else ""
        )
        rects.append(
            f'<g><title>{tip}</title><rect x="{x:.2f}" y="{y}" width="{w:.2f}" '
            f'height="{ROW_PX - 1}" rx="2" fill="{_colour(name)}"/>{text}</g>'
        )
        cx = x
        for child_name, child in sorted(node.children.items()):
            draw(child_name, child, cx, depth + 1)
            cx += child.count * scale

    draw("all", root, 10.0, 0)
    height = top + (depth_max + 1) * ROW_PX + 20
    return (
        f'<?xml version="1.0" standalone="no"?>\n'
        f'<svg version="1.1" xmlns="http://www.w3.org/2000/svg" width="{SVG_WIDTH}" '
        f'height="{height}" viewBox="0 0 {SVG_WIDTH} {height}">\n'
        "<style>text { font-family: monospace; font-size: 11px; pointer-events: none }"
        " rect:hover { stroke: black; stroke-width: 0.5 }</style>\n"
        f'<rect width="100%" height="100%" fill="#f8f8f0"/>\n'
        f'<text x="{SVG_WIDTH / 2}" y="24" text-anchor="middle" style="font-size: 15px">'
        f"{html.escape(title)}</text>\n" + "\n".join(rects) + "\n</svg>\n"
    )


# ---------------------------------------------------------------------------- recorders


def find_py_spy() -> str:
    """The py-spy next to this interpreter (the venv's), else the one on PATH."""
    local = Path(sys.executable).parent / "py-spy"
    if local.exists():
        return str(local)
    found = shutil.which("py-spy")
    if found is None:
        raise ProfileError("py-spy not found: install the dev extras (pip install py-spy)")
    return found


def py_spy_argv(
    py_spy: str,
    pid: int,
    fmt: str,
    output: Path,
    *,
    rate_hz: int,
    duration_s: float,
    native: bool = False,
) -> list[str]:
    argv = [
        py_spy,
        "record",
        "--pid",
        str(pid),
        "--format",
        fmt,
        "--output",
        str(output),
        "--rate",
        str(rate_hz),
        "--duration",
        str(max(1, round(duration_s))),
        "--nonblocking",
        "--threads",
    ]
    return [*argv, "--native"] if native else argv


@dataclass
class Recorder:
    """One running ``py-spy record``."""

    name: str
    output: Path
    proc: subprocess.Popen[str]
    scheduling: str = "normal"  # its class: "SCHED_FIFO n", "normal" or "normal (refused)"

    def finish(self, timeout_s: float) -> str:
        """Wait for it to end (SIGINT — py-spy then writes what it has — if it has not by
        ``timeout_s``); its stderr."""
        try:
            _, err = self.proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.send_signal(signal.SIGINT)
            try:
                _, err = self.proc.communicate(timeout=15.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                _, err = self.proc.communicate()
        return err or ""


def controller_pid(remote_pid: int) -> int | None:
    """The remote daemon's controller process (its child running ``remote_daemon.stage_proc``),
    or None (``--controller inline``, or not started yet)."""
    for task in Path(f"/proc/{remote_pid}/task").glob("*/children"):
        try:
            children = task.read_text().split()
        except OSError:
            continue
        for child in children:
            try:
                cmd = Path(f"/proc/{child}/cmdline").read_bytes()
            except OSError:
                continue
            if b"remote_daemon.stage_proc" in cmd:
                return int(child)
    return None


def start_recorders(
    pids: Mapping[str, int],
    out_dir: Path,
    *,
    rate_hz: int,
    duration_s: float,
    native: bool = False,
    fifo_priority: int | None = None,
) -> list[Recorder]:
    """One raw recorder per process in ``pids`` (the daemons, and the controller process
    if it runs) → ``<out_dir>/<name>.raw.txt``; in SCHED_FIFO ``fifo_priority`` if given."""
    from bench.live import fifo_process

    py_spy = find_py_spy()
    recs = []
    for name, pid in pids.items():
        output = out_dir / f"{name}.raw.txt"
        output.unlink(missing_ok=True)
        argv = py_spy_argv(
            py_spy, pid, "raw", output, rate_hz=rate_hz, duration_s=duration_s, native=native
        )
        proc = subprocess.Popen(
            argv,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        rec = Recorder(name, output, proc)
        if fifo_priority:
            # every thread it has; the ones it starts later inherit the class
            ok = fifo_process(proc.pid, fifo_priority)
            rec.scheduling = f"SCHED_FIFO {fifo_priority}" if ok else "normal (refused)"
        recs.append(rec)
    return recs


def write_outputs(
    name: str, out_dir: Path, *, rate_hz: int, record_s: float, top: int = 25
) -> ProfileSummary:
    """``<name>.svg`` from ``<name>.raw.txt``; the raw stacks' summary."""
    raw = out_dir / f"{name}.raw.txt"
    stacks = parse_raw(raw.read_text())
    (out_dir / f"{name}.svg").write_text(
        flamegraph_svg(
            stacks,
            f"teleop-{name}: {sum(c for _, c in stacks)} samples at {rate_hz} Hz over "
            f"{record_s:.0f} s (py-spy --nonblocking --threads)",
        )
    )
    return summarise(stacks, top)


def _fmt(v: Any, unit: str = "", nd: int = 1) -> str:
    from bench.targets import finite

    f = finite(v)
    return "–" if f is None else f"{f:.{nd}f}{unit}"


def run_header(
    res: Any, cpu: Mapping[str, Mapping[str, Any]], opts: Any, *, rate_hz: int, record_s: float
) -> list[str]:
    """The run's context for ``profile.md``: what ran, loop rates, ticks, CPU."""
    from bench.results import git_commit

    lines = [
        f"Recorded {_dt.datetime.now().isoformat(timespec='seconds')} at commit "
        f"{(git_commit() or 'unknown')[:12]}: `teleop-bench demo` set-up (emulator profile "
        f"`{opts.profile}`, {opts.duration_s:g} s), py-spy `record --nonblocking --threads "
        f"--rate {rate_hz}` for {record_s:.0f} s of it, one recorder per daemon.",
        "",
        "| process | loop rate | tick p50 | tick p99 | CPU over the run (one core) |",
        "|---|---:|---:|---:|---:|",
    ]
    for name, stats in (("operator", res.operator_stats), ("remote", res.remote_stats)):
        p = stats.get("period") or {}
        lines.append(
            f"| {name} | {_fmt(p.get('rate_hz'), ' Hz')} | {_fmt(p.get('step_p50_us'), ' µs', 0)}"
            f" | {_fmt(p.get('step_p99_us'), ' µs', 0)} | "
            f"{_fmt((cpu.get(name) or {}).get('cpu_pct'), ' %')} |"
        )
    others = [k for k in cpu if k not in ("operator", "remote")]
    for name in others:
        lines.append(f"| {name} | | | | {_fmt(cpu[name].get('cpu_pct'), ' %')} |")
    return lines


def register(app: typer.Typer) -> None:
    @app.command("profile")
    def profile_cmd(
        duration_s: Annotated[
            float, typer.Option(help="the operator's run time (s)")
        ] = DEFAULT_DURATION_S,
        profile: Annotated[
            str, typer.Option(help="emulator profile (name or .toml)")
        ] = "5g-single",
        rate: Annotated[int, typer.Option(min=1, max=1000, help="py-spy samples per second")] = (
            DEFAULT_RATE_HZ
        ),
        native: Annotated[
            bool, typer.Option("--native", help="py-spy --native: C/C++ frames too")
        ] = False,
        viz: Annotated[
            bool, typer.Option("--viz/--no-viz", help="the daemons save Rerun recordings (demo)")
        ] = True,
        background_load: Annotated[
            int, typer.Option(min=0, help="processes keeping a core busy (as the demo's)")
        ] = 0,
        top: Annotated[int, typer.Option(min=1, help="functions listed per daemon")] = 25,
        out: Annotated[
            Path | None, typer.Option(help="output directory (default runs/profile-<timestamp>)")
        ] = None,
    ) -> None:
        """Run the demo live with py-spy on both daemons: <out>/remote.svg, operator.svg
        (flamegraphs) and profile.md (top functions by inclusive share)."""
        from rich.console import Console

        from bench.demo import demo_options, run_session
        from bench.live import LiveSession
        from bench.load import BackgroundLoad

        find_py_spy()  # fail before starting anything
        console = Console()
        stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
        out_dir = (out or Path("runs") / f"profile-{stamp}").resolve()
        out_dir.mkdir(parents=True, exist_ok=True)
        opts = demo_options(profile=profile, duration_s=duration_s, viz_rrd=viz)
        record_s = max(1.0, duration_s - LEAD_OUT_S)
        recorders: list[Recorder] = []
        rt = opts.sched_fifo_priority
        fifo = min(99, rt + RECORDER_FIFO_ABOVE) if rt else None

        def attach(pids: Mapping[str, int]) -> dict[str, int]:
            targets = {name: pids[name] for name in DAEMONS}
            stage = controller_pid(pids["remote"])
            if stage is not None:
                targets[CONTROLLER] = stage
            recorders.extend(
                start_recorders(
                    targets,
                    out_dir,
                    rate_hz=rate,
                    duration_s=record_s,
                    native=native,
                    fifo_priority=fifo,
                )
            )
            return {f"py-spy {r.name}": r.proc.pid for r in recorders}

        console.print(
            f"[bold]teleop profile[/]: the demo ({profile}, {duration_s:g} s) with py-spy at "
            f"{rate} Hz on both daemons for {record_s:.0f} s → {out_dir}"
        )
        try:
            with BackgroundLoad(background_load) as load:
                extra = {f"load {i + 1}": pid for i, pid in enumerate(load.pids)}
                res, cpu = run_session(
                    LiveSession(opts, out_dir), console, extra_pids=extra, on_started=attach
                )
        finally:
            classes = {r.name: r.scheduling for r in recorders}
            errors = {r.name: r.finish(timeout_s=30.0) for r in recorders}
        summaries: dict[str, ProfileSummary] = {}
        for name in [r.name for r in recorders]:
            if not (out_dir / f"{name}.raw.txt").exists():
                err = " | ".join(e.strip() for k, e in errors.items() if k == name and e.strip())
                raise ProfileError(f"py-spy wrote no profile of the {name} daemon: {err[-400:]}")
            summaries[name] = write_outputs(name, out_dir, rate_hz=rate, record_s=record_s, top=top)
        header = run_header(res, cpu, opts, rate_hz=rate, record_s=record_s)
        header.append("")
        header.append(
            "Recorders' scheduling: "
            + ", ".join(f"{k} {v}" for k, v in classes.items())
            + (
                " (below real-time daemons: a recorder samples them only when they block, "
                "the shares are biased toward system calls)"
                if rt and any(not v.startswith("SCHED_FIFO") for v in classes.values())
                else ""
            )
        )
        md = out_dir / "profile.md"
        md.write_text(markdown(summaries, rate_hz=rate, record_s=record_s, header=header, top=top))
        console.rule("profile")
        for line in header[2:]:
            console.print(line, highlight=False, markup=False, soft_wrap=True)
        for name, s in summaries.items():
            console.print(f"{name}: {s.total} active samples; top functions (inclusive / self):")
            for f, c in s.inclusive[:10]:
                console.print(
                    f"  {s.share(c):5.1f} % {s.share(s.self_.get(f, 0)):5.1f} %  {f}",
                    highlight=False,
                    markup=False,
                    soft_wrap=True,
                )
        console.print("flamegraphs: " + " ".join(str(out_dir / f"{n}.svg") for n in summaries))
        console.print(f"summary: {md}", highlight=False)
