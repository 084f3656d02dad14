"""Drawing scores against hand-computable cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.scoring import densify, score_drawing, segment_lengths


def line(x0: float, x1: float, y: float = 0.0, n: int = 1001) -> np.ndarray:
    return np.column_stack([np.linspace(x0, x1, n), np.full(n, y)])


def test_identical_ink_scores_perfectly() -> None:
    ink = line(0.0, 0.1)
    s = score_drawing(ink, ink, ink, np.full(len(ink), 2.0))
    assert s.mean_error_mm == pytest.approx(0.0, abs=1e-9)
    assert s.coverage_2mm_pct == pytest.approx(100.0)
    assert s.false_contact_mm == 0.0 and s.lost_contact_mm == 0.0
    assert s.force_mean_n == pytest.approx(2.0) and s.force_peak_n == pytest.approx(2.0)
    assert s.real_ink_mm == pytest.approx(100.0)


def test_offset_ink_error_equals_offset() -> None:
    virtual = line(0.0, 0.1)
    real = line(0.0, 0.1, y=0.001)
    s = score_drawing(real, virtual, virtual)
    assert s.mean_error_mm == pytest.approx(1.0, abs=1e-6)
    assert s.max_error_mm == pytest.approx(1.0, abs=1e-6)
    assert s.coverage_2mm_pct == pytest.approx(100.0)
    assert s.pattern_error_mm == pytest.approx(1.0, abs=1e-6)


def test_far_offset_is_false_and_lost_contact() -> None:
    virtual = line(0.0, 0.1)
    real = line(0.0, 0.1, y=0.01)
    s = score_drawing(real, virtual, virtual)
    assert s.mean_error_mm == pytest.approx(10.0, abs=1e-6)
    assert s.coverage_2mm_pct == pytest.approx(0.0)
    assert s.false_contact_mm == pytest.approx(100.0, rel=1e-3)
    assert s.lost_contact_mm == pytest.approx(100.0, rel=1e-3)


def test_half_drawn_covers_half_and_loses_half() -> None:
    virtual = line(0.0, 0.1)
    real = line(0.0, 0.05, n=501)
    s = score_drawing(real, virtual, virtual)
    assert s.mean_error_mm == pytest.approx(0.0, abs=1e-6)
    # the last 2 mm beyond the end of the real ink still count as covered
    assert s.coverage_2mm_pct == pytest.approx(52.0, abs=0.3)
    assert s.lost_contact_mm == pytest.approx(48.0, abs=0.3)
    assert s.false_contact_mm == 0.0


def test_pen_lifts_do_not_count_as_length() -> None:
    pts = np.vstack([line(0.0, 0.01, n=11), line(0.05, 0.06, n=11)])
    assert segment_lengths(pts, gap_m=0.005).sum() == pytest.approx(0.02)


def test_sparse_pattern_is_densified() -> None:
    square = np.array([[0, 0], [0.1, 0], [0.1, 0.1], [0, 0.1], [0, 0]], dtype=float)
    dense = densify(square, step_m=0.001, gap_m=None)
    assert len(dense) > 400
    steps = np.linalg.norm(np.diff(dense, axis=0), axis=1)
    assert steps.max() <= 0.001 + 1e-12


def test_empty_real_ink_is_all_lost() -> None:
    virtual = line(0.0, 0.1)
    s = score_drawing(np.zeros((0, 2)), virtual, virtual)
    assert math.isnan(s.mean_error_mm)
    assert s.coverage_2mm_pct == pytest.approx(0.0)
    assert s.lost_contact_mm == pytest.approx(100.0, rel=1e-3)
    assert math.isnan(s.force_mean_n)


def test_non_finite_points_are_ignored() -> None:
    virtual = line(0.0, 0.1)
    real = np.vstack([line(0.0, 0.1), [[np.nan, 0.0]]])
    s = score_drawing(real, virtual, virtual)
    assert s.mean_error_mm == pytest.approx(0.0, abs=1e-9)


def test_pattern_strokes_are_separated_by_nan_rows_and_densified_whole() -> None:
    two = np.array([[0, 0], [0.1, 0], [np.nan, np.nan], [0, 0.05], [0.1, 0.05]], dtype=float)
    dense = densify(two, step_m=0.001, gap_m=None)
    assert np.isfinite(dense).all()
    # no segment joins the strokes, and each stroke is sampled every millimetre
    assert len(dense) == 2 * 101
    real = np.column_stack([np.linspace(0, 0.1, 51), np.full(51, 0.05)])
    s = score_drawing(real, real, two)
    assert s.pattern_error_mm == pytest.approx(0.0, abs=1e-9)
