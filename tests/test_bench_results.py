"""Honest reporting helpers (bench/results.py) and the report's clean-tree rule, on synthetic
inputs with known answers."""

from __future__ import annotations

import math
import subprocess
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from bench import report as report_mod
from bench.cli import app
from bench.results import below_noise, bootstrap_ci, noise_note


def test_the_bootstrap_interval_of_a_mean_covers_it_and_shrinks_with_n() -> None:
    rng = np.random.default_rng(1)
    small = rng.normal(5.0, 1.0, 50)
    large = rng.normal(5.0, 1.0, 5000)
    lo_s, hi_s = bootstrap_ci(small)
    lo_l, hi_l = bootstrap_ci(large)
    assert lo_s < 5.0 < hi_s and lo_l < 5.0 < hi_l
    assert (hi_l - lo_l) < (hi_s - lo_s) / 5  # ~ 1/√n: 10× narrower for 100× the samples


def test_a_difference_of_quantiles_smaller_than_the_noise_is_flagged() -> None:
    rng = np.random.default_rng(2)
    a = rng.exponential(1.0, 2000)
    b = rng.exponential(1.0, 2000)  # same distribution: the p99 difference is noise
    p99 = lambda x: float(np.percentile(x, 99))  # noqa: E731
    ci = bootstrap_ci(a, p99, other=b, resamples=300)
    assert below_noise(ci)
    assert "below the noise" in noise_note(p99(a) - p99(b), ci, "ms")
    shifted = bootstrap_ci(a + 2.0, p99, other=b, resamples=300)  # a real 2-unit shift
    assert not below_noise(shifted)
    assert shifted[0] > 0.5


def test_nan_intervals_count_as_noise_and_empty_input_gives_nan() -> None:
    assert below_noise((math.nan, 1.0))
    assert all(math.isnan(v) for v in bootstrap_ci([]))
    with pytest.raises(ValueError, match=r"got 1\.5"):
        bootstrap_ci([1.0], confidence=1.5)


def test_the_report_refuses_a_dirty_tree_unless_allowed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(report_mod, "git_dirty_paths", lambda exclude=(): ["bench/x.py"])
    monkeypatch.setattr(report_mod, "git_commit", lambda: "a" * 40)
    res = CliRunner().invoke(app, ["report", "--docs", str(tmp_path), "--from-json"])
    assert res.exit_code == 1
    assert "dirty tree" in res.output and "bench/x.py" in res.output
    assert not (tmp_path / "RESULTS.md").exists()
    res = CliRunner().invoke(
        app, ["report", "--docs", str(tmp_path), "--from-json", "--allow-dirty"]
    )
    assert res.exit_code == 0, res.output
    text = (tmp_path / "RESULTS.md").read_text()
    assert "DEVELOPMENT REPORT" in text and "`bench/x.py`" in text and "a" * 40 in text


def test_a_clean_tree_report_states_its_commit(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(report_mod, "git_dirty_paths", lambda exclude=(): [])
    monkeypatch.setattr(report_mod, "git_commit", lambda: "b" * 40)
    res = CliRunner().invoke(app, ["report", "--docs", str(tmp_path), "--from-json"])
    assert res.exit_code == 0, res.output
    text = (tmp_path / "RESULTS.md").read_text()
    assert f"Generated from commit `{'b' * 40}` (clean tree)." in text
    assert "DEVELOPMENT" not in text


def test_dirty_paths_sees_an_untracked_file_and_skips_the_docs_dir(tmp_path: Path) -> None:
    from bench.results import git_dirty_paths

    root = Path(
        subprocess.run(
            ["git", "rev-parse", "--show-toplevel"],
            capture_output=True,
            text=True,
            check=True,
            cwd=Path(report_mod.__file__).parent,
        ).stdout.strip()
    )
    probe = root / "docs" / "results" / "zz_probe_untracked.json"
    if not probe.parent.exists():
        pytest.skip("no docs/results in this checkout")
    probe.write_text("{}")
    try:
        listed = git_dirty_paths() or []
        skipped = git_dirty_paths(exclude=[root / "docs"]) or []
    finally:
        probe.unlink()
    assert "docs/results/zz_probe_untracked.json" in listed
    assert not any(p.startswith("docs/") for p in skipped)


def test_netem_flags_an_added_p99_inside_its_noise() -> None:
    from bench.netem import added_noise_metrics

    rng = np.random.default_rng(3)
    direct = rng.normal(0.1, 0.02, 3000)
    same = rng.normal(0.1, 0.02, 3000)  # the proxy adds nothing: −6 µs is noise
    m = added_noise_metrics(direct, same)
    assert m["ideal_added_p99_below_noise"] == 1.0
    assert m["ideal_added_p99_ci_lo_us"] < 0 < m["ideal_added_p99_ci_hi_us"]
    slower = added_noise_metrics(direct, same + 0.05)  # +50 µs everywhere
    assert slower["ideal_added_p50_below_noise"] == 0.0
    assert 40 < slower["ideal_added_p50_ci_lo_us"] < 50 < slower["ideal_added_p50_ci_hi_us"] < 60


def test_the_report_says_a_target_figure_is_below_the_noise() -> None:
    metrics = {
        "ideal_added_p99_us": -6.0,
        "ideal_added_p99_ci_lo_us": -40.0,
        "ideal_added_p99_ci_hi_us": 30.0,
        "ideal_added_p99_below_noise": 1.0,
        "ideal_added_p50_us": 20.0,
        "ideal_added_p50_ci_lo_us": 15.0,
        "ideal_added_p50_ci_hi_us": 25.0,
        "ideal_added_p50_below_noise": 0.0,
    }
    lines = report_mod._check(metrics, "netem")
    p99 = next(line for line in lines if "p99" in line)
    p50 = next(line for line in lines if "p50" in line)
    assert "below the noise" in p99 and "[-40, 30] us" in p99
    assert "below the noise" not in p50 and "[15, 25] us" in p50
