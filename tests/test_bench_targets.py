"""The demo's targets: PASS/FAIL logic, a missing figure fails, the figures of a run, the
summary.json verdicts and the demo's exit status (no daemons: a synthetic run)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rich.console import Console
from typer.testing import CliRunner

from bench import demo as demo_mod
from bench.cli import app
from bench.drawing import Condition, pattern_polyline
from bench.live import LiveResult
from bench.scoring import densify
from bench.targets import (
    DEMO_TARGETS,
    LOADED_RATE_HZ,
    RATE_HZ,
    Target,
    all_passed,
    demo_figures,
    demo_targets,
    evaluate,
    exit_code,
    finite,
    table_lines,
)

# ---------------------------------------------------------------------------- evaluation


def test_constant_bounds_pass_and_fail_on_either_side() -> None:
    ge = Target("rate", "rate", "hz", ">=", 995.0, "Hz")
    le = Target("cpu", "cpu", "pct", "<=", 50.0, "%")
    ok = evaluate([ge, le], {"hz": 995.0, "pct": 50.0})  # the bound itself passes
    assert [v.passed for v in ok] == [True, True]
    bad = evaluate([ge, le], {"hz": 994.9, "pct": 50.1})
    assert [v.passed for v in bad] == [False, False]
    assert bad[0].value == 994.9 and bad[0].bound == 995.0


@pytest.mark.parametrize("missing", [None, math.nan, math.inf, "n/a", True])
def test_a_missing_or_non_finite_figure_is_a_fail(missing: Any) -> None:
    t = Target("cpu", "cpu", "pct", "<=", 50.0, "%")
    (v,) = evaluate([t], {"pct": missing})
    assert not v.passed and v.value is None
    (absent,) = evaluate([t], {})
    assert not absent.passed


def test_relative_bounds_use_the_base_figure_and_fail_without_it() -> None:
    rtt = Target("rtt", "rtt", "echo", "<=", 3.0, "ms", base="probe")
    assert evaluate([rtt], {"echo": 12.9, "probe": 10.0})[0].passed
    v = evaluate([rtt], {"echo": 13.1, "probe": 10.0})[0]
    assert not v.passed and v.bound == pytest.approx(13.0)
    no_base = evaluate([rtt], {"echo": 1.0, "probe": None})[0]
    assert not no_base.passed and no_base.bound is None
    peak = Target("peak", "peak", "peak", "<=", 0.0, "N", base="mean", factor=1.5)
    assert evaluate([peak], {"peak": 3.0, "mean": 2.0})[0].passed
    assert not evaluate([peak], {"peak": 3.01, "mean": 2.0})[0].passed
    assert peak.rule() == "≤ 1.5 × mean" and rtt.rule() == "≤ probe + 3 ms"


def test_exit_code_is_zero_only_when_every_target_passes() -> None:
    t = Target("x", "x", "x", ">=", 1.0, "")
    assert exit_code(evaluate([t], {"x": 2.0})) == 0
    assert exit_code(evaluate([t, t], {"x": 2.0})) == 0
    assert exit_code(evaluate([t], {"x": 0.0})) == 1
    assert exit_code(evaluate([t], {})) == 1
    assert not all_passed([])  # nothing checked is not a pass


def test_background_load_lowers_only_the_rate_bounds() -> None:
    assert demo_targets(0) == DEMO_TARGETS
    loaded = {t.name: t for t in demo_targets(1)}
    assert loaded["operator_rate"].limit == LOADED_RATE_HZ == 990.0
    assert loaded["remote_rate"].limit == LOADED_RATE_HZ
    plain = {t.name: t for t in DEMO_TARGETS}
    assert plain["remote_rate"].limit == RATE_HZ == 995.0
    assert all(loaded[n] == plain[n] for n in plain if not n.endswith("_rate"))


def test_the_table_has_the_issue_targets_once() -> None:
    names = [t.name for t in DEMO_TARGETS]
    assert len(names) == len(set(names))
    by = {t.name: t for t in DEMO_TARGETS}
    assert (by["coverage"].op, by["coverage"].limit) == (">=", 95.0)
    assert (by["max_error"].limit, by["false_contact"].limit) == (3.0, 5.0)
    assert (by["remote_tick_p50"].limit, by["remote_tick_p99"].limit) == (150.0, 400.0)
    assert (by["operator_tick_p50"].limit, by["operator_tick_p99"].limit) == (100.0, 300.0)
    assert by["operator_cpu"].limit == by["remote_cpu"].limit == 50.0
    assert by["loop_b"].base == "loop_b_physical_ms" and by["loop_b"].limit == 2.0
    assert by["echo_rtt"].base == "clock_probe_rtt_ms" and by["echo_rtt"].limit == 3.0
    assert by["controller_rate"].base == "controller_hz" and by["controller_rate"].factor == 0.95


def test_a_starved_robot_controller_fails_its_rate_target() -> None:
    """A controller that lost ticks to CPU starvation (measured: 53 Hz of 250 with two
    sessions on the 2 cores) fails, although every loop rate and the drawing may pass."""
    op, rem = _stats(controller_rate_hz=53.0)
    figs = demo_figures(op, rem, {}, {}, {})
    by = {v.target.name: v for v in evaluate(DEMO_TARGETS, figs)}
    assert not by["controller_rate"].passed and by["controller_rate"].bound == 237.5
    op, rem = _stats(controller_rate_hz=249.0)
    by = {v.target.name: v for v in evaluate(DEMO_TARGETS, demo_figures(op, rem, {}, {}, {}))}
    assert by["controller_rate"].passed


def test_table_lines_show_pass_fail_and_missing() -> None:
    t = Target("rate", "remote loop rate", "hz", ">=", 995.0, "Hz")
    lines = table_lines(evaluate([t, t], {"hz": 500.0}))
    assert lines[0].lstrip().startswith("FAIL") and "500.0 Hz" in lines[0]
    assert "0 of 2 targets met; FAIL: rate, rate" in lines[-1]
    missing = table_lines(evaluate([t], {}))
    assert "missing" in missing[0] and missing[0].lstrip().startswith("FAIL")


# ---------------------------------------------------------------------------- a run's figures

CPU_OK = {
    "operator": {"cpu_pct": 20.0, "cpu_s": 2.0, "window_s": 10.0},
    "remote": {"cpu_pct": 30.0, "cpu_s": 3.0, "window_s": 10.0},
    "emulator": {"cpu_pct": 10.0, "cpu_s": 1.0, "window_s": 10.0},
}


def _stats(
    *, remote_rate_hz: float = 999.9, controller_rate_hz: float = 249.8
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Operator and remote stats of a healthy run: loop B rows with a 19 ms total (send →
    remote 5 ms, remote jitter 4 ms, controller 1 ms, back 5 ms, operator jitter 4 ms)."""
    ms = 1_000_000
    # the remote's event logs: released (seq, send, arrival, release, held), the command
    # stage's commands and the robot's controller ticks acting on them (seq, time)
    released = [[i, i * ms, i * ms + 5 * ms, i * ms + 9 * ms, 0] for i in range(200)]
    commands = [[i, i * ms + 10 * ms] for i in range(200)]
    rows_twin = [[i * ms + 10 * ms, i * ms + 15 * ms, i * ms + 19 * ms] for i in range(200)]
    period = {"rate_hz": 999.9, "period_p99_ms": 1.1, "step_p50_us": 60.0, "step_p99_us": 200.0}
    op = {
        "period": period,
        "clock": {"has_estimate": True, "probe_rtt_ms": 10.0, "offset_ms": 0.0},
        "rtt_echo_ms": {"p50": 11.5, "p99": 14.0},
        "jitter": {"late": 3, "lost": 2, "released": 9990, "target_delay_ns": 4_000_000},
        "counters": {"kin_received": 10_000, "alarms": 0},
        "twin_in_rows": rows_twin,
        "loop_a_sample_ms": [0.05] * 100,
        "arrivals": {"seq": list(range(100)), "arrival_ns": [i * ms + 300_000 for i in range(100)]},
    }
    rem = {
        "period": {**period, "rate_hz": remote_rate_hz, "step_p50_us": 120.0},
        "jitter": {"late": 1, "lost": 1, "released": 9990, "target_delay_ms": 4.0},
        "counters": {"kin_received": 10_000},
        "controller_hz": 250.0,
        "controller_rate_hz": controller_rate_hz,
        "loop_b_released": released,
        "loop_b_commands": commands,
        "loop_b_executed": commands,
        "loop_c_ms": {"sample": [1.0] * 100},
        "arrivals": {"seq": list(range(100)), "arrival_ns": [i * ms + 200_000 for i in range(100)]},
    }
    return op, rem


