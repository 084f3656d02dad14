"""Link health: the operator's *control* data class (spec 01: session start/stop, heartbeats,
clock probes; reliable, prompt) and the ALARM state it decides.

Out, counted in ticks (1 kHz): a ``ClockProbe`` every ``clock_probe_interval_ms``; this
instance's ``SessionStart`` (its epoch) every 10 ms until the remote's status names this
operator, then every second; a ``Heartbeat`` every ``heartbeat_interval_ms`` with a ``Status``
of overload figures (missed deadlines, the longest loop period since the last status,
jitter-buffer skipped/late/lost) and the state as text. ``SessionStop`` on close.

In: ``ClockReply`` → :class:`~shared.clock.ClockFilter` (offset, RTT, one-way); a remote's
``SessionStart`` → the binding (:mod:`shared.binding`: bind, refresh, accept a restart with a
new epoch, or reject a second or forged remote while the bound one is alive) and its
``SessionStop`` frees it; the remote's ``Status`` (``Keys.remote_status``: monitor codes =
counts per status-code name, and ``bound_instance_tag``, the operator it follows) is kept, and
the monitor flags the remote samples carry (``monitor_intervening``, ``holding``) are
followed; a start/stop of intervening is logged (logger ``operator_daemon.core``) and sent to
the view.

State (:class:`State`): WAITING while there is no twin; ALARM when no remote kinematics came
for ``alarm_timeout_ms`` (or none yet after start-up), or while the remote follows another
operator (this one restarted, until the remote's takeover; or a second one); otherwise
RUNNING. The core renders zero force and resets the proxy outside RUNNING.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable
from enum import Enum

from operator_daemon.config import OperatorConfig
from operator_daemon.twin import Twin
from operator_daemon.vizout import OperatorView
from shared.binding import Announce, PeerBinding
from shared.clock import ClockFilter
from shared.jitter import JitterBuffer
from shared.loop import PeriodStats, overload_values
from shared.transport import FifoInbox, Publisher
from shared.wire.kinematic import RemoteSample
from shared.wire.messages import (
    ROLE_OPERATOR,
    ROLE_REMOTE,
    ClockProbe,
    ClockReply,
    Heartbeat,
    SessionStart,
    SessionStop,
    Status,
    decode_counted,
    decode_expected,
    encode_message,
)

MS = 1_000_000
ANNOUNCE_EVERY_TICKS = 1000  # SessionStart again every second (1 kHz ticks) once bound ...
ANNOUNCE_UNBOUND_TICKS = 10  # ... and every 10 ms until the remote's status names this one
# (the first announcement can go out before the link is up: the remote follows nobody until
# it hears one, so a 1 s repeat cost the first second of every drawing)
PROBES_KEPT = 64  # outstanding clock probes (older ones are forgotten)
REJECTED_EPOCHS_KEPT = 64  # second remotes reported once each (bounded)
log = logging.getLogger("operator_daemon.core")  # the operator core's log, as before


class State(Enum):
    WAITING = "waiting"  # no twin yet
    RUNNING = "running"
    ALARM = "alarm"


class LinkHealth:
    """The control plane of one operator instance (module doc). Sans IO like the core: the
    caller hands it ``now_ns``, the inboxes and the publishers; counts go to the shared
    ``counters``. ``on_bound(restarted, now_ns)`` runs when a remote is (newly) bound —
    ``restarted``: it replaced a bound remote of another epoch — before its epoch is kept."""

    def __init__(
        self,
        config: OperatorConfig,
        counters: dict[str, int],
        twin: Twin,
        clock: ClockFilter,
        binding: PeerBinding,
        jitter: JitterBuffer[RemoteSample],
        control_inbox: FifoInbox,
        status_inbox: FifoInbox,
        pub_control: Publisher,
        pub_status: Publisher,
        view: OperatorView | None,
        on_bound: Callable[[bool, int], None],
    ) -> None:
        self._config = config
        self._session = config.session
        self._counters = counters
        self._twin = twin
        self._clock = clock
        self._binding = binding
        self._jitter = jitter
        self._control = control_inbox
        self._status = status_inbox
        self._pub_ctl = pub_control
        self._pub_status = pub_status
        self._view = view
        self._on_bound = on_bound
        self._alarm_timeout_ns = int(config.alarm_timeout_ms * MS)
        self._probe_every = max(1, round(config.clock_probe_interval_ms))
        self._heartbeat_every = max(1, round(config.heartbeat_interval_ms))
        self.state = State.WAITING
        self.instance_epoch: int | None = None
        self.instance_tag = 0  # set with the epoch at the first tick
        self._epoch: int | None = None  # the bound remote's
        self._rejected_epochs: set[int] = set()  # reported once each (bounded)
        self._probe_id = 0
        self._probes: dict[int, int] = {}
        self._hb_seq = 0
        self._prev_tick_ns: int | None = None
        self._period_max_ns = 0  # longest period since the last Status
        # the remote's status and its monitor
        self.bound_elsewhere = False  # the remote's status names another operator's tag
        self.bound_here = False  # the remote's status names this operator's tag
        self.remote_status: Status | None = None
        self.monitor_codes: dict[str, int] = {}
        self.monitor_intervening = False
        self.remote_holding = False

    # -- this instance -------------------------------------------------------------------

    def start(self, epoch: int, tag: int) -> None:
        """The first tick: this instance's epoch and sample tag; announce it."""
        self.instance_epoch = epoch
        self.instance_tag = tag
        self.announce()

    def announce(self) -> None:
        """``SessionStart`` with this instance's epoch: at start, then every 10 ms until the
        remote's status names this operator and every second after, so a remote that starts
        (or restarts) later binds to this operator within a second."""
        assert self.instance_epoch is not None
        self._pub_ctl.put(
            encode_message(SessionStart(self._session, ROLE_OPERATOR, self.instance_epoch))
        )

    def leave(self) -> None:
        """The explicit leave: the remote releases its binding (and holds the robot)."""
        if self.instance_epoch is not None:
            with contextlib.suppress(Exception):
                self._pub_ctl.put(
                    encode_message(
                        SessionStop(self._session, ROLE_OPERATOR, "shutdown", self.instance_epoch)
                    )
                )

    def control(self, now_ns: int, ticks: int, period_stats: PeriodStats | None) -> None:
        """Once per tick, after the tick's work: note the loop period; by counting ticks,
        clock probes, announcements, heartbeats with a status."""
        prev = self._prev_tick_ns
        if prev is not None and now_ns - prev > self._period_max_ns:
            self._period_max_ns = now_ns - prev
        self._prev_tick_ns = now_ns
        probe_every = self._probe_every
        if ticks % probe_every == 1 or probe_every == 1:
            self._probe_id = (self._probe_id + 1) & 0xFFFFFFFF
            self._probes[self._probe_id] = now_ns
            if len(self._probes) > PROBES_KEPT:
                self._probes.pop(next(iter(self._probes)))
            self._pub_ctl.put(encode_message(ClockProbe(self._probe_id, now_ns)))
            self._counters["clock_probes"] += 1
        every = ANNOUNCE_EVERY_TICKS if self.bound_here else ANNOUNCE_UNBOUND_TICKS
        if ticks % every == 0:
            self.announce()
        if ticks % self._heartbeat_every == 0:
            self._hb_seq = (self._hb_seq + 1) & 0xFFFFFFFF
            self._pub_ctl.put(
                encode_message(Heartbeat(ROLE_OPERATOR, self._hb_seq, now_ns, self.state.value))
            )
            self._publish_status(now_ns, period_stats)

    def _publish_status(self, now_ns: int, period_stats: PeriodStats | None) -> None:
        """Overload figures for the remote (and its log/view): missed deadlines, the longest
        period since the last status, jitter-buffer skipped/late/lost; the state as text."""
        js = self._jitter.stats()
        values = overload_values(
            period_stats,
            self._period_max_ns,
            skipped=js.skipped,
            late=js.late,
            lost=js.lost,
        )
        self._period_max_ns = 0
        self._pub_status.put(
            encode_message(Status(ROLE_OPERATOR, now_ns, {}, values, self.state.value))
        )
        self._counters["status_sent"] += 1
        if self._view is not None:
            self._view.status(values, now_ns)

    # -- the remote ----------------------------------------------------------------------

    def drain(self, now_ns: int) -> None:
        """The remote's status, then its control messages (clock replies, announcements)."""
        self._drain_status(now_ns)
        c = self._counters
        for rec in self._control.drain():
            msg = decode_counted(rec.payload, c)
            if msg is None:
                continue
            if isinstance(msg, ClockReply):
                t1 = self._probes.pop(msg.probe_id, None)
                if t1 is not None and t1 == msg.t1_ns:
                    c["clock_replies"] += 1
                    self._clock.add(msg.t1_ns, msg.t2_ns, msg.t3_ns, rec.arrival_ns)
            elif isinstance(msg, SessionStart):
                if msg.session != self._session:
                    c["foreign_dropped"] += 1
                elif msg.role == ROLE_REMOTE:
                    self._remote_announce(msg.epoch, now_ns)
            elif isinstance(msg, SessionStop):
                if msg.role == ROLE_REMOTE and msg.session == self._session:
                    # the bound remote's own stop frees the binding for its successor
                    self._binding.leave(msg.epoch)
            elif isinstance(msg, Heartbeat):
                pass

    def _remote_announce(self, epoch: int, now_ns: int) -> None:
        """A remote's ``SessionStart``: bind, refresh, accept a restart, or reject a second
        (or forged) remote while the bound one is alive: it moves nothing in the twin."""
        had = self._epoch
        res = self._binding.announce(epoch, now_ns)
        if res is Announce.REFRESHED:
            return
        if res is Announce.REJECTED:
            self._counters["remotes_rejected"] += 1
            if epoch not in self._rejected_epochs:
                if len(self._rejected_epochs) >= REJECTED_EPOCHS_KEPT:
                    self._rejected_epochs.clear()
                self._rejected_epochs.add(epoch)
                log.warning("a second remote announced itself in this session: rejected")
                if self._view is not None:
                    self._view.event("second remote rejected", now_ns, "WARN")
            return
        # a restarted remote (the old one silent, or gone with a SessionStop)?
        restarted = had is not None and epoch != had
        if restarted:
            self._counters["remote_restarts"] += 1
        self._on_bound(restarted, now_ns)
        self._epoch = epoch

    def _drain_status(self, now_ns: int) -> None:
        for rec in self._status.drain():
            msg = decode_expected(rec.payload, Status, self._counters)
            if msg is None:
                continue
            self._counters["status_messages"] += 1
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
                    self._counters["rejected_by_remote"] += 1
                if self._view is not None:
                    self._view.event(text, now_ns, "WARN" if elsewhere else "INFO")

    def monitor_flags(self, intervening: bool, holding: bool, now_ns: int) -> None:
        """A remote sample's monitor flags differ from the last ones: follow them."""
        if intervening != self.monitor_intervening:
            self.monitor_intervening = intervening
            if intervening:
                self._counters["monitor_interventions"] += 1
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

    # -- the state -----------------------------------------------------------------------

    def update_state(self, now_ns: int, last_remote_ns: int | None) -> State:
        """The state after this tick's input (``last_remote_ns``: the arrival of the last
        remote sample taken); a change is logged and sent to the view."""
        old = self.state
        twin = self._twin
        if twin.scene_version is None and not twin.objects:
            new = State.WAITING
        else:
            silent = last_remote_ns is None or now_ns - last_remote_ns > self._alarm_timeout_ns
            # a remote following another operator (this one restarted, until the remote's
            # takeover; or a second one) is not steered by this one: not "running" (finding 7)
            if silent or self.bound_elsewhere:
                if old is not State.ALARM:
                    self._counters["alarms"] += 1
                new = State.ALARM
            else:
                new = State.RUNNING
        if new is not old:
            self.state = new
            self._state_changed(old, now_ns)
        return new

    def _state_changed(self, old: State, now_ns: int) -> None:
        if self.state is State.ALARM and self.bound_elsewhere:
            text = "ALARM: the remote follows another operator"
            log.warning("%s", text)
        elif self.state is State.ALARM:
            log.warning("ALARM: no remote kinematics for %.0f ms", self._config.alarm_timeout_ms)
            text = "ALARM: remote silent"
        elif old is State.ALARM:
            log.info("alarm over: remote kinematics resumed")
            text = "alarm over"
        else:
            return
        if self._view is not None:
            self._view.event(text, now_ns, "WARN" if self.state is State.ALARM else "INFO")
