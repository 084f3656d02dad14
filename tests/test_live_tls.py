"""A live session through ``teleop-router`` with TLS, mTLS and the access control (integration).

The four real processes of :class:`bench.live.LiveSession` with ``tls=True``: certificates made
in the output directory, the router on a ``tls/`` loopback port, both daemons clients with
their role's security file, the emulator forwarding the operator's TLS byte stream. The robot
must draw, and every link the router holds must be TLS.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from bench.live import LiveOptions, LiveSession

pytestmark = [pytest.mark.integration, pytest.mark.timeout(90)]


def test_live_session_through_a_tls_router_draws(tmp_path: Path) -> None:
    opts = LiveOptions(
        profile="ideal",
        duration_s=10.0,
        side_m=0.05,
        drawing_speed_m_s=0.08,
        session="tls",
        tls=True,
    )
    with LiveSession(opts, tmp_path) as live:
        assert live.router is not None
        live.wait_operator()
        live.stop()
        res = live.result()

    # the session ran on TLS: the router saw the remote and the proxied operator, TLS only
    links = res.router_links or []
    assert len(links) >= 2, (links, res.router_log)
    assert all(li["src"].startswith("tls/") and li["dst"].startswith("tls/") for li in links)
    assert any("teleop-router: links tls/" in line for line in res.router_log), res.router_log
    # the emulator carried only the TLS stream: one TCP forwarder, both ways busy
    forwarders = (res.proxy_stats or {}).get("forwarders", [])
    assert [f["proto"] for f in forwarders] == ["tcp"], forwarders
    assert forwarders[0]["a_to_b"]["packets"] > 100 and forwarders[0]["b_to_a"]["packets"] > 100
    for cmd in (live.operator_argv(), live.remote_argv()):
        assert "--security" in cmd and not any(a.startswith(("tcp/", "udp/")) for a in cmd)

    # the robot drew: samples followed, ink on the board (real and twin)
    rc = res.remote_stats.get("counters", {})
    assert rc.get("operator_samples", 0) > 1000, rc
    assert rc.get("ink_points", 0) > 200, rc
    assert len(res.real_xy) > 200 and len(res.virtual_xy) > 200
    assert (Path(tmp_path) / "certs" / "ca.pem").is_file()
