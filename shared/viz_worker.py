"""The Rerun side of :mod:`shared.viz`: ``python -m shared.viz_worker``, a process of its own.

:class:`shared.viz.VizSink` starts this process and is the only thing that talks to it. Every
Rerun call of the project happens here, so Rerun's Python-side archetype construction (attrs,
batches, pyarrow) never holds the GIL of a daemon's 1 kHz loop or of its Zenoh callbacks.

Protocol. stdin carries length-prefixed pickled tuples (:data:`shared.viz.FRAME_HEADER`):

- ``("open", config, session, recording_name, wall_offset_ns, session_zero_ns, wall_clock)``
  first (``config`` is ``VizConfig.model_dump(mode="json")``; the clock arguments as in
  :class:`RecordingWriter`); the worker opens the recording and reports ``{"ready": true}`` or
  ``{"error": ..., "type": ...}`` (and exits);
- ``("batch", slots, queued)``, one per pass of the sink: ``slots`` the ``(kind, path, value)``
  latest values that changed, ``queued`` the robot-model / geometry / clear / ink / pen-up /
  event tuples, in order (see :meth:`RecordingWriter.apply`);
- ``("close", timeout_s)``: flush and disconnect, report, exit.

End of file without ``close`` (the daemon died) also flushes and exits, so a saved ``.rrd``
ends cleanly. Reports go back as JSON lines on the original stdout (the worker's own fd 1 is
pointed at stderr, so nothing a library prints can corrupt them): ``{"logged": n,
"discarded": k}`` about once a second and once at the end with ``"done": true``. An error while
logging is reported at once; the worker then logs nothing more (as the logging thread used to
stop) and counts what it discards.

The worker ignores SIGINT (a terminal's Ctrl-C reaches the whole process group; the daemon
shuts down and then closes the pipe) and runs ``nice``-d below the daemon.
"""

from __future__ import annotations

import contextlib
import json
import os
import pickle
import signal
import sys
import time
from pathlib import Path
from typing import IO, Any

from shared.errors import ConfigError
from shared.viz import (
    _ARROW,
    _ARROW_RADIUS_M,
    _COLORS,
    _INK_COLORS,
    _INK_SPACING_M,
    _POINT,
    _POSE,
    _ROBOT,
    _SCALAR,
    APPLICATION_ID,
    FRAME_HEADER,
    MARKER_COLORS,
    MARKER_LABELS,
    ROBOT_MODEL,
    SESSION_TIMELINE,
    WALL_TIMELINE,
    VizConfig,
    _dist2,
    default_blueprint,
    geometry_archetype,
    recording_id,
    scalar_path,
)

WORKER_NICE = 5  # below the daemon: the 1 kHz loop and Zenoh win a contended core
_STATS_PERIOD_S = 1.0

InkKey = tuple[str, int | None]


