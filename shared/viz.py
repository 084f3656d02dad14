"""The Rerun live view of both domains: a cheap hand-off for the 1 kHz cores, logging off-thread.

Both daemons log into **one** recording: application id ``teleop`` and a recording id derived
from the session name (:func:`recording_id`, a UUID5), so one viewer (or the ``.rrd`` files of
both daemons opened together) shows the operator domain and the remote domain side by side.

Entity layout (``<d>`` is the domain, ``operator`` or ``remote``)::

    <d>/objects/<id>            Transform3D: the object's pose (twin on the operator side,
                                observation on the remote side)
    <d>/objects/<id>/geometry   Boxes3D / Ellipsoids3D / Capsules3D / Cylinders3D / Mesh3D
    <d>/objects/<id>/ink/<k>    the ink trail, in the object's (board's) frame, in chunks
    <d>/ink/<k>                 ink in the world frame (no object given)
    <d>/robot                   the arm as a line strip through its link origins
    <path>                      free points and arrows: ``operator/device``,
                                ``operator/proxy``, ``operator/force``, ``remote/tool``, …
    plots/<name>                time series: ``plots/operator/rtt_ms``, …
    events/<d>                  text log: monitor interventions, session events

Threading. The hot-path methods (:meth:`VizSink.object_pose`, :meth:`VizSink.point`, …) only
build a small tuple and store it in a latest-value slot (a dict assignment, atomic under the
GIL) or append it to a bounded deque; they never call Rerun. The thread releases the GIL after
every logged item (``time.sleep(0)``), so the 1 kHz thread never waits for a whole pass (by
default CPython lets a busy thread keep the GIL for 5 ms). A background thread wakes at
``pose_rate_hz``, logs the slots that changed since its last pass (scalars at most at
``scalar_rate_hz``) and the queued events. With ``mode = "none"`` every method returns at its
first line and no thread, recording or Rerun import happens.

Time. Every item carries the caller's ``now_ns``; it is logged on the ``time`` timeline as a
timestamp ``now_ns + wall_offset_ns``. The shells pass nothing and get the offset between the
wall clock and the monotonic clock (so two machines' logs line up to NTP accuracy); simulated
runs pass ``wall_offset_ns=0``.
"""

from __future__ import annotations

import threading
import time
import uuid
from collections import deque
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, model_validator

from shared.config import Frozen
from shared.errors import ConfigError
from shared.keys import check_session

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]  # (x, y, z, w) as PyBullet

APPLICATION_ID = "teleop"
DOMAINS: tuple[str, ...] = ("operator", "remote")
TIMELINE = "time"
_NAMESPACE = uuid.UUID("5b1d3c1e-7d52-4c54-9a43-1f6f0b0e7e11")

_COLORS: dict[str, tuple[int, int, int, int]] = {
    "operator": (80, 160, 255, 255),
    "remote": (255, 150, 60, 255),
}
_INK_COLORS: dict[str, tuple[int, int, int, int]] = {
    "operator": (20, 60, 220, 255),
    "remote": (200, 20, 20, 255),
}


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


