"""shared.viz: config validation, the session's recording id, the no-op sink, a saved .rrd, the
Rerun worker process (started, stopped, never Rerun in the caller, stalls and drops), and what
the worker draws: the robot from its URDF, the markers' colours, the session timeline."""

from __future__ import annotations

import json
import os
import pickle
import signal
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from shared.config import validate
from shared.errors import ConfigError
from shared.viz import (
    FrameWriter,
    VizConfig,
    VizSink,
    geometry_archetype,
    plain_geometry,
    recording_id,
    scalar_path,
)
from shared.viz_worker import FrameReader
from tests.child_python import run_python

RERUN = Path(sys.executable).parent / "rerun"
ROOT = Path(__file__).resolve().parent.parent


def _exited(pid: int) -> bool:
    """The process is gone (or a zombie nobody has reaped yet)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return True
    return stat.rsplit(")", 1)[1].split()[0] in ("Z", "X")


def _wait_until(condition: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: not within {timeout_s} s")
        time.sleep(0.01)


def _rrd_entities(rrd: Path) -> str:
    return subprocess.run(
        [str(RERUN), "rrd", "print", str(rrd)], capture_output=True, text=True, check=True
    ).stdout


def _run_script(code: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        cwd=ROOT,
    )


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
    assert sink._thread is None and sink._link is None and sink.worker_pid is None
    assert not sink._slots and not sink._queue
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
    pid = sink.worker_pid
    assert pid is not None and not _exited(pid)
    sink.close()
    assert _exited(pid) and sink._link is not None and sink._link.proc.returncode == 0
    assert sink.error is None and sink.dropped == 0 and sink.logged >= 6
    printed = _rrd_entities(rrd)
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
    assert isinstance(box, rr.Boxes3D) and box.half_sizes is not None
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
    assert arch.vertex_positions is not None and arch.triangle_indices is not None
    got = np.asarray(arch.vertex_positions.as_arrow_array().to_pylist())
    assert np.allclose(got, verts)
    tris = arch.triangle_indices.as_arrow_array().to_pylist()
    assert [list(t) for t in tris] == [[0, 1, 2], [0, 1, 3]]


def test_plain_geometry_crosses_the_pipe_and_gives_the_same_archetype() -> None:
    import numpy as np

    from shared.wire.messages import Primitive, TriangleMesh

    color = (1, 2, 3, 255)
    mesh = TriangleMesh.from_arrays([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    for geometry in (
        Primitive.box(0.15, 0.10, 0.005),
        Primitive.sphere(0.05),
        Primitive.cylinder(0.05, 0.2),
        Primitive("capsule", None, 0.02, 0.1),
        Primitive("plane"),
        mesh,
        {"vertices": memoryview(mesh.vertices), "triangles": [0, 1, 2]},
        {"size": (0.2, 0.2, 0.2)},
    ):
        plain = pickle.loads(pickle.dumps(plain_geometry(geometry)))
        assert all(type(v).__module__ in ("builtins", "numpy") for v in plain.values()), plain
        want, got = geometry_archetype(geometry, color), geometry_archetype(plain, color)
        assert type(got) is type(want)
        for name in ("half_sizes", "vertex_positions", "triangle_indices", "radii", "lengths"):
            a, b = getattr(want, name, None), getattr(got, name, None)
            if a is not None:
                assert b is not None, (geometry, name)
                la, lb = a.as_arrow_array().to_pylist(), b.as_arrow_array().to_pylist()
                assert np.allclose(la, lb), (geometry, name)


def test_frame_writer_never_blocks_and_frames_survive_partial_writes() -> None:
    import fcntl

    read_fd, write_fd = os.pipe()
    fcntl.fcntl(write_fd, fcntl.F_SETPIPE_SZ, 4096)
    writer = FrameWriter(write_fd)
    payloads = [bytes([k]) * (1500 + 700 * k) for k in range(8)]  # most exceed the pipe
    sent: list[bytes] = []
    got: list[bytes] = []
    reader_go = threading.Event()

    def read_all() -> None:
        reader_go.wait(10)
        reader = FrameReader(read_fd)
        while (message := reader.read()) is not None:
            got.append(message[0])

    thread = threading.Thread(target=read_all)
    thread.start()
    try:
        # nobody reads yet: put() returns at once, drain() reports the frame still in flight
        t0 = time.monotonic()
        writer.put(pickle.dumps((payloads[-1],)))
        sent.append(payloads[-1])
        assert not writer.drain() and 0 < writer.pending_bytes <= len(payloads[-1]) + 100
        with pytest.raises(ValueError, match="pending"):
            writer.put(b"x")
        assert time.monotonic() - t0 < 0.5
        reader_go.set()
        for payload in payloads:
            assert writer.flush(time.monotonic() + 10)
            writer.put(pickle.dumps((payload,)))
            sent.append(payload)
        assert writer.flush(time.monotonic() + 10)
    finally:
        reader_go.set()
        writer.close()
        thread.join(10)
        os.close(read_fd)
    assert got == sent


def test_frame_writer_notices_a_closed_reader() -> None:
    read_fd, write_fd = os.pipe()
    writer = FrameWriter(write_fd)
    os.close(read_fd)
    writer.put(b"hello")
    assert writer.broken and not writer.drain() and not writer.flush(time.monotonic() + 1)
    writer.close()


def test_the_caller_never_imports_rerun_and_mode_none_starts_nothing(tmp_path: Path) -> None:
    """In a fresh interpreter (this one has Rerun loaded by other tests): a saving sink runs
    its worker, the caller's process never imports ``rerun``; ``none`` starts nothing."""
    rrd = tmp_path / "fresh.rrd"
    out = _run_script(
        f"""
        import json, sys, threading
        from pathlib import Path
        from shared.viz import VizConfig, VizSink

        none = VizSink(VizConfig(), "s")
        none.point("operator/device", (0.0, 0.0, 0.0), 0)
        none.close()
        idle = {{"threads": threading.active_count(), "rerun": "rerun" in sys.modules}}
        sink = VizSink(VizConfig(mode="save", rrd_path=Path({str(rrd)!r})), "s",
                       wall_offset_ns=0)
        pid = sink.worker_pid
        cmdline = Path(f"/proc/{{pid}}/cmdline").read_bytes().split(b"\\0")
        sink.robot_model("remote", "xarm/xarm6_robot.urdf")
        for k in range(200):
            sink.object_pose("remote", 1, "table", (0.0, 0.0, 0.01 * k), (0, 0, 0, 1), k)
            sink.robot("remote", [0.001 * k, 0.0, -0.5, 0.0, 0.5, 0.0], k)
            sink.ink("remote", (0.001 * k, 0.0, 0.0), k)
        sink.close()
        print(json.dumps({{**idle, "pid": pid, "cmdline": [c.decode() for c in cmdline],
                          "rerun_after": "rerun" in sys.modules, "error": repr(sink.error),
                          "logged": sink.logged}}))
        """
    )
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout.strip().splitlines()[-1])
    assert report["threads"] == 1 and not report["rerun"]  # mode none: nothing at all
    assert "shared.viz_worker" in report["cmdline"]
    assert not report["rerun_after"] and report["error"] == "None" and report["logged"] > 0
    assert _exited(report["pid"])
    printed = _rrd_entities(rrd)
    for entity in ("/remote/objects/1", "/remote/robot/joint_transforms", "/remote/ink/0"):
        assert entity in printed, entity


