"""Configuration: one frozen pydantic model per concept, loaded from TOML with CLI overrides.

Every model derives from :class:`Frozen` (``frozen=True``, ``extra="forbid"``); units are in the
field names. :func:`load` turns any validation failure into a :class:`~shared.errors.ConfigError`
whose message names the field (dotted path) and quotes the bad value, e.g.::

    ConfigError: zenoh.mode = 'pear': Input should be 'peer', 'client' or 'router'
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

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
