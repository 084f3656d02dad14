"""The logging-overhead benchmark runs both cores and really logs (short run)."""

from __future__ import annotations

from pathlib import Path

from bench.rerun import measure


def test_short_measure_logs_both_domains_and_reports_spec08_metrics(tmp_path: Path) -> None:
    rrd = tmp_path / "bench.rrd"
    m = measure(1, 1.5, rrd)
    assert m["period_p99_ms_logging_on"] > 0 and m["period_p99_ms_logging_off"] > 0
    assert m["items_logged"] > 10
    assert m["items_dropped"] == 0
    assert m["process_cpu_pct_logging_on"] > 0 and m["worker_cpu_pct_logging_on"] > 0
    assert rrd.exists() and rrd.stat().st_size > 1000
