"""The transport contract, the hand-off inboxes, and the in-memory transport.

Daemon logic talks to a :class:`Transport`; it never sees Zenoh. Two implementations share the
interface:

- :class:`shared.zenoh_transport.ZenohTransport` — real Zenoh sessions, QoS per data class;
- :class:`MemoryTransport` — nodes of a :class:`MemoryNetwork`, with a per-direction routing hook
  (loss, delay, duplication from :mod:`netem`'s seeded impairment model) and a clock that is
  either real or simulated (the drawing benchmark steps it 1 ms at a time).

Callbacks (subscription sinks, queryable handlers, request completions) run on the transport's
own thread for Zenoh (in :meth:`MemoryNetwork.deliver_due` for memory). They must only hand data
off — use :class:`RingInbox` (latest values, for kinematics) or :class:`FifoInbox` (every
message, in order, for model and control).
"""

from __future__ import annotations

import heapq
import itertools
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from typing import Protocol

from shared.errors import TransportError


class DataClass(Enum):
    """The data classes of spec 01, each with its own QoS."""

    KINEMATIC = "kinematic"  # 1 kHz, best effort, REAL_TIME, DROP, express; skip on loss
    MODEL = "model"  # on change, reliable, DATA, BLOCK; must be recovered
    CONTROL = "control"  # low rate, reliable, INTERACTIVE_HIGH, BLOCK

    @property
    def reliable(self) -> bool:
        return self is not DataClass.KINEMATIC


@dataclass(frozen=True, slots=True)
class Received:
    """One sample as handed off by the transport: its key, payload and local arrival time."""

    key: str
    payload: bytes
    arrival_ns: int


Sink = Callable[[Received], None]
QueryHandler = Callable[[bytes], bytes | None]
RepliesCallback = Callable[[list[bytes]], None]


class Publisher(Protocol):
    def put(self, payload: bytes) -> None:
        """Send ``payload`` on this publisher's key with its data class's QoS. Thread-safe."""


class Subscription(Protocol):
    def undeclare(self) -> None:
        """Stop delivering to the sink (or stop answering, for a queryable)."""


class Transport(Protocol):
    """What a daemon needs from the network.

    All methods are thread-safe. ``now_ns`` is the transport's clock (monotonic, ns), the one
    used for ``Received.arrival_ns``.
    """

    def now_ns(self) -> int:
        """The clock that stamps arrivals (monotonic ns; simulated for memory transports)."""

    def publisher(self, key: str, data_class: DataClass) -> Publisher:
        """Declare a publisher on ``key`` for data of class ``data_class``."""

    def subscribe(self, key: str, sink: Sink) -> Subscription:
        """Deliver every sample whose key matches the expression ``key`` to ``sink``."""

    def queryable(self, key: str, handler: QueryHandler) -> Subscription:
        """Answer queries on ``key``; ``handler(request_payload)`` returns the reply payload
        (or None for no reply). It runs on the transport's thread: keep it quick."""

    def request(
        self, key: str, payload: bytes, on_replies: RepliesCallback, timeout_s: float = 2.0
    ) -> None:
        """Query ``key`` without blocking; ``on_replies`` is called once with every reply
        payload received before ``timeout_s`` (possibly none), on the transport's thread."""

    def close(self) -> None:
        """Undeclare everything and release the session. Idempotent."""


class RingInbox:
    """Latest-value hand-off for kinematics: keeps the newest ``maxlen`` samples.

    Used as a sink: ``transport.subscribe(key, inbox)``. The consumer calls :meth:`drain`
    once per control period. When the consumer falls behind, the oldest samples are
    overwritten (they would be superseded anyway) and counted in ``overwritten``.
    """

    def __init__(self, maxlen: int = 64) -> None:
        if maxlen < 1:
            raise ValueError(f"maxlen must be >= 1, got {maxlen}")
        self._items: deque[Received] = deque(maxlen=maxlen)
        self._lock = threading.Lock()
        self.received = 0
        self.overwritten = 0

    def __call__(self, sample: Received) -> None:
        with self._lock:
            if len(self._items) == self._items.maxlen:
                self.overwritten += 1
            self._items.append(sample)
            self.received += 1

    def drain(self) -> list[Received]:
        with self._lock:
            items = list(self._items)
            self._items.clear()
        return items


class FifoInbox:
    """Every-message, in-order hand-off for model and control data.

    ``wakeup`` (optional) is called after each append, e.g.
    ``lambda: loop.call_soon_threadsafe(event.set)`` to wake an asyncio task.
    """

    def __init__(self, wakeup: Callable[[], None] | None = None) -> None:
        self._items: deque[Received] = deque()
        self._wakeup = wakeup
        self.received = 0

    def __call__(self, sample: Received) -> None:
        self._items.append(sample)  # deque.append is atomic under the GIL
        self.received += 1
        if self._wakeup is not None:
            self._wakeup()

    def drain(self) -> list[Received]:
        out = []
        while True:
            try:
                out.append(self._items.popleft())
            except IndexError:
                return out

    def __len__(self) -> int:
        return len(self._items)