def test_the_worker_finishes_the_file_when_the_daemon_dies(tmp_path: Path) -> None:
    rrd = tmp_path / "killed.rrd"
    out = _run_script(
        f"""
        import os, signal, time
        from pathlib import Path
        from shared.viz import VizConfig, VizSink

        sink = VizSink(VizConfig(mode="save", rrd_path=Path({str(rrd)!r}), pose_rate_hz=100),
                       "s", wall_offset_ns=0)
        print(sink.worker_pid, flush=True)
        sink.event("operator", "about to die", 0)
        for k in range(100):
            sink.point("operator/device", (0.0, 0.0, 0.001 * k), k)
        deadline = time.monotonic() + 20
        while sink.batches == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        os.kill(os.getpid(), signal.SIGKILL)  # no close(), no atexit: the pipe just closes
        """
    )
    assert out.returncode == -signal.SIGKILL, out.stderr
    pid = int(out.stdout.split()[0])
    _wait_until(lambda: _exited(pid), 20, "worker exit after the daemon died")
    printed = _rrd_entities(rrd)
    assert "/events/operator" in printed and "/operator/device" in printed


def test_a_stalled_worker_costs_the_caller_nothing_and_drops_are_counted(tmp_path: Path) -> None:
    """The worker is frozen (SIGSTOP): the pipe fills, passes are held back (``stalls``),
    queued items beyond ``queue_len`` are counted in ``dropped``, the caller never waits.
    Thawed, the worker still writes a readable file with what got through."""
    rrd = tmp_path / "stalled.rrd"
    cfg = VizConfig(mode="save", rrd_path=rrd, pose_rate_hz=200, queue_len=16)
    sink = VizSink(cfg, "s", wall_offset_ns=0)
    pid = sink.worker_pid
    assert pid is not None
    os.kill(pid, signal.SIGSTOP)
    try:
        text = "x" * 65536  # 16 of these fill a pass's batch: about 1 MiB, the pipe's size
        worst_s = 0.0
        k = 0
        deadline = time.monotonic() + 30
        while sink.stalls < 5 or sink.dropped < 100:
            assert time.monotonic() < deadline, (sink.stalls, sink.dropped, sink.batches)
            t0 = time.perf_counter()
            sink.event("remote", text, k)
            sink.point("remote/tool", (0.0, 0.0, 0.0), k)
            worst_s = max(worst_s, time.perf_counter() - t0)
            k += 1
            if k % 16 == 0:
                time.sleep(0.001)
        assert len(sink._queue) <= cfg.queue_len
        assert worst_s < 0.05, f"a hot-path call took {worst_s * 1e3:.1f} ms"
    finally:
        os.kill(pid, signal.SIGCONT)
    sink.event("remote", "thawed", k)
    sink.close(timeout_s=30)
    assert _exited(pid) and sink.error is None
    assert sink.dropped >= 100
    printed = _rrd_entities(rrd)
    assert "/events/remote" in printed and "/remote/tool" in printed


