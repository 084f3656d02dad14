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
6. low rate, by counting ticks: clock probes, heartbeats, environment-force queries, the
   Rerun view hand-off.

Control modes (:mod:`operator_daemon.modes`): a :class:`ModeMapper` sits between the device
reading and everything the core renders and publishes (direct — the MMT default, and, until a
mode or lock is switched, the identity, costing nothing — proportional, velocity; engage /
deadman; axis locks). Switch at run time with :meth:`OperatorCore.set_mode` /
:meth:`OperatorCore.set_lock`; a switch re-anchors so the target does not jump.

Environment force (:mod:`operator_daemon.envforce`, ``config.env_force``): near twin objects
flagged as obstacles the device gets F_max·exp(λ_F·d) along the obstacle normal on top of the
rendered contact force, the sum capped at the device's maximum. The published predicted force
is the contact force only (the remote compares it with the measured one).

Remote monitor status: ``Status`` messages on ``Keys.remote_status`` (codes = counts per
monitor status-code name) are kept (:attr:`OperatorCore.remote_status`, ``stats()["monitor"]``);
the remote samples' ``monitor_intervening`` / ``holding`` flags are followed and a start/stop
of intervening is logged (logger ``operator_daemon.core``) and sent to the view.

Rerun view: an optional :class:`shared.viz.VizSink`; every ``viz_interval_ms`` the core hands
it the twin poses, the device/proxy points and the force arrow, scalars every 100 ms, geometry
when the twin's bodies change, ink and pen-up as they happen, alarm/monitor events. The sink
only stores them; its own thread logs.

