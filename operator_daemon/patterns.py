"""Drawing patterns: pure functions of time, in the board's drawing-surface frame.

A *path* maps time since start (s) to a :class:`PathPoint` ``(x_m, y_m, z_m, pen_down)``.
For patterns the frame is the board's **surface frame**: x/y in the board plane, z along the
outward normal with z = 0 on the drawing surface, so a pressed pen is at ``z = −press_depth_m``
and a lifted pen at ``z = +lift_height_m``. The scripted device maps it into the world through
the twin board's pose (architecture: device target = twin board pose ∘ pattern point).

The built-in pattern is the square with its inscribed circle (:func:`square_circle_strokes`).
A :class:`Pattern` turns strokes (pen-down polylines) into a timeline of straight 3-D segments:
hover at the first stroke's start, then per stroke descend → draw at ``drawing_speed_m_s`` →
ascend, with pen-up travel moves at ``lift_height_m`` between strokes. The bench scores ink
against the same strokes (:meth:`Pattern.distance_m`, :attr:`Pattern.strokes`).

:class:`CsvPath` is any recorded or hand-written path ``t_s,x_m,y_m,z_m[,engage]``, linearly
interpolated (frame chosen by the caller: world, or a board frame through a frame provider).
"""

from __future__ import annotations

import bisect
import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Literal, Protocol

from pydantic import Field

from shared.config import Frozen
from shared.errors import ConfigError
from shared.files import check_position_m, read_text

Point2 = tuple[float, float]
Stroke = tuple[Point2, ...]


@dataclass(frozen=True, slots=True)
class PathPoint:
    """Where the pen (device point) should be: coordinates in the path's frame, and whether the
    pen is meant to be down (drawing) at this instant."""

    x_m: float
    y_m: float
    z_m: float
    pen_down: bool


class Path(Protocol):
    """A path the scripted device follows: a pure function of time since its start."""

    @property
    def duration_s(self) -> float:
        """Time after which the path holds its last point."""

    def sample(self, t_s: float) -> PathPoint:
        """The point at ``t_s`` seconds after the start (clamped to [0, duration_s])."""


class PatternConfig(Frozen):
    """A built-in pattern drawn on the board surface."""

    name: Literal["square-circle"] = "square-circle"
    side_m: float = Field(default=0.10, gt=0.0, le=1.0)
    center_m: tuple[float, float] = (0.0, 0.0)
    drawing_speed_m_s: float = Field(default=0.05, gt=0.0, le=2.0)
    travel_speed_m_s: float = Field(default=0.10, gt=0.0, le=2.0)
    vertical_speed_m_s: float = Field(default=0.02, gt=0.0, le=2.0)
    lift_height_m: float = Field(default=0.01, ge=0.0, le=0.2)
    press_depth_m: float = Field(default=0.002, ge=0.0, le=0.05)
    start_delay_s: float = Field(default=0.5, ge=0.0)
    end_hold_s: float = Field(default=0.5, ge=0.0)
    circle_segments: int = Field(default=256, ge=8, le=100_000)


def square_circle_strokes(
    side_m: float = 0.10, center_m: Point2 = (0.0, 0.0), circle_segments: int = 256
) -> tuple[Stroke, ...]:
    """The square of side ``side_m`` centred on ``center_m`` (one closed stroke from its
    lower-left corner, counter-clockwise) and its inscribed circle (radius side/2, one closed
    stroke from its rightmost point, counter-clockwise, as a ``circle_segments``-gon)."""
    cx, cy = center_m
    h = 0.5 * side_m
    square: Stroke = (
        (cx - h, cy - h),
        (cx + h, cy - h),
        (cx + h, cy + h),
        (cx - h, cy + h),
        (cx - h, cy - h),
    )
    circle: Stroke = tuple(
        (
            cx + h * math.cos(2.0 * math.pi * i / circle_segments),
            cy + h * math.sin(2.0 * math.pi * i / circle_segments),
        )
        for i in range(circle_segments + 1)
    )
    return (square, circle)


