"""The wire codec benchmark: every message kind beside bare msgpack, the kinematic samples on
their own, registered as ``teleop-bench wire`` (short runs, no timing bounds)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from typer.testing import CliRunner

from bench.cli import app
from bench.wire import KINEMATIC, MESSAGES, Case, calibrate, measure, summarise
from shared.errors import ConfigError


def test_a_quick_run_has_a_row_per_kind_with_finite_positive_ratios_and_writes_json(
    tmp_path: Path,
) -> None:
    out = tmp_path / "wire.json"
    args = ["wire", "--quick", "--repeats", "3", "--batch-ms", "0.1", "--json", str(out)]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    data = json.loads(out.read_text())
    assert data["suite"] == "wire" and data["quick"] is True
    assert data["params"]["repeats"] == 3
    rows = {r["kind"]: r for r in data["rows"]}
    assert list(rows) == [*MESSAGES, *KINEMATIC]
    for kind in MESSAGES:
        row = rows[kind]
        assert row["group"] == "message" and row["bytes"] > 0
        assert row["same_bytes"] is True  # bare packb writes back exactly our bytes
        for op in ("encode", "decode"):
            ratio = row[f"{op}_ratio"]
            assert math.isfinite(ratio) and ratio > 0, (kind, op, ratio)
            assert 0 < row[f"{op}_p50_us"] <= row[f"{op}_p99_us"]
            assert 0 < row[f"bare_{op}_p50_us"] <= row[f"bare_{op}_p99_us"]
    for kind in KINEMATIC:
        row = rows[kind]
        assert row["group"] == "kinematic" and "encode_ratio" not in row
        assert row["encode_p50_us"] > 0 and row["decode_p50_us"] > 0
    assert data["metrics"]["message_kinds"] == len(MESSAGES)
    assert data["metrics"]["remote_1obj_decode_p50_us"] > 0
    assert all(v is not None and v > 0 for v in data["metrics"].values())
    assert "SceneSnapshot (10 obj, 1 mesh)" in res.output


def test_the_ratios_are_ours_over_bare_msgpack_at_p50() -> None:
    def nothing() -> None:
        return None

    msg = Case("M", "message", dict.fromkeys(("encode", "bare_encode"), nothing), 10, True)
    kin = Case("K", "kinematic", {"encode": nothing, "decode": nothing}, 64, slug="k")
    per_call_ns = {
        ("M", "encode"): [3000.0, 4000.0, 5000.0],
        ("M", "bare_encode"): [1000.0, 2000.0, 9000.0],
        ("K", "encode"): [500.0],
        ("K", "decode"): [700.0],
    }
    metrics, rows = summarise([msg, kin], per_call_ns)
    m, k = rows
    assert (m["encode_p50_us"], m["bare_encode_p50_us"]) == (4.0, 2.0)
    assert m["encode_ratio"] == 2.0 and "decode_ratio" not in m
    assert m["same_bytes"] is True
    assert (k["encode_p50_us"], k["decode_p50_us"]) == (0.5, 0.7) and "same_bytes" not in k
    assert metrics["encode_ratio_median"] == metrics["encode_ratio_max"] == 2.0
    assert math.isnan(metrics["decode_ratio_median"])  # no decode timed for the message
    assert (metrics["k_encode_p50_us"], metrics["k_decode_p50_us"]) == (0.5, 0.7)


def test_calibration_sizes_a_batch_of_at_least_one_call() -> None:
    assert calibrate(lambda: None, 10_000) >= 1


@pytest.mark.parametrize(("repeats", "batch_ms"), [(0, 1.0), (1, 0.0), (1, -1.0)])
def test_bad_run_lengths_are_refused_quoting_the_value(repeats: int, batch_ms: float) -> None:
    with pytest.raises(ConfigError, match="got"):
        measure(repeats, batch_ms, kinds=[])
