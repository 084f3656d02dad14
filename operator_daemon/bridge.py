"""The device-bridge wire format, and a tiny example driver that speaks it.

An external driver process (a C/C++ Novint Falcon or Geomagic Touch driver, or
:class:`ExampleBridgeDriver` here) publishes the device state on ``Keys.device_state`` and
subscribes to the force on ``Keys.device_force``. Both are small fixed little-endian binary
messages (documented with an example driver loop in ``docs/device-bridge.md``):

State, driver → operator daemon (56 bytes, kinematic QoS: best effort, latest value wins)::

    0  u8   format version (BRIDGE_VERSION = 1)
    1  u8   kind = 1 (state)
    2  u8   buttons (bit i = button i pressed)
    3  u8   flags: bit 0 engaged (the hand is on the device / clutch pressed); bits 1-7 zero
    4  u32  sequence number (wraps)
    8  u64  driver time, ns (the driver's monotonic clock; informational)
    16 3×f32 position, m, device frame
    28 4×f32 orientation quaternion (x, y, z, w), device frame
    44 3×f32 linear velocity, m/s, device frame

Force, operator daemon → driver (36 bytes)::

    0  u8   format version (1)
    1  u8   kind = 2 (force)
    2  u8   flags: bit 0 saturated at the device's maximum force; bits 1-7 zero
    3  u8   reserved (0)
    4  u32  sequence number
    8  u32  echo: sequence number of the newest state the force was computed from
             (0xFFFFFFFF = none)
    12 u32  reserved (0)
    16 u64  operator daemon time, ns
    24 3×f32 force, N, device frame (to be applied to the hand)

Decoders raise only :class:`~shared.errors.WireError` (wrong length, version, kind, reserved
bits, non-finite values, non-unit quaternion).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from shared.errors import WireError
from shared.keys import Keys
from shared.transport import DataClass, FifoInbox, Transport

BRIDGE_VERSION = 1
KIND_STATE = 1
KIND_FORCE = 2
ECHO_NONE = 0xFFFFFFFF

_STATE = struct.Struct("<BBBBIQ3f4f3f")
_FORCE = struct.Struct("<BBBBIIIQ3f")
STATE_SIZE = _STATE.size
FORCE_SIZE = _FORCE.size
assert STATE_SIZE == 56 and FORCE_SIZE == 36

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class BridgeState:
    """One device state message (device frame)."""

    seq: int
    driver_ns: int
    position_m: Vec3
    orientation_xyzw: Quat
    velocity_m_s: Vec3
    buttons: int = 0
    engaged: bool = True


@dataclass(frozen=True, slots=True)
class BridgeForce:
    """One force command message (device frame)."""

    seq: int
    echo_seq: int
    operator_ns: int
    force_n: Vec3
    saturated: bool = False


def _finite(values: tuple[float, ...], what: str) -> None:
    for v in values:
        if not math.isfinite(v):
            raise WireError(f"bridge {what}: non-finite value {v!r}")


def encode_state(s: BridgeState) -> bytes:
    if not 0 <= s.buttons <= 0xFF:
        raise WireError(f"bridge state buttons = {s.buttons!r}: must be 0..255")
    vals = (*s.position_m, *s.orientation_xyzw, *s.velocity_m_s)
    _finite(vals, "state")
    try:
        return _STATE.pack(
            BRIDGE_VERSION,
            KIND_STATE,
            s.buttons,
            1 if s.engaged else 0,
            s.seq & 0xFFFFFFFF,
            s.driver_ns & 0xFFFFFFFFFFFFFFFF,
            *vals,
        )
    except struct.error as err:
        raise WireError(f"bridge state: {err}") from None


def decode_state(data: bytes) -> BridgeState:
    if len(data) != STATE_SIZE:
        raise WireError(f"bridge state of {len(data)} bytes: expected {STATE_SIZE}")
    v = _STATE.unpack(data)
    if v[0] != BRIDGE_VERSION or v[1] != KIND_STATE:
        raise WireError(f"bridge state: version {v[0]} kind {v[1]}, expected 1 and 1")
    if v[3] & 0xFE:
        raise WireError(f"bridge state: reserved flag bits set ({v[3]:#x})")
    floats = v[6:]
    _finite(floats, "state")
    q = floats[3:7]
    n2 = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]
    if abs(n2 - 1.0) > 1e-3:
        raise WireError(f"bridge state: orientation {q!r} is not a unit quaternion")
    n = math.sqrt(n2)
    return BridgeState(
        seq=v[4],
        driver_ns=v[5],
        position_m=(floats[0], floats[1], floats[2]),
        orientation_xyzw=(q[0] / n, q[1] / n, q[2] / n, q[3] / n),
        velocity_m_s=(floats[7], floats[8], floats[9]),
        buttons=v[2],
        engaged=bool(v[3] & 1),
    )


def encode_force(f: BridgeForce) -> bytes:
    _finite(f.force_n, "force")
    try:
        return _FORCE.pack(
            BRIDGE_VERSION,
            KIND_FORCE,
            1 if f.saturated else 0,
            0,
            f.seq & 0xFFFFFFFF,
            f.echo_seq & 0xFFFFFFFF,
            0,
            f.operator_ns & 0xFFFFFFFFFFFFFFFF,
            *f.force_n,
        )
    except struct.error as err:
        raise WireError(f"bridge force: {err}") from None


def decode_force(data: bytes) -> BridgeForce:
    if len(data) != FORCE_SIZE:
        raise WireError(f"bridge force of {len(data)} bytes: expected {FORCE_SIZE}")
    v = _FORCE.unpack(data)
    if v[0] != BRIDGE_VERSION or v[1] != KIND_FORCE:
        raise WireError(f"bridge force: version {v[0]} kind {v[1]}, expected 1 and 2")
    if v[2] & 0xFE or v[3] or v[6]:
        raise WireError("bridge force: reserved bits set")
    force = (v[8], v[9], v[10])
    _finite(force, "force")
    return BridgeForce(
        seq=v[4], echo_seq=v[5], operator_ns=v[7], force_n=force, saturated=bool(v[2] & 1)
    )


class ExampleBridgeDriver:
    """A stand-in for a real device driver: moves the "hand" on a horizontal circle and
    records the forces it receives. Time is an argument; call :meth:`step` every period.

    Real drivers do the same loop (see docs/device-bridge.md): read the device, publish a
    state, apply the newest force received.
    """

    def __init__(
        self,
        transport: Transport,
        keys: Keys,
        center_m: Vec3 = (0.35, 0.0, 0.10),
        radius_m: float = 0.02,
        period_s: float = 2.0,
    ) -> None:
        self._pub = transport.publisher(keys.device_state, DataClass.KINEMATIC)
        self._forces = FifoInbox()
        self._sub = transport.subscribe(keys.device_force, self._forces)
        self.center_m = center_m
        self.radius_m = radius_m
        self.period_s = period_s
        self.seq = 0
        self.sent_ns: dict[int, int] = {}
        self.forces: list[BridgeForce] = []
        self.malformed = 0

    def position_at(self, t_s: float) -> Vec3:
        a = 2.0 * math.pi * t_s / self.period_s
        c = self.center_m
        return (c[0] + self.radius_m * math.cos(a), c[1] + self.radius_m * math.sin(a), c[2])

    def step(self, now_ns: int) -> None:
        """Publish one state and collect the forces that arrived."""
        t_s = now_ns / 1e9
        w = 2.0 * math.pi / self.period_s
        a = w * t_s
        vel = (-self.radius_m * w * math.sin(a), self.radius_m * w * math.cos(a), 0.0)
        state = BridgeState(self.seq, now_ns, self.position_at(t_s), (0.0, 0.0, 0.0, 1.0), vel)
        self._pub.put(encode_state(state))
        self.sent_ns[self.seq] = now_ns
        self.seq = (self.seq + 1) & 0xFFFFFFFF
        for rec in self._forces.drain():
            try:
                self.forces.append(decode_force(rec.payload))
            except WireError:
                self.malformed += 1

    def close(self) -> None:
        self._sub.undeclare()
