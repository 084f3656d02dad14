"""The tool's speed as the robot moved, measured on the robot's own timeline.

A sample on the wire is stamped when it is sent; the robot state it carries was measured a
little earlier (the stage's last step, in its own process), and the gap varies. Speeds
taken from send stamps therefore read up to a quarter faster than the robot moved when the
machine is loaded. :class:`SpeedMeter` takes each new robot state with its own measurement
time and reports the fastest average speed over any ``window_ns`` (default 20 ms: long
enough that the 5 µm position quantisation and 1 ms steps do not read as speed, short
enough to see a burst): per reporting period (:meth:`take_period_max`, e.g. one Status) and
over the whole session (``max_m_s``).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence

WINDOW_NS = 20_000_000


class SpeedMeter:
    """Fastest speed over ``window_ns`` of a point given as ``(time, position)`` pairs."""

    def __init__(self, window_ns: int = WINDOW_NS) -> None:
        if window_ns <= 0:
            raise ValueError(f"window_ns must be > 0, got {window_ns}")
        self.window_ns = window_ns
        self._pts: deque[tuple[int, float, float, float]] = deque()
        self._last_t: int | None = None
        self.max_m_s = 0.0  # over everything seen
        self._period_max = 0.0  # since the last take_period_max()

    def add(self, t_ns: int, p: Sequence[float]) -> None:
        """A robot state measured at ``t_ns`` (a repeated or older time is ignored: the same
        state read again)."""
        last = self._last_t
        if last is not None and t_ns <= last:
            return
        self._last_t = t_ns
        pts = self._pts
        x, y, z = float(p[0]), float(p[1]), float(p[2])
        pts.append((t_ns, x, y, z))
        # the newest point at least a window older than this one: speed over [it, now]
        horizon = t_ns - self.window_ns
        while len(pts) > 2 and pts[1][0] <= horizon:
            pts.popleft()
        t0, x0, y0, z0 = pts[0]
        if t0 > horizon or t0 == t_ns:
            return  # less than a window of history yet
        v = math.sqrt((x - x0) ** 2 + (y - y0) ** 2 + (z - z0) ** 2) / ((t_ns - t0) / 1e9)
        if v > self._period_max:
            self._period_max = v
        if v > self.max_m_s:
            self.max_m_s = v

    def reset_history(self) -> None:
        """Forget the window (a robot re-connected, a jump in time): the next speed is taken
        over a full window of new states."""
        self._pts.clear()
        self._last_t = None

    def take_period_max(self) -> float:
        """The fastest speed since the last call (0 without a full window), then reset."""
        v, self._period_max = self._period_max, 0.0
        return v
