"""bench.transport: chunking, targets, and one very short real run across two processes."""

from __future__ import annotations

import pytest

from bench.transport import Params, check_targets, mesh_chunks, mesh_payload, run


def test_mesh_chunks_cover_every_byte_once() -> None:
    data = mesh_payload(100_001)
    chunks = mesh_chunks(3, data, 4096)
    assert len(chunks) == 25
    assert b"".join(c[12:] for c in chunks) == data
    assert all(int.from_bytes(c[:4], "little") == 3 for c in chunks)
    assert len(mesh_chunks(0, data, 0)) == 1


def test_check_targets_reports_missed() -> None:
    lines = check_targets({"zenoh_over_udp_p50_ratio": 3.2, "burst_mesh_bytes_lost": 0.0})
    assert lines[0].startswith("MISSED") and "3.2" in lines[0]
    assert any(line.startswith("met") and "burst_mesh_bytes_lost" in line for line in lines)


@pytest.mark.integration
def test_short_run_produces_every_spec08_metric() -> None:
    params = Params(duration_s=0.6, mesh_bytes=300_000, mesh_interval_s=0.2, warmup_s=0.1)
    result = run(params, quick=True)
    m = result["metrics"]
    assert result["suite"] == "transport"
    for key in (
        "zenoh_oneway_p50_us",
        "zenoh_oneway_p99_us",
        "zenoh_oneway_p999_us",
        "zenoh_loss_pct",
        "udp_oneway_p50_us",
        "udp_oneway_p99_us",
        "udp_oneway_p999_us",
        "udp_loss_pct",
        "zenoh_burst_oneway_p99_us",
        "burst_mesh_bytes_lost",
        "sample_bytes_1obj",
        "sample_bytes_10obj",
        "codec_roundtrip_us",
    ):
        assert key in m
    assert m["burst_mesh_bytes_lost"] == 0
    assert m["sample_bytes_1obj"] <= 64
    assert m["zenoh_loss_pct"] < 50 and m["udp_loss_pct"] < 50  # generous: shared CPUs
    assert 0 < m["zenoh_oneway_p50_us"] < 100_000
