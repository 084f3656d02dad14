"""Model and control messages: frozen dataclasses carried as msgpack.

Every message is one msgpack array ``[MESSAGE_VERSION, tag, field, field, ...]`` with the
fields in dataclass order: str as msgpack str, bytes as bin, ints in their shortest form, floats
as float64 (the bytes msgpack-python's ``packb(..., use_bin_type=True)`` writes). Map keys are
strings. Tags:

====  ==================  ==========================================================
tag   message             fields
====  ==================  ==========================================================
1     ObjectAdded         object_id u16, version u32, name, geometry, impedance,
                          position_m, orientation_xyzw, static, motion
2     ObjectRemoved       object_id u16, version u32
3     GeometryUpdate      object_id u16, version u32, geometry
4     ImpedanceUpdate     object_id u16, version u32, impedance
5     SceneSnapshot       scene_version u32, objects (ObjectAdded bodies, unique ids)
6     ModelChunk          object_id u16, version u32, index u32, count u32,
                          total_bytes u64, data bytes
7     SnapshotRequest     object_ids (u16 list, unique) or nil = every object
16    ClockProbe          probe_id u32, t1_ns u64
17    ClockReply          probe_id u32, t1_ns, t2_ns, t3_ns u64
18    Heartbeat           role, seq u32, now_ns u64, state
19    SessionStart        session, role, epoch u64
20    SessionStop         session, role, reason, epoch u64
21    Status              role, now_ns u64, codes {str: i64}, values {str: float}, text
====  ==================  ==========================================================

Geometry on the wire: ``[0, shape, half_extents_m | nil, radius_m | nil, height_m | nil]`` for
a :class:`Primitive`, ``[1, vertices bin, indices bin]`` for a :class:`TriangleMesh`.
Impedance: ``[stiffness_n_m, damping_n_s_m, friction, mass_kg]``. Vectors are arrays of
floats; quaternions are (x, y, z, w) (PyBullet's order).

Object ids are u16 (they are carried in kinematic samples as u16); object versions are u32
here (kinematic samples carry their low 16 bits). Floats are IEEE doubles and must be finite.
Times are integer nanoseconds of the named clock.

The schema is a set of msgspec Structs, one per dataclass (section "wire schema"):
:func:`decode_message` has msgspec decode and validate the bytes in one pass into them, then
builds the dataclass; :func:`encode_message` has msgspec.convert validate the dataclass's
values against the same structs (accepting numpy scalars and ints for floats) before msgspec
packs them. Both raise only :class:`~shared.errors.WireError`, naming the field
(``SceneSnapshot.objects[2].geometry.radius_m = -1.0: Expected `float` > 0.0``).
:func:`check_message` runs the validation alone.
"""

from __future__ import annotations

import math
import re
import sys
from collections.abc import Callable, MutableMapping
from dataclasses import dataclass, field, fields
from types import UnionType
from typing import (
    Annotated,
    Any,
    ClassVar,
    Literal,
    Protocol,
    TypeAlias,
    TypeVar,
    Union,
    cast,
    get_args,
    get_origin,
)

import msgspec
import numpy as np
import numpy.typing as npt
from msgspec import Meta

from shared.errors import ConfigError, WireError
from shared.keys import check_session

MESSAGE_VERSION = 1

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Shape = Literal["box", "sphere", "cylinder", "capsule", "plane"]
SHAPES: tuple[str, ...] = ("box", "sphere", "cylinder", "capsule", "plane")

#: Quaternions in model messages must have | |q| − 1 | ≤ this; they are carried as given
#: (not normalised), so a round trip is exact. 1e-3 admits hand-written values such as
#: (0, 0, 0.7071, 0.7071); PyBullet normalises on use.
UNIT_TOLERANCE = 1e-3
MAX_NAME_CHARS = 256
MAX_TEXT_CHARS = 4096
MAX_MOTION_DEPTH = 8
_ROLE_RE = re.compile(r"^[a-z][a-z0-9_-]{0,31}$")
_I64_MIN, _I64_MAX = -(2**63), 2**63 - 1

ROLE_OPERATOR = "operator"
ROLE_REMOTE = "remote"


# ---------------------------------------------------------------------------- geometry