def test_a_recording_that_cannot_be_opened_is_raised_and_leaves_no_process(
    tmp_path: Path,
) -> None:
    blocker = tmp_path / "not-a-directory"
    blocker.write_text("")
    before = set(os.listdir("/proc"))
    with pytest.raises(ConfigError, match="cannot open the Rerun recording"):
        VizSink(VizConfig(mode="save", rrd_path=blocker / "x.rrd"), "s")
    for pid in set(os.listdir("/proc")) - before:
        if pid.isdigit():
            cmdline = Path(f"/proc/{pid}/cmdline")
            assert not cmdline.exists() or b"shared.viz_worker" not in cmdline.read_bytes()


def test_a_worker_error_reaches_the_owner(tmp_path: Path) -> None:
    """A geometry Rerun cannot draw stops the worker's logging (as the old logging thread
    did): the owner gets the ConfigError, and what came after is counted as dropped."""
    sink = VizSink(VizConfig(mode="save", rrd_path=tmp_path / "e.rrd"), "s", wall_offset_ns=0)
    sink.object_geometry("operator", 1, {"colour": "red"}, 0)
    _wait_until(lambda: sink.error is not None, 20, "the worker's error report")
    sink.event("operator", "after the error", 1)
    sink.close()
    assert isinstance(sink.error, ConfigError) and "colour" in str(sink.error)
    assert sink.dropped >= 1


# -- the robot from its URDF, the markers, the session timeline --------------------------


class _FakeStream:
    """Records what a RecordingWriter logs (unit-layer fake of a rerun.RecordingStream)."""

    def __init__(self) -> None:
        self.time: dict[str, float] = {}
        self.logged: list[tuple[str, object, dict[str, float]]] = []

    def set_time(self, timeline: str, **value: float) -> None:
        self.time[timeline] = next(iter(value.values()))

    def log(self, path: str, archetype: object, static: bool = False) -> None:
        self.logged.append((path, archetype, {} if static else dict(self.time)))

    def send_chunks(self, chunks: object) -> None:
        self.logged.append(("<chunks>", chunks, {}))


def _arrow_values(archetype: object, field: str) -> list[object]:
    return getattr(archetype, field).as_arrow_array().to_pylist()  # type: ignore[no-any-return]


