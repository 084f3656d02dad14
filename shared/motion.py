"""Known motion laws of scene objects (``ObjectAdded.motion``), shared by both daemons. Pure.

The remote moves an object by a law (the whiteboard on its lead screw: a lateral slide plus a
small tilt) and declares that law in ``ObjectAdded.motion`` so the operator can predict the
object forward by the estimated one-way delay. The wire carries a JSON-like dict::

    {
      "type": "composite",
      "epoch_ns": 0,                     # law time t_s = (remote clock ns − epoch_ns) / 1e9
      "base_position_m": [x, y, z],      # optional, default the origin
      "base_orientation_xyzw": [x, y, z, w],   # optional, default identity
      "lateral": {"axis": [0, 1, 0], "amplitude_m": 0.05, "speed_m_s": 0.05,
                  "profile": "triangle" | "sine", "phase_s": 0.0},      # optional
      "tilt": {"axis": [1, 0, 0], "amplitude_rad": 0.087, "period_s": 10.0,
               "profile": "sine" | "triangle", "phase_s": 0.0}           # optional
    }

Lateral: the offset along the (world) ``axis`` is a wave of amplitude ``amplitude_m`` whose
peak speed is ``speed_m_s`` — a triangle wave (period 4A/v, constant speed v) or a sine
(period 2πA/v). Tilt: a rotation about the world ``axis`` through the object origin by a wave
of amplitude ``amplitude_rad`` and period ``period_s``. Both waves start at 0 rising at
``t_s + phase_s = 0``. The pose at law time t is::

    position    = base_position + axis_lat · s(t)
    orientation = R(axis_tilt, θ(t)) · base_orientation

:func:`parse_motion` validates a dict (``SceneError`` naming the field and value);
:meth:`MotionLaw.pose_at` gives the absolute pose; :meth:`MotionLaw.predict` moves an observed
pose from one law time to another by the law's displacement (so a base pose that differs from
the observation does not matter). :meth:`MotionLaw.to_dict` is the wire form.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, Literal

from shared import quat
from shared.errors import SceneError

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Profile = Literal["triangle", "sine"]
PROFILES: tuple[str, ...] = ("triangle", "sine")


def wave(profile: str, t_s: float, period_s: float) -> float:
    """A unit wave (0 at t = 0, rising, peak ±1): triangle or sine."""
    u = (t_s / period_s) % 1.0
    if profile == "sine":
        return math.sin(2.0 * math.pi * u)
    if u < 0.25:
        return 4.0 * u
    if u < 0.75:
        return 2.0 - 4.0 * u
    return 4.0 * u - 4.0


def _unit(v: Vec3, where: str) -> Vec3:
    n = math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)
    if not math.isfinite(n) or n < 1e-12:
        raise SceneError(f"{where} = {list(v)}: must be a non-zero finite vector")
    return (v[0] / n, v[1] / n, v[2] / n)


@dataclass(frozen=True, slots=True)
class Lateral:
    axis: Vec3
    amplitude_m: float
    speed_m_s: float
    profile: Profile = "triangle"
    phase_s: float = 0.0

    @property
    def period_s(self) -> float:
        if self.profile == "sine":
            return 2.0 * math.pi * self.amplitude_m / self.speed_m_s
        return 4.0 * self.amplitude_m / self.speed_m_s

    def offset_m(self, t_s: float) -> float:
        if self.amplitude_m == 0.0:
            return 0.0
        return self.amplitude_m * wave(self.profile, t_s + self.phase_s, self.period_s)


@dataclass(frozen=True, slots=True)
class Tilt:
    axis: Vec3
    amplitude_rad: float
    period_s: float
    profile: Profile = "sine"
    phase_s: float = 0.0

    def angle_rad(self, t_s: float) -> float:
        return self.amplitude_rad * wave(self.profile, t_s + self.phase_s, self.period_s)


@dataclass(frozen=True, slots=True)
class MotionLaw:
    """A composite motion law (module doc)."""

    lateral: Lateral | None = None
    tilt: Tilt | None = None
    epoch_ns: int = 0
    base_position_m: Vec3 = (0.0, 0.0, 0.0)
    base_orientation_xyzw: Quat = (0.0, 0.0, 0.0, 1.0)

    def law_time_s(self, remote_ns: int) -> float:
        """Law time of an instant on the remote's clock."""
        return (remote_ns - self.epoch_ns) / 1e9

    def _offset(self, t_s: float) -> Vec3:
        lat = self.lateral
        if lat is None:
            return (0.0, 0.0, 0.0)
        s = lat.offset_m(t_s)
        return (lat.axis[0] * s, lat.axis[1] * s, lat.axis[2] * s)

    def _rotation(self, t_s: float) -> Quat:
        tilt = self.tilt
        if tilt is None:
            return (0.0, 0.0, 0.0, 1.0)
        return quat.from_axis_angle(tilt.axis, tilt.angle_rad(t_s))

    def pose_at(self, t_s: float) -> tuple[Vec3, Quat]:
        """The absolute pose (world frame) at law time ``t_s``."""
        b = self.base_position_m
        o = self._offset(t_s)
        return (b[0] + o[0], b[1] + o[1], b[2] + o[2]), quat.mul(
            self._rotation(t_s), self.base_orientation_xyzw
        )

    def predict(
        self, position_m: Vec3, orientation_xyzw: Quat, from_t_s: float, to_t_s: float
    ) -> tuple[Vec3, Quat]:
        """The pose observed at law time ``from_t_s`` moved by the law's displacement to
        ``to_t_s`` (translation along the lateral axis, tilt about the world axis)."""
        o0, o1 = self._offset(from_t_s), self._offset(to_t_s)
        pos = (
            position_m[0] + o1[0] - o0[0],
            position_m[1] + o1[1] - o0[1],
            position_m[2] + o1[2] - o0[2],
        )
        if self.tilt is None:
            return pos, orientation_xyzw
        r0 = self._rotation(from_t_s)
        r1 = self._rotation(to_t_s)
        delta = quat.mul(r1, quat.conj(r0))
        return pos, quat.mul(delta, orientation_xyzw)

    def to_dict(self) -> dict[str, Any]:
        """The wire form (``ObjectAdded.motion``)."""
        out: dict[str, Any] = {
            "type": "composite",
            "epoch_ns": self.epoch_ns,
            "base_position_m": list(self.base_position_m),
            "base_orientation_xyzw": list(self.base_orientation_xyzw),
        }
        if self.lateral is not None:
            out["lateral"] = _part_dict(self.lateral)
        if self.tilt is not None:
            out["tilt"] = _part_dict(self.tilt)
        return out


