"""``teleop-bench drawing``: the published drawing experiment (spec 02, 07: E2 and E4).

A scripted operator draws the square with its inscribed circle on the *twin* whiteboard (it
follows the pattern in the twin board's frame, as a person follows a moving board); the remote
robot replays the motion τ later on the *real* board, which slides and tilts. Real ink (in the
real board's frame) is scored against the operator's virtual ink (in the twin board's frame),
with and without the demonstration-mismatch algorithm, across network delay, measurement delay
and packet loss.

Two modes:

- **sim** (default): the real :class:`~operator_daemon.core.OperatorCore` and
  :class:`~remote_daemon.core.RemoteCore` in one process over a
  :class:`~shared.transport.MemoryNetwork` whose links are the emulator's seeded impairment
  model (:mod:`netem.model`), stepped 1 ms at a time on a simulated clock: fast, deterministic,
  for sweeps. Conditions run in parallel worker processes.
- **live** (``--live``): both daemons as processes over real Zenoh through the
  ``teleop-netem`` proxy, in real time (:mod:`bench.live`).
"""

from __future__ import annotations

import datetime as _dt
import itertools
import math
import os
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import typer

from bench.conditions import (
    NOISE_ORIENTATION_DEG,
    NOISE_POSITION_M,
    PREDICTIONS,
    BoardMotion,
    Condition,
    drawing_row,
    link_profile,
    pattern_polyline,
)
from bench.results import make_result, print_metrics, write_json
from bench.scoring import score_drawing
from bench.smoothness import path_smoothness
from bench.targets import finite
from shared.errors import ConfigError


def run_sim(cond: Condition) -> dict[str, Any]:
    """Run one condition in simulated time; return its spec-08 row plus the raw ink."""
    from bench.sim import SimSession

    started = time.monotonic()
    with SimSession.for_drawing(cond, link_profile(cond)) as sim:
        sim.run()
        real = sim.real_ink()
        virtual = sim.virtual_ink()
        extra = sim.summary()
        extra.update(
            {k: round(v, 4) for k, v in path_smoothness(*sim.commands()).items() if np.isfinite(v)}
        )
    pattern = pattern_polyline(cond)
    score = score_drawing(
        real["xy"],
        virtual["xy"],
        pattern,
        real["force_n"],
        real_seq=real["seq"],
        virtual_seq=virtual["seq"],
    )
    row = drawing_row(cond, "sim", score.as_dict())
    row.update({"wall_s": round(time.monotonic() - started, 2), **extra})
    row["_real_xy"] = real["xy"].tolist()
    row["_virtual_xy"] = virtual["xy"].tolist()
    return row


