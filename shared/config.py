"""Configuration: one frozen pydantic model per concept, loaded from TOML with CLI overrides.

Every model derives from :class:`Frozen` (``frozen=True``, ``extra="forbid"``); units are in the
field names. :func:`load` turns any validation failure into a :class:`~shared.errors.ConfigError`
whose message names the field (dotted path) and quotes the bad value, e.g.::

    ConfigError: zenoh.mode = 'pear': Input should be 'peer', 'client' or 'router'
"""

from __future__ import annotations

import ipaddress
import re
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from shared.errors import ConfigError
from shared.files import decode_utf8, describe_os_error

M = TypeVar("M", bound=BaseModel)


class Frozen(BaseModel):
    """Base of every configuration model: immutable, unknown fields rejected."""

    model_config = ConfigDict(frozen=True, extra="forbid")


def _endpoint_ok(endpoint: str) -> bool:
    proto, sep, rest = endpoint.partition("/")
    if not sep or proto not in {"tcp", "udp", "quic", "tls", "ws", "unixsock-stream"}:
        return False
    if proto == "unixsock-stream":
        return bool(rest)
    host, colon, port = rest.rpartition(":")
    port = port.split("#", 1)[0]
    return bool(colon and host and port.isdigit() and 0 < int(port) < 65536)


Role = Literal["operator", "remote", "viewer", "router"]
ROLES: tuple[Role, ...] = ("operator", "remote", "viewer", "router")
SECURE_PROTOCOLS = ("tls", "quic")


class Identities(Frozen):
    """The certificate common names (CN) of each role: the access-control subjects.

    ``teleop-certs make`` names each certificate after its role, so the defaults match it; a
    deployment with two operator stations lists both, e.g. ``operator = ["op-a", "op-b"]``.
    """

    operator: tuple[str, ...] = ("operator",)
    remote: tuple[str, ...] = ("remote",)
    viewer: tuple[str, ...] = ("viewer",)
    router: tuple[str, ...] = ("router",)

    @model_validator(mode="after")
    def _disjoint(self) -> Identities:
        seen: dict[str, str] = {}
        for role in ROLES:
            names = getattr(self, role)
            if not names:
                raise ValueError(f"identities.{role} = (): every role needs at least one name")
            for name in names:
                if not name or name != name.strip():
                    raise ValueError(f"identities.{role}: bad common name {name!r}")
                if name in seen and seen[name] != role:
                    raise ValueError(
                        f"identities: {name!r} is both a {seen[name]} and a {role} identity"
                    )
                seen[name] = role
        return self


class SecurityConfig(Frozen):
    """TLS with mutual authentication, optional user/password, and access control.

    ``role`` is who this process is; its certificate (``certificate``/``private_key``, signed
    by ``ca_certificate``) must carry a common name listed for that role in ``identities``.
    Every session with a SecurityConfig enforces the same role policy on its neighbours
    (``access_control``; :mod:`shared.security` has the rules). ``username`` with
    ``password_file`` adds Zenoh's user/password authentication towards a listener that
    holds a ``users_file`` (Zenoh's ``dictionary_file``: one ``user:password`` a line).
    """

    role: Role
    ca_certificate: Path
    certificate: Path
    private_key: Path
    identities: Identities = Identities()
    session: str | None = Field(
        default=None, description="limit the access rules to teleop/<session>/ (None: any)"
    )
    access_control: bool = True
    verify_name_on_connect: bool = Field(
        default=True, description="the listener's certificate must name the host connected to"
    )
    username: str | None = None
    password_file: Path | None = None
    users_file: Path | None = None

    @field_validator("session")
    @classmethod
    def _check_session(cls, value: str | None) -> str | None:
        if value is not None and not re.fullmatch(r"[A-Za-z0-9_-]{1,64}", value):
            raise ValueError(
                f"must be 1-64 characters of letters, digits, '-' or '_', got {value!r}"
            )
        return value

    @model_validator(mode="after")
    def _check_user(self) -> SecurityConfig:
        if (self.username is None) != (self.password_file is None):
            raise ValueError(
                f"username and password_file go together, got username={self.username!r}, "
                f"password_file={None if self.password_file is None else str(self.password_file)!r}"
            )
        return self


def read_security_file(path: Path) -> dict[str, Any]:
    """A security TOML file as a dict, its relative paths resolved against its folder."""
    data = read_toml(path)
    base = path.parent
    for name in ("ca_certificate", "certificate", "private_key", "password_file", "users_file"):
        value = data.get(name)
        if isinstance(value, str) and not Path(value).is_absolute():
            data[name] = str(base / value)
    return data


