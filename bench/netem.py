"""``teleop-bench netem``: 1 kHz UDP echo through a real ``teleop-netem proxy`` process.

Processes: this one is the client (sender thread with absolute deadlines and ``time.sleep``,
receiver thread blocking in ``recv``); a child runs a plain UDP echo server; for each profile
(``ideal``, ``5g-single``, ``5g-dual`` and their ``-reorder`` variants) a child runs the proxy
between them. All on loopback, so RTT = receive time − the send time carried in the payload,
on one ``CLOCK_MONOTONIC``.

For each (profile, size ∈ {64, 1400} B) one spec-08 row: ``rtt_mean_ms``, ``rtt_p50_ms``,
``rtt_p99_ms``, ``loss_pct`` and ``late_pct``, the share of echoes that arrived after one with
a higher sequence number (what Zenoh's receive path drops from a best-effort stream). Each
(profile, size) gets its own proxy, whose final stats give ``model_rtt_mean_ms`` (the delays
its model decided for these very packets, there plus back: the calibration, free of the
machine's timing) and ``delivery_late_p50_us`` / ``_p99_us`` (how late its delivery thread
sent them: the emulator's share of ``rtt_mean_ms − model_rtt_mean_ms``). A direct echo (no
proxy) measured in the same run is the baseline of ``ideal_added_p50_us`` /
``ideal_added_p99_us``: the RTT quantile through the ``ideal`` proxy minus the direct one at
64 B (both proxy traversals, there and back), each with its bootstrap 95 % interval
(``…_ci_lo_us`` / ``…_ci_hi_us``) and ``…_below_noise`` = 1 when that interval contains 0: the
figure is then smaller than its noise, and the report says so.

Targets: 5g-single mean RTT 10.6 ms (64 B) and 16.1 ms (1400 B), 5g-dual 2×, both with and
without ``-reorder`` (issue 3 allowed ± 5 % / ± 10 %; the in-order calibration aims at
± 0.5 %); the in-order profiles have ``late_pct`` = 0; ideal adds ≤ 100 µs at p50 and
≤ 500 µs at p99. ``*_err_pct`` / ``*_model_err_pct`` metrics are the relative error of each
measured / model mean against its target.
"""

from __future__ import annotations

import json
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import typer

from bench.results import below_noise, bootstrap_ci, make_result, print_metrics, write_json
from netem.profiles import RTT_64_MS, RTT_1400_MS

SUITE = "netem"
PROFILES = ("ideal", "5g-single", "5g-dual", "5g-single-reorder", "5g-dual-reorder")
SIZES = (64, 1400)
HEADER = struct.Struct("<IQ")  # seq, send_ns
START_DEADLINE_S = 20.0
TARGETS_MS = {
    (f"{profile}{variant}", size): factor * rtt
    for variant in ("", "-reorder")
    for profile, factor in (("5g-single", 1), ("5g-dual", 2))
    for size, rtt in ((64, RTT_64_MS), (1400, RTT_1400_MS))
}


@dataclass(frozen=True)
class Params:
    rate_hz: float = 1000.0
    duration_s: float = 20.0
    warmup_packets: int = 500
    drain_s: float = 0.5
    seed: int = 1
    profiles: tuple[str, ...] = PROFILES  # "ideal" is always run (the overhead metrics)