@dataclass(frozen=True, slots=True)
class Primitive:
    """A primitive collision shape in the object's frame (PyBullet conventions).

    - ``box``: ``half_extents_m`` (three > 0).
    - ``sphere``: ``radius_m`` > 0.
    - ``cylinder`` / ``capsule``: ``radius_m`` > 0 and ``height_m`` > 0, axis along the
      object's z; for a capsule ``height_m`` is the length of the cylindrical part (between
      the cap centres), as in PyBullet.
    - ``plane``: the infinite z = 0 plane of the object frame, normal +z; no parameters.

    Parameters a shape does not use must be None.
    """

    shape: Shape
    half_extents_m: Vec3 | None = None
    radius_m: float | None = None
    height_m: float | None = None

    @classmethod
    def box(cls, hx_m: float, hy_m: float, hz_m: float) -> Primitive:
        return cls("box", half_extents_m=(hx_m, hy_m, hz_m))

    @classmethod
    def sphere(cls, radius_m: float) -> Primitive:
        return cls("sphere", radius_m=radius_m)

    @classmethod
    def cylinder(cls, radius_m: float, height_m: float) -> Primitive:
        return cls("cylinder", radius_m=radius_m, height_m=height_m)

    @classmethod
    def capsule(cls, radius_m: float, height_m: float) -> Primitive:
        return cls("capsule", radius_m=radius_m, height_m=height_m)

    @classmethod
    def plane(cls) -> Primitive:
        return cls("plane")


@dataclass(frozen=True, slots=True)
class TriangleMesh:
    """A triangle mesh in the object's frame: ``vertices`` are little-endian float32 bytes
    (n × 3, metres), ``indices`` little-endian uint32 bytes (m × 3, counter-clockwise
    triangles). Use :meth:`from_arrays` and :meth:`vertices_array` / :meth:`indices_array`."""

    vertices: bytes
    indices: bytes

    @classmethod
    def from_arrays(cls, vertices: npt.ArrayLike, indices: npt.ArrayLike) -> TriangleMesh:
        """Build from an (n, 3) vertex array (metres) and an (m, 3) index array.
        Raises WireError when the arrays do not have those shapes."""
        v = np.asarray(vertices, dtype="<f4")
        i = np.asarray(indices)
        if v.ndim != 2 or v.shape[1] != 3:
            raise WireError(f"mesh vertices of shape {v.shape}: expected (n, 3)")
        if i.ndim != 2 or i.shape[1] != 3:
            raise WireError(f"mesh indices of shape {i.shape}: expected (m, 3)")
        if i.size and (not np.issubdtype(i.dtype, np.integer) or int(i.min()) < 0):
            raise WireError("mesh indices must be non-negative integers")
        return cls(v.tobytes(), i.astype("<u4").tobytes())

    @property
    def n_vertices(self) -> int:
        return len(self.vertices) // 12

    @property
    def n_triangles(self) -> int:
        return len(self.indices) // 12

    def vertices_array(self) -> npt.NDArray[np.float32]:
        """(n, 3) float32 read-only view of the vertices, metres."""
        return np.frombuffer(self.vertices, dtype="<f4").reshape(-1, 3)

    def indices_array(self) -> npt.NDArray[np.uint32]:
        """(m, 3) uint32 read-only view of the triangle indices."""
        return np.frombuffer(self.indices, dtype="<u4").reshape(-1, 3)


Geometry: TypeAlias = Primitive | TriangleMesh


@dataclass(frozen=True, slots=True)
class Impedance:
    """Physical properties the haptic rendering uses: contact stiffness (N/m), damping
    (N·s/m), Coulomb friction coefficient, mass (kg; 0 = static). All finite and ≥ 0."""

    stiffness_n_m: float
    damping_n_s_m: float
    friction: float
    mass_kg: float


# ---------------------------------------------------------------------------- model messages


@dataclass(frozen=True, slots=True)
class ObjectAdded:
    """The full description of one object (also the entries of a :class:`SceneSnapshot`).

    ``motion`` optionally describes a known motion law (a JSON-like dict: str keys; values
    None, bool, int, finite float, str, lists and dicts of those; tuples come back as lists)
    so the operator can predict the object forward by the estimated delay.
    """

    TAG: ClassVar[int] = 1
    object_id: int
    version: int
    name: str
    geometry: Geometry
    impedance: Impedance
    position_m: Vec3
    orientation_xyzw: Quat
    static: bool
    motion: dict[str, Any] | None = None


@dataclass(frozen=True, slots=True)
class ObjectRemoved:
    TAG: ClassVar[int] = 2
    object_id: int
    version: int


@dataclass(frozen=True, slots=True)
class GeometryUpdate:
    TAG: ClassVar[int] = 3
    object_id: int
    version: int
    geometry: Geometry


@dataclass(frozen=True, slots=True)
class ImpedanceUpdate:
    TAG: ClassVar[int] = 4
    object_id: int
    version: int
    impedance: Impedance


