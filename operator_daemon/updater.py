"""The model updater: folds remote object observations into the twin poses. Pure.

Every remote kinematic sample carries observed object poses (S(t − τ)). The updater decides
what the twin shows now (Ŝ(t)), disturbing the operator as little as possible (spec 01: a twin
object that jumps under the finger is felt as a force spike). Strategies:

- ``immediate`` — the twin pose is the (predicted) observation.
- ``smoothed`` — a critically damped second-order follower per object,
  ``a = ω²(target − x) + 2ω(v_target − v)``, with the speed capped at ``max_speed_m_s``
  (rate limit); orientation follows by a rate-limited exponential slerp. A jump of the
  observation becomes a smooth move (no force step); a steadily moving object is tracked
  without lag thanks to the target-velocity feed-forward.
- ``defer-while-contact`` — like ``smoothed``, but the object the proxy touches is frozen while
  in contact, for at most ``max_deferral_ms`` (then it catches up smoothly).

Optional forward prediction by the estimated one-way delay plus the age of the observation
(``constant-velocity``: the observation's velocity, or a jump-robust estimate from successive
observations), or ``motion-law``: the object's known motion law from ``ObjectAdded.motion``
(:mod:`shared.motion`, registered with :meth:`ModelUpdater.set_motion`) moves the observation
from its law time (the remote's clock: local observation time + clock offset) forward by the
horizon; objects without a law fall back to constant velocity. A :class:`Predictor` may replace
both. :meth:`ModelUpdater.errors` reports the twin-vs-latest-observation
error per object.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

from pydantic import Field

from operator_daemon.frames import Pose, Quat, Vec3, cap_norm, quat_angle, slerp
from shared.config import Frozen
from shared.motion import MotionLaw

Predictor = Callable[[int, Pose, Vec3, float], Pose]
"""``predictor(object_id, observed_pose, velocity_m_s, horizon_s) -> predicted pose``."""


class UpdaterConfig(Frozen):
    """How remote observations move the twin."""

    strategy: Literal["immediate", "smoothed", "defer-while-contact"] = "smoothed"
    natural_frequency_hz: float = Field(default=6.0, gt=0.0, le=200.0)
    max_speed_m_s: float = Field(default=0.3, gt=0.0)
    orientation_time_constant_ms: float = Field(default=40.0, gt=0.0)
    max_angular_speed_rad_s: float = Field(default=1.0, gt=0.0)
    max_deferral_ms: float = Field(default=300.0, ge=0.0)
    prediction: Literal["none", "constant-velocity", "motion-law"] = "none"
    max_prediction_ms: float = Field(default=200.0, ge=0.0)
    jump_threshold_m: float = Field(
        default=0.003, gt=0.0, description="an observation step above this is a jump, not motion"
    )
    velocity_filter: float = Field(
        default=0.1, gt=0.0, le=1.0, description="weight of a new velocity estimate"
    )


@dataclass(frozen=True, slots=True)
class ObjectError:
    """Twin pose minus the latest observation of one object."""

    position_error_m: float
    angle_error_rad: float
    deferred: bool


@dataclass(slots=True)
class _Track:
    x: Vec3
    v: Vec3
    q: Quat
    obs_x: Vec3
    obs_q: Quat
    obs_v: Vec3
    obs_ns: int | None = None
    has_obs_velocity: bool = False
    defer_since_ns: int | None = None
    dirty: bool = True


class ModelUpdater:
    """Per-object pose followers (module doc). Time is an argument."""

    def __init__(self, config: UpdaterConfig, predictor: Predictor | None = None) -> None:
        self.config = config
        self._predictor = predictor
        self._tracks: dict[int, _Track] = {}
        self._laws: dict[int, MotionLaw] = {}
        self._clock_offset_ns = 0
        self._last_ns: int | None = None
        self.jumps = 0
        self.deferrals = 0

    # -- objects -------------------------------------------------------------------------

    def add_object(self, object_id: int, position_m: Vec3, orientation_xyzw: Quat) -> None:
        """Start tracking an object at the pose its model message carried (no smoothing)."""
        z: Vec3 = (0.0, 0.0, 0.0)
        self._tracks[object_id] = _Track(
            position_m, z, orientation_xyzw, position_m, orientation_xyzw, z
        )

    def remove_object(self, object_id: int) -> None:
        self._tracks.pop(object_id, None)
        self._laws.pop(object_id, None)

    def clear(self) -> None:
        self._tracks.clear()
        self._laws.clear()

    def set_motion(self, object_id: int, law: MotionLaw | None) -> None:
        """The object's known motion law (None: none), used by ``prediction = motion-law``."""
        if law is None:
            self._laws.pop(object_id, None)
        else:
            self._laws[object_id] = law

    def motion(self, object_id: int) -> MotionLaw | None:
        return self._laws.get(object_id)

    def __contains__(self, object_id: int) -> bool:
        return object_id in self._tracks

    # -- observations --------------------------------------------------------------------

    def observe(
        self,
        object_id: int,
        position_m: Vec3,
        orientation_xyzw: Quat,
        velocity_m_s: Vec3 | None,
        observed_ns: int,
    ) -> bool:
        """Record the newest observation of an object, taken at ``observed_ns`` (local clock).
        Returns False for an unknown object (the caller may want a snapshot)."""
        tr = self._tracks.get(object_id)
        if tr is None:
            return False
        c = self.config
        step = math.dist(position_m, tr.obs_x)
        if velocity_m_s is not None:
            tr.obs_v = cap_norm(velocity_m_s, c.max_speed_m_s)
            tr.has_obs_velocity = True
        elif tr.obs_ns is not None and observed_ns > tr.obs_ns:
            if step > c.jump_threshold_m:
                self.jumps += 1  # a model correction, not motion: keep the velocity estimate
            else:
                dt = (observed_ns - tr.obs_ns) / 1e9
                w = c.velocity_filter
                est = (
                    (position_m[0] - tr.obs_x[0]) / dt,
                    (position_m[1] - tr.obs_x[1]) / dt,
                    (position_m[2] - tr.obs_x[2]) / dt,
                )
                ov = tr.obs_v
                tr.obs_v = cap_norm(
                    (
                        ov[0] + w * (est[0] - ov[0]),
                        ov[1] + w * (est[1] - ov[1]),
                        ov[2] + w * (est[2] - ov[2]),
                    ),
                    c.max_speed_m_s,
                )
        if velocity_m_s is not None and step > c.jump_threshold_m and tr.obs_ns is not None:
            self.jumps += 1
        tr.obs_x, tr.obs_q, tr.obs_ns = position_m, orientation_xyzw, observed_ns
        return True

    # -- the tick ------------------------------------------------------------------------

    def _target(
        self, object_id: int, tr: _Track, now_ns: int, one_way_delay_ns: int
    ) -> tuple[Vec3, Quat, Vec3]:
        c = self.config
        if c.prediction == "none" or tr.obs_ns is None:
            return tr.obs_x, tr.obs_q, tr.obs_v
        horizon_s = min(
            c.max_prediction_ms / 1e3, max(0.0, (now_ns - tr.obs_ns + one_way_delay_ns) / 1e9)
        )
        if self._predictor is not None:
            pos, q = self._predictor(object_id, (tr.obs_x, tr.obs_q), tr.obs_v, horizon_s)
            return pos, q, tr.obs_v
        law = self._laws.get(object_id) if c.prediction == "motion-law" else None
        if law is not None:
            t0 = law.law_time_s(tr.obs_ns + self._clock_offset_ns)
            t1 = t0 + horizon_s
            pos, q = law.predict(tr.obs_x, tr.obs_q, t0, t1)
            ahead, _ = law.predict(tr.obs_x, tr.obs_q, t0, t1 + 1e-3)
            vel = (
                (ahead[0] - pos[0]) * 1e3,
                (ahead[1] - pos[1]) * 1e3,
                (ahead[2] - pos[2]) * 1e3,
            )
            return pos, q, vel
        v = tr.obs_v
        x = tr.obs_x
        return (
            (x[0] + v[0] * horizon_s, x[1] + v[1] * horizon_s, x[2] + v[2] * horizon_s),
            tr.obs_q,
            v,
        )

    def step(
        self,
        now_ns: int,
        one_way_delay_ns: int = 0,
        contact_object_id: int | None = None,
        clock_offset_ns: int = 0,
    ) -> dict[int, Pose]:
        """Advance every follower to ``now_ns``; returns the poses that changed (object id →
        pose) for the twin. ``contact_object_id``: the object the proxy touches, if any.
        ``clock_offset_ns`` (remote clock − local clock) places observations on a motion
        law's time axis."""
        c = self.config
        self._clock_offset_ns = clock_offset_ns
        dt = 0.0 if self._last_ns is None else max(0.0, (now_ns - self._last_ns) / 1e9)
        self._last_ns = now_ns
        out: dict[int, Pose] = {}
        omega = 2.0 * math.pi * c.natural_frequency_hz
        for oid, tr in self._tracks.items():
            if tr.obs_ns is None and not tr.dirty:
                continue
            gx, gq, gv = self._target(oid, tr, now_ns, one_way_delay_ns)
            if c.strategy == "defer-while-contact" and oid == contact_object_id:
                if tr.defer_since_ns is None:
                    tr.defer_since_ns = now_ns
                    self.deferrals += 1
                if now_ns - tr.defer_since_ns < c.max_deferral_ms * 1e6:
                    tr.v = (0.0, 0.0, 0.0)
                    continue
            else:
                tr.defer_since_ns = None
            x0, q0 = tr.x, tr.q
            if c.strategy == "immediate":
                tr.x, tr.v, tr.q = gx, gv, gq
            elif dt > 0.0:
                # critically damped follower with target-velocity feed-forward, semi-implicit Euler
                # (sub-stepped so that ω·h stays small for long gaps)
                n_sub = max(1, math.ceil(dt * omega / 0.2))
                h = dt / n_sub
                x, v = tr.x, tr.v
                w2, w2z = omega * omega, 2.0 * omega
                for _ in range(n_sub):
                    ax = w2 * (gx[0] - x[0]) + w2z * (gv[0] - v[0])
                    ay = w2 * (gx[1] - x[1]) + w2z * (gv[1] - v[1])
                    az = w2 * (gx[2] - x[2]) + w2z * (gv[2] - v[2])
                    v = cap_norm((v[0] + h * ax, v[1] + h * ay, v[2] + h * az), c.max_speed_m_s)
                    x = (x[0] + h * v[0], x[1] + h * v[1], x[2] + h * v[2])
                tr.x, tr.v = x, v
                ang = quat_angle(tr.q, gq)
                if ang > 1e-9:
                    frac = 1.0 - math.exp(-dt * 1e3 / c.orientation_time_constant_ms)
                    max_step = c.max_angular_speed_rad_s * dt
                    if frac * ang > max_step:
                        frac = max_step / ang
                    tr.q = slerp(tr.q, gq, frac)
            if tr.dirty or tr.x != x0 or tr.q != q0:
                out[oid] = (tr.x, tr.q)
            tr.dirty = False
        return out

    def pose(self, object_id: int) -> Pose | None:
        tr = self._tracks.get(object_id)
        return None if tr is None else (tr.x, tr.q)

    def errors(self) -> dict[int, ObjectError]:
        """Twin pose vs the latest observation, per object."""
        return {
            oid: ObjectError(
                math.dist(tr.x, tr.obs_x), quat_angle(tr.q, tr.obs_q), tr.defer_since_ns is not None
            )
            for oid, tr in self._tracks.items()
        }
