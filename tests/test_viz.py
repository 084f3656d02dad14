"""shared.viz: config validation, the session's recording id, the no-op sink, and a saved .rrd."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from shared.config import validate
from shared.errors import ConfigError
from shared.viz import VizConfig, VizSink, geometry_archetype, recording_id, scalar_path

RERUN = Path(sys.executable).parent / "rerun"


def test_recording_id_is_shared_by_both_daemons_of_a_session() -> None:
    assert recording_id("lab-1") == recording_id("lab-1")
    assert recording_id("lab-1") != recording_id("lab-2")
    with pytest.raises(ConfigError):
        recording_id("bad session")


def test_config_rejects_save_without_path_and_connect_without_address() -> None:
    with pytest.raises(ConfigError, match="rrd_path"):
        validate(VizConfig, {"mode": "save"})
    with pytest.raises(ConfigError, match="address"):
        validate(VizConfig, {"mode": "connect"})
    with pytest.raises(ConfigError, match="pose_rate_hz"):
        validate(VizConfig, {"pose_rate_hz": 0})


def test_mode_none_starts_nothing_and_ignores_calls() -> None:
    sink = VizSink(VizConfig(), "s")
    for k in range(100):
        sink.object_pose("operator", 1, "board", (0, 0, 0), (0, 0, 0, 1), k)
        sink.ink("operator", (0, 0, 0), k)
        sink.scalar("operator/rtt_ms", 1.0, k)
    assert sink._thread is None and not sink._slots and not sink._queue
    sink.close()


def test_scalars_are_grouped_into_plot_panels() -> None:
    assert scalar_path("operator/rtt_ms") == "plots/network/operator/rtt_ms"
    assert scalar_path("remote/force_n") == "plots/force/remote/force_n"
    assert scalar_path("operator/whatever") == "plots/other/operator/whatever"


def test_geometry_kinds() -> None:
    import rerun as rr

    color = (1, 2, 3, 255)
    assert isinstance(geometry_archetype({"half_extents": (1, 1, 1)}, color), rr.Boxes3D)
    mesh = {"vertices": [0, 0, 0, 1, 0, 0, 0, 1, 0], "triangles": [0, 1, 2]}
    assert isinstance(geometry_archetype(mesh, color), rr.Mesh3D)
    assert isinstance(geometry_archetype({"radius": 0.1}, color), rr.Ellipsoids3D)
    with pytest.raises(ConfigError):
        geometry_archetype({"colour": "red"}, color)


def test_saved_recording_holds_both_domains(tmp_path: Path) -> None:
    rrd = tmp_path / "op.rrd"
    sink = VizSink(VizConfig(mode="save", rrd_path=rrd), "s", wall_offset_ns=0)
    sink.object_geometry("operator", 2, {"half_extents": (0.15, 0.1, 0.005)}, 0)
    for k in range(50):
        t = k * 1_000_000
        sink.object_pose("operator", 2, "board", (0.35, 0.0, 0.04), (0, 0, 0, 1), t)
        sink.point("remote/tool", (0.3, 0.0, 0.05), t)
        sink.ink("operator", (0.001 * k, 0.0, 0.005), t, object_id=2)
        sink.scalar("operator/rtt_ms", 20.0, t)
    sink.event("remote", "slow-down", 50_000_000)
    sink.close()
    assert sink.error is None and sink.dropped == 0
    printed = subprocess.run(
        [str(RERUN), "rrd", "print", str(rrd)], capture_output=True, text=True, check=True
    ).stdout
    for entity in (
        "/operator/objects/2",
        "/operator/objects/2/geometry",
        "/operator/objects/2/ink/0",
        "/remote/tool",
        "/plots/network/operator/rtt_ms",
        "/events/remote",
    ):
        assert entity in printed, entity


def test_wire_geometry_classes_are_accepted_as_they_are() -> None:
    """shared.wire's Primitive (``*_m`` fields, ``plane``) and TriangleMesh (bytes)."""
    import numpy as np
    import rerun as rr

    from shared.wire.messages import Primitive, TriangleMesh

    color = (1, 2, 3, 255)
    box = geometry_archetype(Primitive.box(0.15, 0.10, 0.005), color)
    assert isinstance(box, rr.Boxes3D)
    assert np.allclose(box.half_sizes.as_arrow_array().to_pylist()[0], [0.15, 0.10, 0.005])
    assert isinstance(geometry_archetype(Primitive.sphere(0.05), color), rr.Ellipsoids3D)
    assert isinstance(geometry_archetype(Primitive.cylinder(0.05, 0.2), color), rr.Cylinders3D)
    assert isinstance(
        geometry_archetype(Primitive("capsule", None, 0.02, 0.1), color), rr.Capsules3D
    )
    assert isinstance(geometry_archetype(Primitive("plane"), color), rr.Boxes3D)
    verts = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]
    mesh = TriangleMesh.from_arrays(verts, [[0, 1, 2], [0, 1, 3]])
    arch = geometry_archetype(mesh, color)
    assert isinstance(arch, rr.Mesh3D)
    got = np.asarray(arch.vertex_positions.as_arrow_array().to_pylist())
    assert np.allclose(got, verts)
    tris = arch.triangle_indices.as_arrow_array().to_pylist()
    assert [list(t) for t in tris] == [[0, 1, 2], [0, 1, 3]]
