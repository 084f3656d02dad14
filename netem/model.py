"""The impairment model of an emulated link: pure, seeded, time passed in.

:class:`LinkDirection` turns "a packet of ``size_bytes`` was sent at ``now_ns``" into the
list of times it arrives (empty: dropped; two entries: duplicated). It never reads a clock
and never sleeps, so the same object drives the real-time proxy (``now_ns`` from
``time.monotonic_ns()``) and in-process simulations running thousands of simulated seconds.
The same config and seed give the same sequence of decisions. Calls must come in
non-decreasing ``now_ns``.

Pipeline per packet (see :mod:`netem.config`)::

    PDU session → loss → duplication → bottleneck (rate or Mahimahi trace, drop-tail)
    → propagation delay (a + b·bytes + jitter [+ delay trace]) → reordering / keep_order

:class:`Link` pairs the two directions of a :class:`~netem.config.Profile`:
``a_to_b`` (operator → remote, the 5G uplink) and ``b_to_a`` (remote → operator, downlink).
"""

from __future__ import annotations

import dataclasses
import hashlib
import random

from netem.config import DirectionConfig, PduSessionConfig, Profile
from netem.delay import DelayTrace, JitterSampler, read_delay_trace
from netem.loss import make_loss
from netem.rate import MahimahiLink, RateLimiter, load_mahimahi

MAX_STREAM_RETRANSMITS = 16


def derive_seed(seed: int, label: str) -> int:
    """A 64-bit seed for one named random stream, stable across Python runs."""
    digest = hashlib.sha256(f"{seed}:{label}".encode()).digest()
    return int.from_bytes(digest[:8], "big")


class PduSession:
    """5G PDU-session state: released after ``idle_release_ms`` of silence; the packet that
    finds it released (and any packet behind it) waits until ``setup_delay_ms`` later."""

    def __init__(self, cfg: PduSessionConfig) -> None:
        self._idle_ns = round(cfg.idle_release_ms * 1e6)
        self._setup_ns = round(cfg.setup_delay_ms * 1e6)
        self._start_active = cfg.start_active
        self._last_ns: int | None = None
        self._setup_until_ns = 0
        self.setups = 0

    def active(self, now_ns: int) -> bool:
        """Whether a packet sent at ``now_ns`` would pass without waiting."""
        if self._last_ns is None:
            return self._start_active
        return now_ns >= self._setup_until_ns and now_ns - self._last_ns <= self._idle_ns

    def admit(self, now_ns: int) -> int:
        """Register a packet sent at ``now_ns``; return when it can enter the radio link.

        Two directions sharing a session may call with times slightly out of order; only
        a silence longer than ``idle_release_ms`` since the latest activity releases it."""
        if self._last_ns is None:
            if not self._start_active:
                self._setup_until_ns = now_ns + self._setup_ns
                self.setups += 1
        elif now_ns - self._last_ns > self._idle_ns:
            self._setup_until_ns = now_ns + self._setup_ns
            self.setups += 1
        ready = max(now_ns, self._setup_until_ns)
        self._last_ns = ready if self._last_ns is None else max(self._last_ns, ready)
        return ready


@dataclasses.dataclass
class DirectionStats:
    """Counters of one direction's decisions."""

    submitted: int = 0
    delivered: int = 0
    dropped_loss: int = 0
    dropped_queue: int = 0
    duplicated: int = 0
    reordered: int = 0
    retransmitted: int = 0
    unimpaired: int = 0  # submitted with impaired=False (the proxy's warm-up)


