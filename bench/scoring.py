"""Scoring a drawing (spec 02 "How to score a drawing", spec 07).

Real ink (marker tip in contact with the real board) is expressed in the real board's own frame;
the operator's virtual ink (proxy contact with the twin board) in the twin board's frame. The
algorithm's promise is that the two coincide, so errors are real ink against virtual ink; only
``pattern_error_mm`` compares real ink with the nominal pattern.

All inputs are 2-D points in metres (board-plane x, y), ordered in time. Ink is a sequence of
dense samples (1 kHz); a jump larger than ``gap_m`` between consecutive samples is a pen lift and
does not count as drawn length.

The nearest-neighbour error (``mean_error_mm``) cannot see an error *along* a stroke: ink
displaced along its own line lies on the virtual ink and scores zero, and a rigid shift of a
whole drawing by d scores less than d. The **paired error** (spec 07, :func:`paired_error`)
pairs each real-ink point with the virtual-ink point made from the same operator sample (the
operator sequence number both inks carry) and splits the difference into its component along
the virtual stroke (signed: positive means the real ink is ahead of the virtual ink, negative
behind it) and across it: a rigid shift by d scores d.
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
    paired_mean_error_mm: float = float("nan")
    paired_max_error_mm: float = float("nan")
    paired_p95_error_mm: float = float("nan")
    paired_within_2mm_pct: float = float("nan")
    along_mean_abs_mm: float = float("nan")
    along_bias_mm: float = float("nan")
    across_mean_abs_mm: float = float("nan")
    paired_pct: float = float("nan")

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


@dataclass(frozen=True, slots=True)
class PairedError:
    """Real ink minus the virtual ink of the same operator sample (module doc), in mm."""

    mean_mm: float
    max_mm: float
    p95_mm: float
    within_2mm_pct: float
    along_mean_abs_mm: float
    along_bias_mm: float
    across_mean_abs_mm: float
    paired_pct: float  # real-ink points whose operator sample drew virtual ink
    n: int


def _tangents(points: np.ndarray, gap_m: float) -> np.ndarray:
    """Unit direction of travel at each point of a time-ordered ink (central differences
    within a stroke; a pen lift longer than ``gap_m`` ends a stroke; zero where undefined)."""
    n = len(points)
    tan = np.zeros((n, 2))
    if n < 2:
        return tan
    d = np.diff(points, axis=0)
    seg_ok = np.linalg.norm(d, axis=1) <= gap_m
    fwd = np.zeros((n, 2))
    back = np.zeros((n, 2))
    fwd[:-1][seg_ok] = d[seg_ok]
    back[1:][seg_ok] = d[seg_ok]
    tan = fwd + back
    norm = np.linalg.norm(tan, axis=1)
    ok = norm > 1e-12
    tan[ok] /= norm[ok, None]
    tan[~ok] = 0.0
    return tan


def paired_error(
    real_ink: np.ndarray,
    real_seq: np.ndarray,
    virtual_ink: np.ndarray,
    virtual_seq: np.ndarray,
    *,
    gap_m: float = 0.005,
    cover_radius_m: float = COVER_RADIUS_M,
) -> PairedError:
    """Pair real-ink points with the virtual-ink point of the same operator sequence number.

    ``real_seq`` / ``virtual_seq`` hold one sequence number per point (negative: none). Real
    points whose sample drew no virtual ink are not paired (they are false contact, counted by
    :func:`score_drawing`); ``paired_pct`` says how many were. Along/across are taken in the
    virtual stroke's direction of travel at the paired point."""
    real = np.asarray(real_ink, dtype=float).reshape(-1, 2)
    virt = np.asarray(virtual_ink, dtype=float).reshape(-1, 2)
    rseq = np.asarray(real_seq, dtype=np.int64).ravel()
    vseq = np.asarray(virtual_seq, dtype=np.int64).ravel()
    if len(rseq) != len(real) or len(vseq) != len(virt):
        raise ValueError(
            f"one sequence number per ink point: real {len(real)} points / {len(rseq)} seqs, "
            f"virtual {len(virt)} points / {len(vseq)} seqs"
        )
    nan = float("nan")
    vfin = np.isfinite(virt).all(axis=1) & (vseq >= 0)
    virt, vseq = virt[vfin], vseq[vfin]
    tan = _tangents(virt, gap_m)
    rfin = np.isfinite(real).all(axis=1) & (rseq >= 0)
    real, rseq = real[rfin], rseq[rfin]
    if len(real) == 0 or len(virt) == 0:
        return PairedError(nan, nan, nan, nan, nan, nan, nan, 0.0 if len(real) else nan, 0)
    order = np.argsort(vseq, kind="stable")  # one virtual point per sample (the first)
    sorted_seq = vseq[order]
    k = np.clip(np.searchsorted(sorted_seq, rseq), 0, len(sorted_seq) - 1)
    hit = sorted_seq[k] == rseq
    idx = order[k[hit]]
    diff = real[hit] - virt[idx]
    t = tan[idx]
    along = diff[:, 0] * t[:, 0] + diff[:, 1] * t[:, 1]
    across = diff[:, 0] * t[:, 1] - diff[:, 1] * t[:, 0]
    dist = np.hypot(diff[:, 0], diff[:, 1])
    paired = 100.0 * float(hit.sum()) / len(real)
    if dist.size == 0:
        return PairedError(nan, nan, nan, nan, nan, nan, nan, paired, 0)
    has_dir = np.abs(t).sum(axis=1) > 0
    return PairedError(
        mean_mm=float(dist.mean() * 1e3),
        max_mm=float(dist.max() * 1e3),
        p95_mm=float(np.percentile(dist, 95) * 1e3),
        within_2mm_pct=100.0 * float((dist <= cover_radius_m).mean()),
        along_mean_abs_mm=float(np.abs(along[has_dir]).mean() * 1e3) if has_dir.any() else nan,
        along_bias_mm=float(along[has_dir].mean() * 1e3) if has_dir.any() else nan,
        across_mean_abs_mm=float(np.abs(across[has_dir]).mean() * 1e3) if has_dir.any() else nan,
        paired_pct=paired,
        n=int(dist.size),
    )


