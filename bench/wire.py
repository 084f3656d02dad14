"""``teleop-bench wire``: the CPU cost per call of encoding and decoding each wire message kind.

For each model and control message kind (:data:`MESSAGES`, realistic messages: a box with a
motion law, a 642-vertex mesh, snapshots of ten objects, a 1 kB model chunk, the control
messages), in one run:

- ours: :func:`~shared.wire.messages.encode_message` (msgspec.convert validates the dataclass,
  then msgspec packs it) and :func:`~shared.wire.messages.decode_message` (msgspec decodes and
  validates in one pass, then the dataclass is built);
- the baseline, bare msgpack-python: ``msgpack.packb`` of the plain object that
  ``msgpack.unpackb`` makes of the same encoded bytes, and that ``unpackb`` itself: what the
  library costs without our schema, validation and dataclasses (``same_bytes`` in a row says
  whether ``packb`` wrote back exactly our bytes).

The hand-packed kinematic samples (:data:`KINEMATIC`: :mod:`shared.wire.kinematic`'s
``encode_operator`` / ``decode_operator``, ``encode_remote`` / ``decode_remote``, which
quantise and validate too) are timed alike, as rows of their own without a baseline.

Each figure is one function called in a batch of ``number`` calls (calibrated once per
function so that a batch takes about ``batch_ms``; the garbage collector off during the batch,
as in :mod:`timeit`), timed in thread CPU time (``time.thread_time_ns``: a loaded machine
preempting the run does not inflate it, and a clock read costs a system call, so batches
rather than single calls), divided by ``number``. ``repeats`` rounds interleave every batch of
every kind, ours and the baseline side by side (in alternating order from one round to the
next), so that drifts of the machine hit both alike; p50 and p99 are over the rounds.

Rows, one per kind: its encoded ``bytes``; ``encode_p50_us`` / ``encode_p99_us`` and
``decode_…`` per call; for the messages also ``bare_encode_…`` / ``bare_decode_…`` and
``encode_ratio`` / ``decode_ratio``, ours over the baseline at p50. Metrics: the median and the
largest of those ratios over the message kinds, and the kinematic samples' p50s.
"""

from __future__ import annotations

import datetime as _dt
import gc
import statistics
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import msgpack
import numpy as np
import typer

from bench.results import make_result, percentiles, print_metrics, write_json
from bench.transport import operator_sample
from shared.errors import ConfigError, WireError
from shared.wire.kinematic import (
    ObjectState,
    OperatorSample,
    RemoteSample,
    decode_operator,
    decode_remote,
    encode_operator,
    encode_remote,
)
from shared.wire.messages import (
    ClockProbe,
    ClockReply,
    GeometryUpdate,
    Heartbeat,
    Impedance,
    ImpedanceUpdate,
    Message,
    ModelChunk,
    ObjectAdded,
    ObjectRemoved,
    Primitive,
    SceneSnapshot,
    SessionStart,
    SessionStop,
    SnapshotRequest,
    Status,
    TriangleMesh,
    decode_message,
    encode_message,
)

DEFAULT_REPEATS = 200
QUICK_REPEATS = 40
DEFAULT_BATCH_MS = 2.0
QUICK_BATCH_MS = 1.0
TIMINGS = ("encode", "bare_encode", "decode", "bare_decode")

# ---------------------------------------------------------------------------- the messages

IDENTITY = (0.0, 0.0, 0.0, 1.0)
IMP = Impedance(2000.0, 5.0, 0.4, 0.5)


def _mesh(n_vertices: int, n_triangles: int) -> TriangleMesh:
    rng = np.random.default_rng(0)
    return TriangleMesh.from_arrays(
        rng.normal(size=(n_vertices, 3)), rng.integers(0, n_vertices, size=(n_triangles, 3))
    )


MESH = _mesh(642, 1280)  # an icosphere of 3 subdivisions: 7.7 kB of vertices, 15 kB of indices
PRIMITIVES = (
    Primitive.box(0.3, 0.2, 0.01),
    Primitive.sphere(0.03),
    Primitive.cylinder(0.02, 0.1),
    Primitive.capsule(0.01, 0.12),
    Primitive.plane(),
)