ALARM: no remote kinematics for ``alarm_timeout_ms`` (or none yet after start-up). The force is
zero and the proxy reset; kinematics resuming end the alarm.
"""

from __future__ import annotations

import contextlib
import logging
import math
from collections import deque
from collections.abc import Callable
from enum import Enum
from typing import Any

from operator_daemon.config import OperatorConfig
from operator_daemon.devices import DeviceRecorder, HapticDevice, make_device
from operator_daemon.envforce import TwinObstacles
from operator_daemon.frames import Pose, Vec3
from operator_daemon.ink import VirtualInk
from operator_daemon.instrumentation import LOOP_A_ROWS, TwinInLog, loop_a_ms, loop_a_sample_ms
from operator_daemon.modelsync import ModelSync
from operator_daemon.modes import AxisLock, ControlMode, ModeMapper, ModeStage
from operator_daemon.rendering import ForceSource, RenderResult, TwinRenderer
from operator_daemon.twin import Twin
from operator_daemon.updater import ModelUpdater
from operator_daemon.vizout import OperatorView
from shared.arrivals import ArrivalLog
from shared.binding import Announce, PeerBinding
from shared.clock import ClockFilter, EchoRtt, RttEstimator
from shared.errors import WireError
from shared.jitter import JitterBuffer, PushResult
from shared.keys import Keys, instance_tag
from shared.loop import PeriodStats, overload_values
from shared.plausibility import PlausibilityGate
from shared.transport import DataClass, FifoInbox, RingInbox, Transport
from shared.viz import VizSink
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
    Heartbeat,
    SessionStart,
    SessionStop,
    Status,
    decode_expected,
    decode_message,
    encode_message,
)

MS = 1_000_000
log = logging.getLogger(__name__)
ANNOUNCE_EVERY_TICKS = 1000  # SessionStart again every second (1 kHz ticks) once bound ...
ANNOUNCE_UNBOUND_TICKS = 10  # ... and every 10 ms until the remote's status names this one
# (the first announcement can go out before the link is up: the remote follows nobody until
# it hears one, so a 1 s repeat cost the first second of every drawing)


class State(Enum):
    WAITING = "waiting"  # no twin yet
    RUNNING = "running"
    ALARM = "alarm"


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
        viz: VizSink | None = None,
    ) -> None:
        self.config = config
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
                "gaps_dropped",
                "snapshots_requested",
                "snapshots_loaded",
                "snapshot_failures",
                "alarms",
                "remote_restarts",
                "unknown_objects",
                "published",
                "clock_probes",
                "clock_replies",
                "status_messages",
                "status_sent",
                "rejected_by_remote",
                "remotes_rejected",
                "unbound_dropped",
                "implausible_dropped",
                "monitor_interventions",
                "motion_laws",
                "bad_motion_laws",
                "env_queries",
                "mode_switches",
            ),
            0,
        )
        self.transport = transport
        self.keys = Keys(config.session)
        # each instance's samples carry its own tag, announced with its epoch in SessionStart
        # (shared.binding): this operator follows one remote instance, the remote one operator
        self.remote_binding = PeerBinding(config.session, int(config.remote_takeover_ms * MS))
        self._rejected_epochs: set[int] = set()  # reported once each (bounded)
        self._gate = PlausibilityGate(config.plausibility)  # tool, force, object poses
        self._implausible_logged_ns = -(10**18)
        self.instance_epoch: int | None = None
        self.instance_tag = 0  # set with the epoch at the first tick
        self.bound_elsewhere = False  # the remote's status names another operator's tag
        self.bound_here = False  # the remote's status names this operator's tag
        self.twin = Twin()
        self._board_id: int | None = None
        self.device = device or make_device(
            config.device, transport=transport, keys=self.keys, board_frame=self.board_frame
        )
        self.force_source: ForceSource = force_source or TwinRenderer(
            self.twin, config.rendering, self.device.max_force_n
        )
        self.updater = ModelUpdater(config.updater)
        # control modes: the identity until a mode or lock switch (direct, no lock)
        self.modes = ModeMapper(config.modes)
        self._mode_stage = ModeStage(self.modes, self.counters)
        self._map = self._mode_stage.map
        # environment force
        self._env_on = config.env_force.enabled
        self.obstacles = TwinObstacles(
            config.env_force,
            self.twin,
            self.device.max_force_n,
            config.board_name,
            lambda: self._board_id,
            self.counters,
        )
        self._env_add = self.obstacles.add
        self.force_out_n: Vec3 = (0.0, 0.0, 0.0)
        # remote monitor
        self.remote_status: Status | None = None
        self.monitor_codes: dict[str, int] = {}
        self.monitor_intervening = False
        self.remote_holding = False
        # view
        self.viz = viz if viz is not None and viz.enabled else None
        self._viz_every = max(1, round(config.viz_interval_ms))
        self._prev_tick_ns: int | None = None
        self._period_max_ns = 0  # longest period since the last Status
        self._last_oneway_ns: int | None = None
        self.jitter: JitterBuffer[RemoteSample] = JitterBuffer(config.jitter)
        self.arrivals = ArrivalLog()  # (seq, transport arrival ns) per accepted sample
        self.clock = ClockFilter()
        self.rtt = RttEstimator()
        self.echo = EchoRtt(estimator=self.rtt)
        self._view = (
            None
            if self.viz is None
            else OperatorView(
                self.viz,
                self._viz_every,
                self.twin,
                self.counters,
                self.clock,
                self.rtt,
                self.jitter,
                self.updater,
            )
        )
        self.ink = VirtualInk()
        self.recorder = DeviceRecorder() if config.outputs.device_record_csv is not None else None
        self._perf = perf_clock
        self.loop_a_ns: deque[int] = deque(maxlen=LOOP_A_ROWS)
        # loop B's last hops: per remote sample the twin took in, (remote send ns on the
        # remote clock, arrival, jitter release = twin updated)
        self._twin_in = TwinInLog()
        self._twin_in_add = self._twin_in.add
        self.period_stats: PeriodStats | None = None  # set by the shell (the loop's stats)
        # inboxes
        self._kin = RingInbox(maxlen=64)
        self._model = FifoInbox()
        self._control = FifoInbox()
        self._status = FifoInbox()
        self._subs = [
            transport.subscribe(self.keys.remote_kinematics, self._kin),
            transport.subscribe(self.keys.model_updates, self._model),
            transport.subscribe(self.keys.remote_control, self._control),
            transport.subscribe(self.keys.remote_status, self._status),
        ]
        self._pub_kin = transport.publisher(self.keys.operator_kinematics, DataClass.KINEMATIC)
        self._pub_ctl = transport.publisher(self.keys.operator_control, DataClass.CONTROL)
        self._pub_status = transport.publisher(self.keys.operator_status, DataClass.CONTROL)
        self._sync = ModelSync(
            config,
            transport,
            self.keys,
            self.twin,
            self.updater,
            self._model,
            self.counters,
            self._snapshot_loaded,
        )
        self._drain_model = self._sync.drain
        self._watch_unknown = self._sync.watch_unknown
        # state
        self.state = State.WAITING
        self._seq = 0
        self._ticks = 0
        self._probe_id = 0
        self._probes: dict[int, int] = {}
        self._hb_seq = 0
        self._epoch: int | None = None
        self._last_remote_ns: int | None = None
        self._start_ns: int | None = None
        self.last_result: RenderResult | None = None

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

    def _snapshot_loaded(self) -> None:
        """A snapshot rebuilt the twin: the proxy and the board are the old twin's."""
        self.force_source.reset()
        self._board_id = None

    # -- control modes -------------------------------------------------------------------

    def set_mode(self, mode: ControlMode | str, now_ns: int) -> None:
        """Switch the control mode at run time (re-anchors: the target does not jump)."""
        self._mode_stage.set_mode(mode, now_ns)

    def set_lock(self, lock: AxisLock | str) -> None:
        """Change the axis lock at run time (re-anchors like a mode switch)."""
        self._mode_stage.set_lock(lock)

    # -- the tick ------------------------------------------------------------------------

    def tick(self, now_ns: int) -> None:
        c = self.counters
        c["ticks"] += 1
        self._ticks += 1
        if self._start_ns is None:
            self._start_ns = now_ns
            self.instance_epoch = now_ns
            self.instance_tag = instance_tag(self.config.session, now_ns)
            self._announce()
        prev = self._prev_tick_ns
        if prev is not None and now_ns - prev > self._period_max_ns:
            self._period_max_ns = now_ns - prev
        self._prev_tick_ns = now_ns
        self._drain_control(now_ns)
        self._drain_model(now_ns)
        self._drain_kinematics(now_ns)
        # model updater → twin
        contact = self.last_result.contact if self.last_result is not None else None
        clock = self.clock
        changed = self.updater.step(
            now_ns,
            clock.delay_ns // 2 if clock.has_estimate else 0,
            contact.object_id if contact is not None else None,
            clock.offset_ns if clock.has_estimate else 0,
        )
        for oid, (pos, q) in changed.items():
            self.twin.set_pose(oid, pos, q)
        old_state = self.state
        self._update_state(now_ns)
        if self.state is not old_state:
            self._state_changed(old_state, now_ns)
        # device → control mode → force → device
        perf = self._perf
        t_read = perf() if perf is not None else 0
        raw = self.device.read(now_ns)
        if self.recorder is not None:
            self.recorder.record(raw)
        state = self._map(raw, now_ns)
        running = self.state is State.RUNNING
        if running:
            result = self.force_source.render(state, now_ns)
        else:
            self.force_source.reset()
            result = RenderResult((0.0, 0.0, 0.0), state.position_m, None)
        force = result.force_n
        if self._env_on and running and state.engaged:
            force = self._env_add(force, state.position_m, self._ticks)
        elif self.obstacles.nearest:
            self.obstacles.clear()
        self.device.write_force(force, now_ns)
        self.force_out_n = force
        if perf is not None:
            t_in = t_read if raw.sample_ns == now_ns else min(t_read, raw.sample_ns)
            self.loop_a_ns.append(perf() - t_in)
        self.last_result = result
        ct = result.contact
        view = self._view
        if ct is not None and ct.object_id == self._board_id:
            f = result.force_n
            po = ct.point_object_m
            self.ink.append(
                (now_ns - self._start_ns) / 1e9,
                po[0],
                po[1],
                math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]),
                self._seq,  # the sample _publish sends below, in this tick
            )
            if view is not None:
                view.ink(po, now_ns, ct.object_id)
        elif view is not None and view.pen_down:
            view.pen_up(now_ns, self._board_id)
        self._publish(now_ns, state, result)
        self._low_rate(now_ns)
        if view is not None and self._ticks % self._viz_every == 0:
            view.frame(now_ns, self._ticks, state, result, force, self._last_oneway_ns)

    def _state_changed(self, old: State, now_ns: int) -> None:
        if self.state is State.ALARM and self.bound_elsewhere:
            text = "ALARM: the remote follows another operator"
            log.warning("%s", text)
        elif self.state is State.ALARM:
            log.warning("ALARM: no remote kinematics for %.0f ms", self.config.alarm_timeout_ms)
            text = "ALARM: remote silent"
        elif old is State.ALARM:
            log.info("alarm over: remote kinematics resumed")
            text = "alarm over"
        else:
            return
        if self._view is not None:
            self._view.event(text, now_ns, "WARN" if self.state is State.ALARM else "INFO")

    def _drain_status(self, now_ns: int) -> None:
        for rec in self._status.drain():
            msg = decode_expected(rec.payload, Status, self.counters)
            if msg is None:
                continue
            self.counters["status_messages"] += 1
            self.remote_status = msg
            self.monitor_codes = dict(msg.codes)
            bound = msg.values.get("bound_instance_tag")
            elsewhere = bound is not None and int(bound) != self.instance_tag
            self.bound_here = bound is not None and int(bound) == self.instance_tag
            if elsewhere != self.bound_elsewhere:
                self.bound_elsewhere = elsewhere
                text = (
                    "the remote follows another operator in this session: this one is "
                    "rejected (its samples are dropped)"
                    if elsewhere
                    else "the remote follows this operator"
                )
                log.log(logging.WARNING if elsewhere else logging.INFO, "%s", text)
                if elsewhere:
                    self.counters["rejected_by_remote"] += 1
                if self._view is not None:
                    self._view.event(text, now_ns, "WARN" if elsewhere else "INFO")

    def _monitor_flags(self, intervening: bool, holding: bool, now_ns: int) -> None:
        if intervening != self.monitor_intervening:
            self.monitor_intervening = intervening
            if intervening:
                self.counters["monitor_interventions"] += 1
            codes = ", ".join(f"{k}={v}" for k, v in sorted(self.monitor_codes.items()))
            text = (
                f"remote monitor intervening ({codes or 'no status yet'})"
                if intervening
                else "remote monitor stopped intervening"
            )
            log.info("%s", text)
            if self._view is not None:
                self._view.event(text, now_ns, "WARN" if intervening else "INFO")
        if holding != self.remote_holding:
            self.remote_holding = holding
            log.info("remote robot %s", "holding" if holding else "following again")

    def _drain_control(self, now_ns: int) -> None:
        self._drain_status(now_ns)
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
                    self._remote_announce(msg.epoch, now_ns)
            elif isinstance(msg, SessionStop):
                if msg.role == ROLE_REMOTE and msg.session == self.config.session:
                    # the bound remote's own stop frees the binding for its successor
                    self.remote_binding.leave(msg.epoch)
            elif isinstance(msg, Heartbeat):
                pass

    def _remote_announce(self, epoch: int, now_ns: int) -> None:
        """A remote's ``SessionStart``: bind, refresh, accept a restart, or reject a second
        (or forged) remote while the bound one is alive: it moves nothing in the twin."""
        binding = self.remote_binding
        had = self._epoch
        res = binding.announce(epoch, now_ns)
        if res is Announce.REFRESHED:
            return
        if res is Announce.REJECTED:
            self.counters["remotes_rejected"] += 1
            if epoch not in self._rejected_epochs:
                if len(self._rejected_epochs) >= 64:
                    self._rejected_epochs.clear()
                self._rejected_epochs.add(epoch)
                log.warning("a second remote announced itself in this session: rejected")
                if self._view is not None:
                    self._view.event("second remote rejected", now_ns, "WARN")
            return
        self._gate.reset()
        if had is not None and epoch != had:
            # a restarted remote (the old one silent, or gone with a SessionStop)
            self.counters["remote_restarts"] += 1
            self.jitter.reset()
            self._sync.restart(now_ns)
        self._epoch = epoch

    def _drain_kinematics(self, now_ns: int) -> None:
        c = self.counters
        binding = self.remote_binding
        for rec in self._kin.drain():
            try:
                s = decode_remote(rec.payload)
            except WireError:
                c["malformed_dropped"] += 1
                continue
            if not binding.accepts(s.session_tag):
                # not the bound remote's: another session's, a second or forged remote's, or
                # any before the remote has announced itself (within a second of start)
                c["foreign_dropped" if binding.bound else "unbound_dropped"] += 1
                continue
            why = self._gate.check(
                s.ee_position_m,
                s.send_ns,
                rec.arrival_ns,
                objects=[(o.object_id, o.position_m) for o in s.objects],
                force_n=s.tool_force_n,
            )
            if why is not None:
                # dropped before the jitter buffer: it moves nothing in the twin
                c["implausible_dropped"] += 1
                if now_ns - self._implausible_logged_ns >= 1_000 * MS:
                    self._implausible_logged_ns = now_ns
                    log.warning("remote sample rejected: %s", why)
                continue
            binding.seen(now_ns)
            c["remote_samples"] += 1
            self.arrivals.record(s.seq, rec.arrival_ns)
            self._last_remote_ns = rec.arrival_ns
            if self.clock.has_estimate:
                self._last_oneway_ns = self.clock.incoming_delay_ns(s.send_ns, rec.arrival_ns)
            if s.echo_seq is not None:
                self.echo.on_echo(s.echo_seq, s.echo_hold_us, rec.arrival_ns)
            res = self.jitter.push(s.seq, s.send_ns, rec.arrival_ns, s)
            if res is PushResult.LATE:
                c["late"] += 1
            elif res is PushResult.RESYNC:
                c["remote_restarts"] += 1
        mismatch = False
        twin_in_add = self._twin_in_add
        snapshot_pending = self._sync.snapshot_pending  # a snapshot will replace the twin
        while True:
            rel = self.jitter.pop(now_ns)
            if rel is None:
                break
            item = rel.item
            if item is None:  # no sample in this slot (lost, late, or none sent): hold
                continue
            if (
                item.monitor_intervening is not self.monitor_intervening
                or item.holding is not self.remote_holding
            ):
                self._monitor_flags(item.monitor_intervening, item.holding, now_ns)
            if snapshot_pending:
                continue
            twin_in_add(
                item.send_ns, rel.arrival_ns if rel.arrival_ns is not None else now_ns, now_ns
            )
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
        self._watch_unknown(mismatch, now_ns, self.state is State.WAITING)

    def _update_state(self, now_ns: int) -> None:
        if self.twin.scene_version is None and not self.twin.objects:
            self.state = State.WAITING
            return
        timeout = int(self.config.alarm_timeout_ms * MS)
        silent = self._last_remote_ns is None or now_ns - self._last_remote_ns > timeout
        # a remote following another operator (this one restarted, until the remote's
        # takeover; or a second one) is not steered by this one: not "running" (finding 7)
        if silent or self.bound_elsewhere:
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
            self.instance_tag,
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
        every = ANNOUNCE_EVERY_TICKS if self.bound_here else ANNOUNCE_UNBOUND_TICKS
        if self._ticks % every == 0:
            self._announce()
        hb_every = max(1, round(cfg.heartbeat_interval_ms))
        if self._ticks % hb_every == 0:
            self._hb_seq = (self._hb_seq + 1) & 0xFFFFFFFF
            self._pub_ctl.put(
                encode_message(Heartbeat(ROLE_OPERATOR, self._hb_seq, now_ns, self.state.value))
            )
            self._publish_status(now_ns)

    def _publish_status(self, now_ns: int) -> None:
        """Overload figures for the remote (and its log/view): missed deadlines, the longest
        period since the last status, jitter-buffer skipped/late/lost; the state as text."""
        js = self.jitter.stats()
        values = overload_values(
            self.period_stats,
            self._period_max_ns,
            skipped=js.skipped,
            late=js.late,
            lost=js.lost,
        )
        self._period_max_ns = 0
        self._pub_status.put(
            encode_message(Status(ROLE_OPERATOR, now_ns, {}, values, self.state.value))
        )
        self.counters["status_sent"] += 1
        if self._view is not None:
            self._view.status(values, now_ns)

    # -- outputs -------------------------------------------------------------------------

    @property
    def env_force_n(self) -> Vec3:
        """The environment force of the last tick (zero when off)."""
        return self.obstacles.force_n

    def loop_a_ms(self) -> dict[str, float]:
        return loop_a_ms(self.loop_a_ns)

    def twin_in_rows(self) -> list[list[int]]:
        """Oldest first: per remote sample the twin took in, [remote send ns (remote
        clock), arrival ns, twin-update ns] (local clock) — loop B's last hops."""
        return self._twin_in.rows()

    def loop_a_sample_ms(self, n: int = 2000) -> list[float]:
        """At most ``n`` loop-A latencies (ms), spread evenly over the run (for CDFs)."""
        return loop_a_sample_ms(self.loop_a_ns, n)

    def stats(self) -> dict[str, Any]:
        js = self.jitter.stats()
        counters = dict(self.counters)
        counters["lost"] = js.lost  # seqs that never arrived (the buffer knows, not a slot)
        counters["kin_received"] = self._kin.received  # handed off by the transport
        counters["kin_overwritten"] = self._kin.overwritten  # the tick fell behind the ring
        out: dict[str, Any] = {
            "state": self.state.value,
            "counters": counters,
            "loop_a": self.loop_a_ms(),
            "loop_a_sample_ms": self.loop_a_sample_ms(),
            "twin_in_rows": self.twin_in_rows(),
            "arrivals": dict(zip(("seq", "arrival_ns"), self.arrivals.rows(), strict=True)),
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
            "ink_points": len(self.ink),
            "modes": {
                "mode": self.modes.mode.value,
                "lock": self.modes.lock.value,
                "identity": self._mode_stage.identity,
            },
            "env_force_n": list(self.env_force_n),
            "monitor": {
                "intervening": self.monitor_intervening,
                "holding": self.remote_holding,
                "codes": dict(self.monitor_codes),
                "status_values": (
                    {} if self.remote_status is None else dict(self.remote_status.values)
                ),
                "status_text": "" if self.remote_status is None else self.remote_status.text,
                "status_now_ns": None if self.remote_status is None else self.remote_status.now_ns,
            },
        }
        if self.period_stats is not None:
            ps = self.period_stats.summary()
            out["period"] = {k: getattr(ps, k) for k in ps.__dataclass_fields__}
        return out

    def _announce(self) -> None:
        """``SessionStart`` with this instance's epoch: at start and every second, so a remote
        that starts (or restarts) later binds to this operator within a second."""
        assert self.instance_epoch is not None
        self._pub_ctl.put(
            encode_message(SessionStart(self.config.session, ROLE_OPERATOR, self.instance_epoch))
        )

    def close(self) -> None:
        if self.instance_epoch is not None:
            # the explicit leave: the remote releases its binding (and holds the robot)
            with contextlib.suppress(Exception):
                self._pub_ctl.put(
                    encode_message(
                        SessionStop(
                            self.config.session, ROLE_OPERATOR, "shutdown", self.instance_epoch
                        )
                    )
                )
        for sub in self._subs:
            sub.undeclare()
        self.device.close()
        self.twin.close()