def key_matches(expr: str, key: str) -> bool:
    """Whether the concrete ``key`` matches the key expression ``expr`` (``*`` one chunk,
    ``**`` any number of chunks, as in Zenoh)."""
    return _match(expr.split("/"), key.split("/"))


def _match(pattern: list[str], chunks: list[str]) -> bool:
    if not pattern:
        return not chunks
    head, rest = pattern[0], pattern[1:]
    if head == "**":
        return any(_match(rest, chunks[i:]) for i in range(len(chunks) + 1))
    if not chunks:
        return False
    if head == "*" or head == chunks[0]:
        return _match(rest, chunks[1:])
    return False


class Direction(Protocol):
    """One direction of an impaired link (implemented by :mod:`netem`'s model)."""

    def submit(self, size_bytes: int, now_ns: int) -> list[int]:
        """Delivery times (ns) for a packet of ``size_bytes`` sent at ``now_ns``:
        empty when dropped, two entries when duplicated."""


@dataclass(order=True, slots=True)
class _InFlight:
    deliver_ns: int
    order: int
    action: Callable[[int], None] = field(compare=False)


class MemoryNetwork:
    """An in-process network of named nodes with a routing hook per direction.

    ``clock`` is the network's time source. With ``clock=None`` the network keeps its own
    simulated time, advanced by :meth:`deliver_due`. Packets of the reliable classes are never
    lost: a drop by the link model is turned into a retransmission ``retransmit_ns`` later
    (as TCP shows loss: as delay), and they stay in order per (sender, receiver, key).
    """

    def __init__(
        self,
        clock: Callable[[], int] | None = None,
        retransmit_ns: int = 20_000_000,
    ) -> None:
        self._clock = clock
        self._sim_now_ns = 0
        self._nodes: dict[str, MemoryTransport] = {}
        self._links: dict[tuple[str, str], Direction] = {}
        self._heap: list[_InFlight] = []
        self._order = itertools.count()
        self._last_reliable: dict[tuple[str, str, str], int] = {}
        self._retransmit_ns = retransmit_ns
        self._lock = threading.RLock()
        self.sent = 0
        self.dropped = 0
        self.partitioned: set[tuple[str, str]] = set()

    def now_ns(self) -> int:
        return self._clock() if self._clock is not None else self._sim_now_ns

    def node(self, name: str) -> MemoryTransport:
        """The transport of node ``name`` (created on first use)."""
        with self._lock:
            if name not in self._nodes:
                self._nodes[name] = MemoryTransport(self, name)
            return self._nodes[name]

    def set_link(self, src: str, dst: str, direction: Direction | None) -> None:
        """Impair packets from ``src`` to ``dst`` with ``direction`` (None: ideal, immediate)."""
        with self._lock:
            if direction is None:
                self._links.pop((src, dst), None)
            else:
                self._links[(src, dst)] = direction

    def partition(self, a: str, b: str, cut: bool = True) -> None:
        """Cut (or restore) both directions between ``a`` and ``b``: every packet is lost."""
        with self._lock:
            for pair in ((a, b), (b, a)):
                if cut:
                    self.partitioned.add(pair)
                else:
                    self.partitioned.discard(pair)

    def _delivery_times(
        self, src: str, dst: str, key: str, size: int, reliable: bool, now_ns: int
    ) -> list[int]:
        if (src, dst) in self.partitioned:
            return []
        link = self._links.get((src, dst))
        if link is None:
            times = [now_ns]
        elif not reliable:
            times = link.submit(size, now_ns)
        else:
            attempt_ns = now_ns
            times = link.submit(size, attempt_ns)
            for _ in range(64):
                if times:
                    break
                attempt_ns += self._retransmit_ns
                times = link.submit(size, attempt_ns)
            times = times[:1]  # TCP delivers a byte stream once
        if reliable and times:
            stream = (src, dst, key)
            t = max(times[0], self._last_reliable.get(stream, times[0]))
            self._last_reliable[stream] = t
            times = [t]
        return times

    def _send(
        self,
        src: str,
        key: str,
        payload: bytes,
        reliable: bool,
        make_action: Callable[[MemoryTransport], Callable[[int], None] | None],
    ) -> None:
        with self._lock:
            now = self.now_ns()
            self.sent += 1
            for name, node in self._nodes.items():
                if name == src or node.closed:
                    continue
                action = make_action(node)
                if action is None:
                    continue
                times = self._delivery_times(src, name, key, len(payload), reliable, now)
                if not times:
                    self.dropped += 1
                for t in times:
                    heapq.heappush(self._heap, _InFlight(t, next(self._order), action))

    def deliver_due(self, now_ns: int | None = None) -> int:
        """Deliver everything due at ``now_ns`` (default: the clock). With a simulated clock,
        ``now_ns`` also advances the network's time. Returns the number delivered."""
        with self._lock:
            if now_ns is None:
                now_ns = self.now_ns()
            elif self._clock is None:
                self._sim_now_ns = max(self._sim_now_ns, now_ns)
            due = []
            while self._heap and self._heap[0].deliver_ns <= now_ns:
                due.append(heapq.heappop(self._heap))
        for item in due:
            item.action(item.deliver_ns)
        return len(due)

    def pending(self) -> int:
        return len(self._heap)

    def next_delivery_ns(self) -> int | None:
        with self._lock:
            return self._heap[0].deliver_ns if self._heap else None