class VizSink:
    """The hand-off from a core to Rerun. All hot-path methods are thread-safe and O(1)."""

    def __init__(
        self,
        config: VizConfig,
        session: str,
        *,
        wall_offset_ns: int | None = None,
        recording_name: str | None = None,
    ) -> None:
        self.config = config
        self.session = check_session(session)
        self.enabled = config.mode != "none"
        self.dropped = 0  # events lost to a full queue
        self.logged = 0  # items logged by the background thread
        self._slots: dict[tuple[str, str], tuple[Any, ...]] = {}
        self._queue: deque[tuple[Any, ...]] = deque()
        self._ink: dict[tuple[str, int | None], list[Vec3]] = {}
        self._chunk_index: dict[tuple[str, int | None], int] = {}
        self._names: dict[str, str] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._closed = False
        self.error: BaseException | None = None
        if not self.enabled:
            return
        if wall_offset_ns is None:
            wall_offset_ns = time.time_ns() - time.monotonic_ns()
        self._wall_offset_ns = wall_offset_ns
        self._rec = _open_recording(config, self.session, recording_name)
        self._thread = threading.Thread(target=self._run, name="viz-sink", daemon=True)
        self._thread.start()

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

    def robot(self, domain: str, link_positions: Sequence[Vec3], now_ns: int) -> None:
        """The arm drawn as a line strip through its link origins (base first, tool last)."""
        if not self.enabled:
            return
        self._slots[(_ROBOT, f"{domain}/robot")] = (now_ns, tuple(link_positions))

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
            self.dropped += 1
            return
        self._queue.append(item)

    # -- lifetime --------------------------------------------------------------------------

    def close(self, timeout_s: float = 5.0) -> None:
        """Log what is pending, flush and disconnect. Idempotent."""
        if self._closed:
            return
        self._closed = True
        if not self.enabled:
            return
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
        self._rec.flush(timeout_sec=timeout_s)
        self._rec.disconnect()

    def __enter__(self) -> VizSink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- background thread -----------------------------------------------------------------

    def _run(self) -> None:
        period_s = 1.0 / self.config.pose_rate_hz
        scalar_period_ns = int(1e9 / self.config.scalar_rate_hz)
        last_logged: dict[tuple[str, str], tuple[Any, ...]] = {}
        last_scalar_ns = -(10**18)
        try:
            while True:
                stopping = self._stop.wait(period_s)
                wall_ns = time.monotonic_ns()
                do_scalars = stopping or wall_ns - last_scalar_ns >= scalar_period_ns
                if do_scalars:
                    last_scalar_ns = wall_ns
                self._pass(last_logged, do_scalars)
                if stopping:
                    return
        except Exception as err:  # kept for the owner; logging must never kill the core
            self.error = err

    def _pass(self, last_logged: dict[tuple[str, str], tuple[Any, ...]], scalars: bool) -> None:
        snapshot = self._slots.copy()  # atomic under the GIL
        for key, value in snapshot.items():
            if last_logged.get(key) is value:
                continue
            if key[0] == _SCALAR and not scalars:
                continue
            last_logged[key] = value
            self._log_slot(key[0], key[1], value)
            time.sleep(0)  # hand the GIL back between items: the 1 kHz thread waits for it
        dirty_ink: set[tuple[str, int | None]] = set()
        latest_ink_ns: dict[tuple[str, int | None], int] = {}
        while True:
            try:
                item = self._queue.popleft()
            except IndexError:
                break
            kind = item[0]
            if kind == "ink":
                _, now_ns, domain, object_id, pos = item
                ink_key = (domain, object_id)
                trail = self._ink.setdefault(ink_key, [])
                if trail and _dist2(trail[-1], pos) < _INK_SPACING_M**2:
                    continue
                trail.append(pos)
                dirty_ink.add(ink_key)
                latest_ink_ns[ink_key] = now_ns
                if len(self._ink[ink_key]) >= self.config.ink_chunk_points:
                    self._log_ink(ink_key, now_ns)
                    self._next_chunk(ink_key, keep_last=True)
                    dirty_ink.discard(ink_key)
            elif kind == "pen_up":
                _, now_ns, domain, object_id = item
                ink_key = (domain, object_id)
                if self._ink.get(ink_key):
                    self._log_ink(ink_key, now_ns)
                    self._next_chunk(ink_key, keep_last=False)
                dirty_ink.discard(ink_key)
            else:
                self._log_queued(item)
                time.sleep(0)
        for ink_key in dirty_ink:
            self._log_ink(ink_key, latest_ink_ns[ink_key])
            time.sleep(0)

    def _time(self, now_ns: int) -> None:
        self._rec.set_time(TIMELINE, timestamp=(now_ns + self._wall_offset_ns) * 1e-9)

    def _log_slot(self, kind: str, path: str, value: tuple[Any, ...]) -> None:
        import rerun as rr

        rec = self._rec
        self._time(value[0])
        domain = path.split("/", 1)[0]
        color = _COLORS.get(domain, (200, 200, 200, 255))
        if kind == _POSE:
            _, name, pos, quat = value
            rec.log(path, rr.Transform3D(translation=pos, quaternion=rr.Quaternion(xyzw=quat)))
            if self._names.get(path) != name:
                self._names[path] = name
                rec.log(f"{path}/label", rr.Points3D([(0, 0, 0)], radii=0.001, labels=[name]))
        elif kind == _POINT:
            _, pos, radius = value
            rec.log(path, rr.Points3D([pos], radii=radius, colors=[color]))
        elif kind == _ARROW:
            _, origin, vector = value
            rec.log(path, rr.Arrows3D(origins=[origin], vectors=[vector], colors=[color]))
        elif kind == _ROBOT:
            _, links = value
            rec.log(path, rr.LineStrips3D([links], radii=0.012, colors=[color]))
            rec.log(f"{path}/joints", rr.Points3D(links, radii=0.02, colors=[(60, 60, 60, 255)]))
        elif kind == _SCALAR:
            rec.log(scalar_path(path), rr.Scalars(float(value[1])))
        self.logged += 1

    def _log_queued(self, item: tuple[Any, ...]) -> None:
        import rerun as rr

        kind, now_ns, path = item[0], item[1], item[2]
        self._time(now_ns)
        if kind == "geometry":
            color, geometry = item[3], item[4]
            archetype = geometry_archetype(geometry, color)
            self._rec.log(path, archetype)
        elif kind == "clear":
            self._rec.log(path, rr.Clear(recursive=True))
        elif kind == "event":
            self._rec.log(path, rr.TextLog(item[3], level=item[4]))
        self.logged += 1

    def _ink_path(self, key: tuple[str, int | None]) -> str:
        domain, object_id = key
        index = self._chunk_index.get(key, 0)
        base = f"{domain}/objects/{object_id}/ink" if object_id is not None else f"{domain}/ink"
        return f"{base}/{index}"

    def _next_chunk(self, key: tuple[str, int | None], keep_last: bool) -> None:
        self._chunk_index[key] = self._chunk_index.get(key, 0) + 1
        points = self._ink.get(key, [])
        self._ink[key] = points[-1:] if keep_last and points else []

    def _log_ink(self, key: tuple[str, int | None], now_ns: int) -> None:
        import rerun as rr

        points = self._ink.get(key, [])
        if not points:
            return
        self._time(now_ns)
        color = _INK_COLORS.get(key[0], (0, 0, 0, 255))
        if len(points) == 1:
            self._rec.log(self._ink_path(key), rr.Points3D(points, radii=0.0025, colors=[color]))
        else:
            self._rec.log(
                self._ink_path(key), rr.LineStrips3D([points], radii=0.0025, colors=[color])
            )
        self.logged += 1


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

    vertices = _field(geometry, "vertices", "vertex_positions")
    if vertices is not None:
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
    shape = str(_field(geometry, "shape", "kind", "type") or "").lower()
    shape = shape.rsplit(".", 1)[-1]
    if shape == "plane":
        return rr.Boxes3D(half_sizes=[(0.5, 0.5, 0.0)], colors=[color], fill_mode="solid")
    half = _field(geometry, "half_extents", "half_extents_m")
    full = _field(geometry, "size", "extents", "dims")
    if half is not None or (full is not None and shape in ("", "box")):
        halves = half if half is not None else [0.5 * float(v) for v in full]
        return rr.Boxes3D(half_sizes=[halves], colors=[color], fill_mode="solid")
    radius = _field(geometry, "radius", "radius_m")
    length = _field(geometry, "length", "height", "height_m")
    if radius is not None and length is not None:
        if "capsule" in shape:
            return rr.Capsules3D(
                lengths=[length], radii=[radius], translations=[(0, 0, -0.5 * float(length))]
            )
        return rr.Cylinders3D(lengths=[length], radii=[radius], colors=[color], fill_mode="solid")
    if radius is not None:
        return rr.Ellipsoids3D(half_sizes=[(radius, radius, radius)], colors=[color])
    raise ConfigError(f"geometry = {geometry!r}: not a mesh, box, cylinder, capsule or sphere")


def default_blueprint() -> Any:
    """Two 3D views side by side (operator | remote) over the time-series panels."""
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
        collapse_panels=True,
    )


def _open_recording(config: VizConfig, session: str, name: str | None) -> Any:
    import rerun as rr

    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id(session))
    blueprint = default_blueprint()
    if config.mode == "spawn":
        rec.spawn(default_blueprint=blueprint)
    elif config.mode == "connect":
        rec.connect_grpc(config.address, default_blueprint=blueprint)
    elif config.mode == "serve":
        url = rec.serve_grpc(grpc_port=config.grpc_port, default_blueprint=blueprint)
        rr.serve_web_viewer(web_port=config.web_port, open_browser=False, connect_to=url)
    elif config.mode == "save":
        if config.rrd_path is None:
            raise ConfigError("viz.rrd_path = None: mode = 'save' needs a file")
        config.rrd_path.parent.mkdir(parents=True, exist_ok=True)
        rec.save(config.rrd_path, default_blueprint=blueprint)
    rec.send_recording_name(name or f"teleop {session}")
    return rec