def echo_main() -> None:
    """Child process: echo UDP datagrams back to their sender; prints its port first."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)
    sock.bind(("127.0.0.1", 0))
    print(sock.getsockname()[1], flush=True)
    while True:
        data, addr = sock.recvfrom(65535)
        sock.sendto(data, addr)


@contextmanager
def _child(args: list[str], stdout: Any = subprocess.DEVNULL) -> Iterator[subprocess.Popen[str]]:
    proc = subprocess.Popen(args, stdout=stdout, stderr=subprocess.DEVNULL, text=True)
    try:
        yield proc
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        if proc.stdout is not None:
            proc.stdout.close()


@contextmanager
def echo_server() -> Iterator[int]:
    with _child(
        [sys.executable, "-c", "from bench.netem import echo_main; echo_main()"],
        stdout=subprocess.PIPE,
    ) as proc:
        assert proc.stdout is not None
        line = proc.stdout.readline().strip()
        if not line.isdigit():
            raise RuntimeError(f"echo server did not start (said {line!r})")
        yield int(line)


@contextmanager
def proxy_process(
    profile: str, target_port: int, seed: int, stats_out: dict[str, Any] | None = None
) -> Iterator[int]:
    """A proxy process for ``profile`` in front of ``target_port``; yields its UDP port.
    Once it has stopped, ``stats_out`` gets its final stats (``teleop-netem proxy
    --stats-json``)."""
    with tempfile.TemporaryDirectory() as tmp:
        ready = Path(tmp) / "ready.json"
        stats = Path(tmp) / "stats.json"
        args = [
            sys.executable, "-c", "from netem.cli import main; main()", "proxy",
            "--profile", profile, "--quiet", "--seed", str(seed),
            "--udp", f"127.0.0.1:0=127.0.0.1:{target_port}", "--ready-file", str(ready),
            "--stats-json", str(stats), "--stats-interval-s", "3600",  # written at exit
        ]  # fmt: skip
        with _child(args) as proc:
            deadline = time.monotonic() + START_DEADLINE_S
            while not ready.exists():
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"teleop-netem proxy -p {profile} did not start")
                time.sleep(0.02)
            listen = json.loads(ready.read_text())["udp"][0]["listen"]
            yield int(listen.rsplit(":", 1)[1])
        if stats_out is not None and stats.exists():
            stats_out.update(json.loads(stats.read_text()))


def model_figures(stats: dict[str, Any]) -> dict[str, float]:
    """From a proxy's final stats: the RTT its model decided for the packets it forwarded
    (mean one-way delay there plus back), and how late its delivery thread sent them."""

    def num(v: Any) -> float:
        return float("nan") if v is None else float(v)

    if not stats.get("forwarders"):
        return {}
    fwd = stats["forwarders"][0]
    return {
        "model_rtt_mean_ms": num(fwd["a_to_b"]["delay_mean_ms"])
        + num(fwd["b_to_a"]["delay_mean_ms"]),
        "delivery_late_p50_us": num(stats.get("delivery_late_p50_us")),
        "delivery_late_p99_us": num(stats.get("delivery_late_p99_us")),
    }


def echo_run(
    port: int, size_bytes: int, p: Params, samples_ms: list[np.ndarray] | None = None
) -> dict[str, float]:
    """Send ``size_bytes`` datagrams at ``rate_hz`` for ``duration_s`` to 127.0.0.1:port
    (the RTTs themselves, ms, appended to ``samples_ms`` when given)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)
    sock.connect(("127.0.0.1", port))
    sock.settimeout(0.1)
    n = int(p.duration_s * p.rate_hz)
    rtt_ns = np.full(n, -1, dtype=np.int64)
    arrivals: list[int] = []  # sequence numbers in arrival order
    done = threading.Event()

    def receive() -> None:
        while not done.is_set():
            try:
                data = sock.recv(65535)
            except TimeoutError:
                continue
            now = time.monotonic_ns()
            seq, sent = HEADER.unpack_from(data)
            if 0 <= seq < n and rtt_ns[seq] < 0:
                rtt_ns[seq] = now - sent
                arrivals.append(seq)

    rx = threading.Thread(target=receive, daemon=True)
    rx.start()
    pad = b"\0" * max(0, size_bytes - HEADER.size)
    period_ns = round(1e9 / p.rate_hz)
    start = time.monotonic_ns() + 10_000_000
    for seq in range(n):
        deadline = start + seq * period_ns
        wait = deadline - time.monotonic_ns()
        if wait > 0:
            time.sleep(wait / 1e9)
        sock.send(HEADER.pack(seq, time.monotonic_ns()) + pad)
    time.sleep(p.drain_s)
    done.set()
    rx.join(5.0)
    sock.close()
    kept = rtt_ns[p.warmup_packets :]
    got = kept[kept >= 0] / 1e6
    if samples_ms is not None:
        samples_ms.append(got)
    if got.size == 0:
        return {"rtt_mean_ms": float("nan"), "rtt_p50_ms": float("nan"),
                "rtt_p99_ms": float("nan"), "loss_pct": 100.0, "late_pct": 0.0}  # fmt: skip
    return {
        "rtt_mean_ms": float(got.mean()),
        "rtt_p50_ms": float(np.percentile(got, 50)),
        "rtt_p99_ms": float(np.percentile(got, 99)),
        "loss_pct": 100.0 * (1.0 - got.size / kept.size),
        "late_pct": late_pct(arrivals, p.warmup_packets),
    }


def late_pct(arrivals: list[int], first: int = 0) -> float:
    """Share (%) of the sequence numbers ≥ ``first`` that arrive after a higher one."""
    newest = -1
    late = total = 0
    for seq in arrivals:
        if seq >= first:
            total += 1
            late += seq < newest
        newest = max(newest, seq)
    return 100.0 * late / total if total else 0.0


def added_noise_metrics(
    direct_ms: np.ndarray, ideal_ms: np.ndarray, suffix: str = ""
) -> dict[str, float]:
    """The bootstrap 95 % interval (µs) of what the ``ideal`` proxy adds at p50 and p99
    (quantile through it minus the direct one), and whether the figure is below that noise
    (the interval contains 0): ``ideal_added_p99_ci_lo_us``, ``…_ci_hi_us``,
    ``ideal_added_p99_below_noise`` (1/0)."""
    out: dict[str, float] = {}
    for q in (50, 99):

        def quantile(x: np.ndarray, q: float = q) -> float:
            return float(np.percentile(x, q))

        lo, hi = bootstrap_ci(ideal_ms, quantile, other=direct_ms, resamples=300)
        out[f"ideal_added_p{q}_ci_lo_us{suffix}"] = 1000 * lo
        out[f"ideal_added_p{q}_ci_hi_us{suffix}"] = 1000 * hi
        out[f"ideal_added_p{q}_below_noise{suffix}"] = float(below_noise((lo, hi)))
    return out