def _tap(n: int = 100) -> dict[str, Any]:
    """The emulator's hand-off times of the samples in :func:`_stats`' arrivals (at i ms)."""
    ms = 1_000_000
    return {
        "a_to_b": {"kind": [1] * n, "seq": list(range(n)), "sent_ns": [i * ms for i in range(n)]},
        "b_to_a": {"kind": [2] * n, "seq": list(range(n)), "sent_ns": [i * ms for i in range(n)]},
    }


def _result(tmp_path: Path, **kw: float) -> LiveResult:
    op, rem = _stats(**kw)
    cond = Condition(side_m=0.10, drawing_speed_m_s=0.03)
    ink = densify(pattern_polyline(cond), gap_m=None)
    ink = ink[np.isfinite(ink).all(axis=1)]
    return LiveResult(
        tmp_path,
        ink,
        np.full(len(ink), 2.0),
        ink,
        np.full(len(ink), 2.0),
        op,
        rem,
        None,
        proxy_tap=_tap(),
    )


def test_demo_figures_read_every_target_figure() -> None:
    op, rem = _stats()
    score = {
        "coverage_2mm_pct": 99.0,
        "max_error_mm": 1.0,
        "false_contact_mm": 0.0,
        "force_peak_n": 2.5,
        "force_mean_n": 2.0,
    }
    loops = {"loop_b_p50_ms": 19.0}
    figs = demo_figures(op, rem, score, loops, {k: v["cpu_pct"] for k, v in CPU_OK.items()}, _tap())
    assert figs["loop_b_physical_ms"] == pytest.approx(10.0 + 4.0 + 4.0 + 4.0)
    assert figs["remote_rx_p99_ms"] == pytest.approx(0.2)
    assert figs["operator_rx_p99_ms"] == pytest.approx(0.3)
    assert figs["operator_late_lost_pct"] == pytest.approx(0.05)
    assert figs["remote_late_lost_pct"] == pytest.approx(0.02)
    assert figs["remote_tick_p50_us"] == 120.0 and figs["operator_tick_p99_us"] == 200.0
    assert figs["emulator_cpu_pct"] == 10.0
    for t in DEMO_TARGETS:
        assert finite(figs.get(t.figure)) is not None, t.figure
    assert all_passed(evaluate(DEMO_TARGETS, figs))


