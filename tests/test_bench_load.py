"""CPU load: /proc/<pid>/stat parsing, the meter's averages (fake clock and reader), and a
real busy background process measured by the real meter."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from bench.load import BackgroundLoad, CpuMeter, parse_stat, process_tree_ticks

STAT = "4242 (python -c (x)) S 1 4242 4242 0 -1 4194560 900 0 0 0 {u} {s} {cu} {cs} 20 0 3 0"


def test_parse_stat_reads_own_and_reaped_children_ticks_past_odd_names() -> None:
    own, reaped = parse_stat(STAT.format(u=120, s=30, cu=7, cs=3))
    assert (own, reaped) == (150, 10)


def test_process_tree_ticks_of_a_fake_proc_adds_live_descendants(tmp_path: Path) -> None:
    def proc(pid: int, u: int, children: list[int]) -> None:
        d = tmp_path / str(pid)
        (d / "task" / str(pid)).mkdir(parents=True)
        (d / "stat").write_text(STAT.format(u=u, s=0, cu=1, cs=0))
        (d / "task" / str(pid) / "children").write_text(" ".join(map(str, children)))

    proc(10, 100, [11])
    proc(11, 50, [12])
    proc(12, 5, [])
    assert process_tree_ticks(10, tmp_path) == 101 + 51 + 6
    assert process_tree_ticks(99, tmp_path) is None


def test_process_tree_ticks_of_this_process_is_real() -> None:
    ticks = process_tree_ticks(os.getpid())
    assert ticks is not None and ticks >= 0


def test_meter_averages_between_first_and_last_sample_and_keeps_an_exited_one() -> None:
    ticks = {"a": 0, "b": 0}
    alive = {"a": True, "b": True}
    pids = {"a": 1, "b": 2}
    names = {v: k for k, v in pids.items()}

    def read(pid: int) -> int | None:
        name = names[pid]
        return ticks[name] if alive[name] else None

    meter = CpuMeter(pids, read_ticks=read, ticks_per_s=100)
    meter.sample(10.0)
    ticks["a"], ticks["b"] = 50, 100  # a: 0.5 s of CPU, b: 1 s
    meter.sample(11.0)
    alive["b"] = False  # b exits: its last sample stays
    ticks["a"] = 150
    meter.sample(12.0)
    res = meter.result()
    assert res["a"]["cpu_pct"] == pytest.approx(75.0) and res["a"]["window_s"] == 2.0
    assert res["b"]["cpu_pct"] == pytest.approx(100.0) and res["b"]["window_s"] == 1.0


def test_meter_without_two_samples_reports_none() -> None:
    meter = CpuMeter({"gone": 1, "once": 2}, read_ticks=lambda pid: None if pid == 1 else 5)
    meter.sample(1.0)
    pct = meter.percent()
    assert pct == {"gone": None, "once": None}


def test_background_load_keeps_a_core_busy_and_stops() -> None:
    with BackgroundLoad(1) as load:
        assert load.running() == 1
        (pid,) = load.pids
        assert os.getsid(pid) == pid  # a session (a scheduling group) of its own
        meter = CpuMeter({"load": pid}, interval_s=0.05).start()
        time.sleep(0.6)
        meter.stop()
        procs = list(load.procs)
    assert all(p.poll() is not None for p in procs)
    pct = meter.percent()["load"]
    assert pct is not None and pct > 50.0  # a whole core when the machine is idle


def test_background_load_rejects_a_negative_count() -> None:
    with pytest.raises(ValueError, match="got -1"):
        BackgroundLoad(-1)
    with BackgroundLoad(0) as none:
        assert none.pids == []
