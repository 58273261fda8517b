"""Deployments: a TOML description of a real installation, decoded into typed config.

A deployment is a folder holding ``deployment.toml`` (or that file itself). It
names the site and room (the key prefix), the Zenoh endpoints, the history
backend, the KQML server, the carpets and their tag layouts, the tag map for
read-only UIDs, the mobile objects with their readers, the zones, the floors
and the tag grids. Decoding uses ``msgspec.toml`` with unknown fields
forbidden; every error names the file and the path of the bad field, e.g.
``deployments/x/deployment.toml: $.objects[1].readers[2].offset: …``.

This module only decodes text: reading the file and the tag-map CSV is the
agents' side (:mod:`roomsense.agents.runtime.deployment`). Every relative path
inside a deployment (TLS files, tag maps, secrets, databases, the student
registry) is relative to the deployment's folder: :meth:`Deployment.resolve`
and :meth:`Deployment.resolve_url` apply that one rule.
"""

from __future__ import annotations

import csv
import difflib
import io
import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal, NoReturn

import msgspec

from .configbase import ConfigStruct, Point
from .errors import ConfigError, KeyExprError
from .floor.config import FloorConfig, validate_floor
from .keys import Keys, check_chunk
from .location.config import TagGridConfig, TerminalConfig
from .messages import CarpetCell

# ---------------------------------------------------------------- transport


class TlsConfig(ConfigStruct, frozen=True):
    root_ca_certificate: str = ""
    listen_certificate: str = ""
    listen_private_key: str = ""
    connect_certificate: str = ""
    connect_private_key: str = ""
    enable_mtls: bool = False


class AuthConfig(ConfigStruct, frozen=True):
    user: str = ""
    password: str = ""
    dictionary_file: str = ""


class ZenohConfig(ConfigStruct, frozen=True):
    """How agents reach each other. Agents are clients of a router by default."""

    mode: Literal["client", "peer", "router"] = "client"
    connect: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    listen: tuple[str, ...] = ()
    router_listen: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    router_connect: tuple[str, ...] = ()
    """Other routers the room's router connects to (a building's rooms link to its building router)."""
    multicast_scouting: bool = False
    config_file: str = ""
    tls: TlsConfig | None = None
    auth: AuthConfig | None = None


class HistoryConfig(ConfigStruct, frozen=True):
    db: str = "sqlite:///var/history.sqlite3"
    batch_rows: int = 2000
    batch_ms: float = 50.0
    spool_rows: int = 200_000
    """Rows the store holds in memory while its database cannot be written (a full disk); beyond, it drops."""
    health_check_s: float = 2.0
    """How often the store checks that its database file is still the one it opened and writable."""


class WebConfig(ConfigStruct, frozen=True):
    """Where ``roomsense web`` serves the room's page (``roomsense up`` starts it there too)."""

    enabled: bool = True
    host: str = "127.0.0.1"
    port: int = 8080


class ValidationConfig(ConfigStruct, frozen=True):
    """What a sample must be to count: the limits every receiver (context, history, KQML bridge) applies.

    Sizes are bytes, skews seconds, the margin centimetres around the deployment's carpets, floors,
    tag grids and zones.
    """

    max_payload_bytes: int = 64 * 1024
    """A sample whose payload is larger is refused at decode."""
    max_message_bytes: int = 16 * 1024 * 1024
    """Zenoh's own limit on a message an agent's session takes (replies included): larger ones it drops."""
    future_skew_s: float = 10.0
    """How far ahead of the receiver's clock (and of the sample's HLC time) a sample's time may be."""
    past_skew_s: float = 600.0
    """How far behind the receiver's clock a live sample's time may be (replayed history is older)."""
    bounds_margin_cm: float = 100.0
    ad_hoc_objects: bool = False
    """Accept poses and events for object ids the deployment does not list (objects and terminals)."""


class KqmlConfig(ConfigStruct, frozen=True):
    enabled: bool = True
    host: str = "127.0.0.1"
    port: int = 6200
    secret: str = ""
    secret_file: str = ""
    idle_timeout_s: float = 600.0


class ContextConfig(ConfigStruct, frozen=True):
    proximity_cm: float = 150.0
    proximity_hysteresis_cm: float = 10.0
    facing_deg: float = 30.0
    facing_range_cm: float = 800.0
    facing_hysteresis_deg: float = 5.0
    zone_sigma_k: float = 2.0
    """Zone membership tests the circle of radius ``zone_sigma_k * sigma_xy`` around the pose."""