def test_figures_of_an_empty_run_are_missing_and_fail() -> None:
    figs = demo_figures({}, {}, {}, {}, {})
    verdicts = evaluate(DEMO_TARGETS, figs)
    assert not any(v.passed for v in verdicts)
    assert figs["loop_b_physical_ms"] is None and figs["operator_late_lost_pct"] is None


def test_no_clock_estimate_means_no_probe_rtt() -> None:
    op, rem = _stats()
    op["clock"]["has_estimate"] = False
    figs = demo_figures(op, rem, {}, {}, {})
    assert figs["clock_probe_rtt_ms"] is None and figs["loop_b_physical_ms"] is None


# ---------------------------------------------------------------------------- the demo's end


def test_conclude_writes_the_verdicts_and_passes_a_healthy_run(tmp_path: Path) -> None:
    res = _result(tmp_path)
    opts = demo_mod.demo_options(duration_s=10.0)
    console = Console(record=True, width=200)
    code = demo_mod.conclude(res, opts, CPU_OK, tmp_path, console)
    text = console.export_text()
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert code == 0 and summary["passed"] is True, text
    assert summary["background_load"] == 0 and summary["rate_target_hz"] == 995.0
    assert {t["name"] for t in summary["targets"]} == {t.name for t in DEMO_TARGETS}
    assert all(t["passed"] for t in summary["targets"])
    assert "FAIL" not in text and f"{len(DEMO_TARGETS)} of {len(DEMO_TARGETS)} targets met" in text
    assert "CPU over the run" in text and "emulator 10.0 %" in text


