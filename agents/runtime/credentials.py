"""Making a secure deployment's credentials: its CA, its servers' certificates, every identity's password.

:func:`make_credentials` writes the folder :mod:`.identity` reads, every file with mode 0600 and every
folder 0700. It keeps what exists (a second run writes only what is missing: a new identity, a new
server) unless ``renew``; a server certificate that no longer names its hosts, or that another CA signed,
is made again. Certificates are ECDSA P-256, signed by the deployment's own CA (``cryptography``, the
``secure`` extra).
"""

from __future__ import annotations

import datetime
import ipaddress
import os
import secrets
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from roomsense.protocol.deployment import Deployment
from roomsense.protocol.security import Server, servers

from .errors import UsageError
from .identity import CredentialStore, SecureProfile, secure_profile

FILE_MODE = 0o600
FOLDER_MODE = 0o700


@dataclass
class Written:
    """What a run wrote, kept and left alone, for the operator."""

    store: CredentialStore
    made: list[str] = field(default_factory=list)
    kept: list[str] = field(default_factory=list)
    dropped: list[str] = field(default_factory=list)
    """Identities whose password files lie in the folder but that the deployment no longer has."""

    def lines(self) -> list[str]:
        out = [f"credentials in {self.store.root} (files 0600, folders 0700)"]
        if self.made:
            out.append(f"made {len(self.made)}: {', '.join(self.made)}")
        if self.kept:
            out.append(f"kept {len(self.kept)} that exist (--renew makes them again): {', '.join(self.kept)}")
        if self.dropped:
            out.append(f"no longer in the deployment, left out of users.txt: {', '.join(self.dropped)}")
        return out


def _crypto() -> Any:
    try:
        from cryptography import x509
    except ImportError:
        raise UsageError(
            "making credentials needs the `cryptography` package: pip install 'roomsense[secure]'"
        ) from None
    return x509


def _folder(path: Path) -> None:
    path.mkdir(mode=FOLDER_MODE, parents=True, exist_ok=True)
    os.chmod(path, FOLDER_MODE)


