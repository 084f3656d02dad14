"""The operator core: one 1 ms step of the operator domain, in ``tick(now_ns)``.

The spec's state flow (01-system.md), operator side, with τ the one-way delay and e one
physics step — the remote's observations fold into the twin, then the twin renders the force::

    Ŝ(t)         = model_update(S(t−τ), Ŝ(t), X̂(t))
    (Ŝ(t), X̂(t)) = physics(Ŝ(t−e), X̂(t−e), p̂_device(t))          every 1 ms

Per tick (architecture notes: the core never reads a clock, never sleeps, no asyncio):

1. control inbox (:mod:`operator_daemon.linkhealth`) — ClockReply → ClockFilter (offset,
   RTT, one-way); SessionStart of the remote with a new epoch → the remote restarted: reset
   the jitter buffer, fetch a snapshot;
2. snapshot replies and model updates → the twin (:mod:`operator_daemon.modelsync`:
   versioned; a gap, an unknown object or a late join →
   ``transport.request(Keys.model_snapshot, SnapshotRequest)`` and rebuild; updates arriving
   meanwhile are kept and replayed after the snapshot);
3. remote kinematics → session-tag check → jitter buffer → model updater observations; the
   echo (``echo_seq`` + hold) gives the round trip;
4. model updater → twin poses; the state (WAITING / RUNNING / ALARM); device read → force
   source (god-object proxy on the twin) → force to the device (zero while in ALARM); loop A
   measured from device sample to force out (:mod:`operator_daemon.instrumentation`, with
   loop B's last hops);
5. the operator kinematic sample, every tick, best effort: device point, predicted force and
   the ids, versions and twin poses of the touched / nearest objects;
6. low rate, by counting ticks: clock probes, heartbeats (:mod:`operator_daemon.linkhealth`),
   environment-force queries, the Rerun view hand-off (:mod:`operator_daemon.vizout`).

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

The pieces are objects the core builds once and calls through methods bound once (no
allocation for the hand-offs): a tick makes as many Python calls as it did when all of this
was one class.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any

from operator_daemon.config import OperatorConfig
from operator_daemon.devices import DeviceRecorder, DeviceState, HapticDevice, make_device
from operator_daemon.envforce import TwinObstacles
from operator_daemon.frames import Pose, Vec3
from operator_daemon.ink import VirtualInk
from operator_daemon.instrumentation import LOOP_A_ROWS, TwinInLog, loop_a_ms, loop_a_sample_ms
from operator_daemon.linkhealth import LinkHealth, State
from operator_daemon.modelsync import ModelSync
from operator_daemon.modes import AxisLock, ControlMode, ModeMapper, ModeStage
from operator_daemon.rendering import ForceSource, RenderResult, TwinRenderer
from operator_daemon.twin import Twin
from operator_daemon.updater import ModelUpdater
from operator_daemon.vizout import OperatorView
from shared.arrivals import ArrivalLog
from shared.binding import PeerBinding
from shared.clock import ClockFilter, EchoRtt, RttEstimator
from shared.deadband import ObjectDeadband
from shared.errors import WireError
from shared.eventlog import IntRing
from shared.jitter import JitterBuffer, PushResult
from shared.keys import Keys, instance_tag
from shared.loop import PeriodStats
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
from shared.wire.messages import Status

__all__ = ["OperatorCore", "State"]

MS = 1_000_000
log = logging.getLogger(__name__)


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
        self._gate = PlausibilityGate(config.plausibility)  # tool, force, object poses
        self._implausible_logged_ns = -(10**18)
        self.instance_tag = 0  # set with the epoch at the first tick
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
        # view
        self.viz = viz if viz is not None and viz.enabled else None
        self._viz_every = max(1, round(config.viz_interval_ms))
        self._last_oneway_ns: int | None = None
        self.jitter: JitterBuffer[RemoteSample] = JitterBuffer(config.jitter)
        self.arrivals = ArrivalLog()  # (seq, transport arrival ns) per accepted sample
        # which twin objects each operator sample carries besides the touched one: the moved
        # ones, and each at least every 100 ms (the remote holds the rest)
        self._deadband = ObjectDeadband()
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
        self.loop_a_ns = IntRing(LOOP_A_ROWS)  # 8 B a value, resident from the start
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
        pub_ctl = transport.publisher(self.keys.operator_control, DataClass.CONTROL)
        pub_status = transport.publisher(self.keys.operator_status, DataClass.CONTROL)
        # model sync: snapshots, versioned updates, gap recovery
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
        # link health: clock probes, announcements, heartbeats and status, the remote's
        # binding and status, the state
        self._health = LinkHealth(
            config,
            self.counters,
            self.twin,
            self.clock,
            self.remote_binding,
            self.jitter,
            self._control,
            self._status,
            pub_ctl,
            pub_status,
            self._view,
            self._remote_bound,
        )
        self._drain_control = self._health.drain
        self._update_state = self._health.update_state
        self._control_out = self._health.control
        # state
        self.state = State.WAITING
        self._seq = 0
        self._ticks = 0
        self._last_remote_ns: int | None = None
        self._start_ns: int | None = None
        self.last_result: RenderResult | None = None

    # -- the tick ------------------------------------------------------------------------

    def tick(self, now_ns: int) -> None:
        """One 1 ms step (module doc): the remote's data in, Ŝ(t) = model_update(…), the
        state, (Ŝ(t), X̂(t)) = physics(…, p̂_device(t)) with the force to the device, X̂(t)
        out, then the low-rate control traffic and the view."""
        self.counters["ticks"] += 1
        self._ticks = ticks = self._ticks + 1
        if self._start_ns is None:
            self._start(now_ns)
        # S(t−τ) in: control (clock replies, binding, remote status), model, kinematics
        self._drain_control(now_ns)
        self._drain_model(now_ns)
        self._drain_kinematics(now_ns)
        # Ŝ(t) = model_update(S(t−τ), Ŝ(t), X̂(t)): the updater moves the twin's objects
        self._update_twin(now_ns)
        self.state = link_state = self._update_state(now_ns, self._last_remote_ns)
        running = link_state is State.RUNNING
        # (Ŝ(t), X̂(t)) = physics(Ŝ(t−e), X̂(t−e), p̂_device(t)): device → mode → force → device
        perf = self._perf
        t_read = perf() if perf is not None else 0  # loop A: from the device sample ...
        raw = self.device.read(now_ns)
        if self.recorder is not None:
            self.recorder.record(raw)
        state = self._map(raw, now_ns)
        if running:
            result = self.force_source.render(state, now_ns)
        else:
            self.force_source.reset()
            result = RenderResult((0.0, 0.0, 0.0), state.position_m, None)
        force = result.force_n
        if self._env_on and running and state.engaged:
            force = self._env_add(force, state.position_m, ticks)
        elif self.obstacles.nearest:
            self.obstacles.clear()
        self.device.write_force(force, now_ns)
        self.force_out_n = force
        if perf is not None:  # ... to the force out
            t_in = t_read if raw.sample_ns == now_ns else min(t_read, raw.sample_ns)
            self.loop_a_ns.append(perf() - t_in)
        self.last_result = result
        self._ink(now_ns, result)
        # X̂(t) to the remote, every tick, best effort; the low-rate control traffic; the view
        self._publish(now_ns, state, result, running)
        self._control_out(now_ns, ticks, self.period_stats)
        view = self._view
        if view is not None and ticks % self._viz_every == 0:
            view.frame(now_ns, ticks, state, result, force, self._last_oneway_ns)

    def _start(self, now_ns: int) -> None:
        """The first tick: this instance's epoch and sample tag, announced."""
        self._start_ns = now_ns
        self.instance_tag = instance_tag(self.config.session, now_ns)
        self._health.start(now_ns, self.instance_tag)

    def _drain_kinematics(self, now_ns: int) -> None:
        """Remote samples: session tag, plausibility, into the jitter buffer; those it
        releases now go to the model updater as observations (and the monitor flags)."""
        c = self.counters
        binding = self.remote_binding
        admit = binding.admit
        for rec in self._kin.drain():
            # the bound remote's only: not another session's, a second or forged remote's,
            # nor any before the remote has announced itself (within a second of start)
            s = admit(rec.payload, decode_remote, c)
            if s is None:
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
        health = self._health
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
                item.monitor_intervening is not health.monitor_intervening
                or item.holding is not health.remote_holding
            ):
                health.monitor_flags(item.monitor_intervening, item.holding, now_ns)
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

    def _update_twin(self, now_ns: int) -> None:
        """The model updater's poses (rate-limited, deferred while touched, predicted by the
        one-way delay) into the twin."""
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

    def _ink(self, now_ns: int, result: RenderResult) -> None:
        """The proxy on the twin board draws virtual ink (and the view's stroke)."""
        ct = result.contact
        view = self._view
        if ct is not None and ct.object_id == self._board_id:
            assert self._start_ns is not None  # set at the first tick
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

    def _publish(
        self, now_ns: int, state: DeviceState, result: RenderResult, running: bool
    ) -> None:
        """X̂(t): the operator kinematic sample (device point, predicted force, the touched
        and nearest objects' ids, versions and twin poses), engaged only while running."""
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
            keep = self._deadband.keep
            for o in near:
                if len(objs) >= nmax:
                    break
                # the touched one always; the others when they moved (or at their refresh):
                # the remote holds the twin pose a sample leaves out (shared.deadband)
                if o.object_id not in seen and keep(
                    o.object_id, o.version, o.position_m, o.orientation_xyzw, now_ns
                ):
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
            state.engaged and running,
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

    # -- the pieces' hooks ---------------------------------------------------------------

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

    def _remote_bound(self, restarted: bool, now_ns: int) -> None:
        """A remote is bound: its samples start a fresh plausibility history; a restarted
        one (the old one silent, or gone with a SessionStop) a fresh jitter buffer and a
        snapshot of its scene too."""
        self._gate.reset()
        if restarted:
            self.jitter.reset()
            self._sync.restart(now_ns)

    # -- control modes -------------------------------------------------------------------

    def set_mode(self, mode: ControlMode | str, now_ns: int) -> None:
        """Switch the control mode at run time (re-anchors: the target does not jump)."""
        self._mode_stage.set_mode(mode, now_ns)

    def set_lock(self, lock: AxisLock | str) -> None:
        """Change the axis lock at run time (re-anchors like a mode switch)."""
        self._mode_stage.set_lock(lock)

    # -- outputs -------------------------------------------------------------------------

    @property
    def instance_epoch(self) -> int | None:
        """This instance's epoch (its first tick's ``now_ns``), None before it."""
        return self._health.instance_epoch

    @property
    def bound_elsewhere(self) -> bool:
        """The remote's status names another operator's tag."""
        return self._health.bound_elsewhere

    @property
    def bound_here(self) -> bool:
        """The remote's status names this operator's tag."""
        return self._health.bound_here

    @property
    def remote_status(self) -> Status | None:
        """The remote's last ``Status``."""
        return self._health.remote_status

    @property
    def monitor_codes(self) -> dict[str, int]:
        """The remote monitor's counts per status-code name (its last status)."""
        return self._health.monitor_codes

    @property
    def monitor_intervening(self) -> bool:
        return self._health.monitor_intervening

    @property
    def remote_holding(self) -> bool:
        return self._health.remote_holding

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
        counters["objects_sent"] = self._deadband.kept  # twin object poses the samples carried
        counters["objects_held"] = self._deadband.skipped  # left out as unchanged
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

    def close(self) -> None:
        # the explicit leave: the remote releases its binding (and holds the robot)
        self._health.leave()
        for sub in self._subs:
            sub.undeclare()
        self.device.close()
        self.twin.close()
