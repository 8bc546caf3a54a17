"""X.509 v3 certificates for the ``tls`` profile: one CA, the router, and one per process.

Rules:
1. Pure: keys and certificates in, PEM bytes out; the caller passes the clock (``now``). The
   one function that writes files is ``write_certs`` (a folder of them, for ``tfa certs`` and
   ``deploy.security.credentials``): private keys with mode 0600, no file ever overwritten.
2. The common name (CN) is the process's identity, the same name the ACL keys on
   (``deploy.security.acl.Users``: ``world``, ``recorder``, ``robot-<id>``; the router is
   ``router``).
3. Every leaf may act as TLS server and client (mutual TLS); the router's leaf carries the
   subject alternative names of the hosts it is reached at (DNS names or IP addresses).
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from deploy.security.acl import Users
from protocol.errors import ConfigError


@dataclass(frozen=True)
class Issued:
    """A certificate and its private key, in PEM (the key PKCS#8, unencrypted)."""

    cert_pem: bytes
    key_pem: bytes
    cert: x509.Certificate
    key: ec.EllipticCurvePrivateKey


def _name(cn: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn),
                      x509.NameAttribute(NameOID.ORGANIZATION_NAME, "tfa-swarm")])


def _pem(cert: x509.Certificate, key: ec.EllipticCurvePrivateKey) -> Issued:
    key_pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                serialization.NoEncryption())
    return Issued(cert.public_bytes(serialization.Encoding.PEM), key_pem, cert, key)


def make_ca(now: dt.datetime, days: int = 365, cn: str = "tfa-swarm CA") -> Issued:
    """A self-signed CA (EC P-256), valid from ``now - 1 h`` for ``days`` days."""
    key = ec.generate_private_key(ec.SECP256R1())
    cert = (x509.CertificateBuilder().subject_name(_name(cn)).issuer_name(_name(cn))
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(hours=1))
            .not_valid_after(now + dt.timedelta(days=days))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True,
                                         crl_sign=True, content_commitment=False,
                                         key_encipherment=False, data_encipherment=False,
                                         key_agreement=False, encipher_only=False,
                                         decipher_only=False), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()),
                           critical=False)
            .sign(key, hashes.SHA256()))
    return _pem(cert, key)


def _san(host: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(host))
    except ValueError:
        return x509.DNSName(host)


def issue(ca: Issued, cn: str, now: dt.datetime, hosts: tuple[str, ...] = (),
          days: int = 365) -> Issued:
    """A leaf certificate with common name ``cn``, signed by ``ca``.

    Args:
        ca: The issuing CA.
        cn: The common name: the identity the ACL keys on.
        now: The clock.
        hosts: Subject alternative names (DNS names or IP addresses) for a server.
        days: Validity in days.
    """
    key = ec.generate_private_key(ec.SECP256R1())
    builder = (x509.CertificateBuilder().subject_name(_name(cn)).issuer_name(ca.cert.subject)
               .public_key(key.public_key()).serial_number(x509.random_serial_number())
               .not_valid_before(now - dt.timedelta(hours=1))
               .not_valid_after(now + dt.timedelta(days=days))
               .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
               .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=False,
                                            crl_sign=False, content_commitment=False,
                                            key_encipherment=False, data_encipherment=False,
                                            key_agreement=True, encipher_only=False,
                                            decipher_only=False), critical=True)
               .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                     ExtendedKeyUsageOID.CLIENT_AUTH]),
                              critical=False)
               .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(
                   ca.key.public_key()), critical=False))
    if hosts:
        builder = builder.add_extension(
            x509.SubjectAlternativeName([_san(h) for h in hosts]), critical=False)
    return _pem(builder.sign(ca.key, hashes.SHA256()), key)


def write_certs(out: Path, robots: int, hosts: tuple[str, ...], days: int = 365) -> None:
    """Writes the ``tls`` folder: ``ca.pem``/``ca.key`` and a ``.pem``/``.key`` pair for
    ``router``, ``world``, ``recorder`` and ``robot-<i>``, i in 0..robots-1.

    Args:
        out: The folder (created if missing).
        robots: The number of robot certificates.
        hosts: Names or IPs the router is reached at (its leaf's SAN).
        days: Validity.

    Raises:
        ConfigError: A file to write already exists (nothing is written then).
    """
    users = Users()
    names = ["router", users.world, users.recorder, *(users.robot(i) for i in range(robots))]
    clash = [p.name for n in ["ca", *names] for p in (out / f"{n}.pem", out / f"{n}.key")
             if p.exists()]
    if clash:
        raise ConfigError(f"--out {out}: would overwrite {', '.join(clash[:3])}")
    out.mkdir(parents=True, exist_ok=True)
    now = dt.datetime.now(dt.UTC)
    ca = make_ca(now, days)

    def write(name: str, cert: bytes, key: bytes) -> None:
        (out / f"{name}.pem").write_bytes(cert)
        fd = os.open(out / f"{name}.key", os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(key)

    write("ca", ca.cert_pem, ca.key_pem)
    for name in names:
        leaf = issue(ca, name, now, hosts if name == "router" else (), days)
        write(name, leaf.cert_pem, leaf.key_pem)
