"""Live-session options without starting processes: a CSV reference path is drawn in the
twin board's frame (as ``bench.sim`` does), for as long as the path lasts."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from bench.drawing import Condition
from bench.live import LiveSession, csv_duration_s, options_for
from operator_daemon.config import OperatorConfig
from tests.csv_paths import write_square_csv


def test_a_csv_path_is_drawn_in_the_twin_board_frame(tmp_path: Path) -> None:
    csv = write_square_csv(tmp_path / "square.csv")
    opts = options_for(Condition(path_csv=str(csv)))
    assert opts.csv_path == str(csv) and opts.operator_args == ()
    assert opts.duration_s == pytest.approx(csv_duration_s(csv)) == pytest.approx(5.4 + 3.0)
    session = LiveSession(opts, tmp_path / "run")  # nothing started: argv and configs only
    argv = session.operator_argv()
    assert "--device" not in argv
    cfg_file = Path(argv[argv.index("--config") + 1])
    device = tomllib.loads(cfg_file.read_text())["device"]
    assert device["kind"] == "csv" and device["csv_frame"] == "board"
    assert Path(device["csv_path"]) == csv.resolve()
    OperatorConfig.model_validate(tomllib.loads(cfg_file.read_text()))  # the daemon accepts it


def test_the_scripted_pattern_keeps_its_device(tmp_path: Path) -> None:
    opts = options_for(Condition(side_m=0.05, drawing_speed_m_s=0.08))
    argv = LiveSession(opts, tmp_path).operator_argv()
    device = tomllib.loads(Path(argv[argv.index("--config") + 1]).read_text())["device"]
    assert "kind" not in device and device["pattern"]["side_m"] == 0.05
