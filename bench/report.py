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

from bench.results import git_commit, git_dirty_paths, machine

# the live drawing sweep beside the simulated one: the same conditions (5g-single, these
# delays, algorithm on/off, no loss, no measurement delay), the simulated rows in its result
LIVE_DRAWING_PROFILE = "5g-single"
LIVE_DRAWING_DELAYS_MS = "0,25,50,100,150,200"

# suite -> extra flags for the report run (E1–E6 of spec 07, the transport/rerun suites, the
# live drawing sweep and the daemons' tick/CPU figures); rendered in this order
REPORT_SUITES: dict[str, list[str]] = {
    "transport": ["--tls"],
    "netem": [],
    "loops": [],
    "drawing": [
        "--loss",
        "10,25,50",
        "--loss-model",
        "bernoulli,gilbert-elliott",
        "--repeats",
        "3",
    ],
    "drawing-live": [
        "--live",
        "--with-sim",
        "--profile",
        LIVE_DRAWING_PROFILE,
        "--network-delay-ms",
        LIVE_DRAWING_DELAYS_MS,
        "--measurement-delay-ms",
        "0",
        "--algorithm",
        "on,off",
    ],
    "monitor": [],
    "rerun": [],
    "operator": [],
    "ticks": [],
    # issue 12, build 7: link cuts, daemon kills, a second operator, 10^6 fuzz messages,
    # router restarts, and the 10-minute soak while drawing (finding 9)
    "faults": ["--only", "cuts,kills,second,fuzz,router,soak", "--soak-s", "600"],
}

# suite -> the teleop-bench command that produces it (default: the suite's own name)
SUITE_COMMANDS: dict[str, str] = {"drawing-live": "drawing"}

TARGETS: dict[str, list[tuple[str, str, float, str]]] = {
    # suite: (metric, comparison, bound, what) — checked and printed, never hidden
    "faults": [
        ("crashes", "<=", 0.0, "no daemon died in any case"),
        ("displacement_max_mm", "<=", 0.0, "no fault moved the held robot"),
        (
            "resume_deviation_max_mm",
            "<=",
            1.0,
            "after a hold the robot follows again without a jump (≤ the 1 mm command step)",
        ),
        ("cut_hold_max_ms", "<=", 101.0, "hold ≤ watchdog timeout + 1 period after a cut"),
        ("cut_resume_max_ms", "<=", 1000.0, "both daemons back ≤ 1 s after each link cut"),
        ("cut_disagree_max_ms", "<=", 1000.0, "the daemons never disagree > 1 s after a cut"),
        ("fuzz_messages", ">=", 1e6, "≥ 10⁶ fuzz messages across every key"),
        (
            "foreign_fuzz_displacement_mm",
            "<=",
            0.0,
            "no data outside the operator's identity moved the robot",
        ),
        (
            "fuzz_command_speed_max_m_s",
            "<=",
            0.2501,
            "the remote never commanded its robot faster than its 0.25 m/s limit",
        ),
        (
            "own_identity_tool_speed_max_m_s",
            "<=",
            0.2501,
            "under the operator's own tag the tool ≤ 0.25 m/s over any 20 ms, as the robot "
            "measured it (the samples' send stamps read faster: their poses are older)",
        ),
        (
            "fuzz_ee_outside_workspace",
            "<=",
            0.0,
            "the robot never left the workspace during the fuzz",
        ),
        (
            "router_resume_max_ms",
            "<=",
            1000.0,
            "both daemons back ≤ 1 s after the router is (its ready file)",
        ),
        (
            "router_at_once_outage_max_ms",
            "<=",
            1000.0,
            "router restarted at once: ≤ 1 s from the kill to following again",
        ),
        ("soak_remote_growth_mb", "<=", 5.0, "remote RSS growth ≤ 5 MB over the soak"),
        ("soak_operator_growth_mb", "<=", 5.0, "operator RSS growth ≤ 5 MB over the soak"),
    ],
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
        ("monitor_contacts", "<=", 0.0, "no contact at any speed (SimRobot plant)"),
        ("monitor_min_distance_m", ">=", 0.005, "minimum distance ≥ the 5 mm hard stop"),
        ("monitor_min_abs_det", ">=", 0.001, "|det J| never below the configured floor"),
        ("monitor_slides_unfinished", "<=", 0.0, "every slide along the wall finishes"),
        ("monitor_leave_unfinished", "<=", 0.0, "every singular start is left (|det J| > th_det)"),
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


def suite_argv(suite: str, out_dir: Path, quick: bool) -> list[str]:
    """The ``teleop-bench`` arguments that produce ``out_dir/SUITE.json``."""
    command = SUITE_COMMANDS.get(suite, suite)
    argv = [command, "--json", str(out_dir / f"{suite}.json")]
    if quick:
        argv.append("--quick")
    argv += REPORT_SUITES.get(suite, [])
    if suite == "drawing":
        argv += ["--figures", str(out_dir.parent / "figures")]
    if suite == "drawing-live":
        argv += ["--figures", str(out_dir / "drawing-live")]
    return argv


def _run_suite(suite: str, out_dir: Path, quick: bool, log: Path) -> tuple[bool, float, str]:
    cmd = [sys.executable, "-m", "bench", *suite_argv(suite, out_dir, quick)]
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
        "board_profile",
        "baseline",
        "observer_noise_mm",
        "loss_pct",
        "loss_model",
        "paired_mean_error_mm",
        "along_bias_mm",
        "across_mean_abs_mm",
        "mean_error_mm",
        "max_error_mm",
        "coverage_2mm_pct",
        "false_contact_mm",
        "lost_contact_mm",
        "pattern_error_mm",
        "force_mean_n",
        "force_peak_n",
        "cmd_jerk_p99_m_s3",
    ],
}


