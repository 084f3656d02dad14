"""``teleop-bench transport``: kinematics over Zenoh vs a raw UDP socket, two real processes.

The parent process is the sender, a child process (``python -m bench.transport --peer …``) the
receiver; both on loopback, so they share ``CLOCK_MONOTONIC`` and one-way delay is
``arrival_ns − send_ns`` exactly. Phases, each ``duration_s`` long, at ``rate_hz``:

1. ``udp``: wire-encoded operator samples (1 object, 64 B) sent with ``socket.sendto``;
2. ``zenoh``: the same samples through :class:`~shared.zenoh_transport.ZenohTransport` with the
   kinematics QoS (REAL_TIME, DROP, express, best effort → the UDP link);
3. ``burst``: the same Zenoh stream while a ``mesh_bytes`` (5 MB) model update is sent
   reliably (DATA, BLOCK → the TCP link) once every ``mesh_interval_s``, in chunks of
   ``mesh_chunk_bytes`` from a second thread. The receiver checks every byte of every mesh
   (``burst_mesh_bytes_lost``). ``zenoh_burst_oneway_*`` count only the samples *sent while a
   mesh was in flight* (from its first chunk's put to its last chunk's arrival).
4. ``tls`` (with ``--tls``): the TLS cost, every row in the same run and interleaved (``rounds``
   slices of ``duration_s / rounds`` per row, rotating, so load changes hit every row alike):
   ``udp`` (the raw socket), ``zenoh`` (the session pair above: kinematics on its UDP link),
   ``tcp`` (a plain TCP-only Zenoh pair), ``tls`` (a TLS pair, mTLS and the access control,
   peer to peer) and ``tls_router`` (both TLS clients of a ``teleop-router`` process with the
   router role's ACL). Certificates are made for the run (:mod:`shared.certs`); the sender is
   the operator identity, the receiver the remote. Keys ``tls_cmp_<row>_oneway_*`` and
   ``tls_minus_tcp_*_us`` / ``tls_router_minus_tcp_*_us`` (p50, p99).

The sender loop uses absolute deadlines and ``time.sleep`` (never a spin holding the GIL).
The receiver's sinks only append ``(arrival_ns, payload)``; decoding happens after the phase.

Metric keys (spec 08 "transport" plus extras) are documented in ``docs/bench-transport.md``.
"""

from __future__ import annotations

import contextlib
import json
import socket
import sys
import tempfile
import threading
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import typer

from bench.results import make_result, percentiles, print_metrics, write_json
from shared.config import ZenohConfig
from shared.errors import TeleopError
from shared.testing import ChildProcess, free_tcp_port, free_udp_port, loopback_pair, spawn_python
from shared.transport import DataClass, Received
from shared.wire import ObjectState, OperatorSample, decode_kinematic, encode
from shared.zenoh_transport import ZenohTransport

SUITE = "transport"
KIN_KEY = "teleop/bench/kin/operator"
MESH_KEY = "teleop/bench/model/update"
_CHUNK_HEAD = 12  # mesh id, offset, total (3 × u32, little endian)


@dataclass(frozen=True)
class Params:
    rate_hz: float = 1000.0
    duration_s: float = 30.0
    mesh_bytes: int = 5_000_000
    mesh_chunk_bytes: int = 65_536
    mesh_interval_s: float = 1.0
    warmup_s: float = 0.5
    mesh_rate_mb_s: float = 0.0  # pacing budget of the mesh sender; 0: as fast as it goes
    switch_interval_s: float | None = None  # sys.setswitchinterval in both processes
    zenoh_config_file: str | None = None  # JSON5 applied under both sessions' settings
    direct_callbacks: bool = True
    tls: bool = False  # the interleaved TLS phase (module docstring, phase 4)
    tls_rounds: int = 10  # slices per row in that phase


# -- samples and meshes ------------------------------------------------------------------------


