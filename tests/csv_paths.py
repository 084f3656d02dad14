"""Reference paths for the CSV device (``t_s,x_m,y_m,z_m,engage``, board frame)."""

from __future__ import annotations

from pathlib import Path


def write_square_csv(path: Path, side_m: float = 0.04, speed_m_s: float = 0.05) -> Path:
    """A square of ``side_m`` centred on the board origin, in the board frame (z along the
    board's outward normal: +10 mm hovering, -2 mm pressed), drawn at ``speed_m_s``. The
    engage flag (the hand on the device: disengaged, the robot holds) is 1 throughout, so
    the robot follows the hovering approach as well as the strokes."""
    h, up, down = side_m / 2, 0.01, -0.002
    t_side = side_m / speed_m_s
    rows = [(0.0, -h, -h, up, 1), (0.5, -h, -h, up, 1), (1.1, -h, -h, down, 1)]
    t = 1.1
    for x, y in ((h, -h), (h, h), (-h, h), (-h, -h)):
        t += t_side
        rows.append((t, x, y, down, 1))
    rows += [(t + 0.6, -h, -h, up, 1), (t + 1.1, -h, -h, up, 1)]
    path.write_text(
        "t_s,x_m,y_m,z_m,engage\n"
        + "".join(f"{a:g},{b:g},{c:g},{d:g},{e}\n" for a, b, c, d, e in rows)
    )
    return path
