"""The drawing patterns: pure functions of time in the board's surface frame."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from operator_daemon.patterns import (
    CsvPath,
    Pattern,
    PatternConfig,
    distance_to_strokes_m,
    square_circle_strokes,
    stroke_length_m,
)
from shared.errors import ConfigError


def test_square_and_inscribed_circle_geometry() -> None:
    square, circle = square_circle_strokes(0.10, (0.01, -0.02), 512)
    assert square[0] == square[-1] and circle[0] == pytest.approx(circle[-1])
    assert stroke_length_m(square) == pytest.approx(0.40)
    assert stroke_length_m(circle) == pytest.approx(math.pi * 0.10, rel=1e-4)
    for x, y in circle:  # the circle touches the square's sides: radius = side / 2
        assert math.hypot(x - 0.01, y + 0.02) == pytest.approx(0.05)


def test_pattern_draws_at_the_drawing_speed_pressed_and_lifts_between_strokes() -> None:
    cfg = PatternConfig(drawing_speed_m_s=0.05, press_depth_m=0.002, lift_height_m=0.01)
    pat = Pattern.from_config(cfg)
    dt = 0.001
    ts = [i * dt for i in range(int(pat.duration_s / dt) + 1)]
    pts = [pat.sample(t) for t in ts]
    down = [(a, b) for a, b in zip(pts, pts[1:], strict=False) if a.pen_down and b.pen_down]
    speeds = [math.dist((a.x_m, a.y_m), (b.x_m, b.y_m)) / dt for a, b in down]
    assert max(speeds) == pytest.approx(0.05, rel=0.02)
    assert all(p.z_m == pytest.approx(-0.002) for p in pts if p.pen_down)
    # every pen-down point lies on the nominal strokes
    assert max(pat.distance_m(p.x_m, p.y_m) for p in pts if p.pen_down) < 1e-6
    # pen-up travel between the square and the circle happens at the lift height
    travel = [
        p
        for p in pts
        if not p.pen_down and p.z_m == pytest.approx(0.01) and pat.distance_m(p.x_m, p.y_m) > 0.005
    ]
    assert travel, "no pen-up travel move between the strokes"
    drawn = sum(math.dist((a.x_m, a.y_m), (b.x_m, b.y_m)) for a, b in down)
    assert drawn == pytest.approx(pat.drawn_length_m, rel=0.01)
    assert pat.sample(-1.0) == pat.sample(0.0)
    assert pat.sample(pat.duration_s + 5) == pat.sample(pat.duration_s)


def test_distance_to_strokes() -> None:
    strokes = square_circle_strokes(0.10)
    assert distance_to_strokes_m(strokes, (0.05, 0.0)) == pytest.approx(0.0, abs=1e-9)
    assert distance_to_strokes_m(strokes, (0.0, 0.0)) == pytest.approx(0.05, rel=1e-4)  # 256-gon


def test_csv_path_interpolates_and_validates(tmp_path: Path) -> None:
    f = tmp_path / "p.csv"
    f.write_text("t_s,x_m,y_m,z_m,engage\n1.0,0,0,0,1\n2.0,1,0,0,0\n")
    path = CsvPath.load(f)
    assert path.duration_s == 1.0
    mid = path.sample(0.5)
    assert (mid.x_m, mid.pen_down) == (0.5, True)
    assert path.sample(9.0).pen_down is False
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,x_m,y_m\n0,0,0\n")
    with pytest.raises(ConfigError, match="lacks"):
        CsvPath.load(bad)
    bad.write_text("t_s,x_m,y_m,z_m\n0,0,0,0\n0,1,1,oops\n")
    with pytest.raises(ConfigError, match="line 3"):
        CsvPath.load(bad)
    bad.write_text("t_s,x_m,y_m,z_m\n1,0,0,0\n1,1,1,1\n")
    with pytest.raises(ConfigError, match="increase"):
        CsvPath.load(bad)
    with pytest.raises(ConfigError, match="does-not-exist"):
        CsvPath.load(tmp_path / "does-not-exist.csv")
