"""The operator's loop instrumentation (spec 01, "the four feedback loops"), kept as the tick
runs and read only when ``stats()`` is asked for.

- **Loop A** (predictive force): per tick, from the device sample to the force written to the
  device, on the core's ``perf_clock``; a bounded deque of ns, summarised by
  :func:`loop_a_ms` and thinned for CDFs by :func:`loop_a_sample_ms`.
- **Loop B's last hops** (model update): per remote sample the twin took in, (remote send ns on
  the remote clock, arrival, jitter release = twin updated) in :class:`TwinInLog`, a flat
  preallocated ring; ``bench.loops`` joins it with the remote's event rings.

Recording allocates nothing: one deque append per tick, three stores into an ``array`` per
sample.
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Sequence

TWIN_IN_ROWS = 16_384  # ≈ 16 s of 1 kHz remote samples
LOOP_A_ROWS = 200_000  # loop-A latencies kept (≈ 200 s at 1 kHz)


class TwinInLog:
    """Loop B's last hops: the last ``rows`` (remote send ns on the remote clock, arrival ns,
    twin-update ns) of the remote samples the twin took in — a flat preallocated ring."""

    def __init__(self, rows: int = TWIN_IN_ROWS) -> None:
        self._rows = rows
        self._ring = array("q", bytes(8 * 3 * rows))
        self._total = 0

    def add(self, send_ns: int, arrival_ns: int, twin_ns: int) -> None:
        k = 3 * (self._total % self._rows)
        ring = self._ring
        ring[k] = send_ns
        ring[k + 1] = arrival_ns
        ring[k + 2] = twin_ns
        self._total += 1

    def rows(self) -> list[list[int]]:
        """Oldest first: per remote sample the twin took in, [remote send ns (remote
        clock), arrival ns, twin-update ns] (local clock) — loop B's last hops."""
        total, cap = self._total, self._rows
        n = min(total, cap)
        start = 0 if total <= cap else total % cap
        ring = self._ring
        out = []
        for i in range(n):
            k = 3 * ((start + i) % cap)
            out.append([ring[k], ring[k + 1], ring[k + 2]])
        return out


def loop_a_ms(values_ns: Sequence[int]) -> dict[str, float]:
    """Loop A's p50 and p99 (ms); NaN without a measurement."""
    import numpy as np

    if not values_ns:
        return {"loop_a_p50_ms": math.nan, "loop_a_p99_ms": math.nan}
    arr = np.asarray(values_ns, dtype=float) / 1e6
    p50, p99 = np.percentile(arr, [50, 99])
    return {"loop_a_p50_ms": float(p50), "loop_a_p99_ms": float(p99)}


def loop_a_sample_ms(values_ns: Sequence[int], n: int = 2000) -> list[float]:
    """At most ``n`` loop-A latencies (ms), spread evenly over the run (for CDFs)."""
    values = list(values_ns)
    if len(values) > n:
        step = (len(values) - 1) / (n - 1)
        values = [values[round(i * step)] for i in range(n)]
    return [v / 1e6 for v in values]
