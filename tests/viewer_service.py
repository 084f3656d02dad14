"""deploy/docker-compose.yml's Rerun viewer service, run outside Docker on loopback.

:func:`viewer_command` is the compose file's own ``viewer`` command with the container's
``0.0.0.0`` and fixed ports swapped for loopback and free ports (nothing else changes), and
:func:`daemon_viz_address` the ``--viz-address`` a compose daemon streams to, pointed at that
process. :class:`Viewer` starts the command, waits until it serves, and reads the address it
prints for a browser. Used by tests/test_deploy.py (the recording the viewer receives) and
tests/test_viz_browser.py (the page a browser opens).
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import IO, Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
COMPOSE = ROOT / "deploy" / "docker-compose.yml"
RERUN = Path(sys.executable).parent / "rerun"
WEB_PORT, GRPC_PORT = 9090, 9876  # the viewer's ports inside its container
_ANSI = re.compile(r"\x1b\[[0-9;]*m")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def compose_services() -> dict[str, Any]:
    data = yaml.safe_load(COMPOSE.read_text())
    services = data["services"]
    assert isinstance(services, dict)
    return services


def viewer_command(web_port: int, grpc_port: int) -> list[str]:
    """The compose ``viewer`` command, bound to loopback on ``web_port`` / ``grpc_port``."""
    command = [str(part) for part in compose_services()["viewer"]["command"]]
    swap = {"0.0.0.0": "127.0.0.1", str(WEB_PORT): str(web_port), str(GRPC_PORT): str(grpc_port)}
    out = [swap.get(part, part) for part in command]
    assert out[0] == "rerun", out
    return [str(RERUN), *out[1:]]


def daemon_viz_address(service: str, grpc_port: int) -> str:
    """A compose daemon's ``--viz-address``, pointed at the loopback viewer."""
    command = [str(part) for part in compose_services()[service]["command"]]
    address = command[command.index("--viz-address") + 1]
    expected = f"rerun+http://viewer:{GRPC_PORT}/proxy"
    assert address == expected, f"{service}: --viz-address {address!r}, expected {expected!r}"
    return address.replace(f"viewer:{GRPC_PORT}", f"127.0.0.1:{grpc_port}")


def wait_http(url: str, deadline_s: float) -> None:
    end = time.monotonic() + deadline_s
    while True:
        try:
            with urllib.request.urlopen(url, timeout=1):
                return
        except (urllib.error.URLError, ConnectionError, TimeoutError):
            if time.monotonic() > end:
                raise
            time.sleep(0.1)


def stop_group(proc: subprocess.Popen[Any]) -> None:
    """Stop a process started with ``start_new_session`` and everything in its group (the
    ``rerun`` script runs the viewer binary as its child)."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(10)


class Viewer:
    """The compose viewer service as a local process (a context manager)."""

    def __init__(self, log_path: Path) -> None:
        self.web_port, self.grpc_port = free_port(), free_port()
        self.log_path = log_path
        self._log: IO[bytes] | None = None
        self.proc: subprocess.Popen[bytes] | None = None

    def __enter__(self) -> Viewer:
        self._log = open(self.log_path, "wb")  # closed in __exit__
        self.proc = subprocess.Popen(
            viewer_command(self.web_port, self.grpc_port),
            stdout=self._log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        wait_http(f"http://127.0.0.1:{self.web_port}/", 30)
        return self

    def address(self, service: str) -> str:
        return daemon_viz_address(service, self.grpc_port)

    def browser_url(self, deadline_s: float = 10.0) -> str:
        """The address the viewer prints for a browser (page and proxy on this host)."""
        end = time.monotonic() + deadline_s
        while True:
            text = _ANSI.sub("", self.log_path.read_text(errors="replace"))
            found = re.search(r"connect at (http://\S+)", text)
            if found:
                return found.group(1)
            if time.monotonic() > end:
                raise AssertionError(f"the viewer printed no address for a browser:\n{text}")
            time.sleep(0.1)

    def __exit__(self, *exc: object) -> None:
        if self.proc is not None:
            stop_group(self.proc)
        if self._log is not None:
            self._log.close()
