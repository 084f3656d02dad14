"""Environment-induced force feedback (spec 03): near virtual obstacles the operator feels a
repelling force that grows as the distance falls below the force threshold d_f.

    F(d) = F_max · exp(λ_F · d),   λ_F = ln(0.25 / F_max) / d_f,   0 ≤ d ≤ d_f

so F(0) = F_max and F(d_f) = 0.25 N (the smallest force the published volunteers reliably
noticed); beyond d_f the force is 0, and at contact or penetration (d ≤ 0) it is F_max. The
force points along the obstacle normal (from the obstacle towards the device point).

:func:`env_force_magnitude` is the law; :class:`EnvironmentForce` sums the forces of a set of
obstacles given as (distance, normal) pairs — from python-fcl's nearest points or PyBullet's
``getClosestPoints`` (:func:`closest_from_pybullet`) — and clamps the sum to the device's
maximum force. The caller adds the result to the rendered contact force (and clamps the total).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np
import pybullet as p
from numpy.typing import ArrayLike, NDArray
from pydantic import Field, model_validator

from shared.config import Frozen

NOTICEABLE_FORCE_N = 0.25

Vec = NDArray[np.float64]


class EnvForceConfig(Frozen):
    """Environment-force parameters. ``F_max_n`` must exceed the 0.25 N noticeable force."""

    enabled: bool = True
    F_max_n: float = Field(default=3.3, gt=NOTICEABLE_FORCE_N)
    d_f_m: float = Field(default=0.1, gt=0.0)
    device_max_force_n: float = Field(default=3.3, gt=0.0)

    @model_validator(mode="after")
    def _check(self) -> EnvForceConfig:
        if self.device_max_force_n < NOTICEABLE_FORCE_N:
            raise ValueError(
                f"device_max_force_n must be at least {NOTICEABLE_FORCE_N} N, "
                f"got {self.device_max_force_n}"
            )
        return self


def lambda_f(F_max_n: float, d_f_m: float) -> float:
    """λ_F = ln(0.25 / F_max) / d_f (1/m; negative for F_max > 0.25 N)."""
    return math.log(NOTICEABLE_FORCE_N / F_max_n) / d_f_m


def env_force_magnitude(d_m: float, F_max_n: float = 3.3, d_f_m: float = 0.1) -> float:
    """|F| at distance ``d_m``: F_max·exp(λ_F·d) on [0, d_f], 0 beyond, F_max at d ≤ 0."""
    if d_m > d_f_m:
        return 0.0
    return F_max_n * math.exp(lambda_f(F_max_n, d_f_m) * max(d_m, 0.0))


class EnvironmentForce:
    """Sum of the environment forces of several obstacles, clamped to the device's limit."""

    def __init__(self, config: EnvForceConfig | None = None) -> None:
        self.config = config or EnvForceConfig()

    def force(self, proximities: Iterable[tuple[float, ArrayLike]]) -> Vec:
        """Force (3,) in newtons from ``(distance_m, normal)`` pairs, one per obstacle; each
        normal points from the obstacle towards the device point (normalised here)."""
        cfg = self.config
        total = np.zeros(3)
        if not cfg.enabled:
            return total
        for dist, normal in proximities:
            mag = env_force_magnitude(float(dist), cfg.F_max_n, cfg.d_f_m)
            if mag == 0.0:
                continue
            n = np.asarray(normal, dtype=float).reshape(3)
            norm = float(np.linalg.norm(n))
            if norm < 1e-12 or not math.isfinite(norm):
                continue
            total += mag * n / norm
        return clamp_force(total, cfg.device_max_force_n)


def clamp_force(force: ArrayLike, max_force_n: float) -> Vec:
    """``force`` scaled down (direction kept) so that its norm is at most ``max_force_n``."""
    f = np.asarray(force, dtype=float).reshape(3).copy()
    norm = float(np.linalg.norm(f))
    if norm > max_force_n:
        f *= max_force_n / norm
    return f


def closest_from_pybullet(
    body_id: int,
    obstacle_ids: Sequence[int],
    max_distance_m: float,
    physics_client_id: int,
    link_index: int = -1,
) -> list[tuple[float, Vec]]:
    """(distance, normal) of the closest point between ``body_id`` (the device proxy) and each
    obstacle within ``max_distance_m``, from ``p.getClosestPoints`` (normal on the obstacle,
    pointing from the obstacle towards the proxy)."""
    out: list[tuple[float, Vec]] = []
    for obstacle in obstacle_ids:
        points = p.getClosestPoints(
            body_id,
            obstacle,
            max_distance_m,
            linkIndexA=link_index,
            physicsClientId=physics_client_id,
        )
        if not points:
            continue
        best = min(points, key=lambda pt: pt[8])
        out.append((float(best[8]), np.asarray(best[7], dtype=float)))
    return out