def _row_checks(suite: str, rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Targets that are judged on rows rather than on one metric."""
    if suite == "drawing":
        from bench.drawing import check_targets

        return [f"- {line}" for line in check_targets(rows)]
    return []


def _relational_checks(suite: str, metrics: Mapping[str, Any]) -> list[str]:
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
        lines.append(
            f"- {what}: {_fmt(value)}{noise_suffix(metrics, metric)} → "
            f"**{'met' if ok else 'MISSED'}**"
        )
    return lines


def noise_suffix(metrics: Mapping[str, Any], metric: str) -> str:
    """For ``X_<unit>`` with ``X_ci_lo_<unit>`` / ``X_ci_hi_<unit>`` in the metrics: its
    interval, and "below the noise" when the suite flagged ``X_below_noise``."""
    base, _, unit = metric.rpartition("_")
    lo, hi = metrics.get(f"{base}_ci_lo_{unit}"), metrics.get(f"{base}_ci_hi_{unit}")
    if lo is None or hi is None:
        return ""
    span = f"95 % interval [{_fmt(lo)}, {_fmt(hi)}] {unit}"
    if metrics.get(f"{base}_below_noise"):
        return f" (**below the noise**: {span} contains 0, so this figure shows no effect)"
    return f" ({span})"


def _figures(suite: str, result: Mapping[str, Any], fig_dir: Path, stamp: str) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result.get("rows") or []
    made: list[str] = []
    if suite == "drawing" and rows:
        fig, ax = plt.subplots(figsize=(7, 4))
        groups: dict[tuple[Any, ...], list[Mapping[str, Any]]] = {}
        for r in rows:
            if (
                r.get("loss_pct", 0) == 0
                and r.get("mode", "sim") == "sim"
                and r.get("board_profile", "triangle") != "random-walk"
            ):
                name = r.get("baseline") or ("algorithm" if r["algorithm"] else "no prediction")
                key = (name, r["measurement_delay_ms"], r.get("observer_noise_mm") or 0)
                groups.setdefault(key, []).append(r)
        for (name, md, noise), rs in sorted(groups.items(), key=lambda kv: str(kv[0])):
            rs = sorted(rs, key=lambda r: r["network_delay_ms"])
            ax.plot(
                [r["network_delay_ms"] for r in rs],
                [r.get("paired_mean_error_mm", r["mean_error_mm"]) for r in rs],
                marker="o",
                linestyle="-" if name == "algorithm" else "--",
                label=f"{name}, measurement delay {md} ms, observer noise {noise:g} mm",
            )
        ax.set_xlabel("added one-way network delay (ms)")
        ax.set_ylabel("paired ink error, board frame (mm)")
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


def table_text(value: Any) -> str:
    """``value`` as one Markdown table cell: whitespace (newlines) collapsed, pipes escaped."""
    return " ".join(str(value or "").split()).replace("|", "\\|")


def _delay_of(path: Path) -> float:
    """The network delay in a drawing figure's name (``drawing_live_d150_m0_l0``)."""
    for part in path.stem.split("_"):
        if part.startswith("d"):
            try:
                return float(part[1:])
            except ValueError:
                pass
    return math.inf


def _mm(row: Mapping[str, Any] | None, key: str, nd: int = 3) -> str:
    v = _finite((row or {}).get(key))
    return "–" if v is None else f"{v:.{nd}f}"


def _finite(value: Any) -> float | None:
    from bench.targets import finite

    return finite(value)


def live_drawing_sim_rows(
    result: Mapping[str, Any], results_dir: Path
) -> tuple[list[Mapping[str, Any]], str]:
    """The simulated rows the live sweep is compared with, and where they come from: the
    result's own (``drawing --live --with-sim``: the same conditions and profile), else the
    simulated sweep's ``drawing.json`` (its profile may differ: said in the source)."""
    rows = [r for r in result.get("rows") or [] if r.get("mode") == "sim"]
    if rows:
        return rows, "run by the same command with `--with-sim`: same conditions, same profile"
    path = results_dir / "drawing.json"
    if not path.exists():
        return [], "no simulated rows (neither `--with-sim` nor docs/results/drawing.json)"
    other = json.loads(path.read_text())
    rows = [r for r in other.get("rows") or [] if r.get("mode", "sim") == "sim"]
    prof = (other.get("params") or {}).get("profile")
    return rows, f"simulated rows from docs/results/drawing.json (profile {prof})"


def live_drawing_lines(result: Mapping[str, Any], results_dir: Path) -> list[str]:
    """The drawing-live section: the agreement target per delay (met / MISSED), the live
    and simulated cells side by side, and the live sessions' own figures."""
    from bench.drawing import AGREEMENT_MM, agreement_lines, live_vs_sim

    live_rows = [r for r in result.get("rows") or [] if r.get("mode") == "live"]
    sim_rows, source = live_drawing_sim_rows(result, results_dir)
    cells = live_vs_sim(live_rows, sim_rows)
    prof = (result.get("params") or {}).get("profile")
    lines = [
        f"`teleop-bench drawing --live`: both daemons as processes over Zenoh through the "
        f"`teleop-netem` proxy (profile `{prof}`, the delay added one-way in each direction), "
        f"in real time; beside them the same conditions in simulated time ({source}). "
        "Errors in mm, coverage in % of virtual ink with real ink within 2 mm.",
        "",
    ]
    if not cells:
        return [*lines, "No live or simulated rows in the result.", ""]
    lines += [
        "Targets:",
        "",
        *[f"- {line}" for line in agreement_lines(cells)],
        "",
        f"{sum(c['met'] for c in cells)} of {len(cells)} delays met (|live − sim| mean error "
        f"with the algorithm ≤ {AGREEMENT_MM:g} mm).",
        "",
        "| delay (ms) | algorithm | sim mean | sim max | sim coverage | live mean | live max "
        "| live coverage | live − sim mean | agree ≤ 0.3 mm |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in cells:
        for alg in (True, False):
            sim, live = c["sim_on" if alg else "sim_off"], c["live_on" if alg else "live_off"]
            diff = None
            lv, sm = (
                _finite((live or {}).get("mean_error_mm")),
                _finite((sim or {}).get("mean_error_mm")),
            )
            if lv is not None and sm is not None:
                diff = lv - sm
            verdict = ("**met**" if c["met"] else "**MISSED**") if alg else ""
            lines.append(
                f"| {c['network_delay_ms']:g} | {'on' if alg else 'off'} | {_mm(sim, 'mean_error_mm')} "
                f"| {_mm(sim, 'max_error_mm')} | {_mm(sim, 'coverage_2mm_pct', 1)} "
                f"| {_mm(live, 'mean_error_mm')} | {_mm(live, 'max_error_mm')} "
                f"| {_mm(live, 'coverage_2mm_pct', 1)} "
                f"| {'–' if diff is None else f'{diff:+.3f}'} | {verdict} |"
            )
    lines += [
        "",
        "Live sessions:",
        "",
        "| delay (ms) | algorithm | wall (s) | echo RTT p50 (ms) | UDP dropped (%) | TCP retx "
        "| lost (operator / remote) | alarms | real / virtual ink points | error |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(live_rows, key=lambda r: (r["network_delay_ms"], not r["algorithm"])):
        lines.append(
            f"| {r['network_delay_ms']:g} | {'on' if r['algorithm'] else 'off'} "
            f"| {_fmt(r.get('wall_s'))} | {_fmt(r.get('rtt_echo_p50_ms'))} "
            f"| {_fmt(r.get('udp_drop_pct'))} | {_fmt(r.get('tcp_retx'))} "
            f"| {_fmt(r.get('operator_lost'))} / {_fmt(r.get('remote_lost'))} "
            f"| {_fmt(r.get('alarms'))} | {_fmt(r.get('real_ink_points'))} / "
            f"{_fmt(r.get('virtual_ink_points'))} | {table_text(r.get('error'))} |"
        )
    lines.append("")
    return lines


def _live_drawing_figure(
    result: Mapping[str, Any], results_dir: Path, fig_dir: Path, stamp: str
) -> Path | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from bench.drawing import live_vs_sim

    live_rows = [r for r in result.get("rows") or [] if r.get("mode") == "live"]
    sim_rows, _ = live_drawing_sim_rows(result, results_dir)
    cells = live_vs_sim(live_rows, sim_rows)
    if not cells:
        return None
    fig, ax = plt.subplots(figsize=(7, 4))
    for key, label, style in (
        ("sim_on", "simulated, algorithm on", ("tab:blue", "-", "o")),
        ("live_on", "live, algorithm on", ("tab:blue", ":", "s")),
        ("sim_off", "simulated, algorithm off", ("tab:red", "-", "o")),
        ("live_off", "live, algorithm off", ("tab:red", ":", "s")),
    ):
        pts = [(c["network_delay_ms"], _finite((c[key] or {}).get("mean_error_mm"))) for c in cells]
        xs = [d for d, v in pts if v is not None]
        ys = [v for _, v in pts if v is not None]
        if xs:
            color, ls, marker = style
            ax.plot(
                xs,
                ys,
                color=color,
                linestyle=ls,
                marker=marker,
                fillstyle="none" if key.startswith("live") else "full",
                label=label,
            )
    ax.set_xlabel("added one-way network delay (ms)")
    ax.set_ylabel("mean ink error, board frame (mm)")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(
        f"drawing error vs delay, live vs simulated ({(result.get('params') or {}).get('profile')})",
        fontsize=10,
    )
    fig.text(0.01, 0.01, stamp, fontsize=6)
    fig_dir.mkdir(parents=True, exist_ok=True)
    path = fig_dir / "error_vs_delay_live_sim.png"
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def netem_added_rtt_ms(results_dir: Path, size_bytes: int = 64) -> dict[str, float]:
    """Per emulator profile, the median RTT the netem suite measured for ``size_bytes``
    datagrams (what a link adds to loop B); empty without ``netem.json``."""
    path = results_dir / "netem.json"
    if not path.exists():
        return {}
    out: dict[str, float] = {}
    for r in json.loads(path.read_text()).get("rows") or []:
        v = _finite(r.get("rtt_p50_ms"))
        if r.get("size_bytes") == size_bytes and v is not None and r.get("profile"):
            out[str(r["profile"])] = v
    return out


def extra_sections(suite: str, result: Mapping[str, Any], results_dir: Path) -> list[str]:
    """Sections derived from a suite's result: E4 (command smoothness) from the drawing rows,
    E5 (perception budget) from the loops metrics and the netem RTTs."""
    if suite == "drawing":
        from bench.drawing import smoothness_lines, spread_lines

        table = smoothness_lines(result.get("rows") or [])
        spread = spread_lines(result.get("rows") or [])
        head = (
            [
                "## E2: run-to-run spread",
                "",
                "Each loss-free simulated row the seed changes (observer noise, the random-walk "
                "board) was run with consecutive seeds (`teleop-bench drawing --repeats N`); "
                "the targets above hold at every seed (worst seed's error and coverage), and "
                "the baseline ratios are given per seed.",
                "",
                *spread,
                "",
            ]
            if spread
            else []
        )
        if not table:
            return head
        return [
            *head,
            "## E4: robot command smoothness",
            "",
            "Simulated: the robot command stream of each drawing condition above (250 Hz "
            "controller), with and without the algorithm, across loss (`teleop-bench drawing`).",
            "",
            *table,
            "",
        ]
    if suite == "transport":
        from bench.transport import tls_markdown_lines

        table = tls_markdown_lines(result.get("metrics") or {})
        return ["### TLS cost", "", *table] if table else []
    if suite == "loops":
        from bench.perception import markdown_lines

        rtts = {"no added delay": 0.0, **netem_added_rtt_ms(results_dir)}
        src = " and the netem suite's 64 B median RTT per profile" if len(rtts) > 1 else ""
        return [
            "## E5: perception budget",
            "",
            *markdown_lines(result.get("metrics") or {}, rtts, src),
        ]
    return []


def _custom_section(
    suite: str, result: Mapping[str, Any], docs: Path, stamp: str
) -> list[str] | None:
    """The body of a suite rendered by its own tables (None: the generic tables)."""
    if suite == "drawing-live":
        lines = live_drawing_lines(result, docs / "results")
        sub = docs / "results" / "drawing-live"  # its figures live beside its JSON
        fig = _live_drawing_figure(result, docs / "results", sub, stamp)
        if fig is not None:
            lines += [f"![drawing-live](results/drawing-live/{fig.name})", ""]
        for p in sorted(sub.glob("drawing_live_*.png"), key=lambda p: (_delay_of(p), p.name)):
            lines += [f"![{p.stem}](results/drawing-live/{p.name})", ""]
        return lines
    if suite == "ticks":
        from bench.ticks import markdown_lines

        return markdown_lines(result)
    if suite == "monitor":
        return monitor_lines(result)
    if suite == "faults":
        from bench.faults import markdown_lines as faults_lines

        checks = _check(result.get("metrics", {}), suite)
        return [*(["Targets:", "", *checks, ""] if checks else []), *faults_lines(dict(result))]
    return None


def monitor_lines(result: Mapping[str, Any]) -> list[str]:
    """E6: targets (the slide against both Servo baselines, "did not finish in N s" where a
    baseline does not), the per-scenario tables, then the metrics."""
    from bench.monitor import markdown_lines, slide_check_lines

    metrics = result.get("metrics") or {}
    checks = _check(metrics, "monitor") + slide_check_lines(result)
    lines = ["## E6: state monitor", ""]
    if checks:
        lines += ["Targets:", "", *checks, ""]
    lines += markdown_lines(result)
    if metrics:
        lines += ["| metric | value |", "|---|---|"]
        lines += [f"| `{k}` | {_fmt(v)} |" for k, v in metrics.items()]
        lines.append("")
    return lines


class DirtyTreeError(Exception):
    """``teleop-bench report`` was asked to write docs/RESULTS.md from uncommitted code."""


def check_clean_tree(docs: Path, allow_dirty: bool) -> list[str]:
    """The uncommitted paths outside ``docs`` (the report's own output); raises
    :class:`DirtyTreeError` when there are any and ``allow_dirty`` is off."""
    dirty = git_dirty_paths(exclude=[docs]) or []
    if dirty and not allow_dirty:
        shown = ", ".join(dirty[:5]) + (f" and {len(dirty) - 5} more" if len(dirty) > 5 else "")
        raise DirtyTreeError(
            f"refusing to write {docs / 'RESULTS.md'} from a dirty tree ({len(dirty)} "
            f"uncommitted path(s): {shown}); commit first, or pass --allow-dirty for a "
            "development report stamped as such"
        )
    return dirty


def provenance_lines(commit: str, dirty: Sequence[str] | None) -> list[str]:
    """The report's first lines after the title: the commit, and a loud stamp when the tree
    was dirty (``--allow-dirty``)."""
    if not dirty:
        return [f"Generated from commit `{commit}` (clean tree)."]
    shown = ", ".join(f"`{p}`" for p in dirty[:10]) + (
        f" and {len(dirty) - 10} more" if len(dirty) > 10 else ""
    )
    return [
        f"**DEVELOPMENT REPORT — generated with `--allow-dirty` from commit `{commit}` plus "
        f"uncommitted changes** in {shown}: these figures belong to no commit.",
    ]


def render(
    docs: Path,
    runs: Mapping[str, tuple[bool, float, str]] | None = None,
    *,
    dirty: Sequence[str] | None = None,
) -> Path:
    """Write ``docs/RESULTS.md`` from ``docs/results/*.json`` (``dirty``: the uncommitted
    paths it was allowed to be generated with)."""
    results_dir = docs / "results"
    fig_dir = docs / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    commit = git_commit() or "unknown"
    mach = machine()
    lines = [
        "# Results",
        "",
        *provenance_lines(commit, dirty),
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
        measured = str(result.get("commit") or "unknown")
        if measured != commit:
            # a suite re-rendered from an earlier run (--only, --from-json): said, not hidden
            lines += [
                f"**Measured at commit `{measured[:12]}`, not at this report's commit "
                f"`{commit[:12]}`** (this suite was not rerun for this report).",
                "",
            ]
        custom = _custom_section(suite, result, docs, stamp)
        if custom is not None:
            lines += custom
            continue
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
        lines += extra_sections(suite, result, results_dir)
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
        allow_dirty: bool = typer.Option(
            False,
            "--allow-dirty",
            help="development only: run from uncommitted code; the report says so at the top",
        ),
    ) -> None:
        """Run E1–E6 (transport, netem, loops, drawing, monitor, rerun), the live drawing
        sweep (drawing-live), the operator suite and the daemons' tick/CPU figures (ticks),
        and regenerate docs/RESULTS.md with tables and PNG figures."""
        results_dir = docs / "results"
        results_dir.mkdir(parents=True, exist_ok=True)
        runs: dict[str, tuple[bool, float, str]] = {}
        unknown = [s for s in only if s not in REPORT_SUITES]
        if unknown:
            raise typer.BadParameter(
                f"unknown suite {', '.join(unknown)}; known: {', '.join(REPORT_SUITES)}",
                param_hint="--only",
            )
        try:
            dirty = check_clean_tree(docs, allow_dirty)
        except DirtyTreeError as exc:
            typer.echo(f"DirtyTreeError: {exc}", err=True)
            raise typer.Exit(1) from None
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
        out = render(
            docs,
            {k: (bool(v[0]), float(v[1]), str(v[2])) for k, v in known.items()},
            dirty=dirty,
        )
        typer.echo(f"wrote {out}")
