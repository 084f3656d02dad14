"""The userspace link emulator: an asyncio forwarder for UDP and TCP driven by the model.

Thin shell around :class:`netem.model.Link`: the asyncio loop receives, asks the model when
each packet is due (``submit`` for datagrams, ``submit_stream`` for byte streams), and hands
the send to :class:`DeliveryScheduler`, a dedicated thread that sleeps until each absolute
deadline (``time.monotonic_ns``) with the kernel's timer slack cut to 1 µs. asyncio's own
timers round to the millisecond, so they are not used for delivery; a packet already due
(the ``ideal`` profile) is sent at once from the receiving callback.

Directions: the side that connects to the proxy's listening address is **A** (operator), the
target is **B** (remote): client → target uses ``a_to_b``, target → client uses ``b_to_a``.

* UDP: each client address gets its own upstream socket connected to the target, so the
  target's replies come back through the proxy to that client. Datagrams can be dropped,
  delayed, duplicated, reordered and rate-limited.
* TCP: each accepted connection gets one upstream connection; chunks are delayed and
  rate-limited only, in order; with the direction's ``tcp_loss = "retransmit"`` (default) a
  "lost" chunk is delivered one RTO later (what TCP's retransmission looks like from
  above), so the stream is never corrupted; ``tcp_loss = "none"`` exempts streams from loss.

Warm-up (``warmup_s``): for that long after the first packet, every packet gets the
profile's delay but no loss, duplication or reordering (:class:`netem.model.Warmup`). Why:
zenoh opens its UDP link once, with a handshake, when the session starts, and does not
retry it while the TCP link is up (checked with zenoh 1.10.2, docs/netem.md): on a path that
loses 50 % from the first packet the handshake rarely completes, the best-effort kinematics
silently ride TCP, and the emulated loss becomes retransmission delay. A warm-up emulates
applying tc netem to a link that is already up.

Link cuts (:mod:`netem.cut`): ``cuts`` (``--cut AT_S:DURATION_S``, after the first packet),
SIGUSR1 (toggles a cut) and ``cut_file`` (the link is cut while that file exists) black out
both directions: UDP datagrams are dropped, TCP streams held and released when the link
returns (``netem.cut`` says why); the stats JSON lists every cut with its monotonic start/end.

Each forwarder has its own :class:`~netem.model.Link` seeded from ``(seed, proto, index)``.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import ctypes
import dataclasses
import heapq
import ipaddress
import json
import os
import signal
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field

from netem.config import Profile
from netem.cut import LinkCut
from netem.model import Link, LinkDirection, Warmup, derive_seed
from shared.config import Frozen
from shared.errors import ConfigError, TransportError
from shared.wire.kinematic import find_sample_tail

Addr = tuple[str, int]
IMMEDIATE_NS = 30_000  # a packet due within 30 µs is sent from the receiving callback
# UDP receive buffers: an in-order link releases held datagrams in bursts, and a loaded
# machine can stall the loop for tens of ms; the default ~208 KiB holds only ~90 datagrams
# of 1.4 kB (the kernel caps the request at net.core.rmem_max)
UDP_RCVBUF_BYTES = 4 * 1024 * 1024
PR_SET_TIMERSLACK = 29
STREAM_CHUNK_BYTES = 65536
STREAM_PENDING_LIMIT_BYTES = 4 * 1024 * 1024
SAMPLES_KEPT = 20_000
CUT_POLL_S = 0.002  # a held TCP stream / a cut file is checked this often during a cut


def parse_addr(text: str) -> Addr:
    """``host:port`` or ``[v6]:port`` → ``(host, port)``; port 0 lets the OS choose."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) < 65536:
        raise ConfigError(f"address must look like '127.0.0.1:7448' or '[::1]:7448', got {text!r}")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    return host, int(port)


def format_addr(addr: Addr) -> str:
    host, port = addr[0], addr[1]
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


def parse_forward(spec: str) -> tuple[Addr, Addr]:
    """``LISTEN=TARGET`` → two addresses."""
    listen, sep, target = spec.partition("=")
    if not sep:
        raise ConfigError(f"a forward must look like 'LISTEN=TARGET', got {spec!r}")
    return parse_addr(listen), parse_addr(target)


