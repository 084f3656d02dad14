"""E5: loops against the published perception limits, on loops results with known figures."""

from __future__ import annotations

from bench.perception import markdown_lines, perception_budget


def _holds(rows: list[dict], loop: str, limit_ms: float, figure: str, profile: str | None = None):  # type: ignore[type-arg,no-untyped-def]
    (r,) = [
        r
        for r in rows
        if r["loop"] == loop
        and r["limit_ms"] == limit_ms
        and r["figure"] == figure
        and (profile is None or r["profile"] == profile)
    ]
    return r["holds"], r["value_ms"]


def test_force_and_motion_to_pixel_limits_hold_or_not_as_the_figures_say() -> None:
    metrics = {
        "loop_a_p50_ms": 0.2,
        "loop_a_p99_ms": 12.0,  # perceived (> 9) but not hindering (≤ 16)
        "loop_b_mean_ms": 8.0,
        "loop_b_p50_ms": 7.0,
        "loop_b_p99_ms": 40.0,
    }
    rows = perception_budget(metrics, {"ideal": 0.0, "5g-dual": 120.0})
    assert _holds(rows, "A", 9.0, "p50") == (True, 0.2)
    assert _holds(rows, "A", 9.0, "p99") == (False, 12.0)
    assert _holds(rows, "A", 16.0, "p99") == (True, 12.0)
    assert _holds(rows, "A", 9.0, "mean") == (None, None)  # missing, not assumed
    assert _holds(rows, "B", 133.0, "p99", "ideal") == (True, 40.0)
    assert _holds(rows, "B", 133.0, "p99", "5g-dual") == (False, 160.0)
    assert _holds(rows, "B", 208.0, "p99", "5g-dual") == (True, 160.0)


def test_report_section_counts_what_holds_and_what_is_missing() -> None:
    lines = markdown_lines({"loop_a_p99_ms": 20.0, "loop_b_p50_ms": 7.0})
    text = "\n".join(lines)
    assert "20.00 ms **exceeds**" in text and "7.00 ms holds" in text and "missing" in text
    assert "3 of 5 measured checks hold; 10 figures missing" in text


def test_report_renders_the_e4_and_e5_sections_from_json(tmp_path) -> None:  # type: ignore[no-untyped-def]
    import json

    from bench.report import extra_sections, netem_added_rtt_ms

    results = tmp_path / "results"
    results.mkdir()
    (results / "netem.json").write_text(
        json.dumps({"rows": [{"profile": "5g-dual", "size_bytes": 64, "rtt_p50_ms": 21.0}]})
    )
    assert netem_added_rtt_ms(results) == {"5g-dual": 21.0}
    e5 = extra_sections("loops", {"metrics": {"loop_b_p50_ms": 7.0}}, results)
    assert e5[0] == "## E5: perception budget" and any("28.00 ms holds" in x for x in e5)
    row = {
        "mode": "sim",
        "network_delay_ms": 0.0,
        "cmd_jerk_max_m_s3": 1.0,
        "baseline": "algorithm",
    }
    e4 = extra_sections("drawing", {"rows": [row]}, results)
    assert e4[0] == "## E4: robot command smoothness"
    assert extra_sections("drawing", {"rows": []}, results) == []
