"""teleop-bench faults: the pure parts (state disagreement, displacement, the fuzzer's
messages, metrics and Markdown) without daemons, and the suite's registration."""

from __future__ import annotations

import collections
import random

import pytest
from typer.testing import CliRunner

from bench.cli import app
from bench.faults import (
    Fuzzer,
    FuzzStats,
    disagreement_ms,
    displacement_from_before_mm,
    displacement_mm,
    ee_speed_max_m_s,
    flagged_ms,
    held_and_resume_mm,
    markdown_lines,
    metrics_of,
    outside_workspace,
    rss_mb,
    soak_growth,
    write_still_csv,
)
from operator_daemon.patterns import CsvPath
from shared.keys import Keys
from shared.plausibility import PlausibilityConfig, PlausibilityGate
from shared.wire.kinematic import (
    ObjectState,
    OperatorSample,
    decode_operator,
    decode_remote,
    encode_operator,
)

MS = 1_000_000


def test_disagreement_is_the_longest_stretch_of_differing_states() -> None:
    op = [(t * MS, t < 100 or t >= 300) for t in range(0, 400, 1)]  # alarm 100..300 ms
    rem = [(t * MS, 100 <= t < 150, 0.0, 0.0, 0.0) for t in range(0, 400, 1)]  # holds 100..150
    # remote follows again at 150 while the operator is in alarm until 300: 150 ms
    assert disagreement_ms(op, rem, 0, 400 * MS) == 150.0
    assert disagreement_ms(op, rem, 0, 120 * MS) == 0.0
    assert disagreement_ms([], [], 0, 1) is None


def test_flagged_time_sums_the_intervals_with_the_flag() -> None:
    rows = [(t * MS, 10 <= t < 30) for t in range(100)]
    assert flagged_ms(rows, 0, 99 * MS, True) == 20.0
    assert flagged_ms(rows, 20 * MS, 99 * MS, False) == 69.0


def test_displacement_subtracts_the_still_window_before() -> None:
    still = [(t * MS, False, 0.0001 * (t % 2), 0.0, 0.0) for t in range(100)]  # 0.1 mm noise
    moved = [(t * MS, False, 0.01, 0.0, 0.0) for t in range(100, 200)]
    assert displacement_mm(still + moved, 100 * MS, 199 * MS) == 0.0  # from its own start
    jump = [(100 * MS, False, 0.0, 0.0, 0.0), *moved[1:]]
    assert displacement_mm(still + jump, 100 * MS, 199 * MS) == 9.9
    assert displacement_mm(still, 500 * MS, 600 * MS) is None


def test_a_held_robot_and_its_resume_are_measured_apart() -> None:
    """Still before the fault, held still through it, a 30 µm twitch after the resume: the
    hold moved it 0 mm, the resume deviated 0.03 mm; a robot that crept while held is seen;
    without a resume (a fuzz case) the whole window is the displacement."""
    still = [(t * MS, False, 0.0, 0.0, 0.0) for t in range(0, 300)]
    held = [(t * MS, True, 0.0, 0.0, 0.0) for t in range(300, 500)]
    twitch = [(t * MS, False, 0.00003 if t < 510 else 0.0, 0.0, 0.0) for t in range(500, 700)]
    rem = still + held + twitch
    assert held_and_resume_mm(rem, 300 * MS, 500 * MS, 699 * MS) == (0.0, 0.03)
    assert held_and_resume_mm(rem, 300 * MS, None, 699 * MS) == (0.03, None)
    crept = still + [(t * MS, True, 0.001 * (t - 300) / 200, 0.0, 0.0) for t in range(300, 500)]
    moved, _ = held_and_resume_mm(crept + twitch, 300 * MS, 500 * MS, 699 * MS)
    assert moved == pytest.approx(1.0, abs=0.01)


class _Probe:
    def __init__(self, captured: dict[str, collections.deque[bytes]]) -> None:
        self.captured = captured


def _fuzzer(captured: dict[str, collections.deque[bytes]]) -> Fuzzer:
    f = Fuzzer.__new__(Fuzzer)  # no Zenoh session: only the message generator
    keys = Keys("faults")
    f.keys, f.rng, f.stats, f._seq, f.kinds = keys, random.Random(3), FuzzStats(), 0, Fuzzer.KINDS
    f.probe = _Probe(captured)  # type: ignore[assignment]
    f.pub_keys = [keys.operator_kinematics, keys.remote_kinematics, keys.operator_control]
    return f


def test_fuzzer_makes_every_kind_on_every_key() -> None:
    keys = Keys("faults")
    f = _fuzzer({keys.operator_kinematics: collections.deque([b"\x01" * 40])})
    msgs = f.pool(3000)
    kinds = collections.Counter(k for _, _, k in msgs)
    assert set(kinds) == set(Fuzzer.KINDS) and min(kinds.values()) > 500
    assert {k for k, _, _ in msgs} == set(f.pub_keys)
    spoofed_op = [d for k, d, kind in msgs if kind == "spoofed" and k == keys.operator_kinematics]
    assert spoofed_op and decode_operator(spoofed_op[0]).engaged  # well-formed, foreign tag
    assert f.stats.errors == 0


