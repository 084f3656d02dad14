"""Scoring a drawing (spec 02 "How to score a drawing", spec 07).

Real ink (marker tip in contact with the real board) is expressed in the real board's own frame;
the operator's virtual ink (proxy contact with the twin board) in the twin board's frame. The
algorithm's promise is that the two coincide, so errors are real ink against virtual ink; only
``pattern_error_mm`` compares real ink with the nominal pattern.

All inputs are 2-D points in metres (board-plane x, y), ordered in time. Ink is a sequence of
dense samples (1 kHz); a jump larger than ``gap_m`` between consecutive samples is a pen lift and
does not count as drawn length.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial import cKDTree

COVER_RADIUS_M = 0.002


@dataclass(frozen=True, slots=True)
class DrawingScore:
    mean_error_mm: float
    max_error_mm: float
    coverage_2mm_pct: float
    false_contact_mm: float
    lost_contact_mm: float
    pattern_error_mm: float
    force_mean_n: float
    force_peak_n: float
    real_ink_mm: float
    virtual_ink_mm: float

    def as_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}


def _as_points(points: np.ndarray) -> np.ndarray:
    arr = np.asarray(points, dtype=float).reshape(-1, 2)
    return arr[np.isfinite(arr).all(axis=1)]


def segment_lengths(points: np.ndarray, gap_m: float) -> np.ndarray:
    """Length of each segment between consecutive samples; pen lifts (> gap_m) count zero."""
    pts = _as_points(points)
    if len(pts) < 2:
        return np.zeros(0)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    seg[seg > gap_m] = 0.0
    return seg


def densify(
    polyline: np.ndarray, step_m: float = 0.0002, gap_m: float | None = 0.005
) -> np.ndarray:
    """Resample a polyline so no two neighbours of a stroke are farther than ``step_m``.

    Strokes are separated by NaN rows, and also (for sampled ink) by jumps longer than
    ``gap_m``; ``gap_m=None`` makes every finite segment part of a stroke (a sparse pattern
    given by its corners)."""
    arr = np.asarray(polyline, dtype=float).reshape(-1, 2)
    if len(arr) < 2:
        return _as_points(arr)
    out = []
    for a, b in zip(arr[:-1], arr[1:], strict=True):
        if not np.isfinite(a).all():
            continue
        out.append(a[None, :])
        if not np.isfinite(b).all():
            continue
        length = float(np.linalg.norm(b - a))
        if (gap_m is not None and length > gap_m) or length <= step_m:
            continue
        n = int(np.ceil(length / step_m))
        t = np.linspace(0.0, 1.0, n + 1)[1:-1, None]
        out.append(a + t * (b - a))
    if np.isfinite(arr[-1]).all():
        out.append(arr[-1][None, :])
    return np.concatenate(out) if out else np.zeros((0, 2))


def _distances(from_pts: np.ndarray, to_pts: np.ndarray) -> np.ndarray:
    if len(from_pts) == 0:
        return np.zeros(0)
    if len(to_pts) == 0:
        return np.full(len(from_pts), np.inf)
    dist, _ = cKDTree(to_pts).query(from_pts, k=1)
    return np.asarray(dist, dtype=float)


def _length_where(points: np.ndarray, bad: np.ndarray, gap_m: float) -> float:
    """Drawn length of the segments whose both ends are flagged ``bad``."""
    seg = segment_lengths(points, gap_m)
    if seg.size == 0:
        return 0.0
    both = bad[:-1] & bad[1:]
    return float(seg[both].sum())


def score_drawing(
    real_ink: np.ndarray,
    virtual_ink: np.ndarray,
    pattern: np.ndarray,
    forces_n: np.ndarray | None = None,
    *,
    gap_m: float = 0.005,
    cover_radius_m: float = COVER_RADIUS_M,
) -> DrawingScore:
    """Score real ink against virtual ink (and the nominal pattern).

    ``pattern`` is the nominal pen-down polyline, strokes separated by NaN rows; it is
    densified before distances are taken, so corner points are enough.
    """
    real = _as_points(real_ink)
    virtual = _as_points(virtual_ink)
    reference = densify(pattern, gap_m=None)
    virtual_dense = densify(virtual, gap_m=gap_m)

    err = _distances(real, virtual_dense)
    back = _distances(virtual, densify(real, gap_m=gap_m))
    pattern_err = _distances(real, reference)

    forces = np.zeros(0) if forces_n is None else np.asarray(forces_n, dtype=float).ravel()
    forces = forces[np.isfinite(forces)]
    nan = float("nan")
    virtual_len = float(segment_lengths(virtual, gap_m).sum())
    covered = back <= cover_radius_m
    if virtual_len > 0:
        coverage = 100.0 * (virtual_len - _length_where(virtual, ~covered, gap_m)) / virtual_len
    else:
        coverage = nan
    return DrawingScore(
        mean_error_mm=float(err.mean() * 1e3) if err.size else nan,
        max_error_mm=float(err.max() * 1e3) if err.size else nan,
        coverage_2mm_pct=coverage,
        false_contact_mm=_length_where(real, err > cover_radius_m, gap_m) * 1e3,
        lost_contact_mm=_length_where(virtual, ~covered, gap_m) * 1e3,
        pattern_error_mm=float(pattern_err.mean() * 1e3) if pattern_err.size else nan,
        force_mean_n=float(forces.mean()) if forces.size else nan,
        force_peak_n=float(forces.max()) if forces.size else nan,
        real_ink_mm=float(segment_lengths(real, gap_m).sum() * 1e3),
        virtual_ink_mm=virtual_len * 1e3,
    )
