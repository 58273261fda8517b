"""The secure profile's identities, access-control rules and configs, from deployments/building-secure."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from roomsense.agents.runtime import UsageError, router_config, zenoh_config
from roomsense.agents.runtime.credentials import make_credentials
from roomsense.agents.runtime.deployment import load_building, load_deployment
from roomsense.agents.runtime.errors import SessionError
from roomsense.agents.runtime.identity import IDENTITY_ENVIRONMENT, own_identity, read_security, secure_profile
from roomsense.protocol.building import parse_building
from roomsense.protocol.errors import ConfigError
from roomsense.protocol.security import access_control, identities, identity_name, parse_security

DEPLOYMENTS = Path(__file__).resolve().parents[3] / "deployments"


@pytest.fixture(scope="module")
def secure(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A copy of deployments/building-secure with its credentials made."""
    folder = tmp_path_factory.mktemp("secure") / "building-secure"
    folder.mkdir()
    for name in ("deployment.toml", "security.toml"):
        shutil.copy(DEPLOYMENTS / "building-secure" / name, folder / name)
    make_credentials(load_deployment(folder, room="building"))
    return folder


def test_every_agent_has_an_identity_of_its_own() -> None:
    building = load_building(DEPLOYMENTS / "building-secure")
    security = read_security(DEPLOYMENTS / "building-secure")
    assert security.secure and security.apps == ("operator", "dashboard")
    found = {i.name: i for i in identities(building, security)}
    assert identity_name("object", "tv", "smart-room") == "object.tv"  # objects move: named by id alone
    assert identity_name("context", "main", "smart-room") == "context.smart-room"
    assert identity_name("floor", "playground", "playground") == "floor.playground.playground"
    for room in building.rooms:
        assert f"router.{room.id}" in found and f"context.{room.id}" in found
        for obj in room.objects:
            assert found[f"object.{obj.id}"].room == room.id
    assert found["app.operator"].grants == () and found["app.dashboard"].kind == "app"
    grants = [(g.messages, g.key_exprs) for g in found["object.tv"].grants]
    assert grants == [
        (("put", "delete", "declare_queryable", "reply"), ("lab/*/objects/tv/**",)),
        (("liveliness_token",), ("lab/*/agents/object/tv",)),
    ]
    assert [g.key_exprs for g in found["context.smart-room"].grants] == [
        ("lab/smart-room/context/**",),
        ("lab/smart-room/agents/context/*",),
    ]


def test_the_access_control_denies_unless_granted() -> None:
    building = load_building(DEPLOYMENTS / "building-secure")
    acl = access_control(building, read_security(DEPLOYMENTS / "building-secure"))
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    rules = {rule["id"]: rule for rule in acl["rules"]}
    assert rules["read"]["flows"] == ["ingress"] and "put" not in rules["read"]["messages"]
    assert rules["receive"]["flows"] == ["egress"]
    policies = {p["id"]: p for p in acl["policies"]}
    assert "app.operator" in policies["everyone"]["subjects"]
    assert "app.operator" not in policies  # apps: no grant of their own, so nothing to publish
    assert policies["object.stand"]["rules"] == ["object.stand#0", "object.stand#1"]
    assert {"router.building", "router certificates"} <= set(policies["routers"]["subjects"])
    subject_ids = [s["id"] for s in acl["subjects"]]
    assert len(subject_ids) == len(set(subject_ids))