@pytest.mark.parametrize(
    "urdf",
    [
        "xarm/xarm6_robot.urdf",
        "xarm/xarm6_with_gripper.urdf",  # a branching hand
        "kuka_iiwa/model.urdf",
        "r2d2.urdf",  # several branches and continuous joints
    ],
)
def test_joint_vector_maps_onto_the_urdfs_joints_in_pybullets_order(urdf: str) -> None:
    """The robot's q (PyBullet's movable joints, as remote_daemon.arm numbers them) feeds the
    URDF's joints one by one: the worker's order is PyBullet's."""
    import json

    import rerun.urdf as rru

    from shared.viz_worker import movable_joints, urdf_file

    # PyBullet's own order, in a fresh interpreter: the full suite leaves other tests'
    # PyBullet state (and fakes) in this one, where this read no movable joint at all
    code = (
        "import json, pybullet as p, pybullet_data\n"
        "cid = p.connect(p.DIRECT)\n"
        "p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=cid)\n"
        f"body = p.loadURDF({urdf!r}, useFixedBase=True, physicsClientId=cid)\n"
        "infos = [p.getJointInfo(body, j, physicsClientId=cid) "
        "for j in range(p.getNumJoints(body, physicsClientId=cid))]\n"
        "print(json.dumps([i[1].decode() for i in infos "
        "if i[2] in (p.JOINT_REVOLUTE, p.JOINT_PRISMATIC)]))\n"
    )
    out = run_python(code)
    pybullet_order = json.loads(out.stdout.strip().splitlines()[-1])
    assert pybullet_order
    tree = rru.UrdfTree.from_file_path(urdf_file(urdf))
    assert [j.name for j in movable_joints(tree)] == pybullet_order


def test_urdf_file_is_found_as_pybullet_finds_it(tmp_path: Path) -> None:
    from shared.viz_worker import urdf_file

    assert urdf_file("xarm/xarm6_robot.urdf").name == "xarm6_robot.urdf"
    own = tmp_path / "arm.urdf"
    own.write_text("<robot name='a'><link name='l'/></robot>")
    assert urdf_file(str(own)) == own.resolve()
    with pytest.raises(ConfigError, match=r"no-such\.urdf"):
        urdf_file("no-such.urdf")


def test_the_robot_is_its_urdf_once_then_joint_transforms_per_frame() -> None:
    import rerun as rr

    from shared.viz_worker import RecordingWriter

    rec = _FakeStream()
    writer = RecordingWriter(rec, VizConfig(), wall_offset_ns=0)
    q = [0.1, -0.4, -0.6, 0.0, 0.9, 0.2]
    # the model and the first joint positions in one batch: the model goes first
    writer.apply(
        [("robot", "remote/robot", (5_000_000, q))],
        [("robot_model", 0, "remote/robot", "xarm/xarm6_robot.urdf")],
    )
    writer.apply([("robot", "remote/robot", (6_000_000, list(q)))], [])  # held still: nothing
    writer.apply([("robot", "remote/robot", (7_000_000, [0.2, *q[1:]]))], [])
    model = [obj for path, obj, _ in rec.logged if path == "<chunks>"]
    assert len(model) == 1  # the URDF's meshes and fixed joints, once
    (root,) = [(obj, t) for path, obj, t in rec.logged if path == "remote/robot/root"]
    assert root[1] == {}  # static
    joints = [(obj, t) for path, obj, t in rec.logged if path == "remote/robot/joint_transforms"]
    assert len(joints) == 12  # six joints, two frames (the frame that held still logs nothing)
    assert all(isinstance(obj, rr.Transform3D) for obj, _ in joints)
    children = [_arrow_values(obj, "child_frame")[0] for obj, _ in joints[:6]]
    assert children == [f"remote/link{k}" for k in range(1, 7)]
    assert [t["session"] for _, t in joints] == [0.005] * 6 + [0.007] * 6


def test_an_unknown_or_broken_urdf_is_the_workers_config_error(tmp_path: Path) -> None:
    from shared.viz_worker import RecordingWriter

    writer = RecordingWriter(_FakeStream(), VizConfig(), wall_offset_ns=0)
    with pytest.raises(ConfigError, match=r"missing\.urdf"):
        writer.apply([], [("robot_model", 0, "remote/robot", "missing.urdf")])
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='a'>")
    with pytest.raises(ConfigError, match="cannot load it"):
        writer.apply([], [("robot_model", 0, "remote/robot", str(bad))])