def operator_sample(seq: int, send_ns: int, n_objects: int = 1) -> OperatorSample:
    """A plausible operator sample with ``n_objects`` twin objects."""
    objects = tuple(
        ObjectState(
            object_id=i + 1,
            version=3,
            position_m=(0.4 + 0.01 * i, -0.1, 0.05),
            orientation_xyzw=(0.0, 0.0, 0.38268343, 0.92387953),
        )
        for i in range(n_objects)
    )
    return OperatorSample(
        session_tag=0x1234,
        seq=seq,
        send_ns=send_ns,
        ee_position_m=(0.45, 0.02, 0.12),
        ee_orientation_xyzw=(0.0, 0.70710678, 0.0, 0.70710678),
        ee_velocity_m_s=(0.05, -0.01, 0.0),
        predicted_force_n=(0.0, 0.0, -1.25),
        buttons=1,
        engaged=True,
        objects=objects,
    )


def mesh_payload(mesh_bytes: int) -> bytes:
    """The deterministic test mesh (both processes regenerate it)."""
    return np.random.default_rng(5).bytes(mesh_bytes)


def mesh_chunks(mesh_id: int, data: bytes, chunk_bytes: int) -> list[bytes]:
    """``data`` as puts of at most ``chunk_bytes`` (0: one put), each with a 12-byte head."""
    size = len(data)
    step = chunk_bytes if chunk_bytes > 0 else max(size, 1)
    return [
        mesh_id.to_bytes(4, "little")
        + off.to_bytes(4, "little")
        + size.to_bytes(4, "little")
        + data[off : off + step]
        for off in range(0, size, step)
    ]


def codec_metrics(iterations: int = 20_000) -> dict[str, float]:
    one = operator_sample(1, time.monotonic_ns(), 1)
    ten = operator_sample(1, time.monotonic_ns(), 10)
    t0 = time.perf_counter_ns()
    for _ in range(iterations):
        decode_kinematic(encode(one))
    elapsed = time.perf_counter_ns() - t0
    return {
        "sample_bytes_1obj": len(encode(one)),
        "sample_bytes_10obj": len(encode(ten)),
        "codec_roundtrip_us": elapsed / iterations / 1e3,
    }


# -- the receiver process ----------------------------------------------------------------------


