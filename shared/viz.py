"""The Rerun live view of both domains: a cheap hand-off for the 1 kHz cores, logging in another
process.

Both daemons log into **one** recording: application id ``teleop`` and a recording id derived
from the session name (:func:`recording_id`, a UUID5), so one viewer (or the ``.rrd`` files of
both daemons opened together) shows the operator domain and the remote domain side by side.

Entity layout (``<d>`` is the domain, ``operator`` or ``remote``)::

    <d>/objects/<id>            Transform3D: the object's pose (twin on the operator side,
                                observation on the remote side)
    <d>/objects/<id>/geometry   Boxes3D / Ellipsoids3D / Capsules3D / Cylinders3D / Mesh3D
    <d>/objects/<id>/ink/<k>    the ink trail, in the object's (board's) frame, in chunks
    <d>/ink/<k>                 ink in the world frame (no object given)
    <d>/robot/…                 the arm drawn from its URDF (Rerun's URDF support,
                                :meth:`VizSink.robot_model`: the links' visual meshes and
                                the fixed joints once, static); per frame only the moving
                                joints' transforms (``<d>/robot/joint_transforms``, named
                                transform frames ``<d>/<link>``) from the joint positions
    <path>                      free points and arrows, each in a colour of its own
                                (:data:`MARKER_COLORS`): ``operator/device``,
                                ``operator/proxy``, ``operator/force``, ``remote/tool``,
                                ``remote/force``
    plots/<name>                time series: ``plots/operator/rtt_ms``, …
    events/<d>                  text log: monitor interventions, session events

Processes. No Rerun call happens in the daemon's process, which never imports ``rerun``:
Rerun's Python-side archetype construction (attrs, batches, pyarrow) would otherwise hold the
GIL that the 1 kHz loop and Zenoh's receive callbacks need. The hot-path methods
(:meth:`VizSink.object_pose`, :meth:`VizSink.point`, …) only build a small tuple and store it in
a latest-value slot (a dict assignment, atomic under the GIL) or append it to a bounded deque.
A sender thread wakes at ``pose_rate_hz`` and does only the decimation: the slots that changed
since its last pass (scalars at most at ``scalar_rate_hz``) and the queued items go, pickled as
**one** batch of plain tuples, into a non-blocking pipe to a worker process
(``python -m shared.viz_worker``, see there) that owns the recording stream. While the worker
has not read the previous batch the pass is skipped (counted in ``stalls``): latest values are
simply superseded, queued items wait in the deque, and what no longer fits is counted in
``dropped``; the caller never blocks and nothing grows without bound. The constructor waits
until the worker has opened the recording (its failures are raised there); :meth:`VizSink.close`
hands over what is pending, and the worker flushes, disconnects and exits (it also does so
when the pipe closes because the daemon died), so a saved ``.rrd`` is complete. With
``mode = "none"`` every method returns at its first line and no thread, process or Rerun
import happens.

Time. Every item carries the caller's ``now_ns`` and is logged on the ``session`` timeline
(:data:`SESSION_TIMELINE`, the viewer's default): seconds since the session started. The shells
pass no clock arguments: the sink measures the offset between the wall clock and the monotonic
clock, takes its own start as the session's, and also logs every item on the ``wall_time``
timeline (:data:`WALL_TIMELINE`, a wall-clock timestamp ``now_ns + wall_offset_ns``), on which
the two daemons' items line up to NTP accuracy even though each counts its session seconds from
its own start. Simulated runs pass ``wall_offset_ns`` (their clocks are no wall clock: no
``wall_time``) and their session starts at ``now_ns + wall_offset_ns = 0`` unless
``session_start_ns`` says otherwise.
"""

from __future__ import annotations

import atexit
import contextlib
import fcntl
import json
import os
import pickle
import reprlib
import select
import struct
import subprocess
import sys
import threading
import time
import uuid
from collections import deque
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, model_validator

from shared.config import Frozen
from shared.errors import ConfigError, TeleopError
from shared.keys import check_session

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]  # (x, y, z, w) as PyBullet

