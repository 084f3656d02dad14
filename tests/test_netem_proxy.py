"""The proxy on loopback, in-process: UDP echo through it, TCP stream integrity, errors."""

from __future__ import annotations

import asyncio
import contextlib
import functools
import itertools
import socket
import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest

from netem import profiles
from netem.config import BernoulliLoss, DirectionConfig, JitterConfig, Profile
from netem.proxy import DeliveryScheduler, Proxy, ProxyConfig, parse_addr, parse_forward, serve
from shared.errors import ConfigError, TransportError

DEADLINE_S = 10.0


@contextlib.contextmanager
def running_proxy(cfg: ProxyConfig) -> Iterator[Proxy]:
    """Run a proxy on its own event loop thread; yields it once it is listening."""
    proxy = Proxy(cfg)
    ready = threading.Event()
    result: dict[str, Any] = {}
    loop = asyncio.new_event_loop()
    stop = asyncio.Event()

    async def main() -> None:
        await proxy.open()
        ready.set()
        result["final"] = await serve(proxy, stop)

    thread = threading.Thread(target=lambda: loop.run_until_complete(main()), daemon=True)
    thread.start()
    assert ready.wait(DEADLINE_S), "proxy did not start"
    try:
        yield proxy
    finally:
        loop.call_soon_threadsafe(stop.set)
        thread.join(DEADLINE_S)
        loop.close()
    assert "final" in result


@contextlib.contextmanager
def udp_echo() -> Iterator[int]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.1)
    done = threading.Event()

    def loop() -> None:
        while not done.is_set():
            try:
                data, addr = sock.recvfrom(65535)
            except TimeoutError:
                continue
            sock.sendto(data, addr)

    t = threading.Thread(target=loop, daemon=True)
    t.start()
    try:
        yield sock.getsockname()[1]
    finally:
        done.set()
        t.join(DEADLINE_S)
        sock.close()


def _listen_port(proxy: Proxy, proto: str) -> int:
    return next(f.bound[1] for f in proxy.forwarders if f.proto == proto)


def test_parse_forward() -> None:
    assert parse_forward("127.0.0.1:7448=[::1]:0") == (("127.0.0.1", 7448), ("::1", 0))
    for bad in ("127.0.0.1:7448", "host=other:1", "a:1=b:99999"):
        with pytest.raises(ConfigError):
            parse_forward(bad)
    with pytest.raises(ConfigError, match="got 'nope'"):
        parse_addr("nope")


def test_scheduler_runs_in_deadline_order() -> None:
    sched = DeliveryScheduler()
    sched.start()
    got: list[int] = []
    done = threading.Event()
    now = time.monotonic_ns()
    for k in (30, 10, 20):
        sched.schedule(now + k * 1_000_000, functools.partial(got.append, k))
    sched.schedule(now + 40 * 1_000_000, done.set)
    assert done.wait(DEADLINE_S)
    sched.stop()
    assert got == [10, 20, 30]
    assert len(sched.lateness_us) == 4


def test_udp_echo_through_delay_profile() -> None:
    prof = Profile(
        name="t",
        a_to_b=DirectionConfig(base_delay_ms=20.0),
        b_to_a=DirectionConfig(base_delay_ms=10.0),
    )
    with udp_echo() as eport:
        cfg = ProxyConfig(profile=prof, udp=(f"127.0.0.1:0=127.0.0.1:{eport}",), live=False)
        with running_proxy(cfg) as proxy:
            c = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            c.settimeout(DEADLINE_S)
            port = _listen_port(proxy, "udp")
            rtts = []
            for i in range(10):
                t0 = time.monotonic()
                c.sendto(b"ping%d" % i, ("127.0.0.1", port))
                assert c.recv(100) == b"ping%d" % i
                rtts.append(time.monotonic() - t0)
            c.close()
            snap = proxy.snapshot()
    # 30 ms of emulated round trip; generous upper bound for a loaded machine
    assert min(rtts) >= 0.030
    assert sorted(rtts)[5] < 0.5
    fwd = snap["forwarders"][0]
    assert fwd["a_to_b"]["packets"] == 10 and fwd["b_to_a"]["packets"] == 10
    assert fwd["clients"] == 1