def _family(host: str) -> socket.AddressFamily:
    try:
        return socket.AF_INET6 if ipaddress.ip_address(host).version == 6 else socket.AF_INET
    except ValueError:
        return socket.AF_INET  # a host name: resolved as IPv4


def _udp_socket(host: str) -> socket.socket:
    """A datagram socket for ``host``'s address family with the large receive buffer."""
    sock = socket.socket(_family(host), socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RCVBUF_BYTES)
    return sock


class ProxyConfig(Frozen):
    """What ``teleop-netem proxy`` runs."""

    profile: Profile
    udp: tuple[str, ...] = ()
    tcp: tuple[str, ...] = ()
    seed: int = 0
    stats_json: Path | None = None
    stats_interval_s: float = Field(default=1.0, gt=0.0)
    ready_file: Path | None = Field(
        default=None, description="JSON of the bound addresses, written once listening"
    )
    live: bool = True
    warmup_s: float = Field(
        default=0.0,
        ge=0.0,
        description="after the first packet, this long with the profile's delay but no loss, "
        "duplication or reordering (links establish before impairments start)",
    )
    tap_json: Path | None = Field(
        default=None,
        description="at exit, JSON of when each UDP datagram carrying a teleop kinematic "
        "sample was handed to the socket (direction, kind, seq, ns): the receive-latency tap",
    )
    cuts: tuple[tuple[float, float], ...] = Field(
        default=(),
        description="(at_s, duration_s) black-outs of both directions, after the first packet",
    )
    cut_file: Path | None = Field(
        default=None, description="the link is cut while this file exists (polled every 2 ms)"
    )


# --------------------------------------------------------------------------------------
# delivery


