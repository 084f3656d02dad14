"""ZenohTransport: config mapping (unit) and real zenoh sessions on loopback (integration)."""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from shared.config import ZenohConfig
from shared.errors import TransportError
from shared.keys import Keys
from shared.testing import (
    free_tcp_port,
    loopback_pair,
    spawn_python,
    wait_until,
)
from shared.transport import DataClass, FifoInbox, Publisher, RingInbox
from shared.zenoh_transport import QOS, ZenohTransport, zenoh_config_entries

DEADLINE_S = 10.0

# -- unit: what the config implies -------------------------------------------------------------


def test_endpoints_switch_scouting_off_and_set_max_links() -> None:
    cfg = ZenohConfig(connect=("tcp/127.0.0.1:9000", "udp/127.0.0.1:9001"), max_links=3)
    entries = dict(zenoh_config_entries(cfg))
    assert entries["scouting/multicast/enabled"] == "false"
    assert entries["scouting/gossip/enabled"] == "false"
    assert entries["transport/unicast/max_links"] == "3"
    assert json.loads(entries["connect/endpoints"]) == list(cfg.connect)
    assert entries["listen/endpoints"] == "[]"  # not zenoh's default tcp/[::]:0


def test_connecting_side_reconnects_fast_after_a_long_outage() -> None:
    import zenoh

    entries = dict(zenoh_config_entries(ZenohConfig(connect=("tcp/127.0.0.1:9000",))))
    retry = json.loads(entries["connect/retry"])
    assert retry["period_max_ms"] <= 500  # zenoh's default backs off to 4 s
    assert int(entries["transport/unicast/open_timeout"]) < 10_000
    zcfg = zenoh.Config()  # the keys exist in the installed zenoh
    for key, value in entries.items():
        zcfg.insert_json5(key, value)
    assert json.loads(zcfg.get_json("connect/retry"))["period_init_ms"] == retry["period_init_ms"]
    listen_only = dict(zenoh_config_entries(ZenohConfig(listen=("tcp/127.0.0.1:9000",))))
    assert "connect/retry" not in listen_only


def test_no_endpoints_keeps_zenoh_scouting_defaults() -> None:
    entries = dict(zenoh_config_entries(ZenohConfig(mode="client")))
    assert entries["mode"] == '"client"'
    assert "scouting/multicast/enabled" not in entries
    assert "scouting/gossip/enabled" not in entries


def test_qos_per_data_class() -> None:
    import zenoh

    kin, model, ctl = QOS[DataClass.KINEMATIC], QOS[DataClass.MODEL], QOS[DataClass.CONTROL]
    assert (kin.priority, kin.congestion_control, kin.reliability, kin.express) == (
        zenoh.Priority.REAL_TIME,
        zenoh.CongestionControl.DROP,
        zenoh.Reliability.BEST_EFFORT,
        True,
    )
    assert (model.priority, model.congestion_control, model.reliability) == (
        zenoh.Priority.DATA,
        zenoh.CongestionControl.BLOCK,
        zenoh.Reliability.RELIABLE,
    )
    assert (ctl.priority, ctl.congestion_control, ctl.reliability) == (
        zenoh.Priority.INTERACTIVE_HIGH,
        zenoh.CongestionControl.BLOCK,
        zenoh.Reliability.RELIABLE,
    )


# -- integration: two real sessions in this process --------------------------------------------


@pytest.fixture
def pair() -> Iterator[tuple[ZenohTransport, ZenohTransport]]:
    listener_cfg, connector_cfg = loopback_pair()
    with ZenohTransport(listener_cfg) as listener, ZenohTransport(connector_cfg) as connector:
        assert connector.wait_for_links(2, DEADLINE_S)
        yield listener, connector


def publish_until(pub: Publisher, payload: bytes, condition: object, timeout_s: float) -> bool:
    """Publish repeatedly until ``condition()`` holds: the first puts may precede the
    subscription's propagation (and best-effort puts may be dropped)."""

    def step() -> bool:
        pub.put(payload)
        return bool(condition())  # type: ignore[operator]

    return wait_until(step, timeout_s, interval_s=0.01)


@pytest.mark.integration
def test_links_tcp_reliable_and_udp_best_effort(
    pair: tuple[ZenohTransport, ZenohTransport],
) -> None:
    _, connector = pair
    kinds = {(link.protocol, link.reliable) for link in connector.links()}
    assert kinds == {("tcp", True), ("udp", False)}


@pytest.mark.integration
@pytest.mark.parametrize("data_class", list(DataClass))
def test_pub_sub_per_data_class(
    pair: tuple[ZenohTransport, ZenohTransport], data_class: DataClass
) -> None:
    listener, connector = pair
    keys = Keys("t1")
    inbox = FifoInbox()
    listener.subscribe(keys.everything, inbox)
    pub = connector.publisher(f"{keys.prefix}/{data_class.value}", data_class)
    payload = bytes(range(64))
    assert publish_until(pub, payload, lambda: inbox.received > 0, DEADLINE_S)
    got = inbox.drain()[0]
    assert got.key == f"teleop/t1/{data_class.value}"
    assert got.payload == payload
    assert got.arrival_ns <= listener.now_ns()