def _object(object_id: int, geometry: Primitive | TriangleMesh) -> ObjectAdded:
    motion = {"law": "random_walk", "csv": "board_random_walk.csv", "period_s": 4.0}
    return ObjectAdded(
        object_id,
        3,
        f"object-{object_id}",
        geometry,
        IMP,
        (0.5, 0.1 * object_id, 0.02),
        IDENTITY,
        object_id == 0,
        motion if object_id == 1 else None,
    )


OBJECTS = (*(_object(k, PRIMITIVES[k % 5]) for k in range(9)), _object(9, MESH))

MESSAGES: dict[str, Message] = {
    "ObjectAdded (box, motion)": _object(1, PRIMITIVES[0]),
    "ObjectRemoved": ObjectRemoved(4, 7),
    "GeometryUpdate (sphere)": GeometryUpdate(4, 8, PRIMITIVES[1]),
    "GeometryUpdate (mesh 642 v)": GeometryUpdate(4, 8, MESH),
    "ImpedanceUpdate": ImpedanceUpdate(4, 9, IMP),
    "SceneSnapshot (10 obj, 1 mesh)": SceneSnapshot(12, OBJECTS),
    "SceneSnapshot (10 primitives)": SceneSnapshot(
        12, tuple(_object(k, PRIMITIVES[k % 5]) for k in range(10))
    ),
    "ModelChunk (1 kB)": ModelChunk(9, 3, 2, 24, 23_000, bytes(1000)),
    "SnapshotRequest (3 ids)": SnapshotRequest((1, 4, 9)),
    "ClockProbe": ClockProbe(77, 1_700_000_000_123_456_789),
    "ClockReply": ClockReply(
        77, 1_700_000_000_123_456_789, 1_700_000_000_223_456_789, 1_700_000_000_223_556_789
    ),
    "Heartbeat": Heartbeat("operator", 1234, 1_700_000_000_123_456_789, "engaged"),
    "SessionStart": SessionStart("lab-7", "operator", 1_700_000_000_000_000_000),
    "SessionStop": SessionStop("lab-7", "operator", "shutdown", 1_700_000_000_000_000_000),
    "Status (6 codes, 6 values)": Status(
        "remote",
        1_700_000_000_123_456_789,
        {f"code_{k}": k for k in range(6)},
        {f"value_{k}": k * 0.25 for k in range(6)},
        "monitor intervening",
    ),
}

# ---------------------------------------------------------------------------- kinematic samples

_TILTED = (0.0, 0.0, 0.38268343, 0.92387953)  # 45° about z


def _states(n: int, velocities: bool) -> tuple[ObjectState, ...]:
    return tuple(
        ObjectState(
            object_id=k + 1,
            version=3,
            position_m=(0.4 + 0.01 * k, -0.1, 0.05),
            orientation_xyzw=_TILTED,
            velocity_m_s=(0.01, 0.0, -0.002) if velocities else None,
        )
        for k in range(n)
    )


def _operator_sample(n_objects: int) -> OperatorSample:
    """The transport bench's plausible operator sample (:func:`bench.transport.operator_sample`)."""
    return operator_sample(42, 1_700_000_000_123_456_789, n_objects)


def _remote_sample(n_objects: int, full: bool) -> RemoteSample:
    return RemoteSample(
        session_tag=0x1234,
        seq=9,
        send_ns=1_700_000_000_123_456_789,
        echo_seq=41,
        echo_hold_us=350,
        ee_position_m=(0.45, 0.02, 0.12),
        ee_orientation_xyzw=(0.0, 0.70710678, 0.0, 0.70710678),
        tool_force_n=(0.0, 0.1, 2.4),
        tool_torque_nm=(0.01, -0.02, 0.0) if full else None,
        ee_velocity_m_s=(0.05, -0.01, 0.0) if full else None,
        objects=_states(n_objects, velocities=full),
        in_contact=True,
    )


#: name → (the slug of its metrics, the sample)
KINEMATIC: dict[str, tuple[str, OperatorSample | RemoteSample]] = {
    "OperatorSample (1 obj)": ("operator_1obj", _operator_sample(1)),
    "OperatorSample (10 obj)": ("operator_10obj", _operator_sample(10)),
    "RemoteSample (1 obj)": ("remote_1obj", _remote_sample(1, full=False)),
    "RemoteSample (10 obj, vel, torque)": ("remote_10obj_full", _remote_sample(10, full=True)),
}

# ---------------------------------------------------------------------------- cases and timing


