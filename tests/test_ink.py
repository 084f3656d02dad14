"""Ink recorder: arrays and CSV."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from remote_daemon.ink import InkRecorder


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