@pytest.mark.integration
def test_model_updates_arrive_complete_and_in_order(
    pair: tuple[ZenohTransport, ZenohTransport],
) -> None:
    listener, connector = pair
    inbox = FifoInbox()
    listener.subscribe("teleop/t1/model/**", inbox)
    probe = connector.publisher("teleop/t1/model/probe", DataClass.MODEL)
    assert publish_until(probe, b"p", lambda: inbox.received > 0, DEADLINE_S)
    inbox.drain()
    pub = connector.publisher("teleop/t1/model/update", DataClass.MODEL)
    big = bytes(range(256)) * 4096  # 1 MiB, fragmented by zenoh
    for i in range(20):
        pub.put(i.to_bytes(2, "big") + (big if i == 10 else b""))
    assert wait_until(
        lambda: sum(r.key.endswith("/update") for r in list(inbox._items)) >= 20, DEADLINE_S
    )
    items = [r for r in inbox.drain() if r.key.endswith("/update")]
    assert [int.from_bytes(r.payload[:2], "big") for r in items] == list(range(20))
    assert items[10].payload[2:] == big


@pytest.mark.integration
def test_ring_inbox_keeps_latest_kinematics(pair: tuple[ZenohTransport, ZenohTransport]) -> None:
    listener, connector = pair
    ring = RingInbox(maxlen=4)
    listener.subscribe("teleop/t1/kin/**", ring)
    pub = connector.publisher("teleop/t1/kin/operator", DataClass.KINEMATIC)
    assert publish_until(pub, b"x" * 64, lambda: ring.received >= 10, DEADLINE_S)
    assert 1 <= len(ring.drain()) <= 4


@pytest.mark.integration
def test_key_namespacing_between_sessions(pair: tuple[ZenohTransport, ZenohTransport]) -> None:
    listener, connector = pair
    s1, s2 = Keys("s1"), Keys("s2")
    inbox = FifoInbox()
    listener.subscribe(s1.everything, inbox)
    pub1 = connector.publisher(s1.operator_control, DataClass.CONTROL)
    pub2 = connector.publisher(s2.operator_control, DataClass.CONTROL)
    assert publish_until(pub1, b"warmup", lambda: inbox.received > 0, DEADLINE_S)
    for _ in range(10):
        pub2.put(b"other session")
    pub1.put(b"mine")  # same reliable link, in order: s2's puts would have arrived first
    assert wait_until(lambda: any(r.payload == b"mine" for r in list(inbox._items)), DEADLINE_S)
    assert {r.key for r in inbox.drain()} == {s1.operator_control}


@pytest.mark.integration
def test_queryable_and_request(pair: tuple[ZenohTransport, ZenohTransport]) -> None:
    listener, connector = pair
    keys = Keys("t1")
    listener.queryable(keys.model_snapshot, lambda req: b"snapshot:" + req)
    replies: list[list[bytes]] = []
    done = threading.Event()

    def on_replies(got: list[bytes]) -> None:
        replies.append(got)
        done.set()

    def ask() -> bool:
        done.clear()
        connector.request(keys.model_snapshot, b"v7", on_replies, timeout_s=2.0)
        done.wait(DEADLINE_S)
        return bool(replies and replies[-1])

    # the queryable's declaration reaches the other peer asynchronously: retry until seen
    assert wait_until(ask, DEADLINE_S, interval_s=0.05)
    assert replies[-1] == [b"snapshot:v7"]


@pytest.mark.integration
def test_request_without_queryable_completes_empty(
    pair: tuple[ZenohTransport, ZenohTransport],
) -> None:
    _, connector = pair
    done = threading.Event()
    got: list[list[bytes]] = []

    def on_replies(replies: list[bytes]) -> None:
        got.append(replies)
        done.set()

    connector.request("teleop/t1/nobody", b"", on_replies, timeout_s=0.5)
    assert done.wait(DEADLINE_S)
    assert got == [[]]


@pytest.mark.integration
def test_undeclare_stops_delivery(pair: tuple[ZenohTransport, ZenohTransport]) -> None:
    listener, connector = pair
    inbox = FifoInbox()
    sub = listener.subscribe("teleop/t1/**", inbox)
    pub = connector.publisher("teleop/t1/ctl/operator", DataClass.CONTROL)
    assert publish_until(pub, b"a", lambda: inbox.received > 0, DEADLINE_S)
    sub.undeclare()
    sub.undeclare()  # idempotent
    late = FifoInbox()
    listener.subscribe("teleop/t1/**", late)
    assert publish_until(pub, b"b", lambda: late.received > 0, DEADLINE_S)
    before = inbox.received
    pub.put(b"c")
    assert wait_until(lambda: late.received >= 2 and b"c" in [r.payload for r in late.drain()], 5)
    assert inbox.received == before


