"""Propagation delay: base + a·bytes + correlated jitter from a chosen distribution.

Pure and seeded: :class:`JitterSampler` draws from its own ``random.Random``. Correlation uses
a Gaussian AR(1) copula: ``z ← ρ·z + √(1−ρ²)·ε`` and ``u = Φ(z)``, then the distribution's
inverse CDF of ``u``; the marginal distribution is therefore exact whatever ρ.
"""

from __future__ import annotations

import bisect
import itertools
import math
import random
from collections.abc import Sequence
from pathlib import Path

from netem.config import JitterConfig
from shared.errors import ProfileError
from shared.files import decode_utf8

_SQRT2 = math.sqrt(2.0)
NETEM_DIST_SCALE = 8192


def _phi(z: float) -> float:
    return 0.5 * (1.0 + math.erf(z / _SQRT2))


def standardise(samples: Sequence[float]) -> list[float]:
    """Sorted copy of ``samples`` shifted and scaled to mean 0 and standard deviation 1."""
    n = len(samples)
    if n < 2:
        raise ProfileError(f"an empirical delay table needs at least 2 samples, got {n}")
    mean = sum(samples) / n
    var = sum((s - mean) ** 2 for s in samples) / n
    if var <= 0.0:
        raise ProfileError("an empirical delay table needs samples that differ")
    sd = math.sqrt(var)
    return sorted((s - mean) / sd for s in samples)


def read_table_file(path: Path) -> list[float]:
    """Numbers from a whitespace separated file ('#' comments). A netem ``.dist`` file
    (integers in units of sigma·8192) is recognised by its integer values and rescaled."""
    try:
        text = decode_utf8(path.read_bytes(), "delay table", path, ProfileError)
    except OSError as err:
        raise ProfileError(f"delay table {str(path)!r}: cannot read: {err.strerror}") from None
    values: list[float] = []
    all_int = True
    for lineno, line in enumerate(text.splitlines(), 1):
        for token in line.split("#", 1)[0].split():
            try:
                values.append(float(token))
            except ValueError:
                raise ProfileError(
                    f"delay table {str(path)!r} line {lineno}: {token!r} is not a number"
                ) from None
            all_int = all_int and token.lstrip("+-").isdigit()
    if all_int and values:
        values = [v / NETEM_DIST_SCALE for v in values]
    return values


class JitterSampler:
    """Draws jitter in ms, one value per call, with the configured distribution."""

    def __init__(self, config: JitterConfig, rng: random.Random) -> None:
        self._cfg = config
        self._rng = rng
        self._rho = config.correlation_pct / 100.0
        self._innov = math.sqrt(1.0 - self._rho**2)
        self._z: float | None = None
        self._table: list[float] | None = None
        if config.distribution == "table":
            raw = list(config.table) if config.table is not None else None
            if raw is None:
                assert config.table_file is not None  # guaranteed by JitterConfig
                raw = read_table_file(config.table_file)
            self._table = standardise(raw)
        alpha = config.pareto_shape
        # Pareto(xm=1, α): mean α/(α−1), sd √(α/(α−2))/(α−1)
        self._p_mean = alpha / (alpha - 1.0)
        self._p_sd = math.sqrt(alpha / (alpha - 2.0)) / (alpha - 1.0)
        self._inv_alpha = 1.0 / alpha

    def _next_z(self) -> float:
        eps = self._rng.gauss(0.0, 1.0)
        if self._z is None or self._rho == 0.0:
            self._z = eps
        else:
            self._z = self._rho * self._z + self._innov * eps
        return self._z

    def _pareto_std(self, u: float) -> float:
        # inverse CDF of Pareto(1, α): (1 − u)^(−1/α); standardised
        u = min(u, 1.0 - 1e-12)
        return ((1.0 - u) ** -self._inv_alpha - self._p_mean) / self._p_sd

    def sample_ms(self) -> float:
        cfg = self._cfg
        if cfg.jitter_ms == 0.0:
            return 0.0
        z = self._next_z()
        dist = cfg.distribution
        if dist == "normal":
            x = z
        elif dist == "uniform":
            x = 2.0 * _phi(z) - 1.0  # ±1: netem's uniform ±jitter
        elif dist == "pareto":
            x = self._pareto_std(_phi(z))
        elif dist == "paretonormal":
            # netem mixes a quarter normal with three quarters Pareto; the normal part is an
            # independent draw so the sum stays right-skewed; rescaled to σ = 1
            n = self._rng.gauss(0.0, 1.0)
            x = (0.25 * n + 0.75 * self._pareto_std(_phi(z))) / math.sqrt(0.625)
        else:
            table = self._table
            assert table is not None
            # the empirical distribution itself (no interpolation): exact mean 0, σ 1
            x = table[min(len(table) - 1, int(_phi(z) * len(table)))]
        ms = x * cfg.jitter_ms
        return ms if cfg.max_ms is None else min(ms, cfg.max_ms)