@dataclass(frozen=True, slots=True)
class SceneSnapshot:
    """Every object of the scene at ``scene_version`` (the reply of the remote's queryable)."""

    TAG: ClassVar[int] = 5
    scene_version: int
    objects: tuple[ObjectAdded, ...]


class ChunkLike(Protocol):
    """Anything with the fields of a model chunk."""

    @property
    def object_id(self) -> int: ...
    @property
    def version(self) -> int: ...
    @property
    def index(self) -> int: ...
    @property
    def count(self) -> int: ...
    @property
    def total_bytes(self) -> int: ...
    @property
    def data(self) -> bytes: ...


@dataclass(frozen=True, slots=True)
class ModelChunk:
    """Piece ``index`` of ``count`` of one large encoded model message about an object
    (``total_bytes`` is the whole message's length; the pieces concatenated in index order
    are the message, which :func:`decode_message` then decodes)."""

    TAG: ClassVar[int] = 6
    object_id: int
    version: int
    index: int
    count: int
    total_bytes: int
    data: bytes

    @classmethod
    def from_chunk(cls, chunk: ChunkLike) -> ModelChunk:
        """Convert any object with the chunk fields."""
        return cls(
            chunk.object_id,
            chunk.version,
            chunk.index,
            chunk.count,
            chunk.total_bytes,
            _bytes(chunk.data, "ModelChunk.data"),
        )


@dataclass(frozen=True, slots=True)
class SnapshotRequest:
    """Ask for a snapshot of these objects (None: every object)."""

    TAG: ClassVar[int] = 7
    object_ids: tuple[int, ...] | None = None


# ---------------------------------------------------------------------------- control messages


@dataclass(frozen=True, slots=True)
class ClockProbe:
    """NTP-style probe: ``t1_ns`` is the sender's clock at sending."""

    TAG: ClassVar[int] = 16
    probe_id: int
    t1_ns: int


@dataclass(frozen=True, slots=True)
class ClockReply:
    """Reply to a probe: ``t2_ns`` the replier's clock at reception, ``t3_ns`` at sending."""

    TAG: ClassVar[int] = 17
    probe_id: int
    t1_ns: int
    t2_ns: int
    t3_ns: int


@dataclass(frozen=True, slots=True)
class Heartbeat:
    TAG: ClassVar[int] = 18
    role: str
    seq: int
    now_ns: int
    state: str


@dataclass(frozen=True, slots=True)
class SessionStart:
    """A daemon (``role``) joined ``session``; ``epoch`` changes each time it restarts."""

    TAG: ClassVar[int] = 19
    session: str
    role: str
    epoch: int


@dataclass(frozen=True, slots=True)
class SessionStop:
    """A daemon (``role``, the ``epoch`` of its ``SessionStart``) leaves ``session``; an
    operator's stop releases the remote's binding to it (a hand-over)."""

    TAG: ClassVar[int] = 20
    session: str
    role: str
    reason: str
    epoch: int = 0


@dataclass(frozen=True, slots=True)
class Status:
    """Monitor interventions, alarms and counters: ``codes`` are named integers (e.g.
    ``{"monitor_intervening": 1}``), ``values`` named finite floats, ``text`` free text."""

    TAG: ClassVar[int] = 21
    role: str
    now_ns: int
    codes: dict[str, int] = field(default_factory=dict)
    values: dict[str, float] = field(default_factory=dict)
    text: str = ""


Message: TypeAlias = (
    ObjectAdded
    | ObjectRemoved
    | GeometryUpdate
    | ImpedanceUpdate
    | SceneSnapshot
    | ModelChunk
    | SnapshotRequest
    | ClockProbe
    | ClockReply
    | Heartbeat
    | SessionStart
    | SessionStop
    | Status
)

# ---------------------------------------------------------------------------- wire schema
# Each dataclass above has a msgspec Struct here that is its wire form (array_like: a msgpack
# array of the fields in order, nothing more, nothing less). msgspec checks the types and the
# Meta bounds while it decodes, and while msgspec.convert builds a struct from a dataclass's
# values when encoding; __post_init__ checks what a type cannot say and raises ValueError,
# which msgspec reports as a ValidationError at that struct's path (see _named).

