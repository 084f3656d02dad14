"""The TLS options of the benches without opening a session: ``teleop-bench transport --tls``
(its configs, statistics and report table) and ``LiveOptions.tls`` (the four processes'
argument lists)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bench.live import LiveOptions, LiveSession
from bench.report import extra_sections
from bench.transport import TLS_ROWS, tls_lines, tls_markdown_lines, tls_metrics, tls_setup


def test_transport_tls_setup_pairs_each_row_and_secures_the_tls_ones(tmp_path: Path) -> None:
    setup = tls_setup(tmp_path)
    assert set(setup.receiver) == set(setup.sender) == {"tcp", "tls", "tls_router"}
    assert setup.receiver["tcp"].security is None and setup.receiver["tcp"].max_links == 1
    for row in ("tls", "tls_router"):
        rx, tx = setup.receiver[row], setup.sender[row]
        assert rx.security is not None and rx.security.role == "remote"
        assert tx.security is not None and tx.security.role == "operator"
        assert all(e.startswith("tls/127.0.0.1:") for e in (*rx.listen, *rx.connect, *tx.connect))
    assert setup.sender["tls_router"].mode == "client"
    assert setup.sender["tls_router"].connect == setup.receiver["tls_router"].connect
    assert "--security" in setup.router_argv and (tmp_path / "certs" / "router.toml").is_file()


def _arrays(ranges: dict[str, list[range]], delay_us: dict[str, float]) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for row, rs in ranges.items():
        seq = np.concatenate([np.arange(r.start, r.stop) for r in rs])
        send = seq * 1_000_000
        out[f"{row}_seq"] = seq
        out[f"{row}_send_ns"] = send
        out[f"{row}_arrival_ns"] = send + int(delay_us[row] * 1e3)
    return out


def test_tls_metrics_per_row_over_interleaved_slices_and_the_differences() -> None:
    ranges = {
        row: [range(100 * i + 10 * k, 100 * i + 10 * k + 10) for i in range(3)]
        for k, row in enumerate(TLS_ROWS)
    }
    delay = {"udp": 40.0, "zenoh": 200.0, "tcp": 250.0, "tls": 300.0, "tls_router": 700.0}
    data = _arrays(ranges, delay)
    m = tls_metrics(data, ranges)
    for row in TLS_ROWS:
        assert m[f"tls_cmp_{row}_oneway_p50_us"] == delay[row]
        assert m[f"tls_cmp_{row}_loss_pct"] == 0.0
    assert m["tls_minus_tcp_p50_us"] == 50.0
    assert m["tls_router_minus_tcp_p99_us"] == 450.0
    assert len(tls_lines(m)) == len(TLS_ROWS) + 2
    table = tls_markdown_lines(m)
    assert sum(line.startswith("| Zenoh") or line.startswith("| raw") for line in table) == 5
    section = extra_sections("transport", {"metrics": m}, Path("."))
    assert section[0] == "### TLS cost"
    assert extra_sections("transport", {"metrics": {"udp_oneway_p50_us": 1.0}}, Path(".")) == []


def test_live_tls_runs_the_router_and_only_tls_endpoints(tmp_path: Path) -> None:
    live = LiveSession(LiveOptions(tls=True), tmp_path)
    router, remote, proxy, operator = (
        live.router_argv(),
        live.remote_argv(),
        live.proxy_argv(),
        live.operator_argv(),
    )
    port = live.router_tls
    assert f"tls/127.0.0.1:{port}" in router
    assert remote[remote.index("--connect") + 1] == f"tls/127.0.0.1:{port}"
    assert "--listen" not in remote and "--udp" not in proxy
    assert proxy[proxy.index("--tcp") + 1] == f"127.0.0.1:{live.proxy_tcp}=127.0.0.1:{port}"
    assert operator[operator.index("--connect") + 1] == f"tls/127.0.0.1:{live.proxy_tcp}"
    for argv, role in ((remote, "remote"), (operator, "operator")):
        assert argv[argv.index("--mode") + 1] == "client"
        assert argv[argv.index("--security") + 1] == str(tmp_path / "certs" / f"{role}.toml")


def test_live_without_tls_keeps_the_plain_links(tmp_path: Path) -> None:
    live = LiveSession(LiveOptions(), tmp_path)
    assert live.router_tls == 0
    assert "--udp" in live.proxy_argv() and "--security" not in live.operator_argv()
