"""Kernel ``tc netem`` commands equivalent to a profile, for deployments whose kernel has it.

``commands(profile, dev, side="a")`` returns shell lines. On side A's interface (the operator
machine, or the operator container's veth) egress is ``a_to_b`` and ingress ``b_to_a``;
on side B it is the other way round. Ingress is shaped by redirecting it to an ``ifb``
device with a ``matchall`` filter and putting netem on that device's root.

What netem cannot express is stated in ``#`` comments next to how it is approximated:

* size-dependent delay ``a + b·bytes``: netem has one delay for all sizes; the delay at
  ``size_bytes`` (default 64 B) is used;
* jitter correlation: netem's correlation shrinks the variance (ours is a copula that keeps
  the distribution); the same percentage is passed;
* empirical tables: need a ``.dist`` file in ``/usr/lib/tc`` (``maketable``); approximated
  by ``normal`` unless ``table_name`` names the installed table;
* Mahimahi traces: approximated by a ``rate`` equal to the trace's mean capacity;
* delay traces: approximated by their mean and standard deviation (``normal``);
* the PDU session (idle release, set-up delay): not expressible, omitted;
* order: netem keeps order only when a ``rate`` is set (a packet is then sent no earlier
  than the last one queued, plus its transmission time: our ``keep_order``); without a rate
  its jitter reorders, as ours does without ``keep_order``. So a ``keep_order`` direction
  without a bottleneck (the in-order 5G profiles) gets ``rate 10gbit``, which costs 1.1 µs
  per 1400 B; a direction with a rate but without ``keep_order`` (``lan``, ``lossy-*``,
  ``bursty``) is in order under netem although the proxy lets its jitter reorder; the
  ``-reorder`` 5G profiles have no rate, so netem reorders them as the proxy does;
* tails: netem's distribution tables hold 16-bit values in units of σ/8192, so a draw is
  at most ``delay + 4 σ``; our Pareto tails run on (or to ``max_ms``);
* ``queue_limit_bytes``: netem limits packets only (``limit``).
"""

from __future__ import annotations

import statistics
from typing import Literal

from netem.config import (
    BernoulliLoss,
    DirectionConfig,
    FourStateLoss,
    GilbertElliottLoss,
    Profile,
)
from netem.delay import read_delay_trace
from netem.rate import MTU_BYTES, load_mahimahi

Side = Literal["a", "b"]
Which = Literal["both", "egress", "ingress"]
KEEP_ORDER_RATE_BIT_S = 10e9  # a rate far above any link here: only for netem's ordering
NETEM_TABLE_MAX_SIGMA = 32767 / 8192  # netem's tables are s16 in units of σ / 8192


def _num(x: float) -> str:
    return f"{x:.6g}"