class ObjectAgentConfig(ConfigStruct, frozen=True):
    """Defaults for every object agent; an object may override ``estimator``."""

    scan_hz: float = 10.0
    estimator: Literal["rigid", "paper"] = "rigid"
    moved_cm: float = 2.0
    moved_deg: float = 3.0
    placed_after_s: float = 1.0
    lifted_after_scans: int = 3
    ring_size: int = 1024
    reopen_min_s: float = 0.1
    reopen_max_s: float = 5.0


# ---------------------------------------------------------------- carpets


class PadLayout(ConfigStruct, frozen=True):
    """Which cells of a pad carry a tag. Rows/columns are skipped, never renumbered."""

    pattern: Literal["full", "checkerboard"] = "full"
    parity: int = 0
    skip_rows: tuple[int, ...] = ()
    skip_columns: tuple[int, ...] = ()

    def has_tag(self, x: int, y: int) -> bool:
        if x in self.skip_columns or y in self.skip_rows:
            return False
        return self.pattern == "full" or (x + y) % 2 == self.parity


class PadOverride(ConfigStruct, frozen=True):
    m: int
    n: int
    layout: PadLayout


class Carpet(ConfigStruct, frozen=True):
    """A carpet of ``pads_m`` x ``pads_n`` pads, each a grid of ``columns`` x ``rows`` tag cells.

    ``origin`` is where the carpet's (0, 0) lies in the room, ``axis`` the room
    direction of its m/x axis (the paper's unit vector of its N axis).
    """

    id: str
    pad_width: float
    pad_height: float
    tag_width: float
    tag_height: float
    pads_m: int
    pads_n: int
    columns: int
    rows: int
    layout: PadLayout = PadLayout()
    pad_layouts: tuple[PadOverride, ...] = ()
    origin: Point = (0.0, 0.0)
    axis: Point = (1.0, 0.0)
    room: str = ""
    """The room the carpet lies in, in a building (a room's view of a building holds every carpet)."""

    @property
    def width(self) -> float:
        return self.pads_m * self.pad_width

    @property
    def height(self) -> float:
        return self.pads_n * self.pad_height

    def layout_of(self, m: int, n: int) -> PadLayout:
        for override in self.pad_layouts:
            if override.m == m and override.n == n:
                return override.layout
        return self.layout


class TagEntry(ConfigStruct, frozen=True):
    """A read-only tag's UID and the carpet cell it lies on."""

    uid: str
    cell: tuple[int, int, int, int]
    carpet: str = ""


# ---------------------------------------------------------------- objects and zones


class ReaderConfig(ConfigStruct, frozen=True):
    id: str
    offset: Point
    spec: str = "sim://"


class MotionConfig(ConfigStruct, frozen=True):
    """A simulated object's scripted path (for ``roomsense up`` and tests).

    ``route`` names a built-in path (``test1``, ``test2``: the carpet paper's
    experiments) or ``waypoints`` (x, y, heading) visited in a loop.
    """

    route: Literal["waypoints", "test1", "test2", "static"] = "waypoints"
    waypoints: tuple[tuple[float, float, float], ...] = ()
    carpets: tuple[str, ...] = ()
    """The carpet of each waypoint, by id (empty, or fewer than the waypoints: the object's carpet): a route
    across carpets, and in a building across rooms. A move between two carpets is a carry: no reader reads."""
    speed_cm_s: float = 20.0
    turn_deg_s: float = 45.0
    dwell_s: float = 2.0
    radius_cm: float = 7.0
    miss: float = 0.05
    neighbour: float = 0.05
    wrong: float = 0.0
    seed: int = 0


class ObjectConfig(ConfigStruct, frozen=True):
    """A mobile object. Reader offsets are in the object frame (cm, x forward, y left of centre).

    ``front`` says which object axis the heading points along.
    ``a`` and ``b`` are the paper's A and B dimensions (A along the front axis).
    """

    id: str
    a: float
    b: float
    readers: tuple[ReaderConfig, ...]
    kind: str = ""
    front: Literal["+x", "-x", "+y", "-y"] = "+x"
    carpet: str = ""
    estimator: Literal["rigid", "paper", ""] = ""
    motion: MotionConfig | None = None
    kqml_reporter: str = ""
    """The KQML agent (its registered name) that tells this object's poses, when it has no object agent."""
    ring_size: int = 0
    """Messages its agent keeps for gap repair; 0 takes ``[agent] ring_size``."""