def stroke_length_m(stroke: Stroke) -> float:
    return sum(math.dist(a, b) for a, b in zip(stroke, stroke[1:], strict=False))


def distance_to_segment_m(p: Point2, a: Point2, b: Point2) -> float:
    ax, ay = a
    dx, dy = b[0] - ax, b[1] - ay
    den = dx * dx + dy * dy
    t = 0.0 if den == 0.0 else max(0.0, min(1.0, ((p[0] - ax) * dx + (p[1] - ay) * dy) / den))
    return math.hypot(p[0] - (ax + t * dx), p[1] - (ay + t * dy))


def distance_to_strokes_m(strokes: tuple[Stroke, ...], p: Point2) -> float:
    """Shortest distance (m) from ``p`` to any stroke (pen-up moves excluded)."""
    best = math.inf
    for stroke in strokes:
        for a, b in zip(stroke, stroke[1:], strict=False):
            d = distance_to_segment_m(p, a, b)
            if d < best:
                best = d
    return best


@dataclass(frozen=True, slots=True)
class _Segment:
    t0_s: float
    duration_s: float
    start: tuple[float, float, float]
    end: tuple[float, float, float]
    pen_down: bool


class _Timeline:
    """Piecewise-linear 3-D motion: a sorted list of segments, looked up by bisection."""

    def __init__(self, segments: list[_Segment]) -> None:
        if not segments:
            raise ConfigError("a path needs at least one segment")
        self._segments = segments
        self._starts = [s.t0_s for s in segments]
        last = segments[-1]
        self.duration_s = last.t0_s + last.duration_s

    def sample(self, t_s: float) -> PathPoint:
        i = bisect.bisect_right(self._starts, t_s) - 1
        if i < 0:
            i = 0
        seg = self._segments[i]
        u = 1.0 if seg.duration_s <= 0.0 else (t_s - seg.t0_s) / seg.duration_s
        u = 0.0 if u < 0.0 else (1.0 if u > 1.0 else u)
        a, b = seg.start, seg.end
        return PathPoint(
            a[0] + u * (b[0] - a[0]),
            a[1] + u * (b[1] - a[1]),
            a[2] + u * (b[2] - a[2]),
            seg.pen_down,
        )


class Pattern:
    """Strokes drawn at a constant speed with pen-up moves between them (see module doc)."""

    def __init__(self, strokes: tuple[Stroke, ...], config: PatternConfig) -> None:
        if not strokes or any(len(s) < 2 for s in strokes):
            raise ConfigError("pattern strokes must each have at least two points")
        self.strokes = strokes
        self.config = config
        c = config
        down, up = -c.press_depth_m, c.lift_height_m
        segs: list[_Segment] = []
        t = 0.0

        def add(
            start: tuple[float, float, float],
            end: tuple[float, float, float],
            speed: float,
            pen: bool,
        ) -> None:
            nonlocal t
            duration = math.dist(start, end) / speed
            segs.append(_Segment(t, duration, start, end, pen))
            t += duration

        x0, y0 = strokes[0][0]
        segs.append(_Segment(0.0, c.start_delay_s, (x0, y0, up), (x0, y0, up), False))
        t = c.start_delay_s
        for k, stroke in enumerate(strokes):
            sx, sy = stroke[0]
            if k > 0:
                px, py = strokes[k - 1][-1]
                add((px, py, up), (sx, sy, up), c.travel_speed_m_s, False)
            add((sx, sy, up), (sx, sy, down), c.vertical_speed_m_s, False)
            for (ax, ay), (bx, by) in zip(stroke, stroke[1:], strict=False):
                add((ax, ay, down), (bx, by, down), c.drawing_speed_m_s, True)
            ex, ey = stroke[-1]
            add((ex, ey, down), (ex, ey, up), c.vertical_speed_m_s, False)
        ex, ey = strokes[-1][-1]
        segs.append(_Segment(t, c.end_hold_s, (ex, ey, up), (ex, ey, up), False))
        self._timeline = _Timeline(segs)
        self.drawn_length_m = sum(stroke_length_m(s) for s in strokes)

    @classmethod
    def from_config(cls, config: PatternConfig) -> Pattern:
        strokes = square_circle_strokes(config.side_m, config.center_m, config.circle_segments)
        return cls(strokes, config)

    @property
    def duration_s(self) -> float:
        return self._timeline.duration_s

    def sample(self, t_s: float) -> PathPoint:
        return self._timeline.sample(t_s)

    def distance_m(self, x_m: float, y_m: float) -> float:
        """Distance from a board-plane point to the nominal pattern (for scoring)."""
        return distance_to_strokes_m(self.strokes, (x_m, y_m))


