"""Haptic devices behind one contract, :class:`HapticDevice`, and their registry.

Implementations:

- :class:`ScriptedDevice` — follows a :class:`~operator_daemon.patterns.Path` (the built-in
  square-with-circle pattern, or a CSV path). With a *frame provider* (a callable returning
  the current pose of the twin board's drawing-surface frame) the path is followed in that
  moving frame: target = surface pose ∘ path point. Without one the path is in the world frame.
- :class:`ReplayDevice` — replays states recorded by :class:`DeviceRecorder`.
- :class:`BridgeDevice` — an external driver process over the transport
  (``Keys.device_state`` in, ``Keys.device_force`` out; format in :mod:`operator_daemon.bridge`).

Every device reports positions in the **world frame**; a bridge device maps its device frame
into the world with ``scale`` and ``offset_m`` (world = offset + scale · device).
"""

from __future__ import annotations

import bisect
import csv
import io
import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Literal

from pydantic import Field, model_validator

from operator_daemon import bridge
from operator_daemon.frames import IDENTITY_Q, Pose, Quat, Vec3, transform_point
from operator_daemon.patterns import CsvPath, Path, Pattern, PatternConfig
from shared.config import Frozen
from shared.errors import ConfigError, DeviceError, WireError
from shared.files import check_position_m, read_text
from shared.keys import Keys
from shared.transport import DataClass, RingInbox, Transport

FrameProvider = Callable[[], Pose | None]
"""Returns the current pose (world) of the frame a path is drawn in, or None if unknown."""


@dataclass(frozen=True, slots=True)
class DeviceState:
    """One reading of a haptic device, in the world frame.

    ``sample_ns`` is when the reading was taken, on the caller's clock (the loop's ``now_ns``
    for local devices, the arrival time for a bridge): loop A (device sample → force out)
    starts there. ``engaged`` means the operator's hand is on the device (clutch); a
    disengaged device gets no force and the remote robot holds.
    """

    position_m: Vec3
    orientation_xyzw: Quat
    velocity_m_s: Vec3
    buttons: int
    engaged: bool
    sample_ns: int
    seq: int = 0


@dataclass(frozen=True, slots=True)
class Workspace:
    """The axis-aligned box (world frame) the device can reach."""

    min_m: Vec3
    max_m: Vec3

    def contains(self, p: Vec3) -> bool:
        return all(lo <= v <= hi for lo, v, hi in zip(self.min_m, p, self.max_m, strict=True))


class HapticDevice(ABC):
    """A haptic device (or a script standing in for one).

    The operator core calls :meth:`read` once per 1 ms tick, renders a force against the twin
    and calls :meth:`write_force` in the same tick. Implementations never block and never read
    a clock: time is passed in.
    """

    @property
    @abstractmethod
    def max_force_n(self) -> float:
        """The largest force magnitude (N) the device can display; the renderer caps at it."""

    @property
    @abstractmethod
    def workspace(self) -> Workspace:
        """The reachable region, world frame."""

    @abstractmethod
    def read(self, now_ns: int) -> DeviceState:
        """The device's current pose, velocity, buttons and engagement at ``now_ns``."""

    @abstractmethod
    def write_force(self, force_n: Vec3, now_ns: int) -> None:
        """Display ``force_n`` (world frame, already capped at :attr:`max_force_n`)."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release resources (subscriptions, files). Idempotent."""


class _FixedLimits(HapticDevice):
    """The devices here: a force cap and a workspace fixed when the device is built (a
    workspace of None is the ±1 m box)."""

    def __init__(self, max_force_n: float, workspace: Workspace | None) -> None:
        self._max_force_n = max_force_n
        self._workspace = workspace or Workspace((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0))

    @property
    def max_force_n(self) -> float:
        return self._max_force_n

    @property
    def workspace(self) -> Workspace:
        return self._workspace


# ---------------------------------------------------------------------------- config


class DeviceConfig(Frozen):
    """Which device the operator daemon drives, and its parameters."""

    kind: Literal["scripted", "csv", "replay", "bridge"] = "scripted"
    pattern: PatternConfig = PatternConfig()
    csv_path: FsPath | None = None
    csv_frame: Literal["world", "board"] = "world"
    replay_path: FsPath | None = None
    max_force_n: float = Field(default=10.0, gt=0.0, le=100.0)
    workspace_min_m: tuple[float, float, float] = (0.0, -0.5, -0.1)
    workspace_max_m: tuple[float, float, float] = (0.8, 0.5, 0.8)
    home_position_m: tuple[float, float, float] = (0.35, 0.0, 0.20)
    scale: float = Field(default=1.0, gt=0.0)
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    stale_timeout_ms: float = Field(default=50.0, gt=0.0)
    record_path: FsPath | None = Field(
        default=None, description="record every device state to this CSV (for replay)"
    )

    @model_validator(mode="after")
    def _check_kind(self) -> DeviceConfig:
        if self.kind == "csv" and self.csv_path is None:
            raise ValueError("device.kind = 'csv' needs device.csv_path")
        if self.kind == "replay" and self.replay_path is None:
            raise ValueError("device.kind = 'replay' needs device.replay_path")
        return self


