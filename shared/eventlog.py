"""A fixed-size ring of integer event rows (times in ns, sequence numbers), for latency
measurements taken from real events: appending costs one row write and never allocates, the
oldest rows are overwritten once it is full, and :meth:`EventLog.rows` returns them oldest
first. The daemons keep their loop-B and loop-C hop logs in these (bench.loops joins them)."""

from __future__ import annotations

import numpy as np


class EventLog:
    def __init__(self, columns: int, capacity: int) -> None:
        if columns < 1 or capacity < 1:
            raise ValueError(f"EventLog needs columns, capacity >= 1, got {columns}, {capacity}")
        self._rows = np.zeros((capacity, columns), dtype=np.int64)
        self._total = 0

    def add(self, *values: int) -> None:
        self._rows[self._total % len(self._rows)] = values
        self._total += 1

    @property
    def total(self) -> int:
        """Rows ever added (the ring keeps the last ``capacity``)."""
        return self._total

    def rows(self) -> np.ndarray:
        """(n, columns) int64, oldest first."""
        cap = len(self._rows)
        if self._total <= cap:
            return self._rows[: self._total].copy()
        k = self._total % cap
        return np.concatenate([self._rows[k:], self._rows[:k]])
