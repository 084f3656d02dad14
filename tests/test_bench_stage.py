"""The command-stage CPU benchmark: both sessions measured in step, the baseline without the
mismatch algorithm and the monitor, registered as ``teleop-bench stage`` (short runs)."""

from __future__ import annotations

import math
import pstats
from pathlib import Path

import pytest
from typer.testing import CliRunner

from bench.cli import app
from bench.stage import StageTimes, measure, summarise
from shared.errors import ConfigError


def test_a_short_measure_times_both_sessions_in_step_and_writes_the_profile(
    tmp_path: Path,
) -> None:
    prof = tmp_path / "stage.prof"
    metrics, rows = measure(0.2, 2, warmup_s=0.3, profile_path=prof)
    for name in ("full", "bare"):
        assert metrics[f"{name}_steps"] == 200  # 1 ms steps, recorded in the segments only
        assert metrics[f"{name}_control_ticks"] == 50  # 250 Hz
        assert 0 < metrics[f"{name}_control_p50_us"] <= metrics[f"{name}_control_p99_us"]
        assert metrics[f"{name}_cpu_pct"] > 0
    calls = {(r["session"], r["part"]): r["calls"] for r in rows}
    assert calls["full", "StateMonitor.update"] == 50
    assert calls["bare", "StateMonitor.update"] == 0  # the baseline runs without the monitor
    assert calls["full", "ControlStage._observe"] == 200
    assert metrics["control_p50_ratio_full_bare"] > 1.0  # the monitor costs something
    assert pstats.Stats(str(prof)).total_calls > 0


def test_the_ratios_are_the_full_stage_over_the_baseline() -> None:
    full = StageTimes(steps_ns=[4000, 1000], control=[True, False], parts_ns={"X.f": []})
    bare = StageTimes(steps_ns=[2000, 1000], control=[True, False])
    metrics, rows = summarise({"full": full, "bare": bare}, {"full": {}, "bare": {}})
    assert metrics["full_control_p50_us"] == 4.0 and metrics["bare_control_p50_us"] == 2.0
    assert metrics["control_p50_ratio_full_bare"] == 2.0
    assert metrics["step_mean_ratio_full_bare"] == pytest.approx(2.5 / 1.5)
    assert metrics["full_cpu_pct"] == pytest.approx(0.25)  # 2.5 µs of each 1 ms
    (row,) = rows  # a part never called: a row without figures
    assert (row["session"], row["part"], row["calls"]) == ("full", "X.f", 0)
    assert all(math.isnan(row[k]) for k in ("p50_us", "p99_us", "mean_us"))


@pytest.mark.parametrize(
    ("seconds", "segments", "warmup_s"), [(0.0, 1, 0.0), (1.0, 0, 0.0), (1.0, 1, -1.0)]
)
def test_bad_run_lengths_are_refused_quoting_the_value(
    seconds: float, segments: int, warmup_s: float
) -> None:
    with pytest.raises(ConfigError, match="got"):
        measure(seconds, segments, warmup_s)


def test_the_suite_is_a_teleop_bench_command() -> None:
    res = CliRunner().invoke(app, ["stage", "--help"])
    assert res.exit_code == 0
    assert "--segments" in res.output and "--profile" in res.output
