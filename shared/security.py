"""Authenticated, authorised sessions: a :class:`~shared.config.SecurityConfig` as zenoh settings.

Three layers, all Zenoh 1.x's own (keys checked against eclipse-zenoh 1.10.2's defaults):

- **TLS with mutual authentication** (``transport/link/tls/*``): every link is ``tls/…`` (or
  ``quic/…``, which uses the same settings), the only protocols zenoh will then open; both ends
  present a certificate signed by the deployment's CA (``enable_mtls``), so a peer without one,
  or with one from another CA, never completes the handshake.
- **User/password** (``transport/auth/usrpwd``), optional: a second factor on top of the
  certificate.
- **Access control** (``access_control``, default deny): each neighbour is matched by its
  certificate's common name to a role (:class:`~shared.config.Identities`) and may only do what
  :func:`access_control` allows that role:

  ==========  ============================================================================
  role        may send (ingress at this session)
  ==========  ============================================================================
  operator    ``put`` on operator keys (:data:`OPERATOR_PUTS`); ``query`` the snapshot
  remote      ``put`` on remote keys (:data:`REMOTE_PUTS`); declare the snapshot queryable
              and ``reply`` to it
  viewer      nothing but ``declare_subscriber``
  router      everything under ``teleop/`` (it has already applied these rules itself)
  ==========  ============================================================================

  Every role may subscribe and receive puts (egress); queries go only to the remote, replies
  only to the operator. Everything else (``delete``, liveliness, other key spaces) is denied.

Zenoh matches the subject on the neighbour's face: behind a router a daemon only sees the
router, so the router is where the rules bite (its own session runs them); in a direct
peer-to-peer link each daemon enforces them on the other.

:func:`exposure` is the start-up check: which endpoints of the final zenoh config leave this
machine. :func:`check_security` (called when a session opens) fails with a
:class:`~shared.errors.ConfigError` naming the file when a certificate, key or password file
is missing or the certificate's common name is not one of the role's identities.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from shared.config import ROLES, SECURE_PROTOCOLS, SecurityConfig, is_loopback_endpoint
from shared.errors import ConfigError
from shared.keys import ROOT, Keys

_K = Keys("_")


def _suffix(key: str) -> str:
    return key[len(_K.prefix) + 1 :]


#: key suffixes (under ``teleop/<session>/``) only the operator may put on
OPERATOR_PUTS: tuple[str, ...] = tuple(
    _suffix(k)
    for k in (
        _K.operator_kinematics,
        _K.operator_control,
        _K.operator_status,
        _K.device_state,
        _K.device_force,
    )
)
#: key suffixes only the remote may put on
REMOTE_PUTS: tuple[str, ...] = tuple(
    _suffix(k)
    for k in (_K.remote_kinematics, _K.remote_control, _K.remote_status, _K.model_updates)
)
#: the remote's queryable: the operator queries it, the remote replies
SNAPSHOT: str = _suffix(_K.model_snapshot)

#: every message kind zenoh 1.10's ACL knows; the router role gets all of them
ALL_MESSAGES: tuple[str, ...] = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
)


def _rule(
    rule_id: str, flows: Sequence[str], messages: Sequence[str], key_exprs: Sequence[str]
) -> dict[str, Any]:
    return {
        "id": rule_id,
        "permission": "allow",
        "flows": list(flows),
        "messages": list(messages),
        "key_exprs": list(key_exprs),
    }


def access_control(sec: SecurityConfig) -> dict[str, Any]:
    """The zenoh ``access_control`` table of the role policy (default deny)."""
    prefix = f"{ROOT}/{sec.session or '*'}"
    everything = f"{prefix}/**"
    snapshot = f"{prefix}/{SNAPSHOT}"
    ids = sec.identities
    rules = [
        _rule("operator-put", ["ingress"], ["put"], [f"{prefix}/{k}" for k in OPERATOR_PUTS]),
        _rule("operator-query", ["ingress"], ["query"], [snapshot]),
        _rule("remote-put", ["ingress"], ["put"], [f"{prefix}/{k}" for k in REMOTE_PUTS]),
        _rule("remote-queryable", ["ingress"], ["declare_queryable", "reply"], [snapshot]),
        _rule("subscribe", ["ingress"], ["declare_subscriber"], [everything]),
        _rule(
            "deliver",
            ["egress"],
            ["put", "declare_subscriber", "declare_queryable"],
            [everything],
        ),
        _rule("deliver-query", ["egress"], ["query"], [snapshot]),
        _rule("deliver-reply", ["egress"], ["reply"], [snapshot]),
        _rule("router", ["ingress", "egress"], ALL_MESSAGES, [everything]),
    ]
    subjects = [{"id": role, "cert_common_names": list(getattr(ids, role))} for role in ROLES]
    policies = [
        {"rules": ["operator-put", "operator-query", "deliver-reply"], "subjects": ["operator"]},
        {"rules": ["remote-put", "remote-queryable", "deliver-query"], "subjects": ["remote"]},
        {"rules": ["subscribe", "deliver"], "subjects": ["operator", "remote", "viewer"]},
        {"rules": ["router"], "subjects": ["router"]},
    ]
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def security_entries(sec: SecurityConfig, password: str | None = None) -> list[tuple[str, str]]:
    """The ``(path, json5 value)`` zenoh settings of ``sec``, in the order they are applied.

    ``password`` is the content of ``sec.password_file`` (read by the caller, so this stays
    pure); without it the user/password entries are left out.
    """
    tls = "transport/link/tls"
    entries: list[tuple[str, str]] = [
        ("transport/link/protocols", json.dumps(list(SECURE_PROTOCOLS))),
        (f"{tls}/root_ca_certificate", json.dumps(str(sec.ca_certificate))),
        (f"{tls}/listen_certificate", json.dumps(str(sec.certificate))),
        (f"{tls}/listen_private_key", json.dumps(str(sec.private_key))),
        (f"{tls}/connect_certificate", json.dumps(str(sec.certificate))),
        (f"{tls}/connect_private_key", json.dumps(str(sec.private_key))),
        (f"{tls}/enable_mtls", "true"),
        (f"{tls}/verify_name_on_connect", json.dumps(sec.verify_name_on_connect)),
    ]
    if sec.username is not None and password is not None:
        entries.append(("transport/auth/usrpwd/user", json.dumps(sec.username)))
        entries.append(("transport/auth/usrpwd/password", json.dumps(password)))
    if sec.users_file is not None:
        entries.append(("transport/auth/usrpwd/dictionary_file", json.dumps(str(sec.users_file))))
    if sec.access_control:
        entries.append(("access_control", json.dumps(access_control(sec))))
    return entries


def _endpoint_list(value: Any, mode: str) -> list[str]:
    """zenoh's ``listen/endpoints`` or ``connect/endpoints``: a list, or a dict per mode."""
    if isinstance(value, dict):
        value = value.get(mode, [])
    return [str(v) for v in value or []]


