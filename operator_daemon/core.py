"""The operator core: one 1 ms step of the operator domain, in ``tick(now_ns)``.

Per tick (architecture notes: the core never reads a clock, never sleeps, no asyncio):

1. control inbox — ClockReply → ClockFilter (offset, RTT, one-way); SessionStart of the
   remote with a new epoch → the remote restarted: reset the jitter buffer, fetch a snapshot;
2. snapshot replies and model updates → the twin (versioned; a gap, an unknown object or a
   late join → ``transport.request(Keys.model_snapshot, SnapshotRequest)`` and rebuild;
   updates arriving meanwhile are kept and replayed after the snapshot);
3. remote kinematics → session-tag check → jitter buffer → model updater observations; the
   echo (``echo_seq`` + hold) gives the round trip;
4. model updater → twin poses; device read → force source (god-object proxy on the twin) →
   force to the device (zero while in ALARM); loop A measured from device sample to force out;
5. the operator kinematic sample, every tick, best effort: device point, predicted force and
   the ids, versions and twin poses of the touched / nearest objects;
6. low rate, by counting ticks: clock probes, heartbeats.

ALARM: no remote kinematics for ``alarm_timeout_ms`` (or none yet after start-up). The force is
zero and the proxy reset; kinematics resuming end the alarm.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum
from typing import Any

from operator_daemon.config import OperatorConfig
from operator_daemon.devices import DeviceRecorder, HapticDevice, make_device
from operator_daemon.frames import Pose
from operator_daemon.rendering import ForceSource, RenderResult, TwinRenderer
from operator_daemon.twin import ApplyResult, Twin
from operator_daemon.updater import ModelUpdater
from shared.clock import ClockFilter, EchoRtt, RttEstimator
from shared.errors import WireError
from shared.jitter import JitterBuffer, PushResult
from shared.keys import Keys, session_tag
from shared.loop import PeriodStats
from shared.transport import DataClass, FifoInbox, RingInbox, Transport
from shared.wire.kinematic import (
    ObjectState,
    OperatorSample,
    RemoteSample,
    decode_remote,
    encode_operator,
    next_seq,
    version_matches,
)
from shared.wire.messages import (
    ROLE_OPERATOR,
    ROLE_REMOTE,
    ClockProbe,
    ClockReply,
    GeometryUpdate,
    Heartbeat,
    ImpedanceUpdate,
    ObjectAdded,
    ObjectRemoved,
    SceneSnapshot,
    SessionStart,
    SessionStop,
    SnapshotRequest,
    decode_message,
    encode_message,
)

MS = 1_000_000


class State(Enum):
    WAITING = "waiting"  # no twin yet
    RUNNING = "running"
    ALARM = "alarm"


@dataclass(frozen=True, slots=True)
class InkPoint:
    t_s: float
    x_m: float
    y_m: float
    force_n: float


class VirtualInk:
    """Proxy contact points with the twin board, in the twin board's frame, with force."""

    def __init__(self) -> None:
        self.points: list[InkPoint] = []

    def arrays(self) -> dict[str, list[float]]:
        return {
            "t_s": [p.t_s for p in self.points],
            "x_m": [p.x_m for p in self.points],
            "y_m": [p.y_m for p in self.points],
            "force_n": [p.force_n for p in self.points],
        }

    def write_csv(self, path: Any) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w") as fh:
            fh.write("t_s,x_m,y_m,force_n\n")
            for p in self.points:
                fh.write(f"{p.t_s:.6f},{p.x_m:.6f},{p.y_m:.6f},{p.force_n:.4f}\n")


