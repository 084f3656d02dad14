"""Jitter distributions and delay traces against their statistics (seeded)."""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import pytest

from netem.config import JitterConfig
from netem.delay import DelayTrace, JitterSampler, read_delay_trace, read_table_file
from shared.errors import ProfileError

N = 100_000


def _draw(cfg: JitterConfig, seed: int = 1, n: int = N) -> np.ndarray:
    s = JitterSampler(cfg, random.Random(seed))
    return np.array([s.sample_ms() for _ in range(n)])


@pytest.mark.parametrize("dist", ["normal", "pareto", "paretonormal"])
def test_standardised_mean_and_sigma(dist: str) -> None:
    x = _draw(JitterConfig(jitter_ms=2.0, distribution=dist))  # type: ignore[arg-type]
    # mean within 0.05 ms (≈ 7 SE for σ = 2 ms); σ within 8 % (heavy Pareto tail)
    assert abs(x.mean()) < 0.05
    assert x.std() == pytest.approx(2.0, rel=0.08)


def test_uniform_is_plus_minus_jitter() -> None:
    x = _draw(JitterConfig(jitter_ms=3.0, distribution="uniform"))
    assert x.min() >= -3.0 and x.max() <= 3.0
    assert x.std() == pytest.approx(3.0 / 3**0.5, rel=0.02)
    assert np.percentile(x, 25) == pytest.approx(-1.5, abs=0.05)


def test_pareto_is_right_skewed_with_known_quantiles() -> None:
    x = _draw(JitterConfig(jitter_ms=1.0, distribution="pareto"))
    # α = 3: standardised min −0.577, median −0.277, p99 +3.61
    assert x.min() >= -0.578
    assert np.percentile(x, 50) == pytest.approx(-0.277, abs=0.01)
    assert np.percentile(x, 99) == pytest.approx(3.61, rel=0.05)
    assert np.percentile(x, 99) - x.mean() > 2 * (x.mean() - np.percentile(x, 1))


def test_correlation_keeps_the_marginal_and_correlates() -> None:
    cfg = JitterConfig(jitter_ms=1.0, distribution="normal", correlation_pct=80.0)
    x = _draw(cfg)
    lag1 = np.corrcoef(x[:-1], x[1:])[0, 1]
    assert lag1 == pytest.approx(0.8, abs=0.02)
    assert x.std() == pytest.approx(1.0, rel=0.05)


def test_empirical_table_reproduces_its_quantiles() -> None:
    samples = tuple(float(v) for v in [0, 0, 0, 1, 1, 2, 3, 5, 8, 20])
    x = _draw(JitterConfig(jitter_ms=1.0, distribution="table", table=samples))
    assert abs(x.mean()) < 0.05
    assert x.std() == pytest.approx(1.0, rel=0.1)
    assert x.max() <= max((np.array(samples) - np.mean(samples)) / np.std(samples)) + 1e-9


def test_table_file_netem_dist_format(tmp_path: Path) -> None:
    f = tmp_path / "t.dist"
    f.write_text("# netem style\n-8192 0 8192\n16384\n")
    assert read_table_file(f) == [-1.0, 0.0, 1.0, 2.0]
    bad = tmp_path / "bad.dist"
    bad.write_text("1 2 x\n")
    with pytest.raises(ProfileError, match="line 1: 'x'"):
        read_table_file(bad)


def test_per_packet_delay_trace_wraps() -> None:
    tr = DelayTrace([1.0, 2.0, 3.0])
    assert [tr.delay_ms(i) for i in range(7)] == [1, 2, 3, 1, 2, 3, 1]


def test_time_indexed_delay_trace(tmp_path: Path) -> None:
    f = tmp_path / "d.csv"
    f.write_text("time_ms,delay_ms\n0,5\n100,50\n200,5\n")
    tr = read_delay_trace(f)
    ms = 1_000_000
    t0 = 10 * ms
    got = [tr.delay_ms(t0 + k * ms) for k in (0, 99, 100, 150, 199, 200, 250, 300)]
    assert got == [5, 5, 50, 50, 50, 5, 5, 50]  # period 200 ms: 250 ≡ 50, 300 ≡ 100


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("delay_ms\n1\nabc\n", "line 3"),
        ("", "no rows"),
        ("1,2,3\n", "column"),
        ("time_ms,delay_ms\n0,1\n5,-1\n", "negative"),
    ],
)
def test_unparsable_delay_trace(tmp_path: Path, text: str, match: str) -> None:
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(ProfileError, match=match):
        read_delay_trace(f)


def test_max_ms_clips_only_the_tail() -> None:
    free = _draw(JitterConfig(jitter_ms=1.0, distribution="pareto"))
    clipped = _draw(JitterConfig(jitter_ms=1.0, distribution="pareto", max_ms=5.0))
    # the same draws, the few above 5 ms set to 5 ms: p99 stays, and the mean drops by
    # E[(X − 5σ)+] = x⁻²/2 in units of x_m with x = 5·0.866 + 1.5 = 5.83: 0.017 σ
    assert free.max() > 5.0 and clipped.max() == 5.0
    assert np.array_equal(clipped, np.minimum(free, 5.0))
    assert np.percentile(clipped, 99) == np.percentile(free, 99)
    assert free.mean() - clipped.mean() == pytest.approx(0.017, abs=0.005)


def test_max_ms_must_be_positive() -> None:
    with pytest.raises(ValueError, match="max_ms"):
        JitterConfig(jitter_ms=1.0, max_ms=0.0)