class _Receiver:
    """Runs in the child: records arrivals, answers line commands on stdin."""

    def __init__(
        self,
        zcfg: ZenohConfig,
        udp_port: int,
        mesh_bytes: int,
        direct: bool,
        extra: dict[str, ZenohConfig] | None = None,
    ) -> None:
        self.udp: list[tuple[int, bytes]] = []
        self.kin: list[tuple[int, bytes]] = []
        self.mesh: list[tuple[int, bytes]] = []
        self.mesh_data = mesh_payload(mesh_bytes)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind(("127.0.0.1", udp_port))
        self.transport = ZenohTransport(zcfg, direct_callbacks=direct)
        self.transport.subscribe(KIN_KEY, self._on_kin)
        self.transport.subscribe(MESH_KEY, self._on_mesh)
        # the TLS phase's sessions (row name -> session), each kinematics only
        self.rows: dict[str, list[tuple[int, bytes]]] = {}
        self.extra: dict[str, ZenohTransport] = {}
        for name, cfg in (extra or {}).items():
            self.rows[name] = []
            self.extra[name] = ZenohTransport(cfg, direct_callbacks=direct)
            self.extra[name].subscribe(KIN_KEY, self._sink(name))
        self._udp_thread = threading.Thread(target=self._udp_loop, daemon=True)
        self._udp_thread.start()

    def _on_kin(self, r: Received) -> None:
        self.kin.append((r.arrival_ns, r.payload))

    def _sink(self, name: str) -> Any:
        def on_kin(r: Received) -> None:
            self.rows[name].append((r.arrival_ns, r.payload))

        return on_kin

    def _on_mesh(self, r: Received) -> None:
        self.mesh.append((r.arrival_ns, r.payload))

    def _udp_loop(self) -> None:
        recv, clock = self.sock.recv, time.monotonic_ns
        while True:
            try:
                data = recv(2048)
            except OSError:
                return
            self.udp.append((clock(), data))  # self.udp is swapped by dump()

    def dump(self, path: Path) -> dict[str, Any]:
        udp, kin, mesh = self.udp, self.kin, self.mesh
        self.udp, self.kin, self.mesh = [], [], []
        rows = {name: self.rows[name] for name in self.rows}
        for name in self.rows:
            self.rows[name] = []
        arrays: dict[str, np.ndarray] = {}
        for name, records in (("udp", udp), ("zenoh", kin), *rows.items()):
            seq = np.empty(len(records), dtype=np.int64)
            send = np.empty(len(records), dtype=np.int64)
            arr = np.empty(len(records), dtype=np.int64)
            for i, (arrival_ns, payload) in enumerate(records):
                sample = decode_kinematic(payload)
                seq[i], send[i], arr[i] = sample.seq, sample.send_ns, arrival_ns
            arrays[f"{name}_seq"], arrays[f"{name}_send_ns"] = seq, send
            arrays[f"{name}_arrival_ns"] = arr
        good: dict[int, int] = {}
        last_ns: dict[int, int] = {}
        for arrival_ns, payload in mesh:
            mesh_id = int.from_bytes(payload[0:4], "little")
            off = int.from_bytes(payload[4:8], "little")
            body = payload[_CHUNK_HEAD:]
            if body == self.mesh_data[off : off + len(body)]:
                good[mesh_id] = good.get(mesh_id, 0) + len(body)
            last_ns[mesh_id] = max(last_ns.get(mesh_id, 0), arrival_ns)
        ids = sorted(last_ns)
        arrays["mesh_id"] = np.asarray(ids, dtype=np.int64)
        arrays["mesh_good_bytes"] = np.asarray([good.get(i, 0) for i in ids], dtype=np.int64)
        arrays["mesh_last_ns"] = np.asarray([last_ns[i] for i in ids], dtype=np.int64)
        np.savez(path, **arrays)  # type: ignore[arg-type]
        counts = {name: len(records) for name, records in rows.items()}
        return {"udp": len(udp), "zenoh": len(kin), "mesh_chunks": len(mesh), **counts}

    def serve(self) -> None:
        print(json.dumps({"ready": True}), flush=True)
        for line in sys.stdin:
            cmd = json.loads(line)
            if cmd["cmd"] == "count":
                reply: dict[str, Any] = {"udp": len(self.udp), "zenoh": len(self.kin)}
                reply.update({name: len(records) for name, records in self.rows.items()})
            elif cmd["cmd"] == "dump":
                reply = self.dump(Path(cmd["path"]))
            else:
                break
            print(json.dumps(reply), flush=True)
        self.sock.close()
        for t in self.extra.values():
            t.close()
        self.transport.close()


def _peer_main(argv: list[str]) -> None:
    cfg = ZenohConfig.model_validate_json(argv[0])
    if argv[4] != "-":
        sys.setswitchinterval(float(argv[4]))
    extra = {}
    if len(argv) > 5 and argv[5] != "-":
        extra = {k: ZenohConfig.model_validate(v) for k, v in json.loads(argv[5]).items()}
    _Receiver(cfg, int(argv[1]), int(argv[2]), argv[3] == "1", extra).serve()


# -- the sender (parent) -----------------------------------------------------------------------


class _Peer:
    def __init__(self, child: ChildProcess) -> None:
        self.child = child

    def ask(self, cmd: dict[str, Any], timeout_s: float = 30.0) -> dict[str, Any]:
        self.child.send_line(json.dumps(cmd))
        line = self.child.wait_for_line(lambda s: s.startswith("{"), timeout_s)
        reply: dict[str, Any] = json.loads(line)
        return reply


def _paced(rate_hz: float, duration_s: float, send: Any, seq0: int) -> int:
    """Call ``send(seq)`` at absolute deadlines, sleeping between them; the next seq."""
    period_ns = int(1e9 / rate_hz)
    count = int(duration_s * rate_hz)
    start = time.monotonic_ns() + period_ns
    seq = seq0
    for i in range(count):
        deadline = start + i * period_ns
        wait_ns = deadline - time.monotonic_ns()
        if wait_ns > 0:
            time.sleep(wait_ns / 1e9)
        send(seq)
        seq += 1
    return seq