def is_loopback_endpoint(endpoint: str) -> bool:
    """Whether a zenoh endpoint stays on this machine (127.0.0.0/8, ::1, localhost, unix
    sockets). ``0.0.0.0`` and ``[::]`` listen on every interface: not loopback."""
    proto, _, rest = endpoint.partition("/")
    if proto == "unixsock-stream":
        return True
    host = rest.split("#", 1)[0].rpartition(":")[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class ZenohConfig(Frozen):
    """How a daemon joins the Zenoh network.

    With any ``connect`` or ``listen`` endpoint given, multicast and gossip scouting are
    switched off, so that an emulator placed between the daemons cannot be bypassed.
    Kinematics ride a UDP link when both a TCP and a UDP endpoint are configured
    (``transport/unicast/max_links`` is then raised above 1).
    """

    mode: Literal["peer", "client", "router"] = "peer"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    multicast_scouting: bool | None = Field(
        default=None, description="None: on only when no endpoint is given"
    )
    max_links: int = Field(default=2, ge=1, le=8)
    config_file: Path | None = Field(
        default=None, description="a zenoh JSON5 config file applied before these settings"
    )
    security: SecurityConfig | None = Field(
        default=None, description="TLS + mTLS + access control (a table, or a TOML file's path)"
    )
    insecure: bool = Field(
        default=False, description="allow non-loopback endpoints without security (loudly)"
    )

    @field_validator("security", mode="before")
    @classmethod
    def _security_file(cls, value: Any) -> Any:
        if isinstance(value, str | Path):
            try:
                return read_security_file(Path(value))
            except ConfigError as err:
                raise ValueError(str(err)) from None
        return value

    @model_validator(mode="after")
    def _check_security(self) -> ZenohConfig:
        if self.security is None:
            return self
        if self.insecure:
            raise ValueError("insecure = True contradicts a security configuration")
        for endpoint in (*self.connect, *self.listen):
            if endpoint.partition("/")[0] not in SECURE_PROTOCOLS:
                raise ValueError(
                    f"with security every endpoint must be tls/ or quic/, got {endpoint!r}"
                )
        return self

    @field_validator("connect", "listen")
    @classmethod
    def _check_endpoints(cls, value: tuple[str, ...]) -> tuple[str, ...]:
        for endpoint in value:
            if not _endpoint_ok(endpoint):
                raise ValueError(
                    f"endpoint must look like 'tcp/127.0.0.1:7447' or 'udp/[::1]:7448', "
                    f"got {endpoint!r}"
                )
        return value


def set_dotted(data: dict[str, Any], dotted: str, value: Any) -> None:
    """Set ``data['a']['b'] = value`` for ``dotted == 'a.b'``, creating tables on the way."""
    parts = dotted.split(".")
    node = data
    for part in parts[:-1]:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ConfigError(f"{dotted}: {part!r} is not a table in the configuration")
        node = child
    node[parts[-1]] = value


def format_validation_error(err: ValidationError, data: Mapping[str, Any] | None = None) -> str:
    """One line per problem: ``field.path = <bad value>: reason``."""
    lines = []
    for problem in err.errors():
        loc = ".".join(str(p) for p in problem["loc"]) or "<root>"
        value = problem.get("input")
        lines.append(f"{loc} = {value!r}: {problem['msg']}")
    return "; ".join(lines)


def validate(model: type[M], data: Mapping[str, Any]) -> M:
    """Validate ``data`` into ``model``; failures become a ConfigError naming field and value."""
    try:
        return model.model_validate(dict(data))
    except ValidationError as err:
        raise ConfigError(format_validation_error(err, data)) from None


def read_toml(path: Path) -> dict[str, Any]:
    """Read a TOML file; a missing, unreadable (a directory), non-UTF-8 or unparsable file is
    a ConfigError naming the file."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"config file {str(path)!r} does not exist") from None
    except OSError as err:  # a directory, no permission, ...
        raise ConfigError(
            f"config file {str(path)!r} cannot be read: {describe_os_error(err)}"
        ) from None
    text = decode_utf8(data, "config file", path, ConfigError)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"config file {str(path)!r} is not valid TOML: {err}") from None


def load(
    model: type[M],
    path: Path | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> M:
    """Load ``model`` from an optional TOML file, then apply dotted-key ``overrides``
    (CLI flags; ``None`` values are skipped), then validate."""
    data: dict[str, Any] = read_toml(path) if path is not None else {}
    for dotted, value in (overrides or {}).items():
        if value is not None:
            set_dotted(data, dotted, value)
    return validate(model, data)
