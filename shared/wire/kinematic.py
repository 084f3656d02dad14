"""Hot-path kinematic samples: a compact, fixed, little-endian binary layout.

One operator or remote sample describing one object is exactly **64 bytes** (spec 01: keep
kinematic packets at or below 64 B on cellular links). Every value is quantised; the
resolutions are part of the format:

=================  =====================  ===============  ===================================
quantity           wire type              resolution       range / out of range
=================  =====================  ===============  ===================================
position           3 × int24 (9 B)        5 µm             −41.94304 … +41.943035 m;
                                                           outside → WireError
orientation        48-bit smallest-three  0.0026° mean,    unit quaternion; see below
                   (6 B)                  < 0.0085° worst
linear velocity    3 × int16 (6 B)        0.1 mm/s         −3.2768 … +3.2767 m/s, saturating
force              3 × int16 (6 B)        1 mN             −32.768 … +32.767 N, saturating
torque             3 × int16 (6 B)        0.1 mN·m         −3.2768 … +3.2767 N·m, saturating
object version     uint16                 low 16 bits      compare mod 2**16 (version_matches)
echo hold time     uint16                 1 µs             0..65 535 µs, saturating
=================  =====================  ===============  ===================================

Saturating fields clip to −32 768 … +32 767 steps instead of failing (so every code the
decoder accepts is one the encoder produces): a velocity or force beyond the
range is a fault the receiver sees as "at least this much". Non-finite values (NaN, ±inf) are
never saturated: encoding them raises :class:`~shared.errors.WireError`.

Orientation is a unit quaternion in **(x, y, z, w)** order (PyBullet's order). q and −q are the
same rotation, so the encoder flips the sign to make the largest-magnitude component positive,
then drops it and sends the other three, each in [−1/√2, 1/√2], as 15-bit codes
``round(c / step) + 16383`` in 0..32766 with step = (1/√2)/16383 ≈ 4.3e-5 (0 is exact; the code
32767 is invalid). The 48-bit field, least significant bit first: bits 0–14, 15–29, 30–44 are
the three kept components in increasing index order, bit 45 is reserved (0), bits 46–47 hold the
index of the dropped component. The receiver rebuilds it as √(1 − a² − b² − c²). Angle error measured over 200 000
random rotations: mean 0.0026°, p99 0.0047°, max 0.0069°; the worst case (all four components
of equal magnitude, where the rebuilt component collects the others' rounding) stays below
0.0085°. Decoded
quaternions are unit and have their largest component ≥ 0. Encoding accepts quaternions whose
norm is within :data:`UNIT_TOLERANCE` of 1 and normalises them.

Layouts (every integer little-endian; ``pose`` = position 9 B + orientation 6 B = 15 B; a
position is x, y, z as three consecutive two's-complement int24; the orientation is the 48-bit
field above in 6 bytes; velocities, forces and torques are x, y, z as int16):

Operator sample (kind 1), 45 + 19·n bytes::

    0  u8  format version (KINEMATIC_VERSION)
    1  u8  kind = 1
    2  u8  flags: bits 0-3 device buttons, bit 4 engaged, bits 5-7 reserved (0)
    3  u8  n objects
    4  u16 session tag (shared.keys.session_tag)
    6  u32 sequence number (0 .. 0xFFFFFFFE, see next_seq)
    10 u64 send time, sender monotonic clock, ns
    18 15B end-effector pose
    33 6B  end-effector linear velocity
    39 6B  predicted force (the force rendered against the twin)
    45     n × [u16 object id, u16 version (low 16 bits), 15B twin pose] = 19 B each

Remote sample (kind 2), 45 + 19·n bytes without the optional parts::

    0  u8  format version
    1  u8  kind = 2
    2  u8  flags: bit 0 has torque, bit 1 has velocities, bit 2 holding (watchdog stop),
               bit 3 monitor intervening, bit 4 in contact, bits 5-7 reserved (0)
    3  u8  n objects
    4  u16 session tag
    6  u32 sequence number
    10 u64 send time, sender monotonic clock, ns
    18 u32 echo: last operator sequence number received (0xFFFFFFFF = none yet)
    22 u16 echo hold: µs between receiving that operator sample and sending this one
    24 15B robot end-effector pose
    39 6B  measured tool force
    45 [6B measured tool torque]          if has torque
       [6B end-effector linear velocity]  if has velocities
       n × [u16 id, u16 version, 15B observed pose, [6B linear velocity if has velocities]]

The echo does not repeat the operator's send time: the operator keeps its own send times by
sequence number, so the round trip is ``receive_ns − send_ns[echo_seq] − echo_hold_us·1000``
without any clock offset. Only what the receiver cannot derive is sent.

Decoding validates the length exactly against the flags and object count, the version byte,
the kind, reserved bits, sequence numbers (0xFFFFFFFF is not one), duplicate object ids and
the quaternions (code 32767 invalid, reserved bit clear, dropped component the largest within
:data:`DECODE_QUAT_TOLERANCE`); it raises only WireError.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, fields

from shared.errors import WireError

KINEMATIC_VERSION = 1
KIND_OPERATOR = 1
KIND_REMOTE = 2

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

POSITION_RESOLUTION_M = 5e-6
VELOCITY_RESOLUTION_M_S = 1e-4
FORCE_RESOLUTION_N = 1e-3
TORQUE_RESOLUTION_NM = 1e-4
POSITION_LIMIT_M = (2**23 - 1) * POSITION_RESOLUTION_M  # +41.943035 m
POSITION_MIN_M = -(2**23) * POSITION_RESOLUTION_M  # −41.94304 m
VELOCITY_LIMIT_M_S = 32767 * VELOCITY_RESOLUTION_M_S
FORCE_LIMIT_N = 32767 * FORCE_RESOLUTION_N
TORQUE_LIMIT_NM = 32767 * TORQUE_RESOLUTION_NM
#: Encoding accepts quaternions with | |q| − 1 | ≤ this, and normalises them.
UNIT_TOLERANCE = 1e-3
#: Decoding rejects an orientation whose kept components exceed the rebuilt one by more.
DECODE_QUAT_TOLERANCE = 1e-3

SEQ_NONE = 0xFFFFFFFF
SEQ_MAX = 0xFFFFFFFE
ECHO_HOLD_MAX_US = 0xFFFF
MAX_OBJECTS = 255
SEND_NS_MAX = 2**63 - 1  # a decoded send time above this is refused (int64 everywhere after)

OP_BUTTONS_MASK = 0x0F
OP_ENGAGED = 0x10
OP_RESERVED = 0xE0
RM_HAS_TORQUE = 0x01
RM_HAS_VELOCITIES = 0x02
RM_HOLDING = 0x04
RM_MONITOR_INTERVENING = 0x08
RM_IN_CONTACT = 0x10
RM_RESERVED = 0xE0

_POS_SCALE = 1.0 / POSITION_RESOLUTION_M  # 200000.0, exact
_POS_MAX = 2**23 - 1
_POS_MIN = -(2**23)
_M24 = 0xFFFFFF
_SIGN24 = 0x800000
_VEL_SCALE = 1.0 / VELOCITY_RESOLUTION_M_S
_FORCE_SCALE = 1.0 / FORCE_RESOLUTION_N
_TORQUE_SCALE = 1.0 / TORQUE_RESOLUTION_NM
_I16 = 32767
_I16_MIN = -32768
_H = 1.0 / math.sqrt(2.0)
_QHALF = 16383  # component c is sent as round(c / _QSTEP) + _QHALF in 0..32766
_QSTEP = _H / _QHALF
_QSCALE = _QHALF / _H
_QTOP = 2 * _QHALF  # 32766; the code 32767 is invalid
_M15 = 0x7FFF
_N2_MIN = (1.0 - UNIT_TOLERANCE) ** 2
_N2_MAX = (1.0 + UNIT_TOLERANCE) ** 2
_U32 = 0xFFFFFFFF
_U64 = 2**64 - 1
_QSPARE = 1 << 13  # bit 45 of the field is bit 13 of its high u16

# header(4) tag seq send_ns | pos lo64 hi8 | quat lo32 hi16 | vel | force
_OP_HEAD = struct.Struct("<BBBBHIQQBIHhhhhhh")
# header(4) tag seq send_ns echo_seq echo_hold | pos | quat | force
_RM_HEAD = struct.Struct("<BBBBHIQIHQBIHhhh")
_OP_BODY = struct.Struct("<4xHIQQBIHhhhhhh")  # the same without the 4 header bytes
_RM_BODY = struct.Struct("<4xHIQIHQBIHhhh")
_OBJ = struct.Struct("<HHQBIH")
_OBJ_VEL = struct.Struct("<HHQBIHhhh")
_VEC16 = struct.Struct("<hhh")

OP_FIXED_SIZE = _OP_HEAD.size  # 45
RM_FIXED_SIZE = _RM_HEAD.size  # 45
OBJ_SIZE = _OBJ.size  # 19
VEC16_SIZE = _VEC16.size  # 6
assert OP_FIXED_SIZE == 45 and RM_FIXED_SIZE == 45 and OBJ_SIZE == 19


@dataclass(frozen=True, slots=True)
class ObjectState:
    """The pose (and, in remote samples, optionally the velocity) of one scene object.

    ``version`` is the object's model version; on the wire only its low 16 bits are kept, so a
    decoded ``version`` is in 0..65535 (compare with :func:`version_matches`).
    ``velocity_m_s`` must be None in operator samples; in remote samples it is present for
    every object exactly when the sample carries velocities.
    """

    object_id: int
    version: int
    position_m: Vec3
    orientation_xyzw: Quat
    velocity_m_s: Vec3 | None = None


@dataclass(frozen=True, slots=True)
class OperatorSample:
    """Operator → remote at 1 kHz: the operator's end-effector state and the twin poses the
    predicted force was rendered against (spec 02: Ŝ at the instant the sample was made)."""

    session_tag: int
    seq: int
    send_ns: int
    ee_position_m: Vec3
    ee_orientation_xyzw: Quat
    ee_velocity_m_s: Vec3
    predicted_force_n: Vec3
    buttons: int = 0
    engaged: bool = False
    objects: tuple[ObjectState, ...] = ()


@dataclass(frozen=True, slots=True)
class RemoteSample:
    """Remote → operator at 1 kHz: robot end-effector pose, measured tool wrench, observed
    object poses, and the echo used for round-trip measurement.

    ``echo_seq`` is None until an operator sample has been received. ``ee_velocity_m_s`` and
    every object's ``velocity_m_s`` are either all present or all None.
    """

    session_tag: int
    seq: int
    send_ns: int
    echo_seq: int | None
    echo_hold_us: int
    ee_position_m: Vec3
    ee_orientation_xyzw: Quat
    tool_force_n: Vec3
    tool_torque_nm: Vec3 | None = None
    ee_velocity_m_s: Vec3 | None = None
    objects: tuple[ObjectState, ...] = ()
    holding: bool = False
    monitor_intervening: bool = False
    in_contact: bool = False


KinematicSample = OperatorSample | RemoteSample
BytesLike = bytes | bytearray | memoryview


def next_seq(seq: int) -> int:
    """The sequence number after ``seq``: wraps from 0xFFFFFFFE to 0 (0xFFFFFFFF is the
    "no echo yet" marker and is never a sequence number)."""
    return 0 if seq >= SEQ_MAX else seq + 1


def kin_version(version: int) -> int:
    """The 16-bit form of a u32 model version carried in kinematic samples."""
    return version & 0xFFFF


def version_matches(wire_version: int, version: int) -> bool:
    """True when a kinematic sample's 16-bit version refers to model ``version``."""
    return (wire_version & 0xFFFF) == (version & 0xFFFF)