def _stats(prefix: str, one_way_us: np.ndarray, sent: int) -> dict[str, float]:
    p = percentiles(one_way_us, (50, 99, 99.9))
    return {
        f"{prefix}_oneway_p50_us": p["p50"],
        f"{prefix}_oneway_p99_us": p["p99"],
        f"{prefix}_oneway_p999_us": p["p999"],
        f"{prefix}_oneway_max_us": float(one_way_us.max()) if one_way_us.size else float("nan"),
        f"{prefix}_loss_pct": 100.0 * (1.0 - one_way_us.size / sent) if sent else float("nan"),
    }


def _one_way(data: Any, name: str, seqs: range) -> tuple[np.ndarray, np.ndarray]:
    seq, send, arr = data[f"{name}_seq"], data[f"{name}_send_ns"], data[f"{name}_arrival_ns"]
    keep = (seq >= seqs.start) & (seq < seqs.stop)
    _, first = np.unique(seq[keep], return_index=True)
    send_k, arr_k = send[keep][first], arr[keep][first]
    return (arr_k - send_k) / 1e3, send_k


#: the rows of the TLS phase, in their first round's order (later rounds rotate it)
TLS_ROWS: tuple[str, ...] = ("udp", "zenoh", "tcp", "tls", "tls_router")
#: the rows with a session pair of their own in the TLS phase
TLS_SESSION_ROWS: tuple[str, ...] = ("tcp", "tls", "tls_router")


@dataclass(frozen=True)
class TlsSetup:
    """The TLS phase's session configs (receiver side and sender side, by row) and router."""

    receiver: dict[str, ZenohConfig]
    sender: dict[str, ZenohConfig]
    router_argv: list[str]
    router_ready: Path


def tls_setup(tmp: Path, config_file: Path | None = None) -> TlsSetup:
    """Certificates in ``tmp/certs`` (operator = the sender, remote = the receiver, router),
    free loopback ports, and the configs of the ``tcp``, ``tls`` and ``tls_router`` rows."""
    from shared.certs import make_deployment, parse_roles

    certs = tmp / "certs"
    make_deployment(certs, parse_roles("operator,remote,router"), days=1)
    tcp, tls, router = free_tcp_port(), free_tcp_port(), free_tcp_port()

    def cfg(role: str | None, **fields: Any) -> ZenohConfig:
        data: dict[str, Any] = {"config_file": config_file, **fields}
        if role is None:
            data["max_links"] = 1
        else:
            data["security"] = str(certs / f"{role}.toml")
        return ZenohConfig.model_validate(data)

    receiver = {
        "tcp": cfg(None, listen=[f"tcp/127.0.0.1:{tcp}"]),
        "tls": cfg("remote", listen=[f"tls/127.0.0.1:{tls}"]),
        "tls_router": cfg("remote", mode="client", connect=[f"tls/127.0.0.1:{router}"]),
    }
    sender = {
        "tcp": cfg(None, connect=[f"tcp/127.0.0.1:{tcp}"]),
        "tls": cfg("operator", connect=[f"tls/127.0.0.1:{tls}"]),
        "tls_router": cfg("operator", mode="client", connect=[f"tls/127.0.0.1:{router}"]),
    }
    ready = tmp / "router_ready.json"
    argv = [
        sys.executable,
        "-c",
        "from shared.router import main; main()",
        "--listen",
        f"tls/127.0.0.1:{router}",
        "--security",
        str(certs / "router.toml"),
        "--ready-file",
        str(ready),
    ]
    return TlsSetup(receiver, sender, argv, ready)


def _start_router(setup: TlsSetup, timeout_s: float = 30.0) -> ChildProcess:
    router = ChildProcess(setup.router_argv)
    deadline = time.monotonic() + timeout_s
    while not setup.router_ready.exists():
        if router.proc.poll() is not None or time.monotonic() > deadline:
            router.stop()
            tail = "\n".join(router.stderr_lines[-10:])
            raise TeleopError(f"teleop-router did not start; stderr tail:\n{tail}")
        time.sleep(0.02)
    return router


def _one_way_ranges(data: Any, name: str, ranges: list[range]) -> np.ndarray:
    seq, send, arr = data[f"{name}_seq"], data[f"{name}_send_ns"], data[f"{name}_arrival_ns"]
    keep = np.zeros(seq.shape, dtype=bool)
    for r in ranges:
        keep |= (seq >= r.start) & (seq < r.stop)
    _, first = np.unique(seq[keep], return_index=True)
    return np.asarray((arr[keep][first] - send[keep][first]) / 1e3, dtype=float)