class CsvPath:
    """A path from a CSV file with a header ``t_s,x_m,y_m,z_m[,engage]`` (times strictly
    increasing; ``engage`` 0/1, default 1), interpolated linearly; the pen flag is held."""

    def __init__(self, rows: list[tuple[float, float, float, float, bool]]) -> None:
        if len(rows) < 1:
            raise ConfigError("a CSV path needs at least one row")
        for (t_prev, *_), (t_next, *_) in zip(rows, rows[1:], strict=False):
            if not t_next > t_prev:
                raise ConfigError(
                    f"CSV path times must increase strictly, got {t_prev} then {t_next}"
                )
        self.rows = rows
        self._times = [r[0] for r in rows]

    @classmethod
    def load(cls, path: FsPath) -> CsvPath:
        """Read ``path``; a missing, unreadable or non-UTF-8 file, a bad row or a position
        outside ±10 m (:func:`shared.files.check_position_m`) is a ConfigError naming file,
        line and column."""
        text = read_text(path, "CSV path", ConfigError)
        reader = csv.DictReader(io.StringIO(text, newline=""))
        try:
            fields = reader.fieldnames or []
            missing = {"t_s", "x_m", "y_m", "z_m"} - set(fields)
            if missing:
                raise ConfigError(
                    f"CSV path {str(path)!r}: header {fields!r} lacks {sorted(missing)}"
                )
            rows = []
            for line, rec in enumerate(reader, start=2):
                where = f"CSV path {str(path)!r} line {line}"
                vals = []
                for k in ("t_s", "x_m", "y_m", "z_m"):
                    try:
                        vals.append(float(rec[k]))
                    except (TypeError, ValueError):
                        raise ConfigError(
                            f"{where} column {k}: {rec[k]!r} is not a number"
                        ) from None
                if not math.isfinite(vals[0]):
                    raise ConfigError(f"{where} column t_s: non-finite value {vals[0]!r}")
                for k, v in zip(("x_m", "y_m", "z_m"), vals[1:], strict=True):
                    check_position_m(v, k, where, ConfigError)
                engage = rec.get("engage")
                try:
                    pen = True if engage in (None, "") else bool(int(float(engage)))
                except (TypeError, ValueError, OverflowError):
                    raise ConfigError(f"{where} column engage: {engage!r} is not 0 or 1") from None
                rows.append((vals[0], vals[1], vals[2], vals[3], pen))
        except csv.Error as err:
            raise ConfigError(f"CSV path {str(path)!r}: {err}") from None
        return cls(rows)

    @property
    def duration_s(self) -> float:
        return self._times[-1] - self._times[0]

    def sample(self, t_s: float) -> PathPoint:
        t = self._times[0] + t_s
        i = bisect.bisect_right(self._times, t) - 1
        rows = self.rows
        if i < 0:
            r = rows[0]
            return PathPoint(r[1], r[2], r[3], r[4])
        if i >= len(rows) - 1:
            r = rows[-1]
            return PathPoint(r[1], r[2], r[3], r[4])
        a, b = rows[i], rows[i + 1]
        u = (t - a[0]) / (b[0] - a[0])
        return PathPoint(
            a[1] + u * (b[1] - a[1]), a[2] + u * (b[2] - a[2]), a[3] + u * (b[3] - a[3]), a[4]
        )