_RM_OPTIONAL = RM_HAS_VELOCITIES | RM_HAS_TORQUE


def find_sample_tail(data: bytes) -> tuple[int, int, int] | None:
    """(kind, session tag, sequence number) of a kinematic sample that ends ``data``, or None.

    For measurement only (the emulator's tap): a zenoh express frame carries one message
    whose payload comes last, so a datagram holding one of our samples ends with it. Every
    (kind, optional parts, object count) whose sample would end exactly at the end of
    ``data`` is tried, fewest objects first; its header must say the same."""
    end = len(data)
    opt = (0, RM_HAS_VELOCITIES, RM_HAS_TORQUE, RM_HAS_VELOCITIES | RM_HAS_TORQUE)
    for n in range(MAX_OBJECTS + 1):
        if end < OP_FIXED_SIZE + OBJ_SIZE * n:
            return None
        for kind, parts in ((KIND_OPERATOR, 0), *((KIND_REMOTE, o) for o in opt)):
            start = end - encoded_size(kind, n, parts)
            if (
                start < 0
                or data[start] != KINEMATIC_VERSION
                or data[start + 1] != kind
                or data[start + 3] != n
                or (kind == KIND_REMOTE and data[start + 2] & _RM_OPTIONAL != parts)
            ):
                continue
            tag = data[start + 4] | (data[start + 5] << 8)
            return kind, tag, int.from_bytes(data[start + 6 : start + 10], "little")
    return None