APPLICATION_ID = "teleop"
DOMAINS: tuple[str, ...] = ("operator", "remote")
SESSION_TIMELINE = "session"  # duration: seconds since the session started
WALL_TIMELINE = "wall_time"  # timestamp: the wall clock (live daemons only)
_NAMESPACE = uuid.UUID("5b1d3c1e-7d52-4c54-9a43-1f6f0b0e7e11")

_COLORS: dict[str, tuple[int, int, int, int]] = {
    "operator": (80, 160, 255, 255),
    "remote": (255, 150, 60, 255),
}
_INK_COLORS: dict[str, tuple[int, int, int, int]] = {
    "operator": (20, 60, 220, 255),
    "remote": (200, 20, 20, 255),
}
# the free points and arrows by their last path component: colours neither domain's objects
# use, so the device point, the proxy and the force stand out on a board of the domain colour
MARKER_COLORS: dict[str, tuple[int, int, int, int]] = {
    "device": (30, 200, 60, 255),  # green: where the operator's hand is
    "proxy": (250, 210, 0, 255),  # yellow: the proxy held on the surface
    "tool": (30, 200, 60, 255),  # green: the robot's marker tip
    "force": (230, 30, 160, 255),  # magenta: the force arrow
}
MARKER_LABELS = frozenset({"device", "tool"})  # points drawn with their name
_ARROW_RADIUS_M = 0.002


_INK_SPACING_M = 0.0005  # ink points closer than this to the previous one are not logged


