"""``teleop-bench report``'s live drawing section (drawing-live): the live sweep beside the
simulated one and the agreement target, from synthetic JSON (no daemons)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from bench.cli import app
from bench.conditions import drawing_row
from bench.drawing import AGREEMENT_MM, Condition, agreement_lines, live_vs_sim
from bench.live import LiveError
from bench.report import REPORT_SUITES, live_drawing_lines, render, suite_argv


def _row(mode: str, delay: float, alg: bool, mean: float | None, **kw: Any) -> dict[str, Any]:
    return {
        "mode": mode,
        "network_delay_ms": delay,
        "measurement_delay_ms": 0.0,
        "algorithm": alg,
        "loss_pct": 0.0,
        "loss_model": "bernoulli",
        "profile": "5g-single",
        "mean_error_mm": mean,
        "max_error_mm": None if mean is None else 4 * mean,
        "coverage_2mm_pct": 97.0 if alg else 40.0,
        **kw,
    }


def _result(rows: list[dict[str, Any]], quick: bool = False) -> dict[str, Any]:
    return {
        "suite": "drawing",
        "version": 1,
        "commit": "0" * 40,
        "machine": {"cpus": 2, "platform": "test"},
        "started_at": "2026-01-01T00:00:00Z",
        "quick": quick,
        "params": {"profile": "5g-single", "live": True, "with_sim": True},
        "metrics": {},
        "rows": rows,
    }


SIM = [
    _row("sim", 0.0, True, 0.10),
    _row("sim", 0.0, False, 0.60),
    _row("sim", 100.0, True, 0.12),
    _row("sim", 100.0, False, 4.0),
    _row("sim", 200.0, True, 0.15),
    _row("sim", 200.0, False, 7.0),
]


def test_agreement_is_met_within_0_3_mm_and_missed_beyond_or_when_missing() -> None:
    live = [
        _row("live", 0.0, True, 0.10 + AGREEMENT_MM - 0.01),  # just inside
        _row("live", 0.0, False, 3.0),  # off: not part of the target
        _row("live", 100.0, True, 0.12 + AGREEMENT_MM + 0.01),  # just outside
        _row("live", 200.0, True, None),  # the session failed: no figure
        _row("live", 150.0, True, 0.2),  # no simulated cell at 150 ms
    ]
    cells = {c["network_delay_ms"]: c for c in live_vs_sim(live, SIM)}
    assert sorted(cells) == [0.0, 100.0, 150.0, 200.0]
    assert cells[0.0]["met"] and cells[0.0]["live_minus_sim_mm"] == pytest.approx(0.29)
    assert not cells[100.0]["met"]
    assert not cells[200.0]["met"] and cells[200.0]["live_minus_sim_mm"] is None
    assert not cells[150.0]["met"] and cells[150.0]["sim_on"] is None
    lines = agreement_lines(list(cells.values()))
    assert lines[0].endswith("→ met")
    assert all(line.endswith("→ MISSED") for line in lines[1:])
    assert "live mean missing" in lines[3] and "simulated missing" in lines[2]


def test_a_live_error_below_the_simulated_one_counts_by_its_magnitude() -> None:
    cells = live_vs_sim([_row("live", 0.0, True, 0.10 - 0.31)], SIM)
    assert not cells[0]["met"]
    cells = live_vs_sim([_row("live", 0.0, True, 0.0)], SIM)
    assert cells[0]["met"]


def test_rows_with_loss_or_measurement_delay_are_not_the_sweep() -> None:
    live = [
        _row("live", 0.0, True, 5.0, loss_pct=50.0),
        {**_row("live", 0.0, True, 5.0), "measurement_delay_ms": 20.0},
    ]
    cells = live_vs_sim(live, SIM)
    assert [c["network_delay_ms"] for c in cells] == [0.0, 100.0, 200.0]  # the sim's delays
    assert all(c["live_on"] is None and not c["met"] for c in cells)


def _write(docs: Path, name: str, result: dict[str, Any]) -> None:
    (docs / "results").mkdir(parents=True, exist_ok=True)
    (docs / "results" / f"{name}.json").write_text(json.dumps(result))


def test_render_puts_the_live_table_beside_the_simulated_rows(tmp_path: Path) -> None:
    live = [
        _row("live", 0.0, True, 0.2, wall_s=30.0, rtt_echo_p50_ms=12.0, udp_drop_pct=0.0),
        _row("live", 0.0, False, 2.5),
        _row("live", 100.0, True, 0.9),
        {**_row("live", 100.0, False, None), "error": "LiveError: no stats; tail:\nx | y"},
    ]
    _write(tmp_path, "drawing-live", _result(SIM[:4] + live, quick=True))
    (tmp_path / "results" / "drawing-live").mkdir()
    for name in ("drawing_live_d100_m0_l0.png", "drawing_live_d25_m0_l0.png"):
        (tmp_path / "results" / "drawing-live" / name).write_bytes(b"")
    text = render(tmp_path).read_text()
    section = text.split("## drawing-live", 1)[1].split("\n## ", 1)[0]
    assert "- with algorithm at 0 ms: live mean 0.200 mm vs simulated 0.100 mm" in section
    assert "→ met" in section and "→ MISSED" in section
    assert "1 of 2 delays met" in section
    # one table row per delay and algorithm: sim mean/max/coverage, live mean/max/coverage
    assert "| 0 | on | 0.100 | 0.400 | 97.0 | 0.200 | 0.800 | 97.0 | +0.100 | **met** |" in section
    assert "| 100 | on | 0.120 | 0.480 | 97.0 | 0.900 | 3.600 | 97.0 | +0.780 | **MISSED** |" in (
        section
    )
    assert "| 100 | off | 4.000 | 16.000 | 40.0 | – | – | 40.0 | – |  |" in section
    assert "| LiveError: no stats; tail: x \\| y |" in section  # one cell, one line
    assert (tmp_path / "results" / "drawing-live" / "error_vs_delay_live_sim.png").exists()
    assert "(results/drawing-live/error_vs_delay_live_sim.png)" in section
    assert section.index("d25_m0_l0.png") < section.index("d100_m0_l0.png")  # by delay
    # the generic drawing section is not affected (it has no result here)
    assert "## drawing\n" in text


def test_without_its_own_simulated_rows_the_section_uses_drawing_json(tmp_path: Path) -> None:
    _write(tmp_path, "drawing-live", _result([_row("live", 100.0, True, 0.2)]))
    sim_ideal = [{**r, "profile": "ideal"} for r in SIM]
    _write(tmp_path, "drawing", {**_result(sim_ideal), "params": {"profile": "ideal"}})
    lines = live_drawing_lines(
        json.loads((tmp_path / "results" / "drawing-live.json").read_text()), tmp_path / "results"
    )
    text = "\n".join(lines)
    assert "docs/results/drawing.json (profile ideal)" in text
    assert "live mean 0.200 mm vs simulated 0.120 mm" in text and "→ met" in text


def test_no_simulated_rows_anywhere_is_missed_not_met(tmp_path: Path) -> None:
    result = _result([_row("live", 0.0, True, 0.1)])
    text = "\n".join(live_drawing_lines(result, tmp_path))
    assert "→ MISSED" in text and "→ met" not in text


def test_the_report_runs_the_live_sweep_through_the_drawing_command(tmp_path: Path) -> None:
    assert "drawing-live" in REPORT_SUITES and "ticks" in REPORT_SUITES
    order = list(REPORT_SUITES)
    assert order.index("drawing-live") == order.index("drawing") + 1
    argv = suite_argv("drawing-live", tmp_path, quick=True)
    assert argv[0] == "drawing" and "--quick" in argv
    assert argv[argv.index("--json") + 1] == str(tmp_path / "drawing-live.json")
    for flag in ("--live", "--with-sim"):
        assert flag in argv
    assert argv[argv.index("--profile") + 1] == "5g-single"
    assert argv[argv.index("--network-delay-ms") + 1] == "0,25,50,100,150,200"
    assert argv[argv.index("--measurement-delay-ms") + 1] == "0"
    assert argv[argv.index("--figures") + 1] == str(tmp_path / "drawing-live")
    assert suite_argv("ticks", tmp_path, quick=False)[:3] == [
        "ticks",
        "--json",
        str(tmp_path / "ticks.json"),
    ]


def test_report_rejects_an_unknown_suite(tmp_path: Path) -> None:
    res = CliRunner().invoke(app, ["report", "--docs", str(tmp_path), "--only", "nope"])
    assert res.exit_code != 0
    assert "nope" in res.output


def _fake_live(calls: list[Condition], fail_at: float | None = None) -> Any:
    def run(cond: Condition, **_: Any) -> dict[str, Any]:
        calls.append(cond)
        if cond.network_delay_ms == fail_at:
            raise LiveError("the remote wrote no stats JSON")
        row = drawing_row(
            cond,
            "live",
            {
                "mean_error_mm": 0.2,
                "max_error_mm": 1.0,
                "coverage_2mm_pct": 97.0,
                "false_contact_mm": 0.0,
                "lost_contact_mm": 0.0,
                "pattern_error_mm": 0.3,
                "force_mean_n": 1.0,
                "force_peak_n": 1.2,
            },
        )
        return {**row, "wall_s": 1.0, "udp_drop_pct": 0.0, "tcp_retx": 0}

    return run


def test_live_quick_runs_0_and_100_ms_with_the_algorithm_on_and_off(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[Condition] = []
    monkeypatch.setattr("bench.live.run_live_drawing", _fake_live(calls))
    out = tmp_path / "live.json"
    res = CliRunner().invoke(
        app, ["drawing", "--live", "--quick", "--profile", "5g-single", "--json", str(out)]
    )
    assert res.exit_code == 0, res.output
    assert sorted((c.network_delay_ms, c.algorithm) for c in calls) == [
        (0.0, False),
        (0.0, True),
        (100.0, False),
        (100.0, True),
    ]
    assert all(c.loss_pct == 0 and c.measurement_delay_ms == 0 for c in calls)
    assert all(c.profile == "5g-single" for c in calls)
    data = json.loads(out.read_text())
    assert data["params"]["live"] and data["metrics"]["live_conditions_failed"] == 0


def test_a_failed_live_condition_is_a_row_with_its_error_and_exit_1(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[Condition] = []
    monkeypatch.setattr("bench.live.run_live_drawing", _fake_live(calls, fail_at=100.0))
    out = tmp_path / "live.json"
    res = CliRunner().invoke(app, ["drawing", "--live", "--quick", "--json", str(out)])
    assert res.exit_code == 1
    rows = json.loads(out.read_text())["rows"]
    assert len(rows) == 4  # the sweep went on after the failure
    failed = [r for r in rows if r.get("error")]
    assert len(failed) == 2 and all(r["mean_error_mm"] is None for r in failed)
    assert "LiveError" in failed[0]["error"]


def test_with_sim_needs_live() -> None:
    res = CliRunner().invoke(app, ["drawing", "--with-sim", "--quick"])
    assert res.exit_code != 0


def test_a_section_measured_at_another_commit_says_so(tmp_path: Path) -> None:
    from bench.results import git_commit

    here = git_commit() or "unknown"
    _write(tmp_path, "drawing", {**_result(SIM[:2]), "commit": "0" * 40})
    _write(tmp_path, "drawing-live", {**_result(SIM[:2]), "commit": here})
    text = render(tmp_path).read_text()
    drawing = text.split("## drawing\n", 1)[1].split("\n## ", 1)[0]
    live = text.split("## drawing-live\n", 1)[1].split("\n## ", 1)[0]
    assert "**Measured at commit `000000000000`, not at this report's commit" in drawing
    assert "Measured at commit" not in live