def encoded_size(kind: int, n_objects: int, flags: int = 0) -> int:
    """Bytes of an encoded kinematic sample of ``kind`` with ``n_objects`` objects.

    For remote samples the flags decide the optional parts (has torque, has velocities);
    operator flags do not change the size.
    """
    if not 0 <= n_objects <= MAX_OBJECTS:
        raise WireError(f"n_objects = {n_objects}: must be 0..{MAX_OBJECTS}")
    if kind == KIND_OPERATOR:
        return OP_FIXED_SIZE + OBJ_SIZE * n_objects
    if kind == KIND_REMOTE:
        vel = VEC16_SIZE if flags & RM_HAS_VELOCITIES else 0
        torque = VEC16_SIZE if flags & RM_HAS_TORQUE else 0
        return RM_FIXED_SIZE + torque + vel + (OBJ_SIZE + vel) * n_objects
    raise WireError(f"kind = {kind}: not a kinematic sample kind")


# ---------------------------------------------------------------------------- quantisers
# Small, allocation-light helpers: the hot path runs at 1 kHz on each side.


def _pos(p: Vec3, what: str) -> tuple[int, int]:
    """Three int24 steps of 5 µm packed as (low 64 bits, high 8 bits)."""
    try:
        x, y, z = p
        ix = round(x * _POS_SCALE)
        iy = round(y * _POS_SCALE)
        iz = round(z * _POS_SCALE)
    except (ValueError, TypeError, OverflowError) as e:  # NaN, inf, wrong shape or type
        raise WireError(f"{what} = {p!r}: not three finite numbers") from e
    if not (
        _POS_MIN <= ix <= _POS_MAX and _POS_MIN <= iy <= _POS_MAX and _POS_MIN <= iz <= _POS_MAX
    ):
        raise WireError(f"{what} = {p!r}: outside {POSITION_MIN_M}..{POSITION_LIMIT_M} m")
    iz &= _M24
    return (ix & _M24) | ((iy & _M24) << 24) | ((iz & 0xFFFF) << 48), iz >> 16


