"""``roomsense credentials``: a secure deployment's CA, certificates and passwords, as a real process."""

from __future__ import annotations

import shutil
import stat
import subprocess
from pathlib import Path

import pytest
from cryptography import x509

from roomsense.agents.runtime.deployment import load_deployment
from roomsense.agents.runtime.identity import secure_profile

from ...support.processes import roomsense_command

SECURE = Path(__file__).resolve().parents[3] / "deployments" / "building-secure"


def credentials(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(roomsense_command("credentials", *args), capture_output=True, text=True, timeout=60)


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    """A copy of deployments/building-secure without its credentials."""
    copy = tmp_path / "building-secure"
    copy.mkdir()
    for name in ("deployment.toml", "security.toml"):
        shutil.copy(SECURE / name, copy / name)
    return copy


def modes(root: Path) -> dict[str, int]:
    return {str(p.relative_to(root)): stat.S_IMODE(p.stat().st_mode) for p in [root, *root.rglob("*")]}


def contents(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in root.rglob("*") if p.is_file()}


def test_makes_every_identity_with_private_modes_and_says_what_it_wrote(folder: Path) -> None:
    result = credentials(str(folder))
    assert result.returncode == 0, result.stderr
    root = folder / "var" / "credentials"
    assert f"credentials in {root}" in result.stderr
    assert "made" in result.stderr and "password object.stand" in result.stderr and "the CA" in result.stderr
    assert {mode for name, mode in modes(root).items() if (root / name).is_dir()} == {0o700}
    assert {mode for name, mode in modes(root).items() if (root / name).is_file()} == {0o600}

    profile = secure_profile(load_deployment(folder, room="building"))
    assert profile is not None
    names = {identity.name for identity in profile.identities}
    assert {"object.stand", "object.tv", "context.smart-room", "floor.playground.playground", "terminal.tablet",
            "location.tag-grid", "history.building", "building.building", "app.operator", "app.dashboard",
            "router.building", "router.smart-room"} <= names  # fmt: skip
    users = dict(line.split(":", 1) for line in (root / "users.txt").read_text().splitlines())
    assert set(users) == names
    for name in names:
        assert (root / "identities" / f"{name}.password").read_text().strip() == users[name]
    assert len(set(users.values())) == len(users)  # one password each

    ca = x509.load_pem_x509_certificate((root / "ca.pem").read_bytes())
    router = x509.load_pem_x509_certificate((root / "servers" / "router.smart-room.pem").read_bytes())
    router.verify_directly_issued_by(ca)
    hosts = router.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "127.0.0.1" in {str(ip) for ip in hosts.get_values_for_type(x509.IPAddress)}
    assert (root / "servers" / "kqml.smart-room.pem").is_file()


@pytest.mark.slow
def test_a_second_run_keeps_what_exists_and_renew_makes_it_again(folder: Path) -> None:
    assert credentials(str(folder)).returncode == 0
    root = folder / "var" / "credentials"
    first = contents(root)
    again = credentials(str(folder))
    assert again.returncode == 0, again.stderr
    assert "kept" in again.stderr and "made" not in again.stderr
    assert contents(root) == first

    (root / "identities" / "object.tv.password").unlink()
    (root / "servers" / "kqml.tag-grid.pem").unlink()
    repaired = credentials(str(folder))
    assert "made 2: certificate kqml.tag-grid, password object.tv" in repaired.stderr
    now = contents(root)
    assert (
        now["ca.pem"] == first["ca.pem"]
        and now["identities/object.stand.password"] == first["identities/object.stand.password"]
    )
    assert now["identities/object.tv.password"] != first["identities/object.tv.password"]

    renewed = credentials(str(folder), "--renew")
    assert renewed.returncode == 0 and "kept" not in renewed.stderr
    after = contents(root)
    assert after["ca.pem"] != first["ca.pem"] and after["users.txt"] != first["users.txt"]
    assert set(after) == set(first)


def test_an_open_deployment_has_no_credentials_to_make(tmp_path: Path) -> None:
    shutil.copy(SECURE.parent / "smart-room" / "deployment.toml", tmp_path / "deployment.toml")
    result = credentials(str(tmp_path))
    assert result.returncode == 2
    assert "is not in the secure profile" in result.stderr and 'profile = "secure"' in result.stderr
    assert not (tmp_path / "var").exists()
