"""An ink record whose memory stays bounded however long the drawing: the remote's real ink
and the operator's virtual ink (spec 02 scoring) are both one of these.

Each point is ``t_s``, ``x_m``, ``y_m`` (the board's own frame), ``force_n`` and ``seq`` (the
operator sample it belongs to, −1: none). The newest points sit in ``array`` columns (one
append per column per point: no Python object the cyclic garbage collector tracks); every
``buffer_points`` of them are written, as packed 40-byte rows, to an anonymous spill file
(``tempfile.TemporaryFile``: unlinked at once, gone with the process) and the columns
emptied. Kept in memory, a 1 kHz contact stream grew each daemon by 2.4 MB a minute
(``teleop-bench faults --soak-s 600``, finding 9); spilled, it costs ``buffer_points`` × 40 B
and one ~160 kB ``write`` every ``buffer_points`` ms, which the 1 kHz loop does not notice
(no text formatting on the loop: the CSV is written once, by :meth:`InkStore.write_csv`,
when the daemon shuts down, from the spill file and the columns).

The read side (:meth:`InkStore.xy`, the column properties, :meth:`InkStore.arrays`,
:meth:`InkStore.points`) reads the spill file back: for scoring and the end of a session,
not for the loop.
"""

from __future__ import annotations

import csv
import os
import tempfile
import weakref
from array import array
from collections.abc import Iterator
from pathlib import Path
from typing import IO, NamedTuple

import numpy as np
from numpy.typing import NDArray

#: one spilled point (little-endian, 40 B)
ROW = np.dtype([("t_s", "<f8"), ("x_m", "<f8"), ("y_m", "<f8"), ("force_n", "<f8"), ("seq", "<i8")])
CSV_HEADER = ("t_s", "x_m", "y_m", "force_n", "seq")


class InkPoint(NamedTuple):
    t_s: float
    x_m: float
    y_m: float
    force_n: float
    seq: int = -1


class InkStore:
    """Append-only ink record, memory bounded (module docstring).

    ``buffer_points``: points kept in memory before they are spilled (4096: 160 kB, about 4 s
    of contact at 1 kHz). ``max_points``: points recorded at all (the spill file's bound,
    400 MB at the default); the excess is counted in :attr:`dropped`."""

    def __init__(self, buffer_points: int = 4096, max_points: int = 10_000_000) -> None:
        if buffer_points < 1:
            raise ValueError(f"buffer_points must be >= 1, got {buffer_points}")
        if max_points < 0:
            raise ValueError(f"max_points must be >= 0, got {max_points}")
        self.buffer_points = buffer_points
        self.max_points = max_points
        self.dropped = 0
        self._t = array("d")
        self._x = array("d")
        self._y = array("d")
        self._f = array("d")
        self._q = array("q")
        self._spill: IO[bytes] | None = None
        self._spilled = 0  # points in the spill file

    # -- the loop's side --

    def add(self, t_s: float, x_m: float, y_m: float, force_n: float, seq: int = -1) -> None:
        """Record one point (a few appends; a spill every ``buffer_points`` points)."""
        if self._spilled + len(self._t) >= self.max_points:
            self.dropped += 1
            return
        self._t.append(t_s)
        self._x.append(x_m)
        self._y.append(y_m)
        self._f.append(force_n)
        self._q.append(seq)
        if len(self._t) >= self.buffer_points:
            self.flush()

    append = add  # the operator core's name for it

    def flush(self) -> None:
        """Move the points held in memory to the spill file."""
        n = len(self._t)
        if n == 0:
            return
        if self._spill is None:
            # lives as long as the record: closed by close() or when the record is collected
            self._spill = tempfile.TemporaryFile(prefix="teleop-ink-")  # noqa: SIM115
            self._close_spill = weakref.finalize(self, self._spill.close)
        self._spill.write(self._buffered().tobytes())
        self._spilled += n
        for col in (self._t, self._x, self._y, self._f, self._q):
            del col[:]

    def close(self) -> None:
        """Drop the spill file (the record is empty afterwards)."""
        if self._spill is not None:
            self._close_spill()
            self._spill = None
        self._spilled = 0
        for col in (self._t, self._x, self._y, self._f, self._q):
            del col[:]

    def __len__(self) -> int:
        return self._spilled + len(self._t)

    @property
    def in_memory_points(self) -> int:
        """Points not yet spilled (at most ``buffer_points``)."""
        return len(self._t)

    # -- the read side --

    def _buffered(self) -> NDArray[np.void]:
        rows = np.empty(len(self._t), dtype=ROW)
        rows["t_s"] = np.frombuffer(self._t, dtype=np.float64)
        rows["x_m"] = np.frombuffer(self._x, dtype=np.float64)
        rows["y_m"] = np.frombuffer(self._y, dtype=np.float64)
        rows["force_n"] = np.frombuffer(self._f, dtype=np.float64)
        rows["seq"] = np.frombuffer(self._q, dtype=np.int64)
        return rows

    def chunks(self, max_points: int = 65_536) -> Iterator[NDArray[np.void]]:
        """Every point, oldest first, in structured arrays (dtype :data:`ROW`) of at most
        ``max_points`` (the spill file read a chunk at a time)."""
        if self._spill is not None and self._spilled:
            self._spill.flush()
            fd = self._spill.fileno()
            for start in range(0, self._spilled, max_points):
                n = min(max_points, self._spilled - start)
                data = os.pread(fd, n * ROW.itemsize, start * ROW.itemsize)
                yield np.frombuffer(data, dtype=ROW)
        if len(self._t):
            yield self._buffered()

    def rows(self) -> NDArray[np.void]:
        """Every point, oldest first, as one structured array (dtype :data:`ROW`)."""
        parts = list(self.chunks(max(1, self._spilled)))
        if not parts:
            return np.empty(0, dtype=ROW)
        return parts[0].copy() if len(parts) == 1 else np.concatenate(parts)

    @property
    def t_s(self) -> NDArray[np.float64]:
        return np.ascontiguousarray(self.rows()["t_s"])

    @property
    def x_m(self) -> NDArray[np.float64]:
        return np.ascontiguousarray(self.rows()["x_m"])

    @property
    def y_m(self) -> NDArray[np.float64]:
        return np.ascontiguousarray(self.rows()["y_m"])

    @property
    def force_n(self) -> NDArray[np.float64]:
        return np.ascontiguousarray(self.rows()["force_n"])

    @property
    def seq(self) -> NDArray[np.int64]:
        return np.ascontiguousarray(self.rows()["seq"])

    def xy(self) -> NDArray[np.float64]:
        """(n, 2) board-frame points."""
        r = self.rows()
        return np.column_stack([r["x_m"], r["y_m"]]) if len(r) else np.zeros((0, 2))

    def arrays(self) -> dict[str, NDArray[np.float64] | NDArray[np.int64]]:
        """Each column as its own array (``seq`` included)."""
        r = self.rows()
        return {name: np.ascontiguousarray(r[name]) for name in CSV_HEADER}

    @property
    def points(self) -> list[InkPoint]:
        """Every point as an :class:`InkPoint` (tests and small records; allocates per point)."""
        return [InkPoint(*row) for row in self.rows().tolist()]

    def write_csv(self, path: Path | str) -> None:
        """``t_s,x_m,y_m,force_n,seq``, one row per point (at shutdown: formats every point)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(CSV_HEADER)
            for chunk in self.chunks():
                w.writerows(
                    [f"{t:.6f}", f"{x:.7f}", f"{y:.7f}", f"{f:.4f}", q]
                    for t, x, y, f, q in chunk.tolist()
                )