class _PendingRequest:
    """Bookkeeping of one in-memory request: completes once, with every answer in time."""

    def __init__(self, on_replies: RepliesCallback, deadline_ns: int) -> None:
        self._on_replies = on_replies
        self._deadline_ns = deadline_ns
        self._replies: list[bytes] = []
        self.outstanding = 0
        self.done = False

    def answered(self, replies: list[bytes], at_ns: int) -> None:
        if self.done:
            return
        if at_ns <= self._deadline_ns:
            self._replies.extend(replies)
        self.outstanding -= 1
        if self.outstanding <= 0:
            self.expire(at_ns)

    def expire(self, _at_ns: int) -> None:
        if not self.done:
            self.done = True
            self._on_replies(list(self._replies))


class _MemPublisher:
    def __init__(self, node: MemoryTransport, key: str, data_class: DataClass) -> None:
        self._node, self._key, self._class = node, key, data_class

    def put(self, payload: bytes) -> None:
        self._node._publish(self._key, payload, self._class)


class _MemSubscription:
    def __init__(self, registry: list[tuple[str, object]], entry: tuple[str, object]) -> None:
        self._registry, self._entry = registry, entry

    def undeclare(self) -> None:
        if self._entry in self._registry:
            self._registry.remove(self._entry)


class MemoryTransport:
    """One node of a :class:`MemoryNetwork`; same interface as the Zenoh transport."""

    def __init__(self, network: MemoryNetwork, name: str) -> None:
        self.network = network
        self.name = name
        self._subs: list[tuple[str, object]] = []
        self._queryables: list[tuple[str, object]] = []
        self.closed = False

    def now_ns(self) -> int:
        return self.network.now_ns()

    def publisher(self, key: str, data_class: DataClass) -> Publisher:
        self._check_open()
        if "*" in key:
            raise TransportError(f"a publisher needs a concrete key, got {key!r}")
        return _MemPublisher(self, key, data_class)

    def subscribe(self, key: str, sink: Sink) -> Subscription:
        self._check_open()
        entry = (key, sink)
        self._subs.append(entry)
        return _MemSubscription(self._subs, entry)

    def queryable(self, key: str, handler: QueryHandler) -> Subscription:
        self._check_open()
        entry = (key, handler)
        self._queryables.append(entry)
        return _MemSubscription(self._queryables, entry)

    def request(
        self, key: str, payload: bytes, on_replies: RepliesCallback, timeout_s: float = 2.0
    ) -> None:
        """Routed like a reliable message to every node with a matching queryable; replies
        come back over the reverse link. ``on_replies`` fires when the last answer arrives,
        or at the timeout with what arrived by then."""
        self._check_open()
        net = self.network
        sent_ns = net.now_ns()
        deadline_ns = sent_ns + int(timeout_s * 1e9)
        call = _PendingRequest(on_replies, deadline_ns)

        def make_action(node: MemoryTransport) -> Callable[[int], None] | None:
            handlers = [h for expr, h in node._queryables if key_matches(expr, key)]
            if not handlers:
                return None
            call.outstanding += 1

            def answer(at_ns: int) -> None:
                out = [r for r in (h(payload) for h in handlers) if r is not None]  # type: ignore[operator]
                size = sum(len(r) for r in out)
                with net._lock:
                    times = net._delivery_times(node.name, self.name, key, size, True, at_ns)
                    heapq.heappush(
                        net._heap,
                        _InFlight(
                            times[0] if times else deadline_ns,
                            next(net._order),
                            lambda t: call.answered(out, t),
                        ),
                    )

            return answer

        net._send(self.name, key, payload, True, make_action)
        with net._lock:
            at = deadline_ns if call.outstanding else sent_ns
            heapq.heappush(net._heap, _InFlight(at, next(net._order), call.expire))

    def close(self) -> None:
        self.closed = True
        self._subs.clear()
        self._queryables.clear()

    def _publish(self, key: str, payload: bytes, data_class: DataClass) -> None:
        self._check_open()

        def make_action(node: MemoryTransport) -> Callable[[int], None] | None:
            if not any(key_matches(expr, key) for expr, _ in node._subs):
                return None

            def deliver(at_ns: int) -> None:
                sample = Received(key, payload, at_ns)
                for expr, sink in list(node._subs):
                    if key_matches(expr, key):
                        sink(sample)  # type: ignore[operator]

            return deliver

        self.network._send(self.name, key, payload, data_class.reliable, make_action)

    def _check_open(self) -> None:
        if self.closed:
            raise TransportError(f"memory transport {self.name!r} is closed")
