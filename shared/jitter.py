"""Jitter buffer for fixed-rate streams (spec 06). Pure: arrival and playout times are arguments.

The sender stamps every sample with a u32 sequence number and its own monotonic send time.
The buffer plays samples out on a grid of slots exactly one period apart (the receiver's
ticks); each sample goes to the first slot at or after its *grid time* plus the delay::

    grid(seq)    = seq × period + phase                        (phase ≈ send(seq) − seq × period)
    playout(seq) = grid(seq) + base_offset + target_delay      (rounded up to a slot: < +period)

``phase`` tracks the sender's own schedule with hysteresis: it is re-anchored to
``send − seq × period`` of a sample whenever that differs from it by more than half a period,
so ``|grid − send| <= period/2`` always. A nominal-rate sender with send-time jitter below half
a period never moves it (its samples land one per slot, however jittery); a slower sender, one
that misses deadlines and re-anchors its schedule, or one that stalls moves it forward and
its samples are still played at their send times. Delays (base offset, histogram) are
measured against the grid time, so the target also covers the sender's send-time jitter.

where ``base_offset`` is the minimum of ``arrival − send`` over a recent window (it absorbs the
unknown clock offset between the two machines, so no clock sync is needed) and
``target_delay`` is what the buffer adds to cover delay variation:

- ``adaptive`` (WebRTC NetEQ style): relative delay ``arrival − send − base_offset`` goes into a
  histogram with exponential forgetting; the target is its ``quantile`` (0.95), clamped to
  ``[min_delay_ms, max_delay_ms]``. It shrinks again once a burst of jitter has been forgotten.
- ``fixed``: the target is ``fixed_delay_ms``.
- ``passthrough``: no added delay; ``pop`` hands out each new in-order sample at once.

So the grid follows the sender's *send times*, not its sequence numbers: a real sender at a
slightly lower rate than nominal, or one that misses deadlines and re-anchors its schedule
(``shared.loop.DeadlineLoop`` on a loaded machine) or stalls, sends sequence number n later
than ``n × period`` — its samples are still played one by one at their send time plus the
delay, the slots it left empty are concealment slots (``Release.reason == "lost"`` at the
time: a slot whose sample was not there), and nothing is counted *lost* or *late* for that.
Sequence numbers only give the order (a sample older than one already played is late) and
tell real losses: a seq is counted ``lost`` once a newer one has been played without it
(and uncounted if it still arrives, late). ``idle`` counts concealment slots no missing seq
accounts for (the sender sent nothing then). If a sender bursts (catches up several
deadlines at once), samples due in the same slot collapse to the newest; the older are
counted as ``skipped``.

The grid never jumps: when the realised delay must grow, one slot is *repeated* (a concealment
release with ``reason="stretch"``: hold the last sample); when it must shrink, one sample is
*skipped* (the two samples due in this and the next slot collapse to the newer); at most one such step every ``adjust_interval_periods`` slots, and each is reported
(``Release.delay_change_ns``). So released slots are always exactly ``period_ns`` apart, and
for a nominal-rate sender consecutive real samples are one period apart and ``playout − send``
is constant whenever nothing is lost or adjusted, whatever the reordering; for an off-nominal
sender ``playout − send`` is within ``[−period/2, 1.5 period)`` of the grid delay.

Public interface::

    JitterConfig(...)                                   # frozen pydantic model
    JitterBuffer[T](config)
        .push(seq, send_ns, arrival_ns, item) -> PushResult
        .pop(now_ns) -> Release[T] | None               # call until None each tick
        .next_pop_ns() -> int | None                    # when the next slot is due
        .reset()                                        # sender restarted / new session epoch
        .stats() -> JitterStats
        .target_delay_ns / .effective_delay_ns / .base_offset_ns / .depth

A sample whose slot has already been played, or older than one already played, is *late* and
dropped. A slot with no sample is a concealment release: the caller extrapolates from the last velocity while
``Release.extrapolate`` is true (at most ``max_conceal_periods`` slots), then holds the last
sample. A sequence number more than ``capacity`` away from the playout point (the last one
played, plus the slots concealed since) is a stray; after
``resync_after_samples`` consecutive strays with consecutive sequence numbers the buffer
re-anchors on them (the sender restarted) instead of dropping the new stream as too old.
A sample whose ``arrival − send`` is more than ``max_time_jump_ms`` away from the base offset
is a stray the same way (its send time cannot be true of this stream: one far in the future
would otherwise sit at the head of the playout order and hold every later sample behind it,
freezing the stream while the receiver believes it is following; one far in the past would
drive the adaptive target to its maximum); a sender whose clock really jumped is re-anchored
on after ``resync_after_samples`` consecutive ones.
"""

