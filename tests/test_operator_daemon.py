"""operator_daemon.daemon's real-time set-up: the interpreter tuning is applied for the run and
restored, and the opt-in thread settings never make the daemon fail."""

from __future__ import annotations

import gc
import logging
import os
import sys
import threading

import pytest

from operator_daemon.config import OperatorConfig, RealtimeConfig
from operator_daemon.daemon import interpreter_tuning, loop_thread_setup
from shared.config import validate
from shared.errors import ConfigError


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
