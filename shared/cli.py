"""What every command line of the project shares: the Zenoh options and the error handling.

The options are typer ``Annotated`` aliases, defined once::

    @app.command()
    def run(
        config: ConfigFileOpt = None,
        mode: ModeOpt = None,
        connect: ConnectOpt = None,
        listen: ListenOpt = None,
        zenoh_config: ZenohConfigOpt = None,
        security: SecurityOpt = None,
        insecure: InsecureOpt = False,
        session: SessionOpt = None,
    ) -> None:
        overrides = zenoh_overrides(
            mode, connect, listen, zenoh_config, session, security=security, insecure=insecure
        )
        cfg = load(DaemonConfig, config, overrides)
        asyncio.run(daemon.run(cfg))

    def main() -> None:
        run_cli(app)

:func:`zenoh_overrides` returns the dotted keys :func:`shared.config.load` applies on top of the
TOML file (``zenoh.mode``, ``zenoh.connect``, ``zenoh.listen``, ``zenoh.config_file``,
``zenoh.security``, ``zenoh.insecure``, ``session``); options left out are absent, so the
file's values stay. :func:`run_cli` catches
:class:`~shared.errors.TeleopError`, prints ``Type: message`` to stderr and exits 1.
"""

from __future__ import annotations

import socket
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer

from shared.errors import ConfigError, TeleopError

T = TypeVar("T")

ConfigFileOpt = Annotated[
    Path | None,
    typer.Option("--config", help="TOML configuration file (CLI options override it)."),
]
ModeOpt = Annotated[
    str | None,
    typer.Option("--mode", help="Zenoh mode: peer, client or router."),
]
ConnectOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--connect",
        help="Zenoh endpoint to connect to, e.g. tcp/10.0.0.2:7447 (repeatable). "
        "Any endpoint switches multicast and gossip scouting off.",
    ),
]
ListenOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--listen",
        help="Zenoh endpoint to listen on, e.g. udp/0.0.0.0:7448 (repeatable). "
        "Give a tcp/ and a udp/ endpoint so kinematics ride UDP.",
    ),
]
ZenohConfigOpt = Annotated[
    Path | None,
    typer.Option("--zenoh-config", help="Zenoh JSON5 config file, applied before our settings."),
]
SecurityOpt = Annotated[
    Path | None,
    typer.Option(
        "--security",
        help="Security TOML (role, CA, certificate, key; made by teleop-certs): TLS with mutual "
        "authentication and access control on every link. Needed whenever an endpoint is not "
        "loopback (docs/security.md).",
    ),
]
InsecureOpt = Annotated[
    bool,
    typer.Option(
        "--insecure",
        help="Allow non-loopback endpoints without --security (trusted networks only; anyone "
        "who reaches them can steer the robot). Logs a warning.",
    ),
]
SessionOpt = Annotated[
    str | None,
    typer.Option("--session", help="Session name: every key lives under teleop/<session>/."),
]

# the Rerun view, the same on both daemons
VizOpt = Annotated[
    str | None,
    typer.Option(
        "--viz",
        help="Rerun view: none, spawn (local viewer), connect (--viz-address), serve "
        "(web viewer on --viz-web-port) or save (--viz-rrd).",
    ),
]
VizAddressOpt = Annotated[
    str | None,
    typer.Option(
        "--viz-address", help="Viewer URL for --viz connect, e.g. rerun+http://host:9876/proxy."
    ),
]
VizRrdOpt = Annotated[Path | None, typer.Option("--viz-rrd", help="Recording file for --viz save.")]
VizWebPortOpt = Annotated[
    int | None, typer.Option("--viz-web-port", help="Web viewer port for --viz serve.")
]


def given_overrides(pairs: Iterable[tuple[str, object]]) -> dict[str, object]:
    """The dotted ``(key, value)`` overrides of the options that were given (value not None)."""
    return {key: value for key, value in pairs if value is not None}


