"""Registry of named, versioned link profiles, built-in and from TOML files.

Built-ins (``teleop-netem profiles list``): ``ideal``, ``lan``, ``5g-single``, ``5g-dual``,
``5g-idle``, ``5g-single-reorder``, ``5g-dual-reorder``, ``lossy-25``, ``lossy-50``,
``bursty`` and ``intercontinental``.

5G calibration (docs/netem-profiles.md has the derivation). The published private-5G SA
figures are a mean RTT of 10.6 ms at 64 B and 16.1 ms at 1400 B with one end on 5G, so one
radio hop's round trip is ``T(s) = A + B·s`` with ``B = 5.5 ms / 1336 B = 4.1168 µs/B`` and
``A = 10.6 − 64·B = 10.3365 ms``. It is split between uplink and downlink in the ratio of the
DETERMINISTIC6G means (uplink 6.5 ms, downlink 5.7 ms: uplink share 0.5328), giving

* uplink (a_to_b):   5.5072 ms + 2.1934 µs/B, Pareto-normal jitter σ = 0.89 ms,
* downlink (b_to_a): 4.8294 ms + 1.9234 µs/B, Pareto jitter σ = 1.27 ms,

where σ makes p99 − mean match DETERMINISTIC6G's (uplink 3.5 ms, downlink 5.2 ms) scaled by
our smaller means (× 0.881). Jitter is zero-mean, so without ordering the mean RTT is exactly
T(s): these are the ``-reorder`` variants, whose jitter reorders datagrams.

A 5G radio bearer delivers in order (PDCP), so ``5g-single``, ``5g-dual`` and ``5g-idle``
keep order: a packet is delivered at max(its own time, the previous delivery). Packets then
also wait behind a slower one, which adds to the mean delay an amount that depends on the
traffic. :func:`in_order_excess_ms` measures it for the traffic of ``teleop-bench netem``
(a 1 kHz echo) and the base delays are lowered by it, so the mean RTT at 1 kHz is T(s)
again (slower traffic waits less and sees a lower mean). The in-order jitter is clipped at
``JITTER_MAX_MS`` above the mean: unbounded, a single draw of hundreds of ms holds every
packet behind it and the mean then depends on a few draws.
``5g-dual`` puts each direction through one uplink and one downlink: A + B·s one way,
σ = √(0.89² + 1.27²) = 1.55 ms, so its mean RTT is 2·T(s).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, Literal

from pydantic import ValidationError

from netem.config import (
    BernoulliLoss,
    DirectionConfig,
    GilbertElliottLoss,
    JitterConfig,
    LossConfig,
    NoLoss,
    PduSessionConfig,
    Profile,
    RateConfig,
)
from shared.config import format_validation_error, read_toml
from shared.errors import ConfigError, ProfileError

# --- 5G calibration constants (see the module docstring) -------------------------------
RTT_64_MS = 10.6
RTT_1400_MS = 16.1
HOP_PER_BYTE_US = (RTT_1400_MS - RTT_64_MS) / (1400 - 64) * 1000.0  # 4.1168 µs/B, both ways
HOP_BASE_MS = RTT_64_MS - 64 * HOP_PER_BYTE_US / 1000.0  # 10.3365 ms, both ways
UPLINK_SHARE = 6.5 / (6.5 + 5.7)  # DETERMINISTIC6G uplink / (uplink + downlink) means
UPLINK_SIGMA_MS = 0.89
DOWNLINK_SIGMA_MS = 1.27
JITTER_CORRELATION_PCT = 50.0
JITTER_MAX_MS = 20.0  # in-order profiles: a draw is at most this far above the mean
CALIBRATION_PERIOD_MS = 1.0  # the in-order excess below is for one packet per ms
# Mean wait behind slower packets (ms) in a 1 kHz echo, from in_order_excess_ms over 4 seeds
# of 10⁶ packets (docs/netem-profiles.md); 5g-dual: the mean of its two directions.
UPLINK_IN_ORDER_EXCESS_MS = 0.1618
DOWNLINK_IN_ORDER_EXCESS_MS = 0.4296
DUAL_IN_ORDER_EXCESS_MS = 0.6164

UPLINK_5G_REORDER = DirectionConfig(
    base_delay_ms=round(HOP_BASE_MS * UPLINK_SHARE, 4),
    per_byte_delay_us=round(HOP_PER_BYTE_US * UPLINK_SHARE, 4),
    jitter=JitterConfig(
        jitter_ms=UPLINK_SIGMA_MS,
        distribution="paretonormal",
        correlation_pct=JITTER_CORRELATION_PCT,
    ),
)
DOWNLINK_5G_REORDER = DirectionConfig(
    base_delay_ms=round(HOP_BASE_MS * (1 - UPLINK_SHARE), 4),
    per_byte_delay_us=round(HOP_PER_BYTE_US * (1 - UPLINK_SHARE), 4),
    jitter=JitterConfig(
        jitter_ms=DOWNLINK_SIGMA_MS, distribution="pareto", correlation_pct=JITTER_CORRELATION_PCT
    ),
)
DUAL_5G_REORDER = DirectionConfig(
    base_delay_ms=round(HOP_BASE_MS, 4),
    per_byte_delay_us=round(HOP_PER_BYTE_US, 4),
    jitter=JitterConfig(
        jitter_ms=round((UPLINK_SIGMA_MS**2 + DOWNLINK_SIGMA_MS**2) ** 0.5, 3),
        distribution="pareto",
        correlation_pct=JITTER_CORRELATION_PCT,
    ),
)


def in_order(d: DirectionConfig, excess_ms: float) -> DirectionConfig:
    """``d`` delivering in order, jitter clipped at ``JITTER_MAX_MS``, and its base delay
    lowered by ``excess_ms`` (the mean wait behind slower packets) to keep its mean."""
    return d.model_copy(
        update={
            "base_delay_ms": round(d.base_delay_ms - excess_ms, 4),
            "keep_order": True,
            "jitter": d.jitter.model_copy(update={"max_ms": JITTER_MAX_MS}),
        }
    )


UPLINK_5G = in_order(UPLINK_5G_REORDER, UPLINK_IN_ORDER_EXCESS_MS)
DOWNLINK_5G = in_order(DOWNLINK_5G_REORDER, DOWNLINK_IN_ORDER_EXCESS_MS)
DUAL_5G = in_order(DUAL_5G_REORDER, DUAL_IN_ORDER_EXCESS_MS)
LAN = DirectionConfig(
    base_delay_ms=0.05,
    jitter=JitterConfig(jitter_ms=0.01, distribution="normal"),
    rate=RateConfig(rate_bit_s=1e9, queue_limit_packets=1000),
)
IDLE_SESSION = PduSessionConfig(idle_release_ms=1000.0, setup_delay_ms=100.0)


def _both(name: str, description: str, d: DirectionConfig, version: int = 1) -> Profile:
    return Profile(name=name, version=version, description=description, a_to_b=d, b_to_a=d)


def _lossy(pct: float) -> Profile:
    d = LAN.model_copy(update={"loss": BernoulliLoss(loss_pct=pct)})
    return _both(f"lossy-{pct:g}", f"LAN with {pct:g} % independent loss each way", d)


BUILTIN: tuple[Profile, ...] = (
    Profile(name="ideal", description="no impairment at all (measures the emulator itself)"),
    _both("lan", "switched gigabit LAN: 50 µs one way, 10 µs normal jitter, 1 Gbit/s", LAN),
    Profile(
        name="5g-single",
        version=2,
        description="one end on private 5G SA (n77), the other wired: mean RTT 10.6 ms at "
        "64 B, 16.1 ms at 1400 B (1 kHz traffic); uplink slower than downlink, right-skewed; "
        "in order, as a 5G radio bearer delivers",
        a_to_b=UPLINK_5G,
        b_to_a=DOWNLINK_5G,
    ),
    _both("5g-dual", "both ends on private 5G SA: 2 × the 5g-single RTT; in order", DUAL_5G, 2),
    Profile(
        name="5g-idle",
        version=2,
        description="5g-single whose PDU session is released after 1 s idle; the next "
        "packet waits 100 ms for session set-up",
        a_to_b=UPLINK_5G.model_copy(update={"pdu_session": IDLE_SESSION}),
        b_to_a=DOWNLINK_5G.model_copy(update={"pdu_session": IDLE_SESSION}),
    ),
    Profile(
        name="5g-single-reorder",
        description="5g-single v1: the same mean RTT, but jitter reorders datagrams (as "
        "kernel netem without a rate does), so Zenoh drops the late best-effort samples",
        a_to_b=UPLINK_5G_REORDER,
        b_to_a=DOWNLINK_5G_REORDER,
    ),
    _both(
        "5g-dual-reorder",
        "5g-dual v1: 2 × the 5g-single RTT, jitter reorders datagrams",
        DUAL_5G_REORDER,
    ),
    _lossy(25),
    _lossy(50),
    _both(
        "bursty",
        "LAN with Gilbert–Elliott loss: 10 % mean loss in bursts of 4 packets on average",
        LAN.model_copy(update={"loss": GilbertElliottLoss(p_pct=round(25.0 / 9.0, 6), r_pct=25.0)}),
    ),
    _both(
        "intercontinental",
        "wired Europe–US-east path: 40 ms one way (80 ms RTT), 0.5 ms jitter, 0.1 % loss, "
        "100 Mbit/s",
        DirectionConfig(
            base_delay_ms=40.0,
            jitter=JitterConfig(jitter_ms=0.5, distribution="normal", correlation_pct=25.0),
            loss=BernoulliLoss(loss_pct=0.1),
            rate=RateConfig(rate_bit_s=100e6, queue_limit_packets=1000),
            keep_order=True,
        ),
    ),
)

_REGISTRY: dict[str, Profile] = {p.name: p for p in BUILTIN}


def names() -> list[str]:
    return sorted(_REGISTRY)


def register(profile: Profile) -> None:
    """Add (or replace) a profile in the registry, after checking its trace files."""
    check(profile)
    _REGISTRY[profile.name] = profile


def check(profile: Profile) -> None:
    """Raise ProfileError if a trace or table file of ``profile`` cannot be read."""
    from netem.model import Link  # local: model imports nothing from here

    Link(profile, seed=0)


def _resolve_paths(node: Any, base: Path) -> Any:
    if isinstance(node, dict):
        out = {}
        for key, value in node.items():
            if key in ("path", "table_file") and isinstance(value, str):
                p = Path(value).expanduser()
                out[key] = str(p if p.is_absolute() else base / p)
            else:
                out[key] = _resolve_paths(value, base)
        return out
    return node


def _merge(base: Mapping[str, Any], top: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in top.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def from_mapping(data: Mapping[str, Any], source: str = "<profile>") -> Profile:
    """Validate a profile from plain data; a ``both`` table applies to both directions
    (a direction's own table wins)."""
    data = dict(data)
    both = data.pop("both", None)
    if both is not None:
        if not isinstance(both, Mapping):
            raise ProfileError(f"{source}: 'both' must be a table, got {both!r}")
        for side in ("a_to_b", "b_to_a"):
            data[side] = _merge(both, data.get(side, {}))
    try:
        profile = Profile.model_validate(data)
    except ValidationError as err:
        raise ProfileError(f"{source}: {format_validation_error(err)}") from None
    check(profile)
    return profile


def load_file(path: Path) -> Profile:
    """Read a user profile from a TOML file (relative trace paths: relative to the file)."""
    try:
        data = read_toml(path)
    except ConfigError as err:
        raise ProfileError(f"profile {err}") from None
    data.setdefault("name", path.stem)
    return from_mapping(_resolve_paths(data, path.parent), source=str(path))


def get(name_or_path: str | Path) -> Profile:
    """A registered profile by name, or a TOML profile file by path."""
    key = str(name_or_path)
    if key in _REGISTRY:
        return _REGISTRY[key]
    path = Path(key)
    if path.suffix == ".toml" or path.exists():
        return load_file(path)
    raise ProfileError(f"unknown profile {key!r}; known: {', '.join(names())} (or a .toml file)")


def all_profiles() -> Iterable[Profile]:
    return (_REGISTRY[n] for n in names())


def in_order_excess_ms(
    profile: str | Profile,
    *,
    echo: bool = True,
    packets: int = 200_000,
    period_ms: float = CALIBRATION_PERIOD_MS,
    size_bytes: int = 64,
    seed: int = 1,
) -> tuple[float, float]:
    """Mean one-way delay above ``base_delay_ms + per_byte_delay_us·bytes`` in ``a_to_b``
    and in ``b_to_a``, simulated: A sends a packet every ``period_ms``; with ``echo`` B sends
    each back as it arrives (the traffic of ``teleop-bench netem``, which the built-ins are
    calibrated for), without it B sends its own packet every ``period_ms`` (both daemons'
    kinematics). Zero-mean jitter on a link that may reorder gives ≈ 0; an in-order link
    gives the mean wait behind slower packets. Lost packets are left out."""
    from netem.model import Link  # local: model imports nothing from here

    prof = get(profile) if isinstance(profile, str) else profile
    link = Link(prof, seed)
    period_ns = round(period_ms * 1e6)
    up_ns = down_ns = n = 0
    for i in range(packets):
        sent = i * period_ns
        there = link.a_to_b.submit(size_bytes, sent)
        if not there:
            continue
        back_sent = there[0] if echo else sent
        back = link.b_to_a.submit(size_bytes, back_sent)
        if not back:
            continue
        up_ns += there[0] - sent
        down_ns += back[0] - back_sent
        n += 1
    if n == 0:
        raise ProfileError(f"profile {prof.name!r} delivered no packet out of {packets}")

    def excess(total_ns: int, d: DirectionConfig) -> float:
        return total_ns / n / 1e6 - d.base_delay_ms - d.per_byte_delay_us * size_bytes / 1000.0

    return excess(up_ns, prof.a_to_b), excess(down_ns, prof.b_to_a)


def ge_loss(loss_pct: float, mean_burst_packets: float = 4.0) -> GilbertElliottLoss:
    """Gilbert loss with mean loss ``loss_pct`` and mean burst length ``mean_burst_packets``:
    r = 1/burst, p = r·L/(1 − L)."""
    if not 0.0 <= loss_pct < 100.0:
        raise ProfileError(f"Gilbert–Elliott loss_pct must be in [0, 100), got {loss_pct}")
    if mean_burst_packets < 1.0:
        raise ProfileError(f"mean_burst_packets must be ≥ 1, got {mean_burst_packets}")
    r = 1.0 / mean_burst_packets
    frac = loss_pct / 100.0
    p = r * frac / (1.0 - frac)
    if p > 1.0:
        raise ProfileError(
            f"loss {loss_pct} % with bursts of {mean_burst_packets} needs P(good→bad) = {p:.3f} > 1"
        )
    return GilbertElliottLoss(p_pct=100.0 * p, r_pct=100.0 * r)


def profile_with(
    base: str | Profile,
    *,
    delay_ms: float | None = None,
    loss_pct: float | None = None,
    loss_model: Literal["bernoulli", "gilbert-elliott"] = "bernoulli",
    mean_burst_packets: float = 4.0,
    tcp_loss: Literal["retransmit", "none"] | None = None,
    name: str | None = None,
) -> Profile:
    """``base`` with ``delay_ms`` added to each direction's one-way delay, its loss
    replaced by ``loss_pct`` of ``loss_model`` in each direction, and (when given) each
    direction's ``tcp_loss`` set (for the drawing benchmark)."""
    prof = get(base) if isinstance(base, str) else base
    if delay_ms is not None and delay_ms < 0:
        raise ProfileError(f"delay_ms must be ≥ 0, got {delay_ms}")
    if loss_pct is not None and not 0.0 <= loss_pct <= 100.0:
        raise ProfileError(f"loss_pct must be in [0, 100], got {loss_pct}")

    def adjust(d: DirectionConfig) -> DirectionConfig:
        update: dict[str, Any] = {}
        if delay_ms:
            update["base_delay_ms"] = d.base_delay_ms + delay_ms
        if loss_pct is not None:
            loss: LossConfig
            if loss_pct == 0.0:
                loss = NoLoss()
            elif loss_model == "bernoulli":
                loss = BernoulliLoss(loss_pct=loss_pct)
            elif loss_model == "gilbert-elliott":
                loss = ge_loss(loss_pct, mean_burst_packets)
            else:
                raise ProfileError(
                    f"loss_model must be 'bernoulli' or 'gilbert-elliott', got {loss_model!r}"
                )
            update["loss"] = loss
        if tcp_loss is not None:
            update["tcp_loss"] = tcp_loss
        return d.model_copy(update=update)

    suffix = []
    if delay_ms:
        suffix.append(f"+{delay_ms:g}ms")
    if loss_pct is not None:
        suffix.append(f"{loss_model}-{loss_pct:g}pct")
    if tcp_loss is not None and tcp_loss != "retransmit":
        suffix.append(f"tcp-loss-{tcp_loss}")
    new_name = name or "-".join([prof.name, *suffix])
    return Profile(
        name=new_name,
        version=prof.version,
        description=f"{prof.name} with " + (", ".join(suffix) or "no change"),
        a_to_b=adjust(prof.a_to_b),
        b_to_a=adjust(prof.b_to_a),
    )
