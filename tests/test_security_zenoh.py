"""Security with real Zenoh sessions on 127.0.0.1 over TLS (integration).

A peer without a valid certificate (none, or one from another CA, or plain TCP) cannot join;
a viewer identity can subscribe but cannot put on operator keys, nor query the snapshot; an
operator cannot put on remote keys. Both through a TLS router (where the rules bite in a
deployment) and in a direct peer-to-peer link (each daemon enforces them).
"""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from shared.certs import make_deployment, parse_roles
from shared.config import SecurityConfig, ZenohConfig
from shared.errors import TransportError
from shared.keys import Keys
from shared.testing import free_tcp_port, wait_until
from shared.transport import DataClass, FifoInbox
from shared.zenoh_transport import ZenohTransport

pytestmark = pytest.mark.integration

DEADLINE_S = 10.0
#: after the last legitimate sample arrived, how long a forged one sent before it may still lag
STRAGGLER_S = 0.3
KEYS = Keys("sec")


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    good = tmp_path_factory.mktemp("ca-good")
    make_deployment(good, parse_roles("operator,remote,viewer,router"), days=1)
    other = tmp_path_factory.mktemp("ca-other")
    make_deployment(other, parse_roles("operator"), days=1)
    return {"good": good, "other": other}


def sec(folder: Path, role: str) -> SecurityConfig:
    return SecurityConfig.model_validate(
        {
            "role": role,
            "ca_certificate": folder / "ca.pem",
            "certificate": folder / f"{role}.pem",
            "private_key": folder / f"{role}.key",
        }
    )


def listener_cfg(folder: Path, role: str, mode: str = "peer") -> ZenohConfig:
    return ZenohConfig(
        mode=mode,  # type: ignore[arg-type]
        listen=(f"tls/127.0.0.1:{free_tcp_port()}",),
        security=sec(folder, role),
    )


def connector_cfg(folder: Path, role: str, endpoint: str, mode: str = "peer") -> ZenohConfig:
    return ZenohConfig(mode=mode, connect=(endpoint,), security=sec(folder, role))  # type: ignore[arg-type]


class Collector:
    """Everything a subscriber got, as ``(key, payload)``, with a condition to wait on."""

    def __init__(self) -> None:
        self.inbox = FifoInbox()
        self.items: list[tuple[str, bytes]] = []
        self._lock = threading.Lock()

    def poll(self) -> list[tuple[str, bytes]]:
        with self._lock:
            self.items += [(r.key, r.payload) for r in self.inbox.drain()]
            return list(self.items)

    def has(self, payload: bytes) -> bool:
        return any(p == payload for _, p in self.poll())


def put_until_seen(t: ZenohTransport, key: str, payload: bytes, seen: Collector) -> bool:
    """Put ``payload`` (reliable) until ``seen`` has it: the first puts may precede the
    subscription's propagation."""
    pub = t.publisher(key, DataClass.CONTROL)

    def step() -> bool:
        pub.put(payload)
        return seen.has(payload)

    return wait_until(step, DEADLINE_S, interval_s=0.02)


def forged_put(t: ZenohTransport, key: str, payload: bytes) -> None:
    pub = t.publisher(key, DataClass.CONTROL)
    for _ in range(5):
        pub.put(payload)


def settle(check: Collector, legit: bytes) -> None:
    """Wait until ``legit`` (sent after the forgeries) arrived, then a little more."""
    assert wait_until(lambda: check.has(legit), DEADLINE_S)
    wait_until(lambda: False, STRAGGLER_S, interval_s=0.05)


def snapshot_replies(t: ZenohTransport) -> list[bytes]:
    done = threading.Event()
    out: list[bytes] = []

    def on_replies(replies: list[bytes]) -> None:
        out.extend(replies)
        done.set()

    t.request(KEYS.model_snapshot, b"q", on_replies, timeout_s=1.0)
    assert done.wait(DEADLINE_S)
    return out


@pytest.fixture
def router(certs: dict[str, Path]) -> Iterator[str]:
    cfg = listener_cfg(certs["good"], "router", mode="router")
    with ZenohTransport(cfg):
        yield cfg.listen[0]


