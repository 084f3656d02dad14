"""Control modes (spec 03): how the haptic device's pose becomes the robot's target pose.

:class:`ModeMapper` is pure: ``update(device_pos, device_quat, engaged, now_ns)`` returns
``(target_pos, target_quat, active)``. Quaternions are xyzw; positions in metres, world frame.

Modes (:class:`ControlMode`):

- ``direct`` (the MMT default): target position = device position + offset, target rotation =
  R_offset·R_device. The offset is zero (identity) at start, so the robot follows the device absolutely; it is re-taken only on a mode
  or lock switch (so that switching never makes the target jump) and by :meth:`ModeMapper.reset`.
- ``proportional``: at every engage the device pose and the current target become anchors;
  target = robot anchor + scale·(device − device anchor), rotation likewise
  (R_target = ΔR·R_robot_anchor with ΔR = R_device·R_device_anchor⁻¹, world frame). Releasing
  and re-engaging is a clutch.
- ``velocity`` ("drag and drop", for fine work): the target moves only by the device's motion
  over the last step, times ``velocity_gain``; steps below ``velocity_deadband_m`` are ignored
  and a gap longer than ``max_step_gap_ms`` between updates contributes nothing.

Engage / deadman: while not engaged the target is held and ``active`` is False. Switching mode
or lock while engaged re-anchors at the current pose: no jump. Axis locks
(:class:`AxisLock`) restrict each step's change of the target: translation only, rotation only,
or translation along the target's tool z axis only. (Spec 03's "last joint only" lock is a
joint-space lock and belongs to the robot side; it is not a pose mapping.)

:class:`ModeStage` is the operator core's use of the mapper: it sits between the device
reading and everything the core renders and publishes, and is the identity (costing nothing)
until a mode or lock is switched from plain direct.
"""

from __future__ import annotations

import logging
from enum import StrEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field

from operator_daemon.devices import DeviceState
from operator_daemon.frames import Vec3
from shared import quat
from shared.config import Frozen
from shared.quat import Quat

Vec = NDArray[np.float64]
log = logging.getLogger("operator_daemon.core")  # switches are the operator core's events


class ControlMode(StrEnum):
    DIRECT = "direct"
    PROPORTIONAL = "proportional"
    VELOCITY = "velocity"


class AxisLock(StrEnum):
    NONE = "none"
    TRANSLATION_ONLY = "translation"
    ROTATION_ONLY = "rotation"
    TOOL_Z_ONLY = "tool_z"


class ModesConfig(Frozen):
    """Control-mode parameters."""

    mode: ControlMode = ControlMode.DIRECT
    lock: AxisLock = AxisLock.NONE
    proportional_scale: float = Field(default=1.0, gt=0.0)
    velocity_gain: float = Field(default=0.5, gt=0.0)
    velocity_deadband_m: float = Field(default=0.0, ge=0.0)
    max_step_gap_ms: float = Field(default=100.0, gt=0.0)


def _vec3(x: ArrayLike) -> Vec:
    return np.asarray(x, dtype=float).reshape(3).copy()


def _rot(q: ArrayLike) -> Quat:
    """A unit xyzw quaternion of plain floats (the mapper runs in the 1 kHz tick:
    ``shared.quat``, tested against scipy, not scipy's ``Rotation``)."""
    return quat.normalize(np.asarray(q, dtype=float).reshape(4))


