"""End to end: teleop-remote, the teleop-netem proxy and teleop-operator as three real
processes over real Zenoh on loopback, the operator reaching the remote only through the
proxy (bench.live.LiveSession: free ports, scouting off, readiness lines / ready file).

Waits are conditions with deadlines (stdout/stderr lines, the proxy's stats file, process
exit); the drawing patterns are shortened (small side, higher speed) to keep the file short.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bench.drawing import BoardMotion, Condition
from bench.live import LiveOptions, LiveSession, drawing_duration_s, run_live_drawing
from shared.testing import wait_until
from tests.csv_paths import write_square_csv

pytestmark = [pytest.mark.integration, pytest.mark.timeout(150)]

SIDE_M = 0.05
SPEED_M_S = 0.08  # the short pattern: ≈ 4.5 s of pen-down drawing


def _proxy_down_packets(path: Path) -> int:
    try:
        snap = json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return 0
    return sum(int(f["b_to_a"]["packets"] or 0) for f in snap.get("forwarders", []))


def test_live_drawing_through_the_proxy_has_bounded_error() -> None:
    """The demo's drawing targets (bench.targets): coverage ≥ 95 %, max error ≤ 3 mm, false
    contact ≤ 5 mm."""
    row = run_live_drawing(Condition(side_m=SIDE_M, drawing_speed_m_s=SPEED_M_S, seed=3))
    assert row["mode"] == "live"
    assert row["real_ink_points"] > 200 and row["virtual_ink_points"] > 200
    assert row["mean_error_mm"] is not None and row["mean_error_mm"] < 2.0, row
    assert row["coverage_2mm_pct"] is not None and row["coverage_2mm_pct"] >= 95.0, row
    assert row["max_error_mm"] is not None and row["max_error_mm"] <= 3.0, row
    assert row["false_contact_mm"] is not None and row["false_contact_mm"] <= 5.0, row
    assert row["alarms"] == 0 or row["alarms"] == 1, row  # at most the start-up one
    assert len(row["_real_xy"]) == row["real_ink_points"]


def test_live_csv_path_is_drawn_on_the_board(tmp_path: Path) -> None:
    """A CSV reference path (a 4 cm square at 0.05 m/s) is applied in the twin board's frame,
    as the scripted pattern is: the pen reaches the moving board, both inks exist, and the
    real ink follows both the virtual ink and the path itself."""
    csv = write_square_csv(tmp_path / "square.csv", side_m=0.04, speed_m_s=0.05)
    row = run_live_drawing(Condition(path_csv=str(csv), seed=4), tmp_path / "run")
    assert row["mode"] == "live" and row["pattern"] == str(csv)
    assert row["real_ink_points"] > 100 and row["virtual_ink_points"] > 100, row
    assert row["mean_error_mm"] is not None and row["mean_error_mm"] < 2.0, row
    assert row["max_error_mm"] is not None and row["max_error_mm"] <= 3.0, row
    assert row["pattern_error_mm"] is not None and row["pattern_error_mm"] < 2.0, row
    assert row["virtual_ink_mm"] is not None and row["virtual_ink_mm"] > 100.0, row  # of 160 mm


def test_remote_killed_alarm_rejoin_rebuild_and_no_jump(tmp_path: Path) -> None:
    opts = LiveOptions(
        duration_s=drawing_duration_s(SIDE_M, SPEED_M_S) + 8.0,
        board=BoardMotion(),
        side_m=SIDE_M,
        drawing_speed_m_s=SPEED_M_S,
        session="e2e-kill",
    )
    with LiveSession(opts, tmp_path) as live:
        stats = live.files["proxy_stats"]
        # kinematics flow through the proxy: the operator is RUNNING on the remote's stream
        assert wait_until(lambda: _proxy_down_packets(stats) > 1000, timeout_s=30.0, interval_s=0.1)
        first = live.remote
        assert first is not None
        live.kill_remote()
        assert first.proc.returncode == -9
        assert live.operator is not None
        op = live.operator
        assert wait_until(
            lambda: any("ALARM" in line for line in op.stderr_lines),
            timeout_s=10.0,
            interval_s=0.05,
        ), op.stderr_lines[-10:]
        live.start_remote()  # a new process: a new epoch, same ports
        assert wait_until(
            lambda: any("alarm over" in line for line in op.stderr_lines),
            timeout_s=30.0,
            interval_s=0.05,
        ), op.stderr_lines[-10:]
        live.wait_operator()
        live.stop()
        res = live.result()
    ops = res.operator_stats
    assert ops["counters"]["alarms"] >= 1
    # the twin was rebuilt from the new remote's snapshot
    assert ops["twin"]["rebuilds"] >= 1 or ops["counters"].get("remote_restarts", 0) >= 1, ops
    assert ops["twin"]["objects"] >= 2
    rem = res.remote_stats  # the restarted remote's (the killed one wrote nothing)
    assert rem["counters"]["commands"] > 100  # the robot resumed following
    step_limit_m = 0.25 * (1.0 / rem["controller_hz"])  # max_speed_m_s · control period
    assert rem["max_command_step_m"] <= step_limit_m * 1.001, rem["max_command_step_m"]
    assert len(res.real_xy) > 100  # and drew again


def test_half_the_packets_lost_the_run_still_draws(tmp_path: Path) -> None:
    """50 % Bernoulli loss in both directions on both links: kinematics on lossy UDP, the
    model/control TCP link retransmitting (a lost chunk arrives one 200 ms RTO later).

    The proxy's 2 s warm-up (``LiveOptions.warmup_s``: delay only, from the first packet) lets
    zenoh's UDP link handshake complete before the loss starts; without it the handshake is
    lost, zenoh retries it only every 11-14 s, kinematics ride TCP and nothing is drawn
    (docs/netem.md). Measured on the shared 2 cores: ≈ 14 s, mean error 0.12 mm, coverage
    100 %, 50.4 % of the impaired datagrams dropped."""
    cond = Condition(side_m=SIDE_M, drawing_speed_m_s=SPEED_M_S, loss_pct=50.0, seed=5)
    row = run_live_drawing(cond, tmp_path)
    assert row["warmup_s"] == 2.0 and row["tcp_loss"] == "profile"
    # the emulator really lost half of the kinematic datagrams (after the warm-up)
    assert row["udp_packets"] > 5000, row
    assert 45.0 < row["udp_drop_pct"] < 55.0, row
    assert row["tcp_retx"] > 0, row  # and the TCP link saw the loss as retransmissions
    assert row["remote_lost"] > 1000 and row["operator_lost"] > 1000, row
    # ... and the run still drew, accurately
    assert row["real_ink_points"] > 200 and row["virtual_ink_points"] > 200, row
    assert row["mean_error_mm"] is not None and row["mean_error_mm"] < 3.0, row
    assert row["coverage_2mm_pct"] is not None and row["coverage_2mm_pct"] > 80.0, row
    rem = json.loads((tmp_path / "remote_stats.json").read_text())
    step_limit_m = 0.25 * (1.0 / rem["controller_hz"])  # max_speed_m_s · control period
    assert rem["max_command_step_m"] <= step_limit_m * 1.001, rem["max_command_step_m"]