def score_drawing(
    real_ink: np.ndarray,
    virtual_ink: np.ndarray,
    pattern: np.ndarray,
    forces_n: np.ndarray | None = None,
    *,
    gap_m: float = 0.005,
    cover_radius_m: float = COVER_RADIUS_M,
    real_seq: np.ndarray | None = None,
    virtual_seq: np.ndarray | None = None,
) -> DrawingScore:
    """Score real ink against virtual ink (and the nominal pattern).

    ``pattern`` is the nominal pen-down polyline, strokes separated by NaN rows; it is
    densified before distances are taken, so corner points are enough. With both inks'
    operator sequence numbers (``real_seq``, ``virtual_seq``: one per point) the paired
    error is filled in too (:func:`paired_error`); without them its fields are NaN.
    """
    paired = None
    if real_seq is not None and virtual_seq is not None:
        paired = paired_error(
            real_ink, real_seq, virtual_ink, virtual_seq, gap_m=gap_m, cover_radius_m=cover_radius_m
        )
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
        **(
            {}
            if paired is None
            else {
                "paired_mean_error_mm": paired.mean_mm,
                "paired_max_error_mm": paired.max_mm,
                "paired_p95_error_mm": paired.p95_mm,
                "paired_within_2mm_pct": paired.within_2mm_pct,
                "along_mean_abs_mm": paired.along_mean_abs_mm,
                "along_bias_mm": paired.along_bias_mm,
                "across_mean_abs_mm": paired.across_mean_abs_mm,
                "paired_pct": paired.paired_pct,
            }
        ),
    )
