"""``netem.tc``: how each built-in profile's ordering maps to kernel netem."""

from __future__ import annotations

import pytest

from netem import profiles
from netem.config import DirectionConfig, JitterConfig, RateConfig
from netem.tc import KEEP_ORDER_RATE_BIT_S, commands, netem_args

KEEP_ORDER_RATE = f"rate {round(KEEP_ORDER_RATE_BIT_S)}bit"


def _netem(lines: list[str]) -> list[str]:
    return [line for line in lines if line.startswith("tc qdisc add") and " netem " in line]


@pytest.mark.parametrize("name", ["5g-single", "5g-dual", "5g-idle"])
def test_in_order_5g_profiles_get_a_rate_so_netem_keeps_order(name: str) -> None:
    lines = commands(profiles.get(name), "eth0")
    netem = _netem(lines)
    assert len(netem) == 2  # egress and the ifb for ingress
    assert all(KEEP_ORDER_RATE in line for line in netem)
    notes = [line for line in lines if line.startswith("#") and "keep_order" in line]
    assert len(notes) == 2 and all("netem keeps order only with a rate" in n for n in notes)


@pytest.mark.parametrize("name", ["5g-single-reorder", "5g-dual-reorder"])
def test_reorder_variants_have_no_rate_so_netem_jitter_reorders(name: str) -> None:
    lines = commands(profiles.get(name), "eth0")
    assert len(_netem(lines)) == 2
    assert not any("rate" in line for line in _netem(lines))
    assert not any("keep order" in line for line in lines)


@pytest.mark.parametrize("name", ["lan", "lossy-25", "bursty"])
def test_a_rate_without_keep_order_is_stated_to_keep_order_in_netem(name: str) -> None:
    args, notes = netem_args(profiles.get(name).a_to_b)
    assert "rate 1000000000bit" in args and KEEP_ORDER_RATE not in args
    assert any("its jitter will not reorder" in n for n in notes)


def test_keep_order_with_its_own_rate_needs_nothing_more() -> None:
    args, notes = netem_args(profiles.get("intercontinental").a_to_b)
    assert "rate 100000000bit" in args and KEEP_ORDER_RATE not in args
    assert not any("order" in n for n in notes)


def test_keep_order_without_jitter_needs_no_rate() -> None:
    args, notes = netem_args(DirectionConfig(base_delay_ms=5.0, keep_order=True))
    assert args == "delay 5ms"
    assert notes == []


@pytest.mark.parametrize(
    ("jitter", "says"),
    [
        (JitterConfig(jitter_ms=1.27, distribution="pareto"), "unbounded"),
        (JitterConfig(jitter_ms=1.27, distribution="pareto", max_ms=20.0), "clipped at 20 ms"),
    ],
)
def test_pareto_tail_bound_is_stated(jitter: JitterConfig, says: str) -> None:
    _, notes = netem_args(DirectionConfig(base_delay_ms=5.0, jitter=jitter))
    tail = [n for n in notes if "shorter tail" in n]
    assert len(tail) == 1 and "delay + 4 σ (+5.08 ms)" in tail[0] and says in tail[0]


def test_rate_config_is_not_doubled_by_keep_order() -> None:
    d = DirectionConfig(
        base_delay_ms=5.0,
        jitter=JitterConfig(jitter_ms=1.0),
        keep_order=True,
        rate=RateConfig(rate_bit_s=20e6, queue_limit_packets=50),
    )
    args, _ = netem_args(d)
    assert args.count("rate ") == 1 and "rate 20000000bit limit 50" in args