@dataclass(frozen=True)
class Case:
    """One kind: the functions timed (by :data:`TIMINGS` name; a kinematic sample has no
    ``bare_…``), its encoded size, whether bare ``packb`` wrote back our exact bytes (messages)
    and the slug of its metrics (kinematic samples)."""

    kind: str
    group: str  # "message" or "kinematic"
    calls: Mapping[str, Callable[[], object]]
    size_bytes: int
    same_bytes: bool | None = None
    slug: str = ""


def message_case(kind: str, msg: Message) -> Case:
    """Ours and the bare msgpack baseline for ``msg``; WireError if it does not round-trip."""
    data = encode_message(msg)
    if decode_message(data) != msg:
        raise WireError(f"{kind}: decode_message(encode_message(msg)) != msg")
    plain = msgpack.unpackb(data)
    return Case(
        kind,
        "message",
        {
            "encode": lambda: encode_message(msg),
            "bare_encode": lambda: msgpack.packb(plain),
            "decode": lambda: decode_message(data),
            "bare_decode": lambda: msgpack.unpackb(data),
        },
        len(data),
        msgpack.packb(plain) == data,
    )


def kinematic_case(kind: str, slug: str, sample: OperatorSample | RemoteSample) -> Case:
    """The hand-packed codec for ``sample`` (no baseline)."""
    if isinstance(sample, OperatorSample):
        op = sample
        data = encode_operator(op)
        calls: dict[str, Callable[[], object]] = {
            "encode": lambda: encode_operator(op),
            "decode": lambda: decode_operator(data),
        }
    else:
        rm = sample
        data = encode_remote(rm)
        calls = {"encode": lambda: encode_remote(rm), "decode": lambda: decode_remote(data)}
    return Case(kind, "kinematic", calls, len(data), slug=slug)


def cases() -> list[Case]:
    """Every message kind, then every kinematic sample."""
    return [message_case(k, m) for k, m in MESSAGES.items()] + [
        kinematic_case(k, slug, s) for k, (slug, s) in KINEMATIC.items()
    ]


