"""Link cuts: black-outs of both directions of the emulated link, scheduled or on demand.

Pure (time passed in, ``time.monotonic_ns()`` in the proxy). A cut is either

* **scheduled**: ``(at_s, duration_s)``, relative to the first packet the proxy sees (like the
  warm-up: a client may take seconds to start), so ``--cut 5:1`` blacks the link out from 5 s
  to 6 s after the first packet;
* **manual**: started and ended by a call (:meth:`LinkCut.set_manual`), which the proxy makes
  on SIGUSR1 (a toggle) or while a control file exists.

The link is cut while any cut is active. What the proxy does with it (:mod:`netem.proxy`):
UDP datagrams are dropped (sent during the cut, or due for delivery during it); a TCP stream
is held (not read, not forwarded; the sender's kernel buffers fill and its writes block) and
released when the link returns, in order, uncorrupted; a TCP connection opened during the cut
is accepted locally but not connected upstream until the link returns. That is what an outage
does to TCP: the bytes are not delivered, nothing is lost for good (the sender retransmits),
and the connection dies only if an endpoint gives up on it (zenoh's lease, the kernel's
``tcp_retries2`` after ~15 min). A real TCP delivers its backlog at its next retransmission,
up to one backed-off RTO after the link returns; the proxy releases it at once (best case),
so a recovery slower than a second after a cut is the endpoints' doing, not the emulator's.

Every cut is recorded with its start and end on the monotonic clock (``CLOCK_MONOTONIC`` ns,
the daemons' clock on the same host), for the stats JSON.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any, Literal

from shared.errors import ConfigError

CutSource = Literal["schedule", "signal", "file", "call"]


def parse_cut(text: str) -> tuple[float, float]:
    """``AT_S:DURATION_S`` (seconds after the first packet, seconds long) → a pair."""
    at, sep, dur = text.partition(":")
    try:
        at_s, dur_s = float(at), float(dur)
    except ValueError:
        at_s = dur_s = float("nan")
    if not sep or not (at_s >= 0.0) or not (dur_s > 0.0) or at_s == float("inf"):
        raise ConfigError(
            f"a cut must look like 'AT_S:DURATION_S' with AT_S >= 0 and DURATION_S > 0, "
            f"e.g. '5:1', got {text!r}"
        )
    return at_s, dur_s


@dataclasses.dataclass
class CutRecord:
    """One cut: monotonic ns start and end (``None`` while it lasts), and what made it."""

    start_ns: int
    end_ns: int | None
    source: CutSource

    def as_dict(self) -> dict[str, Any]:
        dur = None if self.end_ns is None else (self.end_ns - self.start_ns) / 1e9
        return {
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "duration_s": dur,
            "source": self.source,
        }


class LinkCut:
    """Whether the link is cut at a given time (both directions at once)."""

    def __init__(self, scheduled: Sequence[tuple[float, float]] = ()) -> None:
        for at_s, dur_s in scheduled:
            if not (at_s >= 0.0 and dur_s > 0.0):
                raise ConfigError(f"a cut needs at_s >= 0 and duration_s > 0, got {at_s}:{dur_s}")
        self._scheduled_ns = sorted((round(a * 1e9), round((a + d) * 1e9)) for a, d in scheduled)
        self.first_ns: int | None = None
        self._manual: CutRecord | None = None
        self._records: list[CutRecord] = []

    def packet(self, now_ns: int) -> None:
        """A packet was seen at ``now_ns`` (the first one starts the schedule's clock)."""
        if self.first_ns is None:
            self.first_ns = now_ns
            self._records.extend(
                CutRecord(now_ns + a, now_ns + b, "schedule") for a, b in self._scheduled_ns
            )

    def active(self, now_ns: int) -> bool:
        """True while any cut covers ``now_ns``."""
        if self._manual is not None:
            return True
        if self.first_ns is None:
            return False
        rel = now_ns - self.first_ns
        return any(a <= rel < b for a, b in self._scheduled_ns)

    @property
    def manual(self) -> bool:
        return self._manual is not None

    def set_manual(self, on: bool, now_ns: int, source: CutSource = "call") -> bool:
        """Start (``on``) or end a manual cut at ``now_ns``; returns whether it changed."""
        if on == (self._manual is not None):
            return False
        if on:
            self._manual = CutRecord(now_ns, None, source)
            self._records.append(self._manual)
        else:
            assert self._manual is not None
            self._manual.end_ns = now_ns
            self._manual = None
        return True

    def toggle(self, now_ns: int, source: CutSource = "signal") -> bool:
        """Start a manual cut if none is on, else end it; returns whether the link is now cut."""
        self.set_manual(self._manual is None, now_ns, source)
        return self._manual is not None

    def records(self, now_ns: int) -> list[dict[str, Any]]:
        """Every cut started by ``now_ns`` (scheduled ones that have begun), oldest first."""
        rows = [r for r in self._records if r.start_ns <= now_ns]
        return [r.as_dict() for r in sorted(rows, key=lambda r: r.start_ns)]

    def snapshot(self, now_ns: int) -> dict[str, Any]:
        return {
            "active": self.active(now_ns),
            "scheduled": [[a / 1e9, (b - a) / 1e9] for a, b in self._scheduled_ns],
            "cuts": self.records(now_ns),
        }