_FLOAT_MAX = sys.float_info.max
_Finite = Annotated[float, Meta(ge=-_FLOAT_MAX, le=_FLOAT_MAX)]  # NaN fails both bounds
_NonNegative = Annotated[float, Meta(ge=0.0, le=_FLOAT_MAX)]
_Positive = Annotated[float, Meta(gt=0.0, le=_FLOAT_MAX)]
_U16 = Annotated[int, Meta(ge=0, le=2**16 - 1)]
_U32 = Annotated[int, Meta(ge=0, le=2**32 - 1)]
_U64 = Annotated[int, Meta(ge=0)]  # msgspec bounds stop at i64: _validated checks ≤ _U64_MAX
_U64_MAX = 2**64 - 1
_I64 = Annotated[int, Meta(ge=_I64_MIN, le=_I64_MAX)]
_Role = Annotated[str, Meta(pattern=_ROLE_RE.pattern)]
_Name = Annotated[str, Meta(min_length=1, max_length=MAX_NAME_CHARS)]
_Text = Annotated[str, Meta(max_length=MAX_TEXT_CHARS)]
_State = Annotated[str, Meta(max_length=64)]
_StatusKey = Annotated[str, Meta(min_length=1, max_length=64)]
_SHAPE_PARAMETERS = {
    "box": ("half_extents_m",),
    "sphere": ("radius_m",),
    "cylinder": ("radius_m", "height_m"),
    "capsule": ("radius_m", "height_m"),
    "plane": (),
}


class _Wire(msgspec.Struct, array_like=True, forbid_unknown_fields=True):
    """A msgpack array of exactly these fields. A message's body sets ``kw_only=True`` (msgspec
    does not inherit it) so that :func:`_enveloped` can put the envelope in front: msgspec,
    like dataclasses, orders keyword-only fields after the others."""


class _PrimitiveWire(_Wire, tag=0):
    shape: Shape
    half_extents_m: tuple[_Positive, _Positive, _Positive] | None
    radius_m: _Positive | None
    height_m: _Positive | None

    def __post_init__(self) -> None:
        used = _SHAPE_PARAMETERS[self.shape]
        for name in ("half_extents_m", "radius_m", "height_m"):
            value = getattr(self, name)
            if name in used and value is None:
                raise ValueError(f"{name}: required for a {self.shape}")
            if name not in used and value is not None:
                raise ValueError(f"{name} = {value!r}: not used by a {self.shape}, must be None")


class _MeshWire(_Wire, tag=1):
    vertices: bytes
    indices: bytes

    def __post_init__(self) -> None:
        nv, ni = len(self.vertices), len(self.indices)
        if nv % 12 or ni % 12:
            raise ValueError(
                f"{nv} vertex bytes and {ni} index bytes must both be multiples of 12 "
                "(3 × float32, 3 × uint32)"
            )
        if not nv or not ni:
            raise ValueError("a mesh needs at least one vertex and one triangle")
        if not bool(np.isfinite(np.frombuffer(self.vertices, dtype="<f4")).all()):
            raise ValueError("non-finite vertex coordinate")
        top = int(np.frombuffer(self.indices, dtype="<u4").max())
        if top >= nv // 12:
            raise ValueError(f"index {top} out of range for {nv // 12} vertices")


class _ImpedanceWire(_Wire):
    stiffness_n_m: _NonNegative
    damping_n_s_m: _NonNegative
    friction: _NonNegative
    mass_kg: _NonNegative


class _ObjectAddedWire(_Wire, kw_only=True):
    object_id: _U16
    version: _U32
    name: _Name
    geometry: _PrimitiveWire | _MeshWire
    impedance: _ImpedanceWire
    position_m: tuple[_Finite, _Finite, _Finite]
    orientation_xyzw: tuple[_Finite, _Finite, _Finite, _Finite]
    static: bool
    motion: dict[str, Any] | None

    def __post_init__(self) -> None:
        q = self.orientation_xyzw
        if abs(math.sqrt(sum(c * c for c in q)) - 1.0) > UNIT_TOLERANCE:
            raise ValueError(f"orientation_xyzw = {q!r}: not a unit quaternion (x, y, z, w)")
        if self.motion is not None:
            _check_json_like(self.motion, "motion", 0)


def _check_json_like(v: Any, where: str, depth: int) -> None:
    """Raise ValueError unless ``v`` is None, a bool, an i64, a finite float, a str, or lists
    and str-keyed dicts of those nested at most MAX_MOTION_DEPTH deep."""
    if depth > MAX_MOTION_DEPTH:
        raise ValueError(f"{where}: nested deeper than {MAX_MOTION_DEPTH}")
    t = type(v)
    if v is None or t is bool or t is str:
        return
    if t is int:
        if not _I64_MIN <= v <= _I64_MAX:
            raise ValueError(f"{where} = {v!r}: must be a 64-bit signed integer")
    elif t is float:
        if not math.isfinite(v):
            raise ValueError(f"{where} = {v!r}: must be finite")
    elif t is list or t is tuple:
        for i, x in enumerate(v):
            _check_json_like(x, f"{where}[{i}]", depth + 1)
    elif t is dict:
        for key, x in v.items():
            if type(key) is not str:
                raise ValueError(f"{where}: key {key!r} is not a string")
            _check_json_like(x, f"{where}.{key}", depth + 1)
    else:
        raise ValueError(f"{where}: {t.__name__} is not allowed (JSON-like values only)")