class Zone(ConfigStruct, frozen=True):
    id: str
    polygon: tuple[Point, ...]
    kind: str = ""


# ---------------------------------------------------------------- the deployment


class Deployment(ConfigStruct, frozen=True):
    site: str
    room: str
    description: str = ""
    zenoh: ZenohConfig = ZenohConfig()
    history: HistoryConfig = HistoryConfig()
    kqml: KqmlConfig = KqmlConfig()
    context: ContextConfig = ContextConfig()
    agent: ObjectAgentConfig = ObjectAgentConfig()
    validation: ValidationConfig = ValidationConfig()
    web: WebConfig = WebConfig()
    carpets: tuple[Carpet, ...] = ()
    tags: tuple[TagEntry, ...] = ()
    tag_map_file: str = ""
    objects: tuple[ObjectConfig, ...] = ()
    zones: tuple[Zone, ...] = ()
    floors: tuple[FloorConfig, ...] = ()
    tag_grids: tuple[TagGridConfig, ...] = ()
    terminals: tuple[TerminalConfig, ...] = ()
    visitors: tuple[str, ...] = ()
    """Ids of objects listed in a building's other rooms, which may walk in (set by ``Building.room``)."""
    root: str = ""
    """The folder the deployment was loaded from (set by the loader, never in the file)."""

    @property
    def keys(self) -> Keys:
        return Keys.of(self.site, self.room)

    def carpet(self, carpet_id: str = "") -> Carpet:
        """The carpet with this id (the first one when ``carpet_id`` is empty)."""
        if not self.carpets:
            raise ConfigError("the deployment has no carpets", source=self.root)
        if not carpet_id:
            return self.carpets[0]
        for carpet in self.carpets:
            if carpet.id == carpet_id:
                return carpet
        raise ConfigError(f"no carpet {carpet_id!r} (known: {', '.join(c.id for c in self.carpets)})")

    def object(self, object_id: str) -> ObjectConfig:
        for obj in self.objects:
            if obj.id == object_id:
                return obj
        known = ", ".join(o.id for o in self.objects) or "none"
        raise ConfigError(f"no object {object_id!r} in the deployment (known: {known})", source=self.root)

    def zone(self, zone_id: str) -> Zone:
        for zone in self.zones:
            if zone.id == zone_id:
                return zone
        raise ConfigError(f"no zone {zone_id!r} in the deployment", source=self.root)

    def resolve(self, relative: str) -> Path:
        """A path named in the deployment, relative to its folder (absolute paths stay as they are)."""
        path = Path(relative)
        return path if path.is_absolute() or not self.root else Path(self.root) / path

    def resolve_url(self, url: str) -> str:
        """A database URL named in the deployment, its relative file path resolved against the deployment's folder.

        ``sqlite:///var/x.sqlite3`` (relative) becomes ``sqlite:///<folder>/var/x.sqlite3``; a plain relative
        path is resolved the same way; ``sqlite:////abs``, ``postgresql://…`` and other URLs stay as they are.
        """
        if url.startswith("sqlite:///"):
            rest = url[len("sqlite:///") :]
            if not rest or rest.startswith("/") or rest == ":memory:":
                return url
            return f"sqlite:///{self.resolve(rest).as_posix()}"
        if "://" in url or not url:
            return url
        return self.resolve(url).as_posix()


DEPLOYMENT_FILE = "deployment.toml"


def parse_tag_map(text: str, *, source: str = "<tag map>") -> dict[str, CarpetCell]:
    """UID → carpet cell from a tag-map CSV (``uid,carpet,m,n,x,y``; ``#`` comments and a header line skipped)."""
    mapping: dict[str, CarpetCell] = {}
    for line_no, row in enumerate(csv.reader(io.StringIO(text)), 1):
        if not row or row[0].startswith("#") or row[0] == "uid":
            continue
        try:
            uid, carpet, m, n, x, y = row
            mapping[uid.strip().upper()] = CarpetCell(int(m), int(n), int(x), int(y), carpet=carpet.strip())
        except ValueError as exc:
            raise ConfigError(f"line {line_no}: expected uid,carpet,m,n,x,y ({exc})", source=source) from None
    return mapping


