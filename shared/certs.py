"""``teleop-certs``: a deployment's CA and one certificate per role, for TLS with mTLS.

    teleop-certs make certs --roles operator,remote,viewer,router --host 10.0.0.2

writes into ``certs/``:

- ``ca.pem`` (every machine needs it) and ``ca.key`` (keep it off the machines: it mints
  identities);
- per role ``<name>.pem`` + ``<name>.key`` (mode 0600), the certificate's common name being
  ``<name>`` (the role, or ``ROLE:NAME`` for a second station of a role, e.g.
  ``operator:op-b``), valid for client and server authentication, with every ``--host`` (plus
  ``localhost``, ``127.0.0.1``, ``::1``) as subject alternative names: a listener's certificate
  must name the address the others connect to;
- per role ``<name>.toml``: the :class:`~shared.config.SecurityConfig` to pass as
  ``--security certs/<name>.toml`` (paths relative to that file).

Run it again on the same folder to add certificates: an existing ``ca.pem``/``ca.key`` is
reused, existing role files are kept unless ``--force``. Keys are ECDSA P-256, signatures
SHA-256 (accepted by zenoh's rustls). Pure library functions (:func:`make_ca`,
:func:`make_certificate`) take the time as an argument.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from shared.cli import run_cli
from shared.config import ROLES, Role
from shared.errors import ConfigError

DEFAULT_HOSTS = ("localhost", "127.0.0.1", "::1")
CA_NAME = "teleop CA"


@dataclass(frozen=True, slots=True)
class Issued:
    """A certificate and its private key (PEM bytes)."""

    cert_pem: bytes
    key_pem: bytes


def _key() -> ec.EllipticCurvePrivateKey:
    return ec.generate_private_key(ec.SECP256R1())


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )


def _usage(*, ca: bool) -> x509.KeyUsage:
    return x509.KeyUsage(
        digital_signature=True,
        content_commitment=False,
        key_encipherment=False,
        data_encipherment=False,
        key_agreement=False,
        key_cert_sign=ca,
        crl_sign=ca,
        encipher_only=False,
        decipher_only=False,
    )


def make_ca(now: dt.datetime, days: int, common_name: str = CA_NAME) -> Issued:
    """A self-signed CA valid from 5 minutes before ``now`` for ``days`` days."""
    key = _key()
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])
    cert = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(_usage(ca=True), critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .sign(key, hashes.SHA256())
    )
    return Issued(cert.public_bytes(serialization.Encoding.PEM), _key_pem(key))


def _san(hosts: tuple[str, ...]) -> x509.SubjectAlternativeName:
    names: list[x509.GeneralName] = []
    for host in dict.fromkeys(hosts):
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host.strip("[]"))))
        except ValueError:
            names.append(x509.DNSName(host))
    return x509.SubjectAlternativeName(names)


def make_certificate(
    ca: Issued, common_name: str, hosts: tuple[str, ...], now: dt.datetime, days: int
) -> Issued:
    """A leaf certificate signed by ``ca`` for TLS client and server use, named
    ``common_name`` (the access-control identity) with ``hosts`` as alternative names."""
    if not common_name:
        raise ConfigError("common name = '': a certificate needs a name")
    ca_cert = x509.load_pem_x509_certificate(ca.cert_pem)
    ca_key = serialization.load_pem_private_key(ca.key_pem, password=None)
    if not isinstance(ca_key, ec.EllipticCurvePrivateKey):
        raise ConfigError(f"the CA key is a {type(ca_key).__name__}, expected an EC key")
    key = _key()
    cert = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)]))
        .issuer_name(ca_cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(_usage(ca=False), critical=True)
        .add_extension(
            x509.ExtendedKeyUsage(
                [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
            ),
            critical=False,
        )
        .add_extension(_san(hosts), critical=False)
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()),
            critical=False,
        )
        .sign(ca_key, hashes.SHA256())
    )
    return Issued(cert.public_bytes(serialization.Encoding.PEM), _key_pem(key))


def parse_roles(text: str) -> list[tuple[Role, str]]:
    """``"operator,remote,operator:op-b"`` → ``[(role, common name), ...]``."""
    out: list[tuple[Role, str]] = []
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        role, _, name = part.partition(":")
        if role not in ROLES:
            raise ConfigError(f"roles: {role!r} is not one of {', '.join(ROLES)}")
        name = name or role
        if not all(c.isalnum() or c in "-_." for c in name):
            raise ConfigError(f"roles: name {name!r} may only hold letters, digits, '-', '_', '.'")
        out.append((role, name))  # type: ignore[arg-type]
    if not out:
        raise ConfigError(f"roles = {text!r}: give at least one of {', '.join(ROLES)}")
    return out


def _write(path: Path, data: bytes, *, private: bool) -> None:
    if private:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
    else:
        path.write_bytes(data)


def security_toml(role: Role, name: str, identities: dict[str, list[str]]) -> str:
    """The ``--security`` file of one certificate (paths relative to the file)."""
    lines = [
        "# teleop security config (see docs/security.md); paths are relative to this file",
        f'role = "{role}"',
        'ca_certificate = "ca.pem"',
        f'certificate = "{name}.pem"',
        f'private_key = "{name}.key"',
    ]
    custom = {r: n for r, n in identities.items() if n != [r]}
    if custom:
        lines.append("")
        lines.append("[identities]")
        for r, names in custom.items():
            lines.append(f"{r} = {json.dumps(names)}")
    return "\n".join(lines) + "\n"


def make_deployment(
    out_dir: Path,
    roles: list[tuple[Role, str]],
    hosts: tuple[str, ...] = (),
    days: int = 365,
    now: dt.datetime | None = None,
    force: bool = False,
) -> list[Path]:
    """Write (or reuse) the CA in ``out_dir`` and a certificate, key and security file per
    ``(role, name)``; return the files written."""
    if days < 1:
        raise ConfigError(f"days = {days}: must be at least 1")
    when = now or dt.datetime.now(dt.UTC)
    all_hosts = (*DEFAULT_HOSTS, *hosts)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError(f"cannot create {str(out_dir)!r}: {err}") from None
    written: list[Path] = []
    ca_pem, ca_key = out_dir / "ca.pem", out_dir / "ca.key"
    if ca_pem.exists() and ca_key.exists():
        ca = Issued(ca_pem.read_bytes(), ca_key.read_bytes())
    else:
        ca = make_ca(when, days=max(days, 365) * 2)
        _write(ca_pem, ca.cert_pem, private=False)
        _write(ca_key, ca.key_pem, private=True)
        written += [ca_pem, ca_key]
    identities: dict[str, list[str]] = {r: [] for r in ROLES}
    for role, name in roles:
        identities[role].append(name)
    identities = {r: (n or [r]) for r, n in identities.items()}
    for role, name in roles:
        cert_path, key_path, toml_path = (
            out_dir / f"{name}.{ext}" for ext in ("pem", "key", "toml")
        )
        if cert_path.exists() and not force:
            raise ConfigError(f"{str(cert_path)!r} exists: use --force to replace it")
        issued = make_certificate(ca, name, all_hosts, when, days)
        _write(cert_path, issued.cert_pem, private=False)
        _write(key_path, issued.key_pem, private=True)
        toml_path.write_text(security_toml(role, name, identities))
        written += [cert_path, key_path, toml_path]
    return written


app = typer.Typer(
    name="teleop-certs",
    help="Make a CA and per-role certificates for TLS with mutual authentication.",
    no_args_is_help=True,
    add_completion=False,
)


@app.callback()
def _root() -> None:
    """Certificates for authenticated, authorised sessions (docs/security.md)."""


@app.command()
def make(
    out_dir: Annotated[Path, typer.Argument(help="folder for ca.pem, ca.key and the roles")],
    roles: Annotated[
        str,
        typer.Option(
            "--roles",
            help="comma-separated ROLE or ROLE:NAME, ROLE one of operator, remote, viewer, router",
        ),
    ] = "operator,remote,viewer,router",
    host: Annotated[
        list[str] | None,
        typer.Option(
            "--host",
            help="address or DNS name others connect to (repeatable; localhost is always in)",
        ),
    ] = None,
    days: Annotated[int, typer.Option("--days", help="validity of the role certificates")] = 365,
    force: Annotated[bool, typer.Option("--force", help="replace existing role files")] = False,
) -> None:
    """Write the CA (reused if present) and one certificate + key + security file per role."""
    for path in make_deployment(out_dir, parse_roles(roles), tuple(host or ()), days, force=force):
        typer.echo(str(path))


def main() -> None:
    run_cli(app)
