"""The Ray address probe over TLS (``RAY_USE_TLS=1``): a real gRPC server with a
certificate made here answers; a server without TLS, or another CA, is one line."""

from __future__ import annotations

import datetime
import ipaddress
from collections.abc import Iterator
from concurrent import futures
from pathlib import Path

import grpc
import pytest
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

from studies.errors import StudyError
from studies.stores import check_ray_address


def _certificate(folder: Path, name: str) -> tuple[Path, Path]:
    """A self-signed certificate for 127.0.0.1 and its key, as PEM files."""
    key = ec.generate_private_key(ec.SECP256R1())
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])
    now = datetime.datetime.now(datetime.UTC)
    cert = (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=1))
        .not_valid_after(now + datetime.timedelta(hours=1))
        .add_extension(
            x509.SubjectAlternativeName(
                [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]
            ),
            critical=False,
        )
        .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
        .sign(key, hashes.SHA256())
    )
    cert_file, key_file = folder / f"{name}.crt", folder / f"{name}.key"
    cert_file.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    key_file.write_bytes(
        key.private_bytes(
            serialization.Encoding.PEM,
            serialization.PrivateFormat.PKCS8,
            serialization.NoEncryption(),
        )
    )
    return cert_file, key_file


@pytest.fixture
def servers(tmp_path: Path) -> Iterator[tuple[int, int, Path, Path]]:
    """A gRPC server with TLS and one without, on loopback: their ports and the TLS
    server's certificate and key."""
    cert, key = _certificate(tmp_path, "head")
    secure = grpc.server(futures.ThreadPoolExecutor(max_workers=1))
    credentials = grpc.ssl_server_credentials([(key.read_bytes(), cert.read_bytes())])
    tls_port = secure.add_secure_port("127.0.0.1:0", credentials)
    plain = grpc.server(futures.ThreadPoolExecutor(max_workers=1))
    plain_port = plain.add_insecure_port("127.0.0.1:0")
    secure.start()
    plain.start()
    try:
        yield tls_port, plain_port, cert, key
    finally:
        secure.stop(None)
        plain.stop(None)


def test_a_ray_head_speaking_tls_is_accepted_and_others_are_one_line(
    servers: tuple[int, int, Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    tls_port, plain_port, cert, key = servers
    # Without RAY_USE_TLS the TLS head answers, but not as a plain gRPC server does.
    monkeypatch.delenv("RAY_USE_TLS", raising=False)
    with pytest.raises(StudyError, match="answers, but not as Ray does"):
        check_ray_address(f"127.0.0.1:{tls_port}")
    monkeypatch.setenv("RAY_USE_TLS", "1")
    monkeypatch.setenv("RAY_TLS_CA_CERT", str(cert))
    monkeypatch.setenv("RAY_TLS_SERVER_CERT", str(cert))
    monkeypatch.setenv("RAY_TLS_SERVER_KEY", str(key))
    check_ray_address(f"127.0.0.1:{tls_port}")  # the handshake completes: no error
    with pytest.raises(StudyError, match="does not complete a TLS handshake"):
        check_ray_address(f"127.0.0.1:{plain_port}")
    other, _ = _certificate(tmp_path, "other-ca")  # a CA that did not sign the head's
    monkeypatch.setenv("RAY_TLS_CA_CERT", str(other))
    with pytest.raises(StudyError, match="does not complete a TLS handshake"):
        check_ray_address(f"127.0.0.1:{tls_port}")
    monkeypatch.setenv("RAY_TLS_CA_CERT", str(tmp_path / "missing.crt"))
    with pytest.raises(StudyError, match=r"RAY_TLS_CA_CERT .*missing.crt.*No such file"):
        check_ray_address(f"127.0.0.1:{tls_port}")