from __future__ import annotations

import enum
import heapq
import math
from collections import Counter, deque
from dataclasses import dataclass
from typing import Generic, Literal, Self, TypeVar

from pydantic import Field, model_validator

from shared.config import Frozen

T = TypeVar("T")

SEQ_MODULUS = 1 << 32
TARGET_SAMPLE_SLOTS = 100  # the target is sampled every 100 slots (0.1 s at 1 kHz) ...
TARGET_HISTORY = 36_000  # ... over the last hour, for its median (JitterStats)
TARGET_MEDIAN_STEP_NS = 10_000  # ... to the nearest 10 µs
_HALF = SEQ_MODULUS // 2
_WIDEN_MAX = 8  # concealed slots widen the accepted window by at most 8 × capacity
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
    max_time_jump_ms: float = Field(
        default=1000.0,
        gt=0.0,
        description="a sample whose arrival − send differs from the stream's base offset by "
        "more than this is implausible: a stray, like an out-of-window sequence number",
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
    concealed: int  # concealment slots (no sample due: lost, late, sender idle, stretch)
    lost: int  # seqs passed over (a newer one played) that never arrived later
    late: int  # samples that arrived after their slot
    duplicate: int
    reordered: int  # accepted samples older than the newest seen
    too_old: int
    too_new: int
    skipped: int  # samples dropped: a newer one due in the same slot (delay shrink, burst)
    stretched: int  # slots inserted to grow the delay
    resyncs: int
    idle: int = 0  # concealment slots no missing seq accounts for (sender sent nothing)
    # the median of the target over the run (sampled every TARGET_SAMPLE_SLOTS slots): what
    # the buffer added typically, beside the current value (an adaptive target moves)
    target_delay_p50_ns: int = 0


@dataclass(slots=True)
class _Entry(Generic[T]):
    send_ns: int
    arrival_ns: int
    item: T
    grid_ns: int  # send time snapped to the sender's tracked phase (see ``_grid_of``)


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
        self._max_jump_ns = int(cfg.max_time_jump_ms * _NS_PER_MS)
        self._min_ns = int(cfg.min_delay_ms * _NS_PER_MS)
        self._max_ns = int(cfg.max_delay_ms * _NS_PER_MS)
        self._fixed_ns = int(cfg.fixed_delay_ms * _NS_PER_MS)
        # counters (kept across reset)
        self._released = self._concealed = self._lost = self._late = 0
        self._duplicate = self._reordered = self._too_old = self._too_new = 0
        self._skipped = self._stretched = self._resyncs = self._idle = 0
        self._slots = 0
        # the sampled targets (newest TARGET_HISTORY) and how often each value occurs, so the
        # median walks the distinct values instead of sorting the history: stats() is called
        # by every status message, and sorting an hour's 36 000 samples took milliseconds
        self._target_hist: deque[int] = deque()
        self._target_counts: Counter[int] = Counter()
        self._clear_stream()

    # ------------------------------------------------------------------ state

    def _clear_stream(self) -> None:
        self._anchored = False
        self._buffer: dict[int, _Entry[T]] = {}
        self._heap: list[int] = []  # extended seqs buffered (min-heap; may hold stale ones)
        self._seen: set[int] = set()  # extended seqs received within the window
        self._missing: set[int] = set()  # passed over as lost, may still arrive late
        self._highest = 0  # extended seq of the newest sample seen
        self._floor = 0  # extended seq of the newest sample played (or anchor − 1)
        self._next_slot_ns = 0
        self._delay_ns = 0  # a sample is due in the first slot >= its grid time + this
        self._phase_ns = 0  # the sender's schedule: grid(ext) = ext × period + this
        self._base: deque[tuple[int, int]] = deque()  # (arrival_ns, d) increasing d
        self._hist.clear()
        self._target_cache: int | None = None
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
        """Delay currently realised by the playout grid above the base offset (a sample is
        played in the first slot at or after its send time + base offset + this)."""
        if not self._anchored or self.config.mode == "passthrough":
            return 0
        return self._delay_ns - self.base_offset_ns

    def next_pop_ns(self) -> int | None:
        """When the next slot is due (the caller's timer); None before the first sample.
        In passthrough mode there are no slots: 0 when a sample is waiting, else None."""
        if not self._anchored:
            return None
        if self.config.mode == "passthrough":
            return 0 if self._buffer else None
        return self._next_slot_ns

    def _sample_target(self, target_ns: int) -> None:
        # to the nearest 10 µs: the target follows the base offset, which is any ns value, so
        # the distinct values (what the median walks) stay a few hundred
        value = (target_ns + TARGET_MEDIAN_STEP_NS // 2) // TARGET_MEDIAN_STEP_NS
        value *= TARGET_MEDIAN_STEP_NS
        hist, counts = self._target_hist, self._target_counts
        hist.append(value)
        counts[value] += 1
        if len(hist) > TARGET_HISTORY:
            old = hist.popleft()
            counts[old] -= 1
            if not counts[old]:
                del counts[old]

    def _target_median(self) -> int:
        """The median of the sampled targets (the upper one of an even count; 10 µs steps)."""
        n = len(self._target_hist)
        if not n:
            return self.target_delay_ns
        k = n // 2
        for value in sorted(self._target_counts):
            k -= self._target_counts[value]
            if k < 0:
                return value
        raise AssertionError("unreachable: the counts add up to the history's length")

    def stats(self) -> JitterStats:
        return JitterStats(
            target_delay_p50_ns=self._target_median(),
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
            idle=self._idle,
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

    def _grid_of(self, ext: int, send_ns: int) -> int:
        """``send_ns`` snapped to the sender's tracked schedule (re-anchored when off by more
        than half a period)."""
        base = ext * self._period
        if abs(send_ns - base - self._phase_ns) > self._period // 2:
            self._phase_ns = send_ns - base
        return base + self._phase_ns

    def _anchor(self, ext: int, send_ns: int, arrival_ns: int) -> None:
        self._anchored = True
        self._highest = ext
        self._floor = ext - 1
        self._phase_ns = send_ns - ext * self._period
        self._observe_delay(send_ns, arrival_ns)
        self._next_slot_ns = arrival_ns + self.target_delay_ns
        self._delay_ns = self._next_slot_ns - send_ns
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
        nxt = self._floor + 1  # the slots concealed since then count as played over
        # the slots concealed since the last play widen the window ahead, by at most its
        # size × _WIDEN_MAX (the seen/missing sets and ``pop``'s walk over passed seqs stay
        # bounded: a long outage of a sender that kept counting re-anchors on its strays)
        if ext < nxt - window or ext >= nxt + min(self._missing_run, _WIDEN_MAX * window) + window:
            return self._stray(ext, seq, send_ns, arrival_ns, item)
        if ext in self._seen:
            self._strays.clear()
            self._duplicate += 1
            return PushResult.DUPLICATE
        if self._implausible_time(send_ns, arrival_ns):
            return self._stray(ext, seq, send_ns, arrival_ns, item)
        self._strays.clear()
        self._seen.add(ext)
        grid_ns = self._grid_of(ext, send_ns)
        self._observe_delay(grid_ns, arrival_ns)
        if ext <= self._floor or (
            self.config.mode != "passthrough"
            and grid_ns + self._delay_ns <= self._next_slot_ns - self._period
        ):
            # older than a sample already played, or the slot it was due in is gone
            self._late += 1
            if ext in self._missing:
                self._missing.discard(ext)
                self._lost -= 1
            return PushResult.LATE
        if len(self._buffer) >= self.config.capacity:
            # full (a nominal stream holds max_delay_ms < capacity periods): refuse the excess
            self._too_new += 1
            return PushResult.TOO_NEW
        return self._accept(ext, send_ns, arrival_ns, item, grid_ns)

    def _implausible_time(self, send_ns: int, arrival_ns: int) -> bool:
        """Whether ``arrival − send`` is further than ``max_time_jump_ms`` from the base
        offset of the last ``base_window_ms`` (a send time far in the future would hold every
        later sample behind it in the playout order; one far in the past would drive the
        adaptive target to its maximum). Without a recent base there is nothing to judge by."""
        base = self._base
        if not base or base[-1][0] < arrival_ns - self._base_window_ns:
            return False
        return abs(arrival_ns - send_ns - base[0][1]) > self._max_jump_ns

    def _accept(
        self, ext: int, send_ns: int, arrival_ns: int, item: T, grid_ns: int | None = None
    ) -> PushResult:
        self._seen.add(ext)
        if ext < self._highest:
            self._reordered += 1
        self._highest = max(self._highest, ext)
        grid = send_ns if grid_ns is None else grid_ns
        self._buffer[ext] = _Entry(send_ns, arrival_ns, item, grid)
        heapq.heappush(self._heap, ext)
        return PushResult.ACCEPTED

    def _stray(self, ext: int, seq: int, send_ns: int, arrival_ns: int, item: T) -> PushResult:
        too_old = ext <= self._floor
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
        self._slots += 1
        if self._slots % TARGET_SAMPLE_SLOTS == 0:
            self._sample_target(self.target_delay_ns)
        change = 0
        shrink = False
        if self._slots_since_adjust >= self.config.adjust_interval_periods:
            error = self.effective_delay_ns - self.target_delay_ns
            if error < 0:
                # Insert this slot: everything after plays one period later.
                self._slots_since_adjust = 0
                self._stretched += 1
                self._concealed += 1
                self._delay_ns += self._period
                return Release(
                    playout_ns=slot_ns,
                    seq=(self._floor + 1) % SEQ_MODULUS,
                    item=None,
                    concealed=True,
                    periods_missing=self._missing_run + 1,
                    extrapolate=False,
                    last=self._last,
                    reason="stretch",
                    delay_change_ns=self._period,
                )
            if error >= self._period + self._period // 4:
                # Shrink: what was due in the next slot is due now (the older one skipped)
                # — only done when that sample is here (else tried again next slot).
                shrink = True
        # the newest buffered sample due in this slot; older ones due too are skipped
        due_by = slot_ns - self._delay_ns  # grid time limit
        if shrink:
            due_by += self._period
        heap, buffer = self._heap, self._buffer
        ext = -1
        entry: _Entry[T] | None = None
        while heap:
            top = heap[0]
            cand = buffer.get(top)
            if cand is None:  # stale heap entry
                heapq.heappop(heap)
                continue
            if cand.grid_ns > due_by:
                break
            heapq.heappop(heap)
            del buffer[top]
            if entry is not None:
                self._skipped += 1
            ext, entry = top, cand
        if shrink and entry is not None and entry.grid_ns > due_by - self._period:
            self._slots_since_adjust = 0
            self._delay_ns -= self._period
            change = -self._period
        if entry is None:
            self._concealed += 1
            self._missing_run += 1
            return Release(
                playout_ns=slot_ns,
                seq=(self._floor + self._missing_run) % SEQ_MODULUS,
                item=None,
                concealed=True,
                periods_missing=self._missing_run,
                extrapolate=self._missing_run <= self.config.max_conceal_periods,
                last=self._last,
                reason="lost",
                delay_change_ns=change,
            )
        passed = ext - self._floor - 1  # seqs passed over; those never seen are lost
        self._idle += max(0, self._missing_run - passed)
        for gone in range(self._floor + 1, ext):
            if gone not in self._seen:
                self._missing.add(gone)
                self._lost += 1
        self._advance(ext)
        return self._release(slot_ns, ext, entry, 0, change)

    def _advance(self, ext: int) -> None:
        """``ext`` was played: move the floor and forget what left the window."""
        cap = self.config.capacity
        for old in range(max(self._floor + 1, ext - 2 * cap) - cap, ext + 1 - cap):
            self._seen.discard(old)
            self._missing.discard(old)
        self._floor = ext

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

    def _pop_passthrough(self, now_ns: int) -> Release[T] | None:
        if not self._buffer:
            return None
        ext = min(self._buffer)
        entry = self._buffer.pop(ext)
        gap = ext - self._floor - 1
        for skipped in range(self._floor + 1, ext):
            if skipped not in self._seen:
                self._missing.add(skipped)
                self._lost += 1
        self._advance(ext)
        return self._release(now_ns, ext, entry, gap, 0)
