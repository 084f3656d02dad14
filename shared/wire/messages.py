"""Model and control messages: frozen dataclasses carried as msgpack.

Every message is one msgpack array ``[MESSAGE_VERSION, tag, field, field, ...]`` with the
fields in dataclass order (packed with ``use_bin_type=True``; unpacked with ``raw=False`` and
``strict_map_key=True``). Tags:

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

:func:`encode_message` validates a message before packing it and :func:`decode_message`
validates what it unpacked with the same rules; both raise only
:class:`~shared.errors.WireError`. :func:`check_message` runs the validation alone.
"""

from __future__ import annotations

import math
import numbers
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar, Literal, Protocol, TypeAlias, TypeVar

import msgpack
import numpy as np
import numpy.typing as npt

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
    """Anything with the fields of a model chunk (e.g. shared.priority's Chunk)."""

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
        """Convert any object with the chunk fields (e.g. ``shared.priority.Chunk``)."""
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

# ---------------------------------------------------------------------------- field codecs
# Each codec is (to_wire, from_wire); both validate and raise WireError naming the field.

_Conv = Callable[[Any, str], Any]


def _uint(bits: int) -> _Conv:
    top = (1 << bits) - 1

    def conv(v: Any, where: str) -> int:
        if isinstance(v, bool) or not isinstance(v, numbers.Integral) or not 0 <= int(v) <= top:
            raise WireError(f"{where} = {v!r}: must be an integer in 0..{top}")
        return int(v)

    return conv


_u16 = _uint(16)
_u32 = _uint(32)
_u64 = _uint(64)


def _i64(v: Any, where: str) -> int:
    if (
        isinstance(v, bool)
        or not isinstance(v, numbers.Integral)
        or not _I64_MIN <= int(v) <= _I64_MAX
    ):
        raise WireError(f"{where} = {v!r}: must be a 64-bit signed integer")
    return int(v)


def _finite(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, numbers.Real):
        raise WireError(f"{where} = {v!r}: must be a number")
    f = float(v)
    if not math.isfinite(f):
        raise WireError(f"{where} = {v!r}: must be finite")
    return f


def _nonneg(v: Any, where: str) -> float:
    f = _finite(v, where)
    if f < 0.0:
        raise WireError(f"{where} = {v!r}: must be ≥ 0")
    return f


def _positive(v: Any, where: str) -> float:
    f = _finite(v, where)
    if f <= 0.0:
        raise WireError(f"{where} = {v!r}: must be > 0")
    return f


def _bool(v: Any, where: str) -> bool:
    if type(v) is not bool:
        raise WireError(f"{where} = {v!r}: must be a bool")
    return v


def _seq(v: Any, where: str, n: int | None = None) -> Sequence[Any]:
    if not isinstance(v, list | tuple):
        raise WireError(f"{where} = {v!r}: must be an array")
    if n is not None and len(v) != n:
        raise WireError(f"{where}: {len(v)} elements, expected {n}")
    return v


def _vec3(v: Any, where: str) -> Vec3:
    x, y, z = _seq(v, where, 3)
    return (_finite(x, where), _finite(y, where), _finite(z, where))


def _quat(v: Any, where: str) -> Quat:
    x, y, z, w = _seq(v, where, 4)
    q = (_finite(x, where), _finite(y, where), _finite(z, where), _finite(w, where))
    if abs(math.sqrt(sum(c * c for c in q)) - 1.0) > UNIT_TOLERANCE:
        raise WireError(f"{where} = {v!r}: not a unit quaternion (x, y, z, w)")
    return q


def _text(max_chars: int, min_chars: int = 0) -> _Conv:
    def conv(v: Any, where: str) -> str:
        if type(v) is not str or not min_chars <= len(v) <= max_chars:
            raise WireError(
                f"{where} = {v!r}: must be a string of {min_chars}..{max_chars} characters"
            )
        return v

    return conv


def _role(v: Any, where: str) -> str:
    if type(v) is not str or not _ROLE_RE.match(v):
        raise WireError(f"{where} = {v!r}: must match {_ROLE_RE.pattern}")
    return v


def _session(v: Any, where: str) -> str:
    if type(v) is not str:
        raise WireError(f"{where} = {v!r}: must be a string")
    try:
        return check_session(v)
    except ConfigError as e:
        raise WireError(f"{where}: {e}") from e


def _bytes(v: Any, where: str) -> bytes:
    if not isinstance(v, bytes | bytearray | memoryview):
        raise WireError(f"{where}: must be bytes, got {type(v).__name__}")
    return bytes(v)