def test_routers_and_sessions_take_their_own_credentials(secure: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    room = load_deployment(secure, room="smart-room")
    router = router_config(room)
    assert json.loads(router.get_json("listen/endpoints")) == ["tls/127.0.0.1:7461"]
    assert json.loads(router.get_json("transport/auth/usrpwd/user")) == "router.smart-room"
    assert json.loads(router.get_json("transport/auth/usrpwd/dictionary_file")).endswith("var/credentials/users.txt")
    assert json.loads(router.get_json("access_control/default_permission")) == "deny"
    tv = zenoh_config(room, as_agent=("object", "tv"))
    assert json.loads(tv.get_json("transport/auth/usrpwd/user")) == "object.tv"
    password = (secure / "var/credentials/identities/object.tv.password").read_text().strip()
    assert json.loads(tv.get_json("transport/auth/usrpwd/password")) == password
    assert json.loads(tv.get_json("transport/link/tls/root_ca_certificate")).endswith("var/credentials/ca.pem")
    app = zenoh_config(room)
    assert json.loads(app.get_json("transport/auth/usrpwd/user")) == "app.operator"
    monkeypatch.setenv(IDENTITY_ENVIRONMENT, "app.dashboard")
    assert own_identity(room, None) == "app.dashboard"
    assert json.loads(zenoh_config(room).get_json("transport/auth/usrpwd/user")) == "app.dashboard"


def test_plain_endpoints_and_missing_credentials_are_refused_with_the_remedy(secure: Path, tmp_path: Path) -> None:
    room = load_deployment(secure, room="smart-room")
    with pytest.raises(SessionError, match=r"tcp/127\.0\.0\.1:7461 is not TLS.*use tls/HOST:PORT"):
        zenoh_config(room, connect=["tcp/127.0.0.1:7461"])
    with pytest.raises(SessionError, match=r"router router\.smart-room listen endpoint tcp/"):
        router_config(room, listen=["tcp/127.0.0.1:7461"])
    bare = tmp_path / "bare"
    bare.mkdir()
    for name in ("deployment.toml", "security.toml"):
        shutil.copy(secure / name, bare / name)
    with pytest.raises(UsageError, match=r"needs .*ca\.pem, which is missing: make it with `roomsense credentials"):
        zenoh_config(load_deployment(bare, room="smart-room"), as_agent=("object", "tv"))
    with pytest.raises(ConfigError, match=r"no identity 'counter\.smart-room'"):
        zenoh_config(load_deployment(secure, room="smart-room"), as_agent=("counter", "main"))


def test_an_open_deployment_stays_open() -> None:
    room = load_deployment(DEPLOYMENTS / "smart-room")
    assert secure_profile(room) is None
    conf = zenoh_config(room, as_agent=("object", "tv"))
    assert json.loads(conf.get_json("transport/auth/usrpwd/user")) is None
    assert json.loads(router_config(room).get_json("access_control/enabled")) is False
    assert json.loads(conf.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7447"]


def test_security_toml_errors_name_the_field() -> None:
    with pytest.raises(
        ConfigError,
        match=r"security\.toml: \$\.profile: Invalid enum value 'locked' \(a profile is \"open\" or \"secure\"\)",
    ):
        parse_security('profile = "locked"\n', source="security.toml")
    with pytest.raises(ConfigError, match=r"\$\.apps\[0\].*not a valid key chunk"):
        parse_security('profile = "secure"\napps = ["my app"]\n', source="security.toml")
    with pytest.raises(ConfigError, match=r"unknown field `user` \(known here: profile, credentials, apps"):
        parse_security('user = "x"\n', source="security.toml")


def test_a_kqml_reporter_is_an_identity_named_as_it_registers() -> None:
    building = parse_building(
        """
site = "lab"
[[rooms]]
id = "hall"
router_listen = ["tls/127.0.2.1:7461"]
[[rooms.objects]]
id = "lamp"
a = 10.0
b = 10.0
readers = [{ id = "R1", offset = [0.0, 0.0] }]
kqml_reporter = "lamp-reporter"
""",
        source="deployment.toml",
    )
    found = {i.name: i for i in identities(building, parse_security('profile = "secure"\n'))}
    assert found["lamp-reporter"].kind == "reporter" and not found["lamp-reporter"].zenoh
    assert "object.lamp" in found  # an agent of its own may still run for it
    context = [g.key_exprs for g in found["context.hall"].grants]
    assert ("lab/*/objects/lamp/**",) in context and ("lab/*/agents/object/lamp",) in context
    acl = access_control(building, parse_security('profile = "secure"\n'))
    assert "lamp-reporter" not in {s["id"] for s in acl["subjects"]}  # no Zenoh session is its