def test_udp_loss_and_per_client_upstream() -> None:
    prof = Profile(name="t", a_to_b=DirectionConfig(loss=BernoulliLoss(loss_pct=50.0)))
    with udp_echo() as eport:
        cfg = ProxyConfig(profile=prof, udp=(f"127.0.0.1:0=127.0.0.1:{eport}",), live=False, seed=4)
        with running_proxy(cfg) as proxy:
            port = _listen_port(proxy, "udp")
            clients = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
            for c in clients:
                c.settimeout(0.3)
            got = [0, 0]
            for i in range(200):
                for k, c in enumerate(clients):
                    c.sendto(b"%d-%d" % (k, i), ("127.0.0.1", port))
                time.sleep(0.0005)  # stay well inside the sockets' receive buffers
            for k, c in enumerate(clients):
                with contextlib.suppress(TimeoutError):
                    while True:
                        assert c.recv(100).startswith(b"%d-" % k)  # replies reach their sender
                        got[k] += 1
                c.close()
            snap = proxy.snapshot()
    fwd = snap["forwarders"][0]
    assert fwd["clients"] == 2
    assert fwd["a_to_b"]["packets"] == 400  # every datagram reached the model
    assert fwd["a_to_b"]["dropped_loss"] + fwd["a_to_b"]["delivered"] == 400
    assert 120 < fwd["a_to_b"]["delivered"] < 280  # 50 % ± 4 σ of 400
    assert sum(got) == fwd["b_to_a"]["delivered"]


def _tcp_echo_server() -> tuple[socket.socket, threading.Thread]:
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.bind(("127.0.0.1", 0))
    srv.listen()

    def serve_one() -> None:
        conn, _ = srv.accept()
        with conn:
            while data := conn.recv(65536):
                conn.sendall(data)

    t = threading.Thread(target=serve_one, daemon=True)
    t.start()
    return srv, t


def test_tcp_stream_intact_through_lossy_jittery_profile() -> None:
    lossy = DirectionConfig(
        base_delay_ms=2.0,
        jitter=JitterConfig(jitter_ms=2.0),
        loss=BernoulliLoss(loss_pct=20.0),
        duplicate_pct=20.0,
        reorder_pct=20.0,
        tcp_rto_ms=20.0,
    )
    prof = Profile(name="t", a_to_b=lossy, b_to_a=lossy)
    payload = bytes(range(256)) * 4096  # 1 MiB
    srv, t = _tcp_echo_server()
    cfg = ProxyConfig(
        profile=prof, tcp=(f"127.0.0.1:0=127.0.0.1:{srv.getsockname()[1]}",), live=False
    )
    with running_proxy(cfg) as proxy:
        port = _listen_port(proxy, "tcp")
        c = socket.create_connection(("127.0.0.1", port), timeout=DEADLINE_S)

        def send_all() -> None:
            c.sendall(payload)
            c.shutdown(socket.SHUT_WR)

        sender = threading.Thread(target=send_all)
        sender.start()
        received = bytearray()
        while chunk := c.recv(65536):
            received += chunk
        sender.join(DEADLINE_S)
        c.close()
        snap = proxy.snapshot()
    t.join(DEADLINE_S)
    srv.close()
    assert bytes(received) == payload
    assert snap["forwarders"][0]["a_to_b"]["retransmitted"] > 0


def test_port_in_use_names_it() -> None:
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", 0))
    port = taken.getsockname()[1]
    cfg = ProxyConfig(
        profile=profiles.get("ideal"), udp=(f"127.0.0.1:{port}=127.0.0.1:9",), live=False
    )

    async def main() -> None:
        await Proxy(cfg).open()

    with pytest.raises(TransportError, match=f"cannot listen on udp 127.0.0.1:{port}"):
        asyncio.run(main())
    taken.close()


def test_warmup_forwards_without_loss_then_loss_starts() -> None:
    lost = DirectionConfig(base_delay_ms=1.0, loss=BernoulliLoss(loss_pct=100.0))
    prof = Profile(name="t", a_to_b=lost, b_to_a=lost)
    with udp_echo() as eport:
        cfg = ProxyConfig(
            profile=prof, udp=(f"127.0.0.1:0=127.0.0.1:{eport}",), live=False, warmup_s=1.0
        )
        with running_proxy(cfg) as proxy:
            c = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            c.settimeout(DEADLINE_S)
            port = _listen_port(proxy, "udp")
            c.sendto(b"first", ("127.0.0.1", port))  # starts the warm-up clock
            assert c.recv(100) == b"first"
            assert proxy.snapshot()["impaired"] is False
            ends = proxy.warmup.ends_ns()
            assert ends is not None
            while time.monotonic_ns() < ends:  # a 1 s condition with a deadline
                time.sleep(0.05)
            c.settimeout(0.3)
            for i in range(5):
                c.sendto(b"late%d" % i, ("127.0.0.1", port))
            with pytest.raises(TimeoutError):
                c.recv(100)
            c.close()
            snap = proxy.snapshot()
    up = snap["forwarders"][0]["a_to_b"]
    assert snap["impaired"] is True and snap["warmup_s"] == 1.0
    assert up["packets"] == 6 and up["unimpaired"] == 1 and up["dropped_loss"] == 5