class DelayTrace:
    """A per-packet (one column) or time-indexed (two columns) one-way delay trace."""

    def __init__(self, delays_ms: Sequence[float], times_ms: Sequence[float] | None = None) -> None:
        if not delays_ms:
            raise ProfileError("a delay trace needs at least one row")
        if any(d < 0 or not math.isfinite(d) for d in delays_ms):
            raise ProfileError("a delay trace has a negative or non-finite delay")
        self._delays = list(delays_ms)
        self._times: list[float] | None = None
        if times_ms is not None:
            if len(times_ms) != len(delays_ms):
                raise ProfileError("a delay trace has rows of different lengths")
            if any(b < a for a, b in itertools.pairwise(times_ms)):
                raise ProfileError("a delay trace's time_ms column must not decrease")
            if times_ms[-1] <= 0:
                raise ProfileError("a delay trace's last time_ms must be > 0 (its period)")
            self._times = list(times_ms)
        self._index = 0
        self._origin_ns: int | None = None

    @property
    def rows_ms(self) -> list[float]:
        """The trace's delays, in file order."""
        return list(self._delays)

    def delay_ms(self, now_ns: int) -> float:
        if self._times is None:
            d = self._delays[self._index % len(self._delays)]
            self._index += 1
            return d
        if self._origin_ns is None:
            self._origin_ns = now_ns
        t_ms = ((now_ns - self._origin_ns) / 1e6) % self._times[-1]
        i = max(0, bisect.bisect_right(self._times, t_ms) - 1)
        return self._delays[i]


def read_delay_trace(path: Path) -> DelayTrace:
    """Parse a delay-trace CSV (see :class:`netem.config.DelayTraceConfig`)."""
    try:
        text = decode_utf8(path.read_bytes(), "delay trace", path, ProfileError)
    except OSError as err:
        raise ProfileError(f"delay trace {str(path)!r}: cannot read: {err.strerror}") from None
    times: list[float] = []
    delays: list[float] = []
    ncols: int | None = None
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        cells = [c.strip() for c in line.split(",")]
        try:
            values = [float(c) for c in cells]
        except ValueError:
            if not delays and not times and ncols is None:
                ncols = len(cells)  # header
                continue
            raise ProfileError(
                f"delay trace {str(path)!r} line {lineno}: {line!r} is not numbers"
            ) from None
        if ncols is None:
            ncols = len(values)
        if len(values) != ncols or ncols not in (1, 2):
            raise ProfileError(
                f"delay trace {str(path)!r} line {lineno}: expected {ncols} column(s) "
                f"(delay_ms, or time_ms,delay_ms), got {len(values)}"
            )
        if ncols == 1:
            delays.append(values[0])
        else:
            times.append(values[0])
            delays.append(values[1])
    if not delays:
        raise ProfileError(f"delay trace {str(path)!r} has no rows")
    return DelayTrace(delays, times if ncols == 2 else None)