def inline_tag_map(deployment: Deployment) -> dict[str, CarpetCell]:
    """UID → carpet cell from the deployment's own ``[[tags]]`` entries."""
    return {entry.uid.upper(): CarpetCell(*entry.cell, carpet=entry.carpet) for entry in deployment.tags}


def parse_deployment(raw: bytes | str, *, source: str = "<string>", root: str = "") -> Deployment:
    """Decode and validate deployment TOML; errors carry ``source`` and the field path."""
    try:
        deployment = msgspec.toml.decode(raw, type=Deployment)
    except msgspec.ValidationError as exc:
        message, at, path = str(exc).partition(" - at `")
        path = path.rstrip("`") if at else "$"
        raise ConfigError(with_hint(message, path), source=source, path=path) from None
    except msgspec.DecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}", source=source) from None
    deployment = msgspec.structs.replace(deployment, root=root)
    _validate(deployment, source)
    return deployment


_UNKNOWN_FIELD = re.compile(r"unknown field `([^`]*)`")
_PATH_STEP = re.compile(r"\.([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]")


def with_hint(message: str, path: str, root: type[msgspec.Struct] | None = None) -> str:
    """``message``, and for an unknown field the known ones at that place (and the closest, if one is close).

    ``root`` is the struct the file decodes into (a :class:`Deployment` by default).
    """
    unknown = _UNKNOWN_FIELD.search(message)
    if unknown is None:
        return message
    fields = _fields_at(path, Deployment if root is None else root)
    known = [name for name in fields if not (path == "$" and name == "root")]  # root: set by the loader
    if not known:
        return message
    close = difflib.get_close_matches(unknown.group(1), known, n=1)
    guess = f"; did you mean `{close[0]}`?" if close else ""
    return f"{message} (known here: {', '.join(known)}){guess}"


def _fields_at(path: str, root: type[msgspec.Struct]) -> list[str]:
    """The field names of the struct at ``path`` (``$``, ``$.kqml``, ``$.objects[1].readers[0]``…) below ``root``."""
    kind: Any = root
    for name, _index in _PATH_STEP.findall(path):
        kind = _struct_of(kind)
        if kind is None:
            return []
        if name:
            match = [f for f in msgspec.structs.fields(kind) if f.encode_name == name]
            if not match:
                return []
            kind = match[0].type
    kind = _struct_of(kind)
    return [] if kind is None else [f.encode_name for f in msgspec.structs.fields(kind)]


def _struct_of(kind: Any) -> Any:
    """The Struct class behind an annotation (``X``, ``X | None``, ``tuple[X, ...]``), or ``None``."""
    if isinstance(kind, type) and issubclass(kind, msgspec.Struct):
        return kind
    for arg in getattr(kind, "__args__", ()):
        found = _struct_of(arg)
        if found is not None:
            return found
    return None


Fail = Callable[[str, str], NoReturn]
"""Raises the :class:`ConfigError` of a field: ``fail(path, message)``."""


def _validate(d: Deployment, source: str) -> None:
    def fail(path: str, message: str) -> NoReturn:
        raise ConfigError(message, source=source, path=path)

    for value, what in ((d.site, "site"), (d.room, "room")):
        try:
            check_chunk(value, what)
        except KeyExprError as exc:
            fail(f"$.{what}", str(exc))
    validate_settings(d, fail)
    validate_contents(d, fail)


def validate_settings(d: Deployment, fail: Fail) -> None:
    """The deployment-wide settings (``[validation]``, ``[history]``); paths from the file's top (``$``)."""
    v = d.validation
    if v.max_payload_bytes < 1024:
        fail("$.validation.max_payload_bytes", f"must be >= 1024, got {v.max_payload_bytes}")
    if v.max_message_bytes < v.max_payload_bytes:
        fail("$.validation.max_message_bytes", f"must be >= max_payload_bytes ({v.max_payload_bytes})")
    for name in ("future_skew_s", "past_skew_s"):
        if not getattr(v, name) > 0:
            fail(f"$.validation.{name}", f"must be > 0, got {getattr(v, name)}")
    if not v.bounds_margin_cm >= 0:
        fail("$.validation.bounds_margin_cm", f"must be >= 0, got {v.bounds_margin_cm}")
    if d.history.spool_rows < 0:
        fail("$.history.spool_rows", f"must be >= 0, got {d.history.spool_rows}")
    if not d.history.health_check_s > 0:
        fail("$.history.health_check_s", f"must be > 0, got {d.history.health_check_s}")


