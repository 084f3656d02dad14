"""Loop B from real events (issue 13, build 1): one row per released operator sample, the wait
for the 250 Hz command stage measured (not read as 0), the robot's controller tick after it,
then the remote sample the operator's twin takes: synthetic logs with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from bench.loops import analyse, loop_b_hops
from shared.eventlog import EventLog

MS = 1_000_000


def _logs(n: int = 2000, *, seq0: int = 0) -> tuple[dict, dict]:
    """Operator sends seq k at k ms; +5 ms to the remote; released 4 ms later; the command
    stage runs every 4 ms (at 4j + 1 ms) on the newest released sample; the robot's controller
    tick acts 1 ms after each command; remote samples published every 1 ms reach the operator
    5 ms later and enter the twin 4 ms after that."""
    released = [
        [(seq0 + k) % (1 << 32), k * MS, k * MS + 5 * MS, k * MS + 9 * MS] for k in range(n)
    ]
    commands, executed = [], []
    for j in range(n // 4):
        t = (4 * j + 1) * MS
        newest = [r for r in released if r[3] <= t]
        if newest:
            commands.append([newest[-1][0], t])
            executed.append([newest[-1][0], t + MS])
    twin = [[t * MS, t * MS + 5 * MS, t * MS + 9 * MS] for t in range(n + 20)]
    rem = {"loop_b_released": released, "loop_b_commands": commands, "loop_b_executed": executed}
    op = {"twin_in_rows": twin, "clock": {"offset_ms": 0.0}}
    return op, rem


@pytest.mark.parametrize("seq0", [0, (1 << 32) - 700])  # and across the 2^32 wrap
def test_every_released_sample_gets_a_row_with_its_real_wait_for_the_controller(seq0: int) -> None:
    op, rem = _logs(seq0=seq0)
    h = loop_b_hops(op, rem)
    n = len(h["total"])
    assert n > 1900  # every released sample (but the last few, never used before the end)
    np.testing.assert_allclose(h["op_send_to_remote_arrival"], 5.0)
    np.testing.assert_allclose(h["remote_jitter"], 4.0)
    # released at 9 + k ms, the next command tick is at the next 4j + 1: a wait of 0 … 3 ms,
    # each value a quarter of the time
    w = h["remote_to_command"]
    assert set(np.round(w).astype(int)) == {0, 1, 2, 3}
    assert w.mean() == pytest.approx(1.5, abs=0.05)
    np.testing.assert_allclose(h["command_to_robot"], 1.0)
    np.testing.assert_allclose(h["remote_publish_to_op_arrival"], 5.0)
    np.testing.assert_allclose(h["operator_jitter_to_twin"], 4.0)
    np.testing.assert_allclose(h["total"], 5 + 4 + w + 1 + 5 + 4)
    metrics, _ = analyse({**op, "loop_a_sample_ms": [0.1]}, {**rem, "loop_c_ms": {"sample": [1.0]}})
    assert metrics["loop_b_mean_ms"] == pytest.approx(20.5, abs=0.05)


def test_event_log_ring_keeps_the_newest_rows_oldest_first() -> None:
    log = EventLog(2, 4)
    for k in range(6):
        log.add(k, 10 * k)
    assert log.total == 6
    assert log.rows().tolist() == [[2, 20], [3, 30], [4, 40], [5, 50]]


@pytest.mark.parametrize("delay_ms", [10.0, 30.0])
def test_measurement_delay_adds_itself_to_loop_c(delay_ms: float) -> None:
    """Loop C from real events (issue 13, build 2): the scene's motion steps → the first
    command stage acting on an observation that shows them. X ms of measurement delay adds
    X ms (± one controller period) to its mean."""
    from shared.keys import Keys
    from shared.transport import DataClass
    from shared.wire.kinematic import ObjectState
    from tests.remote_fakes import announce
    from tests.test_remote_core import _operator_sample, make

    def mean_loop_c(measurement_delay_ms: float) -> float:
        net, core = make(0.0, observer={"measurement_delay_ms": measurement_delay_ms})
        node = net.node("op")  # type: ignore[attr-defined]
        pub = node.publisher(Keys("rt").operator_kinematics, DataClass.KINEMATIC)
        tag = announce(node, "rt")
        for k in range(1500):
            t = k * MS
            board = ObjectState(2, 1, *core.scene.pose_at(2, t))
            pub.put(_operator_sample(k, t, (0.40, 0.02 * k / 1500, 0.25), tag, (board,)))
            net.deliver_due(t)  # type: ignore[attr-defined]
            core.tick(t)
        st = core.stats()
        core.close()
        return float(st["loop_c_ms"]["mean"])

    base, delayed = mean_loop_c(0.0), mean_loop_c(delay_ms)
    period_ms = 4.0  # the 250 Hz controller
    assert 0.0 <= base <= period_ms
    assert delayed - base == pytest.approx(delay_ms, abs=period_ms)


@pytest.mark.parametrize("capacity", [1, 5, 127, 128, 300])
def test_event_log_ring_matches_a_plain_list_across_chunks(capacity: int) -> None:
    """Rows buffered in chunks come back exactly as a plain list's last ``capacity``, read
    at any point (before, at and after a chunk fills; after the ring wraps)."""
    log = EventLog(3, capacity)
    seen: list[list[int]] = []
    for k in range(1, 700):
        log.add(k, -k, 10**15 + k)
        seen.append([k, -k, 10**15 + k])
        if k % 97 == 0 or k in (127, 128, 129, 256):
            assert log.total == k
            assert log.rows().tolist() == seen[-capacity:]
    assert log.rows().tolist() == seen[-capacity:]
