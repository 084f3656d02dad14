"""The remote core: one 1 ms step of the remote domain, in ``tick(now_ns)``.

Per tick (architecture notes: no clock reads, no sleeping, no asyncio; ``now_ns`` is the
remote's clock):

1. first tick: the scene's motion laws start (epoch = ``now_ns``), the robot connects, a
   ``SessionStart`` (with this run's ``epoch``, so a restarted remote is detected) and the
   whole model (one ``ObjectAdded`` per object, reliable) are published; the snapshot bytes
   are cached for the ``model_snapshot`` queryable (its handler only returns them);
2. control inbox: ``ClockProbe`` → ``ClockReply`` (t2 = arrival on the remote clock, t3 =
   now); heartbeats / session messages noted; undecodable or foreign-session → counted, dropped;
3. operator kinematics: decode (``WireError`` → ``malformed_dropped``), session tag
   (→ ``foreign_dropped``), jitter buffer; the newest released sample is the operator state;
4. WATCHDOG: no valid operator sample has *arrived* for ``watchdog_timeout_ms`` → the robot
   holds (the hold is commanded in the tick the timeout expires, so the commanded speed is zero
   within the timeout + one tick ≤ one control period); a sample arriving afterwards resumes:
   the command is re-anchored at the held pose and moves toward the new target no faster than
   ``max_speed_m_s`` (the same Cartesian rate limit every command passes); a released
   sample with ``engaged = false`` (hand off the device, or the operator in ALARM) holds the
   robot the same way until an engaged one arrives;
5. the stage (:mod:`remote_daemon.stage`, in this process or its own), every 1 ms: world —
   true object poses from the scene's motion laws → observer ring (measurement delay, noise)
   → :class:`ObjectEstimator` (noise filtered, predicted over the measurement delay) → S;
6. in the stage, at the robot's controller rate: imitation controller — :class:`MismatchMapper` with the
   twin poses Ŝ carried in the operator sample and the latest S (``mismatch.enabled = False``:
   the operator's pose directly) → Cartesian rate limit → :class:`StateMonitor` (twist from the
   command relative to the current tool pose; obstacles = scene objects with ``obstacle =
   true``, moved with the scene; **the board is never a monitor obstacle**: the marker must
   touch it and its compliance bounds the force; a restricted zone that permits only the tool
   is available through ``monitor.zones`` for other surfaces) → ``robot.command``; this
   stage runs one 1 ms tick before the robot's own controller tick (IK), so the two never
   load the same tick;
   loop C: for every observation the controller used, (true-motion time, use time);
7. robot update (1 kHz), ink (marker contact points in the board frame, force), the remote
   kinematic sample every tick (robot pose, measured force, observed objects, echo of the last
   operator seq + hold µs, flags holding / monitor_intervening / in_contact);
8. low rate by tick counting: ``Status`` (monitor counts per code name, min distance, |det|)
   on ``Keys.remote_status`` every ``status_interval_ms``, heartbeats.
"""

from __future__ import annotations

import contextlib
import logging
import math
import secrets
from typing import Any

import numpy as np

from remote_daemon.config import RemoteConfig
from remote_daemon.ink import InkRecorder
from remote_daemon.robot import RobotDriver
from remote_daemon.scene import DEFAULT_SCENE, Scene, SceneConfig, load_scene
from remote_daemon.stage import Stage, StageInput, make_stage
from shared.arrivals import ArrivalLog
from shared.binding import Announce, PeerBinding
from shared.deadband import ObjectDeadband
from shared.errors import TransportError, WireError
from shared.eventlog import EventLog, IntRing
from shared.jitter import JitterBuffer, PushResult
from shared.keys import Keys, instance_tag
from shared.loop import PeriodStats, overload_values
from shared.plausibility import PlausibilityGate
from shared.ratelimit import TokenBucket
from shared.speedmeter import SpeedMeter
from shared.transport import DataClass, FifoInbox, RingInbox, Transport
from shared.viz import VizSink
from shared.wire.kinematic import (
    ECHO_HOLD_MAX_US,
    ObjectState,
    OperatorSample,
    RemoteSample,
    decode_operator,
    encode_remote,
    kin_version,
    next_seq,
)
from shared.wire.messages import (
    ROLE_OPERATOR,
    ROLE_REMOTE,
    ClockProbe,
    ClockReply,
    Heartbeat,
    SessionStart,
    SessionStop,
    SnapshotRequest,
    Status,
    decode_counted,
    decode_expected,
    decode_message,
    encode_message,
)