def _dist2(a: Vec3, b: Vec3) -> float:
    return (a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2


def object_color(domain: str, object_id: int) -> tuple[int, int, int, int]:
    """The domain's colour, alternately lightened by object id (board vs table)."""
    r, g, b, a = _COLORS.get(domain, (200, 200, 200, 255))
    mix = (0.0, 0.55, 0.3)[object_id % 3]
    return (
        int(r + (255 - r) * mix),
        int(g + (255 - g) * mix),
        int(b + (255 - b) * mix),
        a,
    )


def recording_id(session: str) -> str:
    """The recording id shared by both daemons of ``session`` (a UUID5 of the session)."""
    return str(uuid.uuid5(_NAMESPACE, f"teleop/{check_session(session)}"))


class VizConfig(Frozen):
    """Where the live view goes.

    ``none``: nothing (the default; costs one attribute test per call). ``spawn``: start a
    local native viewer. ``connect``: stream to a viewer at ``address`` (e.g.
    ``rerun+http://10.0.0.5:9876/proxy``). ``serve``: host a gRPC server on ``grpc_port`` and
    the web viewer on ``web_port`` (open ``http://<host>:<web_port>``). ``save``: write
    ``rrd_path``.
    """

    mode: Literal["none", "spawn", "connect", "serve", "save"] = "none"
    address: str | None = Field(default=None, description="viewer URL for mode = connect")
    rrd_path: Path | None = Field(default=None, description="output file for mode = save")
    pose_rate_hz: float = Field(default=30.0, gt=0, le=1000)
    scalar_rate_hz: float = Field(default=10.0, gt=0, le=1000)
    web_port: int = Field(default=9090, ge=0, le=65535)
    grpc_port: int = Field(default=9876, ge=0, le=65535)
    queue_len: int = Field(default=4096, ge=16, description="bounded queue of events/geometry")
    ink_chunk_points: int = Field(default=500, ge=2)

    @model_validator(mode="after")
    def _check_mode(self) -> VizConfig:
        if self.mode == "save" and self.rrd_path is None:
            raise ValueError("mode = 'save' needs rrd_path, got None")
        if self.mode == "connect" and not self.address:
            raise ValueError(f"mode = 'connect' needs address, got {self.address!r}")
        return self


# slot kinds
_POSE, _POINT, _ARROW, _ROBOT, _SCALAR = "pose", "point", "arrow", "robot", "scalar"
ROBOT_MODEL = "robot_model"  # queued: a URDF to draw the robot from

FRAME_HEADER = struct.Struct("<I")  # the byte length of each pickled message to the worker
_BATCH_MAX_QUEUED = 1024  # queued items per batch: bounds one pickling's hold on the GIL
_PIPE_BYTES = 1 << 20  # asked of the kernel for the pipe to the worker (default 64 KiB)
_START_TIMEOUT_S = 30.0  # the worker imports Rerun and opens the recording (a loaded machine)
_GEOMETRY_FIELDS = (
    "vertices",
    "vertex_positions",
    "triangles",
    "faces",
    "indices",
    "triangle_indices",
    "shape",
    "kind",
    "type",
    "half_extents",
    "half_extents_m",
    "size",
    "extents",
    "dims",
    "radius",
    "radius_m",
    "length",
    "height",
    "height_m",
)


class _Unrecognised(dict[str, Any]):
    """:func:`plain_geometry` of something that is no geometry: its repr is the original's
    (shortened), so the worker's ConfigError still quotes the bad value."""

    source = ""

    def __repr__(self) -> str:
        return self.source


def plain_geometry(geometry: Any) -> dict[str, Any]:
    """The fields of ``geometry`` that :func:`geometry_archetype` reads, as a dict of plain
    values (what crosses to the worker: no project classes, shape names as strings).
    ``geometry_archetype(plain_geometry(g), c)`` equals ``geometry_archetype(g, c)``."""
    fields: dict[str, Any] = {}
    for name in _GEOMETRY_FIELDS:
        if isinstance(geometry, dict):
            if name not in geometry:
                continue
            value = geometry[name]
        elif hasattr(geometry, name):
            value = getattr(geometry, name)
        else:
            continue
        if name in ("shape", "kind", "type"):
            value = str(value or "")
        elif isinstance(value, memoryview):
            value = value.tobytes()
        fields[name] = value
    if geometry_kind(fields) is None:
        bad = _Unrecognised(fields)
        bad.source = reprlib.repr(geometry)
        return bad
    return fields


class FrameWriter:
    """Length-prefixed frames (:data:`FRAME_HEADER`) into a non-blocking fd, never blocking.

    At most one frame is in flight: :meth:`put` is only allowed once :meth:`drain` says the
    previous one is fully written, so a reader that falls behind costs one frame of memory and
    the writer's caller decides what to hold back. A closed reader sets ``broken``.
    """

    def __init__(self, fd: int) -> None:
        self.fd = fd
        os.set_blocking(fd, False)
        self._pending = memoryview(b"")
        self.broken = False

    @property
    def pending_bytes(self) -> int:
        return len(self._pending)

    def drain(self) -> bool:
        """Write what the fd takes now; True if nothing is left pending (and not broken)."""
        while self._pending:
            try:
                written = os.write(self.fd, self._pending)
            except BlockingIOError:
                return False
            except BrokenPipeError:
                self.broken = True
                self._pending = memoryview(b"")
                return False
            self._pending = self._pending[written:]
        return not self.broken

    def put(self, payload: bytes) -> None:
        """Start writing one frame; the previous one must be drained (ValueError if not)."""
        if self._pending:
            raise ValueError(f"FrameWriter.put with {len(self._pending)} bytes still pending")
        if self.broken:
            return
        self._pending = memoryview(FRAME_HEADER.pack(len(payload)) + payload)
        self.drain()

    def flush(self, deadline_s: float) -> bool:
        """Wait (in ``select``) until the pending frame is written or ``deadline_s``
        (``time.monotonic()`` seconds) passes. True if it was written."""
        while not self.drain():
            remaining_s = deadline_s - time.monotonic()
            if self.broken or remaining_s <= 0:
                return False
            select.select([], [self.fd], [], remaining_s)
        return True

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


class _WorkerLink:
    """The daemon's end of one ``python -m shared.viz_worker``: the child process, a
    :class:`FrameWriter` on its stdin and the JSON report lines from its stdout."""

    def __init__(self, proc: subprocess.Popen[bytes], writer: FrameWriter, report_fd: int):
        self.proc = proc
        self.writer = writer
        self.report_fd = report_fd
        self.eof = False
        self._lines = bytearray()

    @classmethod
    def start(cls) -> _WorkerLink:
        data_r, data_w = os.pipe()
        report_r, report_w = os.pipe()
        with contextlib.suppress(OSError):  # only a bigger buffer; 64 KiB works too
            fcntl.fcntl(data_w, fcntl.F_SETPIPE_SZ, _PIPE_BYTES)
        env = dict(os.environ)
        root = str(Path(__file__).resolve().parent.parent)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
        try:
            proc = subprocess.Popen(
                [sys.executable, "-m", "shared.viz_worker"],
                stdin=data_r,
                stdout=report_w,
                env=env,
                start_new_session=True,  # a terminal's Ctrl-C is for the daemon; EOF ends it
            )
        except OSError:
            os.close(data_w)
            os.close(report_r)
            raise
        finally:
            os.close(data_r)
            os.close(report_w)
        os.set_blocking(report_r, False)
        return cls(proc, FrameWriter(data_w), report_r)

    def reports(self, timeout_s: float = 0.0) -> list[dict[str, Any]]:
        """The complete report lines available now, waiting up to ``timeout_s`` for one."""
        if self.eof:
            return []
        if timeout_s > 0:
            select.select([self.report_fd], [], [], timeout_s)
        while True:
            try:
                chunk = os.read(self.report_fd, 1 << 16)
            except BlockingIOError:
                break
            if not chunk:
                self.eof = True
                break
            self._lines += chunk
        *lines, rest = self._lines.split(b"\n")
        self._lines = bytearray(rest)
        return [json.loads(line) for line in lines if line.strip()]

    def send(self, message: tuple[Any, ...]) -> None:
        self.writer.put(pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL))

    def finish(self, deadline_s: float) -> list[dict[str, Any]]:
        """Close the pipe (the worker flushes and exits), collect its last reports and reap
        it; a worker still running at ``deadline_s`` is killed (and reported as such)."""
        self.writer.close()
        out: list[dict[str, Any]] = []
        while not self.eof:
            remaining_s = deadline_s - time.monotonic()
            if remaining_s <= 0:
                break
            out += self.reports(remaining_s)
        try:
            self.proc.wait(max(0.0, deadline_s - time.monotonic()))
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            out.append(
                {
                    "type": "TimeoutError",
                    "error": "the Rerun worker did not finish in "
                    "time and was killed: the recording may be incomplete",
                }
            )
        os.close(self.report_fd)
        return out


