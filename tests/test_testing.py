"""shared.testing: the helpers integration tests rely on."""

from __future__ import annotations

import socket
import sys

import pytest

from shared.testing import (
    free_tcp_port,
    free_udp_port,
    loopback_endpoints,
    loopback_pair,
    spawn_python,
    wait_until,
)


def test_free_ports_are_bindable() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as tcp:
        tcp.bind(("127.0.0.1", free_tcp_port()))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp:
        udp.bind(("127.0.0.1", free_udp_port()))


def test_loopback_pair_listens_and_connects_to_the_same_endpoints() -> None:
    listener, connector = loopback_pair()
    assert listener.listen == connector.connect
    assert [e.split("/")[0] for e in listener.listen] == ["tcp", "udp"]
    assert listener.multicast_scouting is False and connector.max_links == 2
    assert all(":7447" not in e for e in listener.listen)
    with pytest.raises(ValueError):
        loopback_endpoints(tcp=False, udp=False)


def test_wait_until_deadline() -> None:
    calls: list[int] = []

    def third_time() -> bool:
        calls.append(1)
        return len(calls) >= 3

    assert wait_until(third_time, 5.0, 0.001)
    assert len(calls) == 3
    assert not wait_until(lambda: False, 0.02)


def test_child_process_lines_stdin_and_exit() -> None:
    code = "import sys\nprint('ready', flush=True)\nprint('got ' + sys.stdin.readline().strip())"
    with spawn_python(code=code) as child:
        assert child.wait_for_line(lambda s: s == "ready", 10) == "ready"
        child.send_line("ping")
        assert child.wait_for_line(lambda s: s.startswith("got"), 10) == "got ping"
        assert child.wait(10) == 0
        with pytest.raises(TimeoutError, match="exited"):
            child.wait_for_line(lambda s: False, 1)


def test_child_failure_reports_stderr() -> None:
    with spawn_python(code="import sys; sys.exit('boom')") as child:
        with pytest.raises(TimeoutError, match="boom"):
            child.wait_for_line(lambda s: True, 10)
        assert child.stop() == 1


def test_spawn_needs_exactly_one_target() -> None:
    with pytest.raises(ValueError):
        spawn_python()
    assert sys.executable