def _unpos(lo: int, hi: int) -> Vec3:
    ux = lo & _M24
    uy = (lo >> 24) & _M24
    uz = (lo >> 48) | (hi << 16)
    # two's complement sign extension: subtract 2**24 when bit 23 is set
    return (
        (ux - ((ux & _SIGN24) << 1)) * POSITION_RESOLUTION_M,
        (uy - ((uy & _SIGN24) << 1)) * POSITION_RESOLUTION_M,
        (uz - ((uz & _SIGN24) << 1)) * POSITION_RESOLUTION_M,
    )


def _sat3(v: Vec3, scale: float, what: str) -> tuple[int, int, int]:
    """Three int16 steps of 1/scale, saturating at −32768 and +32767 steps."""
    try:
        x, y, z = v
        ix = round(x * scale)
        iy = round(y * scale)
        iz = round(z * scale)
    except (ValueError, TypeError, OverflowError) as e:
        raise WireError(f"{what} = {v!r}: not three finite numbers") from e
    if ix > _I16:
        ix = _I16
    elif ix < _I16_MIN:
        ix = _I16_MIN
    if iy > _I16:
        iy = _I16
    elif iy < _I16_MIN:
        iy = _I16_MIN
    if iz > _I16:
        iz = _I16
    elif iz < _I16_MIN:
        iz = _I16_MIN
    return ix, iy, iz


def _quat(q: Quat, what: str) -> tuple[int, int]:
    """The 48-bit smallest-three field as (low 32 bits, high 16 bits)."""
    try:
        x, y, z, w = q
        n2 = x * x + y * y + z * z + w * w
    except (ValueError, TypeError) as e:
        raise WireError(f"{what} = {q!r}: not four numbers") from e
    # NaN fails every comparison, inf fails the upper bound
    if not _N2_MIN <= n2 <= _N2_MAX:
        raise WireError(f"{what} = {q!r}: not a unit quaternion (x, y, z, w)")
    ax, ay, az, aw = abs(x), abs(y), abs(z), abs(w)
    if ax >= ay and ax >= az and ax >= aw:
        i, big, a, b, c = 0, x, y, z, w
    elif ay >= az and ay >= aw:
        i, big, a, b, c = 1, y, x, z, w
    elif az >= aw:
        i, big, a, b, c = 2, z, x, y, w
    else:
        i, big, a, b, c = 3, w, x, y, z
    s = _QSCALE / math.sqrt(n2)
    if big < 0.0:
        s = -s
    # After normalisation |a|, |b|, |c| ≤ |big| and a² + big² ≤ 1, so each is ≤ 1/√2 up to
    # a few ulps: round(·) stays within ±16383 and every code within 0..32766. No clamp needed.
    qa = round(a * s) + _QHALF
    qb = round(b * s) + _QHALF
    qc = round(c * s) + _QHALF
    return qa | (qb << 15) | ((qc & 0x3) << 30), (qc >> 2) | (i << 14)


