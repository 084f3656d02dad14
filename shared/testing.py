"""Helpers for integration tests and benchmarks that use real sockets, sessions and processes.

Generic on purpose, so every integration test reuses them:

- :func:`free_tcp_port`, :func:`free_udp_port` — a port on 127.0.0.1 nobody uses right now
  (bind port 0, read it, release it; never the zenoh default 7447);
- :func:`loopback_pair` — a (listener, connector) pair of :class:`~shared.config.ZenohConfig`
  on loopback, TCP and/or UDP, scouting off;
- :func:`wait_until` — poll a condition with a deadline (sleeping, never spinning);
- :class:`ChildProcess` / :func:`spawn_python` — run ``python -m module`` or ``python -c code``
  with the project's interpreter, collect its output lines in a thread, wait for a line with a
  deadline, and always stop it (context manager).

Example::

    listener, connector = loopback_pair()
    with spawn_python(code=SCRIPT, args=[listener.model_dump_json()]) as child:
        child.wait_for_line(lambda line: line == "ready", timeout_s=10)
        with ZenohTransport(connector) as t:
            ...
"""

from __future__ import annotations

import os
import queue
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Self

from shared.config import ZenohConfig

LOOPBACK = "127.0.0.1"
PROJECT_ROOT = Path(__file__).resolve().parent.parent


def free_tcp_port(host: str = LOOPBACK) -> int:
    """A TCP port on ``host`` that is free right now (bind to 0, then release)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


def free_udp_port(host: str = LOOPBACK) -> int:
    """A UDP port on ``host`` that is free right now (bind to 0, then release)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


def loopback_endpoints(tcp: bool = True, udp: bool = True) -> tuple[str, ...]:
    """Fresh zenoh endpoints on 127.0.0.1: ``tcp/…`` and/or ``udp/…`` (TCP first)."""
    if not (tcp or udp):
        raise ValueError("loopback_endpoints needs tcp, udp or both")
    out: list[str] = []
    if tcp:
        out.append(f"tcp/{LOOPBACK}:{free_tcp_port()}")
    if udp:
        out.append(f"udp/{LOOPBACK}:{free_udp_port()}")
    return tuple(out)


def loopback_pair(
    tcp: bool = True, udp: bool = True, max_links: int = 2
) -> tuple[ZenohConfig, ZenohConfig]:
    """``(listener, connector)`` peer configs on fresh loopback ports, scouting off.

    With both ``tcp`` and ``udp`` (the default) the two sessions get a reliable TCP link and
    a best-effort UDP link, as in deployment.
    """
    endpoints = loopback_endpoints(tcp, udp)
    listener = ZenohConfig(
        mode="peer", listen=endpoints, multicast_scouting=False, max_links=max_links
    )
    connector = ZenohConfig(
        mode="peer", connect=endpoints, multicast_scouting=False, max_links=max_links
    )
    return listener, connector


def wait_until(condition: Callable[[], bool], timeout_s: float, interval_s: float = 0.005) -> bool:
    """Poll ``condition`` until it is true or ``timeout_s`` passed; return its last value."""
    deadline = time.monotonic() + timeout_s
    while True:
        if condition():
            return True
        if time.monotonic() >= deadline:
            return bool(condition())
        time.sleep(interval_s)


class ChildProcess:
    """A Python child process whose stdout lines are collected by a reader thread.

    stderr is collected too (for failure messages). Use as a context manager: leaving it
    terminates the child (SIGTERM, then SIGKILL after ``stop_timeout_s``).
    """

    def __init__(
        self,
        argv: Sequence[str],
        env: Mapping[str, str] | None = None,
        cwd: Path | None = None,
        stop_timeout_s: float = 5.0,
    ) -> None:
        full_env = dict(os.environ)
        full_env["PYTHONUNBUFFERED"] = "1"
        if env:
            full_env.update(env)
        self.argv = list(argv)
        self.stop_timeout_s = stop_timeout_s
        self.proc = subprocess.Popen(
            self.argv,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=full_env,
            cwd=str(cwd or PROJECT_ROOT),
        )
        self.lines: list[str] = []
        self.stderr_lines: list[str] = []
        self._queue: queue.Queue[str | None] = queue.Queue()
        self._threads = [
            threading.Thread(target=self._read_stdout, daemon=True),
            threading.Thread(target=self._read_stderr, daemon=True),
        ]
        for thread in self._threads:
            thread.start()

    def _read_stdout(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            line = line.rstrip("\n")
            self.lines.append(line)
            self._queue.put(line)
        self._queue.put(None)

    def _read_stderr(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.stderr_lines.append(line.rstrip("\n"))

    def wait_for_line(self, predicate: Callable[[str], bool], timeout_s: float) -> str:
        """The next stdout line for which ``predicate`` holds; TimeoutError (with the
        child's stderr) if none comes within ``timeout_s`` or the child exits first."""
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(self._failure(f"no matching line within {timeout_s} s"))
            try:
                line = self._queue.get(timeout=remaining)
            except queue.Empty:
                continue
            if line is None:
                self._queue.put(None)  # keep the end marker for later callers
                raise TimeoutError(self._failure("child exited before a matching line"))
            if predicate(line):
                return line

    def send_line(self, line: str) -> None:
        """Write one line to the child's stdin."""
        assert self.proc.stdin is not None
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def wait(self, timeout_s: float) -> int:
        """Wait for the child to exit on its own; its return code (TimeoutError if not)."""
        try:
            code = self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise TimeoutError(self._failure(f"still running after {timeout_s} s")) from None
        self._release()
        return code

    def stop(self) -> int:
        """Stop the child (idempotent): close its stdin, then SIGTERM after 1 s, SIGKILL
        after ``stop_timeout_s``; its return code."""
        if self.proc.poll() is None:
            if self.proc.stdin is not None and not self.proc.stdin.closed:
                self.proc.stdin.close()  # a child blocked on stdin exits cleanly
            try:
                self.proc.wait(timeout=min(1.0, self.stop_timeout_s))
            except subprocess.TimeoutExpired:
                self.proc.terminate()
            try:
                self.proc.wait(timeout=self.stop_timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._release()
        return self.proc.returncode

    def _release(self) -> None:
        for thread in self._threads:
            thread.join(timeout=1.0)
        for pipe in (self.proc.stdin, self.proc.stdout, self.proc.stderr):
            if pipe is not None and not pipe.closed:
                pipe.close()

    def _failure(self, what: str) -> str:
        tail = "\n".join(self.stderr_lines[-20:])
        return f"{' '.join(self.argv[:3])}…: {what}; stderr tail:\n{tail}"

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()


def spawn_python(
    *,
    module: str | None = None,
    code: str | None = None,
    args: Sequence[str] = (),
    env: Mapping[str, str] | None = None,
) -> ChildProcess:
    """Run ``python -m module args…`` or ``python -c code args…`` with this interpreter,
    from the project root (so the project's packages import)."""
    if (module is None) == (code is None):
        raise ValueError("spawn_python needs exactly one of module= or code=")
    head = ["-m", module] if module is not None else ["-c", code or ""]
    return ChildProcess([sys.executable, *head, *args], env=env)
