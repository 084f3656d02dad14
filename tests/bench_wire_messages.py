"""Encode/decode cost of each model and control message kind (not a test; run it by hand).

    nice -n 10 .venv/bin/python -m tests.bench_wire_messages

Prints, for realistic messages, the best of 5 timeit repeats in microseconds of CPU time per
call (process time: a loaded machine preempting the run does not inflate it).
"""

from __future__ import annotations

import time
import timeit

import numpy as np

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


def _best_us(fn: object, number: int) -> float:
    times = timeit.repeat(fn, number=number, repeat=5, timer=time.process_time)  # type: ignore[arg-type]
    return min(times) / number * 1e6


def main() -> None:
    print(f"{'message':34} {'bytes':>7} {'encode µs':>10} {'decode µs':>10}")
    for name, msg in MESSAGES.items():
        data = encode_message(msg)
        assert decode_message(data) == msg
        number = 200 if len(data) > 10_000 else 5000
        enc = _best_us(lambda msg=msg: encode_message(msg), number)
        dec = _best_us(lambda data=data: decode_message(data), number)
        print(f"{name:34} {len(data):7d} {enc:10.2f} {dec:10.2f}")


if __name__ == "__main__":
    main()