def test_conclude_fails_a_slow_remote_and_missing_cpu(tmp_path: Path) -> None:
    res = _result(tmp_path, remote_rate_hz=500.0)
    cpu = {"operator": CPU_OK["operator"], "emulator": CPU_OK["emulator"]}  # no remote
    console = Console(record=True, width=200)
    code = demo_mod.conclude(res, demo_mod.demo_options(duration_s=10.0), cpu, tmp_path, console)
    summary = json.loads((tmp_path / "summary.json").read_text())
    failed = {t["name"] for t in summary["targets"] if not t["passed"]}
    assert code == 1 and summary["passed"] is False
    assert failed == {"remote_rate", "remote_cpu"}
    assert next(t for t in summary["targets"] if t["name"] == "remote_cpu")["value"] is None


def test_conclude_under_background_load_uses_990_hz(tmp_path: Path) -> None:
    res = _result(tmp_path, remote_rate_hz=992.0)
    console = Console(record=True, width=200)
    opts = demo_mod.demo_options(duration_s=10.0)
    code = demo_mod.conclude(res, opts, CPU_OK, tmp_path, console, background_load=1)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert code == 0 and summary["rate_target_hz"] == 990.0 and summary["background_load"] == 1
    assert "background load 1" in console.export_text()
    # the same figure fails without the load
    code0 = demo_mod.conclude(res, opts, CPU_OK, tmp_path, Console(record=True, width=200))
    assert code0 == 1


@pytest.mark.parametrize(("remote_rate_hz", "expected"), [(999.9, 0), (500.0, 1)])
def test_demo_command_exit_status_follows_the_targets(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, remote_rate_hz: float, expected: int
) -> None:
    def fake_run_session(session: Any, console: Any, **_kw: Any) -> Any:
        return _result(tmp_path, remote_rate_hz=remote_rate_hz), CPU_OK

    monkeypatch.setattr(demo_mod, "run_session", fake_run_session)
    out = tmp_path / "out"
    r = CliRunner().invoke(app, ["demo", "--duration-s", "5", "--out", str(out)])
    assert r.exit_code == expected, r.output
    assert json.loads((out / "summary.json").read_text())["passed"] is (expected == 0)


def test_receive_latency_joins_the_tap_with_the_arrivals_by_kind_and_seq() -> None:
    from bench.targets import receive_latency_ms

    tap = {"a_to_b": {"kind": [1, 1, 2, 1], "seq": [5, 6, 6, 7], "sent_ns": [0, 10, 999, 20]}}
    stats = {"arrivals": {"seq": [6, 7, 8], "arrival_ns": [1_000_010, 2_000_020, 5]}}
    lat = receive_latency_ms(tap, "a_to_b", 1, stats)
    assert lat.tolist() == [1.0, 2.0]  # seq 6 of kind 1 (not the kind-2 row), seq 7; 8 unmatched
    assert receive_latency_ms(None, "a_to_b", 1, stats).size == 0
    assert receive_latency_ms(tap, "b_to_a", 2, stats).size == 0
