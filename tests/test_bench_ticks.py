"""``teleop-bench ticks``: the daemons' loop rate, tick and CPU figures beside their targets,
from synthetic stats (no daemons)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from bench import ticks as ticks_mod
from bench.cli import app
from bench.live import LiveError
from bench.report import render
from bench.ticks import markdown_lines, row_verdicts, run_row, tick_targets


def _stats(rate_hz: float = 999.5, p50: float = 60.0, p99: float = 200.0) -> dict[str, Any]:
    return {
        "period": {
            "steps": 20_000,
            "missed": 3,
            "rate_hz": rate_hz,
            "period_p99_ms": 1.1,
            "step_p50_us": p50,
            "step_p99_us": p99,
        }
    }


CPU = {
    "operator": {"cpu_pct": 30.0, "cpu_s": 6.0, "window_s": 20.0},
    "remote": {"cpu_pct": 45.0, "cpu_s": 9.0, "window_s": 20.0},
    "emulator": {"cpu_pct": 12.0, "cpu_s": 2.4, "window_s": 20.0},
}


def _row(**kw: Any) -> dict[str, Any]:
    args: dict[str, Any] = {
        "background_load": 0,
        "loadavg_before": (0.5, 0.7, 0.9),
        "cpus": 2,
    }
    op = kw.pop("op", _stats())
    rem = kw.pop("rem", _stats(p50=120.0, p99=350.0))
    cpu = kw.pop("cpu", CPU)
    args.update(kw)
    return run_row(op, rem, cpu, **args)


def test_the_targets_are_the_demo_targets_of_both_daemons() -> None:
    names = [t.name for t in tick_targets()]
    assert names == [
        "remote_rate",
        "remote_tick_p50",
        "remote_tick_p99",
        "remote_cpu",
        "operator_rate",
        "operator_tick_p50",
        "operator_tick_p99",
        "operator_cpu",
    ]
    bounds = {t.name: t.limit for t in tick_targets()}
    assert bounds["remote_tick_p50"] == 150 and bounds["remote_tick_p99"] == 400
    assert bounds["operator_tick_p50"] == 100 and bounds["operator_tick_p99"] == 300
    assert bounds["remote_cpu"] == bounds["operator_cpu"] == 50
    assert bounds["remote_rate"] == 995
    assert {t.name: t.limit for t in tick_targets(1)}["operator_rate"] == 990


def test_a_healthy_run_meets_every_target() -> None:
    row = _row()
    assert row["run"] == "quiet" and row["loadavg_1m_before"] == 0.5 and row["cpus"] == 2
    assert row["emulator_cpu_pct"] == 12.0 and row["remote_missed"] == 3
    assert all(v.passed for v in row_verdicts(row))


def test_slow_ticks_busy_daemons_and_missing_figures_are_missed() -> None:
    row = _row(
        rem=_stats(rate_hz=700.0, p50=380.0, p99=5000.0),
        cpu={**CPU, "operator": {"cpu_pct": None, "cpu_s": None, "window_s": 0.0}},
    )
    failed = {v.target.name for v in row_verdicts(row) if not v.passed}
    assert failed == {
        "remote_rate",
        "remote_tick_p50",
        "remote_tick_p99",
        "operator_cpu",
    }
    empty = run_row({}, {}, {}, background_load=0, loadavg_before=(), cpus=2)
    assert not any(v.passed for v in row_verdicts(empty))


def test_under_background_load_the_rate_bound_is_990_hz() -> None:
    row = _row(op=_stats(rate_hz=992.0), background_load=1)
    assert row["run"] == "background load 1"
    rate = {v.target.name: v for v in row_verdicts(row)}["operator_rate"]
    assert rate.passed and rate.bound == 990
    quiet = {v.target.name: v for v in row_verdicts({**row, "background_load": 0})}
    assert not quiet["operator_rate"].passed


def test_markdown_marks_each_figure_met_or_missed() -> None:
    rows = [
        _row(),
        _row(
            background_load=1,
            rem=_stats(rate_hz=900.0, p50=300.0, p99=3000.0),
            cpu={**CPU, "load 1": {"cpu_pct": 95.0}},
        ),
    ]
    text = "\n".join(markdown_lines({"rows": rows}))
    assert "| quiet | remote | 999.5 Hz (≥ 995 Hz) **met** | 120.0 µs (≤ 150 µs) **met** |" in text
    assert "| background load 1 | remote | 900.0 Hz (≥ 990 Hz) **MISSED** |" in text
    assert "300.0 µs (≤ 150 µs) **MISSED**" in text
    assert "13 of 16 targets met." in text
    assert "| quiet | 12.0 % | – | 0.50 / 0.70 / 0.90 | 2 |" in text
    assert "| background load 1 | 12.0 % | 95 % |" in text


def test_render_writes_the_ticks_section_from_json(tmp_path: Path) -> None:
    result = {
        "suite": "ticks",
        "commit": None,
        "machine": {"cpus": 2, "platform": "test"},
        "started_at": "2026-01-01T00:00:00Z",
        "quick": True,
        "params": {"profile": "5g-single"},
        "metrics": {"targets_met": 8.0},
        "rows": [_row(rem=_stats(p99=900.0))],
    }
    (tmp_path / "results").mkdir()
    (tmp_path / "results" / "ticks.json").write_text(json.dumps(result))
    text = render(tmp_path).read_text()
    section = text.split("## ticks", 1)[1]
    assert "900.0 µs (≤ 400 µs) **MISSED**" in section
    assert "7 of 8 targets met." in section
    assert "| `targets_met` |" not in section  # the suite's own tables, not the generic ones


def test_command_runs_each_background_load_and_writes_json(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    seen: list[tuple[int, float]] = []

    def fake_run_once(n: int, *, duration_s: float, **_: Any) -> dict[str, Any]:
        seen.append((n, duration_s))
        if n == 2:
            raise LiveError("teleop-operator exited with 1")
        return _row(background_load=n)

    monkeypatch.setattr(ticks_mod, "run_once", fake_run_once)
    out = tmp_path / "ticks.json"
    args = ["ticks", "--quick", "--settle-s", "0", "--json", str(out)]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    assert seen == [(0, ticks_mod.QUICK_DURATION_S), (1, ticks_mod.QUICK_DURATION_S)]
    data = json.loads(out.read_text())
    assert data["suite"] == "ticks" and [r["background_load"] for r in data["rows"]] == [0, 1]
    assert data["metrics"]["load0_remote_tick_p50_us"] == 120.0
    assert data["metrics"]["targets_met"] == data["metrics"]["targets_checked"] == 16
    # a failed run is a row with its error, and the command says so with exit 1
    res = CliRunner().invoke(app, [*args, "--background-load", "0,2"])
    assert res.exit_code == 1
    rows = json.loads(out.read_text())["rows"]
    assert rows[1]["error"].startswith("LiveError") and rows[1]["remote_rate_hz"] is None
