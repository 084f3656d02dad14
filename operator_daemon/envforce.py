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

:class:`TwinObstacles` is the operator core's use of the law on its twin (operator config
``env_force``): PyBullet nearest points of the twin's obstacles at a modest rate, the distance
to each cached tangent plane every tick in between.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pybullet as p
from numpy.typing import ArrayLike, NDArray
from pydantic import Field, model_validator

from operator_daemon.frames import Vec3, cap_norm
from shared.config import Frozen

if TYPE_CHECKING:
    from operator_daemon.config import EnvForceSettings
    from operator_daemon.twin import Twin, TwinObject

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


@dataclass(slots=True)
class Proximity:
    """The nearest point of one obstacle, cached between PyBullet queries."""

    object_id: int
    point_m: Vec3
    normal: Vec3  # unit, from the obstacle towards the device point


class TwinObstacles:
    """Environment force from the twin: near twin objects flagged as obstacles the device gets
    F_max·exp(λ_F·d) along the obstacle normal on top of the rendered contact force, the sum
    capped at the device's maximum.

    Obstacles are the objects ``settings`` names or prefixes, never the board (``board_name``,
    or the id ``board_id()`` returns); the list is rebuilt when the twin's bodies change.
    PyBullet is asked for the nearest points every ``query_interval_ms`` ticks and whenever
    the twin's bodies change (each query counted as ``env_queries`` in ``counters``); in
    between the distance is taken to the cached tangent planes (:attr:`nearest`)."""

    def __init__(
        self,
        settings: EnvForceSettings,
        twin: Twin,
        max_force_n: float,
        board_name: str,
        board_id: Callable[[], int | None],
        counters: dict[str, int],
    ) -> None:
        self._settings = settings
        self._twin = twin
        self._max_n = max_force_n
        self._board_name = board_name
        self._board_id = board_id
        self._counters = counters
        self._every = max(1, round(settings.query_interval_ms))
        self.nearest: list[Proximity] = []
        self._obstacles: list[TwinObject] = []
        self._generation = -1
        self._shape = p.createCollisionShape(
            p.GEOM_SPHERE, radius=1e-5, physicsClientId=twin.client
        )
        self.force_n: Vec3 = (0.0, 0.0, 0.0)  # the environment force of the last tick

    def add(self, force: Vec3, pos: Vec3, ticks: int) -> Vec3:
        """``force`` plus the environment force at ``pos`` (kept in :attr:`force_n`), capped at
        the device's maximum; PyBullet is queried first when ``ticks`` says it is time."""
        if ticks % self._every == 0 or self._generation != self._twin.generation:
            self._query(pos)
        env = self._force(pos)
        self.force_n = env
        if env[0] or env[1] or env[2]:
            return cap_norm((force[0] + env[0], force[1] + env[1], force[2] + env[2]), self._max_n)
        return force

    def clear(self) -> None:
        """Off (not running, or not engaged): no planes, no force."""
        self.nearest = []
        self.force_n = (0.0, 0.0, 0.0)

    def _is_obstacle(self, obj: TwinObject) -> bool:
        ef = self._settings
        if obj.name == self._board_name or obj.object_id == self._board_id():
            return False
        if obj.name in ef.obstacle_names:
            return True
        return ef.obstacle_prefix is not None and obj.name.startswith(ef.obstacle_prefix)

    def _query(self, pos: Vec3) -> None:
        """Nearest points of the obstacles within reach (PyBullet, at a modest rate)."""
        twin = self._twin
        if self._generation != twin.generation:
            self._generation = twin.generation
            self._obstacles = [o for o in twin.objects.values() if self._is_obstacle(o)]
        cache: list[Proximity] = []
        d_f = self._settings.d_f_m
        reach = 2.0 * d_f  # margin: the cached plane is used until the next query
        for obj in self._obstacles:
            if (
                not math.isinf(obj.bound_radius_m)
                and math.dist(pos, obj.position_m) - obj.bound_radius_m > reach
            ):
                continue
            res = p.getClosestPoints(
                bodyA=obj.body_id,
                bodyB=-1,
                distance=reach,
                collisionShapeB=self._shape,
                collisionShapePositionB=list(pos),
                physicsClientId=twin.client,
            )
            self._counters["env_queries"] += 1
            if not res:
                continue
            best = min(res, key=lambda r: r[8])
            n = best[7]  # contact normal on B (the probe), pointing towards A (the obstacle)
            norm = math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
            if norm < 1e-12:
                continue
            on_a = best[5]
            cache.append(
                Proximity(
                    obj.object_id,
                    (on_a[0], on_a[1], on_a[2]),
                    (-n[0] / norm, -n[1] / norm, -n[2] / norm),
                )
            )
        self.nearest = cache

    def _force(self, pos: Vec3) -> Vec3:
        """Σ F_max·exp(λ_F·d)·n over the cached obstacle planes, capped at the device's max."""
        ef = self._settings
        fx = fy = fz = 0.0
        for prox in self.nearest:
            a, n = prox.point_m, prox.normal
            d = (pos[0] - a[0]) * n[0] + (pos[1] - a[1]) * n[1] + (pos[2] - a[2]) * n[2]
            mag = env_force_magnitude(d, ef.F_max_n, ef.d_f_m)
            if mag > 0.0:
                fx, fy, fz = fx + mag * n[0], fy + mag * n[1], fz + mag * n[2]
        return cap_norm((fx, fy, fz), self._max_n)
