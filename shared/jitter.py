"""Jitter buffer for fixed-rate streams (spec 06). Pure: arrival and playout times are arguments.

The sender stamps every sample with a u32 sequence number and its own monotonic send time.
The buffer plays samples out on a grid of slots exactly one period apart::

    playout(seq) = send(seq) + base_offset + target_delay

where ``base_offset`` is the minimum of ``arrival − send`` over a recent window (it absorbs the
unknown clock offset between the two machines, so no clock sync is needed) and
``target_delay`` is what the buffer adds to cover delay variation:

- ``adaptive`` (WebRTC NetEQ style): relative delay ``arrival − send − base_offset`` goes into a
  histogram with exponential forgetting; the target is its ``quantile`` (0.95), clamped to
  ``[min_delay_ms, max_delay_ms]``. It shrinks again once a burst of jitter has been forgotten.
- ``fixed``: the target is ``fixed_delay_ms``.
- ``passthrough``: no added delay; ``pop`` hands out each new in-order sample at once.

The grid never jumps: when the realised delay must grow, one slot is *repeated* (a concealment
release with ``reason="stretch"``: hold the last sample); when it must shrink, one sample is
*skipped*; at most one such step every ``adjust_interval_periods`` slots, and each is reported
(``Release.delay_change_ns``). So released slots are always exactly ``period_ns`` apart, and
consecutive real samples are one period apart whenever nothing is lost or adjusted, whatever
the reordering.

Public interface::

    JitterConfig(...)                                   # frozen pydantic model
    JitterBuffer[T](config)
        .push(seq, send_ns, arrival_ns, item) -> PushResult
        .pop(now_ns) -> Release[T] | None               # call until None each tick
        .next_pop_ns() -> int | None                    # when the next slot is due
        .reset()                                        # sender restarted / new session epoch
        .stats() -> JitterStats
        .target_delay_ns / .effective_delay_ns / .base_offset_ns / .depth

A sample whose slot has already been played is *late* and dropped (a newer one exists). A slot
with no sample is a concealment release: the caller extrapolates from the last velocity while
``Release.extrapolate`` is true (at most ``max_conceal_periods`` slots), then holds the last
sample. A sequence number more than ``capacity`` away from the playout point is a stray; after
``resync_after_samples`` consecutive strays with consecutive sequence numbers the buffer
re-anchors on them (the sender restarted) instead of dropping the new stream as too old.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass
from typing import Generic, Literal, Self, TypeVar

from pydantic import Field, model_validator

from shared.config import Frozen

T = TypeVar("T")

SEQ_MODULUS = 1 << 32
_HALF = SEQ_MODULUS // 2
_NS_PER_MS = 1_000_000


class JitterConfig(Frozen):
    """Configuration of one jitter buffer (one per received fixed-rate stream)."""

    period_ns: int = Field(default=1_000_000, gt=0, description="sample period of the stream")
    mode: Literal["adaptive", "fixed", "passthrough"] = "adaptive"
    min_delay_ms: float = Field(default=0.0, ge=0.0, description="adaptive target lower clamp")
    max_delay_ms: float = Field(default=100.0, ge=0.0, description="adaptive target upper clamp")
    fixed_delay_ms: float = Field(
        default=10.0, ge=0.0, description="target in 'fixed' mode (<= max_delay_ms)"
    )
    quantile: float = Field(default=0.95, gt=0.0, lt=1.0)
    forget_half_life_ms: float = Field(
        default=500.0,
        gt=0.0,
        description="a histogram entry loses half its weight after this much stream time",
    )
    base_window_ms: float = Field(
        default=2000.0, gt=0.0, description="window of the minimum (arrival − send)"
    )
    histogram_bin_ms: float = Field(default=0.25, gt=0.0)
    adjust_interval_periods: int = Field(
        default=5, ge=1, description="at most one slot repeated or skipped per this many slots"
    )
    max_conceal_periods: int = Field(
        default=3, ge=0, description="extrapolate at most this many missing slots, then hold"
    )
    capacity: int = Field(
        default=1024, ge=2, description="samples held; also the late/duplicate window"
    )
    resync_after_samples: int = Field(
        default=3, ge=1, description="consecutive out-of-window samples that re-anchor"
    )

    @model_validator(mode="after")
    def _check_ranges(self) -> Self:
        if self.min_delay_ms > self.max_delay_ms:
            raise ValueError(
                f"min_delay_ms must be <= max_delay_ms, got {self.min_delay_ms} > "
                f"{self.max_delay_ms}"
            )
        if self.mode == "fixed" and self.fixed_delay_ms > self.max_delay_ms:
            raise ValueError(
                f"fixed_delay_ms must be <= max_delay_ms, got {self.fixed_delay_ms} > "
                f"{self.max_delay_ms}"
            )
        if self.max_delay_ms * _NS_PER_MS >= self.capacity * self.period_ns:
            raise ValueError(
                f"capacity must hold max_delay_ms of samples: capacity={self.capacity} × "
                f"period_ns={self.period_ns} <= max_delay_ms={self.max_delay_ms}"
            )
        return self


class PushResult(enum.Enum):
    """What ``push`` did with a sample."""

    ACCEPTED = "accepted"
    DUPLICATE = "duplicate"  # already buffered or already played
    LATE = "late"  # its slot has been played: dropped (a newer one exists)
    TOO_OLD = "too_old"  # further behind the playout point than the window
    TOO_NEW = "too_new"  # further ahead of the playout point than the capacity
    RESYNC = "resync"  # out of window repeatedly: re-anchored on this sample (accepted)


@dataclass(frozen=True, slots=True)
class Release(Generic[T]):
    """One playout slot.

    ``concealed`` is False when ``item`` is the sample due now. Otherwise ``item`` is None and the
    caller conceals: if ``extrapolate`` it moves ``last`` forward by its velocity for
    ``periods_missing`` periods, else it holds ``last`` (``last`` is None before any sample).
    ``reason`` is ``"sample"``, ``"lost"`` (its sample is missing) or ``"stretch"`` (a slot
    inserted to raise the delay; always hold). ``delay_change_ns`` is non-zero on the slot where
    the effective delay changed (+period for a stretch, −period after a skip).
    """

    playout_ns: int
    seq: int  # u32 sequence number due in this slot (for a stretch: the one that follows)
    item: T | None
    concealed: bool
    periods_missing: int  # consecutive slots without a sample, this one included; 0 if real
    extrapolate: bool
    last: T | None
    reason: Literal["sample", "lost", "stretch"]
    send_ns: int | None = None
    arrival_ns: int | None = None
    delay_change_ns: int = 0


@dataclass(frozen=True, slots=True)
class JitterStats:
    """Counters since construction (``reset`` keeps them) and the current state."""

    depth: int  # samples buffered, not yet played
    target_delay_ns: int
    effective_delay_ns: int  # delay currently realised above the base offset
    base_offset_ns: int
    released: int  # real samples played
    concealed: int  # concealment slots (lost + stretch)
    lost: int  # slots played without their sample that never arrived later
    late: int  # samples that arrived after their slot
    duplicate: int
    reordered: int  # accepted samples older than the newest seen
    too_old: int
    too_new: int
    skipped: int  # samples dropped to shrink the delay
    stretched: int  # slots inserted to grow the delay
    resyncs: int


@dataclass(slots=True)
class _Entry(Generic[T]):
    send_ns: int
    arrival_ns: int
    item: T


class _DelayHistogram:
    """Histogram of absolute ``arrival − send`` with exponential forgetting.

    Bins are ``bin_ns`` wide from ``ref_ns``; the top bin collects everything above. Forgetting
    is done lazily by growing the weight of new entries instead of shrinking old ones.
    """

    def __init__(self, bin_ns: float, nbins: int, forget: float) -> None:
        self.bin_ns = bin_ns
        self.nbins = nbins
        self.forget = forget
        self.bins = [0.0] * nbins
        self.total = 0.0
        self.weight = 1.0
        self.ref_ns: float | None = None

    def rebase(self, base_ns: int) -> float:
        """Keep ``ref_ns <= base_ns < ref_ns + bin_ns`` by shifting whole bins (folding what
        falls off either end into the edge bins). Returns the new ``ref_ns``."""
        if self.ref_ns is None:
            self.ref_ns = float(base_ns)
            return self.ref_ns
        k = math.floor((base_ns - self.ref_ns) / self.bin_ns)
        if k == 0:
            return self.ref_ns
        n = self.nbins
        if k > 0:
            head = sum(self.bins[: min(k, n - 1) + 1])
            self.bins = [head, *self.bins[min(k, n - 1) + 1 :]] + [0.0] * min(k, n - 1)
        else:
            m = min(-k, n - 1)
            tail = sum(self.bins[n - 1 - m :])
            self.bins = [0.0] * m + self.bins[: n - 1 - m] + [tail]
        self.ref_ns += k * self.bin_ns
        return self.ref_ns

    def add(self, delay_ns: int, base_ns: int) -> None:
        """Count one ``arrival − send``; ``base_ns`` is the current base offset."""
        ref_ns = self.rebase(base_ns)
        self.weight /= self.forget
        index = min(self.nbins - 1, max(0, int((delay_ns - ref_ns) // self.bin_ns)))
        self.bins[index] += self.weight
        self.total += self.weight
        if self.weight > 1e12:
            scale = 1.0 / self.weight
            self.bins = [b * scale for b in self.bins]
            self.total *= scale
            self.weight = 1.0

    def quantile_ns(self, q: float) -> float | None:
        """Upper edge of the bin holding quantile ``q`` (conservative), None if empty."""
        if self.ref_ns is None or self.total <= 0.0:
            return None
        threshold = q * self.total
        acc = 0.0
        for index, value in enumerate(self.bins):
            acc += value
            if acc >= threshold:
                return self.ref_ns + (index + 1) * self.bin_ns
        return self.ref_ns + self.nbins * self.bin_ns  # pragma: no cover - float rounding

    def clear(self) -> None:
        self.bins = [0.0] * self.nbins
        self.total = 0.0
        self.weight = 1.0
        self.ref_ns = None


class JitterBuffer(Generic[T]):
    """Playout buffer for one fixed-rate stream; see the module docstring."""

    def __init__(self, config: JitterConfig | None = None) -> None:
        self.config = config if config is not None else JitterConfig()
        cfg = self.config
        self._period = cfg.period_ns
        bin_ns = cfg.histogram_bin_ms * _NS_PER_MS
        nbins = math.ceil(cfg.max_delay_ms / cfg.histogram_bin_ms) + 2
        forget = 0.5 ** (cfg.period_ns / (cfg.forget_half_life_ms * _NS_PER_MS))
        self._hist = _DelayHistogram(bin_ns, nbins, forget)
        self._base_window_ns = int(cfg.base_window_ms * _NS_PER_MS)
        self._min_ns = int(cfg.min_delay_ms * _NS_PER_MS)
        self._max_ns = int(cfg.max_delay_ms * _NS_PER_MS)
        self._fixed_ns = int(cfg.fixed_delay_ms * _NS_PER_MS)
        # counters (kept across reset)
        self._released = self._concealed = self._lost = self._late = 0
        self._duplicate = self._reordered = self._too_old = self._too_new = 0
        self._skipped = self._stretched = self._resyncs = 0
        self._clear_stream()

    # ------------------------------------------------------------------ state

    def _clear_stream(self) -> None:
        self._anchored = False
        self._buffer: dict[int, _Entry[T]] = {}
        self._seen: set[int] = set()  # extended seqs received within the window
        self._missing: set[int] = set()  # played as lost, may still arrive late
        self._highest = 0  # extended seq of the newest sample seen
        self._next_seq = 0  # extended seq due in the next slot
        self._next_slot_ns = 0
        self._base: deque[tuple[int, int]] = deque()  # (arrival_ns, d) increasing d
        self._hist.clear()
        self._target_cache: int | None = None
        self._implied_ns = 0.0  # EWMA of playout(seq) − send(seq)
        self._slots_since_adjust = 0
        self._missing_run = 0
        self._last: T | None = None
        self._strays: list[int] = []  # extended seqs of consecutive strays

    def reset(self) -> None:
        """Forget the stream (buffered samples, delay history, playout grid); counters stay.
        Call when the sender restarted or a new session epoch began; the next ``push``
        re-anchors the buffer."""
        self._clear_stream()

    @property
    def depth(self) -> int:
        return len(self._buffer)

    @property
    def base_offset_ns(self) -> int:
        """Minimum ``arrival − send`` over the base window (clock offset + fastest path)."""
        return self._base[0][1] if self._base else 0

    @property
    def target_delay_ns(self) -> int:
        """Delay the buffer aims to add above the base offset."""
        mode = self.config.mode
        if mode == "passthrough":
            return 0
        if mode == "fixed":
            return self._fixed_ns
        if self._target_cache is None:
            q = self._hist.quantile_ns(self.config.quantile)
            raw = self._min_ns if q is None else math.ceil(q) - self.base_offset_ns
            self._target_cache = min(self._max_ns, max(self._min_ns, raw))
        return self._target_cache

    @property
    def effective_delay_ns(self) -> int:
        """Delay currently realised by the playout grid above the base offset."""
        if not self._anchored or self.config.mode == "passthrough":
            return 0
        return round(self._implied_ns) - self.base_offset_ns

    def next_pop_ns(self) -> int | None:
        """When the next slot is due (the caller's timer); None before the first sample.
        In passthrough mode there are no slots: 0 when a sample is waiting, else None."""
        if not self._anchored:
            return None
        if self.config.mode == "passthrough":
            return 0 if self._buffer else None
        return self._next_slot_ns

    def stats(self) -> JitterStats:
        return JitterStats(
            depth=self.depth,
            target_delay_ns=self.target_delay_ns,
            effective_delay_ns=self.effective_delay_ns,
            base_offset_ns=self.base_offset_ns,
            released=self._released,
            concealed=self._concealed,
            lost=self._lost,
            late=self._late,
            duplicate=self._duplicate,
            reordered=self._reordered,
            too_old=self._too_old,
            too_new=self._too_new,
            skipped=self._skipped,
            stretched=self._stretched,
            resyncs=self._resyncs,
        )

    # ------------------------------------------------------------------ push

    def _unwrap(self, seq: int) -> int:
        diff = (seq - self._highest) % SEQ_MODULUS
        if diff >= _HALF:
            diff -= SEQ_MODULUS
        return self._highest + diff

    def _observe_delay(self, send_ns: int, arrival_ns: int) -> None:
        d = arrival_ns - send_ns
        base = self._base
        while base and base[0][0] < arrival_ns - self._base_window_ns:
            base.popleft()
        while base and base[-1][1] >= d:
            base.pop()
        base.append((arrival_ns, d))
        if self.config.mode == "adaptive":
            self._hist.add(d, base[0][1])
            self._target_cache = None

    def _playout_of(self, ext: int) -> int:
        return self._next_slot_ns + (ext - self._next_seq) * self._period

    def _anchor(self, ext: int, send_ns: int, arrival_ns: int) -> None:
        self._anchored = True
        self._highest = ext
        self._next_seq = ext
        self._observe_delay(send_ns, arrival_ns)
        self._next_slot_ns = arrival_ns + self.target_delay_ns
        self._implied_ns = float(self._next_slot_ns - send_ns)
        self._slots_since_adjust = 0

    def push(self, seq: int, send_ns: int, arrival_ns: int, item: T) -> PushResult:
        """Offer one received sample: ``seq`` is the u32 sequence number, ``send_ns`` the
        sender's clock, ``arrival_ns`` ours (the same clock as ``pop``'s ``now_ns``)."""
        seq %= SEQ_MODULUS
        if not self._anchored:
            self._anchor(seq, send_ns, arrival_ns)
            return self._accept(seq, send_ns, arrival_ns, item)
        ext = self._unwrap(seq)
        window = self.config.capacity
        if ext < self._next_seq - window or ext >= self._next_seq + window:
            return self._stray(ext, seq, send_ns, arrival_ns, item)
        self._strays.clear()
        if ext in self._seen:
            self._duplicate += 1
            return PushResult.DUPLICATE
        self._seen.add(ext)
        if self.config.mode != "passthrough":
            self._implied_ns += (self._playout_of(ext) - send_ns - self._implied_ns) / 16
        self._observe_delay(send_ns, arrival_ns)
        if ext < self._next_seq:
            self._late += 1
            if ext in self._missing:
                self._missing.discard(ext)
                self._lost -= 1
            return PushResult.LATE
        return self._accept(ext, send_ns, arrival_ns, item)

    def _accept(self, ext: int, send_ns: int, arrival_ns: int, item: T) -> PushResult:
        self._seen.add(ext)
        if ext < self._highest:
            self._reordered += 1
        self._highest = max(self._highest, ext)
        self._buffer[ext] = _Entry(send_ns, arrival_ns, item)
        return PushResult.ACCEPTED

    def _stray(self, ext: int, seq: int, send_ns: int, arrival_ns: int, item: T) -> PushResult:
        too_old = ext < self._next_seq
        strays = self._strays
        if strays and ext != strays[-1] + 1:
            strays.clear()
        strays.append(ext)
        if len(strays) < self.config.resync_after_samples:
            if too_old:
                self._too_old += 1
                return PushResult.TOO_OLD
            self._too_new += 1
            return PushResult.TOO_NEW
        # The sender restarted (or we were cut off for longer than the window): start over.
        self._resyncs += 1
        self._clear_stream()
        self._anchor(seq, send_ns, arrival_ns)
        self._accept(seq, send_ns, arrival_ns, item)
        return PushResult.RESYNC

    # ------------------------------------------------------------------ pop

    def pop(self, now_ns: int) -> Release[T] | None:
        """The next due slot, or None if none is due at ``now_ns``. Returns one slot per call;
        a caller that fell behind calls again until None."""
        if not self._anchored:
            return None
        if self.config.mode == "passthrough":
            return self._pop_passthrough(now_ns)
        if now_ns < self._next_slot_ns:
            return None
        slot_ns = self._next_slot_ns
        self._next_slot_ns += self._period
        self._slots_since_adjust += 1
        change = 0
        if self._slots_since_adjust >= self.config.adjust_interval_periods:
            error = self.effective_delay_ns - self.target_delay_ns
            if error < 0:
                # Repeat this slot: everything after plays one period later.
                self._slots_since_adjust = 0
                self._stretched += 1
                self._concealed += 1
                self._implied_ns += self._period
                return Release(
                    playout_ns=slot_ns,
                    seq=self._next_seq % SEQ_MODULUS,
                    item=None,
                    concealed=True,
                    periods_missing=self._missing_run + 1,
                    extrapolate=False,
                    last=self._last,
                    reason="stretch",
                    delay_change_ns=self._period,
                )
            if error >= self._period + self._period // 4:
                # Skip one sample: everything after plays one period earlier.
                self._slots_since_adjust = 0
                self._drop_slot(self._next_seq)
                self._next_seq += 1
                self._implied_ns -= self._period
                change = -self._period
        ext = self._next_seq
        self._next_seq += 1
        entry = self._buffer.pop(ext, None)
        self._prune(ext)
        if entry is None:
            self._missing.add(ext)
            self._lost += 1
            self._concealed += 1
            self._missing_run += 1
            return Release(
                playout_ns=slot_ns,
                seq=ext % SEQ_MODULUS,
                item=None,
                concealed=True,
                periods_missing=self._missing_run,
                extrapolate=self._missing_run <= self.config.max_conceal_periods,
                last=self._last,
                reason="lost",
                delay_change_ns=change,
            )
        return self._release(slot_ns, ext, entry, 0, change)

    def _release(
        self, slot_ns: int, ext: int, entry: _Entry[T], gap: int, change: int
    ) -> Release[T]:
        self._released += 1
        self._missing_run = 0
        self._last = entry.item
        return Release(
            playout_ns=slot_ns,
            seq=ext % SEQ_MODULUS,
            item=entry.item,
            concealed=False,
            periods_missing=gap,
            extrapolate=False,
            last=entry.item,
            reason="sample",
            send_ns=entry.send_ns,
            arrival_ns=entry.arrival_ns,
            delay_change_ns=change,
        )

    def _drop_slot(self, ext: int) -> None:
        """Consume ``ext`` without playing it (a skip)."""
        if self._buffer.pop(ext, None) is not None:
            self._skipped += 1
        else:
            self._missing.add(ext)
            self._lost += 1
        self._prune(ext)

    def _prune(self, played: int) -> None:
        old = played - self.config.capacity
        self._seen.discard(old)
        self._missing.discard(old)

    def _pop_passthrough(self, now_ns: int) -> Release[T] | None:
        if not self._buffer:
            return None
        ext = min(self._buffer)
        entry = self._buffer.pop(ext)
        gap = ext - self._next_seq
        for skipped in range(self._next_seq, ext):
            self._missing.add(skipped)
            self._prune(skipped)
        self._lost += gap
        self._next_seq = ext + 1
        self._prune(ext)
        return self._release(now_ns, ext, entry, gap, 0)