# ---------------------------------------------------------------------------- scripted


class ScriptedDevice(_FixedLimits):
    """Follows ``path`` from the first :meth:`read`, in the frame given by ``frame``.

    While ``frame`` returns None (no twin board yet) the script does not start: the device
    hovers at ``home_position_m``, disengaged. Once the frame is known the device first glides,
    still disengaged, from there to the path's first point at ``approach_speed_m_s`` (a hand
    does not jump: the receivers reject a sample that moves faster than one could,
    ``shared.plausibility``), then the script starts. Velocity is the finite difference of
    successive targets. ``engaged`` is True while the script runs (pass ``engage_from_path=True`` to take
    it from the path's pen flag, as CSV paths with an ``engage`` column do); button 0 carries
    the pen flag.
    """

    def __init__(
        self,
        path: Path,
        frame: FrameProvider | None = None,
        *,
        max_force_n: float = 10.0,
        workspace: Workspace | None = None,
        home_position_m: Vec3 = (0.35, 0.0, 0.20),
        engage_from_path: bool = False,
        approach_speed_m_s: float = 0.25,
    ) -> None:
        self.path = path
        self._frame = frame
        super().__init__(max_force_n, workspace)
        self._home = home_position_m
        self._engage_from_path = engage_from_path
        self._approach_speed = approach_speed_m_s
        self._glide_ns: int | None = None  # when the glide to the first point began
        self._glide_s = 0.0
        self.start_ns: int | None = None
        self._last_pos: Vec3 | None = None
        self._last_ns = 0
        self.last_force_n: Vec3 = (0.0, 0.0, 0.0)
        self._seq = 0

    def path_time_s(self, now_ns: int) -> float:
        """Seconds along the path at ``now_ns`` (0 before the start)."""
        return 0.0 if self.start_ns is None else (now_ns - self.start_ns) / 1e9

    def finished(self, now_ns: int) -> bool:
        return self.start_ns is not None and self.path_time_s(now_ns) >= self.path.duration_s

    def read(self, now_ns: int) -> DeviceState:
        self._seq += 1
        pose: Pose | None
        pose = ((0.0, 0.0, 0.0), IDENTITY_Q) if self._frame is None else self._frame()
        if pose is None:
            self._last_pos = None
            return DeviceState(self._home, IDENTITY_Q, (0.0, 0.0, 0.0), 0, False, now_ns, self._seq)
        gliding = False
        if self.start_ns is None and self._frame is None:
            self.start_ns = now_ns  # no frame to wait for: the first read is the first point
        if self.start_ns is None:
            p0 = self.path.sample(0.0)
            first = transform_point(pose, (p0.x_m, p0.y_m, p0.z_m))
            if self._glide_ns is None:
                self._glide_ns = now_ns
                self._glide_s = math.dist(self._home, first) / self._approach_speed
            f = (now_ns - self._glide_ns) / 1e9 / self._glide_s if self._glide_s > 0 else 1.0
            if f < 1.0:
                gliding = True
                h = self._home
                pos = (
                    h[0] + (first[0] - h[0]) * f,
                    h[1] + (first[1] - h[1]) * f,
                    h[2] + (first[2] - h[2]) * f,
                )
            else:
                self.start_ns = now_ns
        if not gliding:
            pt = self.path.sample(self.path_time_s(now_ns))
            pos = transform_point(pose, (pt.x_m, pt.y_m, pt.z_m))
        if self._last_pos is None or now_ns <= self._last_ns:
            vel: Vec3 = (0.0, 0.0, 0.0)
        else:
            inv_dt = 1e9 / (now_ns - self._last_ns)
            lp = self._last_pos
            vel = ((pos[0] - lp[0]) * inv_dt, (pos[1] - lp[1]) * inv_dt, (pos[2] - lp[2]) * inv_dt)
        self._last_pos, self._last_ns = pos, now_ns
        if gliding:
            return DeviceState(pos, pose[1], vel, 0, False, now_ns, self._seq)
        engaged = pt.pen_down if self._engage_from_path else True
        return DeviceState(pos, pose[1], vel, 1 if pt.pen_down else 0, engaged, now_ns, self._seq)

    def write_force(self, force_n: Vec3, now_ns: int) -> None:
        self.last_force_n = force_n


# ---------------------------------------------------------------------------- record / replay