def _worker_error(report: dict[str, Any]) -> TeleopError:
    kind, text = report.get("type", "Error"), report.get("error", "")
    if kind == "ConfigError":
        return ConfigError(text)
    return TeleopError(f"the Rerun worker failed: {kind}: {text}")


class VizSink:
    """The hand-off from a core to Rerun. All hot-path methods are thread-safe and O(1)."""

    def __init__(
        self,
        config: VizConfig,
        session: str,
        *,
        wall_offset_ns: int | None = None,
        session_start_ns: int | None = None,
        recording_name: str | None = None,
    ) -> None:
        self.config = config
        self.session = check_session(session)
        self.enabled = config.mode != "none"
        self.logged = 0  # items logged by the worker (as it last reported)
        self.batches = 0  # batches handed to the worker
        self.stalls = 0  # passes held back: the worker had not yet read the previous batch
        self.error: BaseException | None = None
        self._dropped_full = 0  # hot path: items lost to a full queue
        self._dropped_lost = 0  # sender: queued items lost with a dead worker
        self._dropped_worker = 0  # worker: items it discarded after an error
        self._slots: dict[tuple[str, str], tuple[Any, ...]] = {}
        self._queue: deque[tuple[Any, ...]] = deque()
        self._sent: dict[tuple[str, str], tuple[Any, ...]] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._link: _WorkerLink | None = None
        self._closed = False
        if not self.enabled:
            return
        # the session timeline's zero and the wall-clock timeline (module doc, Time)
        self._wall_clock = wall_offset_ns is None
        if wall_offset_ns is None:
            wall_offset_ns = time.time_ns() - time.monotonic_ns()
            if session_start_ns is None:
                session_start_ns = time.monotonic_ns()
        self._wall_offset_ns = wall_offset_ns
        self._session_zero_ns = (
            session_start_ns + wall_offset_ns if session_start_ns is not None else 0
        )
        self._link = self._start_worker(recording_name)
        atexit.register(self.close)  # an unclosed sink still ends its .rrd cleanly
        self._thread = threading.Thread(target=self._run, name="viz-send", daemon=True)
        self._thread.start()

    def _start_worker(self, recording_name: str | None) -> _WorkerLink:
        """Start the worker and wait until it has opened the recording: a bad address, a
        busy port or an unwritable file is raised here, as a ConfigError."""
        config = self.config
        link = _WorkerLink.start()
        deadline_s = time.monotonic() + _START_TIMEOUT_S
        link.send(
            (
                "open",
                config.model_dump(mode="json"),
                self.session,
                recording_name,
                self._wall_offset_ns,
                self._session_zero_ns,
                self._wall_clock,
            )
        )
        link.writer.flush(deadline_s)
        while True:
            reports = link.reports(max(0.0, deadline_s - time.monotonic()))
            if any(r.get("ready") for r in reports):
                return link
            failure = next((r for r in reports if "error" in r), None)
            if failure is None and not link.eof and time.monotonic() < deadline_s:
                continue
            link.finish(time.monotonic() + 5.0)
            why = (
                f"{failure['type']}: {failure['error']}"
                if failure is not None
                else f"the worker exited ({link.proc.returncode}) or did not answer within "
                f"{_START_TIMEOUT_S:.0f} s"
            )
            raise ConfigError(f"viz.mode = {config.mode!r}: cannot open the Rerun recording: {why}")

    @property
    def dropped(self) -> int:
        """Items lost: to a full queue, with a dead worker, or discarded by a failed worker."""
        return self._dropped_full + self._dropped_lost + self._dropped_worker

    @property
    def worker_pid(self) -> int | None:
        """The Rerun worker process (None with ``mode = "none"``)."""
        return self._link.proc.pid if self._link is not None else None

    # -- hot path (called from the 1 kHz thread) -------------------------------------------

    def object_pose(
        self, domain: str, object_id: int, name: str, pos: Vec3, quat: Quat, now_ns: int
    ) -> None:
        """The pose of object ``object_id`` (world frame; quaternion x, y, z, w)."""
        if not self.enabled:
            return
        self._slots[(_POSE, f"{domain}/objects/{object_id}")] = (now_ns, name, pos, quat)

    def object_geometry(
        self,
        domain: str,
        object_id: int,
        geometry: Any,
        now_ns: int,
        rgba: tuple[int, int, int, int] | None = None,
    ) -> None:
        """The shape of an object, in its own frame: a ``shared.wire`` Primitive/TriangleMesh
        (or anything with the same fields, see :func:`geometry_archetype`). Never dropped
        unless the queue is full (counted in ``dropped``)."""
        if not self.enabled:
            return
        color = rgba or object_color(domain, object_id)
        self._put(("geometry", now_ns, f"{domain}/objects/{object_id}/geometry", color, geometry))

    def remove_object(self, domain: str, object_id: int, now_ns: int) -> None:
        if not self.enabled:
            return
        self._put(("clear", now_ns, f"{domain}/objects/{object_id}"))

    def point(self, path: str, pos: Vec3, now_ns: int, radius_m: float = 0.006) -> None:
        """A single point entity (device point, proxy, tool), latest value wins."""
        if not self.enabled:
            return
        self._slots[(_POINT, path)] = (now_ns, pos, radius_m)

    def arrow(self, path: str, origin: Vec3, vector: Vec3, now_ns: int) -> None:
        """An arrow from ``origin`` along ``vector`` (the caller scales forces to metres)."""
        if not self.enabled:
            return
        self._slots[(_ARROW, path)] = (now_ns, origin, vector)

    def robot_model(self, domain: str, urdf: str | Path) -> None:
        """Draw ``domain``'s robot from the URDF ``urdf`` (a path, or one relative to
        ``pybullet_data`` as :class:`remote_daemon.arm.ArmKinematics` takes it): the worker
        logs its visual meshes and fixed joints once, as static data. Call once, before
        :meth:`robot`; a file the worker cannot load is its error (``error``)."""
        if not self.enabled:
            return
        self._put((ROBOT_MODEL, 0, f"{domain}/robot", str(urdf)))

    def robot(self, domain: str, joint_positions: Sequence[float] | Any, now_ns: int) -> None:
        """The robot of :meth:`robot_model` at ``joint_positions`` (radians / metres, one per
        movable joint in the URDF's depth-first order, PyBullet's joint order; a list or a
        1-D numpy array). Latest value wins; the worker turns it into joint transforms."""
        if not self.enabled:
            return
        values = joint_positions.tolist() if hasattr(joint_positions, "tolist") else joint_positions
        self._slots[(_ROBOT, f"{domain}/robot")] = (now_ns, values)

    def ink(self, domain: str, pos: Vec3, now_ns: int, object_id: int | None = None) -> None:
        """One ink point, in the frame of ``object_id`` (the board) or the world."""
        if not self.enabled:
            return
        self._put(("ink", now_ns, domain, object_id, pos))

    def pen_up(self, domain: str, now_ns: int, object_id: int | None = None) -> None:
        """End the current ink stroke (the next point starts a new one)."""
        if not self.enabled:
            return
        self._put(("pen_up", now_ns, domain, object_id))

    def scalar(self, name: str, value: float, now_ns: int) -> None:
        """A time-series value, ``name`` like ``operator/rtt_ms``; decimated to
        ``scalar_rate_hz`` (the latest value in each period is kept)."""
        if not self.enabled:
            return
        self._slots[(_SCALAR, name)] = (now_ns, value)

    def event(self, domain: str, text: str, now_ns: int, level: str = "INFO") -> None:
        """A text event (monitor intervention, session start/stop); never decimated."""
        if not self.enabled:
            return
        self._put(("event", now_ns, f"events/{domain}", text, level))

    def _put(self, item: tuple[Any, ...]) -> None:
        if len(self._queue) >= self.config.queue_len:
            self._dropped_full += 1
            return
        self._queue.append(item)

    # -- lifetime --------------------------------------------------------------------------

    def close(self, timeout_s: float = 5.0) -> None:
        """Hand over what is pending, let the worker flush and disconnect, and reap it (killed
        if it is not done within ``timeout_s``). Idempotent."""
        if self._closed:
            return
        self._closed = True
        if self._link is None:
            return
        atexit.unregister(self.close)
        deadline_s = time.monotonic() + timeout_s
        link = self._link
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
        stuck = self._thread is not None and self._thread.is_alive()
        if stuck and self.error is None:
            self.error = TeleopError(f"the viz sender thread did not stop within {timeout_s} s")
        try:
            # the last values (scalars included) and the whole queue, batch by batch (not
            # while a stuck sender thread might still be writing)
            passes = 0 if stuck else len(self._queue) // _BATCH_MAX_QUEUED + 2
            for _ in range(passes):
                if not link.writer.flush(deadline_s):
                    break
                self._pass(scalars=True)
                if not self._queue:
                    break
            if not stuck and link.writer.flush(deadline_s):
                remaining_s = deadline_s - time.monotonic()
                link.send(("close", max(0.1, 0.8 * remaining_s)))
                link.writer.flush(deadline_s)
        finally:
            self._take_reports(link.finish(deadline_s))

    def __enter__(self) -> VizSink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the sender thread: decimation and one non-blocking batch per pass -----------------

    def _run(self) -> None:
        link = self._link
        if link is None:
            return
        period_s = 1.0 / self.config.pose_rate_hz
        scalar_period_ns = int(1e9 / self.config.scalar_rate_hz)
        last_scalar_ns = -(10**18)
        try:
            while not self._stop.wait(period_s):
                now_ns = time.monotonic_ns()
                scalars = now_ns - last_scalar_ns >= scalar_period_ns
                if self._pass(scalars) and scalars:
                    last_scalar_ns = now_ns
                self._take_reports(link.reports())
        except Exception as err:  # kept for the owner; logging must never kill the core
            self.error = err

    def _pass(self, scalars: bool) -> bool:
        """Send the slots that changed since the last batch (scalars only if ``scalars``) and
        up to :data:`_BATCH_MAX_QUEUED` queued items, as one message. False, sending nothing
        and leaving the queue as it is, while the worker has not read the previous batch."""
        link = self._link
        if link is None or not link.writer.drain():
            if link is not None and link.writer.broken:
                self._worker_gone()
            else:
                self.stalls += 1
            return False
        sent = self._sent
        slots = []
        for key, value in self._slots.copy().items():  # the copy is atomic under the GIL
            if sent.get(key) is value or (key[0] == _SCALAR and not scalars):
                continue
            sent[key] = value
            slots.append((key[0], key[1], value))
        queue = self._queue
        queued = [queue.popleft() for _ in range(min(len(queue), _BATCH_MAX_QUEUED))]
        for i, item in enumerate(queued):
            if item[0] == "geometry":
                queued[i] = (*item[:4], plain_geometry(item[4]))
        if not slots and not queued:
            return True
        link.send(("batch", slots, queued))
        self.batches += 1
        if link.writer.broken:
            self._dropped_lost += len(queued)
            self._worker_gone()
        return True

    def _worker_gone(self) -> None:
        if self.error is None:
            code = self._link.proc.poll() if self._link is not None else None
            self.error = TeleopError(f"the Rerun worker went away (exit status {code})")

    def _take_reports(self, reports: list[dict[str, Any]]) -> None:
        for report in reports:
            if "logged" in report:
                self.logged = int(report["logged"])
                self._dropped_worker = int(report.get("discarded", 0))
            if "error" in report and self.error is None:
                self.error = _worker_error(report)