def _unquat(lo: int, hi: int) -> Quat:
    if hi & _QSPARE:
        raise WireError("orientation: reserved bit 45 is set")
    ia = lo & _M15
    ib = (lo >> 15) & _M15
    ic = (lo >> 30) | ((hi & 0x1FFF) << 2)
    if ia > _QTOP or ib > _QTOP or ic > _QTOP:
        raise WireError("orientation: component code 32767 is invalid")
    a = (ia - _QHALF) * _QSTEP
    b = (ib - _QHALF) * _QSTEP
    c = (ic - _QHALF) * _QSTEP
    s = a * a + b * b + c * c
    big = math.sqrt(1.0 - s) if s < 1.0 else 0.0
    lim = big + DECODE_QUAT_TOLERANCE
    # the dropped component was the largest; this also implies a² + b² + c² ≤ 3/4
    if abs(a) > lim or abs(b) > lim or abs(c) > lim:
        raise WireError("orientation: the dropped component is not the largest")
    i = hi >> 14
    if i == 3:
        return (a, b, c, big)
    if i == 0:
        return (big, a, b, c)
    if i == 1:
        return (a, big, b, c)
    return (a, b, big, c)


# ---------------------------------------------------------------------------- constructors
# Frozen dataclasses set every field through object.__setattr__ in __init__; the decoders
# build thousands of samples a second, so they set the slots directly (same result, no
# __post_init__ exists, about twice as fast).

_new = object.__new__
_os_set = tuple(getattr(ObjectState, f.name).__set__ for f in fields(ObjectState))
_op_set = tuple(getattr(OperatorSample, f.name).__set__ for f in fields(OperatorSample))
_rm_set = tuple(getattr(RemoteSample, f.name).__set__ for f in fields(RemoteSample))


def _object(oid: int, ver: int, pos: Vec3, q: Quat, vel: Vec3 | None) -> ObjectState:
    s_id, s_ver, s_pos, s_q, s_vel = _os_set
    o = _new(ObjectState)
    s_id(o, oid)
    s_ver(o, ver)
    s_pos(o, pos)
    s_q(o, q)
    s_vel(o, vel)
    return o


def _operator(
    session_tag: int,
    seq: int,
    send_ns: int,
    ee_position_m: Vec3,
    ee_orientation_xyzw: Quat,
    ee_velocity_m_s: Vec3,
    predicted_force_n: Vec3,
    buttons: int,
    engaged: bool,
    objects: tuple[ObjectState, ...],
) -> OperatorSample:
    (s0, s1, s2, s3, s4, s5, s6, s7, s8, s9) = _op_set
    o = _new(OperatorSample)
    s0(o, session_tag)
    s1(o, seq)
    s2(o, send_ns)
    s3(o, ee_position_m)
    s4(o, ee_orientation_xyzw)
    s5(o, ee_velocity_m_s)
    s6(o, predicted_force_n)
    s7(o, buttons)
    s8(o, engaged)
    s9(o, objects)
    return o


def _remote(
    session_tag: int,
    seq: int,
    send_ns: int,
    echo_seq: int | None,
    echo_hold_us: int,
    ee_position_m: Vec3,
    ee_orientation_xyzw: Quat,
    tool_force_n: Vec3,
    tool_torque_nm: Vec3 | None,
    ee_velocity_m_s: Vec3 | None,
    objects: tuple[ObjectState, ...],
    holding: bool,
    monitor_intervening: bool,
    in_contact: bool,
) -> RemoteSample:
    (s0, s1, s2, s3, s4, s5, s6, s7, s8, s9, s10, s11, s12, s13) = _rm_set
    o = _new(RemoteSample)
    s0(o, session_tag)
    s1(o, seq)
    s2(o, send_ns)
    s3(o, echo_seq)
    s4(o, echo_hold_us)
    s5(o, ee_position_m)
    s6(o, ee_orientation_xyzw)
    s7(o, tool_force_n)
    s8(o, tool_torque_nm)
    s9(o, ee_velocity_m_s)
    s10(o, objects)
    s11(o, holding)
    s12(o, monitor_intervening)
    s13(o, in_contact)
    return o


# ---------------------------------------------------------------------------- encoders


def _explain_ints(what: str, *checks: tuple[str, object, int]) -> WireError:
    for name, value, top in checks:
        if type(value) is not int or not 0 <= value <= top:
            return WireError(f"{name} = {value!r}: must be an integer in 0..{top:#x}")
    return WireError(f"{what}: invalid")  # pragma: no cover - only called after a failed check