_REC_HEADER = (
    "t_ns",
    "x_m",
    "y_m",
    "z_m",
    "qx",
    "qy",
    "qz",
    "qw",
    "vx_m_s",
    "vy_m_s",
    "vz_m_s",
    "buttons",
    "engaged",
)


class DeviceRecorder:
    """Keeps the device states of a run, and writes them as CSV (header :data:`_REC_HEADER`,
    times relative to the first state) for :class:`ReplayDevice`."""

    def __init__(self) -> None:
        self.states: list[DeviceState] = []

    def record(self, state: DeviceState) -> None:
        self.states.append(state)

    def write_csv(self, path: FsPath) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        t0 = self.states[0].sample_ns if self.states else 0
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(_REC_HEADER)
            for s in self.states:
                w.writerow(
                    (
                        s.sample_ns - t0,
                        *s.position_m,
                        *s.orientation_xyzw,
                        *s.velocity_m_s,
                        s.buttons,
                        int(s.engaged),
                    )
                )


class ReplayDevice(_FixedLimits):
    """Replays a recording: positions interpolated linearly in time from the first read,
    orientation, velocity, buttons and engagement held from the latest recorded row."""

    def __init__(
        self,
        rows: list[DeviceState],
        *,
        max_force_n: float = 10.0,
        workspace: Workspace | None = None,
    ) -> None:
        if not rows:
            raise ConfigError("a replay needs at least one recorded state")
        self.rows = rows
        self._times = [r.sample_ns for r in rows]
        super().__init__(max_force_n, workspace)
        self.start_ns: int | None = None
        self.last_force_n: Vec3 = (0.0, 0.0, 0.0)
        self._seq = 0

    @classmethod
    def load(cls, path: FsPath, **kwargs: object) -> ReplayDevice:
        """Read a :class:`DeviceRecorder` CSV; a missing, unreadable or non-UTF-8 file, a bad
        row or a position outside ±10 m is a ConfigError naming file, line and column."""
        rows: list[DeviceState] = []
        text = read_text(path, "replay file", ConfigError)
        try:
            reader = csv.reader(io.StringIO(text, newline=""))
            header = next(reader, None)
            if header is None or tuple(header) != _REC_HEADER:
                raise ConfigError(
                    f"replay file {str(path)!r}: header must be {','.join(_REC_HEADER)}"
                )
            for line, rec in enumerate(reader, start=2):
                where = f"replay file {str(path)!r} line {line}"
                try:
                    v = [float(x) for x in rec]
                    if len(v) != len(_REC_HEADER) or not all(math.isfinite(x) for x in v):
                        raise ValueError(f"expected {len(_REC_HEADER)} finite numbers")
                except ValueError as err:
                    raise ConfigError(f"{where}: {err}") from None
                for col in (1, 2, 3):
                    check_position_m(v[col], _REC_HEADER[col], where, ConfigError)
                rows.append(
                    DeviceState(
                        (v[1], v[2], v[3]),
                        (v[4], v[5], v[6], v[7]),
                        (v[8], v[9], v[10]),
                        int(v[11]),
                        bool(v[12]),
                        int(v[0]),
                    )
                )
        except csv.Error as err:
            raise ConfigError(f"replay file {str(path)!r}: {err}") from None
        return cls(rows, **kwargs)  # type: ignore[arg-type]

    @property
    def duration_s(self) -> float:
        return (self._times[-1] - self._times[0]) / 1e9

    def read(self, now_ns: int) -> DeviceState:
        if self.start_ns is None:
            self.start_ns = now_ns
        self._seq += 1
        t = self._times[0] + (now_ns - self.start_ns)
        i = bisect.bisect_right(self._times, t) - 1
        i = max(0, min(i, len(self.rows) - 1))
        a = self.rows[i]
        pos = a.position_m
        if i + 1 < len(self.rows):
            b = self.rows[i + 1]
            u = (t - a.sample_ns) / (b.sample_ns - a.sample_ns)
            pos = tuple(
                pa + u * (pb - pa) for pa, pb in zip(a.position_m, b.position_m, strict=True)
            )  # type: ignore[assignment]
        return DeviceState(
            pos, a.orientation_xyzw, a.velocity_m_s, a.buttons, a.engaged, now_ns, self._seq
        )

    def write_force(self, force_n: Vec3, now_ns: int) -> None:
        self.last_force_n = force_n


# ---------------------------------------------------------------------------- bridge


