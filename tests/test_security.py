"""Security config (unit): the zenoh settings it implies, the start-up exposure check, the
security file, and teleop-certs. Real TLS sessions are in test_security_zenoh.py."""

from __future__ import annotations

import datetime as dt
import json
import logging
from pathlib import Path

import pytest
import zenoh
from cryptography import x509
from typer.testing import CliRunner

from shared.certs import app as certs_app
from shared.certs import make_deployment, parse_roles
from shared.cli import zenoh_overrides
from shared.config import (
    Identities,
    SecurityConfig,
    ZenohConfig,
    is_loopback_endpoint,
    load,
)
from shared.errors import ConfigError
from shared.keys import Keys
from shared.security import (
    OPERATOR_PUTS,
    REMOTE_PUTS,
    SNAPSHOT,
    access_control,
    certificate_common_names,
    check_security,
    exposure,
    security_entries,
)
from shared.zenoh_transport import build_zenoh_config, zenoh_config_entries

NOW = dt.datetime(2026, 1, 1, tzinfo=dt.UTC)


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("certs")
    make_deployment(out, parse_roles("operator,remote,viewer,router"), days=2)
    return out


def sec(certs: Path, role: str = "operator", **extra: object) -> SecurityConfig:
    return SecurityConfig.model_validate(
        {
            "role": role,
            "ca_certificate": certs / "ca.pem",
            "certificate": certs / f"{role}.pem",
            "private_key": certs / f"{role}.key",
            **extra,
        }
    )


# -- the access-control table ------------------------------------------------------------------


def test_every_key_of_a_session_belongs_to_exactly_one_role() -> None:
    keys = Keys("s")
    names = [n for n, v in vars(Keys).items() if isinstance(v, property) and n != "prefix"]
    suffixes = {getattr(keys, n)[len(keys.prefix) + 1 :] for n in names} - {"**"}
    owned = [*OPERATOR_PUTS, *REMOTE_PUTS, SNAPSHOT]
    assert sorted(owned) == sorted(suffixes)  # a new key must be given to a role
    assert not set(OPERATOR_PUTS) & set(REMOTE_PUTS)


def test_default_deny_and_the_role_policy(certs: Path) -> None:
    acl = access_control(sec(certs, session="lab"))
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    assert all(r["permission"] == "allow" for r in rules.values())
    by_subject: dict[str, set[str]] = {}
    for policy in acl["policies"]:
        for subject in policy["subjects"]:
            by_subject.setdefault(subject, set()).update(policy["rules"])
    subjects = {s["id"]: s["cert_common_names"] for s in acl["subjects"]}
    assert subjects == {
        "operator": ["operator"],
        "remote": ["remote"],
        "viewer": ["viewer"],
        "router": ["router"],
    }

    def may(role: str, message: str, key: str, flow: str = "ingress") -> bool:
        return any(
            message in rules[r]["messages"]
            and flow in rules[r]["flows"]
            and any(zenoh.KeyExpr(k).includes(zenoh.KeyExpr(key)) for k in rules[r]["key_exprs"])
            for r in by_subject[role]
        )

    keys = Keys("lab")
    assert may("operator", "put", keys.operator_kinematics)
    assert not may("operator", "put", keys.remote_kinematics)
    assert not may("operator", "put", keys.model_updates)
    assert may("remote", "put", keys.remote_kinematics)
    assert may("remote", "put", keys.model_updates)
    assert not may("remote", "put", keys.operator_kinematics)
    assert may("operator", "query", keys.model_snapshot)
    assert may("remote", "declare_queryable", keys.model_snapshot)
    assert may("remote", "reply", keys.model_snapshot)
    for message in ("put", "delete", "query", "declare_queryable", "reply", "liveliness_token"):
        for key in (keys.operator_kinematics, keys.operator_control, keys.model_snapshot):
            assert not may("viewer", message, key), (message, key)
    assert may("viewer", "declare_subscriber", keys.everything)
    assert may("viewer", "put", keys.operator_kinematics, flow="egress")  # it may receive
    assert not may("operator", "put", "teleop/other/kin/operator")  # session-scoped
    assert not may("operator", "delete", keys.operator_kinematics)


def test_any_session_when_unscoped(certs: Path) -> None:
    rules = {r["id"]: r for r in access_control(sec(certs))["rules"]}
    assert "teleop/*/kin/operator" in rules["operator-put"]["key_exprs"]