def test_markers_have_colours_of_their_own_and_the_device_its_name() -> None:
    from shared.viz import MARKER_COLORS
    from shared.viz_worker import RecordingWriter

    rec = _FakeStream()
    writer = RecordingWriter(rec, VizConfig(), wall_offset_ns=0)
    writer.apply(
        [
            ("point", "operator/device", (1, (0.4, 0.0, 0.15), 0.006)),
            ("point", "operator/proxy", (1, (0.4, 0.0, 0.155), 0.004)),
            ("arrow", "operator/force", (1, (0.4, 0.0, 0.155), (0.0, 0.0, 0.04))),
            ("point", "remote/tool", (1, (0.4, 0.0, 0.155), 0.006)),
        ],
        [],
    )
    logged = {path: obj for path, obj, _ in rec.logged}

    def rgba(path: str) -> tuple[int, ...]:
        (packed,) = _arrow_values(logged[path], "colors")
        return tuple(int(packed) >> s & 0xFF for s in (24, 16, 8, 0))

    for path, name in [
        ("operator/device", "device"),
        ("operator/proxy", "proxy"),
        ("operator/force", "force"),
        ("remote/tool", "tool"),
    ]:
        assert rgba(path) == MARKER_COLORS[name], path
    assert _arrow_values(logged["operator/device"], "labels") == ["device"]
    assert len({rgba("operator/device"), rgba("operator/proxy"), rgba("operator/force")}) == 3


def test_session_timeline_counts_from_the_session_start_and_wall_time_only_live() -> None:
    from shared.viz_worker import RecordingWriter

    # simulated: the remote's clock runs 7 s ahead; mapped onto the session's zero
    sim = _FakeStream()
    RecordingWriter(sim, VizConfig(), wall_offset_ns=-7_000_000_000).apply(
        [("scalar", "remote/force_n", (7_250_000_000, 1.0))], []
    )
    assert sim.logged[0][2] == {"session": 0.25}
    # live: the monotonic clock mapped onto the wall clock, the session from the sink's start
    live = _FakeStream()
    offset, zero = 1_700_000_000_000_000_000, 1_700_000_000_000_000_000 + 100_000_000_000
    RecordingWriter(live, VizConfig(), offset, session_zero_ns=zero, wall_clock=True).apply(
        [("scalar", "operator/rtt_ms", (101_500_000_000, 20.0))], []
    )
    assert live.logged[0][2] == {
        "session": pytest.approx(1.5),
        "wall_time": pytest.approx((offset + 101_500_000_000) * 1e-9),
    }


def test_a_live_sink_starts_its_session_at_its_own_start(tmp_path: Path) -> None:
    before_ns = time.monotonic_ns()
    sink = VizSink(VizConfig(mode="save", rrd_path=tmp_path / "live.rrd"), "s")
    try:
        assert sink._wall_clock
        zero_mono_ns = sink._session_zero_ns - sink._wall_offset_ns
        assert before_ns <= zero_mono_ns <= time.monotonic_ns()
    finally:
        sink.close()
    sim = VizSink(VizConfig(mode="save", rrd_path=tmp_path / "sim.rrd"), "s", wall_offset_ns=0)
    sim.close()
    assert not sim._wall_clock and sim._session_zero_ns == 0


def test_a_saved_session_has_the_urdf_robot_and_the_session_timeline_everywhere(
    tmp_path: Path,
) -> None:
    """A real sink and worker: the recording holds the xArm's visual meshes (no collision
    meshes), its joint transforms, and every temporal entity on the session timeline."""
    import warnings

    from rerun.chunk import RrdReader
    from rerun.error_utils import RerunWarning

    rrd = tmp_path / "robot.rrd"
    sink = VizSink(VizConfig(mode="save", rrd_path=rrd), "s", wall_offset_ns=0)
    sink.robot_model("remote", "xarm/xarm6_robot.urdf")
    for k in range(30):
        t = k * 20_000_000
        sink.robot("remote", np.array([0.01 * k, 0.2, -0.8, 0.0, 0.6, 0.0]), t)
        sink.point("remote/tool", (0.4, 0.0, 0.155), t)
        sink.scalar("remote/force_n", 1.0, t)
        time.sleep(0.01)
    sink.close()
    assert sink.error is None and sink.dropped == 0
    with warnings.catch_warnings():
        warnings.simplefilter("error", RerunWarning)  # a complete file
        reader = RrdReader(rrd)
    entities = set()
    for chunk in reader.stream():
        path = str(chunk.entity_path)
        entities.add(path)
        if not chunk.is_static and not path.startswith("/__"):
            assert "session" in chunk.timeline_names and "wall_time" not in chunk.timeline_names
    visual = {e for e in entities if "/visual_geometries/" in e}
    assert len(visual) == 7, visual  # the base and six links
    assert not any("collision_geometries" in e for e in entities)
    assert "/remote/robot/joint_transforms" in entities
