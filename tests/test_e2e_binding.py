"""A second operator joining a running session is rejected (issue 12 must-show), with real
daemons and real Zenoh sessions on loopback: the remote keeps following the first operator,
counts the second one as rejected and drops its samples; the second operator says it is not
the one the remote follows."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from bench.live import LiveOptions, LiveSession, stop_child
from shared.testing import ChildProcess, wait_until

pytestmark = pytest.mark.integration


def _replace(argv: list[str], flag: str, value: str) -> list[str]:
    out = list(argv)
    out[out.index(flag) + 1] = value
    return out


def test_a_second_operator_is_rejected_by_a_live_remote(tmp_path: Path) -> None:
    opts = LiveOptions(duration_s=14.0, session="e2e-second-op", direct=True)
    with LiveSession(opts, tmp_path / "first") as live:
        remote, first = live.remote, live.operator
        assert remote is not None and first is not None
        assert wait_until(
            lambda: any("operator bound" in line for line in remote.stderr_lines),
            timeout_s=20.0,
            interval_s=0.05,
        ), remote.stderr_lines[-10:]
        argv = _replace(live.operator_argv(), "--stats-json", str(tmp_path / "second.json"))
        argv = _replace(argv, "--virtual-ink-csv", str(tmp_path / "second_ink.csv"))
        argv = _replace(argv, "--duration-s", "6")
        second = ChildProcess(argv)
        try:
            assert wait_until(
                lambda: any("rejected" in line for line in remote.stderr_lines),
                timeout_s=20.0,
                interval_s=0.05,
            ), remote.stderr_lines[-10:]
            assert wait_until(
                lambda: any("follows another operator" in line for line in second.stderr_lines),
                timeout_s=20.0,
                interval_s=0.05,
            ), second.stderr_lines[-10:]
            time.sleep(2.0)  # it keeps sending: all of it dropped
        finally:
            assert stop_child(second) == 0, second.stderr_lines[-10:]
        live.wait_operator()
        live.stop()
        res = live.result()
    c = res.remote_stats["counters"]
    assert c["operators_bound"] == 1 and c["operators_rejected"] >= 1, c
    assert c["foreign_dropped"] > 500, c  # the second operator's samples, dropped
    assert c["commands"] > 1000  # it kept following the first one
    assert len(res.real_xy) > 100  # and drawing