def _part_dict(part: Lateral | Tilt) -> dict[str, Any]:
    """A lateral or tilt law's wire dict: its fields in declaration order, the axis a list."""
    out = {f.name: getattr(part, f.name) for f in fields(part)}
    out["axis"] = list(part.axis)
    return out


_LATERAL_KEYS = tuple(f.name for f in fields(Lateral))
_TILT_KEYS = tuple(f.name for f in fields(Tilt))


# ---------------------------------------------------------------------------- parsing


def _num(d: dict[str, Any], key: str, where: str, default: float | None = None) -> float:
    if key not in d:
        if default is None:
            raise SceneError(f"{where}.{key}: missing")
        return default
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise SceneError(f"{where}.{key} = {v!r}: must be a finite number")
    return float(v)


def _vec(d: dict[str, Any], key: str, where: str, n: int, default: tuple[float, ...]) -> Any:
    if key not in d:
        return default
    v = d[key]
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise SceneError(f"{where}.{key} = {v!r}: must be a list of {n} numbers")
    out = []
    for x in v:
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise SceneError(f"{where}.{key} = {v!r}: must be a list of {n} finite numbers")
        out.append(float(x))
    return tuple(out)


def _profile(d: dict[str, Any], where: str, default: str) -> Profile:
    v = d.get("profile", default)
    if v not in PROFILES:
        raise SceneError(f"{where}.profile = {v!r}: must be one of {', '.join(PROFILES)}")
    return v  # type: ignore[no-any-return]


def _fields(v: Any, keys: tuple[str, ...], where: str) -> dict[str, Any]:
    """``v`` checked as a dict holding only ``keys``."""
    if not isinstance(v, dict):
        raise SceneError(f"{where} = {v!r}: must be a dict")
    for k in v:
        if k not in keys:
            raise SceneError(f"{where}.{k}: unknown field (known: {', '.join(keys)})")
    return v


def _part(
    d: dict[str, Any], key: str, keys: tuple[str, ...], where: str
) -> tuple[dict[str, Any], str] | None:
    """``d[key]`` checked by :func:`_fields`, with its path for messages; None when absent."""
    if d.get(key) is None:
        return None
    w = f"{where}.{key}"
    return _fields(d[key], keys, w), w


def parse_motion(motion: dict[str, Any], where: str = "motion") -> MotionLaw:
    """Validate a wire motion dict (module doc); ``SceneError`` names the field and value."""
    _fields(
        motion,
        ("type", "epoch_ns", "base_position_m", "base_orientation_xyzw", "lateral", "tilt"),
        where,
    )
    kind = motion.get("type", "composite")
    if kind != "composite":
        raise SceneError(f"{where}.type = {kind!r}: must be 'composite'")
    epoch = motion.get("epoch_ns", 0)
    if isinstance(epoch, bool) or not isinstance(epoch, int):
        raise SceneError(f"{where}.epoch_ns = {epoch!r}: must be an integer")
    lateral = None
    part = _part(motion, "lateral", _LATERAL_KEYS, where)
    if part is not None:
        lat, w = part
        amp = _num(lat, "amplitude_m", w)
        speed = _num(lat, "speed_m_s", w)
        if amp < 0.0:
            raise SceneError(f"{w}.amplitude_m = {amp}: must be >= 0")
        if speed <= 0.0:
            raise SceneError(f"{w}.speed_m_s = {speed}: must be > 0")
        lateral = Lateral(
            _unit(_vec(lat, "axis", w, 3, (0.0, 1.0, 0.0)), f"{w}.axis"),
            amp,
            speed,
            _profile(lat, w, "triangle"),
            _num(lat, "phase_s", w, 0.0),
        )
    tilt = None
    part = _part(motion, "tilt", _TILT_KEYS, where)
    if part is not None:
        tl, w = part
        period = _num(tl, "period_s", w)
        if period <= 0.0:
            raise SceneError(f"{w}.period_s = {period}: must be > 0")
        tilt = Tilt(
            _unit(_vec(tl, "axis", w, 3, (1.0, 0.0, 0.0)), f"{w}.axis"),
            _num(tl, "amplitude_rad", w),
            period,
            _profile(tl, w, "sine"),
            _num(tl, "phase_s", w, 0.0),
        )
    base_q = _vec(motion, "base_orientation_xyzw", where, 4, (0.0, 0.0, 0.0, 1.0))
    qn = math.sqrt(sum(c * c for c in base_q))
    if abs(qn - 1.0) > 1e-3:
        raise SceneError(f"{where}.base_orientation_xyzw = {list(base_q)}: not a unit quaternion")
    return MotionLaw(
        lateral,
        tilt,
        int(epoch),
        _vec(motion, "base_position_m", where, 3, (0.0, 0.0, 0.0)),
        base_q,
    )