def _objects_ok(objects: tuple[ObjectState, ...]) -> None:
    n = len(objects)
    if n > MAX_OBJECTS:
        raise WireError(f"{n} objects: at most {MAX_OBJECTS} per sample")
    if n > 1 and len({o.object_id for o in objects}) != n:
        raise WireError("objects: duplicate object id")


def _ids(o: ObjectState) -> tuple[int, int]:
    oid, ver = o.object_id, o.version
    if not (type(oid) is int and 0 <= oid <= 0xFFFF and type(ver) is int and 0 <= ver <= _U32):
        raise _explain_ints("object", ("object_id", oid, 0xFFFF), ("version", ver, _U32))
    return oid, ver & 0xFFFF


def encode_operator(s: OperatorSample) -> bytes:
    """Encode an operator sample (45 + 19·n bytes). Raises WireError on invalid values."""
    tag, seq, send_ns, buttons = s.session_tag, s.seq, s.send_ns, s.buttons
    if not (
        type(tag) is int
        and 0 <= tag <= 0xFFFF
        and type(seq) is int
        and 0 <= seq <= SEQ_MAX
        and type(send_ns) is int
        and 0 <= send_ns <= _U64
        and type(buttons) is int
        and 0 <= buttons <= OP_BUTTONS_MASK
    ):
        raise _explain_ints(
            "OperatorSample",
            ("session_tag", tag, 0xFFFF),
            ("seq", seq, SEQ_MAX),
            ("send_ns", send_ns, _U64),
            ("buttons", buttons, OP_BUTTONS_MASK),
        )
    objects = s.objects
    _objects_ok(objects)
    plo, phi = _pos(s.ee_position_m, "ee_position_m")
    qlo, qhi = _quat(s.ee_orientation_xyzw, "ee_orientation_xyzw")
    vx, vy, vz = _sat3(s.ee_velocity_m_s, _VEL_SCALE, "ee_velocity_m_s")
    fx, fy, fz = _sat3(s.predicted_force_n, _FORCE_SCALE, "predicted_force_n")
    head = _OP_HEAD.pack(
        KINEMATIC_VERSION,
        KIND_OPERATOR,
        buttons | OP_ENGAGED if s.engaged else buttons,
        len(objects),
        tag,
        seq,
        send_ns,
        plo,
        phi,
        qlo,
        qhi,
        vx,
        vy,
        vz,
        fx,
        fy,
        fz,
    )
    if not objects:
        return head
    parts = [head]
    for o in objects:
        oid, ver = _ids(o)
        if o.velocity_m_s is not None:
            raise WireError("operator samples carry no object velocities")
        plo, phi = _pos(o.position_m, "object position_m")
        qlo, qhi = _quat(o.orientation_xyzw, "object orientation_xyzw")
        parts.append(_OBJ.pack(oid, ver, plo, phi, qlo, qhi))
    return b"".join(parts)


def encode_remote(s: RemoteSample) -> bytes:
    """Encode a remote sample (45 + 19·n bytes plus optional parts). Raises WireError."""
    tag, seq, send_ns, hold = s.session_tag, s.seq, s.send_ns, s.echo_hold_us
    echo = SEQ_NONE if s.echo_seq is None else s.echo_seq
    if not (
        type(tag) is int
        and 0 <= tag <= 0xFFFF
        and type(seq) is int
        and 0 <= seq <= SEQ_MAX
        and type(send_ns) is int
        and 0 <= send_ns <= _U64
        and type(echo) is int
        and 0 <= echo <= SEQ_NONE
        and (echo != SEQ_NONE or s.echo_seq is None)
        and type(hold) is int
        and hold >= 0
    ):
        raise _explain_ints(
            "RemoteSample",
            ("session_tag", tag, 0xFFFF),
            ("seq", seq, SEQ_MAX),
            ("send_ns", send_ns, _U64),
            ("echo_seq", SEQ_MAX if s.echo_seq is None else s.echo_seq, SEQ_MAX),
            ("echo_hold_us", hold, _U64),
        )
    if hold > ECHO_HOLD_MAX_US:
        hold = ECHO_HOLD_MAX_US
    objects = s.objects
    _objects_ok(objects)
    torque, vel = s.tool_torque_nm, s.ee_velocity_m_s
    flags = (
        (0 if torque is None else RM_HAS_TORQUE)
        | (0 if vel is None else RM_HAS_VELOCITIES)
        | (RM_HOLDING if s.holding else 0)
        | (RM_MONITOR_INTERVENING if s.monitor_intervening else 0)
        | (RM_IN_CONTACT if s.in_contact else 0)
    )
    plo, phi = _pos(s.ee_position_m, "ee_position_m")
    qlo, qhi = _quat(s.ee_orientation_xyzw, "ee_orientation_xyzw")
    fx, fy, fz = _sat3(s.tool_force_n, _FORCE_SCALE, "tool_force_n")
    head = _RM_HEAD.pack(
        KINEMATIC_VERSION,
        KIND_REMOTE,
        flags,
        len(objects),
        tag,
        seq,
        send_ns,
        echo,
        hold,
        plo,
        phi,
        qlo,
        qhi,
        fx,
        fy,
        fz,
    )
    if torque is None and vel is None and not objects:
        return head
    parts = [head]
    if torque is not None:
        parts.append(_VEC16.pack(*_sat3(torque, _TORQUE_SCALE, "tool_torque_nm")))
    if vel is not None:
        parts.append(_VEC16.pack(*_sat3(vel, _VEL_SCALE, "ee_velocity_m_s")))
    for o in objects:
        oid, ver = _ids(o)
        plo, phi = _pos(o.position_m, "object position_m")
        qlo, qhi = _quat(o.orientation_xyzw, "object orientation_xyzw")
        if vel is not None:
            if o.velocity_m_s is None:
                raise WireError("every object needs velocity_m_s when ee_velocity_m_s is given")
            vx, vy, vz = _sat3(o.velocity_m_s, _VEL_SCALE, "object velocity_m_s")
            parts.append(_OBJ_VEL.pack(oid, ver, plo, phi, qlo, qhi, vx, vy, vz))
        else:
            if o.velocity_m_s is not None:
                raise WireError("object velocity_m_s given but ee_velocity_m_s is None")
            parts.append(_OBJ.pack(oid, ver, plo, phi, qlo, qhi))
    return b"".join(parts)