def batch_ns(fn: Callable[[], object], number: int) -> int:
    """Thread CPU time of ``number`` calls of ``fn``, the garbage collector off."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        t0 = time.thread_time_ns()
        for _ in range(number):
            fn()
        return time.thread_time_ns() - t0
    finally:
        if enabled:
            gc.enable()


def calibrate(fn: Callable[[], object], target_ns: int) -> int:
    """How many calls of ``fn`` take about ``target_ns`` of CPU (at least 1); warms it up."""
    number = 1
    while True:
        elapsed = batch_ns(fn, number)
        if elapsed >= target_ns // 4 or number >= 1 << 24:
            return max(1, round(number * target_ns / max(elapsed, 1)))
        number *= 2


def measure(
    repeats: int, batch_ms: float, kinds: Sequence[Case] | None = None
) -> tuple[dict[str, float], list[dict[str, Any]]]:
    """Time every case (module docstring): the metrics and one row per kind."""
    if repeats < 1:
        raise ConfigError(f"repeats must be ≥ 1, got {repeats}")
    if not batch_ms > 0.0:
        raise ConfigError(f"batch_ms must be > 0, got {batch_ms}")
    todo = cases() if kinds is None else list(kinds)
    target_ns = round(batch_ms * 1e6)
    numbers = {(c.kind, t): calibrate(fn, target_ns) for c in todo for t, fn in c.calls.items()}
    per_call_ns: dict[tuple[str, str], list[float]] = {key: [] for key in numbers}
    for r in range(repeats):
        for c in todo:
            order = list(c.calls.items())
            if r % 2:  # ours first in even rounds, the baseline first in odd ones
                order = [(t, fn) for t, fn in reversed(order)]
            for t, fn in order:
                number = numbers[c.kind, t]
                per_call_ns[c.kind, t].append(batch_ns(fn, number) / number)
    return summarise(todo, per_call_ns)


def summarise(
    kinds: Sequence[Case], per_call_ns: Mapping[tuple[str, str], Sequence[float]]
) -> tuple[dict[str, float], list[dict[str, Any]]]:
    """The metrics and rows of :func:`measure` from each (kind, timing)'s per-call CPU times
    in ns, one per round."""
    rows: list[dict[str, Any]] = []
    for c in kinds:
        row: dict[str, Any] = {"kind": c.kind, "group": c.group, "bytes": c.size_bytes}
        for t in TIMINGS:
            if (c.kind, t) in per_call_ns:
                p = percentiles(np.asarray(per_call_ns[c.kind, t]) / 1e3, (50, 99))
                row[f"{t}_p50_us"], row[f"{t}_p99_us"] = p["p50"], p["p99"]
        for op in ("encode", "decode"):
            if f"bare_{op}_p50_us" in row:
                row[f"{op}_ratio"] = row[f"{op}_p50_us"] / row[f"bare_{op}_p50_us"]
        if c.same_bytes is not None:
            row["same_bytes"] = c.same_bytes
        rows.append(row)
    metrics: dict[str, float] = {}
    messages = [r for r in rows if r["group"] == "message"]
    metrics["message_kinds"] = float(len(messages))
    for op in ("encode", "decode"):
        ratios = [r[f"{op}_ratio"] for r in messages if f"{op}_ratio" in r]
        metrics[f"{op}_ratio_median"] = statistics.median(ratios) if ratios else float("nan")
        metrics[f"{op}_ratio_max"] = max(ratios) if ratios else float("nan")
    for c, r in zip(kinds, rows, strict=True):
        if c.slug:
            for op in ("encode", "decode"):
                if f"{op}_p50_us" in r:
                    metrics[f"{c.slug}_{op}_p50_us"] = r[f"{op}_p50_us"]
    return metrics, rows


# ---------------------------------------------------------------------------- the command


def _fig(row: Mapping[str, Any], key: str) -> str:
    v = row.get(key)
    return f"{v:8.2f}" if v is not None else f"{'':8}"


def _ratio(row: Mapping[str, Any], key: str) -> str:
    v = row.get(key)
    return f"{v:5.1f}×" if v is not None else f"{'':6}"


def table(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The rows as text lines: per call in µs, p50 / p99, ours and bare msgpack, ×ours/bare."""
    head = f"{'µs per call, p50 / p99':35} {'bytes':>6} |"
    cols = f"{'ours':>17} {'bare':>17} {'ratio':>6} |"
    lines = [
        f"{'':35} {'':6} |{'encode':^43}|{'decode':^43}|",
        f"{head}{cols}{cols}",
    ]
    for r in rows:
        parts = [f"{r['kind']:35} {r['bytes']:6d} |"]
        for op in ("encode", "decode"):
            parts.append(
                f"{_fig(r, f'{op}_p50_us')} {_fig(r, f'{op}_p99_us')} "
                f"{_fig(r, f'bare_{op}_p50_us')} {_fig(r, f'bare_{op}_p99_us')} "
                f"{_ratio(r, f'{op}_ratio')} |"
            )
        lines.append("".join(parts))
    return lines


def register(app: typer.Typer) -> None:
    @app.command("wire")
    def wire_cmd(
        quick: Annotated[
            bool,
            typer.Option(
                help=f"{QUICK_REPEATS} rounds of {QUICK_BATCH_MS:g} ms batches instead of "
                f"{DEFAULT_REPEATS} of {DEFAULT_BATCH_MS:g} ms"
            ),
        ] = False,
        repeats: Annotated[int | None, typer.Option(help="rounds; p50 / p99 are over them")] = None,
        batch_ms: Annotated[
            float | None, typer.Option(help="CPU ms each timed batch of calls aims at")
        ] = None,
        json_path: Annotated[Path | None, typer.Option("--json", help="spec-08 JSON file")] = None,
    ) -> None:
        """CPU time per call of encoding and decoding each model and control message kind
        (ours, validating, beside bare msgpack-python) and each kinematic sample."""
        started = _dt.datetime.now(_dt.UTC)
        n = repeats if repeats is not None else QUICK_REPEATS if quick else DEFAULT_REPEATS
        ms = batch_ms if batch_ms is not None else QUICK_BATCH_MS if quick else DEFAULT_BATCH_MS
        metrics, rows = measure(n, ms)
        result = make_result(
            "wire",
            quick=quick,
            params={
                "repeats": n,
                "batch_ms": ms,
                "clock": "time.thread_time_ns",
                "msgpack": msgpack.version,
                "baseline": "msgpack.packb / msgpack.unpackb of the same bytes",
            },
            metrics=metrics,
            rows=rows,
            started_at=started,
        )
        print_metrics(result)
        for line in table(rows):
            typer.echo(line)
        write_json(result, json_path)