def _check_unique(ids: list[int], where: str) -> None:
    if len(set(ids)) != len(ids):
        raise ValueError(f"{where}: duplicate object id")


def _check_session(session: str) -> None:
    try:
        check_session(session)
    except ConfigError as e:
        raise ValueError(str(e)) from e


class _ObjectRemovedWire(_Wire, kw_only=True):
    object_id: _U16
    version: _U32


class _GeometryUpdateWire(_Wire, kw_only=True):
    object_id: _U16
    version: _U32
    geometry: _PrimitiveWire | _MeshWire


class _ImpedanceUpdateWire(_Wire, kw_only=True):
    object_id: _U16
    version: _U32
    impedance: _ImpedanceWire


class _SceneSnapshotWire(_Wire, kw_only=True):
    scene_version: _U32
    objects: tuple[_ObjectAddedWire, ...]

    def __post_init__(self) -> None:
        _check_unique([o.object_id for o in self.objects], "objects")


class _ModelChunkWire(_Wire, kw_only=True):
    object_id: _U16
    version: _U32
    index: _U32
    count: _U32
    total_bytes: _U64
    data: bytes

    def __post_init__(self) -> None:
        if self.count < 1 or self.index >= self.count:
            raise ValueError(f"index {self.index} of count {self.count}: need 0 ≤ index < count")
        if len(self.data) > self.total_bytes:
            raise ValueError(f"{len(self.data)} data bytes exceed total_bytes {self.total_bytes}")


class _SnapshotRequestWire(_Wire, kw_only=True):
    object_ids: tuple[_U16, ...] | None

    def __post_init__(self) -> None:
        if self.object_ids is not None:
            _check_unique(list(self.object_ids), "object_ids")


class _ClockProbeWire(_Wire, kw_only=True):
    probe_id: _U32
    t1_ns: _U64


class _ClockReplyWire(_Wire, kw_only=True):
    probe_id: _U32
    t1_ns: _U64
    t2_ns: _U64
    t3_ns: _U64


class _HeartbeatWire(_Wire, kw_only=True):
    role: _Role
    seq: _U32
    now_ns: _U64
    state: _State


class _SessionStartWire(_Wire, kw_only=True):
    session: str
    role: _Role
    epoch: _U64

    def __post_init__(self) -> None:
        _check_session(self.session)


class _SessionStopWire(_Wire, kw_only=True):
    session: str
    role: _Role
    reason: _Text
    epoch: _U64

    def __post_init__(self) -> None:
        _check_session(self.session)


class _StatusWire(_Wire, kw_only=True):
    role: _Role
    now_ns: _U64
    codes: dict[_StatusKey, _I64]
    values: dict[_StatusKey, _Finite]
    text: _Text


class _Header(msgspec.Struct, array_like=True):
    """The first two elements of every message; decoding skips the rest."""

    version: int
    tag: int


def _enveloped(body: type[_Wire]) -> type[_Wire]:
    """The struct of a whole message: ``[MESSAGE_VERSION, tag, *body fields]``."""
    name = body.__name__.replace("Wire", "Message")
    envelope = [("message_version", int), ("message_tag", int)]
    return cast(type[_Wire], msgspec.defstruct(name, envelope, bases=(body,)))


# ---------------------------------------------------------------------------- conversions


def _geometry(w: _PrimitiveWire | _MeshWire) -> Geometry:
    if isinstance(w, _MeshWire):
        return TriangleMesh(w.vertices, w.indices)
    return Primitive(w.shape, w.half_extents_m, w.radius_m, w.height_m)


def _impedance(w: _ImpedanceWire) -> Impedance:
    return Impedance(w.stiffness_n_m, w.damping_n_s_m, w.friction, w.mass_kg)


def _object(w: _ObjectAddedWire) -> ObjectAdded:
    return ObjectAdded(
        w.object_id,
        w.version,
        w.name,
        _geometry(w.geometry),
        _impedance(w.impedance),
        w.position_m,
        w.orientation_xyzw,
        w.static,
        w.motion,
    )


def _geometry_update(w: _GeometryUpdateWire) -> GeometryUpdate:
    return GeometryUpdate(w.object_id, w.version, _geometry(w.geometry))