def tls_metrics(data: Any, ranges: dict[str, list[range]]) -> dict[str, float]:
    """The TLS phase's per-row one-way statistics and the TLS-minus-TCP differences."""
    out: dict[str, float] = {}
    for row, rs in ranges.items():
        us = _one_way_ranges(data, row, rs)
        out.update(_stats(f"tls_cmp_{row}", us, sum(len(r) for r in rs)))
    for row in ("tls", "tls_router"):
        for p in ("p50", "p99"):
            out[f"{row}_minus_tcp_{p}_us"] = (
                out[f"tls_cmp_{row}_oneway_{p}_us"] - out[f"tls_cmp_tcp_oneway_{p}_us"]
            )
    return out


def tls_lines(metrics: dict[str, Any]) -> list[str]:
    """The TLS phase as a small table (one line per row)."""
    lines = ["TLS cost (same run, interleaved; one-way µs, p50 / p99 / p99.9, loss):"]
    for row in TLS_ROWS:
        k = f"tls_cmp_{row}_oneway"
        if f"{k}_p50_us" not in metrics:
            return []
        lines.append(
            f"  {row:10s} {metrics[f'{k}_p50_us']:8.0f} / {metrics[f'{k}_p99_us']:8.0f} / "
            f"{metrics[f'{k}_p999_us']:8.0f}   loss {metrics[f'tls_cmp_{row}_loss_pct']:.2f} %"
        )
    lines.append(
        f"  TLS − TCP: p2p {metrics['tls_minus_tcp_p50_us']:+.0f} / "
        f"{metrics['tls_minus_tcp_p99_us']:+.0f} µs, through the router "
        f"{metrics['tls_router_minus_tcp_p50_us']:+.0f} / "
        f"{metrics['tls_router_minus_tcp_p99_us']:+.0f} µs (p50 / p99)"
    )
    return lines


def tls_markdown_lines(metrics: Mapping[str, Any]) -> list[str]:
    """The TLS phase as a markdown table for ``teleop-bench report`` (empty without it)."""
    if "tls_cmp_tls_oneway_p50_us" not in metrics:
        return []
    what = {
        "udp": "raw UDP socket",
        "zenoh": "Zenoh, kinematics on its UDP link (plain tcp/ + udp/)",
        "tcp": "Zenoh, plain tcp/ only",
        "tls": "Zenoh, tls/ peer to peer (mTLS + ACL)",
        "tls_router": "Zenoh, tls/ through teleop-router (mTLS + ACL)",
    }
    lines = [
        "TLS cost: one-way latency of 64 B samples at 1 kHz, every row in the same run, "
        "interleaved (`teleop-bench transport --tls`); TLS runs over TCP, so it is beside "
        "the plain TCP row.",
        "",
        "| link | p50 µs | p99 µs | p99.9 µs | loss % |",
        "|---|---:|---:|---:|---:|",
    ]
    for row in TLS_ROWS:
        k = f"tls_cmp_{row}"
        lines.append(
            f"| {what[row]} | {metrics[f'{k}_oneway_p50_us']:.0f} | "
            f"{metrics[f'{k}_oneway_p99_us']:.0f} | {metrics[f'{k}_oneway_p999_us']:.0f} | "
            f"{metrics[f'{k}_loss_pct']:.2f} |"
        )
    lines += [
        "",
        f"TLS − TCP: peer to peer {metrics['tls_minus_tcp_p50_us']:+.0f} µs p50, "
        f"{metrics['tls_minus_tcp_p99_us']:+.0f} µs p99; through the router "
        f"{metrics['tls_router_minus_tcp_p50_us']:+.0f} µs p50, "
        f"{metrics['tls_router_minus_tcp_p99_us']:+.0f} µs p99.",
        "",
    ]
    return lines