def encode(sample: KinematicSample) -> bytes:
    """Encode an operator or remote sample. Raises WireError on invalid values."""
    cls = type(sample)
    if cls is OperatorSample:
        return encode_operator(sample)  # type: ignore[arg-type]
    if cls is RemoteSample:
        return encode_remote(sample)  # type: ignore[arg-type]
    raise WireError(f"cannot encode {cls.__name__} as a kinematic sample")


# ---------------------------------------------------------------------------- decoders


def _as_bytes(data: BytesLike) -> bytes:
    if isinstance(data, bytes | bytearray | memoryview):
        return bytes(data)
    raise WireError(f"kinematic sample must be bytes, got {type(data).__name__}")


def _decode_operator(data: bytes, flags: int, n: int) -> OperatorSample:
    if flags & OP_RESERVED:
        raise WireError(f"operator flags {flags:#04x}: reserved bits set")
    size = OP_FIXED_SIZE + OBJ_SIZE * n
    if len(data) != size:
        raise WireError(f"operator sample of {len(data)} bytes, expected {size} for {n} objects")
    tag, seq, send_ns, plo, phi, qlo, qhi, vx, vy, vz, fx, fy, fz = _OP_BODY.unpack_from(data)
    if seq > SEQ_MAX:
        raise WireError(f"seq = {seq:#x}: not a sequence number")
    if send_ns > SEND_NS_MAX:
        # no monotonic clock reads 2**63 ns (292 years): every consumer keeps times in int64
        raise WireError(f"send_ns = {send_ns:#x}: beyond a monotonic clock (>= 2**63)")
    objects: tuple[ObjectState, ...] = ()
    if n:
        objs = []
        off = OP_FIXED_SIZE
        for _ in range(n):
            oid, ver, olo, ohi, oqlo, oqhi = _OBJ.unpack_from(data, off)
            off += OBJ_SIZE
            objs.append(_object(oid, ver, _unpos(olo, ohi), _unquat(oqlo, oqhi), None))
        if n > 1 and len({o.object_id for o in objs}) != n:
            raise WireError("objects: duplicate object id")
        objects = tuple(objs)
    return _operator(
        tag,
        seq,
        send_ns,
        _unpos(plo, phi),
        _unquat(qlo, qhi),
        (vx * VELOCITY_RESOLUTION_M_S, vy * VELOCITY_RESOLUTION_M_S, vz * VELOCITY_RESOLUTION_M_S),
        (fx * FORCE_RESOLUTION_N, fy * FORCE_RESOLUTION_N, fz * FORCE_RESOLUTION_N),
        flags & OP_BUTTONS_MASK,
        flags & OP_ENGAGED != 0,
        objects,
    )


