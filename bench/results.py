"""Benchmark result files (spec 08): one JSON object per ``teleop-bench SUITE --json FILE``."""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import platform
import subprocess
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

VERSION = 1


def git_commit() -> str | None:
    """The current commit's sha, or None outside a git checkout."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            cwd=Path(__file__).resolve().parent,
            timeout=5,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def git_dirty_paths(exclude: Sequence[Path] = ()) -> list[str] | None:
    """Paths with uncommitted changes (modified, staged or untracked), relative to the
    repository root, except those under ``exclude``; None outside a git checkout."""
    here = Path(__file__).resolve().parent
    try:
        root = subprocess.run(
            ["git", "rev-parse", "--show-toplevel"],
            capture_output=True,
            text=True,
            check=True,
            cwd=here,
            timeout=5,
        ).stdout.strip()
        out = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=all"],
            capture_output=True,
            text=True,
            check=True,
            cwd=root,
            timeout=30,
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    skip = []
    for e in exclude:
        try:
            skip.append(Path(e).resolve().relative_to(root).as_posix().rstrip("/") + "/")
        except ValueError:
            continue
    paths = []
    for line in out.splitlines():
        path = line[3:].split(" -> ")[-1].strip('"')
        if path and not any((path + "/").startswith(s) for s in skip):
            paths.append(path)
    return paths


def machine() -> dict[str, Any]:
    return {
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "processor": platform.machine(),
    }


def percentiles(
    values: Iterable[float], qs: Sequence[float] = (50, 95, 99, 99.9)
) -> dict[str, float]:
    """``{"p50": …, "p95": …}`` of ``values`` (NaN when empty)."""
    arr = np.asarray(list(values), dtype=float)
    out: dict[str, float] = {}
    for q in qs:
        name = f"p{q:g}".replace(".", "")
        out[name] = float(np.percentile(arr, q)) if arr.size else float("nan")
    return out


def make_result(
    suite: str,
    *,
    quick: bool,
    params: Mapping[str, Any],
    metrics: Mapping[str, float],
    rows: Sequence[Mapping[str, Any]] = (),
    started_at: _dt.datetime | None = None,
) -> dict[str, Any]:
    started = started_at or _dt.datetime.now(_dt.UTC)
    return {
        "suite": suite,
        "version": VERSION,
        "commit": git_commit(),
        "machine": machine(),
        "started_at": started.strftime("%Y-%m-%dT%H:%M:%SZ"),
        "quick": quick,
        "params": dict(params),
        "metrics": {k: _num(v) for k, v in metrics.items()},
        "rows": [dict(r) for r in rows],
    }


def _num(value: float) -> float | None:
    value = float(value)
    return None if value != value else round(value, 6)  # NaN is not JSON


def write_json(result: Mapping[str, Any], path: Path | None) -> None:
    if path is None:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2, sort_keys=False) + "\n")


def print_metrics(result: Mapping[str, Any], file: Any = None) -> None:
    """Plain table of the metrics, one per line."""
    out = file or sys.stdout
    print(f"# {result['suite']} (quick={result['quick']}, commit={result['commit']})", file=out)
    width = max((len(k) for k in result["metrics"]), default=10)
    for key, value in result["metrics"].items():
        print(f"{key:<{width}}  {value}", file=out)


def bootstrap_ci(
    values: Sequence[float] | np.ndarray,
    statistic: Callable[[np.ndarray], float] = np.mean,
    *,
    other: Sequence[float] | np.ndarray | None = None,
    confidence: float = 0.95,
    resamples: int = 1000,
    seed: int = 0,
) -> tuple[float, float]:
    """A percentile bootstrap interval of ``statistic(values)`` or, with ``other``, of
    ``statistic(values) − statistic(other)`` (each resampled on its own). NaN when empty."""
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    a = np.asarray(values, dtype=float)
    b = None if other is None else np.asarray(other, dtype=float)
    if a.size == 0 or (b is not None and b.size == 0):
        return math.nan, math.nan
    rng = np.random.default_rng(seed)
    stats = np.empty(resamples)
    for i in range(resamples):
        s = statistic(a[rng.integers(0, a.size, a.size)])
        if b is not None:
            s -= statistic(b[rng.integers(0, b.size, b.size)])
        stats[i] = s
    tail = 100.0 * (1.0 - confidence) / 2.0
    return float(np.percentile(stats, tail)), float(np.percentile(stats, 100.0 - tail))


def below_noise(interval: tuple[float, float], reference: float = 0.0) -> bool:
    """True when ``interval`` (e.g. a bootstrap CI of an effect, or the spread of repeated
    runs) contains ``reference``: the figure is smaller than its noise. A NaN bound counts as
    noise (nothing shows the effect is real)."""
    lo, hi = interval
    if math.isnan(lo) or math.isnan(hi):
        return True
    return lo <= reference <= hi


def noise_note(value: float, interval: tuple[float, float], unit: str = "") -> str:
    """``" (below the run-to-run noise: 95 % interval [lo, hi] unit)"`` when the interval
    contains 0, else ``" (95 % interval [lo, hi] unit)"``; for a report line."""
    lo, hi = interval
    u = f" {unit}" if unit else ""
    span = f"95 % interval [{lo:.3g}, {hi:.3g}]{u}"
    if below_noise(interval):
        return f" (below the noise: {span} contains 0)"
    return f" ({span})"
