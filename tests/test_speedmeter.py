"""shared.speedmeter: the tool's speed on the robot's own timeline."""

from __future__ import annotations

import pytest

from shared.speedmeter import SpeedMeter

MS = 1_000_000


def test_constant_speed_reads_as_itself_once_a_window_is_full() -> None:
    m = SpeedMeter(20 * MS)
    for k in range(19):
        m.add(k * MS, (0.2 * k * 1e-3, 0.0, 0.0))
    assert m.max_m_s == 0.0  # 18 ms of history: no speed yet
    for k in range(19, 200):
        m.add(k * MS, (0.2 * k * 1e-3, 0.0, 0.0))
    assert m.max_m_s == pytest.approx(0.2)
    assert m.take_period_max() == pytest.approx(0.2)
    assert m.take_period_max() == 0.0  # reset by the take


def test_irregular_state_times_do_not_inflate_the_speed() -> None:
    """States measured at irregular times (a descheduled stage) at a true 0.25 m/s: the
    meter uses each state's own time, so it reads 0.25 m/s however the states are spaced."""
    m = SpeedMeter(20 * MS)
    t = 0
    gaps = [1, 1, 6, 1, 1, 1, 4, 2, 1, 9, 1, 1]
    for k in range(400):
        t += gaps[k % len(gaps)] * MS
        m.add(t, (0.25 * t / 1e9, 0.0, 0.0))
        m.add(t, (9.0, 9.0, 9.0))  # the same state time again: ignored
    assert m.max_m_s == pytest.approx(0.25, rel=1e-9)


def test_a_burst_is_seen_and_reset_history_forgets_the_window() -> None:
    m = SpeedMeter(20 * MS)
    for k in range(100):
        x = 0.1 * k * 1e-3 + (0.01 if k >= 50 else 0.0)  # a 10 mm jump at 50 ms
        m.add(k * MS, (x, 0.0, 0.0))
    assert m.max_m_s == pytest.approx(0.1 + 0.01 / 0.02, rel=0.01)
    m.reset_history()
    m.add(10**12, (5.0, 5.0, 5.0))  # far away and much later: no speed without a window
    assert m.take_period_max() == pytest.approx(0.6, rel=0.01)  # the burst, before the reset
    assert m.take_period_max() == 0.0
    with pytest.raises(ValueError, match="window_ns"):
        SpeedMeter(0)