def _floats(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ConfigError(f"expected a comma-separated list of numbers, got {text!r}") from None


def _bools(text: str) -> list[bool]:
    out = []
    for x in text.split(","):
        x = x.strip().lower()
        if x in {"on", "true", "1", "yes"}:
            out.append(True)
        elif x in {"off", "false", "0", "no"}:
            out.append(False)
        elif x:
            raise ConfigError(f"--algorithm takes on,off; got {x!r}")
    return out


def conditions(
    delays: Sequence[float],
    meas: Sequence[float],
    algorithms: Sequence[bool],
    losses: Sequence[float],
    base: Condition,
) -> list[Condition]:
    out = []
    for d, m, a, loss in itertools.product(delays, meas, algorithms, losses):
        out.append(
            replace(base, network_delay_ms=d, measurement_delay_ms=m, algorithm=a, loss_pct=loss)
        )
    return out


def with_baselines(conds: Sequence[Condition], predictions: Sequence[str]) -> list[Condition]:
    """Each algorithm-off condition once per twin prediction (the no-algorithm baselines:
    ``motion-law`` is the strongest a user has without the algorithm, ``none`` the plain one);
    algorithm-on conditions unchanged."""
    out: list[Condition] = []
    for c in conds:
        if c.algorithm:
            out.append(c)
        else:
            out += [replace(c, prediction=p) for p in predictions]
    return out


def with_noise(conds: Sequence[Condition], levels: Sequence[bool]) -> list[Condition]:
    """Each condition once per observer-noise level (off: noise-free; on: σ =
    :data:`NOISE_POSITION_M` / :data:`NOISE_ORIENTATION_DEG` per axis)."""
    return [
        replace(
            c,
            observer_position_noise_m=NOISE_POSITION_M if on else 0.0,
            observer_orientation_noise_deg=NOISE_ORIENTATION_DEG if on else 0.0,
        )
        for c in conds
        for on in levels
    ]


def _predictions(text: str) -> list[str]:
    out = [x.strip() for x in text.split(",") if x.strip()]
    for x in out:
        if x not in PREDICTIONS:
            raise ConfigError(f"--prediction takes {', '.join(PREDICTIONS)}; got {x!r}")
    return out


# the figures whose run-to-run spread the sweep reports (``--repeats``)
REPEAT_FIELDS = ("paired_mean_error_mm", "coverage_2mm_pct", "max_error_mm")


def _random(c: Condition) -> bool:
    """Whether the seed changes the condition's run: observer noise, link loss or jitter
    drawn from the seed, or a random-walk board. Without them a simulated run is
    deterministic (the same figures on every rerun, whatever the seed)."""
    return bool(
        c.observer_position_noise_m
        or c.observer_orientation_noise_deg
        or c.loss_pct
        or c.board.profile == "random-walk"
        or c.profile != "ideal"
    )


def repeat_conditions(conds: Sequence[Condition], repeats: int) -> list[Condition]:
    """The extra runs of ``--repeats``: each loss-free condition the seed changes, again with
    the next ``repeats − 1`` seeds (the lossy E4 rows are one run each)."""
    return [
        replace(c, seed=c.seed + i)
        for c in conds
        if _random(c) and not c.loss_pct
        for i in range(1, repeats)
    ]


def _cell_key(r: Mapping[str, Any]) -> tuple[Any, ...]:
    return tuple(
        r.get(k)
        for k in (
            "mode",
            "pattern",
            "board_profile",
            "observer_noise_mm",
            "observer_noise_deg",
            "network_delay_ms",
            "measurement_delay_ms",
            "loss_pct",
            "loss_model",
            "profile",
            "both_directions",
            "algorithm",
            "prediction",
        )
    )


def merge_repeats(rows: Sequence[dict[str, Any]], base_seed: int) -> list[dict[str, Any]]:
    """Each condition's row (the ``base_seed`` run) with its repeats folded in: per field of
    :data:`REPEAT_FIELDS` the values over the seeds (``<field>_runs``) and their range
    (``<field>_lo`` / ``<field>_hi``); the repeat rows themselves are dropped."""
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(_cell_key(r), []).append(r)
    out: list[dict[str, Any]] = []
    for r in rows:
        if r.get("seed") != base_seed:
            continue
        runs = sorted(groups[_cell_key(r)], key=lambda x: int(x.get("seed") or 0))
        if len(runs) > 1:
            r["repeats"] = len(runs)
            r["seeds"] = [x.get("seed") for x in runs]
            for f in REPEAT_FIELDS:
                vals = [finite(x.get(f)) for x in runs]
                r[f"{f}_runs"] = vals
                known = [v for v in vals if v is not None]
                r[f"{f}_lo"] = min(known, default=None)
                r[f"{f}_hi"] = max(known, default=None)
        out.append(r)
    return out


def spread_text(row: Mapping[str, Any], field: str = "paired_mean_error_mm") -> str:
    """``lo–hi over N seeds`` of a repeated row's field, or "one run"."""
    lo, hi = finite(row.get(f"{field}_lo")), finite(row.get(f"{field}_hi"))
    if lo is None or hi is None:
        return "one run"
    return f"{lo:.3f}–{hi:.3f} over {row.get('repeats')} seeds"


def _noise_levels(text: str) -> list[bool]:
    out = []
    for x in text.split(","):
        x = x.strip().lower()
        if x in {"on", "1", "yes", "true"}:
            out.append(True)
        elif x in {"off", "0", "no", "false"}:
            out.append(False)
        elif x:
            raise ConfigError(f"--observer-noise takes off,on; got {x!r}")
    return out


def plot_drawings(
    rows: Sequence[dict[str, Any]], cond_pattern: np.ndarray, out_dir: Path
) -> list[Path]:
    """One PNG per (network delay) with the algorithm on and off side by side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from bench.results import git_commit, machine

    out_dir.mkdir(parents=True, exist_ok=True)
    made = []
    by_key: dict[tuple[float, float, float, str], dict[bool, dict[str, Any]]] = {}
    for r in rows:
        key = (r["network_delay_ms"], r["measurement_delay_ms"], r["loss_pct"], r["mode"])
        by_key.setdefault(key, {})[r["algorithm"]] = r
    mach = machine()
    stamp = f"teleop-bench drawing · commit {(git_commit() or 'unknown')[:12]} · {mach['cpus']} CPUs {mach['platform']}"
    for (delay, meas, loss, mode), pair in sorted(by_key.items()):
        fig, axes = plt.subplots(1, 2, figsize=(8, 4.2), sharex=True, sharey=True)
        for ax, alg in zip(axes, (False, True), strict=True):
            cell = pair.get(alg)
            ax.plot(
                cond_pattern[:, 0] * 1e3,
                cond_pattern[:, 1] * 1e3,
                color="0.8",
                lw=3,
                label="pattern",
            )
            if cell is not None:
                r = cell
                v = np.asarray(r.get("_virtual_xy") or np.zeros((0, 2)))
                w = np.asarray(r.get("_real_xy") or np.zeros((0, 2)))
                if len(v):
                    ax.plot(
                        v[:, 0] * 1e3,
                        v[:, 1] * 1e3,
                        ",",
                        color="tab:blue",
                        label="virtual ink (twin)",
                    )
                if len(w):
                    ax.plot(
                        w[:, 0] * 1e3, w[:, 1] * 1e3, ",", color="tab:red", label="real ink (robot)"
                    )
                ax.set_title(
                    f"algorithm {'on' if alg else 'off'}: mean {r['mean_error_mm']} mm, "
                    f"cover {r['coverage_2mm_pct']} %",
                    fontsize=8,
                )
            ax.set_aspect("equal")
            ax.set_xlabel("board x (mm)")
        axes[0].set_ylabel("board y (mm)")
        axes[1].legend(fontsize=6, loc="lower right", markerscale=20)
        fig.suptitle(
            f"{mode}: network delay {delay:g} ms, measurement delay {meas:g} ms, loss {loss:g} %",
            fontsize=9,
        )
        fig.text(0.01, 0.01, stamp, fontsize=6)
        path = out_dir / f"drawing_{mode}_d{delay:g}_m{meas:g}_l{loss:g}.png"
        fig.tight_layout(rect=(0, 0.03, 1, 0.95))
        fig.savefig(path, dpi=100)
        plt.close(fig)
        made.append(path)
    return made


def _err(row: Mapping[str, Any] | None) -> float | None:
    """The row's drawing error: the paired one (spec 07) where measured, else the
    nearest-neighbour one (rows from before the pairing, live rows without sequence numbers)."""
    if row is None:
        return None
    v = finite(row.get("paired_mean_error_mm"))
    return v if v is not None else finite(row.get("mean_error_mm"))


def _err_name(row: Mapping[str, Any]) -> str:
    return "paired" if finite(row.get("paired_mean_error_mm")) is not None else "nearest-neighbour"


def _noise_label(row: Mapping[str, Any]) -> str:
    mm, deg = row.get("observer_noise_mm") or 0, row.get("observer_noise_deg") or 0
    return f"observer noise {mm:g} mm / {deg:g}°" if mm or deg else "no observer noise"


def baseline_cells(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per (board profile, observer noise, network delay) of the simulated sweep without loss
    or measurement delay: the algorithm's row, each baseline's row, the best baseline (the
    smallest error) and its error over the algorithm's."""
    groups: dict[tuple[str, float, float, float], dict[str, Mapping[str, Any]]] = {}
    for r in rows:
        if r.get("mode") != "sim" or r.get("loss_pct") or r.get("measurement_delay_ms"):
            continue
        key = (
            str(r.get("board_profile", "triangle")),
            float(r.get("observer_noise_mm") or 0.0),
            float(r.get("observer_noise_deg") or 0.0),
            float(r["network_delay_ms"]),
        )
        name = r.get("baseline") or ("algorithm" if r["algorithm"] else "no prediction")
        groups.setdefault(key, {})[name] = r
    out = []
    for (board, mm, deg, delay), by in sorted(groups.items()):
        alg = by.get("algorithm")
        bases = {k: v for k, v in by.items() if k != "algorithm" and _err(v) is not None}
        best = min(bases, key=lambda k: _err(bases[k]) or math.inf, default=None)
        a, b = _err(alg), _err(bases[best]) if best else None
        # per seed of a repeated cell: the best baseline's error over the algorithm's
        ratios: list[float] = []
        runs_a = (alg or {}).get("paired_mean_error_mm_runs") or []
        runs_b = (bases[best].get("paired_mean_error_mm_runs") if best else None) or []
        for ea, eb in zip(runs_a, runs_b, strict=False):
            if ea is not None and eb is not None and ea > 0:
                ratios.append(eb / ea)
        out.append(
            {
                "board_profile": board,
                "observer_noise_mm": mm,
                "observer_noise_deg": deg,
                "network_delay_ms": delay,
                "algorithm": alg,
                "baselines": by,
                "best": best,
                "ratio": None if a is None or b is None or a <= 0 else b / a,
                "ratio_lo": min(ratios, default=None) if len(ratios) > 1 else None,
                "ratio_hi": max(ratios, default=None) if len(ratios) > 1 else None,
            }
        )
    return out


def check_targets(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The issue's must-show targets, printed as met / MISSED, on the paired error (spec 07)
    where the rows have it: with the algorithm ≤ 1 mm and ≥ 95 % coverage at every delay
    (published board motion); beside it the best baseline and the ratio, whatever it is; on
    the irregular (random-walk) board at 100 ms, the best baseline ≥ 3 × the algorithm."""
    lines = []
    for cell in baseline_cells(rows):
        r, d = cell["algorithm"], cell["network_delay_ms"]
        where = f"{cell['board_profile']} board, {_noise_label(cell)}, {d:g} ms"
        best, ratio = cell["best"], cell["ratio"]
        r_lo, r_hi = cell.get("ratio_lo"), cell.get("ratio_hi")
        over = f", {r_lo:.1f}–{r_hi:.1f}× over the seeds" if r_lo is not None else ""
        beside = (
            f"; best baseline ({best}) {_err(cell['baselines'][best]):.3f} mm, {ratio:.1f}× the "
            f"algorithm's{over}"
            if best is not None and ratio is not None
            else ""
        )
        if r is None:
            continue
        e, cov = _err(r), finite(r.get("coverage_2mm_pct"))
        spread = "" if r.get("repeats") is None else f" [{spread_text(r)}]"
        if cell["board_profile"] == "random-walk":
            if d == 100.0 and ratio is not None:
                worst = r_lo if r_lo is not None else ratio  # met at every seed
                lines.append(
                    f"{where}: algorithm {e:.3f} mm{spread}{beside} (≥ 3 at every seed) → "
                    f"{'met' if worst >= 3 else 'MISSED'}"
                )
            continue
        # with repeats, the target holds at every seed: the worst error and coverage count
        e_worst = finite(r.get("paired_mean_error_mm_hi")) if r.get("repeats") else None
        cov_worst = finite(r.get("coverage_2mm_pct_lo")) if r.get("repeats") else None
        e_chk = e_worst if e_worst is not None else e
        cov_chk = cov_worst if cov_worst is not None else cov
        ok = e_chk is not None and e_chk <= 1.0 and cov_chk is not None and cov_chk >= 95.0
        worst_txt = (
            f" (worst seed {e_chk:.3f} mm, {cov_chk:.1f} %)"
            if e_worst is not None and cov_worst is not None
            else ""
        )
        lines.append(
            f"{where}: with algorithm {_err_name(r)} mean "
            f"{'–' if e is None else f'{e:.3f}'} mm (≤ 1), coverage {cov} % (≥ 95){worst_txt} → "
            f"{'met' if ok else 'MISSED'}{beside}"
        )
    cells = {
        (c["board_profile"], c["observer_noise_mm"], c["network_delay_ms"]): c["algorithm"]
        for c in baseline_cells(rows)
    }
    lossy = [r for r in rows if r["algorithm"] and r["loss_pct"] >= 50 and r["mode"] == "sim"]
    for r in lossy:
        key = (
            str(r.get("board_profile", "triangle")),
            float(r.get("observer_noise_mm") or 0.0),
            float(r["network_delay_ms"]),
        )
        e, e0 = _err(r), _err(cells.get(key))
        if e is not None and e0:
            ratio = e / e0
            lines.append(
                f"{r['loss_pct']:g} % {r['loss_model']} loss at {r['network_delay_ms']:g} ms "
                f"({_noise_label(r)}): {ratio:.2f}× the no-loss error (≤ 1.5) → "
                f"{'met' if ratio <= 1.5 else 'MISSED'}"
            )
    return lines


def _range_text(row: Mapping[str, Any], field: str, fmt: str) -> str:
    lo, hi = finite(row.get(f"{field}_lo")), finite(row.get(f"{field}_hi"))
    return "–" if lo is None or hi is None else f"{lo:{fmt}}–{hi:{fmt}}"


def spread_lines(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Run-to-run spread of the simulated rows (``--repeats``): a Markdown table of each
    repeated row's paired mean error, coverage and max error over its seeds, and a sentence
    on the rows that ran once because the seed does not change them."""
    sim = [r for r in rows if r.get("mode") == "sim" and not r.get("loss_pct")]
    rep = [r for r in sim if r.get("repeats")]
    if not rep:
        return []
    once = [r for r in sim if not r.get("repeats")]
    out = [
        "| board | observer noise (mm) | delay (ms) | row | seeds | paired mean (mm) | "
        "range (mm) | coverage range (%) | max error range (mm) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(
        rep,
        key=lambda r: (
            str(r.get("board_profile")),
            r.get("observer_noise_mm") or 0,
            r["network_delay_ms"],
            str(r.get("baseline")),
        ),
    ):
        e = finite(r.get("paired_mean_error_mm"))
        rng = partial(_range_text, r)
        out.append(
            f"| {r.get('board_profile')} | {r.get('observer_noise_mm') or 0:g} | "
            f"{r['network_delay_ms']:g} | {r.get('baseline')} | "
            f"{', '.join(str(x) for x in r.get('seeds') or [])} | "
            f"{'–' if e is None else f'{e:.3f}'} | {rng('paired_mean_error_mm', '.3f')} | "
            f"{rng('coverage_2mm_pct', '.1f')} | {rng('max_error_mm', '.2f')} |"
        )
    if once:
        out += [
            "",
            f"{len(once)} loss-free rows ran once: without observer noise, on the published "
            "(triangle) board and the `ideal` profile, the simulated session is deterministic "
            "(no input depends on the seed), so a rerun gives the same figures.",
        ]
    return out


def smoothness_lines(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """E4: the robot command's smoothness per simulated condition (max / p99 jerk, max step),
    the algorithm beside the baselines and across loss — a Markdown table."""
    sim = [r for r in rows if r.get("mode") == "sim" and finite(r.get("cmd_jerk_max_m_s3"))]
    if not sim:
        return []
    out = [
        "| board | observer noise (mm) | delay (ms) | loss (%) | loss model | row | "
        "jerk max (m/s³) | jerk p99 (m/s³) | step max (mm) | paired error (mm) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    key = lambda r: (  # noqa: E731
        str(r.get("board_profile")),
        r.get("observer_noise_mm") or 0,
        r.get("measurement_delay_ms") or 0,
        r["network_delay_ms"],
        r.get("loss_pct") or 0,
        str(r.get("loss_model")),
        str(r.get("baseline")),
    )
    for r in sorted(sim, key=key):
        e = _err(r)
        out.append(
            f"| {r.get('board_profile')} | {r.get('observer_noise_mm') or 0:g} | "
            f"{r['network_delay_ms']:g} | {r.get('loss_pct') or 0:g} | "
            f"{r.get('loss_model') if r.get('loss_pct') else '–'} | {r.get('baseline')} | "
            f"{r['cmd_jerk_max_m_s3']:.0f} | {r.get('cmd_jerk_p99_m_s3', 0):.0f} | "
            f"{r.get('cmd_step_max_mm', 0):.3f} | {'–' if e is None else f'{e:.3f}'} |"
        )
    return out


AGREEMENT_MM = 0.3  # with the algorithm, live and simulated mean errors agree within this


def _nominal(rows: Sequence[Mapping[str, Any]], mode: str) -> list[Mapping[str, Any]]:
    """The rows of ``mode`` without loss or measurement delay (the delay sweep's cells)."""
    return [
        r
        for r in rows
        if r.get("mode") == mode and not r.get("loss_pct") and not r.get("measurement_delay_ms")
    ]


def live_vs_sim(
    live_rows: Sequence[Mapping[str, Any]], sim_rows: Sequence[Mapping[str, Any]]
) -> list[dict[str, Any]]:
    """Per network delay of the live sweep (no loss, no measurement delay), the live and the
    simulated cells with the algorithm on and off, and the target "with the algorithm, live
    and simulated mean errors agree within :data:`AGREEMENT_MM`": ``met`` only when both
    mean errors exist and ``|live - sim| <= AGREEMENT_MM`` (a missing figure is MISSED).
    The delays are the live sweep's (the simulated rows may hold more); without any live row,
    the simulated delays, each MISSED."""
    live = {(r["network_delay_ms"], bool(r["algorithm"])): r for r in _nominal(live_rows, "live")}
    sim = {(r["network_delay_ms"], bool(r["algorithm"])): r for r in _nominal(sim_rows, "sim")}
    delays = sorted({d for d, _ in live} or {d for d, _ in sim})
    out = []
    for d in delays:
        lv, sm = (
            finite((live.get((d, True)) or {}).get("mean_error_mm")),
            finite((sim.get((d, True)) or {}).get("mean_error_mm")),
        )
        diff = None if lv is None or sm is None else lv - sm
        out.append(
            {
                "network_delay_ms": d,
                "live_on": live.get((d, True)),
                "live_off": live.get((d, False)),
                "sim_on": sim.get((d, True)),
                "sim_off": sim.get((d, False)),
                "live_minus_sim_mm": diff,
                "met": diff is not None and abs(diff) <= AGREEMENT_MM,
            }
        )
    return out


def agreement_lines(cells: Sequence[Mapping[str, Any]]) -> list[str]:
    """One line per delay: the live-vs-sim agreement target, met or MISSED."""
    lines = []
    for c in cells:
        lv = finite((c["live_on"] or {}).get("mean_error_mm"))
        sm = finite((c["sim_on"] or {}).get("mean_error_mm"))
        diff = c["live_minus_sim_mm"]
        lines.append(
            f"with algorithm at {c['network_delay_ms']:g} ms: live mean "
            f"{'missing' if lv is None else f'{lv:.3f} mm'} vs simulated "
            f"{'missing' if sm is None else f'{sm:.3f} mm'}, |live − sim| "
            f"{'–' if diff is None else f'{abs(diff):.3f} mm'} (≤ {AGREEMENT_MM:g}) → "
            f"{'met' if c['met'] else 'MISSED'}"
        )
    return lines


def _failed_live_row(cond: Condition, err: Exception) -> dict[str, Any]:
    """The row of a live condition whose session failed: every score missing, the error."""
    from bench.scoring import DrawingScore

    nan = {name: float("nan") for name in DrawingScore.__dataclass_fields__}
    row = drawing_row(cond, "live", nan)
    row["error"] = f"{type(err).__name__}: {err}"[:500]
    return row


def register(app: typer.Typer) -> None:
    @app.command("drawing")
    def drawing(
        quick: bool = typer.Option(
            False, "--quick", help="a small sweep that finishes in under 60 s"
        ),
        pattern: str = typer.Option("square-circle", help="built-in reference pattern"),
        path: Path | None = typer.Option(
            None, "--path", help="reference path CSV (t_s,x_m,y_m,z_m[,engage]) in the board frame"
        ),
        side_m: float = typer.Option(0.10, help="side of the square (m)"),
        drawing_speed_m_s: float = typer.Option(0.05, help="operator drawing speed (m/s)"),
        board_amplitude_m: float = typer.Option(0.05, help="lead-screw amplitude of the board (m)"),
        board_speed_m_s: float = typer.Option(0.05, help="lead-screw speed of the board (m/s)"),
        board_profile: str = typer.Option(
            "triangle",
            help="lead-screw profile: triangle|sine|random-walk (random-walk: an irregular, "
            "seeded walk no motion law predicts; --board-speed-m-s is then its RMS speed)",
        ),
        tilt_deg: float = typer.Option(5.0, help="tilt amplitude of the board (degrees)"),
        tilt_period_s: float = typer.Option(10.0, help="tilt period (s)"),
        motion_file: Path | None = typer.Option(
            None, help="board motion file (overrides the above)"
        ),
        network_delay_ms: str = typer.Option(
            "0,25,50,100,150,200", help="added one-way delays (ms), comma-separated"
        ),
        measurement_delay_ms: str = typer.Option(
            "0,20", help="observer measurement delays (ms), comma-separated"
        ),
        algorithm: str = typer.Option("on,off", help="demonstration-mismatch algorithm: on,off"),
        loss: str = typer.Option("0", help="packet loss rates (%), comma-separated"),
        loss_model: str = typer.Option(
            "bernoulli", help="loss models of the lossy conditions: bernoulli,gilbert-elliott"
        ),
        loss_delay_ms: float = typer.Option(
            50.0, help="network delay of the lossy conditions (ms)"
        ),
        profile: str = typer.Option("ideal", help="emulator profile the delay/loss are added to"),
        one_way: bool = typer.Option(
            False, "--one-way", help="delay only operator → remote (the published set-up)"
        ),
        seed: int = typer.Option(1, help="seed of the link model and observer noise"),
        prediction: str = typer.Option(
            "motion-law,none",
            help="the algorithm-off baselines: the twin's forward prediction for each "
            "(none, constant-velocity, motion-law); one row per prediction",
        ),
        observer_noise: str = typer.Option(
            "off,on",
            help="observer noise levels, off,on (on: σ = 0.3 mm and 0.1° per axis, "
            "motion-capture-like); one row per level",
        ),
        irregular_delay_ms: str = typer.Option(
            "100",
            help="network delays (ms) at which the conditions are also run on a random-walk "
            "board (algorithm and baselines, observer noise on); empty: none",
        ),
        live: bool = typer.Option(
            False,
            "--live",
            help="run the daemons as processes over Zenoh through the proxy (with --quick: "
            "0 and 100 ms only, algorithm on/off, no loss)",
        ),
        with_sim: bool = typer.Option(
            False,
            "--with-sim",
            help="--live: also run every condition in simulated time (first, in parallel "
            "workers) so the result holds the simulated rows beside the live ones",
        ),
        live_warmup_s: float = typer.Option(
            2.0,
            help="--live: the proxy forwards with delay only for this long after the first "
            "packet, so zenoh's UDP link is up before loss starts",
        ),
        live_tcp_loss: str = typer.Option(
            "retransmit",
            help="--live: what the loss does to the TCP (model/control) link: retransmit "
            "(a lost chunk arrives one RTO later) or none (loss on the UDP link only)",
        ),
        workers: int = typer.Option(
            max(1, min(2, os.cpu_count() or 1)), help="parallel sim workers"
        ),
        repeats: int = typer.Option(
            1,
            min=1,
            help="runs per loss-free simulated condition the seed changes (observer noise, "
            "random-walk board, a jittery profile), with consecutive seeds: each row then "
            "carries the range over them (run-to-run spread); deterministic rows run once",
        ),
        json_path: Path | None = typer.Option(None, "--json", help="write the spec-08 result here"),
        figures: Path | None = typer.Option(None, "--figures", help="write drawing PNGs here"),
    ) -> None:
        """E2/E4: drawing error on a moving whiteboard vs network delay, measurement delay and
        loss, with and without the demonstration-mismatch algorithm."""
        models = [m.strip() for m in loss_model.split(",") if m.strip()]
        for m in models:
            if m not in {"bernoulli", "gilbert-elliott"}:
                raise ConfigError(f"--loss-model takes bernoulli and/or gilbert-elliott, got {m!r}")
        started = _dt.datetime.now(_dt.UTC)
        board = BoardMotion(
            board_amplitude_m,
            board_speed_m_s,
            board_profile,
            tilt_deg,
            tilt_period_s,
            str(motion_file) if motion_file else None,
        )
        base = Condition(
            profile=profile,
            both_directions=not one_way,
            seed=seed,
            pattern=pattern,
            path_csv=str(path) if path else None,
            board=board,
            side_m=side_m,
            drawing_speed_m_s=drawing_speed_m_s,
            loss_model=models[0],
        )
        delays, meas, algs, losses = (
            _floats(network_delay_ms),
            _floats(measurement_delay_ms),
            _bools(algorithm),
            _floats(loss),
        )
        if with_sim and not live:
            raise ConfigError("--with-sim adds the simulated rows to a --live run; use --live")
        preds, noise_levels = _predictions(prediction), _noise_levels(observer_noise)
        irregular = _floats(irregular_delay_ms)
        if board_profile not in {"triangle", "sine", "random-walk"}:
            raise ConfigError(
                f"--board-profile takes triangle, sine or random-walk, got {board_profile!r}"
            )
        if quick and live:  # a live condition takes ~30 s: 4 of them, drawn twice as fast
            delays, meas, losses = [0.0, 100.0], [0.0], [0.0]
        elif quick:  # fewer conditions, drawn twice as fast, observer noise on
            delays, meas, losses, noise_levels = [0.0, 100.0], [0.0], [0.0], [True]
        if live:  # the live harness runs the shipped daemons' defaults: no baselines/noise
            preds, noise_levels, irregular = ["none"], [False], []
        if quick:
            base = replace(
                base, drawing_speed_m_s=max(drawing_speed_m_s, 0.1), side_m=min(side_m, 0.06)
            )
        conds = with_noise(
            with_baselines(conditions(delays, meas, algs, [0.0], base), preds), noise_levels
        )
        lossy = [x for x in (losses if not quick or live else [50.0]) if x > 0]
        for m in models:  # E4: the algorithm and the strongest baseline under loss
            lossy_conds = conditions(
                [loss_delay_ms], [0.0], algs, lossy, replace(base, loss_model=m)
            )
            conds += with_noise(with_baselines(lossy_conds, preds[:1]), noise_levels[-1:])
        if quick and not live:
            conds += with_noise(
                with_baselines(conditions([loss_delay_ms], [0.0], algs, [0.0], base), preds[:1]),
                [True],
            )
        walk = replace(base, board=replace(board, profile="random-walk"))
        conds += with_noise(
            with_baselines(conditions(irregular, [0.0], algs, [0.0], walk), preds), [True]
        )
        conds = list(dict.fromkeys(conds))
        if live_tcp_loss not in {"retransmit", "none"}:
            raise ConfigError(f"--live-tcp-loss must be retransmit or none, got {live_tcp_loss!r}")
        failed = 0
        rows: list[dict[str, Any]] = []
        if not live or with_sim:
            extra = repeat_conditions(conds, repeats)
            with ProcessPoolExecutor(max_workers=workers) as pool:
                rows = merge_repeats(list(pool.map(run_sim, conds + extra)), seed)
        if live:
            from bench.live import run_live_drawing
            from shared.errors import TeleopError

            for c in conds:
                try:
                    rows.append(run_live_drawing(c, warmup_s=live_warmup_s, tcp_loss=live_tcp_loss))
                except TeleopError as err:  # one failed session must not lose the sweep
                    failed += 1
                    typer.echo(f"live {c.label()}: FAILED: {err}", err=True)
                    rows.append(_failed_live_row(c, err))
        for r in rows:
            typer.echo(
                f"{r['mode']} {r.get('board_profile', '')} delay {r['network_delay_ms']:>5g} ms "
                f"meas {r['measurement_delay_ms']:>3g} ms noise {r.get('observer_noise_mm', 0):g} mm "
                f"{r.get('baseline', '')} loss {r['loss_pct']:>3g}% → paired "
                f"{r.get('paired_mean_error_mm')} mm"
                + (f" [{spread_text(r)}]" if r.get("repeats") else "")
                + f" (along {r.get('along_bias_mm')}, across "
                f"{r.get('across_mean_abs_mm')}) nn mean {r['mean_error_mm']} mm max "
                f"{r['max_error_mm']} mm cover {r['coverage_2mm_pct']} % jerk "
                f"{r.get('cmd_jerk_max_m_s3')}/{r.get('cmd_jerk_p99_m_s3')} m/s³ "
                f"force {r['force_mean_n']}/{r['force_peak_n']} N ({r.get('wall_s')} s)"
                + (
                    f" udp dropped {r.get('udp_drop_pct')} % tcp retx {r.get('tcp_retx')}"
                    if r["mode"] == "live"
                    else ""
                )
            )
        for line in check_targets(rows):
            typer.echo(line)
        agreement = live_vs_sim(rows, rows) if live and with_sim else []
        for line in agreement_lines(agreement):
            typer.echo(line)
        if figures is not None:
            pts = pattern_polyline(base)
            plot_drawings(rows, pts, figures)
        public = [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows]
        on = [r for r in public if r["algorithm"] and not r["loss_pct"] and r["mode"] == "sim"]
        off = [r for r in public if not r["algorithm"] and not r["loss_pct"] and r["mode"] == "sim"]
        metrics = {
            "conditions": float(len(public)),
            "max_mean_error_mm_algorithm_on": max(
                (r["mean_error_mm"] or np.nan for r in on), default=np.nan
            ),
            "min_coverage_pct_algorithm_on": min(
                (r["coverage_2mm_pct"] or np.nan for r in on), default=np.nan
            ),
            "max_mean_error_mm_algorithm_off": max(
                (r["mean_error_mm"] or np.nan for r in off), default=np.nan
            ),
        }
        cells = baseline_cells(public)
        published = [c for c in cells if c["board_profile"] != "random-walk" and c["algorithm"]]
        metrics["max_paired_error_mm_algorithm_on"] = max(
            (_err(c["algorithm"]) or np.nan for c in published), default=np.nan
        )
        metrics["min_best_baseline_ratio"] = min(
            (c["ratio"] for c in published if c["ratio"] is not None), default=np.nan
        )
        walk_ratios = [
            c["ratio"]
            for c in cells
            if c["board_profile"] == "random-walk"
            and c["network_delay_ms"] == 100.0
            and c["ratio"] is not None
        ]
        metrics["random_walk_100ms_best_baseline_ratio"] = min(walk_ratios, default=np.nan)
        for alg in (True, False):
            jerks = [r.get("cmd_jerk_p99_m_s3") for r in public if r["algorithm"] is alg]
            metrics[f"max_cmd_jerk_p99_m_s3_algorithm_{'on' if alg else 'off'}"] = max(
                (j for j in jerks if j is not None), default=np.nan
            )
        if live:
            live_on = [r for r in _nominal(public, "live") if r["algorithm"]]
            metrics["live_conditions_failed"] = float(failed)
            metrics["live_max_mean_error_mm_algorithm_on"] = max(
                (r["mean_error_mm"] or np.nan for r in live_on), default=np.nan
            )
        if agreement:
            diffs = [
                abs(c["live_minus_sim_mm"]) for c in agreement if c["live_minus_sim_mm"] is not None
            ]
            metrics["max_abs_live_minus_sim_mean_error_mm"] = max(diffs, default=np.nan)
            metrics["agreement_met"] = float(sum(c["met"] for c in agreement))
            metrics["agreement_checked"] = float(len(agreement))
        result = make_result(
            "drawing",
            quick=quick,
            params={
                "delays_ms": delays,
                "measurement_delays_ms": meas,
                "algorithm": algs,
                "loss_pct": losses,
                "loss_model": loss_model,
                "loss_delay_ms": loss_delay_ms,
                "profile": profile,
                "one_way": one_way,
                "seed": seed,
                "repeats": repeats,
                "prediction": preds,
                "observer_noise": noise_levels,
                "observer_noise_sigma": [NOISE_POSITION_M, NOISE_ORIENTATION_DEG],
                "irregular_delay_ms": irregular,
                "live": live,
                "with_sim": with_sim,
                "live_warmup_s": live_warmup_s if live else None,
                "live_tcp_loss": live_tcp_loss if live else None,
                "board": asdict(board),
                "side_m": side_m,
                "drawing_speed_m_s": drawing_speed_m_s,
            },
            metrics=metrics,
            rows=public,
            started_at=started,
        )
        print_metrics(result)
        write_json(result, json_path)
        if failed:
            typer.echo(f"{failed} of {len(conds)} live conditions failed", err=True)
            raise typer.Exit(1)
