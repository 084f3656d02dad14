"""The model-update send queue and its receiver-side reassembly (spec 06, "Priorities"). Pure.

Sender::

    q = ModelSendQueue(budget_bytes_per_s=2e6, burst_bytes=64_000, chunk_bytes=16_000)
    q.put(object_id, version, payload, priority_hint=0) -> PutResult
    q.update_priorities(contact_ids, distances_m)       # from the twin, whenever it changes
    q.pop_ready(now_ns) -> list[Chunk]                  # what the byte budget allows now
    q.next_ready_ns(now_ns) -> int | None               # when to call pop_ready again
    q.discard(object_id); len(q); q.pending_bytes

Order of service, per chunk: lower ``priority_hint`` first (a coarse class, default 0), then
objects in contact, then nearer to the operator's end-effector (unknown distance: last), then
smaller payloads, then first come. A payload is cut into ``chunk_bytes`` pieces and the choice is
made again before every chunk, so an urgent small update never waits behind more than the one
chunk already handed out. A newer version of an object replaces its queued older one (also one
half sent: the receiver drops that partial payload). A token bucket (``budget_bytes_per_s``,
depth ``burst_bytes``) bounds the bytes handed out, each chunk costing its data plus
``chunk_overhead_bytes``.

Receiver::

    a = ChunkAssembler(timeout_ns=2_000_000_000)
    a.add(chunk, now_ns) -> Assembled | None            # raises WireError on inconsistent chunks
    a.expire(now_ns) -> list[Incomplete]                # partial payloads that timed out
    a.last_version(object_id) -> int | None

``Assembled.skipped_versions`` > 0 means versions in between were never completed here (the
sender replaced them, or they were lost): the caller fetches a snapshot if it needs them.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from itertools import count

from shared.errors import ConfigError, WireError
from shared.wire.messages import ModelChunk

_NS_PER_S = 1_000_000_000


#: One piece of a model-update payload: ``data`` is bytes ``[index·chunk_bytes, …)`` of a
#: payload of ``total_bytes`` in ``count`` pieces. It is the wire message itself, so what
#: :meth:`ModelSendQueue.pop_ready` hands out goes straight to ``encode_message``.
Chunk = ModelChunk


class PutResult(enum.Enum):
    QUEUED = "queued"
    REPLACED = "replaced"  # an older queued version of the object was dropped
    STALE = "stale"  # not newer than a version already put: ignored


@dataclass(slots=True)
class _Pending:
    object_id: int
    version: int
    payload: bytes
    hint: int
    order: int
    count: int
    next_index: int = 0


class ModelSendQueue:
    """Priority queue with chunking and a token-bucket byte budget; see the module docstring."""

    def __init__(
        self,
        budget_bytes_per_s: float,
        burst_bytes: int,
        chunk_bytes: int,
        chunk_overhead_bytes: int = 0,
    ) -> None:
        if not budget_bytes_per_s > 0 or not math.isfinite(budget_bytes_per_s):
            raise ConfigError(
                f"budget_bytes_per_s must be a positive number, got {budget_bytes_per_s!r}"
            )
        if chunk_bytes < 1:
            raise ConfigError(f"chunk_bytes must be >= 1, got {chunk_bytes}")
        if chunk_overhead_bytes < 0:
            raise ConfigError(f"chunk_overhead_bytes must be >= 0, got {chunk_overhead_bytes}")
        if burst_bytes < chunk_bytes + chunk_overhead_bytes:
            raise ConfigError(
                f"burst_bytes must hold one chunk (chunk_bytes + chunk_overhead_bytes = "
                f"{chunk_bytes + chunk_overhead_bytes}), got {burst_bytes}"
            )
        self.budget_bytes_per_s = float(budget_bytes_per_s)
        self.burst_bytes = burst_bytes
        self.chunk_bytes = chunk_bytes
        self.chunk_overhead_bytes = chunk_overhead_bytes
        self._pending: dict[int, _Pending] = {}
        self._newest: dict[int, int] = {}
        self._contact: frozenset[int] = frozenset()
        self._distance_m: dict[int, float] = {}
        self._order = count()
        self._tokens = float(burst_bytes)
        self._refill_ns: int | None = None
        self.sent_bytes = 0
        self.replaced = 0

    # ------------------------------------------------------------------ input

    def put(
        self, object_id: int, version: int, payload: bytes, priority_hint: int = 0
    ) -> PutResult:
        """Queue ``payload`` as ``version`` of ``object_id``. Versions are increasing integers
        per object; one not newer than the newest put so far is STALE and ignored."""
        newest = self._newest.get(object_id)
        if newest is not None and version <= newest:
            return PutResult.STALE
        self._newest[object_id] = version
        pieces = max(1, -(-len(payload) // self.chunk_bytes))
        entry = _Pending(
            object_id, version, bytes(payload), priority_hint, next(self._order), pieces
        )
        replaced = self._pending.pop(object_id, None) is not None
        self._pending[object_id] = entry
        if replaced:
            self.replaced += 1
            return PutResult.REPLACED
        return PutResult.QUEUED

    def update_priorities(self, contact_ids: Iterable[int], distances: Mapping[int, float]) -> None:
        """``contact_ids`` replaces the set of touched objects; ``distances`` (metres from the
        operator's end-effector) updates the known distances of the objects it names."""
        self._contact = frozenset(contact_ids)
        self._distance_m.update(distances)

    def discard(self, object_id: int) -> bool:
        """Drop the queued update of ``object_id`` (e.g. the object was removed)."""
        return self._pending.pop(object_id, None) is not None

    def __len__(self) -> int:
        return len(self._pending)

    @property
    def pending_bytes(self) -> int:
        """Payload bytes not handed out yet."""
        return sum(
            len(p.payload) - min(len(p.payload), p.next_index * self.chunk_bytes)
            for p in self._pending.values()
        )

    # ------------------------------------------------------------------ output

    def _key(self, p: _Pending) -> tuple[int, int, float, int, int]:
        distance = self._distance_m.get(p.object_id, math.inf)
        return (p.hint, 0 if p.object_id in self._contact else 1, distance, len(p.payload), p.order)

    def _cost(self, p: _Pending) -> int:
        start = p.next_index * self.chunk_bytes
        return len(p.payload[start : start + self.chunk_bytes]) + self.chunk_overhead_bytes

    def _tokens_at(self, now_ns: int) -> float:
        if self._refill_ns is None:
            return self._tokens
        elapsed_ns = max(0, now_ns - self._refill_ns)
        return min(
            float(self.burst_bytes),
            self._tokens + elapsed_ns * self.budget_bytes_per_s / _NS_PER_S,
        )

    def _head(self) -> _Pending | None:
        if not self._pending:
            return None
        return min(self._pending.values(), key=self._key)

    def pop_ready(self, now_ns: int) -> list[Chunk]:
        """The chunks the budget allows at ``now_ns``, most urgent first (possibly none)."""
        self._tokens = self._tokens_at(now_ns)
        if self._refill_ns is None or now_ns > self._refill_ns:
            self._refill_ns = now_ns
        out: list[Chunk] = []
        order = sorted(self._pending.values(), key=self._key)
        for entry in order:
            while entry.next_index < entry.count:
                cost = self._cost(entry)
                if cost > self._tokens + 1e-6:  # float slack: next_ready_ns rounds up
                    return out  # strict priority: nothing overtakes a waiting head
                start = entry.next_index * self.chunk_bytes
                data = entry.payload[start : start + self.chunk_bytes]
                out.append(
                    Chunk(
                        entry.object_id,
                        entry.version,
                        entry.next_index,
                        entry.count,
                        len(entry.payload),
                        data,
                    )
                )
                self._tokens -= cost
                self.sent_bytes += cost
                entry.next_index += 1
            del self._pending[entry.object_id]
        return out

    def next_ready_ns(self, now_ns: int) -> int | None:
        """When the next chunk can go: ``now_ns`` if it can now, None if nothing is queued."""
        head = self._head()
        if head is None:
            return None
        missing = self._cost(head) - self._tokens_at(now_ns)
        if missing <= 0:
            return now_ns
        return now_ns + math.ceil(missing * _NS_PER_S / self.budget_bytes_per_s)


# ---------------------------------------------------------------------- receiver


@dataclass(frozen=True, slots=True)
class Assembled:
    """A complete payload. ``skipped_versions``: versions between the last one completed here
    and this one that were never completed (0 for the first version seen)."""

    object_id: int
    version: int
    payload: bytes
    skipped_versions: int


@dataclass(frozen=True, slots=True)
class Incomplete:
    """A partial payload given up on (timed out); fetch a snapshot of the object."""

    object_id: int
    version: int
    received_chunks: int
    count: int


@dataclass(slots=True)
class _Partial:
    version: int
    count: int
    total_bytes: int
    started_ns: int
    parts: dict[int, bytes] = field(default_factory=dict)


class ChunkAssembler:
    """Reassembles chunks per object; a newer version supersedes an older partial one."""

    def __init__(self, timeout_ns: int = 2_000_000_000) -> None:
        if timeout_ns <= 0:
            raise ConfigError(f"timeout_ns must be > 0, got {timeout_ns}")
        self.timeout_ns = timeout_ns
        self._partials: dict[int, _Partial] = {}
        self._complete: dict[int, int] = {}
        self.superseded = 0  # partial payloads dropped because a newer version started
        self.stale_chunks = 0  # chunks of versions older than one already seen

    def last_version(self, object_id: int) -> int | None:
        """The newest version of ``object_id`` completed here."""
        return self._complete.get(object_id)

    def add(self, chunk: Chunk, now_ns: int) -> Assembled | None:
        """Take one chunk; returns the payload when it completes. Raises WireError (and forgets
        the partial payload) when the chunk contradicts itself or its siblings."""
        c = chunk
        if not (0 <= c.index < c.count) or c.total_bytes < 0 or len(c.data) > c.total_bytes:
            self._partials.pop(c.object_id, None)
            raise WireError(
                f"chunk of object {c.object_id} v{c.version}: index {c.index} of {c.count}, "
                f"{len(c.data)} of {c.total_bytes} bytes is inconsistent"
            )
        done = self._complete.get(c.object_id)
        if done is not None and c.version <= done:
            self.stale_chunks += 1
            return None
        partial = self._partials.get(c.object_id)
        if partial is not None and c.version < partial.version:
            self.stale_chunks += 1
            return None
        if partial is not None and c.version > partial.version:
            self.superseded += 1
            partial = None
        if partial is None:
            partial = _Partial(c.version, c.count, c.total_bytes, now_ns)
            self._partials[c.object_id] = partial
        elif (partial.count, partial.total_bytes) != (c.count, c.total_bytes):
            del self._partials[c.object_id]
            raise WireError(
                f"chunk of object {c.object_id} v{c.version}: count/total {c.count}/"
                f"{c.total_bytes} differs from {partial.count}/{partial.total_bytes}"
            )
        partial.parts.setdefault(c.index, c.data)
        if len(partial.parts) < partial.count:
            return None
        del self._partials[c.object_id]
        payload = b"".join(partial.parts[i] for i in range(partial.count))
        if len(payload) != partial.total_bytes:
            raise WireError(
                f"object {c.object_id} v{c.version}: chunks hold {len(payload)} bytes, "
                f"header says {partial.total_bytes}"
            )
        skipped = 0 if done is None else c.version - done - 1
        self._complete[c.object_id] = c.version
        return Assembled(c.object_id, c.version, payload, skipped)

    def expire(self, now_ns: int) -> list[Incomplete]:
        """Give up on partial payloads started more than ``timeout_ns`` ago."""
        out = []
        for object_id, p in list(self._partials.items()):
            if now_ns - p.started_ns > self.timeout_ns:
                del self._partials[object_id]
                out.append(Incomplete(object_id, p.version, len(p.parts), p.count))
        return out

    def next_expiry_ns(self) -> int | None:
        """When ``expire`` will next have something to say (the caller's timer)."""
        if not self._partials:
            return None
        return min(p.started_ns for p in self._partials.values()) + self.timeout_ns + 1
