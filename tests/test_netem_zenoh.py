"""Two real Zenoh sessions in separate processes talking only through the proxy process.

The subscriber listens on a TCP and a UDP port that only the proxy is told about; the
publisher connects only to the proxy's ports; multicast and gossip scouting are off, so the
direct path is unreachable. Best-effort samples ride the UDP link, reliable ones the TCP
link (zenoh with ``transport/unicast/max_links = 2``); the proxy's stats show both carried
traffic.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration
DEADLINE_S = 60.0

COMMON = """
import json, sys, time, zenoh
def config(mode, key, endpoints):
    return zenoh.Config.from_json5(json.dumps({
        "mode": mode,
        key: {"endpoints": endpoints},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"unicast": {"max_links": 2}},
    }))
"""

SUBSCRIBER = (
    COMMON
    + """
tcp, udp, need = sys.argv[1], sys.argv[2], int(sys.argv[3])
s = zenoh.open(config("peer", "listen", [f"tcp/{tcp}", f"udp/{udp}"]))
counts = {"be": 0, "rel": 0}
def counter(kind):
    def on_sample(sample):
        counts[kind] += 1  # hand-off only: an integer bump
    return on_sample
subs = [s.declare_subscriber("netemtest/be", counter("be")),
        s.declare_subscriber("netemtest/rel", counter("rel"))]
print("ready", flush=True)
deadline = time.monotonic() + 45
while min(counts.values()) < need and time.monotonic() < deadline:
    time.sleep(0.01)
print(json.dumps(counts), flush=True)
for sub in subs:
    sub.undeclare()
s.close()
"""
)

PUBLISHER = (
    COMMON
    + """
tcp, udp = sys.argv[1], sys.argv[2]
s = zenoh.open(config("peer", "connect", [f"tcp/{tcp}", f"udp/{udp}"]))
be = s.declare_publisher("netemtest/be", reliability=zenoh.Reliability.BEST_EFFORT,
                         congestion_control=zenoh.CongestionControl.DROP)
rel = s.declare_publisher("netemtest/rel", reliability=zenoh.Reliability.RELIABLE)
deadline = time.monotonic() + 50
i = 0
while time.monotonic() < deadline:
    be.put(b"be%d" % i)
    rel.put(b"rel%d" % i)
    i += 1
    time.sleep(0.005)
"""
)


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_file(path: Path, proc: subprocess.Popen[bytes]) -> None:
    deadline = time.monotonic() + DEADLINE_S
    while not path.exists():
        assert proc.poll() is None, "process exited early"
        assert time.monotonic() < deadline, f"{path} never appeared"
        time.sleep(0.05)


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()


@pytest.mark.timeout(120)
def test_zenoh_sessions_talk_only_through_the_proxy(tmp_path: Path) -> None:
    sub_tcp, sub_udp = _free_port(socket.SOCK_STREAM), _free_port(socket.SOCK_DGRAM)
    ready = tmp_path / "ready.json"
    stats = tmp_path / "stats.json"
    procs: list[subprocess.Popen[bytes]] = []
    out_path = tmp_path / "sub.out"
    with out_path.open("wb") as sub_out, (tmp_path / "err.txt").open("wb") as err:
        try:
            sub = subprocess.Popen(
                [sys.executable, "-c", SUBSCRIBER, f"127.0.0.1:{sub_tcp}",
                 f"127.0.0.1:{sub_udp}", "50"],
                stdout=sub_out, stderr=err,
            )  # fmt: skip
            procs.append(sub)
            proxy = subprocess.Popen(
                [sys.executable, "-c", "from netem.cli import main; main()", "proxy",
                 "-p", "5g-single", "--quiet", "--seed", "1",
                 "--tcp", f"127.0.0.1:0=127.0.0.1:{sub_tcp}",
                 "--udp", f"127.0.0.1:0=127.0.0.1:{sub_udp}",
                 "--ready-file", str(ready), "--stats-json", str(stats),
                 "--stats-interval-s", "0.2"],
                stdout=subprocess.DEVNULL, stderr=err,
            )  # fmt: skip
            procs.append(proxy)
            _wait_file(ready, proxy)
            bound = json.loads(ready.read_text())
            p_tcp, p_udp = bound["tcp"][0]["listen"], bound["udp"][0]["listen"]
            assert p_tcp.rsplit(":", 1)[1] != str(sub_tcp)
            pub = subprocess.Popen(
                [sys.executable, "-c", PUBLISHER, p_tcp, p_udp],
                stdout=subprocess.DEVNULL, stderr=err,
            )  # fmt: skip
            procs.append(pub)
            assert sub.wait(DEADLINE_S) == 0
            _stop(pub)
            _stop(proxy)
            assert proxy.returncode == 0
        finally:
            for p in procs:
                _stop(p)
    lines = out_path.read_text().splitlines()
    assert lines[0] == "ready"
    counts = json.loads(lines[-1])
    assert counts["be"] >= 50 and counts["rel"] >= 50, counts
    snap = json.loads(stats.read_text())
    by_proto = {f["proto"]: f for f in snap["forwarders"]}
    # both links carried traffic both ways, through the emulated 5G delays
    for proto in ("tcp", "udp"):
        assert by_proto[proto]["a_to_b"]["packets"] > 0, proto
        assert by_proto[proto]["b_to_a"]["packets"] > 0, proto
    assert by_proto["udp"]["a_to_b"]["packets"] >= 50  # the best-effort samples
    assert by_proto["udp"]["a_to_b"]["delay_p50_ms"] > 4.0  # 5g-single uplink


SEQ_SUBSCRIBER = (
    COMMON
    + """
