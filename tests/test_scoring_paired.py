"""Paired drawing error (spec 07): real ink against the virtual ink of the same operator sample,
on synthetic inks whose answer is known."""

from __future__ import annotations

import numpy as np
import pytest

from bench.scoring import paired_error, score_drawing

SIDE_M = 0.10


def square_ink(step_m: float = 0.0001) -> np.ndarray:
    """A closed square of side 0.1 m drawn counter-clockwise, one point per step_m."""
    h = SIDE_M / 2
    corners = np.array([(-h, -h), (h, -h), (h, h), (-h, h), (-h, -h)])
    pts = []
    for a, b in zip(corners[:-1], corners[1:], strict=True):
        n = round(float(np.linalg.norm(b - a)) / step_m)
        pts.append(a + np.linspace(0.0, 1.0, n, endpoint=False)[:, None] * (b - a))
    return np.concatenate(pts)


def circle_ink(step_m: float = 0.0001) -> np.ndarray:
    r = SIDE_M / 2
    n = round(2 * np.pi * r / step_m)
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([r * np.cos(a), r * np.sin(a)])


def drawing() -> np.ndarray:
    """The square with its inscribed circle, a pen lift between them."""
    return np.vstack([square_ink(), circle_ink()])


def test_a_rigid_10_mm_shift_scores_10_mm_paired_but_less_nearest_neighbour() -> None:
    virtual = drawing()
    seq = np.arange(len(virtual))
    real = virtual + np.array([0.010, 0.0])
    s = score_drawing(real, virtual, virtual, real_seq=seq, virtual_seq=seq)
    assert s.paired_mean_error_mm == pytest.approx(10.0, abs=1e-9)
    assert s.paired_max_error_mm == pytest.approx(10.0, abs=1e-9)
    assert s.paired_within_2mm_pct == 0.0 and s.paired_pct == pytest.approx(100.0)
    assert s.mean_error_mm < 7.0  # the nearest-neighbour error understates the shift


def test_a_shift_of_a_square_is_along_on_two_edges_and_across_on_the_other_two() -> None:
    virtual = square_ink()
    seq = np.arange(len(virtual))
    p = paired_error(virtual + np.array([0.010, 0.0]), seq, virtual, seq)
    assert p.along_mean_abs_mm == pytest.approx(5.0, abs=0.01)  # horizontal edges: ±10 mm
    assert p.across_mean_abs_mm == pytest.approx(5.0, abs=0.01)  # vertical edges: 10 mm
    assert p.along_bias_mm == pytest.approx(0.0, abs=0.01)  # ahead on one edge, behind on the other


def test_shift_along_a_line_is_along_stroke_and_invisible_to_nearest_neighbour() -> None:
    x = np.linspace(0.0, 0.2, 2001)  # 0.1 mm per sample
    virtual = np.column_stack([x, np.zeros_like(x)])
    seq = np.arange(len(x))
    real = virtual + np.array([0.005, 0.0])  # 5 mm ahead along the stroke
    p = paired_error(real, seq, virtual, seq)
    assert p.mean_mm == pytest.approx(5.0)
    assert p.along_bias_mm == pytest.approx(5.0) and p.along_mean_abs_mm == pytest.approx(5.0)
    assert p.across_mean_abs_mm == pytest.approx(0.0, abs=1e-9)
    s = score_drawing(real, virtual, virtual)
    assert s.mean_error_mm < 0.2  # only the 5 mm past the end is off the virtual line


def test_lagging_ink_has_a_negative_along_bias_of_speed_times_lag() -> None:
    dt_s, v = 1e-3, 0.05  # 1 kHz samples at 50 mm/s
    x = v * dt_s * np.arange(3000)
    virtual = np.column_stack([x, np.zeros_like(x)])
    seq = np.arange(len(x))
    lag = 40  # the robot is where the virtual ink was 40 samples before
    real = virtual[:-lag]
    p = paired_error(real, seq[lag:], virtual, seq)
    assert p.along_bias_mm == pytest.approx(-v * lag * dt_s * 1e3)  # -2 mm
    assert p.across_mean_abs_mm == pytest.approx(0.0, abs=1e-9)


def test_across_stroke_offset_is_across() -> None:
    y = np.linspace(0.0, 0.1, 1001)
    virtual = np.column_stack([np.zeros_like(y), y])
    seq = np.arange(len(y))
    p = paired_error(virtual + np.array([0.001, 0.0]), seq, virtual, seq)
    assert p.across_mean_abs_mm == pytest.approx(1.0)
    assert p.along_mean_abs_mm == pytest.approx(0.0, abs=1e-9)


def test_several_real_points_of_one_sample_pair_with_its_one_virtual_point() -> None:
    virtual = np.array([[0.0, 0.0], [0.001, 0.0], [0.002, 0.0]])
    vseq = np.array([10, 11, 12])
    real = np.array([[0.0, 0.0], [0.0, 0.0005], [0.001, 0.0], [0.05, 0.05]])
    rseq = np.array([10, 10, 11, 99])  # 99 drew no virtual ink: not paired
    p = paired_error(real, rseq, virtual, vseq)
    assert p.n == 3 and p.paired_pct == pytest.approx(75.0)
    assert p.mean_mm == pytest.approx(0.5 / 3)
    assert p.max_mm == pytest.approx(0.5)


def test_no_sequence_numbers_leave_the_paired_fields_nan_and_bad_lengths_raise() -> None:
    ink = np.column_stack([np.linspace(0, 0.1, 101), np.zeros(101)])
    s = score_drawing(ink, ink, ink)
    assert np.isnan(s.paired_mean_error_mm)
    with pytest.raises(ValueError, match="one sequence number per ink point"):
        paired_error(ink, np.arange(5), ink, np.arange(101))
    empty = paired_error(np.zeros((0, 2)), np.zeros(0), ink, np.arange(101))
    assert empty.n == 0 and np.isnan(empty.mean_mm)