class ModeMapper:
    """Device pose → robot target pose (see the module docstring)."""

    def __init__(
        self,
        config: ModesConfig | None = None,
        initial_pos: ArrayLike = (0.0, 0.0, 0.0),
        initial_quat: ArrayLike = (0.0, 0.0, 0.0, 1.0),
    ) -> None:
        self.config = config or ModesConfig()
        self.mode = self.config.mode
        self.lock = self.config.lock
        self._target_pos = _vec3(initial_pos)
        self._target_rot = _rot(initial_quat)
        # direct-mode registration: target = device_pos + reg_pos, reg_rot·device_rot
        self._reg_pos = np.zeros(3)
        self._reg_rot = quat.IDENTITY
        self._dev_anchor_pos = np.zeros(3)
        self._dev_anchor_rot = quat.IDENTITY
        self._rob_anchor_pos = self._target_pos.copy()
        self._rob_anchor_rot = self._target_rot
        self._last_dev: tuple[Vec, Quat] | None = None
        self._last_ns: int | None = None
        self._engaged = False
        self._reanchor = False

    @property
    def target(self) -> tuple[Vec, Vec]:
        return self._target_pos.copy(), np.array(self._target_rot)

    @property
    def engaged(self) -> bool:
        return self._engaged

    def set_mode(self, mode: ControlMode | str, now_ns: int) -> None:
        """Switch mode; while engaged the next update re-anchors at the current pose."""
        new = ControlMode(mode)
        if new != self.mode:
            self.mode = new
            self._reanchor = True
        if self._last_ns is None:
            self._last_ns = now_ns

    def set_lock(self, lock: AxisLock | str) -> None:
        """Change the axis lock; re-anchors like a mode switch (no jump when released)."""
        new = AxisLock(lock)
        if new != self.lock:
            self.lock = new
            self._reanchor = True

    def reset(self, target_pos: ArrayLike, target_quat: ArrayLike) -> None:
        """Set the target (e.g. to the robot's measured pose) and drop all anchors; direct
        mode's registration becomes the identity again."""
        self._target_pos = _vec3(target_pos)
        self._target_rot = _rot(target_quat)
        self._reg_pos = np.zeros(3)
        self._reg_rot = quat.IDENTITY
        self._engaged = False
        self._last_dev = None

    # ------------------------------------------------------------------ update

    def update(
        self, device_pos: ArrayLike, device_quat: ArrayLike, engaged: bool, now_ns: int
    ) -> tuple[Vec, Vec, bool]:
        """One step: the robot target pose and whether motion is active."""
        dpos, drot = _vec3(device_pos), _rot(device_quat)
        if not engaged:
            self._engaged = False
            self._last_dev = (dpos, drot)
            self._last_ns = now_ns
            return self._target_pos.copy(), np.array(self._target_rot), False
        if not self._engaged:  # engage edge (a switch made while released re-registers too)
            self._anchor(dpos, drot, engage=not self._reanchor)
        elif self._reanchor:
            self._anchor(dpos, drot, engage=False)
        self._engaged = True
        self._reanchor = False

        if self.mode == ControlMode.DIRECT:
            prop_pos = self._reg_pos + dpos
            prop_rot = quat.mul(self._reg_rot, drot)
        elif self.mode == ControlMode.PROPORTIONAL:
            scale = self.config.proportional_scale
            prop_pos = self._rob_anchor_pos + scale * (dpos - self._dev_anchor_pos)
            delta = quat.to_rotvec(quat.mul(drot, quat.conj(self._dev_anchor_rot)))
            scaled = quat.from_rotvec((delta[0] * scale, delta[1] * scale, delta[2] * scale))
            prop_rot = quat.mul(scaled, self._rob_anchor_rot)
        else:
            prop_pos, prop_rot = self._velocity_step(dpos, drot, now_ns)
        self._apply_lock(prop_pos, prop_rot)
        self._last_dev = (dpos, drot)
        self._last_ns = now_ns
        return self._target_pos.copy(), np.array(self._target_rot), True

    def _anchor(self, dpos: Vec, drot: Quat, *, engage: bool) -> None:
        self._dev_anchor_pos, self._dev_anchor_rot = dpos.copy(), drot
        self._rob_anchor_pos, self._rob_anchor_rot = self._target_pos.copy(), self._target_rot
        if not engage:
            # re-register direct mode (offset) so that the target does not move right now
            self._reg_rot = quat.mul(self._target_rot, quat.conj(drot))
            self._reg_pos = self._target_pos - dpos

    def _velocity_step(self, dpos: Vec, drot: Quat, now_ns: int) -> tuple[Vec, Quat]:
        cfg = self.config
        if self._last_dev is None or self._last_ns is None:
            return self._target_pos.copy(), self._target_rot
        if (now_ns - self._last_ns) / 1e6 > cfg.max_step_gap_ms:
            return self._target_pos.copy(), self._target_rot
        last_pos, last_rot = self._last_dev
        step = dpos - last_pos
        if float(np.linalg.norm(step)) <= cfg.velocity_deadband_m:
            step = np.zeros(3)
        g = cfg.velocity_gain
        r = quat.relative_rotvec(drot, last_rot)
        return (
            self._target_pos + g * step,
            quat.mul(quat.from_rotvec((r[0] * g, r[1] * g, r[2] * g)), self._target_rot),
        )

    def _apply_lock(self, prop_pos: Vec, prop_rot: Quat) -> None:
        if self.lock == AxisLock.NONE:
            self._target_pos, self._target_rot = prop_pos, prop_rot
        elif self.lock == AxisLock.TRANSLATION_ONLY:
            self._target_pos = prop_pos
        elif self.lock == AxisLock.ROTATION_ONLY:
            self._target_rot = prop_rot
        else:  # tool z only: the position change projected on the target's z axis
            z = np.array(quat.rotate(self._target_rot, (0.0, 0.0, 1.0)))
            self._target_pos = self._target_pos + float(np.dot(prop_pos - self._target_pos, z)) * z