def test_through_a_tls_router_only_each_role_moves_its_own_keys(
    certs: dict[str, Path], router: str
) -> None:
    good = certs["good"]
    with (
        ZenohTransport(connector_cfg(good, "remote", router, "client")) as remote,
        ZenohTransport(connector_cfg(good, "operator", router, "client")) as operator,
        ZenohTransport(connector_cfg(good, "viewer", router, "client")) as viewer,
    ):
        at_remote, at_operator, at_viewer = Collector(), Collector(), Collector()
        remote.subscribe(KEYS.everything, at_remote.inbox)
        operator.subscribe(KEYS.everything, at_operator.inbox)
        viewer.subscribe(KEYS.everything, at_viewer.inbox)
        remote.queryable(KEYS.model_snapshot, lambda _req: b"scene")

        assert put_until_seen(operator, KEYS.operator_kinematics, b"op-1", at_remote)
        assert put_until_seen(remote, KEYS.remote_kinematics, b"rm-1", at_operator)
        # the viewer subscribes and receives both directions
        assert wait_until(lambda: at_viewer.has(b"op-1") and at_viewer.has(b"rm-1"), DEADLINE_S)

        forged_put(viewer, KEYS.operator_kinematics, b"viewer-kin")
        forged_put(viewer, KEYS.operator_control, b"viewer-ctl")
        forged_put(operator, KEYS.remote_kinematics, b"operator-as-remote")
        forged_put(operator, KEYS.model_updates, b"operator-model")
        forged_put(viewer, KEYS.remote_status, b"viewer-status")
        operator.publisher(KEYS.operator_kinematics, DataClass.CONTROL).put(b"op-2")
        remote.publisher(KEYS.remote_kinematics, DataClass.CONTROL).put(b"rm-2")
        settle(at_remote, b"op-2")
        settle(at_operator, b"rm-2")

        at_remote_payloads = {p for _, p in at_remote.poll()}
        at_operator_payloads = {p for _, p in at_operator.poll()}
        assert not {b"viewer-kin", b"viewer-ctl", b"operator-as-remote", b"operator-model"} & (
            at_remote_payloads
        )
        assert not {b"viewer-status", b"viewer-kin"} & at_operator_payloads

        assert snapshot_replies(operator) == [b"scene"]
        assert snapshot_replies(viewer) == []  # a viewer may not query


def test_peer_to_peer_each_daemon_enforces_the_roles(certs: dict[str, Path]) -> None:
    good = certs["good"]
    remote_cfg = listener_cfg(good, "remote")
    endpoint = remote_cfg.listen[0]
    with (
        ZenohTransport(remote_cfg) as remote,
        ZenohTransport(connector_cfg(good, "operator", endpoint)) as operator,
        ZenohTransport(connector_cfg(good, "viewer", endpoint)) as viewer,
    ):
        at_remote, at_operator = Collector(), Collector()
        remote.subscribe(KEYS.everything, at_remote.inbox)
        operator.subscribe(KEYS.everything, at_operator.inbox)
        assert put_until_seen(operator, KEYS.operator_kinematics, b"op-1", at_remote)
        assert put_until_seen(remote, KEYS.remote_kinematics, b"rm-1", at_operator)
        forged_put(viewer, KEYS.operator_kinematics, b"viewer-kin")
        operator.publisher(KEYS.operator_kinematics, DataClass.CONTROL).put(b"op-2")
        settle(at_remote, b"op-2")
        assert not at_remote.has(b"viewer-kin")
        links = operator.links()
        assert links and all(link.protocol == "tls" for link in links)


def test_a_peer_without_a_valid_certificate_cannot_join(
    certs: dict[str, Path], router: str, tmp_path: Path
) -> None:
    good, other = certs["good"], certs["other"]
    with ZenohTransport(connector_cfg(good, "remote", router, "client")) as remote:
        at_remote = Collector()
        remote.subscribe(KEYS.everything, at_remote.inbox)

        # an operator certificate from another CA: the router refuses the handshake
        stranger = sec(other, "operator")
        with pytest.raises(TransportError, match="cannot open zenoh session"):
            ZenohTransport(ZenohConfig(mode="client", connect=(router,), security=stranger))
        # the right CA but no certificate of its own (mTLS): refused
        no_cert = tmp_path / "no-cert.json5"
        no_cert.write_text(
            json.dumps(
                {"transport": {"link": {"tls": {"root_ca_certificate": str(good / "ca.pem")}}}}
            )
        )
        with pytest.raises(TransportError, match="cannot open zenoh session"):
            ZenohTransport(ZenohConfig(mode="client", connect=(router,), config_file=no_cert))
        # plain TCP to the TLS port: no zenoh session either
        plain = router.replace("tls/", "tcp/")
        with pytest.raises(TransportError, match="cannot open zenoh session"):
            ZenohTransport(ZenohConfig(mode="client", connect=(plain,)))

        # and in peer mode (which keeps retrying instead of failing) it never gets a link
        with ZenohTransport(
            ZenohConfig(mode="peer", connect=(router,), security=stranger)
        ) as lurker:
            lurker.publisher(KEYS.operator_kinematics, DataClass.CONTROL).put(b"stranger")
            assert not lurker.wait_for_links(1, 1.0)
        # the legitimate operator still gets through, the strangers never did
        with ZenohTransport(connector_cfg(good, "operator", router, "client")) as operator:
            assert put_until_seen(operator, KEYS.operator_kinematics, b"op", at_remote)
        assert {p for _, p in at_remote.poll()} == {b"op"}
