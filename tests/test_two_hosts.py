"""Two machines, a router, and several sessions sharing it.

"Two machines" are two network namespaces joined by a veth pair (when running as root with
``ip netns``), else two processes on loopback. Each side is a real process with a real Zenoh
session (:class:`~shared.zenoh_transport.ZenohTransport`), publishing on its session's key
(``Keys(session).operator_kinematics`` / ``remote_kinematics``) and subscribing to everything
of its own session (``teleop/<session>/**``), as the daemons do.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration

ROUTER = Path(sys.executable).parent / "teleop-router"

AGENT = r"""
import json, sys, time
from shared.config import ZenohConfig
from shared.keys import Keys
from shared.transport import DataClass, FifoInbox
from shared.zenoh_transport import ZenohTransport

role, session, mode, endpoint, seconds = sys.argv[1:6]
keys = Keys(session)
side = {"listen": [endpoint]} if role == "remote" and mode == "peer" else {"connect": [endpoint]}
cfg = ZenohConfig(mode=mode, insecure=True, **side)  # plain TCP on purpose: no certs here
inbox = FifoInbox()
with ZenohTransport(cfg) as t:
    t.subscribe(keys.everything if role != "spy" else "teleop/**", inbox)
    mine = keys.remote_kinematics if role == "remote" else keys.operator_kinematics
    pub = t.publisher(mine, DataClass.CONTROL) if role != "spy" else None
    print("ready", flush=True)
    end = time.monotonic() + float(seconds)
    i = 0
    while time.monotonic() < end:
        if pub is not None:
            pub.put(f"{session}|{role}|{i}".encode())
        i += 1
        time.sleep(0.02)
    got = [r.payload.decode() for r in inbox.drain()]
