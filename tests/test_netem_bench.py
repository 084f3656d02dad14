"""``teleop-bench netem`` helpers that need no processes (the suite itself is a benchmark)."""

from __future__ import annotations

import pytest

from bench.netem import PROFILES, TARGETS_MS, late_pct


def test_late_pct_counts_arrivals_after_a_higher_sequence_number() -> None:
    assert late_pct([0, 1, 2, 3]) == 0.0
    assert late_pct([0, 2, 1, 3]) == 25.0  # 1 came after 2
    assert late_pct([3, 0, 1, 2]) == 75.0  # all behind 3 (Zenoh would keep only 3)
    # warm-up sequence numbers are not counted, but a high one among them still counts
    assert late_pct([0, 5, 1, 6, 7], first=5) == 0.0
    assert late_pct([6, 5, 7], first=5) == pytest.approx(100 / 3)
    assert late_pct([]) == 0.0


def test_every_5g_profile_and_its_reorder_variant_has_a_target() -> None:
    for profile in PROFILES[1:]:
        base = profile.removesuffix("-reorder")
        factor = 2 if base == "5g-dual" else 1
        assert TARGETS_MS[(profile, 64)] == pytest.approx(factor * 10.6)
        assert TARGETS_MS[(profile, 1400)] == pytest.approx(factor * 16.1)
