"""``teleop-netem``: commands through CliRunner, error lines and shutdown as subprocesses."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from netem.cli import app
from shared.errors import ConfigError, ProfileError

runner = CliRunner()
DEADLINE_S = 20.0


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", "from netem.cli import main; main()", *args],
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_profiles_list_and_show() -> None:
    res = runner.invoke(app, ["profiles", "list"])
    assert res.exit_code == 0
    assert "5g-single" in res.output and "intercontinental" in res.output
    res = runner.invoke(app, ["profiles", "show", "5g-dual"])
    assert res.exit_code == 0
    data = json.loads(res.output)
    assert data["name"] == "5g-dual" and data["version"] == 2
    # in order, its base lowered by the calibrated wait behind slower packets
    assert data["a_to_b"]["keep_order"] is True
    assert data["a_to_b"]["base_delay_ms"] == pytest.approx(10.3365 - 0.6164, abs=1e-3)
    res = runner.invoke(app, ["profiles", "show", "5g-dual-reorder"])
    assert res.exit_code == 0
    data = json.loads(res.output)
    assert data["a_to_b"]["keep_order"] is False
    assert data["a_to_b"]["base_delay_ms"] == pytest.approx(10.3365, abs=1e-3)


def test_tc_prints_netem_with_ingress_via_ifb() -> None:
    res = runner.invoke(app, ["tc", "--profile", "5g-idle", "--dev", "eth0", "--seed", "7"])
    assert res.exit_code == 0
    lines = res.output.splitlines()
    assert any(line.startswith("tc qdisc add dev eth0 root netem delay") for line in lines)
    assert any("mirred egress redirect dev ifb0" in line for line in lines)
    assert any(line.startswith("tc qdisc add dev ifb0 root netem") for line in lines)
    assert any("PDU session" in line and line.startswith("#") for line in lines)
    assert all(
        "seed 7" in line for line in lines if line.startswith("tc qdisc add") and " netem " in line
    )


def test_tc_gilbert_elliott_and_rate() -> None:
    res = runner.invoke(app, ["tc", "-p", "bursty", "--dev", "veth0", "--direction", "egress"])
    assert res.exit_code == 0
    assert "loss gemodel 2.77778% 25% 100% 0%" in res.output
    assert "rate 1000000000bit limit 1000" in res.output
    assert "ifb0" not in res.output.replace("(via ifb0)", "")


def test_unknown_profile_raises_profile_error() -> None:
    res = runner.invoke(app, ["profiles", "show", "nope"])
    assert res.exit_code != 0
    assert isinstance(res.exception, ProfileError)


def test_proxy_needs_a_forward() -> None:
    res = runner.invoke(app, ["proxy", "--profile", "ideal"])
    assert isinstance(res.exception, ConfigError)


@pytest.mark.integration
@pytest.mark.parametrize(
    ("files", "args", "expect"),
    [
        ({}, ["profiles", "show", "nope"], "ProfileError: unknown profile 'nope'"),
        (
            {"bad.toml": "name = 'x'\n[a_to_b]\nbase_delay_ms = 'slow'\n"},
            ["profiles", "show", "{d}/bad.toml"],
            "ProfileError: {d}/bad.toml: a_to_b.base_delay_ms = 'slow'",
        ),
        (
            {"t.up": "1\n2\nthree\n", "p.toml": "[a_to_b.mahimahi]\npath = 't.up'\n"},
            ["tc", "-p", "{d}/p.toml", "--dev", "eth0"],
            "ProfileError: mahimahi trace '{d}/t.up' line 3",
        ),
        ({}, ["proxy", "--udp", "nonsense"], "ConfigError: a forward must look like"),
        (
            {},
            ["proxy", "--udp", "127.0.0.1:0=127.0.0.1:9", "--tcp-loss", "drop"],
            "ConfigError: --tcp-loss must be 'retransmit' or 'none', got 'drop'",
        ),
        (
            {},
            ["proxy", "--udp", "127.0.0.1:0=127.0.0.1:9", "--warmup-s", "-1"],
            "ConfigError: --warmup-s must be ≥ 0, got -1.0",
        ),
    ],
)
def test_bad_input_gives_one_line_error(
    tmp_path: Path, files: dict[str, str], args: list[str], expect: str
) -> None:
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    res = _cli(*[a.format(d=tmp_path) for a in args])
    assert res.returncode == 1
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith(expect.format(d=tmp_path)), lines[0]


@pytest.mark.integration
def test_port_in_use_gives_one_line_error() -> None:
    taken = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    taken.bind(("127.0.0.1", 0))
    taken.listen()
    port = taken.getsockname()[1]
    try:
        res = _cli("proxy", "--quiet", "--tcp", f"127.0.0.1:{port}=127.0.0.1:9")
    finally:
        taken.close()
    assert res.returncode == 1
    assert res.stderr.strip() == (
        f"TransportError: cannot listen on tcp 127.0.0.1:{port}: address already in use"
    ) or res.stderr.strip().startswith(f"TransportError: cannot listen on tcp 127.0.0.1:{port}")
    assert len(res.stderr.strip().splitlines()) == 1


@pytest.mark.integration
def test_sigterm_shuts_down_cleanly_and_writes_stats(tmp_path: Path) -> None:
    ready = tmp_path / "ready.json"
    stats = tmp_path / "stats.json"
    err_file = (tmp_path / "stderr.txt").open("w")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "from netem.cli import main; main()",
            "proxy",
            "-p",
            "5g-single",
            "--quiet",
            "--udp",
            "127.0.0.1:0=127.0.0.1:9",
            "--ready-file",
            str(ready),
            "--stats-json",
            str(stats),
            "--seed",
            "3",
            "--warmup-s",
            "0.5",
            "--tcp-loss",
            "none",
        ],
        stdout=subprocess.DEVNULL,
        stderr=err_file,
    )
    try:
        deadline = time.monotonic() + DEADLINE_S
        while not ready.exists():
            assert proc.poll() is None, (tmp_path / "stderr.txt").read_text()
            assert time.monotonic() < deadline, "proxy never became ready"
            time.sleep(0.05)
        listen = json.loads(ready.read_text())["udp"][0]["listen"]
        host, port = listen.rsplit(":", 1)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as c:
            for _ in range(5):
                c.sendto(b"x", (host, int(port)))
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(DEADLINE_S) == 0
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
        err_file.close()
    snap = json.loads(stats.read_text())
    assert snap["profile"] == "5g-single" and snap["seed"] == 3
    assert snap["forwarders"][0]["a_to_b"]["packets"] == 5
    assert snap["warmup_s"] == 0.5 and snap["tcp_loss"] == {"a_to_b": "none", "b_to_a": "none"}
    assert snap["forwarders"][0]["a_to_b"]["unimpaired"] == 5  # sent inside the warm-up


def test_python_dash_m_netem_runs_the_cli() -> None:
    res = subprocess.run(
        [sys.executable, "-m", "netem", "profiles", "list"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 0, res.stderr
    assert any(line.startswith("5g-single") for line in res.stdout.splitlines())
