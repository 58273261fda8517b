"""The recorder: every sample of a room (and its liveliness tokens) appended to a recording as it arrives.

A subscriber on ``<prefix>/**`` (or ``--keys``) sees every put and delete of the room's streams; query
replies go to the one who asked and never reach a subscriber, so the queryables' answers are not
recorded. The room's liveliness tokens (``<prefix>/agents/**``, those already there first) are recorded
too: a replay declares the objects' tokens when they appeared. Zenoh's callback only copies the sample;
a worker writes the lines and flushes each batch, so a crash loses no more than what was in flight.
"""

from __future__ import annotations

import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import zenoh

from roomsense.agents.runtime import Agent, Bus, SampleWorker, UsageError, say
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.recording import FORMAT, VERSION, End, Header, encode_record, hlc_seconds, sample_record
from roomsense.protocol.recording import Token as TokenRecord

from .files import RecordingWriter

_PUT = zenoh.SampleKind.PUT
CLOCK_SKEW_S = 10.0
"""A sample whose timestamp is further than this from its arrival is recorded at its arrival (its clock is off)."""


def _software() -> str:
    try:
        return f"roomsense {version('roomsense')}"
    except PackageNotFoundError:
        return "roomsense"


class Recorder(Agent):
    """Records ``keys`` (default ``<prefix>/**``) and the room's tokens to ``out``."""

    kind = "recorder"

    def __init__(
        self,
        deployment: Deployment,
        out: Path,
        *,
        keys: str | None = None,
        overwrite: bool = False,
        agent_id: str = "main",
    ) -> None:
        super().__init__(deployment, agent_id)
        self.out = out
        self.key_expr = keys or f"{self.keys.prefix}/**"
        try:
            self._recorded = zenoh.KeyExpr(self.key_expr)
        except Exception as exc:
            raise UsageError(
                f"--keys {self.key_expr!r} is not a key expression ({exc}); for example {self.keys.prefix}/objects/**"
            ) from None
        self.overwrite = overwrite
        self.samples = 0
        self.tokens = 0
        self.started_at = 0.0
        self._writer: RecordingWriter | None = None
        self._worker: SampleWorker | None = None

    def declare(self, bus: Bus) -> None:
        start, start_hlc, _ = bus.stamp()
        self.started_at = time.monotonic()
        header = Header(
            format=FORMAT,
            version=VERSION,
            site=self.deployment.site,
            room=self.deployment.room,
            prefix=self.keys.prefix,
            keys=self.key_expr,
            start=start,
            start_hlc=start_hlc,
            recorder=str(bus.session.zid()),
            software=_software(),
        )
        self._writer = RecordingWriter(self.out, header, overwrite=self.overwrite)
        worker = bus.worker(batch_handler=self._write, max_pending=200_000, name="recorder-writer")
        push = worker.push

        def on_sample(sample: zenoh.Sample) -> None:
            stamp = sample.timestamp
            push(
                (
                    "s",
                    str(sample.key_expr),
                    sample.payload.to_bytes(),
                    str(sample.encoding),
                    "" if stamp is None else str(stamp),
                    sample.kind == _PUT,
                    time.time(),
                )
            )

        covered = self._covered

        def on_token(sample: zenoh.Sample) -> None:
            key = str(sample.key_expr)
            if covered(key):
                push(("t", key, sample.kind == _PUT, time.time()))

        bus.subscribe(self.key_expr, on_sample)
        bus.watch_tokens(self.keys.agents_all(), on_token, history=True)
        self._worker = worker

    def _covered(self, token_key: str) -> bool:
        """Whether a token belongs in the recording: an object's or terminal's whose streams the keys cover, or
        another agent's whose token key they cover (never the recorder's own)."""
        if token_key == self.token_key:
            return False
        recorded = self._recorded
        kind, _, agent_id = token_key[len(self.keys.agents_all()) - 2 :].partition("/")
        try:
            if kind in ("object", "terminal"):
                return recorded.intersects(zenoh.KeyExpr(f"{self.keys.prefix}/objects/{agent_id}/**"))
            return recorded.intersects(zenoh.KeyExpr(token_key))
        except Exception:  # a token key Zenoh itself would not take: nothing of the room
            return False

    def _write(self, items: list[Any]) -> None:
        lines: list[bytes] = []
        for item in items:
            if item[0] == "s":
                _, key, payload, encoding, hlc, put, arrival = item
                seconds = hlc_seconds(hlc) if hlc else None
                if seconds is None or abs(seconds - arrival) > CLOCK_SKEW_S:
                    seconds = arrival  # no timestamp, or a publisher's clock far off: when it came is the truth
                record: Any = sample_record(
                    seconds,
                    key,
                    payload,
                    kind="put" if put else "delete",
                    encoding=encoding,
                    hlc=hlc,
                )
                self.samples += 1
            else:
                _, key, put, arrival = item
                record = TokenRecord(time=arrival, key=key, kind="put" if put else "delete")
                self.tokens += 1
            lines.append(encode_record(record))
        if self._writer is not None:
            self._writer.write_lines(lines)

    def stop(self) -> None:
        writer, self._writer = self._writer, None
        if writer is None:
            return
        writer.write([End(time=time.time(), samples=self.samples, tokens=self.tokens)])
        writer.close()
        elapsed = time.monotonic() - self.started_at
        dropped = 0 if self._worker is None else self._worker.dropped
        if dropped:
            say(f"recorder: {dropped} samples were dropped: the file could not be written as fast as they came")
        say(
            f"recorder: {self.samples} sample{'s' if self.samples != 1 else ''} and {self.tokens} token"
            f" change{'s' if self.tokens != 1 else ''} of {self.key_expr} in {elapsed:.1f} s"
            f" written to {self.out}"
        )

    def describe(self) -> str:
        return (
            f"recorder {self.agent_id}: recording {self.key_expr} and the tokens of {self.keys.prefix}/agents/** "
            f"to {self.out} (Ctrl-C stops; what is written so far stays readable)"
        )
