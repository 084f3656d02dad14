"""Loss models: Bernoulli, Gilbert–Elliott and netem's 4-state Markov chain.

Each model is a small stateful object with ``lost() -> bool`` drawing from its own seeded
``random.Random``; one call per packet.
"""

from __future__ import annotations

import random
from typing import Protocol

from netem.config import (
    BernoulliLoss,
    FourStateLoss,
    GilbertElliottLoss,
    LossConfig,
    NoLoss,
)


class LossModel(Protocol):
    def lost(self) -> bool:
        """Decide the fate of the next packet: True means drop it."""
        ...


class _Never:
    def lost(self) -> bool:
        return False


class Bernoulli:
    def __init__(self, loss_pct: float, rng: random.Random) -> None:
        self._p = loss_pct / 100.0
        self._rng = rng

    def lost(self) -> bool:
        return self._rng.random() < self._p


class GilbertElliott:
    """Two-state chain; the state transition is drawn before the packet (as netem does)."""

    def __init__(self, cfg: GilbertElliottLoss, rng: random.Random) -> None:
        self._p = cfg.p_pct / 100.0
        self._r = cfg.r_pct / 100.0
        self._loss_bad = cfg.bad_loss_pct / 100.0
        self._loss_good = cfg.good_loss_pct / 100.0
        self._rng = rng
        self.bad = False

    def lost(self) -> bool:
        rnd = self._rng.random
        if self.bad:
            if rnd() < self._r:
                self.bad = False
        elif rnd() < self._p:
            self.bad = True
        return rnd() < (self._loss_bad if self.bad else self._loss_good)


class FourState:
    """netem's ``loss_4state``: 1 good rx, 2 good rx in burst, 3 burst loss, 4 isolated loss."""

    def __init__(self, cfg: FourStateLoss, rng: random.Random) -> None:
        self._p13 = cfg.p13_pct / 100.0
        self._p14 = cfg.p14_pct / 100.0
        self._p31 = cfg.p31_pct / 100.0
        self._p32 = cfg.p32_pct / 100.0
        self._p23 = cfg.p23_pct / 100.0
        self._rng = rng
        self.state = 1

    def lost(self) -> bool:
        u = self._rng.random()
        s = self.state
        if s == 1:
            if u < self._p13:
                self.state = 3
                return True
            if u < self._p13 + self._p14:
                self.state = 4
                return True
            return False
        if s == 2:
            if u < self._p23:
                self.state = 3
                return True
            return False
        if s == 3:
            if u < self._p32:
                self.state = 2
                return False
            if u < self._p32 + self._p31:
                self.state = 1
                return False
            return True
        self.state = 1  # 4: isolated loss, back to good
        return False


def make_loss(cfg: LossConfig, rng: random.Random) -> LossModel:
    if isinstance(cfg, NoLoss):
        return _Never()
    if isinstance(cfg, BernoulliLoss):
        return _Never() if cfg.loss_pct == 0.0 else Bernoulli(cfg.loss_pct, rng)
    if isinstance(cfg, GilbertElliottLoss):
        return GilbertElliott(cfg, rng)
    return FourState(cfg, rng)
