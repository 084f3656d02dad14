"""``teleop-bench profile``: py-spy's raw stacks summarised (by hand-computable cases), the
recorder's command line, and one real py-spy recording of a small busy process."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from bench.cli import app
from bench.profile import (
    ProfileError,
    controller_pid,
    find_py_spy,
    flamegraph_svg,
    frame_key,
    markdown,
    parse_raw,
    py_spy_argv,
    start_recorders,
    summarise,
    write_outputs,
)

RAW = """\
thread (101): MainThread;<module> (x.py:9);loop (x.py:20);tick (core.py:5);step (robot.py:7) 30
thread (101): MainThread;<module> (x.py:9);loop (x.py:20);tick (core.py:6) 10
thread (101): MainThread;<module> (x.py:9);loop (x.py:21) 20
thread (102): viz;run (viz.py:3);flush (viz.py:40) 40

"""


def test_parse_raw_splits_frames_and_counts() -> None:
    stacks = parse_raw(RAW)
    assert len(stacks) == 4
    frames, count = stacks[0]
    assert count == 30 and frames[0] == "thread (101): MainThread" and frames[-1].startswith("step")
    with pytest.raises(ProfileError, match="line 1"):
        parse_raw("a;b;c\n")


def test_frame_key_drops_only_the_line_number() -> None:
    assert frame_key("tick (remote_daemon/core.py:412)") == "tick (remote_daemon/core.py)"
    assert frame_key("<module> (<string>:1)") == "<module> (<string>)"
    assert frame_key("thread (101): MainThread") == "thread (101): MainThread"


def test_summarise_inclusive_and_self_shares() -> None:
    s = summarise(parse_raw(RAW))
    assert s.total == 100
    assert dict(s.threads) == {"thread (101): MainThread": 60, "thread (102): viz": 40}
    inc = dict(s.inclusive)
    # tick holds two lines (core.py:5 and :6): one function, 40 samples
    assert inc["tick (core.py)"] == 40 and inc["loop (x.py)"] == 60
    assert inc["step (robot.py)"] == 30 and inc["flush (viz.py)"] == 40
    assert s.self_["loop (x.py)"] == 20 and s.self_["tick (core.py)"] == 10
    assert "thread (101): MainThread" not in inc  # threads are reported apart
    assert s.inclusive[0][1] == 60  # <module> and loop (x.py), the outermost frames


def test_recursion_is_counted_once_per_stack() -> None:
    s = summarise(parse_raw("thread (1): t;f (a.py:1);f (a.py:1);f (a.py:2) 7\n"))
    assert dict(s.inclusive) == {"f (a.py)": 7} and s.self_ == {"f (a.py)": 7}


def test_markdown_lists_threads_and_top_functions() -> None:
    md = markdown(
        {"remote": summarise(parse_raw(RAW), top=3)}, rate_hz=100, record_s=2.0, header=["hi"]
    )
    assert "## remote" in md and "hi" in md
    assert "100 active samples in 2.0 s at 100 Hz: 0.50 threads" in md
    assert "| 60.0 % | 20.0 % | `loop (x.py)` |" in md
    assert "| `thread (102): viz` | 40.0 % |" in md


def test_py_spy_argv_is_nonblocking_with_threads() -> None:
    argv = py_spy_argv("py-spy", 42, "raw", Path("o.txt"), rate_hz=200, duration_s=17.6)
    assert argv[:2] == ["py-spy", "record"]
    for flag in ("--nonblocking", "--threads"):
        assert flag in argv
    assert argv[argv.index("--pid") + 1] == "42" and argv[argv.index("--rate") + 1] == "200"
    assert argv[argv.index("--duration") + 1] == "18" and "--native" not in argv
    assert "--native" in py_spy_argv("p", 1, "raw", Path("o"), rate_hz=1, duration_s=0, native=True)


def test_flamegraph_widths_follow_the_samples_per_function() -> None:
    svg = flamegraph_svg(parse_raw(RAW), "a <title>")
    ET.fromstring(svg.split("\n", 1)[1])  # well-formed (after the XML declaration)
    assert "a &lt;title&gt;" in svg
    tips = dict(re.findall(r"<title>(.*?) \((\d+) samples", svg))
    assert tips["all"] == "100" and tips["tick (core.py)"] == "40"  # both lines, one frame
    widths = {
        name: float(w)
        for name, w in re.findall(r'<title>(.*?) \(\d+ samples.*?width="([\d.]+)"', svg)
    }
    assert widths["tick (core.py)"] == pytest.approx(0.4 * widths["all"], rel=1e-3)
    assert widths["flush (viz.py)"] == pytest.approx(0.4 * widths["all"], rel=1e-3)


def test_write_outputs_draws_the_svg_from_the_raw_file(tmp_path: Path) -> None:
    (tmp_path / "remote.raw.txt").write_text(RAW)
    s = write_outputs("remote", tmp_path, rate_hz=100, record_s=1.0)
    assert s.total == 100
    assert "100 samples at 100 Hz" in (tmp_path / "remote.svg").read_text()


def test_profile_is_a_bench_command() -> None:
    from typer.testing import CliRunner

    r = CliRunner().invoke(app, ["profile", "--help"])
    assert r.exit_code == 0 and "py-spy" in r.output


def _py_spy_can_attach() -> bool:
    try:
        find_py_spy()
    except ProfileError:
        return False
    return os.geteuid() == 0


@pytest.mark.skipif(not _py_spy_can_attach(), reason="py-spy missing or not root (ptrace)")
def test_recorders_profile_a_real_process(tmp_path: Path) -> None:
    code = (
        "def busy():\n    while True:\n        sum(range(1000))\nprint('up', flush=True)\nbusy()\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline() == "up\n"  # start-up done
        fifo = 20 if os.geteuid() == 0 else None
        recs = start_recorders(
            {"remote": proc.pid, "operator": proc.pid},
            tmp_path,
            rate_hz=100,
            duration_s=1.0,
            fifo_priority=fifo,
        )
        assert [r.name for r in recs] == ["remote", "operator"]  # one raw recorder each
        # above real-time daemons (root): the recorders run real-time themselves
        expected = "SCHED_FIFO 20" if fifo else "normal"
        assert [r.scheduling for r in recs] == [expected, expected]
        policy = os.SCHED_FIFO if fifo else os.SCHED_OTHER
        assert [os.sched_getscheduler(r.proc.pid) for r in recs] == [policy, policy]
        errors = [r.finish(timeout_s=30.0) for r in recs]
    finally:
        proc.kill()
        proc.communicate()
    for name in ("remote", "operator"):
        s = write_outputs(name, tmp_path, rate_hz=100, record_s=1.0)
        assert s.total > 20, errors
        assert dict(s.inclusive)["busy (<string>)"] == s.total
        assert (tmp_path / f"{name}.svg").stat().st_size > 500


def test_controller_pid_finds_the_remotes_controller_process() -> None:
    """The controller process is the remote's child running remote_daemon.stage_proc; any
    other child is not it."""
    code = (
        "import subprocess, sys, time\n"
        "a = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(30)'])\n"
        "b = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(30)',"
        " 'remote_daemon.stage_proc'])\n"
        "print(a.pid, b.pid, flush=True)\n"
        "time.sleep(30)\n"
    )
    parent = subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, start_new_session=True
    )
    try:
        assert parent.stdout is not None
        other, stage = (int(x) for x in parent.stdout.readline().split())
        assert controller_pid(parent.pid) == stage
        assert controller_pid(other) is None  # no children at all
    finally:
        os.killpg(parent.pid, signal.SIGKILL)
        parent.communicate()