def _impedance_update(w: _ImpedanceUpdateWire) -> ImpedanceUpdate:
    return ImpedanceUpdate(w.object_id, w.version, _impedance(w.impedance))


def _snapshot(w: _SceneSnapshotWire) -> SceneSnapshot:
    return SceneSnapshot(w.scene_version, tuple(map(_object, w.objects)))


@dataclass(frozen=True, slots=True)
class _Kind:
    """One message type: its dataclass, its wire struct (envelope included), the decoder of
    that struct and the function from a decoded struct to the dataclass."""

    cls: type
    wire: type[_Wire]
    decoder: msgspec.msgpack.Decoder[Any]
    public: Callable[[Any], Any]
    u64_fields: tuple[str, ...]


def _kind(cls: type, body: type[_Wire], public: Callable[[Any], Any] | None = None) -> _Kind:
    wire = _enveloped(body)

    def flat(w: Any) -> Any:  # a message of plain fields: the dataclass of the same values
        return cls(*msgspec.structs.astuple(w)[2:])

    u64 = tuple(f.name for f in msgspec.structs.fields(wire) if f.type == _U64)
    return _Kind(cls, wire, msgspec.msgpack.Decoder(wire), public or flat, u64)


_KINDS: dict[type, _Kind] = {
    k.cls: k
    for k in (
        _kind(ObjectAdded, _ObjectAddedWire, _object),
        _kind(ObjectRemoved, _ObjectRemovedWire),
        _kind(GeometryUpdate, _GeometryUpdateWire, _geometry_update),
        _kind(ImpedanceUpdate, _ImpedanceUpdateWire, _impedance_update),
        _kind(SceneSnapshot, _SceneSnapshotWire, _snapshot),
        _kind(ModelChunk, _ModelChunkWire),
        _kind(SnapshotRequest, _SnapshotRequestWire),
        _kind(ClockProbe, _ClockProbeWire),
        _kind(ClockReply, _ClockReplyWire),
        _kind(Heartbeat, _HeartbeatWire),
        _kind(SessionStart, _SessionStartWire),
        _kind(SessionStop, _SessionStopWire),
        _kind(Status, _StatusWire),
    )
}
_BY_TAG: dict[int, _Kind] = {k.cls.TAG: k for k in _KINDS.values()}  # type: ignore[attr-defined]
_FIELDS: dict[type, tuple[str, ...]] = {
    cls: tuple(f.name for f in fields(cls)) for cls in (*_KINDS, Primitive, TriangleMesh, Impedance)
}
#: What precedes the fields of a nested dataclass in its array: the geometry kind.
_PREFIX: dict[type, tuple[int, ...]] = {
    Primitive: (0,),
    TriangleMesh: (1,),
    Impedance: (),
    ObjectAdded: (),
}
#: The fields that hold a dataclass (SceneSnapshot.objects: a tuple of them).
_HOLDS: dict[str, tuple[type, ...]] = {
    "geometry": (Primitive, TriangleMesh),
    "impedance": (Impedance,),
    "objects": (ObjectAdded,),
}
_FIELD_HOLDS = {cls: tuple((f, _HOLDS.get(f)) for f in names) for cls, names in _FIELDS.items()}
_AS_IS = frozenset({int, float, str, bool, type(None), bytes})


def _fields(v: Any, where: str) -> list[Any]:
    """The fields of dataclass ``v`` as msgspec.convert takes them: a nested dataclass as its
    array (it must be the dataclass, not a look-alike array), the rest made :func:`_plain`."""
    out = []
    for name, holds in _FIELD_HOLDS[type(v)]:
        x = getattr(v, name)
        if holds is None:
            out.append(x if type(x) in _AS_IS else _plain(x))
        elif name == "objects":
            ok = type(x) is tuple or type(x) is list
            out.append(
                [_nested(o, holds, f"{where}.{name}[{i}]") for i, o in enumerate(x)] if ok else x
            )
        else:
            out.append(_nested(x, holds, f"{where}.{name}"))
    return out


def _nested(v: Any, holds: tuple[type, ...], where: str) -> list[Any]:
    if type(v) not in holds:
        names = " or ".join(c.__name__ for c in holds)
        raise WireError(f"{where}: {type(v).__name__}, expected {names}")
    return [*_PREFIX[type(v)], *_fields(v, where)]


def _plain(v: Any) -> Any:
    """``v`` with tuples as lists, numpy scalars and other bytes-likes as Python values."""
    t = type(v)
    if t in _AS_IS:
        return v
    if t is tuple or t is list:
        return [x if type(x) in _AS_IS else _plain(x) for x in v]
    if t is dict:
        return {k: x if type(x) in _AS_IS else _plain(x) for k, x in v.items()}
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, bytearray | memoryview):
        return bytes(v)
    return v