def _decode_remote(data: bytes, flags: int, n: int) -> RemoteSample:
    if flags & RM_RESERVED:
        raise WireError(f"remote flags {flags:#04x}: reserved bits set")
    size = encoded_size(KIND_REMOTE, n, flags)
    if len(data) != size:
        raise WireError(f"remote sample of {len(data)} bytes, expected {size} for {n} objects")
    tag, seq, send_ns, echo, hold, plo, phi, qlo, qhi, fx, fy, fz = _RM_BODY.unpack_from(data)
    if seq > SEQ_MAX:
        raise WireError(f"seq = {seq:#x}: not a sequence number")
    if send_ns > SEND_NS_MAX:
        # no monotonic clock reads 2**63 ns (292 years): every consumer keeps times in int64
        raise WireError(f"send_ns = {send_ns:#x}: beyond a monotonic clock (>= 2**63)")
    off = RM_FIXED_SIZE
    torque: Vec3 | None = None
    if flags & RM_HAS_TORQUE:
        tx, ty, tz = _VEC16.unpack_from(data, off)
        off += VEC16_SIZE
        torque = (tx * TORQUE_RESOLUTION_NM, ty * TORQUE_RESOLUTION_NM, tz * TORQUE_RESOLUTION_NM)
    has_vel = flags & RM_HAS_VELOCITIES
    vel: Vec3 | None = None
    if has_vel:
        vx, vy, vz = _VEC16.unpack_from(data, off)
        off += VEC16_SIZE
        vel = (
            vx * VELOCITY_RESOLUTION_M_S,
            vy * VELOCITY_RESOLUTION_M_S,
            vz * VELOCITY_RESOLUTION_M_S,
        )
    objects: tuple[ObjectState, ...] = ()
    if n:
        objs = []
        for _ in range(n):
            if has_vel:
                oid, ver, olo, ohi, oqlo, oqhi, vx, vy, vz = _OBJ_VEL.unpack_from(data, off)
                off += OBJ_SIZE + VEC16_SIZE
                ovel: Vec3 | None = (
                    vx * VELOCITY_RESOLUTION_M_S,
                    vy * VELOCITY_RESOLUTION_M_S,
                    vz * VELOCITY_RESOLUTION_M_S,
                )
            else:
                oid, ver, olo, ohi, oqlo, oqhi = _OBJ.unpack_from(data, off)
                off += OBJ_SIZE
                ovel = None
            objs.append(_object(oid, ver, _unpos(olo, ohi), _unquat(oqlo, oqhi), ovel))
        if n > 1 and len({o.object_id for o in objs}) != n:
            raise WireError("objects: duplicate object id")
        objects = tuple(objs)
    return _remote(
        tag,
        seq,
        send_ns,
        None if echo == SEQ_NONE else echo,
        hold,
        _unpos(plo, phi),
        _unquat(qlo, qhi),
        (fx * FORCE_RESOLUTION_N, fy * FORCE_RESOLUTION_N, fz * FORCE_RESOLUTION_N),
        torque,
        vel,
        objects,
        flags & RM_HOLDING != 0,
        flags & RM_MONITOR_INTERVENING != 0,
        flags & RM_IN_CONTACT != 0,
    )


def _header(data: BytesLike) -> tuple[bytes, int, int, int]:
    """``(data as bytes, kind, flags, object count)``; raises WireError."""
    if type(data) is not bytes:
        data = _as_bytes(data)
    if len(data) < 4:
        raise WireError(f"kinematic sample of {len(data)} bytes: too short for a header")
    version, kind, flags, n = data[:4]
    if version != KINEMATIC_VERSION:
        raise WireError(f"kinematic format version {version}, expected {KINEMATIC_VERSION}")
    return data, kind, flags, n


def decode_operator(data: BytesLike) -> OperatorSample:
    """Decode an operator sample; raises WireError for anything else or anything invalid."""
    data, kind, flags, n = _header(data)
    if kind != KIND_OPERATOR:
        raise WireError(f"kinematic kind {kind}, expected {KIND_OPERATOR} (operator)")
    return _decode_operator(data, flags, n)


def decode_remote(data: BytesLike) -> RemoteSample:
    """Decode a remote sample; raises WireError for anything else or anything invalid."""
    data, kind, flags, n = _header(data)
    if kind != KIND_REMOTE:
        raise WireError(f"kinematic kind {kind}, expected {KIND_REMOTE} (remote)")
    return _decode_remote(data, flags, n)


def decode_kinematic(data: BytesLike) -> KinematicSample:
    """Decode an operator or remote sample, whichever ``data`` holds. Raises WireError."""
    data, kind, flags, n = _header(data)
    if kind == KIND_OPERATOR:
        return _decode_operator(data, flags, n)
    if kind == KIND_REMOTE:
        return _decode_remote(data, flags, n)
    raise WireError(f"kinematic kind {kind}: unknown")