def test_metrics_and_markdown_of_rows() -> None:
    rows = [
        {"case": "cut 1 s", "survived": True, "remote_resume_ms": 5.0, "operator_resume_ms": 7.0,
         "disagree_max_ms": 1.0, "remote_hold_ms": 100.0, "displacement_mm": 0.0},
        {"case": "fuzz 10 msgs (random+spoofed)", "survived": False, "fuzz_sent": 10,
         "displacement_mm": 0.2, "remote_missed_per_s_before": 1.0,
         "remote_missed_per_s_during": 3.0},
        {"case": "fuzz 10 msgs (mutated+replayed)", "survived": True, "fuzz_sent": 10,
         "displacement_mm": 5.0},
    ]  # fmt: skip
    m = metrics_of(rows)
    assert m["crashes"] == 1.0 and m["cut_resume_max_ms"] == 7.0
    assert m["displacement_max_mm"] == 0.2 and m["fuzz_messages"] == 20.0
    assert m["own_identity_fuzz_displacement_mm"] == 5.0
    assert m["fuzz_missed_per_s_during"] == 3.0
    text = "\n".join(markdown_lines({"rows": rows}))
    assert "| cut 1 s | True |" in text and "identity): 10 messages" in text


def test_still_path_and_rss(tmp_path) -> None:  # type: ignore[no-untyped-def]
    path = CsvPath.load(write_still_csv(tmp_path / "s.csv", 30.0))
    assert path.duration_s == 30.0
    import os

    assert (rss_mb(os.getpid()) or 0) > 1.0
    assert rss_mb(2**22 + 12345) is None


def test_faults_suite_is_registered() -> None:
    res = CliRunner().invoke(app, ["faults", "--help"])
    assert res.exit_code == 0 and "--fuzz-rate" in res.output
    res = CliRunner().invoke(app, ["faults", "--only", "nope"])
    assert res.exit_code != 0


def test_implausible_samples_carry_the_operators_identity_just_ahead() -> None:
    keys = Keys("faults")
    base = OperatorSample(
        4242, 1000, 5_000 * MS, (0.3, 0.0, 0.2), (0.0, 0.0, 0.0, 1.0), (0.0,) * 3, (0.0,) * 3,
        0, True, (ObjectState(1, 2, (0.4, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)),),
    )  # fmt: skip
    f = _fuzzer({keys.operator_kinematics: collections.deque([encode_operator(base)])})
    gate_rejects = 0
    for _ in range(200):
        s = decode_operator(f._implausible(keys.operator_kinematics))
        ahead = s.seq - base.seq
        assert s.session_tag == 4242 and 1 <= ahead < 2000 and s.engaged
        assert s.send_ns == base.send_ns + ahead * MS
        gate = PlausibilityGate(PlausibilityConfig())
        assert gate.check(base.ee_position_m, base.send_ns, base.send_ns) is None
        objs = [(o.object_id, o.position_m) for o in s.objects]
        gate_rejects += gate.check(s.ee_position_m, s.send_ns, s.send_ns, objects=objs) is not None
    assert gate_rejects > 80  # most are caught by physics (the rest: force, a small jump)
    # off the operator's kinematic key it is a mutated message, not a well-formed one
    assert f._implausible(keys.remote_control) != b""


def test_spoofs_claim_the_other_role_too() -> None:
    keys = Keys("faults")
    f = _fuzzer({})
    on_op_key = [f._spoofed(keys.operator_kinematics) for _ in range(300)]
    remote_like = 0
    for data in on_op_key:
        try:
            decode_operator(data)
        except Exception:
            decode_remote(data)  # a remote sample on the operator's key
            remote_like += 1
    assert 50 < remote_like < 150


def test_router_displacement_is_from_where_the_robot_was_before() -> None:
    before = [(t * MS, False, 0.1 + 0.0001 * (t % 2), 0.0, 0.3) for t in range(1000)]
    # nothing seen during the outage; afterwards the robot is 5 mm away
    after = [(t * MS, False, 0.105, 0.0, 0.3) for t in range(3000, 3500)]
    # 5 mm from the mean position before, less its 0.05 mm spread around that mean
    assert displacement_from_before_mm(before + after, 1000 * MS, 3500 * MS) == 4.9
    still = [(t * MS, False, 0.1, 0.0, 0.3) for t in range(3000, 3500)]
    assert displacement_from_before_mm(before + still, 1000 * MS, 3500 * MS) == 0.0
    assert displacement_from_before_mm(after, 1000 * MS, 3500 * MS) is None