def _write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` with mode 0600 from its first byte (never readable by others, even briefly)."""
    _folder(path.parent)
    temporary = path.with_name(f".{path.name}.tmp")
    descriptor = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, FILE_MODE)
    try:
        os.fchmod(descriptor, FILE_MODE)
        os.write(descriptor, data)
    finally:
        os.close(descriptor)
    os.replace(temporary, path)


def make_credentials(deployment: Deployment, *, renew: bool = False) -> Written:
    """Make what ``deployment``'s secure profile needs and is missing (everything, with ``renew``)."""
    profile = secure_profile(deployment)
    if profile is None:
        raise UsageError(
            f'{deployment.root or "the deployment"} is not in the secure profile: put `profile = "secure"` in '
            "its security.toml (see docs/security.md)"
        )
    x509 = _crypto()
    store = profile.store
    written = Written(store)
    _folder(store.root)
    for sub in ("identities", "servers"):
        _folder(store.root / sub)
    renew_all = renew or not (store.ca_certificate.is_file() and store.ca_key.is_file())
    if renew_all:
        ca_key, ca = _make_ca(profile)
        written.made.append("the CA")
    else:
        ca_key, ca = _load_ca(store, x509)
        written.kept.append("the CA")
    for server in servers(profile.building, profile.security):
        if renew_all or not _certificate_fits(store, server, ca, x509):
            _make_server(store, server, ca_key, ca, profile.security.certificate_days)
            written.made.append(f"certificate {server.name}")
        else:
            written.kept.append(f"certificate {server.name}")
    names = [identity.name for identity in profile.identities]
    for name in names:
        path = store.password_file(name)
        if renew or not path.is_file() or not path.read_text().strip():
            _write(path, secrets.token_urlsafe(24).encode() + b"\n")
            written.made.append(f"password {name}")
        else:
            os.chmod(path, FILE_MODE)
            written.kept.append(f"password {name}")
    lines = [f"{name}:{store.password_file(name).read_text().strip()}\n" for name in names]
    _write(store.users, "".join(lines).encode())
    known = set(names)
    written.dropped = sorted(
        p.name.removesuffix(".password")
        for p in (store.root / "identities").glob("*.password")
        if p.name.removesuffix(".password") not in known
    )
    return written


# ---------------------------------------------------------------- certificates


def _name(common_name: str) -> Any:
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _make_ca(profile: SecureProfile) -> tuple[Any, Any]:
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.asymmetric import ec

    key = ec.generate_private_key(ec.SECP256R1())
    now = datetime.datetime.now(datetime.UTC)
    name = _name(f"roomsense {profile.building.site} CA")
    usage = x509.KeyUsage(
        digital_signature=False,
        content_commitment=False,
        key_encipherment=False,
        data_encipherment=False,
        key_agreement=False,
        key_cert_sign=True,
        crl_sign=True,
        encipher_only=False,
        decipher_only=False,
    )
    certificate = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=max(profile.security.certificate_days, 1) * 2))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(usage, critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .sign(key, hashes.SHA256())
    )
    _write(profile.store.ca_key, _key_bytes(key))
    _write(profile.store.ca_certificate, _certificate_bytes(certificate))
    return key, certificate


def _load_ca(store: CredentialStore, x509: Any) -> tuple[Any, Any]:
    from cryptography.hazmat.primitives import serialization

    try:
        key = serialization.load_pem_private_key(store.ca_key.read_bytes(), password=None)
        certificate = x509.load_pem_x509_certificate(store.ca_certificate.read_bytes())
    except (OSError, ValueError) as exc:
        raise UsageError(f"cannot read the CA in {store.root}: {exc}; make a new one with --renew") from None
    return key, certificate


def _certificate_fits(store: CredentialStore, server: Server, ca: Any, x509: Any) -> bool:
    """Whether the server's certificate exists, was signed by ``ca``, is still valid and names its hosts."""
    path, key = store.certificate(server.name), store.private_key(server.name)
    if not (path.is_file() and key.is_file()):
        return False
    try:
        certificate = x509.load_pem_x509_certificate(path.read_bytes())
        if certificate.issuer != ca.subject:
            return False
        certificate.verify_directly_issued_by(ca)
        if certificate.not_valid_after_utc <= datetime.datetime.now(datetime.UTC) + datetime.timedelta(days=1):
            return False
        names = certificate.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    except Exception:
        return False
    named = {str(v) for v in names.get_values_for_type(x509.IPAddress)} | set(names.get_values_for_type(x509.DNSName))
    for chmod in (path, key):
        os.chmod(chmod, FILE_MODE)
    return set(server.hosts) <= named


def _make_server(store: CredentialStore, server: Server, ca_key: Any, ca: Any, days: int) -> None:
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID

    key = ec.generate_private_key(ec.SECP256R1())
    now = datetime.datetime.now(datetime.UTC)
    alternative: list[x509.GeneralName] = []
    for host in server.hosts:
        try:
            alternative.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            alternative.append(x509.DNSName(host))
    certificate = (
        x509.CertificateBuilder()
        .subject_name(_name(server.name))
        .issuer_name(ca.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=days))
        .add_extension(x509.SubjectAlternativeName(alternative), critical=False)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(
            # a room router is also a TLS client of the building router it links to
            x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
            critical=False,
        )
        .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False)
        .sign(ca_key, hashes.SHA256())
    )
    _write(store.private_key(server.name), _key_bytes(key))
    _write(store.certificate(server.name), _certificate_bytes(certificate))


def _key_bytes(key: Any) -> bytes:
    from cryptography.hazmat.primitives import serialization

    data: bytes = key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )
    return data


def _certificate_bytes(certificate: Any) -> bytes:
    from cryptography.hazmat.primitives import serialization

    data: bytes = certificate.public_bytes(serialization.Encoding.PEM)
    return data


# ---------------------------------------------------------------- a secure building in a folder


@dataclass(frozen=True)
class SecureSetup:
    """A secure deployment written to a folder with its credentials made: what scripts and benchmarks open."""

    folder: Path
    written: Written

    def deployment(self, room: str | None = None) -> Deployment:
        """A room's view (``building`` for the building's), as its agents load it."""
        from .deployment import load_deployment

        return load_deployment(self.folder, room=room) if room else any_view(self.folder)

    def router_config(self, room: str) -> Any:
        """The ``zenoh.Config`` of ``room``'s router (``building`` for the building router)."""
        from .zenoh_config import router_config

        return router_config(self.deployment(room))

    def session_config(self, room: str, kind: str | None = None, agent_id: str = "main") -> Any:
        """The ``zenoh.Config`` of an agent of ``kind`` and ``agent_id`` in ``room`` (no ``kind``: an app's)."""
        from .zenoh_config import zenoh_config

        return zenoh_config(self.deployment(room), as_agent=None if kind is None else (kind, agent_id))


def secure_building(folder: str | Path, deployment_toml: str, *, security_toml: str = "") -> SecureSetup:
    """Write ``deployment_toml`` and a ``security.toml`` (the secure profile; ``security_toml`` to say more)
    into ``folder``, make its credentials, and return what opens its routers and sessions."""
    root = Path(folder)
    root.mkdir(parents=True, exist_ok=True)
    (root / "deployment.toml").write_text(deployment_toml)
    (root / "security.toml").write_text(security_toml or 'profile = "secure"\n')
    return SecureSetup(root, make_credentials(any_view(root)))


def any_view(path: str | Path | None) -> Deployment:
    """The deployment at ``path`` as one view: a building's own (``building``), or the single room's."""
    from roomsense.protocol.building import BUILDING_ROOM, is_building

    from .deployment import load_deployment, locate_deployment

    building = is_building(locate_deployment(path).read_bytes())
    return load_deployment(path, room=BUILDING_ROOM if building else None)