def _cut_timer_slack() -> None:
    """Ask Linux for 1 µs timer slack on this thread (default 50 µs); best effort."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_TIMERSLACK, 1, 0, 0, 0)
    except (OSError, AttributeError):
        return


class DeliveryScheduler:
    """A thread that runs callbacks at absolute ``time.monotonic_ns()`` deadlines, in
    deadline order (ties in submission order). It sleeps in a condition wait, never spins."""

    def __init__(self) -> None:
        self._heap: list[tuple[int, int, Callable[[], None]]] = []
        self._cond = threading.Condition()
        self._seq = 0
        self._running = False
        self._thread: threading.Thread | None = None
        self.lateness_us: collections.deque[float] = collections.deque(maxlen=SAMPLES_KEPT)
        self.errors = 0

    def start(self) -> None:
        self._running = True
        self._thread = threading.Thread(target=self._run, name="netem-delivery", daemon=True)
        self._thread.start()

    def stop(self, flush: bool = True) -> None:
        """Stop the thread; with ``flush`` the callbacks already due run first."""
        with self._cond:
            self._running = False
            self._cond.notify()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        if flush:
            now = time.monotonic_ns()
            while self._heap and self._heap[0][0] <= now:
                heapq.heappop(self._heap)[2]()

    def pending(self) -> int:
        return len(self._heap)

    def schedule(self, deadline_ns: int, fn: Callable[[], None]) -> None:
        with self._cond:
            self._seq += 1
            heapq.heappush(self._heap, (deadline_ns, self._seq, fn))
            if self._heap[0][1] == self._seq:
                self._cond.notify()

    def _run(self) -> None:
        _cut_timer_slack()
        heap = self._heap
        while True:
            due: list[tuple[int, int, Callable[[], None]]] = []
            with self._cond:
                while self._running:
                    if not heap:
                        self._cond.wait()
                        continue
                    wait_ns = heap[0][0] - time.monotonic_ns()
                    if wait_ns > 0:
                        self._cond.wait(wait_ns / 1e9)
                        continue
                    now = time.monotonic_ns()
                    while heap and heap[0][0] <= now:
                        due.append(heapq.heappop(heap))
                    break
                if not self._running:
                    return
            for deadline, _, fn in due:
                fn()
                self.lateness_us.append((time.monotonic_ns() - deadline) / 1e3)


# --------------------------------------------------------------------------------------
# statistics


@dataclasses.dataclass
class FlowStats:
    """Per forwarder and direction: what the model decided and what was actually sent."""

    direction: LinkDirection
    bytes_in: int = 0
    send_errors: int = 0
    dropped_cut: int = 0  # UDP datagrams dropped by a link cut
    held_cut: int = 0  # TCP chunks held by a link cut (released when it ends)
    delays_ms: collections.deque[float] = dataclasses.field(
        default_factory=lambda: collections.deque(maxlen=SAMPLES_KEPT)
    )

    def record(self, size_bytes: int, now_ns: int, times_ns: list[int]) -> None:
        self.bytes_in += size_bytes
        for t in times_ns:
            self.delays_ms.append((t - now_ns) / 1e6)

    def snapshot(self, now_ns: int) -> dict[str, Any]:
        st = self.direction.stats
        delays = np.fromiter(self.delays_ms, dtype=float)
        q = np.percentile(delays, [50, 99]).tolist() if delays.size else [float("nan")] * 2
        return {
            "packets": st.submitted,
            "bytes": self.bytes_in,
            "delivered": st.delivered,
            "dropped_loss": st.dropped_loss,
            "dropped_queue": st.dropped_queue,
            "duplicated": st.duplicated,
            "reordered": st.reordered,
            "retransmitted": st.retransmitted,
            "unimpaired": st.unimpaired,
            "send_errors": self.send_errors,
            "dropped_cut": self.dropped_cut,
            "held_cut": self.held_cut,
            "queue_packets": self.direction.backlog(now_ns),
            "pdu_setups": 0 if self.direction.session is None else self.direction.session.setups,
            "delay_mean_ms": float(delays.mean()) if delays.size else float("nan"),
            "delay_p50_ms": q[0],
            "delay_p99_ms": q[1],
        }


def _json_safe(value: Any) -> Any:
    if isinstance(value, float) and value != value:
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_json_safe(v) for v in value]
    return value


# --------------------------------------------------------------------------------------
# forwarders


class KinematicTap:
    """When each forwarded UDP datagram that ends in a teleop kinematic sample was handed to
    the socket (``CLOCK_MONOTONIC`` ns, right after ``send`` returned) and when the emulator
    read it from its socket (``received_ns``), with the sample's kind and sequence number,
    per direction. On one host the daemons' arrival stamps are on the
    same clock, so joining them by (kind, seq) gives the time a sample spent between the
    socket and the daemon (``teleop-bench demo`` reports it). Bounded: the last ``capacity``
    per direction."""

    def __init__(self, capacity: int = 120_000) -> None:
        self._rows: dict[str, deque[tuple[int, int, int, int]]] = {
            "a_to_b": deque(maxlen=capacity),
            "b_to_a": deque(maxlen=capacity),
        }

    def record(self, direction: str, data: bytes, sent_ns: int, received_ns: int = 0) -> None:
        found = find_sample_tail(data)
        if found is not None:
            self._rows[direction].append((found[0], found[2], sent_ns, received_ns))

    def to_json(self) -> dict[str, Any]:
        return {
            d: {
                "kind": [r[0] for r in rows],
                "seq": [r[1] for r in rows],
                "sent_ns": [r[2] for r in rows],
                "received_ns": [r[3] for r in rows],
            }
            for d, rows in self._rows.items()
        }


class _Forwarder:
    proto: Literal["udp", "tcp"]

    def __init__(
        self,
        listen: Addr,
        target: Addr,
        link: Link,
        scheduler: DeliveryScheduler,
        warmup: Warmup | None = None,
        cut: LinkCut | None = None,
    ) -> None:
        self.listen = listen
        self.target = target
        self.link = link
        self.scheduler = scheduler
        self.warmup = warmup if warmup is not None else Warmup(0)
        self.cut = cut if cut is not None else LinkCut()
        self.up = FlowStats(link.a_to_b)
        self.down = FlowStats(link.b_to_a)
        self.bound: Addr = listen

    def clients(self) -> int:
        raise NotImplementedError

    def _cannot_listen(self, err: OSError) -> TransportError:
        """The error for a listen address the OS refused (in use, not a local address, …)."""
        where = f"{self.proto} {format_addr(self.listen)}"
        return TransportError(f"cannot listen on {where}: {err.strerror or err}")

    def snapshot(self, now_ns: int) -> dict[str, Any]:
        return {
            "proto": self.proto,
            "listen": format_addr(self.bound),
            "target": format_addr(self.target),
            "clients": self.clients(),
            "a_to_b": self.up.snapshot(now_ns),
            "b_to_a": self.down.snapshot(now_ns),
        }


class UdpForwarder(_Forwarder):
    proto = "udp"

    def __init__(
        self,
        listen: Addr,
        target: Addr,
        link: Link,
        scheduler: DeliveryScheduler,
        warmup: Warmup | None = None,
        cut: LinkCut | None = None,
    ) -> None:
        super().__init__(listen, target, link, scheduler, warmup, cut)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._sock: socket.socket | None = None
        self._upstream: dict[Any, socket.socket] = {}
        self.tap: KinematicTap | None = None

    def clients(self) -> int:
        return len(self._upstream)

    def open(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop
        sock = _udp_socket(self.listen[0])
        try:
            sock.bind(self.listen)
        except OSError as err:
            sock.close()
            raise self._cannot_listen(err) from None
        sock.setblocking(False)
        self._sock = sock
        self.bound = sock.getsockname()[:2]
        loop.add_reader(sock, self._on_client)

    def close(self) -> None:
        loop = self._loop
        for up in self._upstream.values():
            if loop is not None:
                loop.remove_reader(up)
            up.close()
        self._upstream.clear()
        if self._sock is not None:
            if loop is not None:
                loop.remove_reader(self._sock)
            self._sock.close()
            self._sock = None

    def _upstream_for(self, client: Any) -> socket.socket:
        up = self._upstream.get(client)
        if up is None:
            up = _udp_socket(self.target[0])
            up.setblocking(False)
            up.connect(self.target)
            self._upstream[client] = up
            assert self._loop is not None
            self._loop.add_reader(up, self._on_reply, client, up)
        return up

    def _on_client(self) -> None:
        sock = self._sock
        if sock is None:
            return
        for _ in range(256):
            try:
                data, client = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self.up.send_errors += 1  # e.g. ICMP port unreachable reported on the socket
                return
            up = self._upstream_for(client)
            self._forward(self.up, data, _sender(up.send, data, self.up, self.tap, "a_to_b"))

    def _on_reply(self, client: Any, up: socket.socket) -> None:
        sock = self._sock
        if sock is None:
            return
        for _ in range(256):
            try:
                data = up.recv(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self.down.send_errors += 1  # target port unreachable
                return
            self._forward(
                self.down, data, _sender_to(sock, data, client, self.down, self.tap, "b_to_a")
            )

    def _forward(self, flow: FlowStats, data: bytes, send: Callable[[], None]) -> None:
        now = time.monotonic_ns()
        cut = self.cut
        cut.packet(now)
        if cut.active(now):
            flow.dropped_cut += 1
            return
        times = flow.direction.submit(len(data), now, impaired=self.warmup.impaired(now))
        flow.record(len(data), now, times)

        def send_unless_cut() -> None:
            if cut.active(time.monotonic_ns()):
                flow.dropped_cut += 1  # in flight when the link went down
            else:
                send()

        for t in times:
            if t - now <= IMMEDIATE_NS:
                send()
            else:
                self.scheduler.schedule(t, send_unless_cut)


def _sender(
    send: Callable[[bytes], int],
    data: bytes,
    flow: FlowStats,
    tap: KinematicTap | None = None,
    direction: str = "a_to_b",
) -> Callable[[], None]:
    received_ns = time.monotonic_ns()  # made right after the datagram was read

    def run() -> None:
        try:
            send(data)
        except OSError:
            flow.send_errors += 1
            return
        if tap is not None:
            tap.record(direction, data, time.monotonic_ns(), received_ns)

    return run


def _sender_to(
    sock: socket.socket,
    data: bytes,
    addr: Any,
    flow: FlowStats,
    tap: KinematicTap | None = None,
    direction: str = "b_to_a",
) -> Callable[[], None]:
    return _sender(lambda d: sock.sendto(d, addr), data, flow, tap, direction)


class TcpForwarder(_Forwarder):
    proto = "tcp"

    def __init__(
        self,
        listen: Addr,
        target: Addr,
        link: Link,
        scheduler: DeliveryScheduler,
        warmup: Warmup | None = None,
        cut: LinkCut | None = None,
    ) -> None:
        super().__init__(listen, target, link, scheduler, warmup, cut)
        self._server: asyncio.Server | None = None
        self._conns: set[asyncio.Task[None]] = set()
        self.connections = 0
        self.connect_errors = 0
        self.abandoned = 0  # opened during a cut and closed by the client before it ended

    def clients(self) -> int:
        return len(self._conns)

    def snapshot(self, now_ns: int) -> dict[str, Any]:
        return {**super().snapshot(now_ns), "abandoned_in_cut": self.abandoned}

    async def open(self) -> None:
        try:
            self._server = await asyncio.start_server(
                self._accept, host=self.listen[0], port=self.listen[1]
            )
        except OSError as err:
            raise self._cannot_listen(err) from None
        self.bound = self._server.sockets[0].getsockname()[:2]

    async def close(self) -> None:
        if self._server is not None:
            self._server.close()
        for task in list(self._conns):
            task.cancel()
        for task in list(self._conns):
            with contextlib.suppress(asyncio.CancelledError):
                await task
        if self._server is not None:
            await self._server.wait_closed()

    async def _accept(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        assert task is not None
        self._conns.add(task)
        self.connections += 1
        try:
            now = time.monotonic_ns()
            self.cut.packet(now)
            if self.cut.active(now):
                await self._link_up()  # opened during a cut: the SYN gets through when it ends
                if getattr(reader, "_eof", False) or reader.at_eof():
                    # ...unless the client gave up meanwhile: a SYN sent into an outage never
                    # reaches the target once its sender closed the socket (a zenoh peer
                    # retrying every 0.5 s leaves dozens of such stale handshakes in a 60 s cut)
                    self.abandoned += 1
                    return
            try:
                up_r, up_w = await asyncio.open_connection(self.target[0], self.target[1])
            except OSError:
                self.connect_errors += 1
                return
            try:
                await asyncio.gather(
                    self._pump(reader, up_w, self.up), self._pump(up_r, writer, self.down)
                )
            finally:
                up_w.close()
        finally:
            writer.close()
            self._conns.discard(task)

    async def _link_up(self) -> None:
        """Return once the link is not cut (at once if it is not)."""
        while self.cut.active(time.monotonic_ns()):
            await asyncio.sleep(CUT_POLL_S)

    async def _pump(
        self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter, flow: FlowStats
    ) -> None:
        loop = asyncio.get_running_loop()
        pending = 0
        room = asyncio.Event()
        room.set()
        finished = loop.create_future()

        def write(data: bytes) -> None:
            nonlocal pending
            pending -= len(data)
            if not writer.is_closing():
                writer.write(data)
            if pending < STREAM_PENDING_LIMIT_BYTES:
                room.set()

        def eof() -> None:
            if not writer.is_closing() and writer.can_write_eof():
                with contextlib.suppress(OSError):
                    writer.write_eof()
            if not finished.done():
                finished.set_result(None)

        def later(fn: Callable[..., None], *args: Any) -> Callable[[], None]:
            def run() -> None:
                with contextlib.suppress(RuntimeError):  # loop already closed at shutdown
                    loop.call_soon_threadsafe(fn, *args)

            return run

        last = 0
        try:
            while True:
                await room.wait()
                await self._link_up()  # during a cut the stream is not read: held
                try:
                    data = await reader.read(STREAM_CHUNK_BYTES)
                except ConnectionError:
                    break
                now = time.monotonic_ns()
                self.cut.packet(now)
                if self.cut.active(now):
                    flow.held_cut += 1  # read as the cut began: released when it ends
                    await self._link_up()
                    now = time.monotonic_ns()
                if not data:
                    break
                impaired = self.warmup.impaired(now)
                last = flow.direction.submit_stream(len(data), now, impaired=impaired)
                flow.record(len(data), now, [last])
                pending += len(data)
                if pending >= STREAM_PENDING_LIMIT_BYTES:
                    room.clear()
                if last - now <= IMMEDIATE_NS:
                    write(data)
                else:
                    self.scheduler.schedule(last, later(write, data))
                with contextlib.suppress(ConnectionError):
                    await writer.drain()
        finally:
            if last - time.monotonic_ns() <= IMMEDIATE_NS:
                eof()
            else:
                self.scheduler.schedule(last, later(eof))
        await finished


# --------------------------------------------------------------------------------------
# the proxy


class Proxy:
    """All forwarders of one ``ProxyConfig``, one delivery thread, stats output."""

    def __init__(self, cfg: ProxyConfig) -> None:
        self.cfg = cfg
        self.scheduler = DeliveryScheduler()
        self.forwarders: list[UdpForwarder | TcpForwarder] = []
        self.warmup = Warmup(round(cfg.warmup_s * 1e9))  # one clock for every forwarder
        self.cut = LinkCut(cfg.cuts)  # one link: a cut blacks out every forwarder at once
        self.tap = KinematicTap() if cfg.tap_json is not None else None
        for i, spec in enumerate(cfg.udp):
            listen, target = parse_forward(spec)
            link = Link(cfg.profile, derive_seed(cfg.seed, f"udp:{i}"))
            fwd = UdpForwarder(listen, target, link, self.scheduler, self.warmup, self.cut)
            fwd.tap = self.tap
            self.forwarders.append(fwd)
        for i, spec in enumerate(cfg.tcp):
            listen, target = parse_forward(spec)
            link = Link(cfg.profile, derive_seed(cfg.seed, f"tcp:{i}"))
            self.forwarders.append(
                TcpForwarder(listen, target, link, self.scheduler, self.warmup, self.cut)
            )
        if not self.forwarders:
            raise ConfigError("give at least one --udp LISTEN=TARGET or --tcp LISTEN=TARGET")
        self.started_ns = time.monotonic_ns()

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        try:
            for fwd in self.forwarders:
                if isinstance(fwd, UdpForwarder):
                    fwd.open(loop)
                else:
                    await fwd.open()
        except TransportError:
            await self.close()
            raise
        self.scheduler.start()

    async def close(self) -> None:
        for fwd in self.forwarders:
            if isinstance(fwd, TcpForwarder):
                await fwd.close()
        self.scheduler.stop(flush=True)
        for fwd in self.forwarders:
            if isinstance(fwd, UdpForwarder):
                fwd.close()

    def snapshot(self) -> dict[str, Any]:
        now = time.monotonic_ns()
        ends = self.warmup.ends_ns()
        late = np.fromiter(self.scheduler.lateness_us, dtype=float)
        lq = np.percentile(late, [50, 99]).tolist() if late.size else [float("nan")] * 2
        return _json_safe(
            {
                "profile": self.cfg.profile.name,
                "profile_version": self.cfg.profile.version,
                "seed": self.cfg.seed,
                "uptime_s": (now - self.started_ns) / 1e9,
                "warmup_s": self.cfg.warmup_s,
                "impaired": self.cfg.warmup_s == 0.0 or (ends is not None and now >= ends),
                "tcp_loss": {
                    "a_to_b": self.cfg.profile.a_to_b.tcp_loss,
                    "b_to_a": self.cfg.profile.b_to_a.tcp_loss,
                },
                "cut": self.cut.snapshot(now),
                "scheduled_pending": self.scheduler.pending(),
                "delivery_late_p50_us": lq[0],
                "delivery_late_p99_us": lq[1],
                "forwarders": [f.snapshot(now) for f in self.forwarders],
            }
        )

    def bound_addresses(self) -> dict[str, list[dict[str, str]]]:
        out: dict[str, list[dict[str, str]]] = {"udp": [], "tcp": []}
        for f in self.forwarders:
            out[f.proto].append({"listen": format_addr(f.bound), "target": format_addr(f.target)})
        return out


def write_json_atomic(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)


def stats_table(snap: dict[str, Any]) -> Any:
    """A rich table of a :meth:`Proxy.snapshot`."""
    from rich.table import Table

    table = Table(
        title=f"teleop-netem · {snap['profile']} v{snap['profile_version']} · seed {snap['seed']}"
        f" · up {snap['uptime_s']:.0f} s · delivery late p50/p99 "
        f"{_fmt(snap['delivery_late_p50_us'])}/{_fmt(snap['delivery_late_p99_us'])} µs",
    )
    for col in ("link", "dir", "pkts", "drop", "dup", "queue", "delay p50", "delay p99"):
        table.add_column(col, justify="right" if col not in ("link", "dir") else "left")
    for f in snap["forwarders"]:
        for key in ("a_to_b", "b_to_a"):
            d = f[key]
            table.add_row(
                f"{f['proto']} {f['listen']}→{f['target']}",
                key,
                str(d["packets"]),
                str(d["dropped_loss"] + d["dropped_queue"]),
                str(d["duplicated"]),
                str(d["queue_packets"]),
                f"{_fmt(d['delay_p50_ms'])} ms",
                f"{_fmt(d['delay_p99_ms'])} ms",
            )
    return table


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


async def serve(proxy: Proxy, stop: asyncio.Event) -> dict[str, Any]:
    """Serve an opened ``proxy`` until ``stop`` is set, refreshing stats; then close it and
    return the final stats snapshot."""
    cfg = proxy.cfg
    if cfg.ready_file is not None:
        write_json_atomic(cfg.ready_file, proxy.bound_addresses())
    watcher = (
        asyncio.create_task(watch_cut_file(proxy.cut, cfg.cut_file))
        if cfg.cut_file is not None
        else None
    )
    live_ctx: Any = contextlib.nullcontext()
    if cfg.live:
        from rich.live import Live

        live_ctx = Live(stats_table(proxy.snapshot()), auto_refresh=False, transient=False)
    try:
        with live_ctx as live:
            while not stop.is_set():
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(stop.wait(), timeout=cfg.stats_interval_s)
                if cfg.stats_json is None and live is None:
                    continue  # percentiles cost GIL time: only when someone reads them
                snap = proxy.snapshot()
                if cfg.stats_json is not None:
                    write_json_atomic(cfg.stats_json, snap)
                if live is not None:
                    live.update(stats_table(snap), refresh=True)
    finally:
        if watcher is not None:
            watcher.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await watcher
        await proxy.close()
        snap = proxy.snapshot()
        if cfg.stats_json is not None:
            write_json_atomic(cfg.stats_json, snap)
        if cfg.tap_json is not None and proxy.tap is not None:
            write_json_atomic(cfg.tap_json, proxy.tap.to_json())
    return snap


async def watch_cut_file(cut: LinkCut, path: Path) -> None:
    """Start a manual cut when ``path`` appears, end it when it goes (checked every
    :data:`CUT_POLL_S`); between those, SIGUSR1 may still toggle."""
    was = False
    while True:
        now = path.exists()
        if now != was:
            cut.set_manual(now, time.monotonic_ns(), "file")
            was = now
        await asyncio.sleep(CUT_POLL_S)


async def run(cfg: ProxyConfig) -> dict[str, Any]:
    """Run the proxy until SIGINT/SIGTERM (clean shutdown: stats written, sockets closed);
    SIGUSR1 toggles a link cut. Returns the final stats snapshot."""
    proxy = Proxy(cfg)
    await proxy.open()
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    loop.add_signal_handler(signal.SIGUSR1, lambda: proxy.cut.toggle(time.monotonic_ns()))
    try:
        return await serve(proxy, stop)
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1):
            loop.remove_signal_handler(sig)