PLOT_GROUPS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("network", ("rtt", "delay", "oneway", "loss", "late", "lost")),
    ("clock", ("clock", "offset", "jitter", "buffer")),
    ("loops", ("period", "loop", "rate")),
    ("errors", ("error", "mismatch", "twin")),
    ("force", ("force", "monitor", "intervention", "passivity")),
)


def scalar_path(name: str) -> str:
    """``operator/rtt_ms`` -> ``plots/network/operator/rtt_ms``: the plot panel (group) is
    chosen by the first keyword of :data:`PLOT_GROUPS` found in the metric's name."""
    metric = name.rsplit("/", 1)[-1].lower()
    for group, words in PLOT_GROUPS:
        if any(word in metric for word in words):
            return f"plots/{group}/{name}"
    return f"plots/other/{name}"


def _field(obj: Any, *names: str) -> Any:
    for name in names:
        if isinstance(obj, dict) and name in obj:
            return obj[name]
        if hasattr(obj, name):
            return getattr(obj, name)
    return None


def geometry_archetype(geometry: Any, color: tuple[int, int, int, int]) -> Any:
    """The Rerun archetype of a geometry, in the object's own frame.

    Accepted (attributes or dict keys): a mesh with ``vertices`` and ``triangles``/``faces``/
    ``indices`` (flat or (n, 3); or little-endian float32 / uint32 ``bytes`` as in
    ``shared.wire.TriangleMesh``); a box with ``half_extents``/``half_extents_m`` (or
    ``size``/``extents``, full lengths); a capsule or cylinder with ``radius``/``radius_m`` and
    ``length``/``height``/``height_m`` and ``shape``/``kind`` naming it; a sphere with
    ``radius``/``radius_m``; a ``plane`` shape (the object's z = 0 plane, drawn as a 1 m square).
    ``shared.wire`` Primitive and TriangleMesh are therefore accepted as they are. Anything else
    is a ConfigError.
    """
    import numpy as np
    import rerun as rr

    kind = geometry_kind(geometry)
    if kind is None:
        raise ConfigError(f"geometry = {geometry!r}: not a mesh, box, cylinder, capsule or sphere")
    if kind == "mesh":
        vertices = _field(geometry, "vertices", "vertex_positions")
        faces = _field(geometry, "triangles", "faces", "indices", "triangle_indices")
        if isinstance(vertices, (bytes, bytearray, memoryview)):
            verts = np.frombuffer(vertices, dtype="<f4").astype(np.float32).reshape(-1, 3)
        else:
            verts = np.asarray(vertices, dtype=np.float32).reshape(-1, 3)
        if faces is None:
            tris = None
        elif isinstance(faces, (bytes, bytearray, memoryview)):
            tris = np.frombuffer(faces, dtype="<u4").astype(np.uint32).reshape(-1, 3)
        else:
            tris = np.asarray(faces, dtype=np.uint32).reshape(-1, 3)
        return rr.Mesh3D(vertex_positions=verts, triangle_indices=tris, albedo_factor=color)
    if kind == "plane":
        return rr.Boxes3D(half_sizes=[(0.5, 0.5, 0.0)], colors=[color], fill_mode="solid")
    if kind == "box":
        half = _field(geometry, "half_extents", "half_extents_m")
        full = _field(geometry, "size", "extents", "dims")
        halves = half if half is not None else [0.5 * float(v) for v in full]
        return rr.Boxes3D(half_sizes=[halves], colors=[color], fill_mode="solid")
    radius = _field(geometry, "radius", "radius_m")
    length = _field(geometry, "length", "height", "height_m")
    if kind == "capsule":
        return rr.Capsules3D(
            lengths=[length], radii=[radius], translations=[(0, 0, -0.5 * float(length))]
        )
    if kind == "cylinder":
        return rr.Cylinders3D(lengths=[length], radii=[radius], colors=[color], fill_mode="solid")
    return rr.Ellipsoids3D(half_sizes=[(radius, radius, radius)], colors=[color])