print(json.dumps({"role": role, "session": session, "sent": i, "received": got}), flush=True)
"""


@dataclass(frozen=True)
class Host:
    """How to run a command on one 'machine', and its address."""

    prefix: tuple[str, ...]
    ip: str


def _netns_works() -> str | None:
    """None if two namespaces can be made here, else the reason why not."""
    if os.geteuid() != 0:
        return "not root: cannot create network namespaces"
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2)"
    probe = f"ttprobe{secrets.token_hex(3)}"
    made = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if made.returncode != 0:
        return f"`ip netns add` failed: {made.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return None


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


@pytest.fixture
def two_hosts() -> Iterator[tuple[Host, Host, bool]]:
    """(host A, host B, isolated): two netns joined by a veth pair, else loopback."""
    reason = _netns_works()
    if reason is not None:
        yield Host((), "127.0.0.1"), Host((), "127.0.0.1"), False
        return
    token = secrets.token_hex(3)
    ns = (f"tta{token}", f"ttb{token}")
    veth = (f"vta{token}", f"vtb{token}")
    subnet = f"10.{200 + secrets.randbelow(50)}.{secrets.randbelow(250)}"
    try:
        for name in ns:
            _ip("netns", "add", name)
        _ip("link", "add", veth[0], "type", "veth", "peer", "name", veth[1])
        for i in (0, 1):
            _ip("link", "set", veth[i], "netns", ns[i])
            _ip("-n", ns[i], "addr", "add", f"{subnet}.{i + 1}/24", "dev", veth[i])
            _ip("-n", ns[i], "link", "set", veth[i], "up")
            _ip("-n", ns[i], "link", "set", "lo", "up")
        yield (
            Host(("ip", "netns", "exec", ns[0]), f"{subnet}.1"),
            Host(("ip", "netns", "exec", ns[1]), f"{subnet}.2"),
            True,
        )
    finally:
        for name in ns:
            subprocess.run(["ip", "netns", "del", name], capture_output=True)


def _port(isolated: bool) -> int:
    if isolated:  # a fresh namespace: every port is free
        return 20000 + secrets.randbelow(20000)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _start(host: Host, args: list[str]) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [*host.prefix, *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=Path(__file__).resolve().parents[1],
    )


def _agent(
    host: Host, role: str, session: str, mode: str, endpoint: str, seconds: float
) -> subprocess.Popen[str]:
    return _start(host, [sys.executable, "-c", AGENT, role, session, mode, endpoint, str(seconds)])


def _result(proc: subprocess.Popen[str], timeout_s: float = 60) -> dict[str, object]:
    out, err = proc.communicate(timeout=timeout_s)
    assert proc.returncode == 0, f"agent failed ({proc.returncode}): {err}"
    return json.loads(out.strip().splitlines()[-1])


def _router(host: Host, endpoint: str, ready: Path) -> subprocess.Popen[str]:
    proc = _start(
        host, [str(ROUTER), "--listen", endpoint, "--insecure", "--ready-file", str(ready)]
    )
    deadline = time.monotonic() + 20
    while not ready.exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise AssertionError(f"teleop-router did not start: {_stop(proc)}")
        time.sleep(0.05)
    return proc


def _stop(proc: subprocess.Popen[str]) -> str:
    """Stop (SIGTERM, then SIGKILL after 10 s) and reap; its stderr."""
    if proc.poll() is None:
        proc.terminate()
    try:
        _, err = proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate(timeout=5)
    return err


def _from(result: dict[str, object], role: str, session: str) -> list[str]:
    received = result["received"]
    assert isinstance(received, list)
    return [p for p in received if p.startswith(f"{session}|{role}|")]


def test_peer_listen_and_connect_across_hosts(two_hosts: tuple[Host, Host, bool]) -> None:
    a, b, isolated = two_hosts
    endpoint = f"tcp/{a.ip}:{_port(isolated)}"
    remote = _agent(a, "remote", "s1", "peer", endpoint, 3)
    operator = _agent(b, "operator", "s1", "peer", endpoint, 3)
    r, o = _result(remote), _result(operator)
    assert _from(r, "operator", "s1"), f"remote received nothing from the operator: {r}"
    assert _from(o, "remote", "s1"), f"operator received nothing from the remote: {o}"


def test_through_a_router(two_hosts: tuple[Host, Host, bool], tmp_path: Path) -> None:
    a, b, isolated = two_hosts
    endpoint = f"tcp/{a.ip}:{_port(isolated)}"
    router = _router(a, endpoint, tmp_path / "ready.json")
    try:
        remote = _agent(a, "remote", "s1", "client", endpoint, 3)
        operator = _agent(b, "operator", "s1", "client", endpoint, 3)
        r, o = _result(remote), _result(operator)
    finally:
        router_err = _stop(router)
    assert router.returncode == 0, f"router exit {router.returncode}: {router_err}"
    assert _from(r, "operator", "s1"), f"remote received nothing via the router: {r}"
    assert _from(o, "remote", "s1"), f"operator received nothing via the router: {o}"


def test_two_sessions_share_one_router_without_crosstalk(
    two_hosts: tuple[Host, Host, bool], tmp_path: Path
) -> None:
    a, b, isolated = two_hosts
    endpoint = f"tcp/{a.ip}:{_port(isolated)}"
    router = _router(a, endpoint, tmp_path / "ready.json")
    try:
        procs = {
            (role, s): _agent(a if role == "remote" else b, role, s, "client", endpoint, 4)
            for s in ("alpha", "beta")
            for role in ("remote", "operator")
        }
        spy = _agent(b, "spy", "alpha", "client", endpoint, 4)
        results = {k: _result(p) for k, p in procs.items()}
        seen = _result(spy)
    finally:
        _stop(router)
    # both sessions really crossed the router at the same time
    assert _from(seen, "remote", "alpha") and _from(seen, "remote", "beta"), seen
    for (role, s), res in results.items():
        other = "beta" if s == "alpha" else "alpha"
        peer = "operator" if role == "remote" else "remote"
        received = res["received"]
        assert isinstance(received, list)
        assert _from(res, peer, s), f"{role}/{s} got nothing from its {peer}"
        foreign = [p for p in received if not p.startswith(f"{s}|")]
        assert not foreign, f"{role}/{s} received {len(foreign)} samples of {other}: {foreign[:3]}"
