"""Model sync: the operator's twin kept complete and in order (spec 01, the *model* data class:
reliable, complete, in order per object; on loss, recovered).

Per tick :meth:`ModelSync.drain` takes the answers to a snapshot request, then the model
updates (``Keys.model_updates``), and folds them into the twin (versioned,
:meth:`operator_daemon.twin.Twin.apply`). A version gap, an object the remote's kinematics
name but the twin does not know (:meth:`ModelSync.watch_unknown`), a late join (at the first
tick) or a restarted remote (:meth:`ModelSync.restart`) →
``transport.request(Keys.model_snapshot, SnapshotRequest)`` and a rebuild; updates arriving
meanwhile are kept and replayed after the snapshot. A message that still gaps on top of the
snapshot that answered is dropped and the next gap-triggered request backs off exponentially
(no request storm for a version no snapshot will reach).

Each object added to the twin is added to the :class:`~operator_daemon.updater.ModelUpdater`
with its motion law (if it has one and it parses); removed objects leave it.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable
from typing import Any

from operator_daemon.config import OperatorConfig
from operator_daemon.twin import ApplyResult, Twin
from operator_daemon.updater import ModelUpdater
from shared.errors import SceneError
from shared.keys import Keys
from shared.motion import parse_motion
from shared.transport import FifoInbox, Transport
from shared.wire.messages import (
    GeometryUpdate,
    ImpedanceUpdate,
    ObjectAdded,
    ObjectRemoved,
    SceneSnapshot,
    SnapshotRequest,
    decode_counted,
    encode_message,
)

MS = 1_000_000
MAX_BUFFERED_MODEL = 100_000  # model messages kept while a snapshot is pending
GAP_BACKOFF_MAX_MS = 10_000.0  # longest wait between gap-triggered snapshot requests
UNKNOWN_OBJECT_WAIT_NS = 100 * MS  # model updates may simply be in flight this long
log = logging.getLogger("operator_daemon.core")  # the operator core's log, as before


class ModelSync:
    """The twin's model stream: snapshots, versioned updates, gap recovery (module doc).

    ``inbox`` receives ``Keys.model_updates``; ``on_snapshot`` runs after a snapshot rebuilt
    the twin and the updater, before buffered updates are replayed (the core resets its force
    source and forgets its board there). Counts go to the shared ``counters``."""

    def __init__(
        self,
        config: OperatorConfig,
        transport: Transport,
        keys: Keys,
        twin: Twin,
        updater: ModelUpdater,
        inbox: FifoInbox,
        counters: dict[str, int],
        on_snapshot: Callable[[], None],
    ) -> None:
        self._config = config
        self._transport = transport
        self._keys = keys
        self._twin = twin
        self._updater = updater
        self._inbox = inbox
        self._counters = counters
        self._on_snapshot = on_snapshot
        self._replies: deque[list[bytes]] = deque()  # snapshot answers, from the transport
        self.snapshot_pending = False
        self._snapshot_due_ns: int | None = 0  # late join: fetch at the first tick
        self._buffered: list[Any] = []
        self._gap_backoff_ms = 0.0  # wait before the next gap-triggered snapshot (grows)
        self._gap_request_after_ns = 0
        self._mismatch_since_ns: int | None = None

    def request(self, now_ns: int, reason: str) -> None:
        """Ask the remote for a snapshot (once: not while one is pending)."""
        if self.snapshot_pending:
            return
        self.snapshot_pending = True
        self._snapshot_due_ns = None
        self._counters["snapshots_requested"] += 1
        replies = self._replies
        self._transport.request(
            self._keys.model_snapshot,
            encode_message(SnapshotRequest(None)),
            replies.append,
            timeout_s=self._config.snapshot_timeout_s,
        )

    def restart(self, now_ns: int) -> None:
        """A restarted remote: whatever was pending is void, fetch its scene."""
        self.snapshot_pending = False
        self.request(now_ns, "restart")

    def watch_unknown(self, mismatch: bool, now_ns: int, waiting: bool) -> None:
        """``mismatch``: this tick's remote samples named an object the twin does not know, or
        a version it does not have. For more than 100 ms (model updates may simply be in
        flight) → fetch a snapshot; not before the twin exists (``waiting``)."""
        if mismatch and not waiting:
            if self._mismatch_since_ns is None:
                self._mismatch_since_ns = now_ns
            elif now_ns - self._mismatch_since_ns > UNKNOWN_OBJECT_WAIT_NS:
                self._counters["unknown_objects"] += 1
                self._mismatch_since_ns = None
                self.request(now_ns, "unknown object")
        elif not mismatch:
            self._mismatch_since_ns = None

    def drain(self, now_ns: int) -> None:
        """Snapshot answers, a due (late-join, retry, back-off) request, then the updates."""
        c = self._counters
        replies_q = self._replies
        if replies_q:
            for _ in range(len(replies_q)):  # those here now; later ones next tick
                self.snapshot_pending = False
                snap = None
                for payload in replies_q.popleft():
                    m = decode_counted(payload, c)
                    if m is None:
                        continue
                    if isinstance(m, SceneSnapshot):
                        snap = m
                        break
                if snap is None:
                    c["snapshot_failures"] += 1
                    self._snapshot_due_ns = now_ns + int(self._config.snapshot_retry_ms * MS)
                else:
                    self._load_snapshot(snap, now_ns)
        if self._snapshot_due_ns is not None and now_ns >= self._snapshot_due_ns:
            self.request(now_ns, "late-join")
        for rec in self._inbox.drain():
            msg = decode_counted(rec.payload, c)
            if msg is None:
                continue
            if isinstance(msg, (ObjectAdded, ObjectRemoved, GeometryUpdate, ImpedanceUpdate)):
                self._apply(msg, now_ns)
            elif isinstance(msg, SceneSnapshot):
                self._load_snapshot(msg, now_ns)
            else:
                c["malformed_dropped"] += 1

    def _load_snapshot(self, snap: SceneSnapshot, now_ns: int) -> None:
        twin, updater = self._twin, self._updater
        twin.load_snapshot(snap)
        updater.clear()
        for obj in twin.objects.values():
            updater.add_object(obj.object_id, obj.position_m, obj.orientation_xyzw)
            self._set_motion(obj.object_id, obj.motion)
        self._on_snapshot()
        self._counters["snapshots_loaded"] += 1
        buffered, self._buffered = self._buffered, []
        gaps = self._counters["gaps_dropped"]
        for msg in buffered:
            self._apply(msg, now_ns, replay=True)
        if self._counters["gaps_dropped"] == gaps:
            self._gap_backoff_ms = 0.0  # the snapshot closed every gap: recovery worked

    def _set_motion(self, object_id: int, motion: dict[str, Any] | None) -> None:
        if motion is None:
            self._updater.set_motion(object_id, None)
            return
        try:
            law = parse_motion(motion, f"object {object_id} motion")
        except SceneError as err:
            self._counters["bad_motion_laws"] += 1
            log.warning("ignoring the motion law: %s", err)
            self._updater.set_motion(object_id, None)
            return
        self._counters["motion_laws"] += 1
        self._updater.set_motion(object_id, law)

    def _buffer(self, msg: Any) -> None:
        """Keep ``msg`` for replay on top of the next snapshot (bounded; beyond, dropped)."""
        if len(self._buffered) < MAX_BUFFERED_MODEL:
            self._buffered.append(msg)
        else:
            self._counters["gaps_dropped"] += 1

    def _apply(self, msg: Any, now_ns: int, *, replay: bool = False) -> None:
        """Fold one model message into the twin. A version gap buffers the message and asks
        for one snapshot; a message that still gaps when replayed on top of the snapshot that
        answered is dropped (counted ``gaps_dropped``), never buffered again, and the next
        gap-triggered snapshot waits an exponentially growing back-off (so a message whose
        version no snapshot will ever reach cannot start a request storm); a gap during the
        back-off is buffered and recovered by one request when it ends."""
        if self.snapshot_pending:
            self._buffer(msg)
            return
        c = self._counters
        res = self._twin.apply(msg)
        if res is ApplyResult.APPLIED:
            c["model_applied"] += 1
            if isinstance(msg, ObjectAdded):
                self._updater.add_object(msg.object_id, msg.position_m, msg.orientation_xyzw)
                self._set_motion(msg.object_id, msg.motion)
            elif isinstance(msg, ObjectRemoved):
                self._updater.remove_object(msg.object_id)
        elif res is ApplyResult.STALE:
            c["model_stale"] += 1
        else:
            c["gaps"] += 1
            if replay:  # still a gap on top of the snapshot that answered for it
                c["gaps_dropped"] += 1
                self._gap_backoff_ms = min(
                    GAP_BACKOFF_MAX_MS,
                    max(self._config.snapshot_retry_ms, 2.0 * self._gap_backoff_ms),
                )
                self._gap_request_after_ns = now_ns + int(self._gap_backoff_ms * MS)
                return
            self._buffer(msg)
            if now_ns < self._gap_request_after_ns:  # backing off: one request when it ends
                if self._snapshot_due_ns is None:
                    self._snapshot_due_ns = self._gap_request_after_ns
                return
            self.request(now_ns, "gap")
