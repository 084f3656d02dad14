"""The operator's Rerun view hand-off: what the core gives an optional
:class:`shared.viz.VizSink` (spec 01, loop D is the screen's budget, not this process's).

Every ``viz_interval_ms`` the core hands it the twin poses, the device point (green, labelled),
the proxy (yellow) and the force arrow from the proxy (magenta, 2 cm per N; the sink's
``MARKER_COLORS``) (:meth:`OperatorView.frame`), scalars every fifth frame (100 ms at the default
20 ms), geometry when the twin's bodies change, ink and pen-up as they happen, alarm and
monitor events and the overload figures of each Status the operator sends. The sink only
stores them (slot stores, never blocking the tick); its own thread logs.
"""

from __future__ import annotations

from operator_daemon.devices import DeviceState
from operator_daemon.frames import Vec3
from operator_daemon.rendering import RenderResult
from operator_daemon.twin import Twin
from operator_daemon.updater import ModelUpdater
from shared.clock import ClockFilter, RttEstimator
from shared.jitter import JitterBuffer
from shared.viz import VizSink
from shared.wire.kinematic import RemoteSample

DOMAIN = "operator"
FORCE_ARROW_M_PER_N = 0.02  # the view draws 1 N as a 2 cm arrow
SCALARS_EVERY_FRAMES = 5


class OperatorView:
    """The operator domain drawn into ``viz`` (module doc); the figures are read from the
    core's own objects, shared, never copied."""

    def __init__(
        self,
        viz: VizSink,
        every_ticks: int,
        twin: Twin,
        counters: dict[str, int],
        clock: ClockFilter,
        rtt: RttEstimator,
        jitter: JitterBuffer[RemoteSample],
        updater: ModelUpdater,
    ) -> None:
        self.viz = viz
        self._scalars_every = SCALARS_EVERY_FRAMES * every_ticks
        self._twin = twin
        self._counters = counters
        self._clock = clock
        self._rtt = rtt
        self._jitter = jitter
        self._updater = updater
        self._generation = -1
        self._bodies: dict[int, int] = {}
        self.pen_down = False

    def event(self, text: str, now_ns: int, level: str = "INFO") -> None:
        self.viz.event(DOMAIN, text, now_ns, level)

    def ink(self, point_m: Vec3, now_ns: int, object_id: int) -> None:
        """One virtual-ink point, in the board's frame."""
        self.viz.ink(DOMAIN, point_m, now_ns, object_id=object_id)
        self.pen_down = True

    def pen_up(self, now_ns: int, board_id: int | None) -> None:
        """The proxy left the board: end the stroke."""
        self.pen_down = False
        if board_id is not None:
            self.viz.pen_up(DOMAIN, now_ns, object_id=board_id)

    def status(self, values: dict[str, float], now_ns: int) -> None:
        """The overload figures of a Status the operator sent."""
        viz = self.viz
        viz.scalar("operator/loop_period_ms", values["loop_period_max_ms"], now_ns)
        for name in ("loop_missed", "kin_skipped", "kin_late"):
            viz.scalar(f"operator/{name}", values[name], now_ns)

    def frame(
        self,
        now_ns: int,
        ticks: int,
        state: DeviceState,
        result: RenderResult,
        force: Vec3,
        oneway_ns: int | None,
    ) -> None:
        """Hand the view the latest poses and points (slot stores only) and, every 100 ms,
        the scalars."""
        viz = self.viz
        twin = self._twin
        if self._generation != twin.generation:
            self._generation = twin.generation
            bodies = {o.object_id: o.body_id for o in twin.objects.values()}
            for oid in self._bodies.keys() - bodies.keys():
                viz.remove_object(DOMAIN, oid, now_ns)
            for oid, body in bodies.items():
                if self._bodies.get(oid) != body:
                    viz.object_geometry(DOMAIN, oid, twin.objects[oid].geometry, now_ns)
            self._bodies = bodies
        for o in twin.objects.values():
            viz.object_pose(DOMAIN, o.object_id, o.name, o.position_m, o.orientation_xyzw, now_ns)
        proxy = result.proxy_m
        viz.point("operator/device", state.position_m, now_ns)
        viz.point("operator/proxy", proxy, now_ns, radius_m=0.004)
        # from the proxy, on the surface: from the device point, inside the board in contact,
        # the board hid the arrow's foot
        k = FORCE_ARROW_M_PER_N
        viz.arrow("operator/force", proxy, (force[0] * k, force[1] * k, force[2] * k), now_ns)
        if ticks % self._scalars_every != 0:
            return
        c = self._counters
        clock = self._clock
        js = self._jitter.stats()
        srtt = self._rtt.srtt_ns if self._rtt.count else clock.delay_ns
        viz.scalar("operator/rtt_ms", srtt / 1e6, now_ns)
        if oneway_ns is not None:
            viz.scalar("operator/oneway_delay_ms", oneway_ns / 1e6, now_ns)
        if clock.has_estimate:
            viz.scalar("operator/clock_offset_ms", clock.offset_ns / 1e6, now_ns)
        viz.scalar("operator/jitter_depth_ms", js.effective_delay_ns / 1e6, now_ns)
        viz.scalar("operator/jitter_target_ms", js.target_delay_ns / 1e6, now_ns)
        total = c["remote_samples"] + js.lost  # lost: seqs that never arrived
        viz.scalar("operator/loss_pct", 100.0 * js.lost / total if total else 0.0, now_ns)
        errs = self._updater.errors()
        if errs:
            worst = max(e.position_error_m for e in errs.values())
            viz.scalar("operator/twin_error_mm", worst * 1e3, now_ns)
