"""teleop-operator's command line: --help documents every option; bad config fails at start."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from operator_daemon.cli import app

OPTIONS = (
    "--config",
    "--mode",
    "--connect",
    "--listen",
    "--zenoh-config",
    "--session",
    "--duration-s",
    "--device",
    "--pattern",
    "--csv-path",
    "--replay-path",
    "--updater",
    "--virtual-ink-csv",
    "--stats-json",
    "--record-device-csv",
)


def test_help_documents_every_option() -> None:
    res = CliRunner().invoke(app, ["run", "--help"], env={"COLUMNS": "200", "TERM": "dumb"})
    assert res.exit_code == 0
    for opt in OPTIONS:
        assert opt in res.output, opt
    # every option line carries help text
    for line in res.output.splitlines():
        if line.strip().startswith("│ --") and "--help" not in line:
            parts = line.strip("│ ").split(None, 2)
            assert len(parts) == 3 and len(parts[2]) > 10, line


def test_bad_config_fails_at_start_naming_the_field(tmp_path: Path) -> None:
    cfg = tmp_path / "op.toml"
    cfg.write_text("[rendering]\nstiffness_n_m = -3.0\n")
    res = CliRunner().invoke(app, ["run", "--config", str(cfg)])
    assert res.exit_code == 1
    assert "ConfigError: rendering.stiffness_n_m = -3.0" in res.output
    res = CliRunner().invoke(app, ["run", "--device", "teleport"])
    assert res.exit_code == 1 and "device.kind" in res.output


@pytest.mark.integration
def test_subprocess_bad_config(tmp_path: Path) -> None:
    cfg = tmp_path / "op.toml"
    cfg.write_text('[updater]\nstrategy = "teleport"\n')
    out = subprocess.run(
        [sys.executable, "-m", "operator_daemon.cli", "run", "--config", str(cfg)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 1
    assert "ConfigError: updater.strategy = 'teleport'" in out.stderr
