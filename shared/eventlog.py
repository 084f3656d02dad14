"""A fixed-size ring of integer event rows (times in ns, sequence numbers), for latency
measurements taken from real events: the oldest rows are overwritten once it is full, and
:meth:`EventLog.rows` returns them oldest first. The daemons keep their loop-B and loop-C hop
logs in these (bench.loops joins them).

Appending is one list append (the row's tuple): rows are copied into the numpy ring
:data:`CHUNK` at a time. A numpy row assignment from a tuple costs ~3-5 µs, several of them
per 1 kHz tick (measured in the remote's tick: 5.6 µs p50 for one); a chunk of 128 costs
about as much as two, once per 128 rows.

The ring's memory is written once when it is made: ``np.zeros`` maps fresh zero pages that
become resident only when first written, so a ring filled over its first minutes took page
faults on the 1 kHz tick and grew the daemon's RSS all that while (the remote's loop-B
release ring, 5.2 MB over its first 130 s, read as a leak by the soak, finding 9).

:class:`IntRing` is the one-column case with a deque's ``append`` (the operator's loop-A
latencies)."""

from __future__ import annotations

from array import array
from collections.abc import Iterator, Sequence
from typing import Any, overload

import numpy as np

CHUNK = 128  # rows buffered before they are copied into the ring


def wrap_int64(value: int) -> int:
    """``value`` as the int64 with the same low 64 bits (a u64 above 2**63 - 1 reads as
    negative). Wire fields are u64 (send times): a forged one must not take the ring, and
    with it the daemon's tick, down with an OverflowError (``teleop-bench faults`` found
    one: a mutated operator sample under the operator's own tag, released by the remote)."""
    return ((value + 2**63) % 2**64) - 2**63


class EventLog:
    def __init__(self, columns: int, capacity: int) -> None:
        if columns < 1 or capacity < 1:
            raise ValueError(f"EventLog needs columns, capacity >= 1, got {columns}, {capacity}")
        self._rows = np.empty((capacity, columns), dtype=np.int64)
        self._rows.fill(0)  # resident now, not page by page on the tick (module docstring)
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
        try:
            block = np.asarray(pending, dtype=np.int64).reshape(-1, self._columns)
        except OverflowError:
            block = np.asarray(
                [[wrap_int64(v) for v in row] for row in pending], dtype=np.int64
            ).reshape(-1, self._columns)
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


class IntRing(Sequence[int]):
    """The last ``capacity`` integers appended, oldest first: a ``deque(maxlen=capacity)`` of
    ints in a preallocated int64 array (8 B a value, resident from the start, one store per
    append; a deque takes ~40 B a value and grows until full)."""

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ValueError(f"IntRing needs capacity >= 1, got {capacity}")
        self._ring = array("q", bytes(8 * capacity))
        self._cap = capacity
        self.total = 0  # values ever appended

    def append(self, value: int) -> None:
        self._ring[self.total % self._cap] = value
        self.total += 1

    def __len__(self) -> int:
        return min(self.total, self._cap)

    def values(self) -> np.ndarray:
        """The kept values, oldest first (int64, a copy)."""
        ring = np.frombuffer(self._ring, dtype=np.int64)
        if self.total <= self._cap:
            return ring[: self.total].copy()
        k = self.total % self._cap
        return np.concatenate([ring[k:], ring[:k]])

    def __array__(self, dtype: Any = None, copy: bool | None = None) -> np.ndarray:
        v = self.values()
        return v if dtype is None else v.astype(dtype)

    @overload
    def __getitem__(self, index: int) -> int: ...
    @overload
    def __getitem__(self, index: slice) -> list[int]: ...
    def __getitem__(self, index: int | slice) -> int | list[int]:
        if isinstance(index, slice):
            return [int(v) for v in self.values()[index]]
        n = len(self)
        if not -n <= index < n:
            raise IndexError(f"IntRing index {index} out of range for {n} values")
        return int(self._ring[(self.total - n + index % n) % self._cap])

    def __iter__(self) -> Iterator[int]:
        return iter(self.values().tolist())
