"""Certificates for ``swarm up --tls``: a certificate authority made for the run,
the router's certificate (valid for 127.0.0.1, localhost and this host's name), and, for
mutual TLS, one client certificate the run's processes present. ECDSA P-256, valid for a
week, keys 0600 in RUN_DIR/tls. The CA's private key never reaches the disk: it signs the
two certificates in memory and is dropped, so nothing on the machine can issue another
certificate the run trusts. The ``cryptography`` package does the work (x509 and key
handling we would not write ourselves)."""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
import socket
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

__all__ = ["make_certs"]

VALID = dt.timedelta(days=7)


def _key(path: Path | None) -> ec.EllipticCurvePrivateKey:
    """A fresh key, written 0600 to ``path`` (None: kept in memory only)."""
    key = ec.generate_private_key(ec.SECP256R1())
    if path is None:
        return key
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(key.private_bytes(serialization.Encoding.PEM,
                                  serialization.PrivateFormat.PKCS8,
                                  serialization.NoEncryption()))
    return key


def _name(cn: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _cert(subject: str, key, issuer: x509.Name, signer, ca: bool, sans=None, usage=None):
    now = dt.datetime.now(dt.UTC)
    b = (x509.CertificateBuilder().subject_name(_name(subject)).issuer_name(issuer)
         .public_key(key.public_key()).serial_number(x509.random_serial_number())
         .not_valid_before(now - dt.timedelta(minutes=5)).not_valid_after(now + VALID)
         .add_extension(x509.BasicConstraints(ca=ca, path_length=None), critical=True))
    if sans:
        b = b.add_extension(x509.SubjectAlternativeName(sans), critical=False)
    if usage:
        b = b.add_extension(x509.ExtendedKeyUsage(usage), critical=False)
    return b.sign(signer, hashes.SHA256())


def _write(path: Path, cert: x509.Certificate) -> Path:
    path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return path


def make_certs(folder: Path, hosts: list[str] | None = None) -> dict[str, Path]:
    """ca.pem, router.pem/router.key, client.pem/client.key in ``folder`` (no ca.key);
    returns them."""
    folder.mkdir(parents=True, exist_ok=True)
    os.chmod(folder, 0o700)
    ca_key = _key(None)
    ca = _cert("bifurcating-swarm run CA", ca_key, _name("bifurcating-swarm run CA"), ca_key,
               ca=True)
    names = hosts or ["127.0.0.1", "localhost", socket.gethostname()]
    sans = []
    for h in names:
        try:
            sans.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            sans.append(x509.DNSName(h))
    r_key = _key(folder / "router.key")
    router = _cert("swarm router", r_key, ca.subject, ca_key, ca=False, sans=sans,
                   usage=[ExtendedKeyUsageOID.SERVER_AUTH])
    c_key = _key(folder / "client.key")
    client = _cert("swarm client", c_key, ca.subject, ca_key, ca=False,
                   sans=[x509.DNSName("swarm-client")],
                   usage=[ExtendedKeyUsageOID.CLIENT_AUTH])
    return {"ca": _write(folder / "ca.pem", ca), "router": _write(folder / "router.pem", router),
            "router_key": folder / "router.key", "client": _write(folder / "client.pem", client),
            "client_key": folder / "client.key"}