class BridgeDevice(_FixedLimits):
    """An external driver over the transport (see :mod:`operator_daemon.bridge`).

    :meth:`read` takes the newest valid state from a latest-value inbox (malformed messages
    are counted in ``malformed`` and dropped). Before the first state, or when no state has
    arrived for ``stale_timeout_ms``, the device reads as disengaged (no force is rendered and
    the robot holds). :meth:`write_force` publishes the force, mapped back to the device
    frame (divided by nothing: forces are not scaled), with the echo of the state it used.
    """

    def __init__(
        self,
        transport: Transport,
        keys: Keys,
        *,
        max_force_n: float = 10.0,
        workspace: Workspace | None = None,
        scale: float = 1.0,
        offset_m: Vec3 = (0.0, 0.0, 0.0),
        stale_timeout_ms: float = 50.0,
        home_position_m: Vec3 = (0.35, 0.0, 0.20),
    ) -> None:
        self._inbox = RingInbox(maxlen=8)
        self._sub = transport.subscribe(keys.device_state, self._inbox)
        self._pub = transport.publisher(keys.device_force, DataClass.KINEMATIC)
        super().__init__(max_force_n, workspace)
        self._scale = scale
        self._offset = offset_m
        self._stale_ns = int(stale_timeout_ms * 1e6)
        self._last: DeviceState | None = None
        self._home = home_position_m
        self._force_seq = 0
        self.malformed = 0
        self.received = 0
        self.stale = False

    def read(self, now_ns: int) -> DeviceState:
        for rec in self._inbox.drain():
            try:
                msg = bridge.decode_state(rec.payload)
            except WireError:
                self.malformed += 1
                continue
            self.received += 1
            s, o = self._scale, self._offset
            p = msg.position_m
            v = msg.velocity_m_s
            self._last = DeviceState(
                (o[0] + s * p[0], o[1] + s * p[1], o[2] + s * p[2]),
                msg.orientation_xyzw,
                (s * v[0], s * v[1], s * v[2]),
                msg.buttons,
                msg.engaged,
                rec.arrival_ns,
                msg.seq,
            )
        last = self._last
        if last is None:
            return DeviceState(self._home, IDENTITY_Q, (0.0, 0.0, 0.0), 0, False, now_ns, 0)
        self.stale = now_ns - last.sample_ns > self._stale_ns
        if self.stale and last.engaged:
            return DeviceState(
                last.position_m,
                last.orientation_xyzw,
                (0.0, 0.0, 0.0),
                last.buttons,
                False,
                last.sample_ns,
                last.seq,
            )
        return last

    def write_force(self, force_n: Vec3, now_ns: int) -> None:
        echo = self._last.seq if self._last is not None else bridge.ECHO_NONE
        mag = math.sqrt(force_n[0] ** 2 + force_n[1] ** 2 + force_n[2] ** 2)
        msg = bridge.BridgeForce(
            self._force_seq, echo, now_ns, force_n, mag >= self._max_force_n * 0.999
        )
        self._force_seq = (self._force_seq + 1) & 0xFFFFFFFF
        try:
            self._pub.put(bridge.encode_force(msg))
        except WireError as err:
            raise DeviceError(f"bridge force {force_n!r} cannot be sent: {err}") from None

    def close(self) -> None:
        self._sub.undeclare()


def make_device(
    cfg: DeviceConfig,
    *,
    transport: Transport,
    keys: Keys,
    board_frame: FrameProvider | None,
) -> HapticDevice:
    """Build the device ``cfg`` names. Scripted patterns (and CSV paths with
    ``csv_frame = 'board'``) follow ``board_frame``; files are read now (ConfigError if bad)."""
    ws = Workspace(cfg.workspace_min_m, cfg.workspace_max_m)
    if cfg.kind in ("scripted", "csv"):
        path: Path
        if cfg.kind == "scripted":
            path, frame = Pattern.from_config(cfg.pattern), board_frame
        else:
            assert cfg.csv_path is not None  # checked by the config validator
            path = CsvPath.load(cfg.csv_path)
            frame = board_frame if cfg.csv_frame == "board" else None
        return ScriptedDevice(
            path,
            frame,
            max_force_n=cfg.max_force_n,
            workspace=ws,
            home_position_m=cfg.home_position_m,
            engage_from_path=cfg.kind == "csv",  # a CSV path's engage column
        )
    if cfg.kind == "replay":
        assert cfg.replay_path is not None
        return ReplayDevice.load(cfg.replay_path, max_force_n=cfg.max_force_n, workspace=ws)
    return BridgeDevice(
        transport,
        keys,
        max_force_n=cfg.max_force_n,
        workspace=ws,
        scale=cfg.scale,
        offset_m=cfg.offset_m,
        stale_timeout_ms=cfg.stale_timeout_ms,
        home_position_m=cfg.home_position_m,
    )


__all__ = [
    "BridgeDevice",
    "DeviceConfig",
    "DeviceRecorder",
    "DeviceState",
    "FrameProvider",
    "HapticDevice",
    "ReplayDevice",
    "ScriptedDevice",
    "Workspace",
    "make_device",
]