def run(p: Params) -> tuple[list[dict[str, Any]], dict[str, float]]:
    rows: list[dict[str, Any]] = []
    direct: dict[int, dict[str, float]] = {}
    samples: dict[tuple[str, int], list[np.ndarray]] = {}
    with echo_server() as eport:
        for size in SIZES:
            direct[size] = echo_run(eport, size, p, samples.setdefault(("direct", size), []))
            rows.append({"profile": "direct", "size_bytes": size, **direct[size]})
        for profile in ("ideal", *(q for q in p.profiles if q != "ideal")):
            for size in SIZES:  # a proxy per size: its stats then cover that size only
                stats: dict[str, Any] = {}
                keep = samples.setdefault((profile, size), []) if profile == "ideal" else None
                with proxy_process(profile, eport, p.seed, stats) as pport:
                    row = echo_run(pport, size, p, keep)
                rows.append({"profile": profile, "size_bytes": size, **row,
                             **model_figures(stats)})  # fmt: skip
    metrics: dict[str, float] = {}
    by = {(r["profile"], r["size_bytes"]): r for r in rows}
    for size in SIZES:
        suffix = "" if size == 64 else f"_{size}b"
        ideal = by[("ideal", size)]
        metrics[f"ideal_added_p50_us{suffix}"] = 1000 * (
            ideal["rtt_p50_ms"] - direct[size]["rtt_p50_ms"]
        )
        metrics[f"ideal_added_p99_us{suffix}"] = 1000 * (
            ideal["rtt_p99_ms"] - direct[size]["rtt_p99_ms"]
        )
        d_ms, i_ms = samples.get(("direct", size)), samples.get(("ideal", size))
        if d_ms and i_ms:
            metrics |= added_noise_metrics(d_ms[0], i_ms[0], suffix)
    metrics["direct_rtt_p50_us"] = 1000 * direct[64]["rtt_p50_ms"]
    metrics["direct_rtt_p99_us"] = 1000 * direct[64]["rtt_p99_ms"]
    for (profile, size), target in TARGETS_MS.items():
        if (profile, size) not in by:
            continue
        row = by[(profile, size)]
        key = profile.replace("-", "_")
        metrics[f"{key}_{size}b_rtt_mean_ms"] = row["rtt_mean_ms"]
        metrics[f"{key}_{size}b_err_pct"] = 100.0 * (row["rtt_mean_ms"] - target) / target
        metrics[f"{key}_{size}b_late_pct"] = row["late_pct"]
        if "model_rtt_mean_ms" in row:
            model = row["model_rtt_mean_ms"]
            metrics[f"{key}_{size}b_model_rtt_mean_ms"] = model
            metrics[f"{key}_{size}b_model_err_pct"] = 100.0 * (model - target) / target
    return rows, metrics


def register(app: typer.Typer) -> None:
    @app.command("netem")
    def netem(
        quick: bool = typer.Option(False, "--quick", help="3 s per condition instead of 20 s"),
        json_path: Path | None = typer.Option(None, "--json", help="write spec-08 JSON here"),
        duration_s: float | None = typer.Option(None, help="seconds per condition (overrides)"),
        seed: int = typer.Option(1, help="proxy seed"),
        profiles: str = typer.Option(
            ",".join(PROFILES), help="comma-separated profiles ('ideal' always runs)"
        ),
    ) -> None:
        """RTT of a 1 kHz UDP echo through the link emulator per 5G profile and size, and
        the emulator's own added latency in 'ideal' against a direct echo."""
        params = Params(
            duration_s=duration_s if duration_s is not None else (3.0 if quick else 20.0),
            seed=seed,
            profiles=tuple(q.strip() for q in profiles.split(",") if q.strip()),
        )
        rows, metrics = run(params)
        result = make_result(SUITE, quick=quick, params=asdict(params), metrics=metrics, rows=rows)
        for r in rows:
            typer.echo(
                f"{r['profile']:<17} {r['size_bytes']:>5} B  mean {r['rtt_mean_ms']:8.3f} ms  "
                f"p50 {r['rtt_p50_ms']:8.3f}  p99 {r['rtt_p99_ms']:8.3f}  "
                f"loss {r['loss_pct']:.2f} %  late {r['late_pct']:.2f} %"
                + (f"  model {r['model_rtt_mean_ms']:8.3f} ms" if "model_rtt_mean_ms" in r else "")
            )
        print_metrics(result)
        write_json(result, json_path)