def test_entries_are_accepted_by_the_installed_zenoh(certs: Path, tmp_path: Path) -> None:
    """zenoh rejects unknown keys and ACL fields: this checks every key against 1.x."""
    password = tmp_path / "pw"
    password.write_text("s3cret\n")
    users = tmp_path / "users.txt"
    users.write_text("operator:s3cret\n")
    s = sec(certs, username="operator", password_file=password, users_file=users)
    cfg = ZenohConfig(mode="client", connect=("tls/127.0.0.1:9000",), security=s)
    zcfg = build_zenoh_config(cfg)

    def get(path: str) -> object:
        return json.loads(zcfg.get_json(path))

    assert get("transport/link/tls/enable_mtls") is True
    assert get("transport/link/protocols") == ["tls", "quic"]
    assert get("transport/auth/usrpwd/user") == "operator"
    assert get("transport/auth/usrpwd/password") == "s3cret"
    assert get("access_control/default_permission") == "deny"
    entries = dict(zenoh_config_entries(cfg))  # no password given: none written
    assert "transport/auth/usrpwd/password" not in entries
    assert json.loads(entries["transport/link/tls/root_ca_certificate"]) == str(certs / "ca.pem")


def test_access_control_can_be_left_to_the_router(certs: Path) -> None:
    paths = [p for p, _ in security_entries(sec(certs, access_control=False))]
    assert "access_control" not in paths and "transport/link/tls/enable_mtls" in paths


# -- the models --------------------------------------------------------------------------------


def test_security_needs_tls_endpoints(certs: Path) -> None:
    with pytest.raises(ValueError, match=r"tls/ or quic/, got 'tcp/127.0.0.1:9000'"):
        ZenohConfig(connect=("tcp/127.0.0.1:9000",), security=sec(certs))
    with pytest.raises(ValueError, match="insecure = True contradicts"):
        ZenohConfig(security=sec(certs), insecure=True)


def test_identities_are_disjoint_and_non_empty() -> None:
    with pytest.raises(ValueError, match="'x' is both a operator and a viewer identity"):
        Identities(operator=("x",), viewer=("x",))
    with pytest.raises(ValueError, match=r"identities.remote = \(\)"):
        Identities(remote=())


def test_username_and_password_file_go_together(certs: Path) -> None:
    with pytest.raises(ValueError, match="username and password_file go together"):
        sec(certs, username="op")


def test_security_file_through_the_cli_overrides(certs: Path) -> None:
    overrides = zenoh_overrides(
        connect=["tls/127.0.0.1:9000"], security=certs / "viewer.toml", zenoh_prefix=""
    )
    cfg = load(ZenohConfig, None, overrides)
    assert cfg.security is not None and cfg.security.role == "viewer"
    assert cfg.security.certificate == certs / "viewer.pem"  # relative to the file
    with pytest.raises(ConfigError, match=r"security = '/nope.toml'.*does not exist"):
        load(ZenohConfig, None, {"security": "/nope.toml"})
    assert zenoh_overrides(insecure=True, zenoh_prefix="z") == {"z.insecure": True}


def test_check_security_names_the_bad_file(certs: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"security.private_key = '/missing.key': no such"):
        check_security(sec(certs).model_copy(update={"private_key": Path("/missing.key")}))
    wrong = sec(certs, role="operator").model_copy(update={"certificate": certs / "viewer.pem"})
    with pytest.raises(ConfigError, match=r"common name \['viewer'\] is not a operator identity"):
        check_security(wrong)
    garbage = tmp_path / "garbage.pem"
    garbage.write_bytes(b"\xff\xfe not a certificate")
    with pytest.raises(ConfigError, match="cannot be read as PEM"):
        certificate_common_names(garbage)


# -- exposure: on by default beyond loopback ---------------------------------------------------


@pytest.mark.parametrize(
    ("endpoint", "loopback"),
    [
        ("tcp/127.0.0.1:7447", True),
        ("udp/127.3.0.1:7447", True),
        ("tls/[::1]:7447", True),
        ("tcp/localhost:7447", True),
        ("unixsock-stream//tmp/z.sock", True),
        ("tcp/0.0.0.0:7447", False),
        ("tcp/[::]:7447", False),
        ("tcp/10.0.0.2:7447", False),
        ("tls/router.lab:7447#iface=eth0", False),
    ],
)
def test_loopback_endpoints(endpoint: str, loopback: bool) -> None:
    assert is_loopback_endpoint(endpoint) is loopback


def test_exposure_reads_zenoh_defaults() -> None:
    assert exposure("peer", ["tcp/127.0.0.1:1"], [], False) == []
    assert exposure("peer", None, [], False) == ["listen tcp/[::]:0"]  # zenoh's default
    assert exposure("client", None, [], None) == ["multicast scouting"]
    assert exposure("router", {"router": ["tcp/10.0.0.1:7447"]}, [], False) == [
        "listen tcp/10.0.0.1:7447"
    ]