def test_speed_and_workspace_of_the_end_effector() -> None:
    # 0.1 m/s along x, with 0.05 mm of 1 ms jitter that would read 0.1 m/s more per step
    rem = [(t * MS, False, 1e-4 * t + 5e-5 * (t % 2), 0.0, 0.2) for t in range(1000)]
    v = ee_speed_max_m_s(rem, 0, 999 * MS)
    assert v is not None and abs(v - 0.1) < 0.01
    assert ee_speed_max_m_s(rem[:5], 0, 999 * MS) is None  # nothing 20 ms apart
    out = [*rem[:10], (20 * MS, False, 1.6, 0.0, 0.2)]
    assert outside_workspace(out, 0, 999 * MS, (-1.5, -1.5, -0.5), (1.5, 1.5, 2.0)) == 1


def test_soak_growth_slope_and_minutes() -> None:
    pts = [(10.0 * k, 100.0 + (0.5 * k if k >= 6 else 3.0 * k)) for k in range(61)]  # 10 min
    g = soak_growth(pts, 60.0, "remote")
    assert g["remote_growth_mb"] == 27.0 and g["remote_slope_mb_per_min"] == 3.0
    minutes = g["remote_rss_per_minute_mb"]
    assert isinstance(minutes, list) and len(minutes) == 11 and minutes[1] == 103.0
    assert soak_growth([], 60.0, "operator")["operator_growth_mb"] is None


def test_metrics_of_router_own_identity_and_soak_rows() -> None:
    rows = [
        {"case": "router restart (0 s down)", "survived": True, "remote_resume_ms": 300.0,
         "router_down_s": 0.0, "remote_outage_ms": 262.0, "operator_outage_ms": 261.0,
         "operator_resume_ms": 280.0, "remote_hold_ms": 100.5, "displacement_mm": 0.0},
        {"case": "router restart (10 s down)", "survived": True, "remote_resume_ms": None,
         "router_down_s": 10.0, "remote_outage_ms": 10400.0,
         "operator_resume_ms": 200.0, "displacement_mm": 0.0},
        {"case": "fuzz 5 msgs (random+spoofed)", "survived": True, "displacement_mm": 0.0,
         "ee_speed_max_m_s": 0.001, "ee_speed_limit_m_s": 0.25, "ee_outside_workspace": 0},
        {"case": "fuzz 5 msgs (mutated+replayed+implausible)", "survived": True,
         "displacement_mm": 12.0, "ee_speed_max_m_s": 0.2, "tool_speed_max_m_s": 0.19,
         "ee_speed_limit_m_s": 0.25,
         "ee_outside_workspace": 0},
        {"case": "soak 600 s", "survived": True, "remote_growth_mb": 1.5,
         "remote_slope_mb_per_min": 0.1, "operator_growth_mb": 20.0,
         "operator_slope_mb_per_min": 2.3, "operator_growth_net_of_ink_mb": 0.4,
         "remote_rss_per_minute_mb": [100.0, 101.0], "operator_rss_per_minute_mb": [90.0, None]},
    ]  # fmt: skip
    m = metrics_of(rows)
    assert m["router_resume_max_ms"] == float("inf")  # one never resumed
    assert m["router_at_once_outage_max_ms"] == 262.0  # the restart at once only
    assert m["router_hold_max_ms"] == 100.5 and m["displacement_max_mm"] == 0.0
    assert m["foreign_fuzz_displacement_mm"] == 0.0
    assert m["own_identity_fuzz_displacement_mm"] == 12.0
    assert m["own_identity_ee_speed_max_m_s"] == 0.2 and m["fuzz_ee_outside_workspace"] == 0
    assert m["own_identity_tool_speed_max_m_s"] == 0.19
    assert m["soak_operator_slope_mb_per_min"] == 2.3 and m["soak_remote_growth_mb"] == 1.5
    text = "\n".join(markdown_lines({"rows": rows}))
    assert "Router restart (0.0 s down" in text
    assert "| operator RSS MB | 90.0 | - |" in text and "inside the operator's identity" in text


def test_probe_status_max_covers_the_window_and_the_status_after_it() -> None:
    """The robot-side tool speed comes from the remote's Status messages: each carries the
    fastest speed of the period before it, so the window's own ones and the next count."""
    import threading

    from bench.faults import Probe

    probe = object.__new__(Probe)  # the reading side only: no Zenoh session
    probe._lock = threading.Lock()
    probe.rem_status = [
        (5, {"tool_speed_max_m_s": 0.9}),  # before the window
        (10, {"tool_speed_max_m_s": 0.1}),
        (20, {"tool_speed_max_m_s": 0.2, "other": 1.0}),
        (30, {"tool_speed_max_m_s": 0.15}),  # the first after: covers the window's end
        (40, {"tool_speed_max_m_s": 0.8}),  # later still: not counted
    ]
    assert probe.status_max("tool_speed_max_m_s", 10, 25) == 0.2
    assert probe.status_max("tool_speed_max_m_s", 21, 25) == 0.15
    assert probe.status_max("missing", 0, 100) is None
