"""A 1 s link cut between live daemons (real processes, real Zenoh through the emulator on
loopback): the remote holds within the watchdog timeout + 1 period, both daemons are back
within 1 s of the link's return and never disagree about the state for longer (issue 12,
build 6 / finding 7: the remote resumed 17 s after such a cut, the operator stayed in ALARM
9-40 s)."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench.faults import Campaign

pytestmark = [pytest.mark.integration, pytest.mark.timeout(150)]


def test_one_second_cut_recovers_within_a_second(tmp_path: Path) -> None:
    camp = Campaign(tmp_path)
    camp.start()
    try:
        row = camp.cut(1.0)
    finally:
        camp.stop()
    assert row["survived"], row
    # watchdog 100 ms + 1 period, plus a little for the emulator acting on SIGUSR1
    assert row["remote_hold_ms"] is not None and row["remote_hold_ms"] <= 101.0 + 20.0, row
    assert row["remote_resume_ms"] is not None and row["remote_resume_ms"] <= 1000.0, row
    assert row["operator_resume_ms"] is not None and row["operator_resume_ms"] <= 1000.0, row
    assert row["disagree_max_ms"] is not None and row["disagree_max_ms"] <= 1000.0, row
    assert row["displacement_mm"] == 0.0, row