tcp, udp, first, n = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
s = zenoh.open(config("peer", "listen", [f"tcp/{tcp}", f"udp/{udp}"]))
seqs = []
sub = s.declare_subscriber(
    "netemtest/kin", lambda sample: seqs.append(int(sample.payload.to_bytes()))
)  # hand-off only: a list append
print("ready", flush=True)
deadline = time.monotonic() + 45
while (not seqs or seqs[-1] < first + n) and time.monotonic() < deadline:
    time.sleep(0.01)
window = {q for q in seqs if first <= q < first + n}
print(json.dumps({"received": len(window), "highest": max(seqs, default=-1)}), flush=True)
sub.undeclare()
s.close()
"""
)

SEQ_PUBLISHER = (
    COMMON
    + """
tcp, udp, total = sys.argv[1], sys.argv[2], int(sys.argv[3])
s = zenoh.open(config("peer", "connect", [f"tcp/{tcp}", f"udp/{udp}"]))
pub = s.declare_publisher("netemtest/kin", reliability=zenoh.Reliability.BEST_EFFORT,
                          congestion_control=zenoh.CongestionControl.DROP)
start = time.monotonic()
for i in range(total):  # 1 kHz on absolute deadlines, as the operator's kinematics
    wait = start + i / 1000.0 - time.monotonic()
    if wait > 0:
        time.sleep(wait)
    pub.put(b"%d" % i)
time.sleep(1.0)
pub.undeclare()
s.close()
"""
)


@pytest.mark.timeout(120)
@pytest.mark.parametrize(
    ("profile", "loss_pct_range"), [("5g-single", (0.0, 0.5)), ("5g-single-reorder", (5.0, 100.0))]
)
def test_zenoh_best_effort_1khz_loss_through_5g_single(
    profile: str, loss_pct_range: tuple[float, float], tmp_path: Path
) -> None:
    """Zenoh drops a best-effort sample older than the newest it has seen: through the
    in-order 5g-single at most 0.5 % of 1 kHz samples are lost; the -reorder variant (the
    control) loses many. The first 1.5 s (links opening, subscription reaching the
    publisher) are not counted; 2000 samples after it are."""
    first, n = 1500, 2000
    sub_tcp, sub_udp = _free_port(socket.SOCK_STREAM), _free_port(socket.SOCK_DGRAM)
    ready = tmp_path / "ready.json"
    stats = tmp_path / "stats.json"
    procs: list[subprocess.Popen[bytes]] = []
    out_path = tmp_path / "sub.out"
    with out_path.open("wb") as sub_out, (tmp_path / "err.txt").open("wb") as err:
        try:
            sub = subprocess.Popen(
                [sys.executable, "-c", SEQ_SUBSCRIBER, f"127.0.0.1:{sub_tcp}",
                 f"127.0.0.1:{sub_udp}", str(first), str(n)],
                stdout=sub_out, stderr=err,
            )  # fmt: skip
            procs.append(sub)
            proxy = subprocess.Popen(
                [sys.executable, "-c", "from netem.cli import main; main()", "proxy",
                 "-p", profile, "--quiet", "--seed", "1",
                 "--tcp", f"127.0.0.1:0=127.0.0.1:{sub_tcp}",
                 "--udp", f"127.0.0.1:0=127.0.0.1:{sub_udp}",
                 "--ready-file", str(ready), "--stats-json", str(stats)],
                stdout=subprocess.DEVNULL, stderr=err,
            )  # fmt: skip
            procs.append(proxy)
            _wait_file(ready, proxy)
            bound = json.loads(ready.read_text())
            p_tcp, p_udp = bound["tcp"][0]["listen"], bound["udp"][0]["listen"]
            pub = subprocess.Popen(
                [sys.executable, "-c", SEQ_PUBLISHER, p_tcp, p_udp, str(first + n + 300)],
                stdout=subprocess.DEVNULL, stderr=err,
            )  # fmt: skip
            procs.append(pub)
            assert sub.wait(DEADLINE_S) == 0
            _stop(pub)
            _stop(proxy)
        finally:
            for p in procs:
                _stop(p)
    lines = out_path.read_text().splitlines()
    assert lines[0] == "ready"
    result = json.loads(lines[-1])
    assert result["highest"] >= first + n, result  # the whole window was sent and seen
    loss_pct = 100.0 * (1.0 - result["received"] / n)
    udp = next(f for f in json.loads(stats.read_text())["forwarders"] if f["proto"] == "udp")
    assert udp["a_to_b"]["packets"] >= n, udp  # the samples rode the emulated UDP link
    low, high = loss_pct_range
    assert low <= loss_pct <= high, f"{profile}: {loss_pct:.2f} % lost (seed 1), {result}"
