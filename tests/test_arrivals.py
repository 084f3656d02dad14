from __future__ import annotations

import pytest

from shared.arrivals import ArrivalLog


def test_rows_oldest_first_and_wraps() -> None:
    log = ArrivalLog(capacity=3)
    assert log.rows() == ([], [])
    for seq in range(5):
        log.record(seq, 1000 + seq)
    assert log.rows() == ([2, 3, 4], [1002, 1003, 1004])
    assert log.total == 5


def test_capacity_must_be_positive() -> None:
    with pytest.raises(ValueError, match="capacity must be > 0, got 0"):
        ArrivalLog(0)
