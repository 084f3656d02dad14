"""Ink records (shared.ink, the remote's InkRecorder): arrays, spills and CSV."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from remote_daemon.ink import InkRecorder
from shared.ink import InkPoint, InkStore


def test_arrays_and_csv(tmp_path: Path) -> None:
    ink = InkRecorder()
    for k in range(10):
        ink.add(k * 1e-3, 0.01 * k, -0.01 * k, 2.0)
    assert len(ink) == 10 and ink.xy().shape == (10, 2)
    assert np.allclose(ink.arrays()["x_m"], 0.01 * np.arange(10))
    path = tmp_path / "ink.csv"
    ink.write_csv(path)
    with path.open() as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["t_s", "x_m", "y_m", "force_n", "seq"] and len(rows) == 11
    assert float(rows[5][1]) == 0.04 and rows[5][4] == "-1"  # no command: no operator sample


def test_each_point_keeps_the_operator_sequence_number() -> None:
    ink = InkRecorder()
    ink.add(0.0, 0.0, 0.0, 1.0)  # no command yet
    ink.add(1e-3, 0.001, 0.0, 1.0, seq=41)
    assert ink.seq.tolist() == [-1, 41]


def test_memory_stays_bounded_and_nothing_is_lost_across_spills(tmp_path: Path) -> None:
    ink = InkStore(buffer_points=64)
    n = 64 * 10 + 17
    for k in range(n):
        ink.add(k * 1e-3, 1e-4 * k, -1e-4 * k, 0.5 + k % 3, seq=k)
        assert ink.in_memory_points < 64  # spilled as soon as the buffer is full
    assert len(ink) == n and ink.in_memory_points == 17
    assert ink.seq.tolist() == list(range(n))
    assert np.allclose(ink.xy()[:, 0], 1e-4 * np.arange(n))
    assert np.allclose(ink.force_n, 0.5 + np.arange(n) % 3)
    assert [len(c) for c in ink.chunks(300)] == [300, 300, 40, 17]
    path = tmp_path / "ink.csv"
    ink.write_csv(path)
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == n and int(rows[-1]["seq"]) == n - 1
    assert float(rows[100]["x_m"]) == 0.01 and float(rows[100]["t_s"]) == 0.1
    ink.close()
    assert len(ink) == 0 and ink.xy().shape == (0, 2)


def test_max_points_bounds_the_record() -> None:
    ink = InkStore(buffer_points=4, max_points=10)
    for k in range(15):
        ink.add(float(k), 0.0, 0.0, 1.0)
    assert len(ink) == 10 and ink.dropped == 5 and ink.t_s[-1] == 9.0


def test_the_operator_api_append_points_and_arrays() -> None:
    """What the operator core and bench.sim use of its virtual ink (``VirtualInk``)."""
    ink = InkStore(buffer_points=2)
    for k in range(5):
        ink.append(k * 1e-3, 0.001 * k, 0.002, 1.5, k + 7)
    pts = ink.points
    assert isinstance(pts[0], InkPoint) and pts[3].x_m == 0.003 and pts[4].seq == 11
    assert [p.force_n for p in pts[-2:]] == [1.5, 1.5]
    arr = ink.arrays()
    assert set(arr) == {"t_s", "x_m", "y_m", "force_n", "seq"} and arr["seq"].dtype == np.int64
    assert np.allclose(arr["y_m"], 0.002) and len(InkStore().arrays()["x_m"]) == 0


def test_both_daemons_inks_are_bounded_stores(tmp_path: Path) -> None:
    from operator_daemon.ink import VirtualInk

    for ink in (VirtualInk(), InkRecorder()):
        assert isinstance(ink, InkStore)
        for k in range(5000):  # past one spill
            ink.add(k * 1e-3, 0.0, 0.0, 1.0, k)
        assert ink.in_memory_points < ink.buffer_points and len(ink) == 5000
        ink.write_csv(tmp_path / "ink.csv")
        assert (tmp_path / "ink.csv").read_text().count("\n") == 5001
        ink.close()