def _geometry_fields(g: Primitive, where: str) -> tuple[Vec3 | None, float | None, float | None]:
    shape = g.shape
    if shape not in SHAPES:
        raise WireError(f"{where}.shape = {shape!r}: must be one of {', '.join(SHAPES)}")
    he, r, h = g.half_extents_m, g.radius_m, g.height_m
    need = {
        "box": (True, False, False),
        "sphere": (False, True, False),
        "cylinder": (False, True, True),
        "capsule": (False, True, True),
        "plane": (False, False, False),
    }[shape]
    for name, value, needed in zip(
        ("half_extents_m", "radius_m", "height_m"), (he, r, h), need, strict=True
    ):
        if needed and value is None:
            raise WireError(f"{where}.{name}: required for a {shape}")
        if not needed and value is not None:
            raise WireError(f"{where}.{name} = {value!r}: not used by a {shape}, must be None")
    ohe: Vec3 | None = None
    if he is not None:
        ohe = _vec3(he, f"{where}.half_extents_m")
        if min(ohe) <= 0.0:
            raise WireError(f"{where}.half_extents_m = {he!r}: must be > 0")
    return (
        ohe,
        None if r is None else _positive(r, f"{where}.radius_m"),
        None if h is None else _positive(h, f"{where}.height_m"),
    )


def _check_mesh(vertices: bytes, indices: bytes, where: str) -> None:
    if len(vertices) % 12 or len(indices) % 12:
        raise WireError(
            f"{where}: {len(vertices)} vertex bytes and {len(indices)} index bytes must both "
            "be multiples of 12 (3 × float32, 3 × uint32)"
        )
    if not vertices or not indices:
        raise WireError(f"{where}: a mesh needs at least one vertex and one triangle")
    v = np.frombuffer(vertices, dtype="<f4")
    if not bool(np.isfinite(v).all()):
        raise WireError(f"{where}: non-finite vertex coordinate")
    i = np.frombuffer(indices, dtype="<u4")
    top = int(i.max())
    if top >= len(vertices) // 12:
        raise WireError(f"{where}: index {top} out of range for {len(vertices) // 12} vertices")


def _geometry_to(g: Any, where: str) -> list[Any]:
    if type(g) is Primitive:
        he, r, h = _geometry_fields(g, where)
        return [0, g.shape, None if he is None else list(he), r, h]
    if type(g) is TriangleMesh:
        vb, ib = _bytes(g.vertices, f"{where}.vertices"), _bytes(g.indices, f"{where}.indices")
        _check_mesh(vb, ib, where)
        return [1, vb, ib]
    raise WireError(f"{where}: {type(g).__name__} is not a Primitive or TriangleMesh")


def _geometry_from(v: Any, where: str) -> Geometry:
    items = _seq(v, where)
    if len(items) == 5 and items[0] == 0 and type(items[0]) is int:
        shape = items[1]
        if shape not in SHAPES:
            raise WireError(f"{where}.shape = {shape!r}: must be one of {', '.join(SHAPES)}")
        p = Primitive(shape, items[2], items[3], items[4])
        he, r, h = _geometry_fields(p, where)
        return Primitive(shape, he, r, h)
    if len(items) == 3 and items[0] == 1 and type(items[0]) is int:
        vb, ib = _bytes(items[1], f"{where}.vertices"), _bytes(items[2], f"{where}.indices")
        _check_mesh(vb, ib, where)
        return TriangleMesh(vb, ib)
    raise WireError(f"{where}: not a geometry")


def _impedance_to(imp: Any, where: str) -> list[float]:
    if type(imp) is not Impedance:
        raise WireError(f"{where}: {type(imp).__name__} is not an Impedance")
    return [
        _nonneg(imp.stiffness_n_m, f"{where}.stiffness_n_m"),
        _nonneg(imp.damping_n_s_m, f"{where}.damping_n_s_m"),
        _nonneg(imp.friction, f"{where}.friction"),
        _nonneg(imp.mass_kg, f"{where}.mass_kg"),
    ]


def _impedance_from(v: Any, where: str) -> Impedance:
    k, d, mu, m = _seq(v, where, 4)
    return Impedance(
        _nonneg(k, f"{where}.stiffness_n_m"),
        _nonneg(d, f"{where}.damping_n_s_m"),
        _nonneg(mu, f"{where}.friction"),
        _nonneg(m, f"{where}.mass_kg"),
    )


def _json_like(v: Any, where: str, depth: int) -> Any:
    if depth > MAX_MOTION_DEPTH:
        raise WireError(f"{where}: nested deeper than {MAX_MOTION_DEPTH}")
    if v is None or type(v) is bool or type(v) is str:
        return v
    if type(v) is int:
        return _i64(v, where)
    if type(v) is float:
        return _finite(v, where)
    if isinstance(v, list | tuple):
        return [_json_like(x, f"{where}[{i}]", depth + 1) for i, x in enumerate(v)]
    if isinstance(v, dict):
        out: dict[str, Any] = {}
        for key, x in v.items():
            if type(key) is not str:
                raise WireError(f"{where}: key {key!r} is not a string")
            out[key] = _json_like(x, f"{where}.{key}", depth + 1)
        return out
    raise WireError(f"{where}: {type(v).__name__} is not allowed (JSON-like values only)")