class FrameReader:
    """Reads :data:`shared.viz.FRAME_HEADER`-framed pickles from a blocking fd."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self._buffer = bytearray()

    def _fill(self, n: int) -> bool:
        while len(self._buffer) < n:
            chunk = os.read(self.fd, max(1 << 16, n - len(self._buffer)))
            if not chunk:
                return False
            self._buffer += chunk
        return True

    def read(self) -> tuple[Any, ...] | None:
        """The next message, or None at end of file (a truncated last frame included)."""
        size = FRAME_HEADER.size
        if not self._fill(size):
            return None
        (length,) = FRAME_HEADER.unpack_from(self._buffer)
        if not self._fill(size + length):
            return None
        payload = bytes(self._buffer[size : size + length])
        del self._buffer[: size + length]
        message: tuple[Any, ...] = pickle.loads(payload)
        return message


def urdf_file(urdf: str) -> Path:
    """The URDF file ``urdf`` names: a path (absolute or from the working directory, which the
    daemon's worker shares) or one inside ``pybullet_data``, as PyBullet's ``loadURDF`` looks it
    up. ConfigError if neither exists."""
    path = Path(urdf)
    if path.is_file():
        return path.resolve()
    try:
        import pybullet_data
    except ImportError:  # the operator side need not have it; only the robot's URDF does
        pybullet_data = None
    if pybullet_data is not None and not path.is_absolute():
        bundled = Path(pybullet_data.getDataPath()) / path
        if bundled.is_file():
            return bundled
    raise ConfigError(
        f"robot urdf = {urdf!r}: no such file (looked in the working directory and pybullet_data)"
    )


def movable_joints(tree: Any) -> list[Any]:
    """The joints of a ``rerun.urdf.UrdfTree`` that take a value, depth first from the root
    link in the URDF's order: how PyBullet numbers a URDF's joints, so the robot's joint
    vector ``q`` maps onto them one by one (checked in tests/test_viz.py)."""
    children: dict[str, list[Any]] = {}
    for joint in tree.joints():
        children.setdefault(joint.parent_link, []).append(joint)
    order: list[Any] = []
    stack = list(reversed(children.get(tree.root_link().name, [])))
    while stack:  # pre-order: a joint, then everything below it, then its next sibling
        joint = stack.pop()
        if joint.num_values == 1:
            order.append(joint)
        stack.extend(reversed(children.get(joint.child_link, [])))
    return order


class _Robot:
    """One domain's robot drawn from its URDF: the model logged once (static), then per frame
    one transform per movable joint, all on one entity (named frames ``<domain>/<link>``)."""

    def __init__(self, rec: Any, path: str, urdf: str) -> None:
        import rerun as rr
        import rerun.urdf as rru

        domain = path.split("/", 1)[0]
        file = urdf_file(urdf)
        # package:// mesh URIs: Rerun resolves them through ROS_PACKAGE_PATH; a package next to
        # the URDF or one or two levels up is how URDFs are laid out (pybullet_data's xArm:
        # xarm/xarm6_robot.urdf, meshes in xarm/xarm_description/)
        roots = [str(p) for p in (file.parent, file.parent.parent, file.parent.parent.parent)]
        known = os.environ.get("ROS_PACKAGE_PATH")
        os.environ["ROS_PACKAGE_PATH"] = os.pathsep.join([*roots, *([known] if known else [])])
        try:
            tree = rru.UrdfTree.from_file_path(
                file,
                entity_path_prefix=path,
                frame_prefix=f"{domain}/",
                static_transform_entity_path=f"{path}/tf_static",
            )
        except RuntimeError as err:  # Rerun's loader: the file does not parse as a URDF
            raise ConfigError(f"robot urdf = {urdf!r}: Rerun cannot load it: {err}") from None
        # the visual meshes and the fixed joints, not the collision meshes (drawn in the same
        # place they would flicker through the visual ones)
        model = tree.stream()
        links = [tree.root_link().name, *(joint.child_link for joint in tree.joints())]
        collision = {
            p.split("/collision_geometries/", 1)[0]
            for link in links
            for p in tree.get_collision_geometry_paths(link)
        }
        if collision:
            model = model.drop(content=[f"{p}/collision_geometries/**" for p in collision])
        rec.send_chunks(model)
        # the URDF's root frame sits at the robot entity (the arm's base is the world origin)
        rec.log(
            f"{path}/root",
            rr.Transform3D(
                parent_frame=f"tf#/{path}", child_frame=f"{domain}/{tree.root_link().name}"
            ),
            static=True,
        )
        self.joints = movable_joints(tree)
        self.entity = f"{path}/joint_transforms"
        self._last_q: list[float] | None = None

    def log(self, rec: Any, q: list[float]) -> bool:
        """One frame: the transform of each movable joint at its value in ``q`` (the
        measured joint vector; not clamped to the URDF's limits). A robot that has not moved
        since the last frame logs nothing (its transforms hold). True if it logged."""
        if q == self._last_q:
            return False
        self._last_q = q
        entity = self.entity
        for joint, value in zip(self.joints, q, strict=False):
            rec.log(entity, joint.compute_transform(value, clamp=False))
        return True


class RecordingWriter:
    """Applies the sink's batches to one Rerun recording stream (ink chunking, labels, robots).

    Time: ``now_ns + wall_offset_ns`` is the caller's clock mapped onto the wall clock (or the
    simulated clock's zero); the session timeline counts seconds from ``session_zero_ns`` on
    that clock, and ``wall_clock`` adds the wall-clock timeline (live daemons).
    """

    def __init__(
        self,
        rec: Any,
        config: VizConfig,
        wall_offset_ns: int,
        session_zero_ns: int = 0,
        wall_clock: bool = False,
    ) -> None:
        self._rec = rec
        self.config = config
        self._wall_offset_ns = wall_offset_ns
        self._session_zero_ns = session_zero_ns
        self._wall_clock = wall_clock
        self.logged = 0
        self._ink: dict[InkKey, list[Any]] = {}
        self._chunk_index: dict[InkKey, int] = {}
        self._names: dict[str, str] = {}
        self._robots: dict[str, _Robot] = {}

    @classmethod
    def open(
        cls,
        config: VizConfig,
        session: str,
        name: str | None,
        wall_offset_ns: int,
        session_zero_ns: int = 0,
        wall_clock: bool = False,
    ) -> RecordingWriter:
        rec = _open_recording(config, session, name)
        return cls(rec, config, wall_offset_ns, session_zero_ns, wall_clock)

    def close(self, timeout_s: float) -> None:
        self._rec.flush(timeout_sec=timeout_s)
        self._rec.disconnect()

    def apply(self, slots: list[tuple[str, str, tuple[Any, ...]]], queued: list[Any]) -> None:
        """One pass of the sink: the changed latest values, then the queued items in order;
        the ink trails that grew are logged once at the end (a chunk is closed every
        ``ink_chunk_points`` points and at each pen-up). Robot models go first: they are
        static, and the same batch's joint positions need them."""
        for item in queued:
            if item[0] == ROBOT_MODEL and item[2] not in self._robots:
                self._robots[item[2]] = _Robot(self._rec, item[2], item[3])
                self.logged += 1
        for kind, path, value in slots:
            self._log_slot(kind, path, value)
        dirty_ink: set[InkKey] = set()
        latest_ink_ns: dict[InkKey, int] = {}
        for item in queued:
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
                if len(trail) >= self.config.ink_chunk_points:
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
            elif kind != ROBOT_MODEL:
                self._log_queued(item)
        for ink_key in dirty_ink:
            self._log_ink(ink_key, latest_ink_ns[ink_key])

    def _time(self, now_ns: int) -> None:
        t_ns = now_ns + self._wall_offset_ns
        self._rec.set_time(SESSION_TIMELINE, duration=(t_ns - self._session_zero_ns) * 1e-9)
        if self._wall_clock:
            self._rec.set_time(WALL_TIMELINE, timestamp=t_ns * 1e-9)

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
            name = path.rsplit("/", 1)[-1]
            labels = [name] if name in MARKER_LABELS else None
            color = MARKER_COLORS.get(name, color)
            rec.log(path, rr.Points3D([pos], radii=radius, colors=[color], labels=labels))
        elif kind == _ARROW:
            _, origin, vector = value
            color = MARKER_COLORS.get(path.rsplit("/", 1)[-1], color)
            rec.log(
                path,
                rr.Arrows3D(
                    origins=[origin], vectors=[vector], colors=[color], radii=_ARROW_RADIUS_M
                ),
            )
        elif kind == _ROBOT:
            robot = self._robots.get(path)
            if robot is None or not robot.log(rec, value[1]):  # no model, or it held still
                return
        elif kind == _SCALAR:
            rec.log(scalar_path(path), rr.Scalars(float(value[1])))
        self.logged += 1

    def _log_queued(self, item: tuple[Any, ...]) -> None:
        import rerun as rr

        kind, now_ns, path = item[0], item[1], item[2]
        self._time(now_ns)
        if kind == "geometry":
            color, geometry = item[3], item[4]
            self._rec.log(path, geometry_archetype(geometry, color))
        elif kind == "clear":
            self._rec.log(path, rr.Clear(recursive=True))
        elif kind == "event":
            self._rec.log(path, rr.TextLog(item[3], level=item[4]))
        self.logged += 1

    def _ink_path(self, key: InkKey) -> str:
        domain, object_id = key
        index = self._chunk_index.get(key, 0)
        base = f"{domain}/objects/{object_id}/ink" if object_id is not None else f"{domain}/ink"
        return f"{base}/{index}"

    def _next_chunk(self, key: InkKey, keep_last: bool) -> None:
        self._chunk_index[key] = self._chunk_index.get(key, 0) + 1
        points = self._ink.get(key, [])
        self._ink[key] = points[-1:] if keep_last and points else []

    def _log_ink(self, key: InkKey, now_ns: int) -> None:
        import rerun as rr

        points = self._ink.get(key, [])
        if not points:
            return
        self._time(now_ns)
        color = _INK_COLORS.get(key[0], (0, 0, 0, 255))
        path = self._ink_path(key)
        if len(points) == 1:
            self._rec.log(path, rr.Points3D(points, radii=0.0025, colors=[color]))
        else:
            self._rec.log(path, rr.LineStrips3D([points], radii=0.0025, colors=[color]))
        self.logged += 1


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


def _report(out: IO[str], **fields: Any) -> None:
    out.write(json.dumps(fields) + "\n")
    out.flush()


def serve(in_fd: int, out: IO[str]) -> int:
    """Read the sink's messages from ``in_fd`` until ``close`` or end of file, reporting on
    ``out``. Returns the exit status (1 if the recording could not be opened)."""
    reader = FrameReader(in_fd)
    first = reader.read()
    if first is None:
        return 0  # the sink went away before asking for anything
    _, config_fields, session, name, wall_offset_ns, session_zero_ns, wall_clock = first
    try:
        config = VizConfig.model_validate(config_fields)
        writer = RecordingWriter.open(
            config, session, name, wall_offset_ns, session_zero_ns, wall_clock
        )
    except Exception as err:  # reported to the sink, which raises it in the daemon
        _report(out, type=type(err).__name__, error=str(err))
        return 1
    _report(out, ready=True)
    discarded = 0
    error: tuple[str, str] | None = None  # (type, message) of the first failure
    close_timeout_s = 5.0
    next_stats_s = time.monotonic() + _STATS_PERIOD_S
    while (message := reader.read()) is not None:
        if message[0] == "close":
            close_timeout_s = float(message[1])
            break
        _, slots, queued = message
        if error is not None:
            discarded += len(slots) + len(queued)
            continue
        try:
            writer.apply(slots, queued)
        except Exception as err:  # reported; nothing more is logged (discarded is counted)
            error = (type(err).__name__, str(err))
            _report(out, type=error[0], error=error[1], logged=writer.logged)
        now_s = time.monotonic()
        if now_s >= next_stats_s:
            next_stats_s = now_s + _STATS_PERIOD_S
            _report(out, logged=writer.logged, discarded=discarded)
    try:
        writer.close(close_timeout_s)
    except Exception as err:  # the flush failed: the owner must know the file may be short
        error = error or (type(err).__name__, str(err))
    final: dict[str, Any] = {"logged": writer.logged, "discarded": discarded, "done": True}
    if error is not None:
        final.update(type=error[0], error=error[1])
    _report(out, **final)
    return 0


def main() -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with contextlib.suppress(OSError):  # a refusal only costs the priority
        os.nice(WORKER_NICE)
    report_fd = os.dup(1)
    os.dup2(2, 1)  # a library's print must not land in the report stream
    sys.stdout = sys.stderr
    with os.fdopen(report_fd, "w", encoding="utf-8") as out:
        return serve(0, out)


if __name__ == "__main__":
    sys.exit(main())