def test_tcp_loss_none_passes_streams_without_retransmission() -> None:
    lossy = DirectionConfig(loss=BernoulliLoss(loss_pct=50.0), tcp_rto_ms=500.0, tcp_loss="none")
    prof = Profile(name="t", a_to_b=lossy, b_to_a=lossy)
    srv, t = _tcp_echo_server()
    cfg = ProxyConfig(
        profile=prof, tcp=(f"127.0.0.1:0=127.0.0.1:{srv.getsockname()[1]}",), live=False
    )
    with running_proxy(cfg) as proxy:
        c = socket.create_connection(("127.0.0.1", _listen_port(proxy, "tcp")), timeout=5.0)
        rtts = []
        for i in range(20):
            t0 = time.monotonic()
            c.sendall(b"m%02d" % i)
            assert c.recv(100) == b"m%02d" % i
            rtts.append(time.monotonic() - t0)
        c.close()
        snap = proxy.snapshot()
    t.join(DEADLINE_S)
    srv.close()
    assert snap["tcp_loss"] == {"a_to_b": "none", "b_to_a": "none"}
    assert snap["forwarders"][0]["a_to_b"]["retransmitted"] == 0
    assert max(rtts) < 0.5  # never one 500 ms RTO (20 chunks at 50 % would retransmit ~10)


def _send_1khz_and_collect(port: int, n: int) -> list[int]:
    """Send ``n`` sequence-numbered datagrams at 1 kHz (absolute deadlines) to the proxy's
    UDP port; the sequence numbers of the echoes in arrival order."""
    c = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    c.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)
    c.connect(("127.0.0.1", port))
    c.settimeout(0.1)
    got: list[int] = []
    sent = threading.Event()

    def receive() -> None:
        quiet_since: float | None = None
        while len(got) < n:
            try:
                got.append(int.from_bytes(c.recv(100)[:4], "big"))
                quiet_since = None
            except TimeoutError:
                if sent.is_set():
                    quiet_since = quiet_since or time.monotonic()
                    if time.monotonic() - quiet_since > 2.0:  # nothing more is coming
                        return

    rx = threading.Thread(target=receive, daemon=True)
    rx.start()
    start = time.monotonic() + 0.01
    for seq in range(n):
        wait = start + seq / 1000.0 - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        c.send(seq.to_bytes(4, "big") + b"\0" * 60)
    sent.set()
    rx.join(DEADLINE_S + 5.0)
    c.close()
    return got


@pytest.mark.timeout(60)
@pytest.mark.parametrize("name", ["5g-single", "5g-single-reorder"])
def test_1khz_datagrams_through_5g_single_arrive_in_order(name: str) -> None:
    """2000 datagrams at 1 kHz through the loss-free profile and back: in order, ≤ 0.5 %
    missing. The -reorder variant is the control: its jitter makes many arrive late."""
    n = 2000
    with udp_echo() as eport:
        cfg = ProxyConfig(
            profile=profiles.get(name), udp=(f"127.0.0.1:0=127.0.0.1:{eport}",), live=False, seed=1
        )
        with running_proxy(cfg) as proxy:
            got = _send_1khz_and_collect(_listen_port(proxy, "udp"), n)
            snap = proxy.snapshot()
    missing = n - len(set(got))
    newest = list(itertools.accumulate(got, max))
    late = sum(1 for k in range(1, len(got)) if got[k] < newest[k - 1])
    assert missing <= 0.005 * n, f"{name}: {missing} of {n} missing (seed 1), stats {snap}"
    if name == "5g-single":
        assert late == 0, f"{name}: {late} of {len(got)} arrived after a later one (seed 1)"
        assert got == sorted(got)
    else:
        assert late > 0.05 * n, f"{name}: only {late} of {len(got)} late (seed 1)"