def geometry_kind(geometry: Any) -> str | None:
    """Which archetype :func:`geometry_archetype` draws ``geometry`` as: ``mesh``, ``plane``,
    ``box``, ``capsule``, ``cylinder``, ``sphere``, or None (not a geometry). No Rerun."""
    if _field(geometry, "vertices", "vertex_positions") is not None:
        return "mesh"
    shape = str(_field(geometry, "shape", "kind", "type") or "").lower()
    shape = shape.rsplit(".", 1)[-1]
    if shape == "plane":
        return "plane"
    half = _field(geometry, "half_extents", "half_extents_m")
    full = _field(geometry, "size", "extents", "dims")
    if half is not None or (full is not None and shape in ("", "box")):
        return "box"
    radius = _field(geometry, "radius", "radius_m")
    length = _field(geometry, "length", "height", "height_m")
    if radius is not None and length is not None:
        return "capsule" if "capsule" in shape else "cylinder"
    if radius is not None:
        return "sphere"
    return None


def default_blueprint() -> Any:
    """Two 3D views side by side (operator | remote) over the time-series panels, on the
    session timeline."""
    import rerun.blueprint as rrb

    def spatial(domain: str) -> Any:
        return rrb.Spatial3DView(
            origin="/",
            contents=[f"+ /{domain}/**"],
            name=f"{domain} domain",
        )

    def plots(group: str) -> Any:
        return rrb.TimeSeriesView(origin=f"/plots/{group}", name=group)

    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(spatial("operator"), spatial("remote")),
            rrb.Horizontal(
                *[plots(group) for group, _ in PLOT_GROUPS],
                plots("other"),
                rrb.TextLogView(origin="/events", name="events"),
            ),
            row_shares=[3, 1],
        ),
        rrb.TimePanel(timeline=SESSION_TIMELINE, state="collapsed"),
        collapse_panels=True,
    )