log = logging.getLogger(__name__)

MS = 1_000_000
ANNOUNCE_EVERY_TICKS = 1000  # SessionStart again every second (1 kHz ticks) ...
ANNOUNCE_EARLY_TICKS = 20  # ... and every 20 ms until an operator has bound (start-up)
HOLD_WATCHDOG = "watchdog"  # no operator sample for watchdog_timeout_ms
HOLD_DISENGAGED = "disengaged"  # the operator's samples say engaged = false
HOLD_UNBOUND = "no operator"  # the bound operator left (SessionStop); none has bound since
DOMAIN = "remote"
RELEASED_ROWS = 131_072  # ≈ 130 s of 1 kHz operator samples
# a published state older than this is predicted no further: a stage that far behind has
# stopped stepping (starved or gone), and its robot is holding (stage_proc's input rule)
STATE_PREDICT_MAX_NS = 10 * MS
STATE_AGE_KEPT = 65_536  # the last ~65 s of published state ages (stats)


SAMPLE_VALUES = 2000  # latencies exported per loop for CDFs


def _percentiles_ms(values_ns: np.ndarray) -> dict[str, float | None]:
    """p50 / p99 / max of nanosecond values, in ms (None without values)."""
    if len(values_ns) == 0:
        return {"p50": None, "p99": None, "max": None}
    p50, p99 = np.percentile(values_ns, [50, 99]) / 1e6
    return {"p50": float(p50), "p99": float(p99), "max": float(values_ns.max() / 1e6)}


def _spread(values: np.ndarray, n: int) -> np.ndarray:
    """At most ``n`` values spread evenly over ``values`` (kept in order)."""
    if len(values) <= n:
        return np.asarray(values)
    return np.asarray(values)[np.linspace(0, len(values) - 1, n).astype(np.int64)]


