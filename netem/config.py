"""Configuration of one direction of an emulated link (frozen pydantic, units in field names).

A :class:`DirectionConfig` describes everything that happens to a packet travelling one way,
in pipeline order::

    PDU session (5G) → loss → duplication → bottleneck (rate limit or Mahimahi trace,
    bounded drop-tail queue) → propagation delay (base + a·bytes + jitter, or a delay trace)
    → reordering (a reordered packet skips the propagation delay)

A :class:`Profile` pairs two directions: ``a_to_b`` (operator → remote, the 5G *uplink* when
the operator end is on 5G) and ``b_to_a`` (remote → operator, the *downlink*).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, model_validator

from shared.config import Frozen

Pct = Annotated[float, Field(ge=0.0, le=100.0)]


class JitterConfig(Frozen):
    """Random variation added to the base delay.

    Every distribution except ``uniform`` is standardised to zero mean and standard
    deviation ``jitter_ms`` (as netem's tables are in units of sigma), so the mean one-way
    delay stays ``base_delay_ms`` (plus the size term) unless the sum is clipped at zero.
    ``uniform`` follows netem: uniform in ``[-jitter_ms, +jitter_ms]``.

    ``correlation_pct`` correlates successive draws through a Gaussian AR(1) copula, which
    keeps the marginal distribution exact (netem's own correlation shrinks the variance).

    ``max_ms`` clips a draw to at most that many ms above the mean (None: unbounded). An
    unbounded α = 3 Pareto now and then draws hundreds of ms; on an in-order link
    (``keep_order``) every packet behind such a draw waits for it, so the mean delay would
    hinge on a few draws. A clip far in the tail leaves p99 as it is and the mean nearly so.
    """

    jitter_ms: float = Field(default=0.0, ge=0.0)
    distribution: Literal["uniform", "normal", "pareto", "paretonormal", "table"] = "normal"
    correlation_pct: Pct = 0.0
    pareto_shape: float = Field(default=3.0, gt=2.0, description="tail index α (> 2: finite σ)")
    table: tuple[float, ...] | None = Field(
        default=None, description="empirical samples (any unit; standardised to σ = 1)"
    )
    table_file: Path | None = Field(
        default=None,
        description="file of empirical samples, whitespace separated, '#' comments; "
        "a netem .dist file (integers scaled by 8192) also works",
    )
    max_ms: float | None = Field(
        default=None, gt=0.0, description="a draw is at most this many ms above the mean"
    )

    @model_validator(mode="after")
    def _check_table(self) -> JitterConfig:
        if self.distribution == "table" and self.table is None and self.table_file is None:
            raise ValueError("distribution 'table' needs 'table' or 'table_file'")
        if self.table is not None and len(self.table) < 2:
            raise ValueError(f"table needs at least 2 samples, got {len(self.table)}")
        return self


class NoLoss(Frozen):
    model: Literal["none"] = "none"


class BernoulliLoss(Frozen):
    """Independent loss with probability ``loss_pct``."""

    model: Literal["bernoulli"] = "bernoulli"
    loss_pct: Pct = 0.0


class GilbertElliottLoss(Frozen):
    """Two-state Markov loss (netem ``loss gemodel p r 1-h 1-k``).

    ``p_pct`` = P(good → bad), ``r_pct`` = P(bad → good) per packet; a packet is lost with
    ``bad_loss_pct`` in the bad state and ``good_loss_pct`` in the good state. With the
    defaults (100 %, 0 %) the mean burst length is 1/r and the mean loss p/(p + r).
    """

    model: Literal["gilbert-elliott"] = "gilbert-elliott"
    p_pct: Pct
    r_pct: Annotated[float, Field(gt=0.0, le=100.0)]
    bad_loss_pct: Pct = 100.0
    good_loss_pct: Pct = 0.0


class FourStateLoss(Frozen):
    """netem's 4-state Markov loss (``loss state p13 p31 p32 p23 p14``).

    States: 1 good reception, 2 good reception inside a burst, 3 burst loss, 4 isolated loss.
    """

    model: Literal["4state"] = "4state"
    p13_pct: Pct
    p31_pct: Pct = 100.0
    p32_pct: Pct = 0.0
    p23_pct: Pct = 0.0
    p14_pct: Pct = 0.0

    @model_validator(mode="after")
    def _check_sums(self) -> FourStateLoss:
        if self.p13_pct + self.p14_pct > 100.0:
            raise ValueError(f"p13_pct + p14_pct must be ≤ 100, got {self.p13_pct + self.p14_pct}")
        if self.p31_pct + self.p32_pct > 100.0:
            raise ValueError(f"p31_pct + p32_pct must be ≤ 100, got {self.p31_pct + self.p32_pct}")
        return self


LossConfig = Annotated[
    NoLoss | BernoulliLoss | GilbertElliottLoss | FourStateLoss, Field(discriminator="model")
]


class RateConfig(Frozen):
    """A bottleneck of ``rate_bit_s`` with a bounded drop-tail queue.

    ``overhead_bytes`` is added to every packet's size for the serialisation time (as netem's
    ``rate … packetoverhead``); the queue holds at most ``queue_limit_packets`` packets (and
    ``queue_limit_bytes`` bytes when set), counting the one being serialised.
    """

    rate_bit_s: float = Field(gt=0.0)
    overhead_bytes: int = Field(default=0, ge=0)
    queue_limit_packets: int = Field(default=1000, ge=1)
    queue_limit_bytes: int | None = Field(default=None, ge=1)


class MahimahiTraceConfig(Frozen):
    """Mahimahi trace-driven bottleneck: one delivery opportunity per line, in ms.

    Each opportunity carries 1500 bytes; unused ones are wasted; the trace wraps with a
    period equal to its last timestamp. Either ``path`` (a Mahimahi file) or inline
    ``opportunities_ms``.
    """

    path: Path | None = None
    opportunities_ms: tuple[int, ...] | None = None
    queue_limit_packets: int = Field(default=1000, ge=1)

    @model_validator(mode="after")
    def _one_source(self) -> MahimahiTraceConfig:
        if (self.path is None) == (self.opportunities_ms is None):
            raise ValueError("give exactly one of 'path' and 'opportunities_ms'")
        return self


class DelayTraceConfig(Frozen):
    """Per-packet one-way delay trace (CSV).

    One column ``delay_ms``: packet *i* gets row *i mod n*. Two columns ``time_ms,delay_ms``:
    the delay in force at the packet's send time (step function, wrapping at the last
    ``time_ms``). A header line is optional. Either ``path`` or inline ``delays_ms``.
    """

    path: Path | None = None
    delays_ms: tuple[float, ...] | None = None

    @model_validator(mode="after")
    def _one_source(self) -> DelayTraceConfig:
        if (self.path is None) == (self.delays_ms is None):
            raise ValueError("give exactly one of 'path' and 'delays_ms'")
        return self


class PduSessionConfig(Frozen):
    """5G PDU-session behaviour: released after ``idle_release_ms`` without traffic, the
    next packet (and any behind it) waits ``setup_delay_ms`` for re-establishment.

    Defaults: 10 s idle (the common RRC inactivity timer of commercial networks) and 100 ms
    setup (a service request from idle measured on SA networks is tens to a few hundred ms;
    the published teleoperation study gives no figure). See docs/netem-profiles.md.
    """

    idle_release_ms: float = Field(default=10_000.0, gt=0.0)
    setup_delay_ms: float = Field(default=100.0, ge=0.0)
    start_active: bool = Field(default=True, description="the session exists at time zero")


class DirectionConfig(Frozen):
    """Everything that happens to a packet going one way. All defaults: an ideal wire."""

    base_delay_ms: float = Field(default=0.0, ge=0.0)
    per_byte_delay_us: float = Field(
        default=0.0, ge=0.0, description="size-dependent delay b in a + b·bytes"
    )
    jitter: JitterConfig = JitterConfig()
    loss: LossConfig = NoLoss()
    duplicate_pct: Pct = 0.0
    reorder_pct: Pct = Field(
        default=0.0, description="probability a packet skips the propagation delay"
    )
    keep_order: bool = Field(
        default=False, description="never deliver before an earlier packet (no jitter reorder)"
    )
    rate: RateConfig | None = None
    mahimahi: MahimahiTraceConfig | None = None
    delay_trace: DelayTraceConfig | None = None
    pdu_session: PduSessionConfig | None = None
    tcp_rto_ms: float = Field(
        default=200.0,
        gt=0.0,
        description="byte streams cannot lose data: a 'lost' chunk is retransmitted this much later",
    )
    tcp_loss: Literal["retransmit", "none"] = Field(
        default="retransmit",
        description="what this direction's loss does to byte streams (TCP): 'retransmit' "
        "turns each loss decision into a tcp_rto_ms delay (real TCP on a lossy path); "
        "'none' exempts streams from loss (only datagrams are lost; delay, rate and the "
        "PDU session still apply)",
    )

    @model_validator(mode="after")
    def _one_bottleneck(self) -> DirectionConfig:
        if self.rate is not None and self.mahimahi is not None:
            raise ValueError("give at most one of 'rate' and 'mahimahi'")
        return self


class Profile(Frozen):
    """A named, versioned link profile: one :class:`DirectionConfig` per direction."""

    name: str = Field(min_length=1, pattern=r"^[A-Za-z0-9][A-Za-z0-9._+-]*$")
    version: int = Field(default=1, ge=1)
    description: str = ""
    a_to_b: DirectionConfig = DirectionConfig()
    b_to_a: DirectionConfig = DirectionConfig()
