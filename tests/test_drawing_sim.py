"""The drawing experiment in simulated time: both real cores over the emulator's link model."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from typer.testing import CliRunner

from bench.cli import app
from bench.drawing import BoardMotion, Condition, conditions, pattern_polyline, run_sim

FAST = Condition(side_m=0.04, drawing_speed_m_s=0.1, board=BoardMotion(speed_m_s=0.05))


@pytest.mark.slow
def test_algorithm_keeps_ink_on_the_virtual_ink_at_100_ms_and_off_does_not() -> None:
    on = run_sim(replace(FAST, network_delay_ms=100.0, algorithm=True))
    off = run_sim(replace(FAST, network_delay_ms=100.0, algorithm=False))
    assert on["mean_error_mm"] <= 1.0
    assert on["coverage_2mm_pct"] >= 95.0
    assert off["mean_error_mm"] >= 5 * on["mean_error_mm"]
    # the robot really pressed the board, with about k_marker · press depth
    assert on["real_ink_mm"] > 100.0
    assert 0.5 < on["force_mean_n"] < 10.0
    assert on["operator_alarms"] == 0


def test_same_seed_same_drawing() -> None:
    cond = replace(FAST, network_delay_ms=20.0, loss_pct=20.0, side_m=0.02, duration_s=4.0)
    a, b = run_sim(cond), run_sim(cond)
    assert a["_real_xy"] == b["_real_xy"]
    assert a["link_a_to_b_dropped"] == b["link_a_to_b_dropped"] > 0


def test_pattern_polyline_separates_strokes() -> None:
    pts = pattern_polyline(Condition(side_m=0.1))
    breaks = ~np.isfinite(pts).all(axis=1)
    assert breaks.sum() == 2  # square, circle
    finite = pts[~breaks]
    assert np.abs(finite).max() == pytest.approx(0.05)


def test_conditions_are_the_product_of_the_lists() -> None:
    conds = conditions([0, 50], [0, 20], [True, False], [0], Condition())
    assert len(conds) == 8
    assert {(c.network_delay_ms, c.algorithm) for c in conds} == {
        (0, True),
        (0, False),
        (50, True),
        (50, False),
    }


def test_cli_rejects_bad_lists_with_a_clear_message() -> None:
    result = CliRunner().invoke(app, ["drawing", "--network-delay-ms", "10,abc"])
    assert result.exit_code != 0
    assert "abc" in str(result.exception) or "abc" in result.output
    result = CliRunner().invoke(app, ["drawing", "--algorithm", "maybe"])
    assert result.exit_code != 0