def _bytes(v: Any, where: str) -> bytes:
    if not isinstance(v, bytes | bytearray | memoryview):
        raise WireError(f"{where}: must be bytes, got {type(v).__name__}")
    return bytes(v)


# ---------------------------------------------------------------------------- error messages

_MISSING = object()
_ERROR_RE = re.compile(r"(?P<reason>.*?)(?: - at `(?P<key>key` in `)?\$(?P<path>[^`]*)`)?", re.S)
_FINITE_BOUNDS = (f"`float` >= {-_FLOAT_MAX!r}", f"`float` <= {_FLOAT_MAX!r}")


def _is_struct(tp: Any) -> bool:
    return isinstance(tp, type) and issubclass(tp, msgspec.Struct)


def _resolve(tp: Any, value: Any) -> Any:
    """``tp`` without Annotated and None; of a union of tagged structs, ``value``'s member."""
    while True:
        if get_origin(tp) is Annotated:
            tp = get_args(tp)[0]
        elif get_origin(tp) in (Union, UnionType):
            members = [a for a in get_args(tp) if a is not type(None)]
            tag = value[0] if isinstance(value, list) and value else _MISSING
            tagged = [a for a in members if _is_struct(a) and a.__struct_config__.tag == tag]
            tp = (tagged or members)[0]
        else:
            return tp


def _bad_item(where: str, tp: Any, value: Any) -> tuple[str, Any]:
    """The ``where`` and value of the first item of dict ``value`` that is not a ``tp``."""
    for key, item in value.items() if isinstance(value, dict) else ():
        try:
            msgspec.convert(item, tp)
        except msgspec.ValidationError:
            return f"{where}[{key!r}]", item
    return f"{where}[...]", _MISSING


def _step(tp: Any, i: int) -> tuple[str, Any]:
    """The name (``.field`` or ``[i]``) and the type of element ``i`` of an array ``tp``."""
    if _is_struct(tp):
        j = i - (tp.__struct_config__.tag is not None)  # a tagged struct's array starts with it
        infos = msgspec.structs.fields(tp)
        if j < 0:
            return ".kind", int
        if j < len(infos):
            return f".{infos[j].name}", infos[j].type
        return f"[{i}]", Any
    args = get_args(tp)
    if len(args) == 1 or (len(args) == 2 and args[1] is Ellipsis):
        return f"[{i}]", args[0]
    return f"[{i}]", args[i] if i < len(args) else Any


def _named(e: msgspec.ValidationError, name: str, tp: Any, value: Any) -> WireError:
    """``e`` as a WireError that names the field (msgspec's path ``$[4][0][3]`` in a snapshot
    is ``SceneSnapshot.objects[0].geometry``) and quotes the bad value found in ``value``."""
    m = _ERROR_RE.fullmatch(str(e))
    reason, key, path = (m["reason"], m["key"], m["path"] or "") if m else (str(e), None, "")
    for bound in _FINITE_BOUNDS:
        reason = reason.replace(bound, "a finite `float`")
    where = name
    for step in re.findall(r"\[([^\]]*)\]", path):
        tp = _resolve(tp, value)
        if step.isdigit():
            i = int(step)
            suffix, tp = _step(tp, i)
            where += suffix
            value = value[i] if isinstance(value, list) and i < len(value) else _MISSING
        else:  # "..." for a dict value: msgspec does not say which key
            args = get_args(tp)
            tp = args[1] if len(args) == 2 else Any
            where, value = _bad_item(where, tp, value)
    if key:
        return WireError(f"{where}: a key: {reason}")
    if value is _MISSING or _is_struct(_resolve(tp, value)):
        return WireError(f"{where}: {reason}")
    shown = repr(value)
    return WireError(f"{where} = {shown if len(shown) <= 80 else shown[:77] + '...'}: {reason}")


# ---------------------------------------------------------------------------- encode / decode

_ENCODER = msgspec.msgpack.Encoder()
_HEADER = msgspec.msgpack.Decoder(_Header)


