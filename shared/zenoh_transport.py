"""The Zenoh implementation of :class:`shared.transport.Transport`, with QoS per data class.

Opening: :func:`zenoh_config_entries` turns a :class:`~shared.config.ZenohConfig` into the
zenoh settings it implies (pure, unit-tested); :func:`build_zenoh_config` applies them on top of
the optional JSON5 ``config_file``; :class:`ZenohTransport` opens the session. Any failure to
open (unparsable endpoint, port already in use, bad JSON5 file) is a
:class:`~shared.errors.TransportError` naming the endpoints.

QoS per data class (:data:`QOS`):

============  ================  =========  ============  =======
class         priority          congest.   reliability   express
============  ================  =========  ============  =======
KINEMATIC     REAL_TIME         DROP       BEST_EFFORT   yes
MODEL         DATA              BLOCK      RELIABLE      no
CONTROL       INTERACTIVE_HIGH  BLOCK      RELIABLE      yes
============  ================  =========  ============  =======

Control is express too: it is small and must be prompt, batching buys nothing there.

Which link carries what (measured, zenoh 1.10.2, two peers on loopback, one listening on
``tcp/…`` + ``udp/…``, the other connecting to both, ``transport/unicast/max_links = 2``): the
two peers share one transport with two links, ``tcp`` (``reliability=Reliable``) and ``udp``
(``reliability=BestEffort``), both for priorities 0–7. With a counting UDP and TCP relay placed
on the two paths, 1000 best-effort REAL_TIME puts of 64 B produced 1000 UDP datagrams
(90 B each: 26 B of zenoh framing) and 3 bytes of TCP (a keep-alive); 1000 reliable DATA puts
produced 0 datagrams and 87 000 TCP bytes. So best-effort kinematics really ride UDP when both
endpoints exist; with a TCP endpoint only they silently ride TCP (and share its head-of-line
blocking). ``max_links = 1`` keeps a single link (the first one to connect).
:meth:`ZenohTransport.links` lists the live links so a daemon can log which one it got.

Security (:mod:`shared.security`): with ``cfg.security`` the entries also carry TLS with mutual
authentication, optional user/password and the role access control. Whatever carries the
session beyond loopback (a non-loopback endpoint, zenoh's default listen-on-every-interface,
multicast scouting; read from the *final* config, JSON5 file included) needs it: without it
the session does not open (:class:`~shared.errors.ConfigError`) unless ``cfg.insecure`` is
set, and then a loud warning is logged. Loopback-only sessions are unchanged.

Callbacks only hand off. Subscriber callbacks run *directly* on the zenoh RX thread
(``Callback(indirect=False)``) by default: the sink must be a hand-off (``RingInbox``,
``FifoInbox``, ``loop.call_soon_threadsafe``). ``direct_callbacks=False`` selects zenoh's
indirect mode (a zenoh-owned Python thread fed by a channel). Measured with
``teleop-bench transport`` on the shared 2-core machine (4 s runs, noisy): indirect gave the
lower one-way p50 (34–40 µs vs 49–57 µs direct), but direct gave the better tail while a 5 MB
mesh was arriving (burst p99 0.15–0.3 ms direct vs 0.2–2.7 ms indirect). Direct is the default
because haptics care about the tail; compare with ``teleop-bench transport --indirect``.
Queryable handlers and request completions always run on zenoh's indirect Python thread,
because a handler does real work (serialising a snapshot). Never call zenoh from a sink.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from dataclasses import dataclass
from types import TracebackType
from typing import Any, Self

import zenoh

from shared.config import ZenohConfig
from shared.errors import ConfigError, TransportError
from shared.security import check_security, exposure, security_entries
from shared.transport import (
    DataClass,
    Publisher,
    QueryHandler,
    Received,
    RepliesCallback,
    Sink,
    Subscription,
)

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class Qos:
    """The zenoh publisher settings of one data class."""

    priority: zenoh.Priority
    congestion_control: zenoh.CongestionControl
    reliability: zenoh.Reliability
    express: bool


QOS: dict[DataClass, Qos] = {
    DataClass.KINEMATIC: Qos(
        zenoh.Priority.REAL_TIME,
        zenoh.CongestionControl.DROP,
        zenoh.Reliability.BEST_EFFORT,
        express=True,
    ),
    DataClass.MODEL: Qos(
        zenoh.Priority.DATA,
        zenoh.CongestionControl.BLOCK,
        zenoh.Reliability.RELIABLE,
        express=False,
    ),
    DataClass.CONTROL: Qos(
        zenoh.Priority.INTERACTIVE_HIGH,
        zenoh.CongestionControl.BLOCK,
        zenoh.Reliability.RELIABLE,
        express=True,
    ),
}


@dataclass(frozen=True, slots=True)
class LinkInfo:
    """One live zenoh link (for logs and tests)."""

    src: str
    dst: str
    reliable: bool

    @property
    def protocol(self) -> str:
        return self.src.split("/", 1)[0]


#: the connecting side's reconnection (zenoh 1.10 keys, defaults 1000 / 4000 / 2): an attempt
#: at most every 0.5 s, so a session lost to a long outage is back within ~0.5 s of the link
RECONNECT_RETRY = {"period_init_ms": 250, "period_max_ms": 500, "period_increase_factor": 2}
#: batches zenoh's REAL_TIME transmit queue holds (zenoh's default: 2)
REAL_TIME_QUEUE_BATCHES = 16
#: a connection's handshake given up after this (zenoh's default 10 000 ms), then retried
OPEN_TIMEOUT_MS = 2000


def zenoh_config_entries(cfg: ZenohConfig, password: str | None = None) -> list[tuple[str, str]]:
    """The ``(path, json5 value)`` pairs our config implies, in the order they are applied.

    Scouting: with any endpoint, gossip is off and multicast follows ``multicast_scouting``
    (``None`` means off); without endpoints zenoh's defaults stay (multicast on), unless
    ``multicast_scouting`` says otherwise. A peer that only connects listens nowhere (zenoh's
    default would listen on every interface). ``cfg.security`` adds
    :func:`shared.security.security_entries` (``password``: the content of its
    ``password_file``).
    """
    has_endpoints = bool(cfg.connect or cfg.listen)
    entries: list[tuple[str, str]] = [
        ("mode", json.dumps(cfg.mode)),
        ("transport/unicast/max_links", json.dumps(cfg.max_links)),
    ]
    if cfg.connect:
        entries.append(("connect/endpoints", json.dumps(list(cfg.connect))))
    if cfg.listen:
        entries.append(("listen/endpoints", json.dumps(list(cfg.listen))))
    elif cfg.connect and cfg.mode == "peer":
        # zenoh's default would also listen on every interface (tcp/[::]:0), unseen
        entries.append(("listen/endpoints", "[]"))
    multicast = cfg.multicast_scouting
    if multicast is None and has_endpoints:
        multicast = False
    if multicast is not None:
        entries.append(("scouting/multicast/enabled", json.dumps(multicast)))
    if has_endpoints:
        entries.append(("scouting/gossip/enabled", "false"))
    if cfg.connect:
        # after an outage longer than the lease (10 s, kept: a shorter one closes the
        # transport on shorter cuts) the connecting side re-opens it; zenoh's retry backs off
        # 1 → 2 → 4 s and a handshake stuck on a dead link waits open_timeout (10 s), so
        # the session came back up to ~1 s after the link (measured with a 60 s cut)
        entries.append(("connect/retry", json.dumps(RECONNECT_RETRY)))
        entries.append(("transport/unicast/open_timeout", json.dumps(OPEN_TIMEOUT_MS)))
    # the kinematic (REAL_TIME) queue holds 16 batches instead of zenoh's 2: with DROP and
    # 1 ms wait_before_drop, any TX stall over ~2 ms dropped samples at the sender (3-5 % of
    # the remote's stream in live demos: operator jitter-buffer lost 1 858 of ~40 000; with
    # 16: lost 1). A stall now delays a few samples (the jitter buffer absorbs it) instead
    entries.append(("transport/link/tx/queue/size/real_time", str(REAL_TIME_QUEUE_BATCHES)))
    if cfg.security is not None:
        entries += security_entries(cfg.security, password)
    return entries


def check_exposure(cfg: ZenohConfig, zcfg: zenoh.Config) -> list[str]:
    """Refuse a session that leaves this machine without security (unless ``cfg.insecure``,
    which logs a loud warning); return what leaves it."""

    def get(path: str) -> Any:
        return json.loads(zcfg.get_json(path))

    exposed = exposure(
        cfg.mode,
        get("listen/endpoints"),
        get("connect/endpoints"),
        get("scouting/multicast/enabled"),
    )
    if not exposed or cfg.security is not None:
        return exposed
    if not cfg.insecure:
        raise ConfigError(
            f"zenoh: {', '.join(exposed)} is not loopback and the session has no security: "
            "anyone on that network could steer the robot. Give --security FILE (TLS + mTLS + "
            "access control, see docs/security.md) or, on a trusted network only, --insecure"
        )
    log.warning(
        "INSECURE: %s without TLS, authentication or access control; anyone who can reach "
        "it can read every stream and steer the robot (see docs/security.md)",
        ", ".join(exposed),
    )
    return exposed


def build_zenoh_config(cfg: ZenohConfig) -> zenoh.Config:
    """A ``zenoh.Config``: the JSON5 file first (if any), then our settings on top; then
    :func:`check_exposure`."""
    if cfg.config_file is not None:
        try:
            text = cfg.config_file.read_text()
        except OSError as err:
            raise TransportError(
                f"zenoh config file {str(cfg.config_file)!r} cannot be read: {err}"
            ) from None
        try:
            zcfg = zenoh.Config.from_json5(text)
        except zenoh.ZError as err:
            raise TransportError(
                f"zenoh config file {str(cfg.config_file)!r} is not valid: {err}"
            ) from None
    else:
        zcfg = zenoh.Config()
    password = None if cfg.security is None else check_security(cfg.security)
    for path, value in zenoh_config_entries(cfg, password):
        try:
            zcfg.insert_json5(path, value)
        except zenoh.ZError as err:
            shown = "<hidden>" if path.endswith("password") else value
            raise TransportError(f"zenoh setting {path} = {shown} rejected: {err}") from None
    check_exposure(cfg, zcfg)
    return zcfg


class _ZenohPublisher:
    def __init__(self, pub: zenoh.Publisher) -> None:
        self._pub = pub

    def put(self, payload: bytes) -> None:
        self._pub.put(payload)

    def undeclare(self) -> None:
        self._pub.undeclare()


class _ZenohSubscription:
    def __init__(self, owner: ZenohTransport, entity: Any) -> None:
        self._owner = owner
        self._entity = entity
        self._done = False

    def undeclare(self) -> None:
        with self._owner._lock:
            if self._done:
                return
            self._done = True
            self._owner._entities.discard(self)
            if not self._owner._closed:
                self._entity.undeclare()


class _Request:
    """Collects the replies of one query; completes once, when zenoh drops the handler
    (every queryable finished, or the timeout passed)."""

    def __init__(self, on_replies: RepliesCallback) -> None:
        self._on_replies = on_replies
        self._replies: list[bytes] = []
        self._done = False

    def on_reply(self, reply: zenoh.Reply) -> None:
        sample = reply.ok
        if sample is not None:
            self._replies.append(sample.payload.to_bytes())

    def on_done(self) -> None:
        if not self._done:
            self._done = True
            self._on_replies(self._replies)


class ZenohTransport:
    """A real zenoh session behind the :class:`~shared.transport.Transport` protocol.

    Opens on construction; use as a context manager or call :meth:`close` (idempotent).
    ``direct_callbacks`` runs subscription sinks on zenoh's RX thread (lowest latency; the
    sink must only hand off), see the module docstring.
    """

    def __init__(self, config: ZenohConfig, *, direct_callbacks: bool = True) -> None:
        self.config = config
        self._direct = direct_callbacks
        self._lock = threading.Lock()
        self._entities: set[_ZenohSubscription] = set()
        self._publishers: list[_ZenohPublisher] = []
        self._closed = False
        zcfg = build_zenoh_config(config)
        try:
            self._session = zenoh.open(zcfg)
        except zenoh.ZError as err:
            raise TransportError(
                f"cannot open zenoh session (mode={config.mode}, listen={list(config.listen)}, "
                f"connect={list(config.connect)}): {err}"
            ) from None

    # -- Transport protocol ---------------------------------------------------------------

    def now_ns(self) -> int:
        return time.monotonic_ns()

    def publisher(self, key: str, data_class: DataClass) -> Publisher:
        if "*" in key or "$" in key:
            raise TransportError(f"a publisher needs a concrete key, got {key!r}")
        qos = QOS[data_class]
        with self._lock:
            self._check_open()
            try:
                pub = self._session.declare_publisher(
                    key,
                    priority=qos.priority,
                    congestion_control=qos.congestion_control,
                    express=qos.express,
                    reliability=qos.reliability,
                )
            except zenoh.ZError as err:
                raise TransportError(f"cannot declare publisher on {key!r}: {err}") from None
            wrapped = _ZenohPublisher(pub)
            self._publishers.append(wrapped)
            return wrapped

    def subscribe(self, key: str, sink: Sink) -> Subscription:
        clock = time.monotonic_ns

        def on_sample(sample: zenoh.Sample) -> None:
            sink(Received(str(sample.key_expr), sample.payload.to_bytes(), clock()))

        handler = zenoh.handlers.Callback(on_sample, indirect=not self._direct)
        with self._lock:
            self._check_open()
            try:
                sub = self._session.declare_subscriber(key, handler)
            except zenoh.ZError as err:
                raise TransportError(f"cannot subscribe to {key!r}: {err}") from None
            return self._track(sub)

    def queryable(self, key: str, handler: QueryHandler) -> Subscription:
        def on_query(query: zenoh.Query) -> None:
            with query:
                request = query.payload.to_bytes() if query.payload is not None else b""
                answer = handler(request)
                if answer is not None:
                    query.reply(query.key_expr, answer)

        with self._lock:
            self._check_open()
            try:
                q = self._session.declare_queryable(key, zenoh.handlers.Callback(on_query))
            except zenoh.ZError as err:
                raise TransportError(f"cannot declare queryable on {key!r}: {err}") from None
            return self._track(q)

    def request(
        self, key: str, payload: bytes, on_replies: RepliesCallback, timeout_s: float = 2.0
    ) -> None:
        """Non-blocking: zenoh sends the query and returns; ``on_replies`` runs on zenoh's
        callback thread once every queryable answered or ``timeout_s`` passed."""
        call = _Request(on_replies)
        handler = zenoh.handlers.Callback(call.on_reply, call.on_done)
        with self._lock:
            self._check_open()
            try:
                self._session.get(
                    key,
                    handler,
                    payload=payload,
                    timeout=timeout_s,
                    target=zenoh.QueryTarget.ALL,
                    consolidation=zenoh.ConsolidationMode.NONE,
                )
            except zenoh.ZError as err:
                raise TransportError(f"cannot query {key!r}: {err}") from None

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._entities.clear()
            self._publishers.clear()
        self._session.close()

    # -- extras -----------------------------------------------------------------------------

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        return self._closed

    def links(self) -> list[LinkInfo]:
        """The live links of this session (empty once closed)."""
        with self._lock:
            if self._closed:
                return []
            links = self._session.info.links()
        return [
            LinkInfo(
                str(link.src), str(link.dst), link.reliability != zenoh.Reliability.BEST_EFFORT
            )
            for link in links
        ]

    def wait_for_links(self, count: int = 1, timeout_s: float = 5.0) -> bool:
        """Wait (sleeping, never spinning) until at least ``count`` links are up; whether
        they are. For start-up and tests: a daemon does not need to wait."""
        deadline = time.monotonic() + timeout_s
        while True:
            if len(self.links()) >= count:
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.01)

    def _track(self, entity: Any) -> _ZenohSubscription:
        sub = _ZenohSubscription(self, entity)
        self._entities.add(sub)
        return sub

    def _check_open(self) -> None:
        if self._closed:
            raise TransportError("zenoh transport is closed")
