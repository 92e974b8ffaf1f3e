"""Certificates for mutual TLS between the arena's nodes.

One certificate authority signs one certificate per node; the certificate's
common name is the node's identity in zenoh access control (``[zenoh.access]``
lists the names allowed each role). Keys are EC P-256, written with mode 0600
through the atomic writer.
"""
from __future__ import annotations

import datetime as _dt
import ipaddress
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from arena.atomic import atomic_write
from arena.errors import ConfigError


def _name(cn: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "kbarena"),
                      x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _key_pem(key) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def make_certificates(out: str | Path, names, *, hosts=("localhost", "127.0.0.1"), days: int = 825,
                      force: bool = False) -> dict[str, Path]:
    """Write ``ca.pem`` + ``ca.key`` and ``NAME.pem`` + ``NAME.key`` for each node name.

    Parameters
    ----------
    out : path
        The folder to write into (created).
    names : iterable of str
        Node identities (certificate common names), e.g. light, controller, operator.
    hosts : iterable of str
        DNS names and IP addresses the listening nodes are reached at (subject alternative names).
    days : int
        Validity in days.
    force : bool
        Replace an existing CA (every node certificate must then be made again).

    Returns
    -------
    dict
        File role -> path written.
    """
    out = Path(out)
    names = [n for n in names]
    for n in names:
        if not n or not all(c.isalnum() or c in "-_." for c in n):
            raise ConfigError(None, "names", f"node name {n!r} may only hold letters, digits, '-', '_' and '.'")
    now = _dt.datetime.now(_dt.timezone.utc)
    ca_pem, ca_key_path = out / "ca.pem", out / "ca.key"
    written = {}
    if ca_pem.exists() and ca_key_path.exists() and not force:
        ca_cert = x509.load_pem_x509_certificate(ca_pem.read_bytes())
        ca_key = serialization.load_pem_private_key(ca_key_path.read_bytes(), None)
    else:
        ca_key = ec.generate_private_key(ec.SECP256R1())
        ca_cert = (x509.CertificateBuilder().subject_name(_name("kbarena arena CA")).issuer_name(_name("kbarena arena CA"))
                   .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
                   .not_valid_before(now - _dt.timedelta(minutes=5)).not_valid_after(now + _dt.timedelta(days=days))
                   .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
                   .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                                content_commitment=False, key_encipherment=False,
                                                data_encipherment=False, key_agreement=False, encipher_only=False,
                                                decipher_only=False), critical=True)
                   .sign(ca_key, hashes.SHA256()))
        written["ca"] = atomic_write(ca_pem, ca_cert.public_bytes(serialization.Encoding.PEM))
        written["ca_key"] = atomic_write(ca_key_path, _key_pem(ca_key), mode=0o600)
    sans = []
    for h in hosts:
        try:
            sans.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            sans.append(x509.DNSName(h))
    for n in names:
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (x509.CertificateBuilder().subject_name(_name(n)).issuer_name(ca_cert.subject)
                .public_key(key.public_key()).serial_number(x509.random_serial_number())
                .not_valid_before(now - _dt.timedelta(minutes=5)).not_valid_after(now + _dt.timedelta(days=days))
                .add_extension(x509.SubjectAlternativeName(sans), critical=False)
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                      ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
                .sign(ca_key, hashes.SHA256()))
        written[n] = atomic_write(out / f"{n}.pem", cert.public_bytes(serialization.Encoding.PEM))
        written[f"{n}_key"] = atomic_write(out / f"{n}.key", _key_pem(key), mode=0o600)
    return written
