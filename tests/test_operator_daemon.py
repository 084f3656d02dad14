"""operator_daemon.daemon's real-time set-up: the interpreter tuning is applied for the run and
restored, and the opt-in thread settings never make the daemon fail."""

from __future__ import annotations

import gc
import logging
import os
import sys
import threading

import pytest

from operator_daemon.config import OperatorConfig
from shared.config import validate
from shared.errors import ConfigError
from shared.realtime import RealtimeConfig, interpreter_tuning, loop_thread_setup
from tests.child_python import run_python


def test_interpreter_tuning_is_applied_and_restored() -> None:
    before = (gc.get_threshold(), sys.getswitchinterval(), gc.get_freeze_count())
    rt = RealtimeConfig(gc_threshold0=40_000, switch_interval_ms=0.5)
    with interpreter_tuning(rt):
        assert gc.get_threshold()[0] == 40_000
        assert sys.getswitchinterval() == pytest.approx(0.0005)
        assert gc.get_freeze_count() > 0
    assert (gc.get_threshold(), sys.getswitchinterval(), gc.get_freeze_count()) == before


def test_loop_thread_setup_pins_the_calling_thread_only_and_never_raises(caplog) -> None:
    result: dict[str, object] = {}
    cpu = min(os.sched_getaffinity(0))

    def body() -> None:
        with caplog.at_level(logging.INFO, logger="operator_daemon.daemon"):
            loop_thread_setup(RealtimeConfig(cpu_affinity=(cpu,)))
            result["pinned"] = os.sched_getaffinity(0)
            loop_thread_setup(RealtimeConfig(cpu_affinity=(4095,)))  # no such CPU: a warning

    main_before = os.sched_getaffinity(0)
    t = threading.Thread(target=body)
    t.start()
    t.join(5.0)
    assert result["pinned"] == {cpu}
    assert os.sched_getaffinity(0) == main_before  # the caller's thread was not touched
    assert any("refused" in r.getMessage() for r in caplog.records)


def test_realtime_config_is_validated() -> None:
    with pytest.raises(ConfigError, match=r"realtime\.sched_fifo_priority"):
        validate(OperatorConfig, {"realtime": {"sched_fifo_priority": 120}})
    with pytest.raises(ConfigError, match=r"env_force\.F_max_n"):
        validate(OperatorConfig, {"env_force": {"F_max_n": 0.1}})
    with pytest.raises(ConfigError, match=r"modes\.mode"):
        validate(OperatorConfig, {"modes": {"mode": "teleport"}})


@pytest.mark.integration
def test_daemon_against_a_standin_remote_writes_stats_and_a_recording(tmp_path) -> None:
    """teleop-operator as a process over real Zenoh (loopback, fresh ports) against the
    stand-in remote: it runs its loop, records the view into an .rrd and writes the stats."""
    import json
    import subprocess

    from shared.testing import loopback_endpoints

    endpoints = loopback_endpoints()
    listen = [a for e in endpoints for a in ("--listen", e)]
    connect = [a for e in endpoints for a in ("--connect", e)]
    session = "daemon-test"
    remote = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "bench.standin_remote",
            *listen,
            "--session",
            session,
            "--duration-s",
            "40",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert remote.stdout is not None
        assert "ready" in remote.stdout.readline()
        stats_path, rrd = tmp_path / "stats.json", tmp_path / "op.rrd"
        op = subprocess.run(
            [
                sys.executable,
                "-m",
                "operator_daemon.cli",
                "run",
                *connect,
                "--session",
                session,
                "--duration-s",
                "3",
                "--stats-json",
                str(stats_path),
                "--viz",
                "save",
                "--viz-rrd",
                str(rrd),
                "--prediction",
                "motion-law",
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert op.returncode == 0, op.stderr[-2000:]
        stats = json.loads(stats_path.read_text())
        assert stats["period"]["steps"] > 1000
        assert stats["twin"]["objects"] == 1 and stats["counters"]["motion_laws"] >= 1
        assert stats["monitor"]["intervening"] is False and stats["modes"]["mode"] == "direct"
        assert rrd.stat().st_size > 1000
    finally:
        remote.terminate()
        remote.wait(timeout=10)
        if remote.stdout is not None:
            remote.stdout.close()


@pytest.mark.integration
def test_sched_fifo_process_scope_reaches_every_thread_or_warns() -> None:
    """In a child process (never the test runner): every existing thread becomes SCHED_FIFO
    (with SCHED_RESET_ON_FORK: a process it starts is never real-time), or the refusal is a
    logged warning, never an exception."""
    code = (
        "import logging, os, threading\n"
        "logging.basicConfig(level=logging.INFO)\n"
        "ev = threading.Event()\n"
        "t = threading.Thread(target=ev.wait); t.start()\n"
        "from shared.realtime import RealtimeConfig, loop_thread_setup\n"
        "loop_thread_setup(RealtimeConfig(sched_fifo_priority=1, sched_fifo_scope='process'))\n"
        "flag = getattr(os, 'SCHED_RESET_ON_FORK', 0)\n"
        "pols = {os.sched_getscheduler(int(x)) & ~flag for x in os.listdir('/proc/self/task')}\n"
        "print('POLICIES', sorted(pols)); ev.set(); t.join()\n"
    )
    out = run_python(code)
    if "refused" in out.stderr:
        assert "POLICIES" in out.stdout
    else:
        assert f"POLICIES [{os.SCHED_FIFO}]" in out.stdout, out.stdout + out.stderr
        assert "other threads" in out.stderr
