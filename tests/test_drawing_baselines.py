"""The drawing sweep's three rows per condition, observer noise as a dimension, and the
targets on the paired error — on synthetic rows with known answers (no simulation)."""

from __future__ import annotations

from typing import Any

import pytest

from bench.drawing import (
    NOISE_ORIENTATION_DEG,
    NOISE_POSITION_M,
    Condition,
    baseline_cells,
    check_targets,
    smoothness_lines,
    with_baselines,
    with_noise,
)
from shared.errors import ConfigError


def test_each_off_condition_becomes_one_row_per_prediction_and_noise_doubles() -> None:
    conds = with_baselines(
        [Condition(algorithm=True), Condition(algorithm=False)], ["motion-law", "none"]
    )
    assert [c.baseline for c in conds] == ["algorithm", "motion-law prediction", "no prediction"]
    noisy = with_noise(conds, [False, True])
    assert len(noisy) == 6
    assert {(c.observer_position_noise_m, c.observer_orientation_noise_deg) for c in noisy} == {
        (0.0, 0.0),
        (NOISE_POSITION_M, NOISE_ORIENTATION_DEG),
    }
    assert len({c.label() for c in noisy}) == 6


def row(
    baseline: str, paired: float, board: str = "triangle", delay: float = 100.0, **kw: Any
) -> dict[str, Any]:
    return {
        "mode": "sim",
        "board_profile": board,
        "network_delay_ms": delay,
        "measurement_delay_ms": 0.0,
        "loss_pct": 0.0,
        "loss_model": "bernoulli",
        "algorithm": baseline == "algorithm",
        "baseline": baseline,
        "observer_noise_mm": 0.3,
        "observer_noise_deg": 0.1,
        "mean_error_mm": paired / 2,  # the nearest-neighbour error understates
        "paired_mean_error_mm": paired,
        "coverage_2mm_pct": 97.0,
        "cmd_jerk_max_m_s3": 100.0,
        "cmd_jerk_p99_m_s3": 50.0,
        "cmd_step_max_mm": 0.2,
        **kw,
    }


def test_targets_use_the_paired_error_and_name_the_best_baseline_and_ratio() -> None:
    rows = [row("algorithm", 0.8), row("motion-law prediction", 2.4), row("no prediction", 9.6)]
    (cell,) = baseline_cells(rows)
    assert cell["best"] == "motion-law prediction" and cell["ratio"] == pytest.approx(3.0)
    (line,) = check_targets(rows)
    assert "paired mean 0.800 mm (≤ 1)" in line and "→ met" in line
    assert "best baseline (motion-law prediction) 2.400 mm, 3.0×" in line
    # the nearest-neighbour error (0.4 mm) would pass a row whose paired error fails
    (bad,) = check_targets([row("algorithm", 1.2), row("no prediction", 9.6)])
    assert "MISSED" in bad


def test_random_walk_board_needs_the_best_baseline_3x_worse_at_100_ms() -> None:
    ok = [row("algorithm", 1.0, "random-walk"), row("motion-law prediction", 3.1, "random-walk")]
    assert check_targets(ok)[0].endswith("(≥ 3 at every seed) → met")
    close = [row("algorithm", 1.0, "random-walk"), row("motion-law prediction", 2.9, "random-walk")]
    assert check_targets(close)[0].endswith("(≥ 3 at every seed) → MISSED")


def test_lossy_rows_compare_with_the_same_board_and_noise() -> None:
    rows = [
        row("algorithm", 1.0),
        row("algorithm", 0.1, board="random-walk"),
        row("algorithm", 1.4, loss_pct=50.0),
    ]
    assert any("1.40× the no-loss error (≤ 1.5) → met" in x for x in check_targets(rows))


def test_smoothness_table_has_a_row_per_condition() -> None:
    lines = smoothness_lines([row("algorithm", 1.0), row("no prediction", 5.0, loss_pct=50.0)])
    assert len(lines) == 4 and "| 100 | 50 |" in lines[-1] and "jerk p99" in lines[0]
    assert smoothness_lines([]) == []


def test_bad_prediction_and_noise_lists_are_config_errors() -> None:
    from bench.drawing import _noise_levels, _predictions

    with pytest.raises(ConfigError, match="--prediction"):
        _predictions("motion-law,oracle")
    with pytest.raises(ConfigError, match="--observer-noise"):
        _noise_levels("loud")