def _validated(msg: Any) -> msgspec.Struct:
    """The wire struct of ``msg``, checked; WireError if it is invalid."""
    kind = _KINDS.get(type(msg))
    if kind is None:
        if all(hasattr(msg, name) for name in _FIELDS[ModelChunk]):
            return _validated(ModelChunk.from_chunk(msg))
        raise WireError(f"{type(msg).__name__} is not a model or control message")
    tag: int = kind.cls.TAG  # type: ignore[attr-defined]
    plain = [MESSAGE_VERSION, tag, *_fields(msg, kind.cls.__name__)]
    try:
        wire: msgspec.Struct = msgspec.convert(plain, kind.wire, builtin_types=(bytes,))
    except msgspec.ValidationError as e:
        raise _named(e, kind.cls.__name__, kind.wire, plain) from e
    for name in kind.u64_fields:  # (msgpack cannot carry more; the decoder never sees more)
        if (v := getattr(wire, name)) > _U64_MAX:
            raise WireError(f"{kind.cls.__name__}.{name} = {v!r}: Expected `int` <= {_U64_MAX}")
    return wire


def check_message(msg: Message) -> None:
    """Validate ``msg`` as :func:`encode_message` would; raise WireError if invalid."""
    _validated(msg)


def encode_message(msg: Message | ChunkLike) -> bytes:
    """Validate and encode a model or control message (any object with the ModelChunk fields
    is encoded as a ModelChunk). Raises WireError on an invalid message."""
    return _ENCODER.encode(_validated(msg))


def _untyped(data: bytes | bytearray | memoryview) -> Any:
    """``data`` decoded without a schema (to quote a bad value), or _MISSING."""
    try:
        return msgspec.msgpack.decode(data)
    except (msgspec.DecodeError, RecursionError):
        return _MISSING


def decode_message(data: bytes | bytearray | memoryview) -> Message:
    """Decode and validate a model or control message. Raises only WireError."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise WireError(f"message must be bytes, got {type(data).__name__}")
    name: str = "message"
    tp: type[msgspec.Struct] = _Header
    try:
        header = _HEADER.decode(data)
        version, tag = header.version, header.tag
        if version != MESSAGE_VERSION:
            raise WireError(f"message format version {version!r}, expected {MESSAGE_VERSION}")
        kind = _BY_TAG.get(tag)
        if kind is None:
            raise WireError(f"message tag {tag!r}: unknown")
        name, tp = kind.cls.__name__, kind.wire
        wire = kind.decoder.decode(data)
    except msgspec.ValidationError as e:
        raise _named(e, name, tp, _untyped(data)) from e
    except msgspec.DecodeError as e:  # (msgspec < 0.23 raised UnicodeDecodeError, TypeError)
        raise WireError(f"not a msgpack message: {e}") from e
    except RecursionError as e:  # msgspec's guard against deep nesting (in motion, say)
        raise WireError(f"{name}: nested too deeply") from e
    msg: Message = kind.public(wire)
    return msg


__all__ = [
    "MESSAGE_VERSION",
    "ROLE_OPERATOR",
    "ROLE_REMOTE",
    "SHAPES",
    "ChunkLike",
    "ClockProbe",
    "ClockReply",
    "Geometry",
    "GeometryUpdate",
    "Heartbeat",
    "Impedance",
    "ImpedanceUpdate",
    "Message",
    "ModelChunk",
    "ObjectAdded",
    "ObjectRemoved",
    "Primitive",
    "SceneSnapshot",
    "SessionStart",
    "SessionStop",
    "SnapshotRequest",
    "Status",
    "TriangleMesh",
    "check_message",
    "decode_message",
    "encode_message",
]


M = TypeVar("M")
D = TypeVar("D")
T = TypeVar("T")


def drop_malformed(
    decode: Callable[[D], T], data: D, counters: MutableMapping[str, int]
) -> T | None:
    """``decode(data)``, or None with ``counters["malformed_dropped"]`` raised by one when it
    raises WireError: the receivers' one drop policy (count, drop, go on), for messages
    (:func:`decode_counted`) and kinematic samples (:meth:`shared.binding.PeerBinding.admit`)."""
    try:
        return decode(data)
    except WireError:
        counters["malformed_dropped"] += 1
        return None


def decode_counted(
    data: bytes | bytearray | memoryview, counters: MutableMapping[str, int]
) -> Message | None:
    """``data`` decoded as a message, or None, counted (:func:`drop_malformed`)."""
    return drop_malformed(decode_message, data, counters)


def decode_expected(
    data: bytes | bytearray | memoryview, cls: type[M], counters: MutableMapping[str, int]
) -> M | None:
    """``data`` decoded as a ``cls`` message, or None with ``counters["malformed_dropped"]``
    raised by one when it does not decode or is another kind of message (the receivers'
    drop policy for a key that carries one message type)."""
    msg = decode_counted(data, counters)
    if msg is None:
        return None
    if not isinstance(msg, cls):
        counters["malformed_dropped"] += 1
        return None
    return msg