def validate_contents(d: Deployment, fail: Fail, *, at: str = "$", carpet_ids: set[str] | None = None) -> None:
    """What a room holds (carpets, tags, objects, zones, floors), its paths below ``at``.

    ``carpet_ids`` are the carpets objects and tags may name (default: the deployment's own).
    """
    _unique(fail, f"{at}.carpets", [c.id for c in d.carpets])
    _unique(fail, f"{at}.objects", [o.id for o in d.objects])
    _unique(fail, f"{at}.zones", [z.id for z in d.zones])
    carpet_ids = {c.id for c in d.carpets} if carpet_ids is None else carpet_ids
    room = at
    for i, c in enumerate(d.carpets):
        at = f"{room}.carpets[{i}]"
        for name in ("pad_width", "pad_height", "tag_width", "tag_height"):
            if getattr(c, name) <= 0:
                fail(f"{at}.{name}", f"must be > 0, got {getattr(c, name)}")
        for name in ("pads_m", "pads_n", "columns", "rows"):
            if getattr(c, name) < 1:
                fail(f"{at}.{name}", f"must be >= 1, got {getattr(c, name)}")
        if c.columns * c.tag_width > c.pad_width + c.tag_width / 2:
            fail(f"{at}.columns", f"{c.columns} columns of {c.tag_width} cm do not fit a {c.pad_width} cm pad")
        if c.rows * c.tag_height > c.pad_height + c.tag_height / 2:
            fail(f"{at}.rows", f"{c.rows} rows of {c.tag_height} cm do not fit a {c.pad_height} cm pad")
        if math.hypot(*c.axis) < 1e-9:
            fail(f"{at}.axis", "must be a non-zero direction")
        for j, override in enumerate(c.pad_layouts):
            if not (1 <= override.m <= c.pads_m and 1 <= override.n <= c.pads_n):
                fail(f"{at}.pad_layouts[{j}]", f"pad ({override.m}, {override.n}) is outside the carpet")
    for i, t in enumerate(d.tags):
        if t.carpet and t.carpet not in carpet_ids:
            fail(f"{room}.tags[{i}].carpet", f"no carpet {t.carpet!r}")
    for i, o in enumerate(d.objects):
        at = f"{room}.objects[{i}]"
        try:
            check_chunk(o.id, "object id")
        except KeyExprError as exc:
            fail(f"{at}.id", str(exc))
        if o.a <= 0 or o.b <= 0:
            fail(f"{at}.a", f"dimensions must be > 0, got a={o.a}, b={o.b}")
        if not o.readers:
            fail(f"{at}.readers", "an object needs at least one reader")
        _unique(fail, f"{at}.readers", [r.id for r in o.readers])
        for j, r in enumerate(o.readers):
            if abs(r.offset[0]) > o.a or abs(r.offset[1]) > o.b:
                fail(f"{at}.readers[{j}].offset", f"{r.offset} lies outside the {o.a} x {o.b} cm object")
        if o.ring_size < 0:
            fail(f"{at}.ring_size", f"must be >= 0 (0: the [agent] ring_size), got {o.ring_size}")
        if o.kqml_reporter and (any(c.isspace() for c in o.kqml_reporter) or "(" in o.kqml_reporter):
            fail(f"{at}.kqml_reporter", f"{o.kqml_reporter!r} is not a KQML agent name")
        if o.carpet and o.carpet not in carpet_ids:
            fail(f"{at}.carpet", f"no carpet {o.carpet!r} (known: {', '.join(sorted(carpet_ids))})")
    for i, z in enumerate(d.zones):
        if len(z.polygon) < 3:
            fail(f"{room}.zones[{i}].polygon", f"a zone needs at least 3 corners, got {len(z.polygon)}")
    _unique(fail, f"{room}.floors", [f.id for f in d.floors])
    for i, f in enumerate(d.floors):
        validate_floor(f, f"{room}.floors[{i}]", fail)


def _unique(fail: Fail, path: str, ids: list[str]) -> None:
    seen: set[str] = set()
    for i, value in enumerate(ids):
        if value in seen:
            fail(f"{path}[{i}].id", f"duplicate id {value!r}")
        seen.add(value)
