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
    "--prediction",
    "--mode-control",
    "--axis-lock",
    "--env-force",
    "--viz",
    "--viz-address",
    "--viz-rrd",
    "--viz-web-port",
    "--sched-fifo-priority",
    "--sched-fifo-scope",
    "--cpu-affinity",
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


def test_new_options_reach_the_config(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    import operator_daemon.cli as cli

    seen = {}

    async def fake_run(cfg):
        seen["cfg"] = cfg

    monkeypatch.setattr(cli.daemon, "run", fake_run)
    rrd = tmp_path / "op.rrd"
    res = CliRunner().invoke(
        app,
        [
            "run",
            "--mode-control",
            "proportional",
            "--axis-lock",
            "tool_z",
            "--viz",
            "save",
            "--viz-rrd",
            str(rrd),
            "--viz-web-port",
            "9191",
            "--prediction",
            "motion-law",
            "--no-env-force",
            "--cpu-affinity",
            "0,1",
            "--sched-fifo-priority",
            "20",
        ],
    )
    assert res.exit_code == 0, res.output
    cfg = seen["cfg"]
    assert cfg.modes.mode == "proportional" and cfg.modes.lock == "tool_z"
    assert cfg.viz.mode == "save" and cfg.viz.rrd_path == rrd and cfg.viz.web_port == 9191
    assert cfg.updater.prediction == "motion-law" and cfg.env_force.enabled is False
    assert cfg.realtime.cpu_affinity == (0, 1) and cfg.realtime.sched_fifo_priority == 20
    res = CliRunner().invoke(app, ["run", "--mode-control", "teleport"])
    assert res.exit_code == 1 and "modes.mode" in res.output
    res = CliRunner().invoke(app, ["run", "--viz", "connect"])
    assert res.exit_code == 1 and "viz" in res.output and "address" in res.output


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