def path_text(path: Path | None) -> str | None:
    """A path option as the config takes it: its text, or None when it was not given."""
    return None if path is None else str(path)


def viz_overrides(
    viz: str | None, address: str | None, rrd: Path | None, web_port: int | None
) -> dict[str, object]:
    """Dotted config overrides of the --viz options that were given."""
    return given_overrides(
        (
            ("viz.mode", viz),
            ("viz.address", address),
            ("viz.rrd_path", path_text(rrd)),
            ("viz.web_port", web_port),
        )
    )


def zenoh_overrides(
    mode: str | None = None,
    connect: list[str] | None = None,
    listen: list[str] | None = None,
    zenoh_config: Path | None = None,
    session: str | None = None,
    *,
    security: Path | None = None,
    insecure: bool = False,
    zenoh_prefix: str = "zenoh",
    session_key: str = "session",
) -> dict[str, Any]:
    """Dotted overrides for :func:`shared.config.load` from the shared options; only the
    options actually given appear. ``zenoh_prefix`` is where the daemon's config keeps its
    :class:`~shared.config.ZenohConfig` (``""`` when the model *is* a ZenohConfig). Every
    ``--connect`` host must resolve (:func:`check_hosts_resolve`), else a ConfigError naming
    the option and the endpoint: zenoh would start and retry it silently forever.
    ``security`` is the path of a security TOML (the config model reads it)."""
    base = f"{zenoh_prefix}." if zenoh_prefix else ""
    out: dict[str, Any] = {}
    if mode is not None:
        out[f"{base}mode"] = mode
    if connect:
        check_hosts_resolve(connect, "--connect")
        out[f"{base}connect"] = list(connect)
    if listen:
        out[f"{base}listen"] = list(listen)
    if zenoh_config is not None:
        out[f"{base}config_file"] = str(zenoh_config)
    if security is not None:
        out[f"{base}security"] = str(security)
    if insecure:
        out[f"{base}insecure"] = True
    if session is not None:
        out[session_key] = session
    return out


def endpoint_host(endpoint: str) -> str | None:
    """The host of ``proto/host:port[#...]`` (IPv6 brackets dropped); None for a unix socket
    or an endpoint that does not have that shape (the config validator names those)."""
    proto, sep, rest = endpoint.partition("/")
    if not sep or proto == "unixsock-stream":
        return None
    host, colon, _port = rest.split("#", 1)[0].rpartition(":")
    if not colon or not host:
        return None
    return host[1:-1] if host.startswith("[") and host.endswith("]") else host


def check_hosts_resolve(endpoints: Sequence[str], option: str) -> None:
    """Raise a ConfigError naming ``option`` and the endpoint if a host name in
    ``endpoints`` does not resolve. Zenoh itself would keep retrying such an endpoint in the
    background, so a typo would start a daemon that silently never connects."""
    for endpoint in endpoints:
        host = endpoint_host(endpoint)
        if host is None:
            continue
        try:
            socket.getaddrinfo(host, None)
        except (OSError, UnicodeError) as err:
            reason = err.strerror if isinstance(err, OSError) and err.strerror else str(err)
            raise ConfigError(
                f"{option} {endpoint!r}: host {host!r} does not resolve ({reason})"
            ) from None


def error_line(err: TeleopError) -> str:
    """``Type: message``, as every CLI prints it."""
    return f"{type(err).__name__}: {err}"


@contextmanager
def cli_errors() -> Iterator[None]:
    """Turn a :class:`TeleopError` escaping the block into ``Type: message`` on stderr and
    exit status 1 (for use inside a typer command)."""
    try:
        yield
    except TeleopError as err:
        typer.echo(error_line(err), err=True)
        raise SystemExit(1) from None


def run_cli(fn: Callable[[], T]) -> T:
    """Call ``fn`` (a typer app or any function) under :func:`cli_errors`."""
    with cli_errors():
        return fn()