@pytest.mark.integration
def test_close_releases_ports_and_is_idempotent() -> None:
    listener_cfg, _ = loopback_pair()
    first = ZenohTransport(listener_cfg)
    first.close()
    first.close()
    assert first.closed
    assert first.links() == []
    with pytest.raises(TransportError, match="closed"):
        first.publisher("teleop/t1/x", DataClass.CONTROL)
    with ZenohTransport(listener_cfg) as again:  # same ports: released by close()
        assert not again.closed


@pytest.mark.integration
def test_port_in_use_is_transport_error() -> None:
    listener_cfg, _ = loopback_pair(udp=False)
    with ZenohTransport(listener_cfg), pytest.raises(TransportError, match="in use"):
        ZenohTransport(listener_cfg)


@pytest.mark.integration
def test_unresolvable_listen_endpoint_is_transport_error() -> None:
    with pytest.raises(TransportError, match="cannot open zenoh session"):
        # insecure: a host name is not loopback, so the security check would come first
        ZenohTransport(
            ZenohConfig(listen=(f"tcp/no-such-host.invalid:{free_tcp_port()}",), insecure=True)
        )


@pytest.mark.integration
def test_bad_json5_file_is_transport_error(tmp_path: Path) -> None:
    bad = tmp_path / "zenoh.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(TransportError, match="not valid"):
        ZenohTransport(ZenohConfig(config_file=bad, multicast_scouting=False))


@pytest.mark.integration
def test_json5_file_applied_before_our_settings(tmp_path: Path) -> None:
    listener_cfg, connector_cfg = loopback_pair(udp=False)
    file = tmp_path / "zenoh.json5"
    file.write_text('{ mode: "client", transport: { unicast: { max_links: 1 } } }')
    cfg = listener_cfg.model_copy(update={"config_file": file})
    with ZenohTransport(cfg) as listener, ZenohTransport(connector_cfg) as connector:
        assert connector.wait_for_links(1, DEADLINE_S)  # peer mode (ours) won over the file
        assert listener.links()


# -- integration: two real processes -----------------------------------------------------------

ECHO_CHILD = """
import sys, threading
from shared.config import ZenohConfig
from shared.transport import DataClass
from shared.zenoh_transport import ZenohTransport

cfg = ZenohConfig.model_validate_json(sys.argv[1])
with ZenohTransport(cfg) as t:
    back = t.publisher("teleop/x/ctl/remote", DataClass.CONTROL)
    t.subscribe("teleop/x/kin/operator", lambda r: back.put(b"echo:" + r.payload))
    t.queryable("teleop/x/model/snapshot", lambda req: b"objects:" + req)
    print("ready", flush=True)
    sys.stdin.readline()  # until the parent closes stdin
"""


@pytest.mark.integration
def test_two_processes_kinematics_echo_and_query() -> None:
    listener_cfg, connector_cfg = loopback_pair()
    with spawn_python(code=ECHO_CHILD, args=[listener_cfg.model_dump_json()]) as child:
        child.wait_for_line(lambda line: line == "ready", DEADLINE_S)
        with ZenohTransport(connector_cfg) as parent:
            assert parent.wait_for_links(2, DEADLINE_S)
            echoes = FifoInbox()
            parent.subscribe("teleop/x/ctl/remote", echoes)
            pub = parent.publisher("teleop/x/kin/operator", DataClass.KINEMATIC)
            assert publish_until(pub, b"k" * 64, lambda: echoes.received > 0, DEADLINE_S)
            assert echoes.drain()[0].payload == b"echo:" + b"k" * 64

            replies: list[list[bytes]] = []
            done = threading.Event()

            def on_replies(got: list[bytes]) -> None:
                replies.append(got)
                done.set()

            def ask() -> bool:
                done.clear()
                parent.request("teleop/x/model/snapshot", b"all", on_replies)
                done.wait(DEADLINE_S)
                return bool(replies and replies[-1])

            assert wait_until(ask, DEADLINE_S, interval_s=0.05)
            assert replies[-1] == [b"objects:all"]
        assert child.stop() is not None


def test_the_kinematic_queue_absorbs_short_tx_stalls() -> None:
    """zenoh's REAL_TIME queue of 2 batches (DROP, 1 ms wait) dropped 3-5 % of a live 1 kHz
    stream at the sender; the daemons' config raises it, and zenoh accepts the key."""
    import zenoh

    from shared.config import ZenohConfig
    from shared.zenoh_transport import REAL_TIME_QUEUE_BATCHES, zenoh_config_entries

    entries = dict(zenoh_config_entries(ZenohConfig()))
    assert entries["transport/link/tx/queue/size/real_time"] == str(REAL_TIME_QUEUE_BATCHES)
    assert REAL_TIME_QUEUE_BATCHES > 2
    cfg = zenoh.Config()
    cfg.insert_json5("transport/link/tx/queue/size/real_time", str(REAL_TIME_QUEUE_BATCHES))
    assert cfg.get_json("transport/link/tx/queue/size/real_time") == str(REAL_TIME_QUEUE_BATCHES)