def _motion(v: Any, where: str) -> dict[str, Any] | None:
    if v is None:
        return None
    if not isinstance(v, dict):
        raise WireError(f"{where}: must be a dict or None")
    out: dict[str, Any] = _json_like(v, where, 0)
    return out


def _name_map(value_conv: _Conv) -> _Conv:
    def conv(v: Any, where: str) -> dict[str, Any]:
        if not isinstance(v, dict):
            raise WireError(f"{where}: must be a dict")
        out = {}
        for key, x in v.items():
            if type(key) is not str or not 1 <= len(key) <= 64:
                raise WireError(f"{where}: key {key!r} must be a string of 1..64 characters")
            out[key] = value_conv(x, f"{where}.{key}")
        return out

    return conv


def _opt_ids(v: Any, where: str) -> list[int] | None:
    if v is None:
        return None
    ids = [_u16(x, f"{where}[{i}]") for i, x in enumerate(_seq(v, where))]
    if len(set(ids)) != len(ids):
        raise WireError(f"{where}: duplicate object id")
    return ids


def _opt_ids_from(v: Any, where: str) -> tuple[int, ...] | None:
    ids = _opt_ids(v, where)
    return None if ids is None else tuple(ids)


def _same(conv: _Conv) -> tuple[_Conv, _Conv]:
    return conv, conv


_OBJECT_ADDED_FIELDS: tuple[tuple[str, tuple[_Conv, _Conv]], ...] = (
    ("object_id", _same(_u16)),
    ("version", _same(_u32)),
    ("name", _same(_text(MAX_NAME_CHARS, 1))),
    ("geometry", (_geometry_to, _geometry_from)),
    ("impedance", (_impedance_to, _impedance_from)),
    ("position_m", (lambda v, w: list(_vec3(v, w)), _vec3)),
    ("orientation_xyzw", (lambda v, w: list(_quat(v, w)), _quat)),
    ("static", _same(_bool)),
    ("motion", _same(_motion)),
)


def _object_to(o: Any, where: str) -> list[Any]:
    if type(o) is not ObjectAdded:
        raise WireError(f"{where}: {type(o).__name__} is not an ObjectAdded")
    return [to(getattr(o, name), f"{where}.{name}") for name, (to, _) in _OBJECT_ADDED_FIELDS]


def _object_from(v: Any, where: str) -> ObjectAdded:
    items = _seq(v, where, len(_OBJECT_ADDED_FIELDS))
    return ObjectAdded(
        *(
            frm(x, f"{where}.{name}")
            for (name, (_, frm)), x in zip(_OBJECT_ADDED_FIELDS, items, strict=True)
        )
    )


def _objects_to(v: Any, where: str) -> list[list[Any]]:
    out = [_object_to(o, f"{where}[{i}]") for i, o in enumerate(_seq(v, where))]
    ids = [item[0] for item in out]
    if len(set(ids)) != len(ids):
        raise WireError(f"{where}: duplicate object id")
    return out


def _objects_from(v: Any, where: str) -> tuple[ObjectAdded, ...]:
    out = tuple(_object_from(o, f"{where}[{i}]") for i, o in enumerate(_seq(v, where)))
    if len({o.object_id for o in out}) != len(out):
        raise WireError(f"{where}: duplicate object id")
    return out


def _chunk_check(m: ModelChunk) -> None:
    if m.count < 1 or m.index >= m.count:
        raise WireError(f"ModelChunk: index {m.index} of count {m.count}: need 0 ≤ index < count")
    if len(m.data) > m.total_bytes:
        raise WireError(f"ModelChunk: {len(m.data)} data bytes exceed total_bytes {m.total_bytes}")


