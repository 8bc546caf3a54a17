"""The ``tls`` profile: ``tfa certs`` output, and mutual TLS with CN-keyed rules on a real router.

The integration test starts real ``tfa certs``, ``tfa router --profile tls`` and ``tfa world``
processes on a free loopback port; sessions of the test act as robots with good, foreign and
missing certificates.
"""

from __future__ import annotations

import datetime as dt
import json
from pathlib import Path

import pytest
import zenoh
from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from deploy.security.acl import acl_config
from deploy.security.certs import issue, make_ca
from deploy.zenoh.config import session_config
from protocol import Keys, SenseReply
from protocol.errors import ConfigError
from tests.procs import Proc, free_port
from tests.swarm_helpers import sense_replies

SWARM = "tls"
KEYS = Keys(SWARM)


def _cn(cert: x509.Certificate) -> str:
    return str(cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value)


def test_issue_makes_v3_leaves_signed_by_the_ca() -> None:
    now = dt.datetime(2026, 1, 1, tzinfo=dt.UTC)
    ca = make_ca(now)
    leaf = issue(ca, "robot-7", now, ("localhost", "10.0.0.5"))
    assert ca.cert.version == x509.Version.v3 and leaf.cert.version == x509.Version.v3
    assert ca.cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    assert not leaf.cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    assert _cn(leaf.cert) == "robot-7" and leaf.cert.issuer == ca.cert.subject
    leaf.cert.verify_directly_issued_by(ca.cert)  # raises if the signature is not the CA's
    with pytest.raises(InvalidSignature):  # another CA of the same name
        leaf.cert.verify_directly_issued_by(make_ca(now).cert)
    san = leaf.cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert san.get_values_for_type(x509.DNSName) == ["localhost"]
    assert [str(a) for a in san.get_values_for_type(x509.IPAddress)] == ["10.0.0.5"]
    eku = leaf.cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
    assert {ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH} <= set(eku)
    assert leaf.cert.not_valid_before_utc <= now < leaf.cert.not_valid_after_utc
    assert isinstance(leaf.key, ec.EllipticCurvePrivateKey) and b"PRIVATE KEY" in leaf.key_pem


def test_tls_rules_key_on_common_names() -> None:
    conf = acl_config(SWARM, 2, by="cert_common_names")
    assert {s["id"]: s for s in conf["subjects"]}["robot-1"] == {
        "id": "robot-1", "cert_common_names": ["robot-1"]}
    assert all("usernames" not in s for s in conf["subjects"])
    with pytest.raises(ValueError):
        acl_config(SWARM, 2, by="interfaces")


def test_tls_profile_user_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="--certs"):
        session_config("client", profile="tls")
    with pytest.raises(ConfigError, match="missing"):
        session_config("client", profile="tls", user="robot-0", certs=tmp_path)


def _client(ep: str, certs: Path | None, name: str = "robot-0") -> zenoh.Session:
    if certs is not None:
        return zenoh.open(session_config("client", connect=[ep], profile="tls", user=name,
                                         certs=certs))
    return zenoh.open(session_config("client", connect=[ep]))  # no TLS settings at all


@pytest.mark.integration
def test_mutual_tls_admits_only_the_swarms_certificates(tmp_path: Path) -> None:
    certs, foreign, elsewhere = tmp_path / "certs", tmp_path / "foreign", tmp_path / "elsewhere"
    for folder, host in ((certs, "localhost"), (foreign, "localhost"),
                         (elsewhere, "elsewhere.invalid")):
        with Proc(["certs", "--out", str(folder), "--robots", "2", "--host", host]) as p:
            assert p.wait(60) == 0, p.output
    assert (certs / "robot-1.key").stat().st_mode & 0o777 == 0o600
    loaded = x509.load_pem_x509_certificate((certs / "robot-1.pem").read_bytes())
    assert _cn(loaded) == "robot-1"
    with Proc(["certs", "--out", str(certs), "--robots", "2"]) as again:  # never overwrites
        assert again.wait(60) == 2 and "overwrite" in again.output

    port = free_port()
    ep = f"tls/localhost:{port}"
    with Proc(["router", "--profile", "tls", "--certs", str(certs), "--swarm", SWARM,
               "--n", "2", "--listen", ep]) as router:
        router.wait_for(r"^READY router profile=tls", 60)
        with Proc(["world", "flock20", "--swarm", SWARM, "--n", "2", "--mode", "client",
                   "--profile", "tls", "--connect", ep, "--certs", str(certs),
                   "--user", "world", "--status-every", "0"]) as world:
            world.wait_for(r"^READY world", 60)
            with _client(ep, certs) as robot0:
                replies = sense_replies(robot0, KEYS, 0)
                assert len(replies) == 1 and SenseReply.decode(replies[0]).id == 0
                # Its CN is robot-0: robot 1's key is denied.
                assert sense_replies(robot0, KEYS, 1) == []
            for certs_of in (foreign, None):  # a foreign CA's certificate, or none at all
                with pytest.raises(zenoh.ZError):
                    _client(ep, certs_of)
            plain = session_config("client", connect=[ep])  # trusts the CA, shows no cert
            plain.insert_json5("transport/link/tls/root_ca_certificate",
                               json.dumps(str(certs / "ca.pem")))
            with pytest.raises(zenoh.ZError):
                zenoh.open(plain)
            assert world.stop() == 0, world.output
        assert router.stop() == 0, router.output

    # The server's SAN must match the endpoint host: a router certified for another host
    # is refused by a client that reaches it as localhost.
    ep2 = f"tls/localhost:{free_port()}"
    with Proc(["router", "--profile", "tls", "--certs", str(elsewhere), "--n", "2",
               "--listen", ep2]) as router2:
        router2.wait_for(r"^READY router profile=tls", 60)
        with pytest.raises(zenoh.ZError):
            _client(ep2, elsewhere)
        # A router whose client just failed its TLS handshake may close only after zenoh's
        # handshake timeout (10 s) and its close timeout (10 s): once, in a full suite on 2
        # cores, this took more than the default 20 s. A hang still fails here.
        assert router2.stop(timeout=60.0) == 0, router2.output
