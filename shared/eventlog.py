"""A fixed-size ring of integer event rows (times in ns, sequence numbers), for latency
measurements taken from real events: the oldest rows are overwritten once it is full, and
:meth:`EventLog.rows` returns them oldest first. The daemons keep their loop-B and loop-C hop
logs in these (bench.loops joins them).

Appending is one list append (the row's tuple): rows are copied into the numpy ring
:data:`CHUNK` at a time. A numpy row assignment from a tuple costs ~3-5 µs, several of them
per 1 kHz tick (measured in the remote's tick: 5.6 µs p50 for one); a chunk of 128 costs
about as much as two, once per 128 rows."""

from __future__ import annotations

import numpy as np

CHUNK = 128  # rows buffered before they are copied into the ring


class EventLog:
    def __init__(self, columns: int, capacity: int) -> None:
        if columns < 1 or capacity < 1:
            raise ValueError(f"EventLog needs columns, capacity >= 1, got {columns}, {capacity}")
        self._rows = np.zeros((capacity, columns), dtype=np.int64)
        self._columns = columns
        self._pending: list[tuple[int, ...]] = []
        self._written = 0  # rows copied into the ring so far

    def add(self, *values: int) -> None:
        pending = self._pending
        pending.append(values)
        if len(pending) >= CHUNK:
            self._flush()

    def _flush(self) -> None:
        pending = self._pending
        if not pending:
            return
        block = np.asarray(pending, dtype=np.int64).reshape(-1, self._columns)
        cap = len(self._rows)
        if len(block) > cap:
            block = block[-cap:]
            self._written += len(pending) - cap
        start = self._written % cap
        end = start + len(block)
        if end <= cap:
            self._rows[start:end] = block
        else:
            first = cap - start
            self._rows[start:] = block[:first]
            self._rows[: end - cap] = block[first:]
        self._written += len(block)
        pending.clear()

    @property
    def total(self) -> int:
        """Rows ever added (the ring keeps the last ``capacity``)."""
        return self._written + len(self._pending)

    def rows(self) -> np.ndarray:
        """(n, columns) int64, oldest first."""
        self._flush()
        cap = len(self._rows)
        if self._written <= cap:
            return self._rows[: self._written].copy()
        k = self._written % cap
        return np.concatenate([self._rows[k:], self._rows[:k]])