def run(params: Params, quick: bool) -> dict[str, Any]:
    """Run every phase and return the spec-08 result."""
    listener, connector = loopback_pair()
    if params.zenoh_config_file is not None:
        extra = {"config_file": Path(params.zenoh_config_file)}
        listener, connector = listener.model_copy(update=extra), connector.model_copy(update=extra)
    udp_port = free_udp_port()
    metrics: dict[str, float] = dict(codec_metrics())
    tmp = Path(tempfile.mkdtemp(prefix="bench-transport-"))
    setup = None
    if params.tls:
        cf = None if params.zenoh_config_file is None else Path(params.zenoh_config_file)
        setup = tls_setup(tmp, cf)
    args = [
        listener.model_dump_json(),
        str(udp_port),
        str(params.mesh_bytes),
        "1" if params.direct_callbacks else "0",
        "-" if params.switch_interval_s is None else str(params.switch_interval_s),
        "-"
        if setup is None
        else json.dumps({k: c.model_dump(mode="json") for k, c in setup.receiver.items()}),
    ]
    if params.switch_interval_s is not None:
        sys.setswitchinterval(params.switch_interval_s)
    tls_ranges: dict[str, list[range]] = {}
    with contextlib.ExitStack() as stack:
        if setup is not None:
            stack.enter_context(_start_router(setup))
        child = stack.enter_context(spawn_python(module="bench.transport", args=["--peer", *args]))
        zt = stack.enter_context(ZenohTransport(connector))
        sock = stack.enter_context(socket.socket(socket.AF_INET, socket.SOCK_DGRAM))
        child.wait_for_line(lambda s: s.startswith('{"ready"'), 30)
        peer = _Peer(child)
        if not zt.wait_for_links(2, 10):
            typer.echo(f"warning: only links {zt.links()} (expected tcp + udp)", err=True)
        metrics["zenoh_links_udp"] = float(any(not li.reliable for li in zt.links()))
        kin = zt.publisher(KIN_KEY, DataClass.KINEMATIC)
        model = zt.publisher(MESH_KEY, DataClass.MODEL)
        sock.connect(("127.0.0.1", udp_port))
        clock = time.monotonic_ns

        def send_udp(seq: int) -> None:
            sock.send(encode(operator_sample(seq, clock())))

        def send_zenoh(seq: int) -> None:
            kin.put(encode(operator_sample(seq, clock())))

        # warm-up: until the child's subscription is known here and samples flow
        deadline = time.monotonic() + 10
        seq = 0
        while peer.ask({"cmd": "count"})["zenoh"] == 0 and time.monotonic() < deadline:
            seq = _paced(params.rate_hz, 0.05, send_zenoh, seq)
        seq = _paced(params.rate_hz, params.warmup_s, send_udp, seq)
        seq = _paced(params.rate_hz, params.warmup_s, send_zenoh, seq)
        peer.ask({"cmd": "dump", "path": str(tmp / "warmup.npz")})

        phases: dict[str, range] = {}
        start = seq
        seq = _paced(params.rate_hz, params.duration_s, send_udp, seq)
        phases["udp"] = range(start, seq)
        peer.ask({"cmd": "dump", "path": str(tmp / "udp.npz")})

        start = seq
        seq = _paced(params.rate_hz, params.duration_s, send_zenoh, seq)
        phases["zenoh"] = range(start, seq)
        peer.ask({"cmd": "dump", "path": str(tmp / "zenoh.npz")})

        data = mesh_payload(params.mesh_bytes)
        mesh_starts: list[int] = []
        stop = threading.Event()

        def send_meshes() -> None:
            mesh_id = 0
            while not stop.wait(params.mesh_interval_s):
                chunks = mesh_chunks(mesh_id, data, params.mesh_chunk_bytes)
                t0 = clock()
                mesh_starts.append(t0)
                sent = 0
                for chunk in chunks:
                    model.put(chunk)
                    sent += len(chunk)
                    if params.mesh_rate_mb_s > 0:
                        due_ns = t0 + int(sent / (params.mesh_rate_mb_s * 1e6) * 1e9)
                        time.sleep(max(0.0, (due_ns - clock()) / 1e9))
                    else:
                        time.sleep(0)  # hand the GIL to the 1 kHz loop between chunks
                mesh_id += 1

        mesher = threading.Thread(target=send_meshes, daemon=True)
        start = seq
        mesher.start()
        seq = _paced(params.rate_hz, params.duration_s, send_zenoh, seq)
        stop.set()
        mesher.join()
        phases["burst"] = range(start, seq)
        time.sleep(0.5)  # let the last mesh land (reliable: it will)
        peer.ask({"cmd": "dump", "path": str(tmp / "burst.npz")})

        if setup is not None:
            senders: dict[str, Any] = {"udp": send_udp, "zenoh": send_zenoh}
            tls_only = True
            for row in TLS_SESSION_ROWS:
                t = stack.enter_context(ZenohTransport(setup.sender[row]))
                pub = t.publisher(KIN_KEY, DataClass.KINEMATIC)

                def send_row(seq: int, pub: Any = pub) -> None:
                    pub.put(encode(operator_sample(seq, clock())))

                senders[row] = send_row
                deadline = time.monotonic() + 15
                while peer.ask({"cmd": "count"})[row] == 0 and time.monotonic() < deadline:
                    seq = _paced(params.rate_hz, 0.05, send_row, seq)
                seq = _paced(params.rate_hz, params.warmup_s, send_row, seq)
                if row != "tcp":
                    tls_only &= bool(t.links()) and all(
                        li.src.startswith("tls/") and li.dst.startswith("tls/") for li in t.links()
                    )
            metrics["tls_links_tls_only"] = float(tls_only)
            peer.ask({"cmd": "dump", "path": str(tmp / "tls-warmup.npz")})
            tls_ranges = {row: [] for row in TLS_ROWS}
            slice_s = params.duration_s / params.tls_rounds
            for i in range(params.tls_rounds):
                order = TLS_ROWS[i % len(TLS_ROWS) :] + TLS_ROWS[: i % len(TLS_ROWS)]
                for row in order:
                    start = seq
                    seq = _paced(params.rate_hz, slice_s, senders[row], seq)
                    tls_ranges[row].append(range(start, seq))
            time.sleep(0.2)  # the last slice's samples land
            peer.ask({"cmd": "dump", "path": str(tmp / "tls.npz")})
    if tls_ranges:
        metrics.update(tls_metrics(np.load(tmp / "tls.npz"), tls_ranges))
    udp = np.load(tmp / "udp.npz")
    zen = np.load(tmp / "zenoh.npz")
    burst = np.load(tmp / "burst.npz")
    udp_us, _ = _one_way(udp, "udp", phases["udp"])
    zen_us, _ = _one_way(zen, "zenoh", phases["zenoh"])
    burst_us, burst_send = _one_way(burst, "zenoh", phases["burst"])
    metrics.update(_stats("udp", udp_us, len(phases["udp"])))
    metrics.update(_stats("zenoh", zen_us, len(phases["zenoh"])))

    ids = list(burst["mesh_id"])
    last_ns = dict(zip(ids, burst["mesh_last_ns"], strict=True))
    good = dict(zip(ids, burst["mesh_good_bytes"], strict=True))
    in_flight = np.zeros(burst_send.shape, dtype=bool)
    transfer_ms: list[float] = []
    for mesh_id, t0 in enumerate(mesh_starts):
        t1 = last_ns.get(mesh_id)
        if t1 is None:
            continue
        in_flight |= (burst_send >= t0) & (burst_send <= t1)
        transfer_ms.append((t1 - t0) / 1e6)
    b = _stats("zenoh_burst", burst_us[in_flight], int(in_flight.sum()))
    metrics["zenoh_burst_oneway_p50_us"] = b["zenoh_burst_oneway_p50_us"]
    metrics["zenoh_burst_oneway_p99_us"] = b["zenoh_burst_oneway_p99_us"]
    metrics["zenoh_burst_oneway_p999_us"] = b["zenoh_burst_oneway_p999_us"]
    metrics["zenoh_burst_oneway_max_us"] = b["zenoh_burst_oneway_max_us"]
    metrics["zenoh_burst_samples"] = float(in_flight.sum())
    whole = _stats("zenoh_burstphase", burst_us, len(phases["burst"]))
    metrics["zenoh_burstphase_oneway_p99_us"] = whole["zenoh_burstphase_oneway_p99_us"]
    metrics["zenoh_burst_loss_pct"] = whole["zenoh_burstphase_loss_pct"]
    metrics["burst_meshes_sent"] = float(len(mesh_starts))
    metrics["burst_mesh_bytes_lost"] = float(
        sum(params.mesh_bytes - int(good.get(i, 0)) for i in range(len(mesh_starts)))
    )
    metrics["burst_mesh_transfer_ms_mean"] = (
        float(np.mean(transfer_ms)) if transfer_ms else float("nan")
    )
    metrics["zenoh_over_udp_p50_ratio"] = (
        metrics["zenoh_oneway_p50_us"] / metrics["udp_oneway_p50_us"]
    )
    metrics["burst_p99_increase_us"] = (
        metrics["zenoh_burst_oneway_p99_us"] - metrics["zenoh_oneway_p99_us"]
    )
    return make_result(SUITE, quick=quick, params=asdict(params), metrics=metrics)


