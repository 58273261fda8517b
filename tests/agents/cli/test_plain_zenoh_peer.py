"""A smart-room app written against docs/protocol.md and docs/queries.md with plain zenoh-python only.

Run as a separate program by test_plain_zenoh.py (it imports nothing from roomsense); it prints one JSON
summary of what it saw and what the queryables answered. Importing it defines no tests.
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
import threading
import time

import zenoh


def config(connect: str) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/delay", "0")
    return conf


def ask(session: zenoh.Session, selector: str) -> list[dict]:
    answers = []
    for reply in session.get(selector, timeout=5, consolidation=zenoh.ConsolidationMode.NONE):
        if reply.ok is not None:
            answers.append(
                {
                    "key": str(reply.ok.key_expr),
                    "encoding": str(reply.ok.encoding),
                    "value": json.loads(reply.ok.payload.to_bytes()),
                }
            )
        else:
            answers.append({"error": reply.err.payload.to_bytes().decode("utf-8", "replace")})
    return answers


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--connect", required=True)
    parser.add_argument("--prefix", required=True)
    parser.add_argument("--seconds", type=float, default=3.0)
    args = parser.parse_args()
    prefix = args.prefix
    lock = threading.Lock()
    types: collections.Counter[str] = collections.Counter()
    keys: collections.Counter[str] = collections.Counter()
    problems: list[str] = []
    last_seq: dict[str, int] = {}
    objects: set[str] = set()
    tokens: set[str] = set()

    def on_sample(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        encoding = str(sample.encoding)
        try:
            payload = json.loads(sample.payload.to_bytes())
        except ValueError as exc:
            with lock:
                problems.append(f"{key}: not JSON: {exc}")
            return
        with lock:
            kind = payload.get("type", "")
            types[kind] += 1
            keys[key.split("/")[-1] if "/objects/" in key else key] += 1
            if encoding != f"application/json;roomsense/{kind}":
                problems.append(f"{key}: encoding {encoding} does not name {kind}")
            if sample.timestamp is None:
                problems.append(f"{key}: no timestamp")
            if "/objects/" in key:
                # seq grows on each key; across the pose and event keys, order by seq
                if payload["seq"] <= last_seq.get(key, -1):
                    problems.append(f"{key}: seq {payload['seq']} after {last_seq[key]}")
                last_seq[key] = payload["seq"]
                objects.add(payload["object"])

    def on_token(sample: zenoh.Sample) -> None:
        with lock:
            tokens.add(str(sample.key_expr))

    with zenoh.open(config(args.connect)) as session:
        subscribers = [
            session.declare_subscriber(f"{prefix}/objects/*/pose", on_sample),
            session.declare_subscriber(f"{prefix}/objects/*/events", on_sample),
            session.declare_subscriber(f"{prefix}/context/events", on_sample),
            session.liveliness().declare_subscriber(f"{prefix}/agents/**", on_token, history=True),
        ]
        time.sleep(args.seconds)
        alive = sorted(str(reply.ok.key_expr) for reply in session.liveliness().get(f"{prefix}/agents/**", timeout=5))
        some_object = min(objects, default="stand")
        queries = {
            "state": ask(session, f"{prefix}/objects/*/state"),
            "state_since": ask(session, f"{prefix}/objects/{some_object}/state?since=0"),
            "context_objects": ask(session, f"{prefix}/context/objects"),
            "context_zones": ask(session, f"{prefix}/context/zones"),
            "history_objects": ask(session, f"{prefix}/history/objects"),
            "history_trajectory": ask(session, f"{prefix}/history/objects/{some_object}/trajectory?_time=[now(-5m)..]"),
            "history_events": ask(session, f"{prefix}/history/objects/{some_object}/events?_time=[now(-5m)..]"),
        }
        for subscriber in subscribers:
            subscriber.undeclare()
    with lock:
        summary = {
            "types": dict(types),
            "keys": dict(keys),
            "problems": problems,
            "tokens": sorted(tokens),
            "alive": alive,
            "queries": queries,
        }
    json.dump(summary, sys.stdout)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
