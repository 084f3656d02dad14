"""Loss models against their statistics (seeded; tolerances ≈ 5 standard errors)."""

from __future__ import annotations

import random

import pytest

from netem.config import BernoulliLoss, FourStateLoss, GilbertElliottLoss, NoLoss
from netem.loss import make_loss

N = 100_000


def _pattern(model: object, n: int = N) -> list[bool]:
    return [model.lost() for _ in range(n)]  # type: ignore[attr-defined]


def _bursts(pattern: list[bool]) -> list[int]:
    out, run = [], 0
    for lost in pattern:
        if lost:
            run += 1
        elif run:
            out.append(run)
            run = 0
    if run:
        out.append(run)
    return out


@pytest.mark.parametrize("pct", [1.0, 10.0, 25.0, 50.0])
def test_bernoulli_rate(pct: float) -> None:
    p = pct / 100
    rate = sum(_pattern(make_loss(BernoulliLoss(loss_pct=pct), random.Random(7)))) / N
    se = (p * (1 - p) / N) ** 0.5
    assert abs(rate - p) < 5 * se, f"seed 7: {rate} vs {p}"


def test_no_loss_never_drops() -> None:
    assert not any(_pattern(make_loss(NoLoss(), random.Random(1)), 1000))


def test_gilbert_elliott_rate_and_mean_burst() -> None:
    # p = 2.7778 %, r = 25 %: mean loss p/(p+r) = 10 %, mean burst 1/r = 4 packets
    cfg = GilbertElliottLoss(p_pct=100 * 0.25 / 9, r_pct=25.0)
    pattern = _pattern(make_loss(cfg, random.Random(3)), 200_000)
    rate = sum(pattern) / len(pattern)
    bursts = _bursts(pattern)
    mean_burst = sum(bursts) / len(bursts)
    # bursts are correlated: allow 10 % relative on the rate, 5 % on the burst length
    assert rate == pytest.approx(0.10, rel=0.10), "seed 3"
    assert mean_burst == pytest.approx(4.0, rel=0.05), "seed 3"


def test_gilbert_elliott_loss_in_good_state() -> None:
    # never enter the bad state: only the good-state loss remains
    cfg = GilbertElliottLoss(p_pct=0.0, r_pct=50.0, good_loss_pct=5.0)
    rate = sum(_pattern(make_loss(cfg, random.Random(5)))) / N
    assert rate == pytest.approx(0.05, abs=5 * (0.05 * 0.95 / N) ** 0.5)


def test_four_state_isolated_losses_only() -> None:
    # p14 only: isolated single losses, each followed by a received packet
    cfg = FourStateLoss(p13_pct=0.0, p14_pct=5.0)
    pattern = _pattern(make_loss(cfg, random.Random(11)))
    assert max(_bursts(pattern)) == 1
    # stationary: P(loss) = p14 / (1 + p14)
    expected = 0.05 / 1.05
    assert sum(pattern) / N == pytest.approx(expected, abs=0.004)


def test_four_state_bursts() -> None:
    # enter burst with p13 = 1 %, leave with p31 = 20 %: mean burst = 1/p31 = 5
    cfg = FourStateLoss(p13_pct=1.0, p31_pct=20.0)
    pattern = _pattern(make_loss(cfg, random.Random(2)), 300_000)
    bursts = _bursts(pattern)
    assert sum(bursts) / len(bursts) == pytest.approx(5.0, rel=0.08), "seed 2"


def test_same_seed_same_pattern() -> None:
    cfg = GilbertElliottLoss(p_pct=5.0, r_pct=30.0)
    a = _pattern(make_loss(cfg, random.Random(42)), 5000)
    b = _pattern(make_loss(cfg, random.Random(42)), 5000)
    c = _pattern(make_loss(cfg, random.Random(43)), 5000)
    assert a == b
    assert a != c