def exposure(mode: str, listen: Any, connect: Any, multicast_scouting: bool | None) -> list[str]:
    """What of a final zenoh config reaches beyond this machine (empty: loopback only).

    ``listen``/``connect`` are zenoh's ``*/endpoints`` values (list, dict per mode, or None for
    zenoh's default); ``multicast_scouting`` is ``scouting/multicast/enabled`` (None: zenoh's
    default, on). A peer or router without listen endpoints listens on every interface.
    """
    out: list[str] = []
    listen_eps = _endpoint_list(listen, mode)
    if listen is None and mode != "client":
        listen_eps = ["tcp/[::]:0" if mode == "peer" else "tcp/[::]:7447"]
    out += [f"listen {e}" for e in listen_eps if not is_loopback_endpoint(e)]
    out += [f"connect {e}" for e in _endpoint_list(connect, mode) if not is_loopback_endpoint(e)]
    if multicast_scouting is None or multicast_scouting:
        out.append("multicast scouting")
    return out


def check_security(sec: SecurityConfig) -> str | None:
    """Check the files ``sec`` names before zenoh reads them; return the password (if any).

    A missing or unreadable file, a certificate that does not parse, or one whose common
    name is not an identity of ``sec.role`` is a :class:`ConfigError` naming the file.
    """
    for name in ("ca_certificate", "certificate", "private_key", "users_file"):
        path: Path | None = getattr(sec, name)
        if path is not None and not path.is_file():
            raise ConfigError(f"security.{name} = {str(path)!r}: no such file")
    names = certificate_common_names(sec.certificate)
    allowed = getattr(sec.identities, sec.role)
    if not set(names) & set(allowed):
        raise ConfigError(
            f"security.certificate = {str(sec.certificate)!r}: its common name {names} is not "
            f"a {sec.role} identity (identities.{sec.role} = {list(allowed)})"
        )
    if sec.password_file is None:
        return None
    try:
        return sec.password_file.read_text(encoding="utf-8").strip()
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(
            f"security.password_file = {str(sec.password_file)!r} cannot be read: {err}"
        ) from None


def certificate_common_names(path: Path) -> list[str]:
    """The subject common names of the first certificate in a PEM file."""
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    try:
        cert = x509.load_pem_x509_certificate(path.read_bytes())
    except (OSError, ValueError) as err:
        raise ConfigError(f"certificate {str(path)!r} cannot be read as PEM: {err}") from None
    return [str(a.value) for a in cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)]