def test_non_loopback_without_security_fails_at_start() -> None:
    cfg = ZenohConfig(mode="client", connect=("tcp/10.0.0.2:7447",))
    with pytest.raises(ConfigError, match=r"connect tcp/10.0.0.2:7447 is not loopback.*--security"):
        build_zenoh_config(cfg)
    with pytest.raises(ConfigError, match="listen tcp"):
        build_zenoh_config(ZenohConfig(mode="peer"))  # zenoh would listen on every interface


def test_insecure_logs_a_loud_warning(caplog: pytest.LogCaptureFixture) -> None:
    cfg = ZenohConfig(mode="client", connect=("tcp/10.0.0.2:7447",), insecure=True)
    with caplog.at_level(logging.WARNING, logger="shared.zenoh_transport"):
        build_zenoh_config(cfg)
    assert "INSECURE: connect tcp/10.0.0.2:7447 without TLS" in caplog.text


def test_loopback_stays_as_it_was(caplog: pytest.LogCaptureFixture) -> None:
    cfg = ZenohConfig(listen=("tcp/127.0.0.1:9000", "udp/127.0.0.1:9001"))
    with caplog.at_level(logging.WARNING):
        build_zenoh_config(cfg)
    assert caplog.text == ""


def test_a_zenoh_json5_file_cannot_sneak_an_endpoint_out(tmp_path: Path) -> None:
    f = tmp_path / "z.json5"
    f.write_text('{ listen: { endpoints: ["tcp/0.0.0.0:0"] } }')
    with pytest.raises(ConfigError, match=r"listen tcp/0.0.0.0:0"):
        build_zenoh_config(ZenohConfig(config_file=f, multicast_scouting=False))


# -- teleop-certs ------------------------------------------------------------------------------


def test_make_deployment_writes_ca_and_roles(tmp_path: Path) -> None:
    written = make_deployment(
        tmp_path, parse_roles("operator,operator:op-b,remote"), ("10.0.0.2", "router.lab"), 30, NOW
    )
    names = sorted(p.name for p in written)
    assert "ca.pem" in names and "ca.key" in names and "op-b.toml" in names
    assert (tmp_path / "remote.key").stat().st_mode & 0o077 == 0
    assert (tmp_path / "ca.key").stat().st_mode & 0o077 == 0
    cert = x509.load_pem_x509_certificate((tmp_path / "remote.pem").read_bytes())
    san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "router.lab" in san.get_values_for_type(x509.DNSName)
    assert {str(ip) for ip in san.get_values_for_type(x509.IPAddress)} >= {"10.0.0.2", "127.0.0.1"}
    assert cert.not_valid_after_utc == NOW + dt.timedelta(days=30)
    ca = x509.load_pem_x509_certificate((tmp_path / "ca.pem").read_bytes())
    cert.verify_directly_issued_by(ca)
    # the second operator's file lists both operator identities and loads as-is
    cfg = load(ZenohConfig, None, {"security": str(tmp_path / "op-b.toml")})
    assert cfg.security is not None and cfg.security.identities.operator == ("operator", "op-b")
    check_security(cfg.security)
    # a second run reuses the CA, and refuses to overwrite without force
    make_deployment(tmp_path, parse_roles("viewer"), now=NOW)
    viewer = x509.load_pem_x509_certificate((tmp_path / "viewer.pem").read_bytes())
    viewer.verify_directly_issued_by(ca)
    with pytest.raises(ConfigError, match="exists: use --force"):
        make_deployment(tmp_path, parse_roles("viewer"), now=NOW)


def test_parse_roles_rejects_unknown() -> None:
    assert parse_roles("operator, viewer:v2") == [("operator", "operator"), ("viewer", "v2")]
    with pytest.raises(ConfigError, match="'pilot' is not one of"):
        parse_roles("pilot")
    with pytest.raises(ConfigError, match="at least one"):
        parse_roles(" , ")


def test_certs_cli(tmp_path: Path) -> None:
    res = CliRunner().invoke(certs_app, ["make", str(tmp_path / "c"), "--roles", "viewer"])
    assert res.exit_code == 0, res.output
    assert str(tmp_path / "c" / "viewer.toml") in res.output
    res = CliRunner().invoke(certs_app, ["make", str(tmp_path / "c"), "--roles", "pilot"])
    assert res.exit_code != 0 and isinstance(res.exception, ConfigError)
