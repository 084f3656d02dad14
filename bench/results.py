"""Benchmark result files (spec 08): one JSON object per ``teleop-bench SUITE --json FILE``."""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import subprocess
import sys
from collections.abc import Iterable, Mapping, Sequence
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