_SPECS: dict[type, tuple[tuple[str, tuple[_Conv, _Conv]], ...]] = {
    ObjectAdded: _OBJECT_ADDED_FIELDS,
    ObjectRemoved: (("object_id", _same(_u16)), ("version", _same(_u32))),
    GeometryUpdate: (
        ("object_id", _same(_u16)),
        ("version", _same(_u32)),
        ("geometry", (_geometry_to, _geometry_from)),
    ),
    ImpedanceUpdate: (
        ("object_id", _same(_u16)),
        ("version", _same(_u32)),
        ("impedance", (_impedance_to, _impedance_from)),
    ),
    SceneSnapshot: (
        ("scene_version", _same(_u32)),
        ("objects", (_objects_to, _objects_from)),
    ),
    ModelChunk: (
        ("object_id", _same(_u16)),
        ("version", _same(_u32)),
        ("index", _same(_u32)),
        ("count", _same(_u32)),
        ("total_bytes", _same(_u64)),
        ("data", _same(_bytes)),
    ),
    SnapshotRequest: (("object_ids", (_opt_ids, _opt_ids_from)),),
    ClockProbe: (("probe_id", _same(_u32)), ("t1_ns", _same(_u64))),
    ClockReply: (
        ("probe_id", _same(_u32)),
        ("t1_ns", _same(_u64)),
        ("t2_ns", _same(_u64)),
        ("t3_ns", _same(_u64)),
    ),
    Heartbeat: (
        ("role", _same(_role)),
        ("seq", _same(_u32)),
        ("now_ns", _same(_u64)),
        ("state", _same(_text(64))),
    ),
    SessionStart: (
        ("session", _same(_session)),
        ("role", _same(_role)),
        ("epoch", _same(_u64)),
    ),
    SessionStop: (
        ("session", _same(_session)),
        ("role", _same(_role)),
        ("reason", _same(_text(MAX_TEXT_CHARS))),
        ("epoch", _same(_u64)),
    ),
    Status: (
        ("role", _same(_role)),
        ("now_ns", _same(_u64)),
        ("codes", _same(_name_map(_i64))),
        ("values", _same(_name_map(_finite))),
        ("text", _same(_text(MAX_TEXT_CHARS))),
    ),
}
_BY_TAG: dict[int, type] = {cls.TAG: cls for cls in _SPECS}  # type: ignore[attr-defined]
_CHUNK_FIELDS = tuple(f.name for f in fields(ModelChunk))


def _to_wire(msg: Any) -> list[Any]:
    cls = type(msg)
    spec = _SPECS.get(cls)
    if spec is None:
        if all(hasattr(msg, name) for name in _CHUNK_FIELDS):
            return _to_wire(ModelChunk.from_chunk(msg))
        raise WireError(f"{cls.__name__} is not a model or control message")
    name = cls.__name__
    body = [to(getattr(msg, f), f"{name}.{f}") for f, (to, _) in spec]
    if cls is ModelChunk:
        _chunk_check(msg)
    return [MESSAGE_VERSION, cls.TAG, *body]


def check_message(msg: Message) -> None:
    """Validate ``msg`` as :func:`encode_message` would; raise WireError if invalid."""
    _to_wire(msg)


def encode_message(msg: Message | ChunkLike) -> bytes:
    """Validate and encode a model or control message (any object with the ModelChunk fields
    is encoded as a ModelChunk). Raises WireError on an invalid message."""
    out: bytes = msgpack.packb(_to_wire(msg), use_bin_type=True)
    return out


def decode_message(data: bytes | bytearray | memoryview) -> Message:
    """Decode and validate a model or control message. Raises only WireError."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise WireError(f"message must be bytes, got {type(data).__name__}")
    try:
        obj = msgpack.unpackb(data, raw=False, use_list=True, strict_map_key=True)
    except (msgpack.UnpackException, ValueError, TypeError) as e:
        raise WireError(f"not a msgpack message: {e}") from e
    if not isinstance(obj, list) or len(obj) < 2:
        raise WireError("message: expected an array [version, tag, fields...]")
    version, tag = obj[0], obj[1]
    if type(version) is not int or version != MESSAGE_VERSION:
        raise WireError(f"message format version {version!r}, expected {MESSAGE_VERSION}")
    cls = _BY_TAG.get(tag) if type(tag) is int else None
    if cls is None:
        raise WireError(f"message tag {tag!r}: unknown")
    spec = _SPECS[cls]
    body = obj[2:]
    name = cls.__name__
    if len(body) != len(spec):
        raise WireError(f"{name}: {len(body)} fields, expected {len(spec)}")
    msg: Message = cls(
        *(frm(v, f"{name}.{f}") for (f, (_, frm)), v in zip(spec, body, strict=True))
    )
    if type(msg) is ModelChunk:
        _chunk_check(msg)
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


def decode_expected(
    data: bytes | bytearray | memoryview, cls: type[M], counters: dict[str, int]
) -> M | None:
    """``data`` decoded as a ``cls`` message, or None with ``counters["malformed_dropped"]``
    raised by one when it does not decode or is another kind of message (the receivers'
    drop policy for a key that carries one message type)."""
    try:
        msg = decode_message(data)
    except WireError:
        counters["malformed_dropped"] += 1
        return None
    if not isinstance(msg, cls):
        counters["malformed_dropped"] += 1
        return None
    return msg