TARGETS: tuple[tuple[str, str], ...] = (
    ("zenoh_over_udp_p50_ratio", "<= 3"),
    ("zenoh_oneway_p99_us", "<= 1500"),
    ("burst_p99_increase_us", "<= 1000"),
    ("burst_mesh_bytes_lost", "== 0"),
    ("sample_bytes_1obj", "<= 64"),
)


def check_targets(metrics: dict[str, float | None]) -> list[str]:
    """One line per target: met or MISSED, with the measured value."""
    lines = []
    for key, rule in TARGETS:
        value = metrics.get(key)
        op, bound = rule.split()
        ok = value is not None and (value <= float(bound) if op == "<=" else value == float(bound))
        lines.append(f"{'met   ' if ok else 'MISSED'}  {key} = {value} (target {rule})")
    return lines


def register(app: typer.Typer) -> None:
    @app.command("transport")
    def transport(
        quick: bool = typer.Option(False, "--quick", help="10 s per phase instead of 30 s"),
        json_path: Path | None = typer.Option(None, "--json", help="write spec-08 JSON here"),
        duration_s: float | None = typer.Option(None, help="seconds per phase (overrides)"),
        mesh_chunk_bytes: int = typer.Option(
            65_536, help="model-update chunk size; 0 sends the mesh as one put"
        ),
        indirect: bool = typer.Option(
            False, help="receive through zenoh's indirect callback thread (for comparison)"
        ),
        mesh_rate_mb_s: float = typer.Option(
            0.0, help="bandwidth budget of the mesh sender in MB/s (0: unpaced)"
        ),
        switch_interval_s: float | None = typer.Option(
            None, help="sys.setswitchinterval for both processes (default: Python's 5 ms)"
        ),
        zenoh_config: Path | None = typer.Option(
            None, "--zenoh-config", help="JSON5 zenoh config applied to both sessions first"
        ),
        tls: bool = typer.Option(
            False,
            "--tls",
            help="then the TLS cost: raw UDP, Zenoh UDP link, Zenoh TCP, TLS peer to peer and "
            "TLS through teleop-router, interleaved in one phase (duration_s per row)",
        ),
    ) -> None:
        """One-way latency and loss of 64-byte samples at 1 kHz: Zenoh (kinematics QoS) vs raw
        UDP, then Zenoh during 5 MB mesh bursts; sample sizes and codec time."""
        params = Params(
            duration_s=duration_s if duration_s is not None else (10.0 if quick else 30.0),
            mesh_chunk_bytes=mesh_chunk_bytes,
            direct_callbacks=not indirect,
            mesh_rate_mb_s=mesh_rate_mb_s,
            switch_interval_s=switch_interval_s,
            zenoh_config_file=None if zenoh_config is None else str(zenoh_config),
            tls=tls,
        )
        result = run(params, quick)
        print_metrics(result)
        for line in tls_lines(result["metrics"]):
            typer.echo(line)
        for line in check_targets(result["metrics"]):
            typer.echo(line)
        write_json(result, json_path)


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--peer":
        _peer_main(sys.argv[2:])
    else:
        sys.exit("usage: teleop-bench transport (python -m bench.transport --peer is internal)")
