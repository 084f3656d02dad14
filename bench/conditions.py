"""A drawing condition and what every drawing benchmark (simulated, live, the demo) derives
from it: the board's motion, the emulator profile, the nominal pattern, and the row a run
becomes. One module below :mod:`bench.drawing`, :mod:`bench.sim` and :mod:`bench.live`, so
they need not import each other."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np


@dataclass(frozen=True, slots=True)
class BoardMotion:
    """How the real board moves (overrides of the scene's motion law)."""

    amplitude_m: float = 0.05
    speed_m_s: float = 0.05  # peak (triangle, sine) or RMS (random-walk) lead-screw speed
    profile: str = "triangle"  # triangle | sine | random-walk (remote_daemon.board_walk)
    tilt_deg: float = 5.0
    tilt_period_s: float = 10.0
    motion_file: str | None = None


@dataclass(frozen=True, slots=True)
class Condition:
    """One cell of the sweep."""

    network_delay_ms: float = 0.0
    measurement_delay_ms: float = 0.0
    algorithm: bool = True
    loss_pct: float = 0.0
    loss_model: str = "bernoulli"
    profile: str = "ideal"
    both_directions: bool = True
    seed: int = 1
    pattern: str = "square-circle"
    path_csv: str | None = None
    board: BoardMotion = BoardMotion()
    side_m: float = 0.10
    drawing_speed_m_s: float = 0.05
    duration_s: float | None = None
    prediction: str = "none"  # the twin's forward prediction (operator updater.prediction)
    observer_position_noise_m: float = 0.0
    observer_orientation_noise_deg: float = 0.0

    def label(self) -> str:
        alg = "on" if self.algorithm else "off"
        loss = f"_loss{self.loss_pct:g}{self.loss_model[0]}" if self.loss_pct else ""
        pred = f"_pred-{self.prediction}" if self.prediction != "none" else ""
        noise = (
            "_noise"
            if self.observer_position_noise_m or self.observer_orientation_noise_deg
            else ""
        )
        return (
            f"d{self.network_delay_ms:g}_m{self.measurement_delay_ms:g}_alg{alg}{pred}{loss}"
            f"{noise}_{self.profile}"
        )

    @property
    def baseline(self) -> str:
        """Which row of the three per condition: the algorithm, or a no-algorithm baseline."""
        if self.algorithm:
            return "algorithm"
        return "no prediction" if self.prediction == "none" else f"{self.prediction} prediction"


# a motion-capture-like observer (spec 07, issue 13): σ = 0.3 mm per axis, 0.1° per axis
NOISE_POSITION_M = 0.0003
NOISE_ORIENTATION_DEG = 0.1
PREDICTIONS = ("none", "constant-velocity", "motion-law")


def link_profile(cond: Condition) -> Any:
    from netem.profiles import get, profile_with

    base = get(cond.profile)
    prof = profile_with(
        base,
        delay_ms=cond.network_delay_ms or None,
        loss_pct=cond.loss_pct if cond.loss_pct else None,
        loss_model=cond.loss_model,  # type: ignore[arg-type]
    )
    if not cond.both_directions and cond.network_delay_ms:
        # the published set-up delayed only operator → remote
        prof = prof.model_copy(update={"b_to_a": base.b_to_a})
    return prof


def pattern_polyline(cond: Condition) -> np.ndarray:
    """The nominal pen-down pattern in the board frame (pen lifts as NaN breaks)."""
    from operator_daemon.patterns import CsvPath, square_circle_strokes

    if cond.path_csv is not None:
        path = CsvPath.load(Path(cond.path_csv))
        pts = []
        for i in range(int(path.duration_s * 1000) + 1):
            s = path.sample(i / 1000)
            pts.append((s.x_m, s.y_m) if s.pen_down else (np.nan, np.nan))
        return np.asarray(pts, dtype=float)
    strokes = square_circle_strokes(cond.side_m)
    rows: list[tuple[float, float]] = []
    for stroke in strokes:
        rows.extend(stroke)
        rows.append((np.nan, np.nan))
    return np.asarray(rows, dtype=float)


def drawing_row(cond: Condition, mode: str, score: dict[str, float]) -> dict[str, Any]:
    return {
        "mode": mode,
        "pattern": cond.pattern if cond.path_csv is None else cond.path_csv,
        "network_delay_ms": cond.network_delay_ms,
        "measurement_delay_ms": cond.measurement_delay_ms,
        "algorithm": cond.algorithm,
        "loss_pct": cond.loss_pct,
        "loss_model": cond.loss_model,
        "profile": cond.profile,
        "both_directions": cond.both_directions,
        "board_speed_m_s": cond.board.speed_m_s,
        "board_profile": cond.board.profile if cond.board.motion_file is None else "file",
        "prediction": cond.prediction,
        "baseline": cond.baseline,
        "observer_noise_mm": cond.observer_position_noise_m * 1e3,
        "observer_noise_deg": cond.observer_orientation_noise_deg,
        "seed": cond.seed,
        **{k: round(v, 4) if np.isfinite(v) else None for k, v in score.items()},
    }
