"""Virtual ink: where the operator's proxy touches the twin board (spec 02 scoring), in the
twin board's own frame, with the rendered force and the operator sample published in the same
tick. The remote's real ink (:mod:`remote_daemon.ink`) carries the sample the robot executed,
so the two inks can be paired point by point."""

from __future__ import annotations

from array import array
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True, slots=True)
class InkPoint:
    t_s: float
    x_m: float
    y_m: float
    force_n: float


class VirtualInk:
    """Proxy contact points with the twin board, in the twin board's frame, with force and
    ``seq``, the operator sample published in the same tick (the remote's real ink carries
    the sample it executed, so the two inks can be paired point by point).

    Stored in ``array`` columns: appending allocates no Python objects the cyclic
    garbage collector tracks, so a long drawing does not make full collections slower."""

    def __init__(self) -> None:
        self.t_s = array("d")
        self.x_m = array("d")
        self.y_m = array("d")
        self.force_n = array("d")
        self.seq = array("q")

    def append(self, t_s: float, x_m: float, y_m: float, force_n: float, seq: int = -1) -> None:
        self.t_s.append(t_s)
        self.x_m.append(x_m)
        self.y_m.append(y_m)
        self.force_n.append(force_n)
        self.seq.append(seq)

    def __len__(self) -> int:
        return len(self.t_s)

    @property
    def points(self) -> list[InkPoint]:
        return [
            InkPoint(*row) for row in zip(self.t_s, self.x_m, self.y_m, self.force_n, strict=True)
        ]

    def arrays(self) -> dict[str, list[float] | list[int]]:
        return {
            "t_s": self.t_s.tolist(),
            "x_m": self.x_m.tolist(),
            "y_m": self.y_m.tolist(),
            "force_n": self.force_n.tolist(),
            "seq": self.seq.tolist(),
        }

    def write_csv(self, path: Any) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w") as fh:
            fh.write("t_s,x_m,y_m,force_n,seq\n")
            for t, x, y, f, q in zip(
                self.t_s, self.x_m, self.y_m, self.force_n, self.seq, strict=True
            ):
                fh.write(f"{t:.6f},{x:.6f},{y:.6f},{f:.4f},{q}\n")
