"""Command-path smoothness (E4) on paths whose jerk is known."""

from __future__ import annotations

import numpy as np
import pytest

from bench.smoothness import path_smoothness

DT_NS = 4_000_000  # a 250 Hz controller


def test_constant_jerk_path_reports_that_jerk() -> None:
    t = np.arange(200) * DT_NS
    s = t / 1e9
    jerk = 2.0  # m/s³ along x: x = j t³ / 6
    p = np.column_stack([jerk * s**3 / 6, np.zeros_like(s), np.zeros_like(s)])
    r = path_smoothness(t, p)
    assert r["cmd_jerk_max_m_s3"] == pytest.approx(jerk, rel=1e-6)
    assert r["cmd_jerk_p99_m_s3"] == pytest.approx(jerk, rel=1e-6)
    assert r["cmd_step_max_mm"] == pytest.approx(1e3 * (jerk / 6) * (s[-1] ** 3 - s[-2] ** 3))


def test_constant_velocity_has_no_jerk_and_a_step_is_a_spike() -> None:
    t = np.arange(100) * DT_NS
    p = np.column_stack([0.05 * t / 1e9, np.zeros(100), np.zeros(100)])
    smooth = path_smoothness(t, p)
    assert smooth["cmd_jerk_max_m_s3"] == pytest.approx(0.0, abs=1e-6)
    assert smooth["cmd_step_max_mm"] == pytest.approx(0.05 * 4e-3 * 1e3)
    p[50:, 1] += 0.001  # a 1 mm jump across the path
    jumpy = path_smoothness(t, p)
    assert jumpy["cmd_step_max_mm"] == pytest.approx(np.hypot(0.2, 1.0), rel=1e-6)
    assert jumpy["cmd_jerk_max_m_s3"] == pytest.approx(2 * 0.001 / (4e-3) ** 3, rel=1e-6)


def test_a_held_tick_is_a_longer_interval_not_a_spike() -> None:
    t = np.delete(np.arange(100) * DT_NS, [40, 41, 42])
    p = np.column_stack([0.05 * t / 1e9, np.zeros(len(t)), np.zeros(len(t))])
    assert path_smoothness(t, p)["cmd_jerk_max_m_s3"] == pytest.approx(0.0, abs=1e-6)


def test_short_paths_are_nan_and_bad_input_raises() -> None:
    r = path_smoothness(np.array([0]), np.zeros((1, 3)))
    assert all(np.isnan(v) for v in r.values())
    with pytest.raises(ValueError, match="one instant per command"):
        path_smoothness(np.arange(3), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="must increase"):
        path_smoothness(np.array([0, 0, 1]), np.zeros((3, 3)))
