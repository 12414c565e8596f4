"""A development PKI: one CA and one mTLS certificate per service (``safenav certs init DIR``).

Layout written by :func:`init_certs`::

    DIR/ca.pem  DIR/ca.key                 the CA (self-signed, EC P-256)
    DIR/<identity>.pem  DIR/<identity>.key one leaf per identity of the stack
                                           (safenav.roster.IDENTITIES)

Every leaf has ``CN = <identity>`` (the router's access control matches it,
see :mod:`safenav.security.zenoh_config`), both the serverAuth and the
clientAuth extended key usage, and the subject alternative names
``<identity>``, ``localhost``, ``127.0.0.1`` plus any ``hosts`` given (the
router's name must match the host a client connects to, e.g. ``router`` in
docker-compose). Private keys are written with mode 0600.

This is a *development* CA: its key sits next to the certificates. In a
deployment the CA key stays offline and each host only receives its own key.
"""

from __future__ import annotations

import datetime
import ipaddress
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Final

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from safenav.errors import ConfigError
from safenav.roster import IDENTITIES, ONBOARD_SERVICES
from safenav.topics import DEFAULT_ROBOT, identity, validate_name


def fleet_identities(robots: Sequence[str] = (DEFAULT_ROBOT,)) -> tuple[str, ...]:
    """:data:`~safenav.roster.IDENTITIES` plus the onboard nodes of every other robot
    of the fleet (``safety_filter.r2``, …: :func:`safenav.topics.identity`)."""
    extra = [identity(s, r) for r in robots for s in ONBOARD_SERVICES]
    return tuple(dict.fromkeys([*IDENTITIES, *extra]))


CA_NAME: Final = "safenav development CA"
#: Default validity of the CA and the leaves, days.
DEFAULT_DAYS: Final = 365


@dataclass(frozen=True)
class Identity:
    """The files of one identity in a cert directory."""

    name: str
    cert: Path
    key: Path
    ca: Path


def identity_files(cert_dir: str | Path, name: str) -> Identity:
    """The paths of ``name``'s certificate, key and the CA in ``cert_dir`` (not checked)."""
    d = Path(cert_dir)
    return Identity(name=name, cert=d / f"{name}.pem", key=d / f"{name}.key", ca=d / "ca.pem")


def load_identity(cert_dir: str | Path, name: str) -> Identity:
    """:func:`identity_files`, checked to exist; ConfigError names the missing file."""
    validate_name(name, what="--identity")
    ident = identity_files(cert_dir, name)
    for p in (ident.ca, ident.cert, ident.key):
        if not p.is_file():
            raise ConfigError(
                f"file not found (run 'safenav certs init {cert_dir}')", source=p, field="tls"
            )
    return ident


def _write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
    data = key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
    path.chmod(0o600)


def _write_cert(path: Path, cert: x509.Certificate) -> None:
    path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def _san(names: Iterable[str]) -> x509.SubjectAlternativeName:
    entries: list[x509.GeneralName] = []
    seen: set[str] = set()
    for n in names:
        if n in seen:
            continue
        seen.add(n)
        try:
            entries.append(x509.IPAddress(ipaddress.ip_address(n)))
        except ValueError:
            entries.append(x509.DNSName(n))
    return x509.SubjectAlternativeName(entries)


def _make_ca(days: int) -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, CA_NAME)])
    now = datetime.datetime.now(datetime.UTC)
    cert = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                key_cert_sign=True,
                crl_sign=True,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .sign(key, hashes.SHA256())
    )
    return key, cert


def issue(
    ca_key: ec.EllipticCurvePrivateKey,
    ca_cert: x509.Certificate,
    name: str,
    *,
    hosts: Sequence[str] = (),
    days: int = DEFAULT_DAYS,
) -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
    """A leaf key and certificate for ``name`` (CN), signed by the CA."""
    key = ec.generate_private_key(ec.SECP256R1())
    now = datetime.datetime.now(datetime.UTC)
    cert = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]))
        .issuer_name(ca_cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                key_cert_sign=False,
                crl_sign=False,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(
            x509.ExtendedKeyUsage(
                [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
            ),
            critical=False,
        )
        .add_extension(
            _san([name.replace("_", "-"), "localhost", "127.0.0.1", *hosts]), critical=False
        )
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False
        )
        .sign(ca_key, hashes.SHA256())
    )
    return key, cert


def init_certs(
    cert_dir: str | Path,
    *,
    identities: Sequence[str] = IDENTITIES,
    hosts: Sequence[str] = (),
    days: int = DEFAULT_DAYS,
    overwrite: bool = False,
) -> list[Identity]:
    """Write a new CA and one certificate per identity into ``cert_dir``; return them.

    ``hosts`` are extra SAN entries of every leaf (DNS names or IP
    addresses). Refuses (ConfigError) to overwrite an existing ``ca.pem``
    unless ``overwrite``.
    """
    if days < 1:
        raise ConfigError("must be at least 1", field="--days", value=days)
    names = [validate_name(n, what="identity") for n in identities]
    d = Path(cert_dir)
    if (d / "ca.pem").exists() and not overwrite:
        raise ConfigError("already holds a CA (use --force to replace it)", source=d / "ca.pem")
    d.mkdir(parents=True, exist_ok=True)
    ca_key, ca_cert = _make_ca(days)
    _write_key(d / "ca.key", ca_key)
    _write_cert(d / "ca.pem", ca_cert)
    out = []
    for n in names:
        key, cert = issue(ca_key, ca_cert, n, hosts=hosts, days=days)
        ident = identity_files(d, n)
        _write_key(ident.key, key)
        _write_cert(ident.cert, cert)
        out.append(ident)
    return out


def common_name(cert_path: str | Path) -> str:
    """The subject CN of a PEM certificate file."""
    cert = x509.load_pem_x509_certificate(Path(cert_path).read_bytes())
    attrs = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    return str(attrs[0].value) if attrs else ""


def main(argv: Sequence[str] | None = None) -> int:
    """``safenav certs init DIR [--host NAME]... [--robot R]... [--days N] [--force]``.

    Also runs as ``python -m safenav.security.certs init DIR``.
    """
    import argparse  # noqa: PLC0415
    import sys  # noqa: PLC0415

    ap = argparse.ArgumentParser(prog="safenav certs", description="Development PKI for mTLS.")
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("init", help="create a CA and one certificate per service in DIR")
    p.add_argument("dir")
    p.add_argument(
        "--host",
        action="append",
        default=[],
        help="extra SAN of every certificate, e.g. the router's DNS name (repeatable)",
    )
    p.add_argument(
        "--robot",
        action="append",
        default=[],
        help="a robot of the fleet: its onboard nodes get certificates of their own (repeatable)",
    )
    p.add_argument("--days", type=int, default=DEFAULT_DAYS)
    p.add_argument("--force", action="store_true", help="replace an existing CA")
    args = ap.parse_args(list(argv) if argv is not None else None)
    try:
        made = init_certs(
            args.dir,
            identities=fleet_identities(args.robot or (DEFAULT_ROBOT,)),
            hosts=args.host,
            days=args.days,
            overwrite=args.force,
        )
    except ConfigError as exc:
        print(f"safenav certs: error: {exc}", file=sys.stderr)
        return 2
    print(f"CA {Path(args.dir) / 'ca.pem'}; identities: {', '.join(i.name for i in made)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
