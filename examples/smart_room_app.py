"""The carpet paper's smart-room scenario as a plain Zenoh application.

Choose the display to show a presentation on: one that faces the audience and
does not stand in the sun-lit part of the room. The app knows nothing of
roomsense's code: it reads JSON samples and queries over Zenoh exactly as
docs/protocol.md and docs/queries.md describe, so it could be written in any
language with a Zenoh binding.

    python examples/smart_room_app.py --connect tcp/127.0.0.1:7447

It asks ``<prefix>/context/objects`` for the current state once, then follows
``<prefix>/context/events`` (zone-entered/left, facing-began/ended,
object-lost), and prints its choice whenever it changes.
"""

from __future__ import annotations

import argparse
import json
import threading
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import zenoh


@dataclass
class Room:
    """What the app needs to know: which objects are displays, where they are and what they face."""

    displays: set[str]
    audience_zones: set[str]
    sunlit_zones: set[str]
    zones: dict[str, set[str]] = field(default_factory=dict)
    facing: dict[str, set[str]] = field(default_factory=dict)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def load(self, objects: list[dict]) -> None:
        """Take the context agent's ``context/objects`` answer as the current state."""
        with self.lock:
            for view in objects:
                self.zones[view["id"]] = set(view.get("zones", []))
                self.facing[view["id"]] = {f["target"] for f in view.get("facing", []) if f.get("kind") == "zone"}

    def apply(self, event: dict) -> None:
        """Update the state with one context event."""
        kind, obj = event.get("type"), event.get("object", "")
        with self.lock:
            if kind == "zone-entered":
                self.zones.setdefault(obj, set()).add(event["zone"])
            elif kind == "zone-left":
                self.zones.setdefault(obj, set()).discard(event["zone"])
            elif kind == "facing-began" and event.get("target_kind") == "zone":
                self.facing.setdefault(obj, set()).add(event["target"])
            elif kind == "facing-ended" and event.get("target_kind") == "zone":
                self.facing.setdefault(obj, set()).discard(event["target"])
            elif kind == "object-lost":
                self.zones.pop(obj, None)
                self.facing.pop(obj, None)

    def choice(self) -> str | None:
        """The display facing the audience and out of the sun (the first by id when several qualify)."""
        with self.lock:
            good = [
                display
                for display in sorted(self.displays)
                if self.facing.get(display, set()) & self.audience_zones
                and not self.zones.get(display, set()) & self.sunlit_zones
            ]
        return good[0] if good else None


def room_from_deployment(path: Path) -> tuple[str, Room, list[str]]:
    """The key prefix, the displays (objects of kind ``display``), the zones by role and the router's endpoints."""
    file = path / "deployment.toml" if path.is_dir() else path
    config = tomllib.loads(file.read_text())
    prefix = f"{config['site']}/{config['room']}"
    connect = list(config.get("zenoh", {}).get("connect", ["tcp/127.0.0.1:7447"]))
    displays = {o["id"] for o in config.get("objects", []) if o.get("kind") == "display"}
    zones = config.get("zones", [])
    audience = {z["id"] for z in zones if z.get("kind", z["id"]) == "audience"}
    sunlit = {z["id"] for z in zones if z.get("kind", z["id"]) == "sunlit"}
    return prefix, Room(displays, audience, sunlit), connect


def session_config(connect: list[str]) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps(connect))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/delay", "0")
    return conf


def open_waiting(conf: zenoh.Config, endpoints: list[str], wait_s: float) -> zenoh.Session:
    """Open the session; while no router answers, say so once and try again for up to ``wait_s`` seconds."""
    deadline = time.monotonic() + wait_s
    said = False
    while True:
        try:
            return zenoh.open(conf)
        except zenoh.ZError:
            if time.monotonic() >= deadline:
                raise SystemExit(
                    f"smart_room_app: no zenoh router answers on {', '.join(endpoints)} (waited {wait_s:g} s); "
                    "start the room (`roomsense up`) or give --connect ENDPOINT"
                ) from None
            if not said:
                print(f"waiting for a zenoh router on {', '.join(endpoints)} (Ctrl-C stops)", flush=True)
                said = True
            time.sleep(0.5)


def main() -> int:
    parser = argparse.ArgumentParser(description="pick the presentation display of the smart room")
    parser.add_argument("--connect", "-e", action="append", default=None, help="router endpoint")
    parser.add_argument("--deployment", default="deployments/smart-room", help="deployment folder or file")
    parser.add_argument("--duration", type=float, help="stop after S seconds")
    parser.add_argument("--wait", type=float, default=60.0, help="wait up to S seconds for a router (default 60)")
    args = parser.parse_args()
    prefix, room, connect = room_from_deployment(Path(args.deployment))
    endpoints = args.connect or connect
    stop = threading.Event()
    changed = threading.Event()
    events: list[dict] = []
    events_lock = threading.Lock()

    def on_event(sample: zenoh.Sample) -> None:
        # Keep the callback short: decode and hand over to the main loop.
        try:
            event = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        with events_lock:
            events.append(event)
        changed.set()

    with open_waiting(session_config(endpoints), endpoints, args.wait) as session:
        subscriber = session.declare_subscriber(f"{prefix}/context/events", on_event)
        for reply in session.get(f"{prefix}/context/objects", timeout=5):
            if reply.ok is not None:
                room.load(json.loads(reply.ok.payload.to_bytes()))
        shown: object = object()
        ends_at = None if args.duration is None else time.monotonic() + args.duration
        try:
            while not stop.is_set():
                with events_lock:
                    pending, events[:] = list(events), []
                for event in pending:
                    room.apply(event)
                choice = room.choice()
                if choice != shown:
                    shown = choice
                    stamp = time.strftime("%H:%M:%S")
                    if choice is None:
                        print(f"{stamp} no display faces the audience out of the sun", flush=True)
                    else:
                        print(f"{stamp} present on {choice}", flush=True)
                if ends_at is not None and time.monotonic() >= ends_at:
                    break
                changed.wait(0.5)
                changed.clear()
        except KeyboardInterrupt:
            print("stopped", flush=True)
        finally:
            subscriber.undeclare()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
