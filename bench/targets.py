"""The demo's targets, defined once: the figures ``teleop-bench demo`` must meet.

A :class:`Target` names a figure (a key of the mapping :func:`demo_figures` builds from a
run), a comparison and a bound; a bound is either a constant or ``factor × base figure +
limit`` (the echo RTT against the clock probes' RTT, loop B against its physical parts, the
force peak against the force mean). :func:`evaluate` marks each target PASS or FAIL. A
figure that is missing (None or NaN), or whose base figure is, is a FAIL, never a pass.

The table (:data:`DEMO_TARGETS`):

- both loop rates ≥ 995 Hz (≥ 990 Hz with background load, :func:`demo_targets`);
- the robot controller's measured rate ≥ 95 % of its nominal rate (250 Hz);
- echo RTT p50 ≤ clock-probe RTT + 3 ms;
- loop B p50 ≤ its physical parts + 2 ms: the link RTT as the clock probes measure it, both
  jitter buffers' target delays and one robot-controller period;
- jitter buffer late + lost ≤ 1 % of the kinematic samples received, on each side;
- drawing: coverage within 2 mm ≥ 95 %, max error ≤ 3 mm, false contact ≤ 5 mm, force peak
  ≤ 1.5 × force mean;
- CPU of each daemon (and its children) ≤ 50 % of one core on average over the run;
- tick (step duration) p50 / p99: remote ≤ 150 / 400 µs, operator ≤ 100 / 300 µs.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np

from shared.wire.kinematic import KIND_OPERATOR, KIND_REMOTE

Figures = Mapping[str, float | None]

RATE_HZ = 995.0
LOADED_RATE_HZ = 990.0  # the rate bound while --background-load keeps cores busy
RATE_TARGETS = ("operator_rate", "remote_rate")
# the robot controller (250 Hz, in the stage process by default) at ≥ 95 % of its rate: below
# that its ticks are being lost to CPU starvation (the robot then lags its commands or holds)
CONTROLLER_RATE_FRACTION = 0.95


@dataclass(frozen=True, slots=True)
class Target:
    """``figures[figure] op bound`` with ``bound = factor * figures[base] + limit`` (or
    ``limit`` alone when ``base`` is None)."""

    name: str
    what: str
    figure: str
    op: Literal[">=", "<="]
    limit: float
    unit: str
    base: str | None = None
    factor: float = 1.0

    def bound(self, figures: Figures) -> float | None:
        """The bound for these figures; None when the base figure is missing."""
        if self.base is None:
            return self.limit
        b = finite(figures.get(self.base))
        return None if b is None else self.factor * b + self.limit

    def rule(self) -> str:
        """The bound as written in the issue, e.g. ``≤ clock_probe_rtt_ms + 3``."""
        sign = "≥" if self.op == ">=" else "≤"
        if self.base is None:
            return f"{sign} {self.limit:g} {self.unit}".rstrip()
        scaled = self.base if self.factor == 1.0 else f"{self.factor:g} × {self.base}"
        return f"{sign} {scaled}" + (f" + {self.limit:g} {self.unit}" if self.limit else "")


@dataclass(frozen=True, slots=True)
class Verdict:
    target: Target
    value: float | None
    bound: float | None
    passed: bool

    def as_dict(self) -> dict[str, Any]:
        t = self.target
        return {
            "name": t.name,
            "what": t.what,
            "figure": t.figure,
            "value": self.value,
            "op": t.op,
            "bound": self.bound,
            "rule": t.rule(),
            "unit": t.unit,
            "passed": self.passed,
        }


DEMO_TARGETS: tuple[Target, ...] = (
    Target("operator_rate", "operator loop rate", "operator_rate_hz", ">=", RATE_HZ, "Hz"),
    Target("remote_rate", "remote loop rate", "remote_rate_hz", ">=", RATE_HZ, "Hz"),
    Target(
        "echo_rtt",
        "echo RTT p50 (vs clock-probe RTT)",
        "rtt_echo_p50_ms",
        "<=",
        3.0,
        "ms",
        base="clock_probe_rtt_ms",
    ),
    Target(
        "loop_b",
        "loop B p50 (vs its physical parts)",
        "loop_b_p50_ms",
        "<=",
        2.0,
        "ms",
        base="loop_b_physical_ms",
    ),
    Target(
        "operator_late_lost",
        "operator jitter buffer late + lost",
        "operator_late_lost_pct",
        "<=",
        1.0,
        "%",
    ),
    Target(
        "remote_late_lost",
        "remote jitter buffer late + lost",
        "remote_late_lost_pct",
        "<=",
        1.0,
        "%",
    ),
    Target(
        "controller_rate",
        "robot controller rate (vs nominal)",
        "controller_rate_hz",
        ">=",
        0.0,
        "Hz",
        base="controller_hz",
        factor=CONTROLLER_RATE_FRACTION,
    ),
    Target("coverage", "drawing coverage within 2 mm", "coverage_2mm_pct", ">=", 95.0, "%"),
    Target("max_error", "drawing max error", "max_error_mm", "<=", 3.0, "mm"),
    Target("false_contact", "false contact", "false_contact_mm", "<=", 5.0, "mm"),
    Target(
        "force_peak",
        "force peak (vs force mean)",
        "force_peak_n",
        "<=",
        0.0,
        "N",
        base="force_mean_n",
        factor=1.5,
    ),
    Target(
        "remote_rx_p99",
        "receive latency p99, operator → remote",
        "remote_rx_p99_ms",
        "<=",
        1.0,
        "ms",
    ),
    Target(
        "operator_rx_p99",
        "receive latency p99, remote → operator",
        "operator_rx_p99_ms",
        "<=",
        1.0,
        "ms",
    ),
    Target("operator_cpu", "operator CPU (one core)", "operator_cpu_pct", "<=", 50.0, "%"),
    Target("remote_cpu", "remote CPU (one core)", "remote_cpu_pct", "<=", 50.0, "%"),
    Target("remote_tick_p50", "remote tick p50", "remote_tick_p50_us", "<=", 150.0, "µs"),
    Target("remote_tick_p99", "remote tick p99", "remote_tick_p99_us", "<=", 400.0, "µs"),
    Target("operator_tick_p50", "operator tick p50", "operator_tick_p50_us", "<=", 100.0, "µs"),
    Target("operator_tick_p99", "operator tick p99", "operator_tick_p99_us", "<=", 300.0, "µs"),
)


def demo_targets(background_load: int = 0) -> tuple[Target, ...]:
    """:data:`DEMO_TARGETS`, with the rate bound lowered to :data:`LOADED_RATE_HZ` when
    ``background_load`` processes keep cores busy."""
    if background_load <= 0:
        return DEMO_TARGETS
    return tuple(
        replace(t, limit=LOADED_RATE_HZ) if t.name in RATE_TARGETS else t for t in DEMO_TARGETS
    )


def finite(value: Any) -> float | None:
    """``value`` as a float, or None when it is missing, not a number or not finite."""
    if value is None or isinstance(value, bool):
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def evaluate(targets: Iterable[Target], figures: Figures) -> list[Verdict]:
    """Each target against ``figures``; a missing figure or bound fails."""
    out = []
    for t in targets:
        value = finite(figures.get(t.figure))
        bound = t.bound(figures)
        if value is None or bound is None:
            ok = False
        else:
            ok = value >= bound if t.op == ">=" else value <= bound
        out.append(Verdict(t, value, bound, ok))
    return out


def all_passed(verdicts: Sequence[Verdict]) -> bool:
    """True when every target passed (and there was at least one)."""
    return bool(verdicts) and all(v.passed for v in verdicts)


def exit_code(verdicts: Sequence[Verdict]) -> int:
    """0 when every target passed, else 1."""
    return 0 if all_passed(verdicts) else 1


def _num(v: float | None, unit: str) -> str:
    if v is None:
        return "missing"
    nd = 1 if abs(v) >= 100 else 2
    return f"{v:.{nd}f} {unit}".rstrip()


def table_lines(verdicts: Sequence[Verdict], figures: Figures | None = None) -> list[str]:
    """One line per target: PASS/FAIL, what, the measured figure, the bound and its rule."""
    lines = []
    for v in verdicts:
        t = v.target
        rule = t.rule()
        if t.base is not None:
            base = None if figures is None else finite(figures.get(t.base))
            rule += f"; {t.base} = {_num(base, t.unit)}"
        lines.append(
            f"  {'PASS' if v.passed else 'FAIL'}  {t.what:<38s} {_num(v.value, t.unit):>12s}"
            f"   bound {_num(v.bound, t.unit):>12s}  ({rule})"
        )
    failed = [v.target.name for v in verdicts if not v.passed]
    lines.append(
        f"  {len(verdicts) - len(failed)} of {len(verdicts)} targets met"
        + (f"; FAIL: {', '.join(failed)}" if failed else "")
    )
    return lines


# ---------------------------------------------------------------------------- figures


def _late_lost_pct(stats: Mapping[str, Any]) -> float | None:
    js = stats.get("jitter") or {}
    received = finite((stats.get("counters") or {}).get("kin_received"))
    late, lost = finite(js.get("late")), finite(js.get("lost"))
    if received is None or late is None or lost is None or received <= 0:
        return None
    return 100.0 * (late + lost) / received


def _target_delay_ms(stats: Mapping[str, Any]) -> float | None:
    """The jitter buffer's typical target over the run (its median; older stats JSONs have
    only the value at the end, which an adaptive target can leave far from the typical)."""
    js = stats.get("jitter") or {}
    ms = finite(js.get("target_delay_p50_ms"))
    if ms is not None:
        return ms
    ns = finite(js.get("target_delay_p50_ns"))
    if ns:
        return ns / 1e6
    ms = finite(js.get("target_delay_ms"))
    if ms is not None:
        return ms
    ns = finite(js.get("target_delay_ns"))
    return None if ns is None else ns / 1e6


def _sum(*parts: float | None) -> float | None:
    if any(p is None for p in parts):
        return None
    return float(sum(p for p in parts if p is not None))


def receive_latency_ms(
    tap: Mapping[str, Any] | None, direction: str, kind: int, stats: Mapping[str, Any]
) -> np.ndarray:
    """Per kinematic sample, the daemon's arrival stamp minus the moment the emulator handed
    the datagram to the socket (ms; one host, one monotonic clock): the emulator's tap rows of
    ``direction`` and ``kind`` joined with the receiver's ``arrivals`` by sequence number
    (the last hand-off of a seq, if the sender restarted and sent it twice)."""
    rows = (tap or {}).get(direction) or {}
    arrivals = stats.get("arrivals") or {}
    sent = {
        int(q): int(t)
        for k, q, t in zip(
            rows.get("kind", ()), rows.get("seq", ()), rows.get("sent_ns", ()), strict=True
        )
        if int(k) == kind
    }
    out = [
        (int(a) - sent[int(q)]) / 1e6
        for q, a in zip(arrivals.get("seq", ()), arrivals.get("arrival_ns", ()), strict=True)
        if int(q) in sent
    ]
    return np.asarray(out, dtype=float)


def _p99(values: np.ndarray) -> float | None:
    return float(np.percentile(values, 99)) if values.size else None


def demo_figures(
    operator_stats: Mapping[str, Any],
    remote_stats: Mapping[str, Any],
    score: Mapping[str, Any],
    loops: Mapping[str, Any],
    cpu_pct: Mapping[str, float | None],
    tap: Mapping[str, Any] | None = None,
) -> dict[str, float | None]:
    """The figures the targets read, from the daemons' stats JSONs, the drawing score,
    :func:`bench.loops.analyse` metrics and the CPU meter (``{"operator": %, "remote": %,
    …}``); a figure the run did not produce is None."""
    op_p = operator_stats.get("period") or {}
    rem_p = remote_stats.get("period") or {}
    clock = operator_stats.get("clock") or {}
    probe_rtt = finite(clock.get("probe_rtt_ms")) if clock.get("has_estimate", True) else None
    hz = finite(remote_stats.get("controller_hz"))
    controller_ms = 1e3 / hz if hz else None
    op_target, rem_target = _target_delay_ms(operator_stats), _target_delay_ms(remote_stats)
    figures: dict[str, float | None] = {
        "operator_rate_hz": finite(op_p.get("rate_hz")),
        "remote_rate_hz": finite(rem_p.get("rate_hz")),
        "rtt_echo_p50_ms": finite((operator_stats.get("rtt_echo_ms") or {}).get("p50")),
        "clock_probe_rtt_ms": probe_rtt,
        "loop_b_p50_ms": finite(loops.get("loop_b_p50_ms")),
        "operator_jitter_target_ms": op_target,
        "remote_jitter_target_ms": rem_target,
        "controller_period_ms": controller_ms,
        "controller_hz": hz,
        "controller_rate_hz": finite(remote_stats.get("controller_rate_hz")),
        "loop_b_physical_ms": _sum(probe_rtt, op_target, rem_target, controller_ms),
        "operator_late_lost_pct": _late_lost_pct(operator_stats),
        "remote_late_lost_pct": _late_lost_pct(remote_stats),
        "operator_tick_p50_us": finite(op_p.get("step_p50_us")),
        "operator_tick_p99_us": finite(op_p.get("step_p99_us")),
        "remote_tick_p50_us": finite(rem_p.get("step_p50_us")),
        "remote_tick_p99_us": finite(rem_p.get("step_p99_us")),
        "remote_rx_p99_ms": _p99(receive_latency_ms(tap, "a_to_b", KIND_OPERATOR, remote_stats)),
        "operator_rx_p99_ms": _p99(receive_latency_ms(tap, "b_to_a", KIND_REMOTE, operator_stats)),
    }
    for key in (
        "coverage_2mm_pct",
        "max_error_mm",
        "false_contact_mm",
        "force_peak_n",
        "force_mean_n",
    ):
        figures[key] = finite(score.get(key))
    for who, pct in cpu_pct.items():
        figures[f"{who}_cpu_pct"] = finite(pct)
    return figures