def netem_args(
    d: DirectionConfig, *, size_bytes: int = 64, seed: int | None = None
) -> tuple[str, list[str]]:
    """The ``netem …`` argument string for one direction, and comments on approximations."""
    notes: list[str] = []
    args: list[str] = []
    delay_ms = d.base_delay_ms + d.per_byte_delay_us * size_bytes / 1000.0
    if d.per_byte_delay_us:
        notes.append(
            f"size-dependent delay {d.base_delay_ms:g} ms + {d.per_byte_delay_us:g} µs/B "
            f"cannot be expressed: using the delay at {size_bytes} B ({delay_ms:.4g} ms)"
        )
    jitter_ms = d.jitter.jitter_ms
    dist = d.jitter.distribution
    if d.delay_trace is not None:
        dt = d.delay_trace
        trace = list(dt.delays_ms) if dt.delays_ms is not None else None
        if trace is None:
            assert dt.path is not None
            trace = read_delay_trace(dt.path).rows_ms
        mean = statistics.fmean(trace)
        sd = statistics.pstdev(trace)
        notes.append(
            f"a delay trace cannot be replayed by netem: approximated by its mean {mean:.4g} ms "
            f"and σ {sd:.4g} ms (normal)"
        )
        delay_ms += mean
        jitter_ms = (jitter_ms**2 + sd**2) ** 0.5
        dist = "normal"
    if delay_ms > 0 or jitter_ms > 0:
        args += ["delay", f"{_num(delay_ms)}ms"]
        if jitter_ms > 0:
            args.append(f"{_num(jitter_ms)}ms")
            if d.jitter.correlation_pct:
                args.append(f"{_num(d.jitter.correlation_pct)}%")
                notes.append(
                    "netem's jitter correlation also shrinks the spread (ours keeps the "
                    "distribution): expect a narrower delay distribution"
                )
            if dist == "table":
                notes.append(
                    "an empirical delay table needs a .dist file in /usr/lib/tc (see "
                    "iproute2's maketable); approximated by 'normal'"
                )
                args += ["distribution", "normal"]
            elif dist != "uniform":
                args += ["distribution", dist]
            if dist in ("pareto", "paretonormal"):
                ours = (
                    "unbounded" if d.jitter.max_ms is None else f"clipped at {d.jitter.max_ms:g} ms"
                )
                notes.append(
                    f"netem draws at most delay + {NETEM_TABLE_MAX_SIGMA:.0f} σ "
                    f"(+{NETEM_TABLE_MAX_SIGMA * jitter_ms:.3g} ms) from its {dist} table, "
                    f"our jitter is {ours}: expect a shorter tail"
                )
    loss = d.loss
    if isinstance(loss, BernoulliLoss) and loss.loss_pct > 0:
        args += ["loss", "random", f"{_num(loss.loss_pct)}%"]
    elif isinstance(loss, GilbertElliottLoss):
        args += [
            "loss",
            "gemodel",
            f"{_num(loss.p_pct)}%",
            f"{_num(loss.r_pct)}%",
            f"{_num(loss.bad_loss_pct)}%",  # netem's 1-h: loss probability in the bad state
            f"{_num(loss.good_loss_pct)}%",  # netem's 1-k: loss probability in the good state
        ]
    elif isinstance(loss, FourStateLoss):
        args += ["loss", "state"] + [
            f"{_num(v)}%"
            for v in (loss.p13_pct, loss.p31_pct, loss.p32_pct, loss.p23_pct, loss.p14_pct)
        ]
    if d.duplicate_pct:
        args += ["duplicate", f"{_num(d.duplicate_pct)}%"]
    if d.reorder_pct:
        args += ["reorder", f"{_num(d.reorder_pct)}%"]
        if delay_ms <= 0:
            notes.append("netem reorders only delayed packets: reorder has no effect without delay")
    limit: int | None = None
    bottleneck = d.rate is not None or d.mahimahi is not None
    if d.keep_order and not bottleneck and jitter_ms > 0:
        args += ["rate", f"{round(KEEP_ORDER_RATE_BIT_S)}bit"]
        per_1400_us = 1400 * 8e6 / KEEP_ORDER_RATE_BIT_S
        notes.append(
            f"keep_order: netem keeps order only with a rate set; rate "
            f"{KEEP_ORDER_RATE_BIT_S / 1e9:g}gbit is added for that (+{per_1400_us:.2g} µs per "
            "1400 B); with netem's shorter tail packets wait less behind slow ones than in "
            "the proxy: expect a slightly lower mean delay"
        )
    elif not d.keep_order and bottleneck and jitter_ms > 0:
        notes.append(
            "netem keeps order when a rate is set: its jitter will not reorder packets, "
            "the proxy's does (this direction has no keep_order)"
        )
    if d.rate is not None:
        args += ["rate", f"{round(d.rate.rate_bit_s)}bit"]
        if d.rate.overhead_bytes:
            args += ["packetoverhead", str(d.rate.overhead_bytes)]
        limit = d.rate.queue_limit_packets
        if d.rate.queue_limit_bytes is not None:
            notes.append(
                f"queue_limit_bytes {d.rate.queue_limit_bytes} cannot be expressed: netem "
                "limits packets only"
            )
    elif d.mahimahi is not None:
        ops = load_mahimahi(d.mahimahi)
        mean_bit_s = len(ops) * MTU_BYTES * 8 / (ops[-1] / 1000.0)
        args += ["rate", f"{round(mean_bit_s)}bit"]
        limit = d.mahimahi.queue_limit_packets
        notes.append(
            "a Mahimahi trace cannot be replayed by netem: approximated by its mean capacity "
            f"{mean_bit_s / 1e6:.4g} Mbit/s (the capacity's variation is lost)"
        )
    if limit is not None:
        args += ["limit", str(limit)]
    if d.pdu_session is not None:
        notes.append(
            f"the 5G PDU session (released after {d.pdu_session.idle_release_ms:g} ms idle, "
            f"{d.pdu_session.setup_delay_ms:g} ms set-up) cannot be expressed: omitted"
        )
    if seed is not None and args:
        args += ["seed", str(seed)]
    return " ".join(args), notes


def commands(
    profile: Profile,
    dev: str,
    *,
    side: Side = "a",
    which: Which = "both",
    ifb: str = "ifb0",
    size_bytes: int = 64,
    seed: int | None = None,
) -> list[str]:
    """Shell lines (commands and ``#`` comments) applying ``profile`` on ``dev``."""
    egress, ingress = (
        (profile.a_to_b, profile.b_to_a) if side == "a" else (profile.b_to_a, profile.a_to_b)
    )
    eg_name, in_name = ("a_to_b", "b_to_a") if side == "a" else ("b_to_a", "a_to_b")
    out = [
        f"# teleop-netem tc: profile {profile.name} v{profile.version} on {dev} (side {side.upper()})",
        f"# egress of {dev} = {eg_name}, ingress of {dev} = {in_name} (via {ifb})",
        f"tc qdisc del dev {dev} root 2>/dev/null || true",
    ]
    if which in ("both", "egress"):
        args, notes = netem_args(egress, size_bytes=size_bytes, seed=seed)
        out += [f"# {eg_name}: {n}" for n in notes]
        if args:
            out.append(f"tc qdisc add dev {dev} root netem {args}")
        else:
            out.append(f"# {eg_name}: no impairment, no qdisc needed")
    if which in ("both", "ingress"):
        args, notes = netem_args(ingress, size_bytes=size_bytes, seed=seed)
        out += [f"# {in_name}: {n}" for n in notes]
        out.append(f"tc qdisc del dev {dev} ingress 2>/dev/null || true")
        if args:
            out += [
                f"ip link show {ifb} >/dev/null 2>&1 || ip link add {ifb} type ifb",
                f"ip link set {ifb} up",
                f"tc qdisc add dev {dev} handle ffff: ingress",
                f"tc filter add dev {dev} parent ffff: matchall action mirred egress redirect dev {ifb}",
                f"tc qdisc del dev {ifb} root 2>/dev/null || true",
                f"tc qdisc add dev {ifb} root netem {args}",
            ]
        else:
            out.append(f"# {in_name}: no impairment, no qdisc needed")
    return out
