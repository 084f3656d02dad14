"""Real ink: every point where the marker tip touches the board, in the board's own frame
(spec 02 scoring), with the contact force and the time. Arrays (no per-point objects) + CSV."""

from __future__ import annotations

import csv
from array import array
from pathlib import Path

import numpy as np
from numpy.typing import NDArray


class InkRecorder:
    """Append-only ink record: ``t_s``, ``x_m``, ``y_m`` (board frame), ``force_n``, and
    ``seq``: the operator sample whose command the robot was executing (−1: none), so real
    ink can be paired with the virtual ink made from the same sample."""

    def __init__(self, max_points: int = 10_000_000) -> None:
        self._t = array("d")
        self._x = array("d")
        self._y = array("d")
        self._f = array("d")
        self._seq = array("q")
        self.max_points = max_points
        self.dropped = 0

    def add(self, t_s: float, x_m: float, y_m: float, force_n: float, seq: int = -1) -> None:
        if len(self._t) >= self.max_points:
            self.dropped += 1
            return
        self._t.append(t_s)
        self._x.append(x_m)
        self._y.append(y_m)
        self._f.append(force_n)
        self._seq.append(seq)

    def __len__(self) -> int:
        return len(self._t)

    @property
    def t_s(self) -> NDArray[np.float64]:
        return np.frombuffer(self._t, dtype=float).copy()

    @property
    def x_m(self) -> NDArray[np.float64]:
        return np.frombuffer(self._x, dtype=float).copy()

    @property
    def y_m(self) -> NDArray[np.float64]:
        return np.frombuffer(self._y, dtype=float).copy()

    @property
    def force_n(self) -> NDArray[np.float64]:
        return np.frombuffer(self._f, dtype=float).copy()

    @property
    def seq(self) -> NDArray[np.int64]:
        return np.frombuffer(self._seq, dtype=np.int64).copy()

    def xy(self) -> NDArray[np.float64]:
        """(n, 2) board-frame points."""
        return np.column_stack([self.x_m, self.y_m]) if len(self) else np.zeros((0, 2))

    def arrays(self) -> dict[str, NDArray[np.float64]]:
        return {"t_s": self.t_s, "x_m": self.x_m, "y_m": self.y_m, "force_n": self.force_n}

    def write_csv(self, path: Path) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["t_s", "x_m", "y_m", "force_n", "seq"])
            for row in zip(self._t, self._x, self._y, self._f, self._seq, strict=True):
                w.writerow(
                    [f"{row[0]:.6f}", f"{row[1]:.7f}", f"{row[2]:.7f}", f"{row[3]:.4f}", row[4]]
                )
