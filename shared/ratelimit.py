"""A token bucket: at most ``burst`` events at once, ``rate_per_s`` on average. Pure: the
time is an argument.

    TokenBucketConfig(rate_per_s=5.0, burst=5)          # frozen pydantic model
    TokenBucket(config)
        .allow(now_ns) -> bool                          # take one token if there is one
        .tokens(now_ns) -> float

The bucket starts full. Tokens accrue at ``rate_per_s`` up to ``burst``; an event takes one.
A clock that goes backwards adds nothing (the bucket never refills from a time it has not
reached), and a jump forward refills it at most to ``burst``: no clock value can open it wider.
``allow`` is thread-safe (queryable handlers may run on several transport threads).
"""

from __future__ import annotations

import threading

from pydantic import Field

from shared.config import Frozen

_NS_PER_S = 1_000_000_000


class TokenBucketConfig(Frozen):
    """Rate limit of one kind of event."""

    rate_per_s: float = Field(default=5.0, gt=0.0, le=1e6, description="average events per second")
    burst: int = Field(default=5, ge=1, le=1_000_000, description="events allowed back to back")


class TokenBucket:
    """See the module docstring."""

    def __init__(self, config: TokenBucketConfig | None = None) -> None:
        self.config = config if config is not None else TokenBucketConfig()
        self._tokens = float(self.config.burst)
        self._last_ns: int | None = None
        self._lock = threading.Lock()

    def _refill(self, now_ns: int) -> None:
        if self._last_ns is None or now_ns > self._last_ns:
            if self._last_ns is not None:
                gained = (now_ns - self._last_ns) * self.config.rate_per_s / _NS_PER_S
                self._tokens = min(float(self.config.burst), self._tokens + gained)
            self._last_ns = now_ns

    def tokens(self, now_ns: int) -> float:
        """Tokens available at ``now_ns``."""
        with self._lock:
            self._refill(now_ns)
            return self._tokens

    def allow(self, now_ns: int) -> bool:
        """Whether an event at ``now_ns`` is within the limit (then it takes a token)."""
        with self._lock:
            self._refill(now_ns)
            if self._tokens >= 1.0:
                self._tokens -= 1.0
                return True
            return False
