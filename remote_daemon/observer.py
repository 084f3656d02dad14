"""The observer: the estimated remote state S (object poses and velocities) and the measured
tool force, with a configurable measurement delay and seeded Gaussian noise. Pure.

The core records the true state every tick (:meth:`Observer.record`); :meth:`Observer.observe`
returns, at ``now_ns``, what a camera/tracker with ``measurement_delay_ms`` latency would
report: the newest recorded true state at or before ``now_ns − delay`` (a ring of past states),
plus noise (``position_noise_m`` per axis, ``orientation_noise_rad`` as a random rotation
vector per axis), drawn from ``numpy.random.default_rng(seed)``. Each observation keeps the
true instant it shows (``true_ns``), so loop C (object moves → controller sees it) can be
measured. Velocities are finite differences of the noiseless delayed poses.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
from pydantic import Field

from shared import quat as qt
from shared.config import Frozen

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


class ObserverConfig(Frozen):
    measurement_delay_ms: float = Field(default=0.0, ge=0.0, le=2000.0)
    position_noise_m: float = Field(default=0.0, ge=0.0)
    orientation_noise_rad: float = Field(default=0.0, ge=0.0)
    force_noise_n: float = Field(default=0.0, ge=0.0)
    seed: int = 0
    history: int = Field(default=4096, ge=2, description="past states kept (ticks)")


@dataclass(frozen=True, slots=True)
class Observation:
    position_m: Vec3
    orientation_xyzw: Quat
    velocity_m_s: Vec3
    true_ns: int  # the true instant this observation shows


class Observer:
    """See the module docstring."""

    def __init__(self, config: ObserverConfig | None = None) -> None:
        self.config = config or ObserverConfig()
        self._delay_ns = round(self.config.measurement_delay_ms * 1e6)
        self._rng = np.random.default_rng(self.config.seed)
        self._ring: deque[tuple[int, dict[int, tuple[Vec3, Quat]]]] = deque(
            maxlen=max(self.config.history, 2)
        )

    @property
    def delay_ns(self) -> int:
        return self._delay_ns

    def record(self, now_ns: int, poses: dict[int, tuple[Vec3, Quat]]) -> None:
        """The true poses at ``now_ns`` (times must not decrease)."""
        self._ring.append((now_ns, poses))

    def _at(self, t_ns: int) -> tuple[int, dict[int, tuple[Vec3, Quat]]] | None:
        best = None
        for item in reversed(self._ring):
            if item[0] <= t_ns:
                best = item
                break
        if best is None and self._ring:
            best = self._ring[0]  # not enough history yet: the oldest we have
        return best

    def observe(self, now_ns: int) -> dict[int, Observation]:
        """What is measured at ``now_ns`` (empty before any record)."""
        cur = self._at(now_ns - self._delay_ns)
        if cur is None:
            return {}
        t_ns, poses = cur
        prev = self._at(t_ns - 1)
        cfg = self.config
        out: dict[int, Observation] = {}
        for oid, (pos, quat) in poses.items():
            vel = (0.0, 0.0, 0.0)
            if prev is not None and prev[0] < t_ns and oid in prev[1]:
                dt = (t_ns - prev[0]) / 1e9
                p0 = prev[1][oid][0]
                vel = ((pos[0] - p0[0]) / dt, (pos[1] - p0[1]) / dt, (pos[2] - p0[2]) / dt)
            if cfg.position_noise_m > 0.0:
                n = self._rng.normal(0.0, cfg.position_noise_m, 3)
                pos = (pos[0] + float(n[0]), pos[1] + float(n[1]), pos[2] + float(n[2]))
            if cfg.orientation_noise_rad > 0.0:
                rv = self._rng.normal(0.0, cfg.orientation_noise_rad, 3)
                quat = qt.mul(qt.from_rotvec(rv), quat)
            out[oid] = Observation(pos, quat, vel, t_ns)
        return out

    def measure_force(self, force_n: Vec3) -> Vec3:
        """The force sensor's reading of the true tool force (noise only; no delay)."""
        if self.config.force_noise_n <= 0.0:
            return force_n
        n = self._rng.normal(0.0, self.config.force_noise_n, 3)
        return (force_n[0] + float(n[0]), force_n[1] + float(n[1]), force_n[2] + float(n[2]))
