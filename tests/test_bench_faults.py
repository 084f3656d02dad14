"""teleop-bench faults: the pure parts (state disagreement, displacement, the fuzzer's
messages, metrics and Markdown) without daemons, and the suite's registration."""

from __future__ import annotations

import collections
import random

from typer.testing import CliRunner

from bench.cli import app
from bench.faults import (
    Fuzzer,
    FuzzStats,
    disagreement_ms,
    displacement_mm,
    flagged_ms,
    markdown_lines,
    metrics_of,
    rss_mb,
    write_still_csv,
)
from operator_daemon.patterns import CsvPath
from shared.keys import Keys
from shared.wire.kinematic import decode_operator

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
    assert "| cut 1 s | True |" in text and "Fuzz: 10 messages" in text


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
