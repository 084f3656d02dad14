"""The drawing sweep's run-to-run spread (``--repeats``): which conditions repeat, how the
repeats fold into one row, and targets judged at the worst seed."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from bench.conditions import BoardMotion, Condition, drawing_row
from bench.drawing import check_targets, merge_repeats, repeat_conditions, spread_lines


def _row(cond: Condition, paired: float, cov: float = 99.0) -> dict[str, Any]:
    row = drawing_row(
        cond,
        "sim",
        {
            "mean_error_mm": paired,
            "max_error_mm": 2 * paired,
            "coverage_2mm_pct": cov,
            "paired_mean_error_mm": paired,
        },
    )
    return row


NOISY = Condition(network_delay_ms=100.0, observer_position_noise_m=3e-4)


def test_only_loss_free_conditions_the_seed_changes_repeat() -> None:
    plain = Condition(network_delay_ms=100.0)  # ideal profile, no noise, triangle board
    walk = Condition(board=BoardMotion(profile="random-walk"))
    lossy = replace(NOISY, loss_pct=50.0)
    extra = repeat_conditions([plain, NOISY, walk, lossy], 3)
    assert [(c.seed, c.board.profile) for c in extra] == [
        (2, "triangle"),
        (3, "triangle"),
        (2, "random-walk"),
        (3, "random-walk"),
    ]
    assert repeat_conditions([NOISY], 1) == []


def test_repeats_fold_into_the_base_seed_row_with_their_range() -> None:
    rows = [_row(NOISY, 0.20), _row(replace(NOISY, seed=2), 0.35, 96.0)]
    rows.append(_row(replace(NOISY, seed=3), 0.25))
    rows.append(_row(Condition(network_delay_ms=0.0), 0.1))  # ran once
    merged = merge_repeats(rows, base_seed=1)
    assert len(merged) == 2
    r = merged[0]
    assert r["paired_mean_error_mm"] == 0.20  # the base seed's figure is the row's
    assert r["repeats"] == 3 and r["seeds"] == [1, 2, 3]
    assert r["paired_mean_error_mm_lo"] == 0.20 and r["paired_mean_error_mm_hi"] == 0.35
    assert r["coverage_2mm_pct_lo"] == 96.0
    assert "repeats" not in merged[1]
    table = "\n".join(spread_lines(merged))
    assert "0.200–0.350" in table and "1, 2, 3" in table and "1 loss-free rows ran once" in table


def test_a_target_missed_at_one_seed_is_missed() -> None:
    good = [_row(NOISY, 0.2), _row(replace(NOISY, seed=2), 0.3)]
    bad = [_row(NOISY, 0.2), _row(replace(NOISY, seed=2), 1.4)]  # one seed over 1 mm
    (line_good,) = [x for x in check_targets(merge_repeats(good, 1)) if "100 ms" in x]
    (line_bad,) = [x for x in check_targets(merge_repeats(bad, 1)) if "100 ms" in x]
    assert line_good.endswith("met") and "worst seed 0.300 mm" in line_good
    assert "MISSED" in line_bad and "worst seed 1.400 mm" in line_bad