class RemoteCore:
    """The remote domain's core (module docstring).

    ``robot``: any :class:`RobotDriver` (default a :class:`SimRobot` on the scene);
    ``scene``: a validated scene (default ``cfg.scene_file`` or the shipped whiteboard scene).
    """

    def __init__(
        self,
        cfg: RemoteConfig,
        transport: Transport,
        *,
        robot: RobotDriver | None = None,
        viz: VizSink | None = None,
        scene: SceneConfig | None = None,
    ) -> None:
        self.config = cfg
        self.transport = transport
        self.keys = Keys(cfg.session)
        # one operator per session: only the bound operator's samples move the robot
        self.binding = PeerBinding(cfg.session, int(cfg.operator_takeover_ms * MS))
        self._rejected_epochs: set[int] = set()  # reported once each (bounded)
        self._gate = PlausibilityGate(cfg.plausibility)  # workspace and speed of its samples
        self._implausible_logged_ns = -(10**18)
        self.scene = Scene(scene or load_scene(cfg.scene_file or DEFAULT_SCENE))
        # the command pipeline and the robot (remote_daemon.stage), in this process or in one
        # of its own (``controller = "process"``): the same code, the same inputs
        self.stage: Stage = make_stage(cfg, self.scene, scene, robot)
        inline = self.stage.inline
        self._inline = inline is not None
        # the in-process stage's parts, for tests and the simulated-clock benchmarks
        self.robot = inline.robot if inline is not None else None
        self.monitor = inline.monitor if inline is not None else None
        self.mapper = inline.mapper if inline is not None else None
        self._obstacles = inline.obstacles if inline is not None else {}
        self.jitter: JitterBuffer[OperatorSample] = JitterBuffer(cfg.jitter)
        self.arrivals = ArrivalLog()  # (seq, transport arrival ns) per accepted sample
        # which observed objects each remote sample carries: the moved ones, and each at least
        # every 100 ms (the operator holds the rest)
        self._deadband = ObjectDeadband()
        self.ink = InkRecorder()
        self.viz = viz if viz is not None and viz.enabled else None
        if self.viz is not None:
            # the view draws the arm from its URDF; each frame hands it the joint positions
            self.viz.robot_model(DOMAIN, cfg.robot.urdf)
        self._viz_pen_down = False
        self.period_stats: PeriodStats | None = None  # set by the shell
        self.epoch = cfg.epoch if cfg.epoch is not None else secrets.randbits(62)
        self.instance_tag = instance_tag(cfg.session, self.epoch)  # on every sample it sends
        self._snapshot_bucket = TokenBucket(cfg.snapshot_rate)  # before the queryable
        # inboxes and publishers
        self._kin = RingInbox(maxlen=256)
        self._ctl_in = FifoInbox()
        self._op_status_in = FifoInbox()
        self.operator_status: Status | None = None  # the operator's last overload report
        self._subs = [
            transport.subscribe(self.keys.operator_kinematics, self._kin),
            transport.subscribe(self.keys.operator_control, self._ctl_in),
            transport.subscribe(self.keys.operator_status, self._op_status_in),
            transport.queryable(self.keys.model_snapshot, self._serve_snapshot),
        ]
        self._pub_kin = transport.publisher(self.keys.remote_kinematics, DataClass.KINEMATIC)
        self._pub_model = transport.publisher(self.keys.model_updates, DataClass.MODEL)
        self._pub_ctl = transport.publisher(self.keys.remote_control, DataClass.CONTROL)
        self._pub_status = transport.publisher(self.keys.remote_status, DataClass.CONTROL)
        self._snapshot_bytes = encode_message(self.scene.snapshot())
        # state
        self._started_ns: int | None = None
        self._seq = 0
        self._hb_seq = 0
        self._ticks = 0
        self._shift_ns = 0
        self._op: OperatorSample | None = None
        self._last_arrival_ns: int | None = None
        self._echo_seq: int | None = None
        self._echo_recv_ns = 0
        self._hold_reasons: set[str] = set()
        self.watchdog_holding = False
        self.watchdog_trips = 0
        self.watchdog_hold_ns: int | None = None
        self._op_arrival_ns = 0  # of the released operator sample (loop B)
        self._op_release_ns = 0
        # loop B from real events: every operator sample the jitter buffer released (seq,
        # send ns on the operator's clock, arrival, release, 1 if the robot was held then),
        # joined by bench.loops with the stage's commands and robot ticks and the operator's
        # twin inputs
        self.released_log = EventLog(5, RELEASED_ROWS)
        # per published sample, how old the stage's state was (this tick − its step)
        self.state_age_ns = IntRing(STATE_AGE_KEPT)
        # the tool's fastest speed over 20 ms as the robot moved (the cap's own check), per
        # Status period and over the session
        self.tool_speed = SpeedMeter()
        self._prev_tick_ns: int | None = None
        self._period_max_ns = 0
        self.counters: dict[str, int] = dict.fromkeys(
            (
                "ticks",
                "malformed_dropped",
                "foreign_dropped",
                "unbound_dropped",
                "implausible_dropped",
                "operators_bound",
                "operators_rejected",
                "operators_left",
                "operator_samples",
                "late",
                "lost",
                "concealed",
                "duplicates",
                "published",
                "model_published",
                "snapshots_served",
                "snapshots_rate_limited",
                "snapshot_queries_malformed",
                "clock_probes",
                "heartbeats_sent",
                "heartbeats_received",
                "status_sent",
                "watchdog_holds",
                "watchdog_resumes",
                "disengaged_holds",
                "ink_points",
            ),
            0,
        )

    # -- queryable (transport thread: only returns cached bytes) ---------------------------

    def _serve_snapshot(self, payload: bytes) -> bytes | None:
        """The cached snapshot, for a well-formed ``SnapshotRequest`` within the rate limit
        (``snapshot_rate``, on the transport's clock). A payload larger than
        ``snapshot_request_max_bytes`` or not a SnapshotRequest is counted
        (``snapshot_queries_malformed``, ``malformed_dropped``) and a query over the limit
        (``snapshots_rate_limited``); neither is answered, so garbage costs no scene upload."""
        c = self.counters
        if len(payload) > self.config.snapshot_request_max_bytes:
            c["snapshot_queries_malformed"] += 1
            c["malformed_dropped"] += 1
            return None
        try:
            req = decode_message(payload)
        except WireError:
            req = None
        if not isinstance(req, SnapshotRequest):
            c["snapshot_queries_malformed"] += 1
            c["malformed_dropped"] += 1
            return None
        if not self._snapshot_bucket.allow(self.transport.now_ns()):
            c["snapshots_rate_limited"] += 1
            return None
        c["snapshots_served"] += 1
        return self._snapshot_bytes

    # -- the tick --------------------------------------------------------------------------

    def tick(self, now_ns: int) -> None:
        c = self.counters
        c["ticks"] += 1
        self._ticks += 1
        self._shift_ns = now_ns - self.transport.now_ns()
        if self._started_ns is None:
            self._start(now_ns)
        prev = self._prev_tick_ns
        if prev is not None and now_ns - prev > self._period_max_ns:
            self._period_max_ns = now_ns - prev
        self._prev_tick_ns = now_ns
        # with the stage in its own process (its state is whatever it wrote last), the remote
        # sample is published first: its send stamp is the tick's start, and the rest of the
        # tick would only delay it on its way (~0.2 ms); an inline stage publishes after its
        # step, which is what the sample then reports
        held_before = self.holding
        if not self._inline:
            self._publish(now_ns)
        self._drain_control(now_ns)
        self._drain_operator_status()
        self._drain_kinematics(now_ns)
        self._watchdog(now_ns)
        self._engagement(now_ns)
        if not self._inline and self.holding and not held_before:
            # a hold is said in the tick that decides it: the sample published first carried
            # the previous tick's flag, so the operator (and the fault bench) would read the
            # hold one period late (cut → hold read 101.4 ms for a 100 ms watchdog)
            self._publish(now_ns)
        self.stage.set_input(
            StageInput(self._op, self._op_arrival_ns, self._op_release_ns, self.holding)
        )
        self.stage.step(now_ns)
        self._ink(now_ns)
        if self._inline:
            self._publish(now_ns)
        if self._ticks % max(1, round(self.config.status_interval_ms)) == 0:
            self._publish_status(now_ns)
        if self._ticks % max(1, round(self.config.heartbeat_interval_ms)) == 0:
            self._heartbeat(now_ns)
        every = ANNOUNCE_EVERY_TICKS if self.binding.bound else ANNOUNCE_EARLY_TICKS
        if self._ticks % every == 0:
            self._announce()
        if self.viz is not None:
            # the view's two halves in different ticks (the scene, then the robot half a frame
            # later): one ~110 µs burst every frame was the tick's p99
            every = max(1, round(self.config.viz_interval_ms))
            phase = self._ticks % every
            if phase == 0:
                self._viz_scene(now_ns)
            if phase == every // 2:
                self._viz_robot(now_ns)

    def _start(self, now_ns: int) -> None:
        self._started_ns = now_ns
        self.scene.start(now_ns)
        self._snapshot_bytes = encode_message(self.scene.snapshot())
        self.stage.connect(now_ns)
        self._announce()
        for msg in self.scene.model_messages():
            self._pub_model.put(encode_message(msg))
            self.counters["model_published"] += 1
        if self.viz is not None:
            for oid, s in self.scene.objects.items():
                self.viz.object_geometry(DOMAIN, oid, s.geometry, now_ns)

    def _drain_control(self, now_ns: int) -> None:
        for rec in self._ctl_in.drain():
            msg = decode_counted(rec.payload, self.counters)
            if msg is None:
                continue
            if isinstance(msg, ClockProbe):
                self.counters["clock_probes"] += 1
                t2 = rec.arrival_ns + self._shift_ns
                self._pub_ctl.put(
                    encode_message(ClockReply(msg.probe_id, msg.t1_ns, min(t2, now_ns), now_ns))
                )
            elif isinstance(msg, (SessionStart, SessionStop)):
                if msg.session != self.config.session:
                    self.counters["foreign_dropped"] += 1
                elif msg.role == ROLE_OPERATOR:
                    if isinstance(msg, SessionStart):
                        self._operator_announce(msg.epoch, now_ns)
                    else:
                        self._operator_leave(msg.epoch, msg.reason, now_ns)
            elif isinstance(msg, Heartbeat):
                self.counters["heartbeats_received"] += 1
            else:
                self.counters["malformed_dropped"] += 1

    def _operator_announce(self, epoch: int, now_ns: int) -> None:
        """An operator's ``SessionStart``: bind, refresh, take over or reject it."""
        b = self.binding
        res = b.announce(epoch, now_ns)
        if res is Announce.REFRESHED:
            return
        if res is Announce.REJECTED:
            self.counters["operators_rejected"] += 1
            if epoch not in self._rejected_epochs:
                if len(self._rejected_epochs) >= 64:
                    self._rejected_epochs.clear()
                self._rejected_epochs.add(epoch)
                self._event("a second operator joined the session: rejected", now_ns, "WARN")
            return
        # a new operator (first, after a leave, or replacing a silent one): nothing of the
        # previous one's stream is played out; the robot follows from where it is held
        self.counters["operators_bound"] += 1
        self._gate.reset()
        self.jitter.reset()
        self._op = None
        self._echo_seq = None
        self._release(HOLD_UNBOUND, now_ns)
        what = "took over (the previous one was silent)" if res is Announce.TAKEOVER else "bound"
        self._event(f"operator {what}", now_ns, "WARN" if res is Announce.TAKEOVER else "INFO")

    def _operator_leave(self, epoch: int, reason: str, now_ns: int) -> None:
        """An operator's ``SessionStop``: the bound one's releases the binding (the robot
        holds until the next operator binds); anyone else's is counted and ignored."""
        if not self.binding.leave(epoch):
            self.counters["foreign_dropped"] += 1
            return
        self.counters["operators_left"] += 1
        self._hold(HOLD_UNBOUND, now_ns)
        self.jitter.reset()
        self._op = None
        self._event(f"operator left ({reason}): robot holding", now_ns, "WARN")

    def _event(self, text: str, now_ns: int, level: str = "INFO") -> None:
        log.log(logging.WARNING if level == "WARN" else logging.INFO, "%s", text)
        if self.viz is not None:
            self.viz.event(DOMAIN, text, now_ns, level)

    def _drain_operator_status(self) -> None:
        for rec in self._op_status_in.drain():
            msg = decode_expected(rec.payload, Status, self.counters)
            if msg is not None:
                self.operator_status = msg

    def _drain_kinematics(self, now_ns: int) -> None:
        c = self.counters
        binding = self.binding
        admit = binding.admit
        for rec in self._kin.drain():
            # the bound operator's only: not another session's, a second operator's, nor
            # any operator's before one has announced itself
            s = admit(rec.payload, decode_operator, c)
            if s is None:
                continue
            arrival = rec.arrival_ns + self._shift_ns
            why = self._gate.check(
                s.ee_position_m,
                s.send_ns,
                arrival,
                objects=[(o.object_id, o.position_m) for o in s.objects],
            )
            if why is not None:
                # dropped before the jitter buffer: it neither steers nor feeds the watchdog
                c["implausible_dropped"] += 1
                if now_ns - self._implausible_logged_ns >= 1_000 * MS:
                    self._implausible_logged_ns = now_ns
                    self._event(f"operator sample rejected: {why}", now_ns, "WARN")
                continue
            binding.seen(now_ns)
            c["operator_samples"] += 1
            self.arrivals.record(s.seq, rec.arrival_ns)
            self._last_arrival_ns = arrival
            self._echo_seq = s.seq
            self._echo_recv_ns = arrival
            res = self.jitter.push(s.seq, s.send_ns, arrival, s)
            if res is PushResult.LATE:
                c["late"] += 1
            elif res is PushResult.DUPLICATE:
                c["duplicates"] += 1
        while True:
            rel = self.jitter.pop(now_ns)
            if rel is None:
                break
            if rel.item is None:
                # a slot with no sample (lost, late, or the operator sent none then: its rate
                # is not exactly nominal) or a stretch: hold the last sample (the controller
                # low-passes anyway). Confirmed losses are counted by the buffer (stats()).
                c["concealed"] += 1
                continue
            self._op = rel.item
            self._op_arrival_ns = rel.arrival_ns if rel.arrival_ns is not None else now_ns
            self._op_release_ns = now_ns
            held = self.holding or not rel.item.engaged  # the controller will not use it
            self.released_log.add(
                rel.item.seq, rel.item.send_ns, self._op_arrival_ns, now_ns, int(held)
            )

    def _watchdog(self, now_ns: int) -> None:
        last = self._last_arrival_ns
        if last is None:
            return
        timed_out = now_ns - last >= self.config.watchdog_timeout_ms * MS
        if timed_out and not self.watchdog_holding:
            self.watchdog_holding = True
            self.watchdog_trips += 1
            self.watchdog_hold_ns = now_ns
            self.counters["watchdog_holds"] += 1
            self._hold(HOLD_WATCHDOG, now_ns)
            if self.viz is not None:
                self.viz.event(DOMAIN, "watchdog: operator silent, robot holding", now_ns, "WARN")
        elif not timed_out and self.watchdog_holding:
            self.watchdog_holding = False
            self.counters["watchdog_resumes"] += 1
            self.jitter.reset()
            self._op = None
            self._release(HOLD_WATCHDOG, now_ns)
            if self.viz is not None:
                self.viz.event(DOMAIN, "watchdog: operator back", now_ns)

    def _engagement(self, now_ns: int) -> None:
        """``engaged = false`` (hand off the device, device stale, or the operator in ALARM,
        which sends every sample disengaged) holds the robot where it is; engaged again,
        it follows from the held pose."""
        op = self._op
        if op is None:
            return
        if not op.engaged and HOLD_DISENGAGED not in self._hold_reasons:
            self.counters["disengaged_holds"] += 1
            self._hold(HOLD_DISENGAGED, now_ns)
            if self.viz is not None:
                self.viz.event(DOMAIN, "operator disengaged: robot holding", now_ns, "WARN")
        elif op.engaged and HOLD_DISENGAGED in self._hold_reasons:
            self._release(HOLD_DISENGAGED, now_ns)
            if self.viz is not None:
                self.viz.event(DOMAIN, "operator engaged", now_ns)

    def _hold(self, reason: str, now_ns: int) -> None:
        """Stop the robot for ``reason`` (it stays stopped while any reason holds: the stage
        holds it in this tick)."""
        self._hold_reasons.add(reason)

    def _release(self, reason: str, now_ns: int) -> None:
        """Drop one hold reason; with none left the robot follows again, the command
        re-anchored at the held pose (so it moves on no faster than the rate limit)."""
        self._hold_reasons.discard(reason)

    @property
    def holding(self) -> bool:
        """True while the robot is held (watchdog, operator disengaged)."""
        return bool(self._hold_reasons)

    def _ink(self, now_ns: int) -> None:
        contact = self.stage.contact()
        if contact is None or not contact.in_contact:
            if self._viz_pen_down and self.viz is not None:
                self.viz.pen_up(DOMAIN, now_ns, self.scene.board_id)
            self._viz_pen_down = False
            return
        f = contact.force_n
        self.ink.add(
            now_ns / 1e9,
            contact.tip_board_m[0],
            contact.tip_board_m[1],
            math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]),
            self.stage.cmd_seq,
        )
        self.counters["ink_points"] += 1
        if self.viz is not None:  # ink lives in the board's frame, so it moves with the board
            self.viz.ink(DOMAIN, contact.tip_board_m, now_ns, self.scene.board_id)
            self._viz_pen_down = True

    def _publish(self, now_ns: int) -> None:
        st = self.stage.state()
        vel = self.config.publish_velocities
        # the stage's state is from its last step (in its own process: 1-2 ms before this
        # tick, more when it was descheduled), the sample says "at send_ns": predicted there
        # with its velocities. Stamped with the tick but carrying older poses, samples
        # showed the tool at 0.44 m/s over 20 ms under load while its true speed stayed
        # within the 0.25 m/s cap (the fuzz bench); inline (state of this tick) it is 0
        age_ns = now_ns - st.now_ns
        if st.now_ns > 0:  # a stage process that has not stepped yet has no time (0)
            self.state_age_ns.append(age_ns)
            self.tool_speed.add(st.now_ns, st.tool_position_m)  # on the robot's own timeline
        dt = min(max(age_ns, 0), STATE_PREDICT_MAX_NS) / 1e9
        ee = st.tool_position_m
        if dt > 0.0:
            v = st.tool_velocity_m_s
            ee = (ee[0] + v[0] * dt, ee[1] + v[1] * dt, ee[2] + v[2] * dt)
        objs = []
        keep = self._deadband.keep
        for oid, obs in self.stage.observed_objects().items():
            s = self.scene.objects[oid]
            version = kin_version(s.version)
            pos = obs.position_m
            if dt > 0.0:
                ov = obs.velocity_m_s
                pos = (pos[0] + ov[0] * dt, pos[1] + ov[1] * dt, pos[2] + ov[2] * dt)
            if not keep(oid, version, pos, obs.orientation_xyzw, now_ns):
                continue  # unchanged: the operator holds its last pose (shared.deadband)
            objs.append(
                ObjectState(
                    oid,
                    version,
                    pos,
                    obs.orientation_xyzw,
                    obs.velocity_m_s if vel else None,
                )
            )
        hold_us = 0
        if self._echo_seq is not None:
            hold_us = min(ECHO_HOLD_MAX_US, max(0, (now_ns - self._echo_recv_ns) // 1000))
        force = self.stage.measured_force()
        sample = RemoteSample(
            self.instance_tag,
            self._seq,
            now_ns,
            self._echo_seq,
            int(hold_us),
            ee,
            st.tool_orientation_xyzw,
            force,
            None,
            st.tool_velocity_m_s if vel else None,
            tuple(objs),
            holding=self.holding,
            monitor_intervening=self.stage.intervening,
            in_contact=st.in_contact,
        )
        self._pub_kin.put(encode_remote(sample))
        self._seq = next_seq(self._seq)
        self.counters["published"] += 1

    def _publish_status(self, now_ns: int) -> None:
        values: dict[str, float] = dict(self.stage.monitor_values())
        js = self.jitter.stats()
        overload = overload_values(
            self.period_stats,
            self._period_max_ns,
            skipped=js.skipped,
            late=js.late,
            lost=js.lost,
        )
        values.update(overload)
        values["tool_speed_max_m_s"] = self.tool_speed.take_period_max()
        if self.binding.tag is not None:
            # which operator this remote follows (a rejected one recognises it is not)
            values["bound_instance_tag"] = float(self.binding.tag)
        self._period_max_ns = 0
        if self.viz is not None:
            for name in ("loop_missed", "loop_period_max_ms", "kin_skipped", "kin_late"):
                self.viz.scalar(f"remote/{name}", overload[name], now_ns)
        text = (
            f"holding ({', '.join(sorted(self._hold_reasons))})"
            if self.holding
            else ("monitor intervening" if self.stage.intervening else "")
        )
        self._pub_status.put(
            encode_message(
                Status(
                    ROLE_REMOTE,
                    now_ns,
                    {**self.stage.monitor_counts, "operators_rejected": self.binding.rejected},
                    values,
                    text,
                )
            )
        )
        self.counters["status_sent"] += 1

    def _announce(self) -> None:
        """``SessionStart`` with this instance's epoch: at start and every second, so an
        operator that starts later binds to this remote within a second (shared.binding)."""
        self._pub_ctl.put(
            encode_message(SessionStart(self.config.session, ROLE_REMOTE, self.epoch))
        )

    def _heartbeat(self, now_ns: int) -> None:
        state = "holding" if self.holding else ("following" if self._op is not None else "waiting")
        self._pub_ctl.put(encode_message(Heartbeat(ROLE_REMOTE, self._hb_seq, now_ns, state)))
        self._hb_seq = (self._hb_seq + 1) & 0xFFFFFFFF
        self.counters["heartbeats_sent"] += 1

    def _viz_scene(self, now_ns: int) -> None:
        viz = self.viz
        assert viz is not None
        for oid, obs in self.stage.observed_objects().items():
            viz.object_pose(
                DOMAIN,
                oid,
                self.scene.objects[oid].config.name,
                obs.position_m,
                obs.orientation_xyzw,
                now_ns,
            )

    def _viz_robot(self, now_ns: int) -> None:
        viz = self.viz
        assert viz is not None
        st = self.stage.state()
        viz.robot(DOMAIN, st.q, now_ns)  # the worker poses the URDF's joints
        viz.point("remote/tool", st.tool_position_m, now_ns)
        viz.arrow("remote/force", st.tool_position_m, tuple(0.02 * f for f in st.force_n), now_ns)  # type: ignore[arg-type]
        viz.scalar("remote/force_n", math.sqrt(sum(f * f for f in st.force_n)), now_ns)
        if self.config.mismatch.enabled:
            sx, sy, sz = self.stage.mismatch_shift_m()
            viz.scalar(
                "remote/mismatch_shift_mm", math.sqrt(sx * sx + sy * sy + sz * sz) * 1e3, now_ns
            )

    # -- results ---------------------------------------------------------------------------

    @property
    def intervening(self) -> bool:
        """True while the state monitor corrects the command."""
        return self.stage.intervening

    @property
    def max_command_step_m(self) -> float:
        """The largest step between two successive commands (≤ the rate limit's)."""
        return float(self.stage.results()["max_command_step_m"])

    @max_command_step_m.setter
    def max_command_step_m(self, value: float) -> None:
        self.stage.reset_max_command_step(value)

    def loop_c_ns(self, res: dict[str, Any] | None = None) -> np.ndarray:
        """(n, 2) int64 rows (motion step ns, controller-use ns), oldest first, from real
        events: each world step that moved an object (the scene's motion law evaluated at
        that tick) → the first command stage acting on an observation that shows it (true
        instant at or after the step): the measurement delay plus the wait for the controller."""
        res = res if res is not None else self.stage.results()
        uses = np.asarray(res["loop_c_uses"], dtype=np.int64).reshape(-1, 2)
        world = np.asarray(res["loop_c_world"], dtype=np.int64).reshape(-1, 3)
        world = world[world[:, 2] == 0]  # a held (or idle) controller acts on nothing
        if len(uses) == 0 or len(world) == 0:
            return np.zeros((0, 2), dtype=np.int64)
        steps = world[:, 0]
        # the first use (time order) whose observation is at or after the step: the true
        # instants the controller used only grow, so a running maximum makes it a search
        shown = np.maximum.accumulate(uses[:, 1])
        k = np.searchsorted(shown, steps, side="left")
        ok = k < len(uses)
        return np.column_stack([steps[ok], uses[k[ok], 0]]).astype(np.int64)

    def stats(self) -> dict[str, Any]:
        js = self.jitter.stats()
        res = self.stage.results()
        lc = self.loop_c_ns(res)
        lat_ms = (lc[:, 1] - lc[:, 0]) / 1e6 if len(lc) else np.zeros(0)
        counters = dict(self.counters)
        counters.update(res["counters"])  # control_ticks, commands, monitor_interventions
        counters["lost"] = js.lost  # seqs that never arrived (the buffer knows, not a slot)
        counters["kin_received"] = self._kin.received  # handed off by the transport
        counters["kin_overwritten"] = self._kin.overwritten  # the tick fell behind the ring
        counters["objects_sent"] = self._deadband.kept  # object states the samples carried
        counters["objects_held"] = self._deadband.skipped  # left out as unchanged
        out: dict[str, Any] = {
            "counters": counters,
            "epoch": self.epoch,
            "jitter": {
                "depth": js.depth,
                "target_delay_ms": js.target_delay_ns / 1e6,
                "target_delay_p50_ms": js.target_delay_p50_ns / 1e6,
                "effective_delay_ms": js.effective_delay_ns / 1e6,
                "released": js.released,
                "concealed": js.concealed,
                "lost": js.lost,
                "late": js.late,
                "duplicate": js.duplicate,
                "resyncs": js.resyncs,
                "skipped": js.skipped,
                "stretched": js.stretched,
                "idle": js.idle,
            },
            "watchdog": {
                "holding": self.watchdog_holding,
                "hold_reasons": sorted(self._hold_reasons),
                "trips": self.watchdog_trips,
                "timeout_ms": self.config.watchdog_timeout_ms,
                "last_hold_ns": self.watchdog_hold_ns,
            },
            "monitor": {
                "enabled": self.config.monitor.enabled,
                "intervening": res["intervening"],
                "counts": dict(res["monitor_counts"]),
            },
            "arrivals": dict(zip(("seq", "arrival_ns"), self.arrivals.rows(), strict=True)),
            "mismatch": {"enabled": self.config.mismatch.enabled},
            "operator_status": None
            if self.operator_status is None
            else {"values": dict(self.operator_status.values), "text": self.operator_status.text},
            "ink_points": len(self.ink),
            "max_command_step_m": res["max_command_step_m"],
            "loop_c_ms": {
                "count": len(lat_ms),
                "mean": float(lat_ms.mean()) if len(lat_ms) else None,
                "p99": float(np.percentile(lat_ms, 99)) if len(lat_ms) else None,
                "sample": _spread(lat_ms, SAMPLE_VALUES).tolist(),
            },
            "loop_b_released": self.released_log.rows().tolist(),
            "loop_b_commands": np.asarray(res["loop_b_commands"]).tolist(),
            "loop_b_executed": np.asarray(res["loop_b_executed"]).tolist(),
            "controller_hz": res["controller_hz"],
            # the controller's measured rate over the session: a robot controller starved of
            # CPU (its process descheduled behind real-time work) holds the robot, and this
            # is the figure that says so
            "controller_rate_hz": self._measured_rate(
                counters["control_ticks"], res.get("connected_s")
            ),
            "state_age_ms": _percentiles_ms(self.state_age_ns.values()),
            "tool_speed_max_m_s": self.tool_speed.max_m_s,
            "stage_period": res.get("stage_period"),  # the stage process's loop (None inline)
        }
        if self.period_stats is not None:
            s = self.period_stats.summary()
            out["period"] = {
                k: getattr(s, k)
                for k in s.__dataclass_fields__  # type: ignore[attr-defined]
            }
        return out

    def _measured_rate(self, ticks: int, span_s: float | None = None) -> float | None:
        """``ticks`` per second over ``span_s`` (the stage process's own running time), or
        else over the time from the first to the latest tick of this loop (an inline stage
        connects in the first tick); None without a span."""
        if span_s is not None:
            return ticks / span_s if span_s > 0 else None
        start, last = self._started_ns, self._prev_tick_ns
        if start is None or last is None or last <= start:
            return None
        return ticks * 1e9 / (last - start)

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        self._subs.clear()
        with contextlib.suppress(TransportError):  # the transport may be closed already
            self._pub_ctl.put(
                encode_message(
                    SessionStop(self.config.session, ROLE_REMOTE, "shutdown", self.epoch)
                )
            )
        self.stage.close()
