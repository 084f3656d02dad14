"""The real-time defaults: SCHED_FIFO when permitted, off with 0, and how the bench reads it."""

from __future__ import annotations

import logging
import os

import pytest

from bench.live import scheduling_of, stage_scheduling_of
from shared.realtime import DEFAULT_FIFO_PRIORITY, RealtimeConfig, loop_thread_setup


def test_sched_fifo_is_on_by_default_and_zero_turns_it_off() -> None:
    assert RealtimeConfig().sched_fifo_priority == DEFAULT_FIFO_PRIORITY == 10
    assert RealtimeConfig(sched_fifo_priority=0).sched_fifo_priority == 0


def test_zero_leaves_the_thread_in_the_normal_class(caplog: pytest.LogCaptureFixture) -> None:
    before = os.sched_getscheduler(0)
    with caplog.at_level(logging.INFO):
        loop_thread_setup(RealtimeConfig(sched_fifo_priority=0))
    assert os.sched_getscheduler(0) == before
    assert "SCHED_FIFO" not in caplog.text


def test_a_refusal_is_a_warning_that_says_what_to_do(
    caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    def refuse(*_args: object) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    with caplog.at_level(logging.WARNING):
        loop_thread_setup(RealtimeConfig())
    assert "refused" in caplog.text and "CAP_SYS_NICE" in caplog.text
    assert scheduling_of(caplog.text.splitlines(), 10) == "normal (SCHED_FIFO refused)"


def test_scheduling_of_reads_the_daemon_log() -> None:
    log = ["INFO shared.realtime: 1 kHz thread in SCHED_FIFO, priority 10 (and 6 other threads)"]
    assert scheduling_of(log, 10) == "SCHED_FIFO 10"
    assert scheduling_of(log, 0) == "normal"
    assert scheduling_of([], 10) == "unknown"


def test_stage_scheduling_of_reads_the_controller_process_line() -> None:
    """The remote's log carries the daemon's line and its controller process's (through
    logging): the stage's class is read from its own line only."""
    daemon = "teleop-remote: 1 kHz thread in SCHED_FIFO, priority 10 (and 8 other threads)"
    stage = "INFO shared.realtime: 1 kHz thread in SCHED_FIFO, priority 7 (and 2 other threads)"
    assert stage_scheduling_of([daemon, stage]) == "SCHED_FIFO 7"
    assert stage_scheduling_of([daemon]) == "normal"
    refused = "WARNING remote_daemon.stage_proc: stage_nice = -10 refused (EPERM): …"
    assert stage_scheduling_of([daemon, refused]) == "normal (nice refused)"


def test_fifo_never_leaks_to_children_or_outlives_the_run() -> None:
    """SCHED_FIFO is set with SCHED_RESET_ON_FORK (a Rerun viewer or a browser the daemon
    starts runs in the normal class), and the run's end returns every raised thread to the
    normal class (an in-process caller such as a test goes on unprivileged)."""
    import subprocess
    import sys
    import threading

    from shared.realtime import interpreter_tuning

    if os.geteuid() != 0:
        pytest.skip("needs the privilege to use SCHED_FIFO")
    result: dict[str, object] = {}

    def loop_thread() -> None:
        rt = RealtimeConfig(sched_fifo_priority=5, sched_fifo_scope="loop")
        with interpreter_tuning(rt):
            result["fifo"] = loop_thread_setup(rt)
            result["policy"] = os.sched_getscheduler(0) & ~getattr(os, "SCHED_RESET_ON_FORK", 0)
            child = subprocess.run(
                [sys.executable, "-c", "import os; print(os.sched_getscheduler(0))"],
                capture_output=True,
                text=True,
                check=True,
            )
            result["child"] = int(child.stdout)
        result["after"] = os.sched_getscheduler(0)

    t = threading.Thread(target=loop_thread)
    t.start()
    t.join()
    assert result["fifo"] is True and result["policy"] == os.SCHED_FIFO
    assert result["child"] == os.SCHED_OTHER
    assert result["after"] == os.SCHED_OTHER