class LinkDirection:
    """One direction of an emulated link (the required interface: ``submit``)."""

    def __init__(
        self,
        config: DirectionConfig,
        seed: int,
        *,
        session: PduSession | None = None,
    ) -> None:
        self.config = config
        self.seed = seed
        self.stats = DirectionStats()
        self._loss = make_loss(config.loss, random.Random(derive_seed(seed, "loss")))
        self._jitter = JitterSampler(config.jitter, random.Random(derive_seed(seed, "jitter")))
        self._rng = random.Random(derive_seed(seed, "events"))
        self._dup_p = config.duplicate_pct / 100.0
        self._reorder_p = config.reorder_pct / 100.0
        self._base_ms = config.base_delay_ms
        self._per_byte_ms = config.per_byte_delay_us / 1000.0
        self._rto_ns = round(config.tcp_rto_ms * 1e6)
        self._bottleneck: RateLimiter | MahimahiLink | None = None
        if config.rate is not None:
            self._bottleneck = RateLimiter(config.rate)
        elif config.mahimahi is not None:
            self._bottleneck = MahimahiLink(
                load_mahimahi(config.mahimahi), config.mahimahi.queue_limit_packets
            )
        self._trace: DelayTrace | None = None
        if config.delay_trace is not None:
            dt = config.delay_trace
            if dt.delays_ms is not None:
                self._trace = DelayTrace(dt.delays_ms)
            else:
                assert dt.path is not None  # guaranteed by DelayTraceConfig
                self._trace = read_delay_trace(dt.path)
        if session is None and config.pdu_session is not None:
            session = PduSession(config.pdu_session)
        self.session = session
        self._last_deliver_ns = 0
        self._last_stream_ns = 0

    def _delay_ns(self, size_bytes: int, t_ns: int) -> int:
        ms = self._base_ms + self._per_byte_ms * size_bytes + self._jitter.sample_ms()
        if self._trace is not None:
            ms += self._trace.delay_ms(t_ns)
        return round(ms * 1e6) if ms > 0.0 else 0

    def backlog(self, now_ns: int) -> int:
        """Packets waiting in the bottleneck queue at ``now_ns``."""
        return 0 if self._bottleneck is None else self._bottleneck.backlog(now_ns)

    def submit(self, size_bytes: int, now_ns: int, *, impaired: bool = True) -> list[int]:
        """A datagram of ``size_bytes`` sent at ``now_ns``: its delivery times in ns.

        ``impaired=False`` (the proxy's warm-up) skips loss, duplication and reordering and
        draws nothing from their random streams, so the decisions after a warm-up are the
        same sequence as without one; the PDU session, bottleneck and delay still apply."""
        st = self.stats
        st.submitted += 1
        if not impaired:
            st.unimpaired += 1
        t = now_ns if self.session is None else self.session.admit(now_ns)
        if impaired and self._loss.lost():
            st.dropped_loss += 1
            return []
        copies = 1
        if impaired and self._dup_p and self._rng.random() < self._dup_p:
            copies = 2
            st.duplicated += 1
        out: list[int] = []
        for _ in range(copies):
            depart = t
            if self._bottleneck is not None:
                d = self._bottleneck.enqueue(size_bytes, t)
                if d is None:
                    st.dropped_queue += 1
                    continue
                depart = d
            if impaired and self._reorder_p and self._rng.random() < self._reorder_p:
                st.reordered += 1
                out.append(depart)
                continue
            deliver = depart + self._delay_ns(size_bytes, t)
            if self.config.keep_order:
                deliver = max(deliver, self._last_deliver_ns)
                self._last_deliver_ns = deliver
            out.append(deliver)
        st.delivered += len(out)
        return out

    def submit_stream(self, size_bytes: int, now_ns: int, *, impaired: bool = True) -> int:
        """A chunk of a byte stream (TCP) sent at ``now_ns``: when it is delivered.

        Streams are never dropped, duplicated or reordered: with ``tcp_loss = "retransmit"``
        a loss decision becomes a retransmission ``tcp_rto_ms`` later (at most 16 in a row);
        with ``tcp_loss = "none"`` (or ``impaired=False``) no loss is drawn at all. The
        bottleneck queue is unbounded (the caller applies back-pressure), and delivery is
        in order.
        """
        st = self.stats
        st.submitted += 1
        if not impaired:
            st.unimpaired += 1
        t = now_ns if self.session is None else self.session.admit(now_ns)
        retries = 0
        if impaired and self.config.tcp_loss == "retransmit":
            while retries < MAX_STREAM_RETRANSMITS and self._loss.lost():
                retries += 1
        st.retransmitted += retries
        depart = t
        if self._bottleneck is not None:
            d = self._bottleneck.enqueue(size_bytes, t, bounded=False)
            assert d is not None  # unbounded enqueue always succeeds
            depart = d
        deliver = depart + retries * self._rto_ns + self._delay_ns(size_bytes, t)
        deliver = max(deliver, self._last_stream_ns)
        self._last_stream_ns = deliver
        st.delivered += 1
        return deliver


class Warmup:
    """When impairments start: ``warmup_ns`` after the first packet seen (0: at once).

    During the warm-up packets get the profile's delay but no loss, duplication or
    reordering, so connections and their handshakes establish before the impairments
    start, as when tc netem is applied to a link already in use. The clock starts at the
    first packet (not at start-up) because a client may take seconds to start."""

    def __init__(self, warmup_ns: int) -> None:
        if warmup_ns < 0:
            raise ValueError(f"warmup_ns must be ≥ 0, got {warmup_ns}")
        self.warmup_ns = warmup_ns
        self.first_ns: int | None = None

    def impaired(self, now_ns: int) -> bool:
        """Whether a packet sent at ``now_ns`` is impaired (the first call starts the clock)."""
        if self.warmup_ns == 0:
            return True
        if self.first_ns is None:
            self.first_ns = now_ns
        return now_ns - self.first_ns >= self.warmup_ns

    def ends_ns(self) -> int | None:
        """When the warm-up ends (None: no packet yet)."""
        return None if self.first_ns is None else self.first_ns + self.warmup_ns


class Link:
    """Both directions of a profile. A PDU session configured identically on both sides is
    shared (one UE, one session): traffic either way keeps it alive."""

    def __init__(self, profile: Profile, seed: int) -> None:
        self.profile = profile
        self.seed = seed
        shared: PduSession | None = None
        up, down = profile.a_to_b.pdu_session, profile.b_to_a.pdu_session
        if up is not None and up == down:
            shared = PduSession(up)
        self.a_to_b = LinkDirection(profile.a_to_b, derive_seed(seed, "a_to_b"), session=shared)
        self.b_to_a = LinkDirection(profile.b_to_a, derive_seed(seed, "b_to_a"), session=shared)

    def direction(self, name: str) -> LinkDirection:
        if name == "a_to_b":
            return self.a_to_b
        if name == "b_to_a":
            return self.b_to_a
        raise ValueError(f"direction must be 'a_to_b' or 'b_to_a', got {name!r}")
