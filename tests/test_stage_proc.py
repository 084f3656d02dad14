"""The command pipeline and robot in their own process (remote_daemon.stage_proc): the
latest-value slots, and a real stage process driven like the daemon drives it."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from remote_daemon.config import RemoteConfig
from remote_daemon.stage import StageInput
from remote_daemon.stage_proc import ProcessStage, Slot, unpack_output
from shared.errors import DeviceError
from shared.wire.kinematic import OperatorSample
from tests.child_python import run_python

MS = 1_000_000


def test_slot_latest_value_semantics(tmp_path: Path) -> None:
    w = Slot(tmp_path / "s", 4096, create=True)
    r = Slot(tmp_path / "s", 4096, create=False)
    assert r.read() is None  # nothing written yet
    w.write({"a": 1})
    w.write({"a": 2})  # the latest wins: nothing queues
    assert r.read() == {"a": 2}
    assert r.read() is None  # nothing new
    # a write in progress (odd sequence number) is never read
    import struct

    seq = struct.unpack_from("<Q", w._map, 0)[0]
    struct.pack_into("<Q", w._map, 0, seq + 1)
    assert r.read() is None
    struct.pack_into("<Q", w._map, 0, seq + 2)
    assert r.read() == {"a": 2}  # whole again (same payload, new sequence number)
    with pytest.raises(ValueError, match="slot"):
        w.write(b"x" * 5000)
    w.close()
    r.close()


def _sample(seq: int, now_ns: int, pos: tuple[float, float, float]) -> OperatorSample:
    return OperatorSample(
        1, seq, now_ns, pos, (0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), engaged=True
    )


def _drive(stage: ProcessStage, n_ms: int, pos: tuple[float, float, float], seq0: int = 0) -> int:
    t0 = time.monotonic_ns()
    for k in range(n_ms):
        now = time.monotonic_ns()
        stage.set_input(StageInput(_sample(seq0 + k, now, pos), now, now, False))
        stage.step(now)
        time.sleep(max(0.0, (t0 + (k + 1) * MS - time.monotonic_ns()) / 1e9))
    return seq0 + n_ms


@pytest.mark.integration
def test_a_stage_process_follows_holds_when_its_daemon_stalls_and_stops() -> None:
    cfg = RemoteConfig(session="stage", controller="process", realtime={"sched_fifo_priority": 0})
    stage = ProcessStage(cfg, None)
    try:
        start = np.array(stage.state().tool_position_m)
        target = (0.40, 0.05, 0.25)
        stage.connect(time.monotonic_ns())
        seq = _drive(stage, 1500, target)
        pos = np.array(stage.state().tool_position_m)
        assert np.linalg.norm(pos - np.array(target)) < np.linalg.norm(start - np.array(target))
        assert np.linalg.norm(pos - np.array(target)) < 0.01
        # the daemon stalls (no input for 300 ms): the stage holds the robot by itself
        time.sleep(0.3)
        out = stage._out.read()
        assert out is not None and unpack_output(out).state.holding
        _drive(stage, 200, target, seq)
        assert not stage.state().holding  # inputs again: it follows again
        res = stage.results()
        assert res["counters"]["commands"] > 300 and len(res["loop_b_commands"]) > 300
        # its own running time (1.5 + 0.3 + 0.2 s driven), for its measured controller rate
        assert 1.9 < res["connected_s"] < 10.0
        assert res["counters"]["control_ticks"] / res["connected_s"] > 100.0  # of 250 Hz
        # the stage's own loop: it stepped about every millisecond of its run
        loop = res["stage_period"]
        assert loop["steps"] > 1900 and 500.0 < loop["rate_hz"] < 1100.0
        assert loop["period_p50_ms"] == pytest.approx(1.0, abs=0.5)
    finally:
        stage.close()
    assert stage._proc.poll() == 0  # a clean exit


@pytest.mark.integration
def test_a_dead_stage_process_stops_the_daemons_loop() -> None:
    cfg = RemoteConfig(session="stage", controller="process", realtime={"sched_fifo_priority": 0})
    stage = ProcessStage(cfg, None)
    try:
        stage.connect(time.monotonic_ns())
        _drive(stage, 50, (0.40, 0.0, 0.25))
        stage._proc.kill()
        stage._proc.wait(5.0)
        with pytest.raises(DeviceError, match="robot controller process died"):
            _drive(stage, 50, (0.40, 0.0, 0.25))
    finally:
        stage.close()


def test_the_hand_off_keeps_what_the_stage_and_the_core_use() -> None:
    from remote_daemon.observer import Observation
    from remote_daemon.robot import MarkerContact, RobotState
    from remote_daemon.stage import StageOutput
    from remote_daemon.stage_proc import pack_input, pack_output, unpack_input
    from shared.wire.kinematic import ObjectState

    op = OperatorSample(
        7,
        42,
        123,
        (0.4, 0.01, 0.25),
        (0.0, 0.0, 0.0, 1.0),
        (0.0, 0.0, 0.0),
        (0.0, 0.0, 0.0),
        engaged=True,
        objects=(ObjectState(2, 3, (0.35, 0.0, 0.05), (0.0, 0.0, 0.0, 1.0)),),
    )
    obs = {2: Observation((0.36, 0.0, 0.05), (0.0, 0.0, 0.0, 1.0), (0.01, 0.0, 0.0), 99)}
    gen, now, connect, req, packed = pack_input(1, 5, 3, 0, StageInput(op, 10, 11, True))
    assert (gen, now, connect, req) == (1, 5, 3, 0)
    back = unpack_input(packed)
    assert (
        back is not None and back.holding and (back.op_arrival_ns, back.op_release_ns) == (10, 11)
    )
    assert back.op is not None and back.op.seq == 42 and back.op.send_ns == 123
    assert back.op.ee_position_m == op.ee_position_m and back.op.engaged
    assert [(o.object_id, o.position_m) for o in back.op.objects] == [(2, (0.35, 0.0, 0.05))]
    st = RobotState(
        5,
        np.arange(7.0),
        (0.4, 0.0, 0.2),
        (0.0, 1.0, 0.0, 0.0),
        (0.1, 0.0, 0.0),
        (0, 0, 2.0),
        (0, 0, 0.0),
        False,
        True,
    )
    c = MarkerContact(True, 0.002, (0, 0, 2.0), (0.4, 0, 0.05), (0.01, 0.02, 0.0))
    out = StageOutput(
        5,
        st,
        c,
        True,
        41,
        {"abs_det": 0.1},
        (0.001, 0.0, 0.0),
        {"SPEED_LIMITED": 3},
        obs,
        (0.0, 0.1, 2.0),
    )
    got = unpack_output(pack_output(out))
    assert got.observed == obs and got.measured_force_n == (0.0, 0.1, 2.0)
    assert got.state.tool_position_m == st.tool_position_m and got.state.in_contact
    np.testing.assert_array_equal(got.state.q, st.q)
    assert got.contact == c and got.cmd_seq == 41 and got.monitor_counts == {"SPEED_LIMITED": 3}


def test_no_autogroup_of_its_own_where_a_cgroup_schedules(tmp_path, monkeypatch) -> None:
    """In a cgroup's task group the kernel prints the autogroup file empty: the stage keeps
    its session (no setsid) and says it has no group of its own."""
    import os

    from remote_daemon import stage_proc

    empty = tmp_path / "autogroup"
    empty.write_text("")
    monkeypatch.setattr(stage_proc, "AUTOGROUP", empty)
    sid = os.getsid(0)
    assert not stage_proc.autogroup_in_effect()
    assert stage_proc._own_autogroup(5) is False
    assert os.getsid(0) == sid and empty.read_text() == ""
    monkeypatch.setattr(stage_proc, "AUTOGROUP", tmp_path / "absent")
    assert not stage_proc.autogroup_in_effect()


@pytest.mark.skipif(
    not Path("/proc/self/autogroup").exists()
    or not Path("/proc/self/autogroup").read_text().startswith("/autogroup-"),
    reason="no autogroup scheduling for this process (kernel without it, or a cgroup's group)",
)
def test_the_stage_takes_a_scheduling_group_of_its_own() -> None:
    """Autogroup shares the CPU between sessions before nice values apply: the stage opens
    its own session and gives its group the nice value (in a child interpreter: setsid)."""
    import os

    code = (
        "import os\n"
        "from remote_daemon.stage_proc import _own_autogroup\n"
        "ok = _own_autogroup(-5 if os.geteuid() == 0 else 5)\n"
        "print(ok, os.getsid(0) == os.getpid(), open('/proc/self/autogroup').read().strip())\n"
    )
    out = run_python(code).stdout.split()
    mine = Path("/proc/self/autogroup").read_text().split()[0]
    assert out[0] == "True" and out[1] == "True", out
    assert out[2] != mine  # another group than the test's
    assert out[-1] == ("-5" if os.geteuid() == 0 else "5"), out
