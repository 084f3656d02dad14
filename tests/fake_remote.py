"""A stand-in for the remote daemon on a shared.transport.MemoryNetwork (unit layer): it owns a
scene, answers snapshot queries, publishes model updates, remote kinematics and clock replies."""

from __future__ import annotations

from dataclasses import replace

from shared.keys import Keys, instance_tag
from shared.transport import DataClass, FifoInbox, Transport
from shared.wire.kinematic import ObjectState, RemoteSample, encode_remote, next_seq
from shared.wire.messages import (
    ROLE_REMOTE,
    ClockProbe,
    ClockReply,
    ObjectAdded,
    SceneSnapshot,
    SessionStart,
    Status,
    decode_message,
    encode_message,
)


class FakeRemote:
    def __init__(
        self,
        transport: Transport,
        session: str,
        objects: list[ObjectAdded],
        clock_offset_ns: int = 0,
    ) -> None:
        self.keys = Keys(session)
        self.epoch: int | None = None  # announced by start() (or the first tick: epoch 1)
        self.tag = instance_tag(session, 1)
        self.objects = {o.object_id: o for o in objects}
        self.offset = clock_offset_ns
        self.snapshots_served = 0
        self.scene_version = 1
        self._q = transport.queryable(self.keys.model_snapshot, self._serve)
        self._model = transport.publisher(self.keys.model_updates, DataClass.MODEL)
        self._kin = transport.publisher(self.keys.remote_kinematics, DataClass.KINEMATIC)
        self._ctl = transport.publisher(self.keys.remote_control, DataClass.CONTROL)
        self._status = transport.publisher(self.keys.remote_status, DataClass.CONTROL)
        self._ctl_in = FifoInbox()
        self._op_in = FifoInbox()
        transport.subscribe(self.keys.operator_control, self._ctl_in)
        transport.subscribe(self.keys.operator_kinematics, self._op_in)
        self.operator_samples: list[bytes] = []
        self.seq = 0
        self.silent = False
        self.holding = False
        self.intervening = False

    def status(self, now_ns: int, codes: dict[str, int], text: str = "") -> None:
        """Publish a monitor Status (codes = counts per monitor status-code name)."""
        self._status.put(encode_message(Status("remote", now_ns, codes, {}, text)))

    def _serve(self, _payload: bytes) -> bytes:
        self.snapshots_served += 1
        return encode_message(SceneSnapshot(self.scene_version, tuple(self.objects.values())))

    def start(self, epoch: int) -> None:
        """Announce this remote instance (a new epoch: a restarted remote)."""
        self.epoch = epoch
        self.tag = instance_tag(self.keys.session, epoch)
        self._ctl.put(encode_message(SessionStart(self.keys.session, ROLE_REMOTE, epoch)))

    def update(self, msg, *, lose: bool = False) -> None:
        """Apply a model message to the scene and publish it (unless ``lose``: a lost update)."""
        if isinstance(msg, ObjectAdded):
            self.objects[msg.object_id] = msg
        else:
            old = self.objects[msg.object_id]
            fields = {"version": msg.version}
            if hasattr(msg, "geometry"):
                fields["geometry"] = msg.geometry
            if hasattr(msg, "impedance"):
                fields["impedance"] = msg.impedance
            self.objects[msg.object_id] = replace(old, **fields)
        self.scene_version += 1
        if not lose:
            self._model.put(encode_message(msg))

    def move(self, object_id: int, position_m) -> None:
        self.objects[object_id] = replace(self.objects[object_id], position_m=position_m)

    def tick(self, now_ns: int) -> None:
        remote_now = now_ns + self.offset
        if self.epoch is None:
            self.start(1)
        for rec in self._ctl_in.drain():
            msg = decode_message(rec.payload)
            if isinstance(msg, ClockProbe):
                t2 = rec.arrival_ns + self.offset
                self._ctl.put(encode_message(ClockReply(msg.probe_id, msg.t1_ns, t2, remote_now)))
        self.operator_samples.extend(r.payload for r in self._op_in.drain())
        if self.silent:
            return
        objs = tuple(
            ObjectState(o.object_id, o.version, o.position_m, o.orientation_xyzw)
            for o in self.objects.values()
        )
        s = RemoteSample(
            self.tag,
            self.seq,
            remote_now,
            None,
            0,
            (0.3, 0.0, 0.2),
            (0.0, 0.0, 0.0, 1.0),
            (0.0, 0.0, 0.0),
            objects=objs,
            holding=self.holding,
            monitor_intervening=self.intervening,
        )
        self._kin.put(encode_remote(s))
        self.seq = next_seq(self.seq)
