"""A ring of (sequence number, arrival ns) of the kinematic samples a daemon accepted.

The receive-latency measurement (``teleop-bench demo``) joins it with the emulator's tap
(:mod:`netem.proxy`, ``--tap-json``: when it handed each kinematic datagram to the socket,
with the sample's kind and sequence number): on one host both sides read the same
``CLOCK_MONOTONIC``, so arrival − hand-off is the time a sample waited between the socket
and the daemon's arrival stamp (in the kernel, in zenoh, behind the GIL). The arrival stamp
is the transport's own (the subscriber callback's ``Received.arrival_ns``), on the
transport clock. Recording is one store into a preallocated array per sample.
"""

from __future__ import annotations

from array import array

DEFAULT_CAPACITY = 65_536  # about a minute at 1 kHz


class ArrivalLog:
    """The last ``capacity`` (seq, arrival_ns) pairs, oldest first on read."""

    def __init__(self, capacity: int = DEFAULT_CAPACITY) -> None:
        if capacity <= 0:
            raise ValueError(f"capacity must be > 0, got {capacity}")
        self._seq = array("q", bytes(8 * capacity))
        self._ns = array("q", bytes(8 * capacity))
        self._cap = capacity
        self.total = 0

    def record(self, seq: int, arrival_ns: int) -> None:
        k = self.total % self._cap
        self._seq[k] = seq
        self._ns[k] = arrival_ns
        self.total += 1

    def rows(self) -> tuple[list[int], list[int]]:
        """(seqs, arrival ns), oldest first."""
        n = min(self.total, self._cap)
        start = 0 if self.total <= self._cap else self.total % self._cap
        idx = [(start + i) % self._cap for i in range(n)]
        return [self._seq[i] for i in idx], [self._ns[i] for i in idx]