class ModeStage:
    """The :class:`ModeMapper` applied to device readings, for the operator core.

    Plain direct (the MMT default, no lock) is the identity: :meth:`map` hands the reading
    back untouched until the first switch. A switch (:meth:`set_mode`, :meth:`set_lock`;
    counted as ``mode_switches`` in ``counters``) leaves the identity by re-anchoring the
    mapper at the last raw reading, so the target does not jump. Mapped readings carry the
    target's velocity by finite difference over the ticks it was active."""

    def __init__(self, mapper: ModeMapper, counters: dict[str, int]) -> None:
        self.mapper = mapper
        self._counters = counters
        self.identity = mapper.mode == ControlMode.DIRECT and mapper.lock == AxisLock.NONE
        self._raw_state: DeviceState | None = None
        self._mapped_last: tuple[Vec3, int] | None = None

    def _switching(
        self, what: str, old: ControlMode | AxisLock, new: ControlMode | AxisLock
    ) -> bool:
        """Whether a switch from ``old`` to ``new`` must reach the mapper: not when it changes
        nothing and the stage is still the identity. Before it does, the stage leaves the
        identity (re-anchoring the mapper at the last raw reading); a change is counted and
        logged."""
        if new == old and self.identity:
            return False
        if self.identity:
            self.identity = False
            raw = self._raw_state
            if raw is not None:
                self.mapper.reset(raw.position_m, raw.orientation_xyzw)
        if new != old:
            self._counters["mode_switches"] += 1
            log.info("%s %s -> %s", what, old.value, new.value)
        return True

    def set_mode(self, mode: ControlMode | str, now_ns: int) -> None:
        """Switch the control mode at run time (re-anchors: the target does not jump)."""
        new = ControlMode(mode)
        if self._switching("control mode", self.mapper.mode, new):
            self.mapper.set_mode(new, now_ns)

    def set_lock(self, lock: AxisLock | str) -> None:
        """Change the axis lock at run time (re-anchors like a mode switch)."""
        new = AxisLock(lock)
        if self._switching("axis lock", self.mapper.lock, new):
            self.mapper.set_lock(new)

    def map(self, state: DeviceState, now_ns: int) -> DeviceState:
        """The device reading mapped by the control mode (the identity in plain direct)."""
        self._raw_state = state
        if self.identity:
            return state
        pos, quat, active = self.mapper.update(
            state.position_m, state.orientation_xyzw, state.engaged, now_ns
        )
        tp: Vec3 = (float(pos[0]), float(pos[1]), float(pos[2]))
        vel: Vec3 = (0.0, 0.0, 0.0)
        last = self._mapped_last
        if active and last is not None and now_ns > last[1]:
            inv = 1e9 / (now_ns - last[1])
            lp = last[0]
            vel = ((tp[0] - lp[0]) * inv, (tp[1] - lp[1]) * inv, (tp[2] - lp[2]) * inv)
        self._mapped_last = (tp, now_ns)
        return DeviceState(
            tp,
            (float(quat[0]), float(quat[1]), float(quat[2]), float(quat[3])),
            vel,
            state.buttons,
            active,
            state.sample_ns,
            state.seq,
        )