class OperatorCore:
    """See the module doc. ``perf_clock`` (optional, e.g. ``time.monotonic_ns``) only
    instruments loop A; without it loop A is not measured."""

    def __init__(
        self,
        config: OperatorConfig,
        transport: Transport,
        device: HapticDevice | None = None,
        *,
        force_source: ForceSource | None = None,
        perf_clock: Callable[[], int] | None = None,
    ) -> None:
        self.config = config
        self.transport = transport
        self.keys = Keys(config.session)
        self.tag = session_tag(config.session)
        self.twin = Twin()
        self._board_id: int | None = None
        self.device = device or make_device(
            config.device, transport=transport, keys=self.keys, board_frame=self.board_frame
        )
        self.force_source: ForceSource = force_source or TwinRenderer(
            self.twin, config.rendering, self.device.max_force_n
        )
        self.updater = ModelUpdater(config.updater)
        self.jitter: JitterBuffer[RemoteSample] = JitterBuffer(config.jitter)
        self.clock = ClockFilter()
        self.rtt = RttEstimator()
        self.echo = EchoRtt(estimator=self.rtt)
        self.ink = VirtualInk()
        self.recorder = DeviceRecorder() if config.outputs.device_record_csv is not None else None
        self._perf = perf_clock
        self.loop_a_ns: deque[int] = deque(maxlen=200_000)
        self.period_stats: PeriodStats | None = None  # set by the shell (the loop's stats)
        # inboxes
        self._kin = RingInbox(maxlen=64)
        self._model = FifoInbox()
        self._control = FifoInbox()
        self._snap_replies: deque[list[bytes]] = deque()
        self._subs = [
            transport.subscribe(self.keys.remote_kinematics, self._kin),
            transport.subscribe(self.keys.model_updates, self._model),
            transport.subscribe(self.keys.remote_control, self._control),
        ]
        self._pub_kin = transport.publisher(self.keys.operator_kinematics, DataClass.KINEMATIC)
        self._pub_ctl = transport.publisher(self.keys.operator_control, DataClass.CONTROL)
        # state
        self.state = State.WAITING
        self._seq = 0
        self._ticks = 0
        self._probe_id = 0
        self._probes: dict[int, int] = {}
        self._hb_seq = 0
        self._epoch: int | None = None
        self._epoch_local = 0
        self._snapshot_pending = False
        self._snapshot_due_ns: int | None = 0  # late join: fetch at the first tick
        self._buffered: list[Any] = []
        self._last_remote_ns: int | None = None
        self._start_ns: int | None = None
        self._mismatch_since_ns: int | None = None
        self.last_result: RenderResult | None = None
        self.counters: dict[str, int] = dict.fromkeys(
            (
                "ticks",
                "malformed_dropped",
                "foreign_dropped",
                "remote_samples",
                "late",
                "lost",
                "model_applied",
                "model_stale",
                "gaps",
                "snapshots_requested",
                "snapshots_loaded",
                "snapshot_failures",
                "alarms",
                "remote_restarts",
                "unknown_objects",
                "published",
                "clock_probes",
                "clock_replies",
            ),
            0,
        )

    # -- helpers -------------------------------------------------------------------------

    def board_frame(self) -> Pose | None:
        """Surface frame of the twin board (the scripted pattern's frame), or None."""
        bid = self._board_id
        if bid is None or bid not in self.twin.objects:
            obj = self.twin.find(self.config.board_name)
            if obj is None:
                return None
            bid = self._board_id = obj.object_id
        return self.twin.surface_frame(bid)

    def _request_snapshot(self, now_ns: int, reason: str) -> None:
        if self._snapshot_pending:
            return
        self._snapshot_pending = True
        self._snapshot_due_ns = None
        self.counters["snapshots_requested"] += 1
        replies = self._snap_replies
        self.transport.request(
            self.keys.model_snapshot,
            encode_message(SnapshotRequest(None)),
            replies.append,
            timeout_s=self.config.snapshot_timeout_s,
        )

    def _load_snapshot(self, snap: SceneSnapshot) -> None:
        self.twin.load_snapshot(snap)
        self.updater.clear()
        for obj in self.twin.objects.values():
            self.updater.add_object(obj.object_id, obj.position_m, obj.orientation_xyzw)
        self.force_source.reset()
        self._board_id = None
        self.counters["snapshots_loaded"] += 1
        buffered, self._buffered = self._buffered, []
        for msg in buffered:
            self._apply_model(msg, 0)

    def _apply_model(self, msg: Any, now_ns: int) -> None:
        if self._snapshot_pending:
            if len(self._buffered) < 100_000:
                self._buffered.append(msg)
            return
        res = self.twin.apply(msg)
        if res is ApplyResult.APPLIED:
            self.counters["model_applied"] += 1
            if isinstance(msg, ObjectAdded):
                self.updater.add_object(msg.object_id, msg.position_m, msg.orientation_xyzw)
            elif isinstance(msg, ObjectRemoved):
                self.updater.remove_object(msg.object_id)
        elif res is ApplyResult.STALE:
            self.counters["model_stale"] += 1
        else:
            self.counters["gaps"] += 1
            self._buffered.append(msg)
            self._request_snapshot(now_ns, "gap")

    # -- the tick ------------------------------------------------------------------------

    def tick(self, now_ns: int) -> None:
        c = self.counters
        c["ticks"] += 1
        self._ticks += 1
        if self._start_ns is None:
            self._start_ns = now_ns
            self._pub_ctl.put(
                encode_message(SessionStart(self.config.session, ROLE_OPERATOR, now_ns))
            )
        self._drain_control(now_ns)
        self._drain_model(now_ns)
        self._drain_kinematics(now_ns)
        # model updater → twin
        contact = self.last_result.contact if self.last_result is not None else None
        changed = self.updater.step(now_ns, 0, contact.object_id if contact is not None else None)
        for oid, (pos, q) in changed.items():
            self.twin.set_pose(oid, pos, q)
        self._update_state(now_ns)
        # device → force → device
        perf = self._perf
        t_read = perf() if perf is not None else 0
        state = self.device.read(now_ns)
        if self.recorder is not None:
            self.recorder.record(state)
        if self.state is State.RUNNING:
            result = self.force_source.render(state, now_ns)
        else:
            self.force_source.reset()
            result = RenderResult((0.0, 0.0, 0.0), state.position_m, None)
        self.device.write_force(result.force_n, now_ns)
        if perf is not None:
            t_in = t_read if state.sample_ns == now_ns else min(t_read, state.sample_ns)
            self.loop_a_ns.append(perf() - t_in)
        self.last_result = result
        ct = result.contact
        if ct is not None and ct.object_id == self._board_id:
            f = result.force_n
            self.ink.points.append(
                InkPoint(
                    (now_ns - self._start_ns) / 1e9,
                    ct.point_object_m[0],
                    ct.point_object_m[1],
                    math.sqrt(f[0] ** 2 + f[1] ** 2 + f[2] ** 2),
                )
            )
        self._publish(now_ns, state, result)
        self._low_rate(now_ns)

    def _drain_control(self, now_ns: int) -> None:
        for rec in self._control.drain():
            try:
                msg = decode_message(rec.payload)
            except WireError:
                self.counters["malformed_dropped"] += 1
                continue
            if isinstance(msg, ClockReply):
                t1 = self._probes.pop(msg.probe_id, None)
                if t1 is not None and t1 == msg.t1_ns:
                    self.counters["clock_replies"] += 1
                    self.clock.add(msg.t1_ns, msg.t2_ns, msg.t3_ns, rec.arrival_ns)
            elif isinstance(msg, SessionStart):
                if msg.session != self.config.session:
                    self.counters["foreign_dropped"] += 1
                elif msg.role == ROLE_REMOTE:
                    if self._epoch is not None and msg.epoch != self._epoch:
                        self.counters["remote_restarts"] += 1
                        self.jitter.reset()
                        self._snapshot_pending = False
                        self._request_snapshot(now_ns, "restart")
                    self._epoch = msg.epoch
            elif isinstance(msg, (Heartbeat, SessionStop)):
                pass

    def _drain_model(self, now_ns: int) -> None:
        for replies in self._snap_replies_drain():
            self._snapshot_pending = False
            snap = None
            for payload in replies:
                try:
                    m = decode_message(payload)
                except WireError:
                    self.counters["malformed_dropped"] += 1
                    continue
                if isinstance(m, SceneSnapshot):
                    snap = m
                    break
            if snap is None:
                self.counters["snapshot_failures"] += 1
                self._snapshot_due_ns = now_ns + int(self.config.snapshot_retry_ms * MS)
            else:
                self._load_snapshot(snap)
        if self._snapshot_due_ns is not None and now_ns >= self._snapshot_due_ns:
            self._request_snapshot(now_ns, "late-join")
        for rec in self._model.drain():
            try:
                msg = decode_message(rec.payload)
            except WireError:
                self.counters["malformed_dropped"] += 1
                continue
            if isinstance(msg, (ObjectAdded, ObjectRemoved, GeometryUpdate, ImpedanceUpdate)):
                self._apply_model(msg, now_ns)
            elif isinstance(msg, SceneSnapshot):
                self._load_snapshot(msg)
            else:
                self.counters["malformed_dropped"] += 1

    def _snap_replies_drain(self) -> list[list[bytes]]:
        out = []
        while self._snap_replies:
            out.append(self._snap_replies.popleft())
        return out

    def _drain_kinematics(self, now_ns: int) -> None:
        c = self.counters
        for rec in self._kin.drain():
            try:
                s = decode_remote(rec.payload)
            except WireError:
                c["malformed_dropped"] += 1
                continue
            if s.session_tag != self.tag:
                c["foreign_dropped"] += 1
                continue
            c["remote_samples"] += 1
            self._last_remote_ns = rec.arrival_ns
            if s.echo_seq is not None:
                self.echo.on_echo(s.echo_seq, s.echo_hold_us, rec.arrival_ns)
            res = self.jitter.push(s.seq, s.send_ns, rec.arrival_ns, s)
            if res is PushResult.LATE:
                c["late"] += 1
            elif res is PushResult.RESYNC:
                c["remote_restarts"] += 1
        mismatch = False
        while True:
            rel = self.jitter.pop(now_ns)
            if rel is None:
                break
            if rel.reason == "lost":
                c["lost"] += 1
            item = rel.item
            if item is None or self._snapshot_pending:
                continue
            observed = (
                self.clock.to_local(item.send_ns)
                if self.clock.has_estimate
                else (rel.arrival_ns or now_ns)
            )
            for o in item.objects:
                obj = self.twin.objects.get(o.object_id)
                if obj is None or not version_matches(o.version, obj.version):
                    mismatch = True
                    if obj is None:
                        continue
                self.updater.observe(
                    o.object_id, o.position_m, o.orientation_xyzw, o.velocity_m_s, observed
                )
        # an object the twin does not know, or a version it does not have, for more than
        # 100 ms (model updates may simply be in flight) → fetch a snapshot
        if mismatch and self.state is not State.WAITING:
            if self._mismatch_since_ns is None:
                self._mismatch_since_ns = now_ns
            elif now_ns - self._mismatch_since_ns > 100 * MS:
                c["unknown_objects"] += 1
                self._mismatch_since_ns = None
                self._request_snapshot(now_ns, "unknown object")
        elif not mismatch:
            self._mismatch_since_ns = None

    def _update_state(self, now_ns: int) -> None:
        if self.twin.scene_version is None and not self.twin.objects:
            self.state = State.WAITING
            return
        timeout = int(self.config.alarm_timeout_ms * MS)
        silent = self._last_remote_ns is None or now_ns - self._last_remote_ns > timeout
        if silent:
            if self.state is not State.ALARM:
                self.counters["alarms"] += 1
            self.state = State.ALARM
        else:
            self.state = State.RUNNING

    def _publish(self, now_ns: int, state: Any, result: RenderResult) -> None:
        objs: list[ObjectState] = []
        nmax = self.config.sample_objects_max
        if nmax:
            ct = result.contact
            seen: set[int] = set()
            if ct is not None and ct.object_id in self.twin.objects:
                o = self.twin.objects[ct.object_id]
                objs.append(ObjectState(o.object_id, o.version, o.position_m, o.orientation_xyzw))
                seen.add(o.object_id)
            if len(self.twin.objects) <= nmax:
                near = list(self.twin.objects.values())
            else:
                near = self.twin.nearest(state.position_m, nmax)
            for o in near:
                if len(objs) >= nmax:
                    break
                if o.object_id not in seen:
                    objs.append(
                        ObjectState(o.object_id, o.version, o.position_m, o.orientation_xyzw)
                    )
        sample = OperatorSample(
            self.tag,
            self._seq,
            now_ns,
            state.position_m,
            state.orientation_xyzw,
            state.velocity_m_s,
            result.force_n,
            state.buttons & 0x0F,
            state.engaged and self.state is State.RUNNING,
            tuple(objs),
        )
        try:
            payload = encode_operator(sample)
        except WireError:
            self.counters["malformed_dropped"] += 1
            return
        self._pub_kin.put(payload)
        self.echo.on_sent(self._seq, now_ns)
        self._seq = next_seq(self._seq)
        self.counters["published"] += 1

    def _low_rate(self, now_ns: int) -> None:
        cfg = self.config
        probe_every = max(1, round(cfg.clock_probe_interval_ms))
        if self._ticks % probe_every == 1 or probe_every == 1:
            self._probe_id = (self._probe_id + 1) & 0xFFFFFFFF
            self._probes[self._probe_id] = now_ns
            if len(self._probes) > 64:
                self._probes.pop(next(iter(self._probes)))
            self._pub_ctl.put(encode_message(ClockProbe(self._probe_id, now_ns)))
            self.counters["clock_probes"] += 1
        hb_every = max(1, round(cfg.heartbeat_interval_ms))
        if self._ticks % hb_every == 0:
            self._hb_seq = (self._hb_seq + 1) & 0xFFFFFFFF
            self._pub_ctl.put(
                encode_message(Heartbeat(ROLE_OPERATOR, self._hb_seq, now_ns, self.state.value))
            )

    # -- outputs -------------------------------------------------------------------------

    def loop_a_ms(self) -> dict[str, float]:
        import numpy as np

        if not self.loop_a_ns:
            return {"loop_a_p50_ms": math.nan, "loop_a_p99_ms": math.nan}
        arr = np.asarray(self.loop_a_ns, dtype=float) / 1e6
        p50, p99 = np.percentile(arr, [50, 99])
        return {"loop_a_p50_ms": float(p50), "loop_a_p99_ms": float(p99)}

    def stats(self) -> dict[str, Any]:
        js = self.jitter.stats()
        out: dict[str, Any] = {
            "state": self.state.value,
            "counters": dict(self.counters),
            "loop_a": self.loop_a_ms(),
            "rtt_echo_ms": {
                "srtt": self.rtt.srtt_ns / 1e6,
                "min": (self.rtt.min_ns or 0) / 1e6,
                "p50": (self.rtt.percentile_ns(50) or math.nan) / 1e6,
                "p99": (self.rtt.percentile_ns(99) or math.nan) / 1e6,
                "count": self.rtt.count,
            },
            "clock": {
                "has_estimate": self.clock.has_estimate,
                "offset_ms": self.clock.offset_ns / 1e6,
                "probe_rtt_ms": self.clock.delay_ns / 1e6,
                "error_bound_ms": self.clock.error_bound_ns / 1e6,
            },
            "jitter": {k: getattr(js, k) for k in js.__dataclass_fields__},
            "twin": {
                "objects": len(self.twin.objects),
                "scene_version": self.twin.scene_version,
                "rebuilds": self.twin.rebuilds,
            },
            "updater": {
                "jumps": self.updater.jumps,
                "deferrals": self.updater.deferrals,
                "errors_m": {str(k): e.position_error_m for k, e in self.updater.errors().items()},
            },
            "ink_points": len(self.ink.points),
        }
        if self.period_stats is not None:
            ps = self.period_stats.summary()
            out["period"] = {k: getattr(ps, k) for k in ps.__dataclass_fields__}
        return out

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        self.device.close()
        self.twin.close()
