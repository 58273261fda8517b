"""The replayer: a recording put back on the bus with its original spacing, under its own or another prefix.

Timing comes from one monotonic clock: every record is due at ``start + (time - recording start) / speed``
and the replayer waits for that instant, so waits never add up their errors; a record that is late is
put at once (and its lateness counted in the timing figures). Each sample gets a fresh HLC timestamp of
the replaying session and its message is shifted to match (:mod:`.retime`), so receivers take it as live.

The objects' liveliness tokens are declared (and undeclared) when the recording saw them appear (and
go); an object whose samples come before any token record of it gets its token just before its first
sample. The validation of every receiver binds each object to the session that speaks for it while its
token lives: here, the replaying session. The recorded context events are left out by default (a
context agent of the target prefix derives them again from the poses and events); ``context=True``
replays them too, for a viewer without a context agent.
"""

from __future__ import annotations

import gc
import math
import threading
import time
from collections import deque
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import zenoh

from roomsense.agents.runtime import Agent, Bus, UsageError, say
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.errors import KeyExprError
from roomsense.protocol.keys import Keys
from roomsense.protocol.recording import Sample, Token, retarget

from .errors import RecordingFileError, ReplayRefused
from .files import CHUNK_BYTES, PACED_CHUNK_BYTES, RecordingFile
from .retime import Retimer

TOKEN_KINDS = ("object", "terminal")
"""The tokens a replay declares: those that make receivers believe an object."""
LIVE_CHECK_S = 2.0
_NTP_FRACTION = 2.0**-32
ERRORS_KEPT = 1_000_000
SPIN_S = 0.0003
"""How long before a record's instant the replayer stops sleeping and watches the clock (a wake-up overshoots)."""


def percentile(values: Iterable[float], q: float) -> float:
    """The ``q`` quantile (0..1) of ``values`` by the nearest rank; 0 for none."""
    ordered = sorted(values)
    if not ordered:
        return 0.0
    return ordered[min(len(ordered) - 1, max(0, math.ceil(q * len(ordered)) - 1))]


class Replayer(Agent):
    """Replays the recording at ``path`` at ``speed`` (``math.inf``: as fast as the bus takes it)."""

    kind = "replayer"

    def __init__(
        self,
        deployment: Deployment,
        path: Path,
        *,
        speed: float = 1.0,
        prefix: str | None = None,
        loop: bool = False,
        context: bool = False,
        agent_id: str = "main",
    ) -> None:
        super().__init__(deployment, agent_id)
        if not speed > 0:
            raise UsageError(f"speed {speed!r} must be above 0 (math.inf: as fast as the bus takes the samples)")
        self.path = path
        self.recording = RecordingFile(path)
        header = self.recording.header
        self.source = Keys(header.prefix)
        self.keys = Keys(prefix) if prefix else self.source
        self.speed = speed
        self.loop = loop
        self.context = context
        target_room = self.keys.prefix.split("/", 1)[1]
        self.retimer = Retimer(room=target_room if self.keys != self.source else "", recorded_room=header.room)
        self.samples = 0
        """Samples put, every pass together."""
        self.passes = 0
        self.skipped = 0
        """Recorded context events left out (``context`` is false)."""
        self.errors_ms: deque[float] = deque(maxlen=ERRORS_KEPT)
        """How late each sample was put against its due instant (ms), for the last :data:`ERRORS_KEPT` samples."""
        self.elapsed_s = 0.0
        self._publishers: dict[str, tuple[zenoh.Publisher, bool, str, str]] = {}
        self._tokens: dict[str, Any] = {}
        self._mentioned: set[str] = set()
        """Object ids whose tokens the recording names: they follow the recording, not the first sample."""
        self._context_head = f"{self.source.prefix}/context/"
        self._objects_head = f"{self.source.prefix}/objects/"
        self._agents_head = f"{self.source.prefix}/agents/"

    # ---------------------------------------------------------------- lifetime

    def declare(self, bus: Bus) -> None:
        self._refuse_a_live_room(bus.session)

    def _refuse_a_live_room(self, session: zenoh.Session) -> None:
        """No object or terminal of the target prefix may be live: a replay there would fight its agent."""
        live: list[str] = []
        for kind in TOKEN_KINDS:
            for reply in session.liveliness().get(self.keys.agent(kind, "*"), timeout=LIVE_CHECK_S):
                if reply.ok is not None:
                    live.append(str(reply.ok.key_expr))
        if live:
            site, room = self.keys.prefix.split("/")
            elsewhere = f"{site}/replay" if room != "replay" else f"{site}/replay-2"
            shown = ", ".join(sorted(live)[:5]) + (" …" if len(live) > 5 else "")
            raise ReplayRefused(
                f"a room is live on {self.keys.prefix} ({shown}): a replay there would speak for objects that"
                f" have agents. Replay into another prefix with --prefix {elsewhere}, or stop that room first"
            )

    def describe(self) -> str:
        header = self.recording.header
        when = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(header.start))
        speed = "full speed" if math.isinf(self.speed) else f"{self.speed:g}x"
        loop = ", looping (Ctrl-C stops)" if self.loop else ""
        return (
            f"replayer {self.agent_id}: replaying {self.path} ({header.keys}, recorded {when}) into"
            f" {self.keys.prefix} at {speed}{loop}"
        )

    def run(self, stop: threading.Event) -> None:
        # What lives now (modules, the session) is never garbage: left out of every collection, so that none
        # of them pauses the replay for milliseconds between two samples that are due.
        gc.freeze()
        started = time.monotonic()
        try:
            while not stop.is_set():
                put = self._pass(stop)
                if put:
                    self.passes += 1
                if not self.loop or put == 0:
                    break
        finally:
            self.elapsed_s = time.monotonic() - started

    def stop(self) -> None:
        tokens, self._tokens = self._tokens, {}
        for token in tokens.values():
            token.undeclare()
        say(self.summary())

    def summary(self) -> str:
        """What the replay did: samples, passes, time and timing error."""
        rate = self.samples / self.elapsed_s if self.elapsed_s > 0 else 0.0
        text = (
            f"replayer: {self.samples} samples of {self.path} replayed into {self.keys.prefix} in"
            f" {self.elapsed_s:.1f} s ({self.passes} pass{'es' if self.passes != 1 else ''}, {rate:.0f} samples/s)"
        )
        if self.errors_ms:
            text += (
                f"; timing error p50 {percentile(self.errors_ms, 0.5):.2f} ms, p99"
                f" {percentile(self.errors_ms, 0.99):.2f} ms, max {max(self.errors_ms):.2f} ms"
            )
        if self.skipped:
            text += (
                f"; {self.skipped} recorded context events left out (a context agent derives them;"
                " --context replays them)"
            )
        if self.recording.cut:
            text += (
                "; the recording was cut in its last line (a crash while recording?): replayed up to its"
                " last whole record"
            )
        return text

    # ---------------------------------------------------------------- one pass

    def _pass(self, stop: threading.Event) -> int:
        """Every record of the file once; returns how many samples were put."""
        session = self.session
        origin = self.recording.header.start
        speed = self.speed
        paced = math.isfinite(speed)
        self.retimer.new_pass(self._seq_shift(session))
        rewrite = self.retimer.rewrite
        errors = self.errors_ms
        publishers = self._publishers
        tokens = self._tokens
        mentioned = self._mentioned
        new_timestamp = session.new_timestamp
        clock = time.monotonic
        base = clock()
        latest = 0.0
        put = 0
        try:
            stopped = False
            for batch in self.recording.batches(PACED_CHUNK_BYTES if paced else CHUNK_BYTES):
                for record in batch:
                    if not isinstance(record, Sample):
                        target = None
                    else:
                        # declared before the wait: at the record's instant, only the put is left to do
                        target = publishers.get(record.key) or self._target(record)
                        if target is None:
                            continue
                        publisher, shift_seq, object_id, token_key = target
                        if token_key and token_key not in tokens and object_id not in mentioned:
                            self._declare_token(token_key)
                    if paced:
                        due = base + max(latest, (record.time - origin) / speed)
                        latest = due - base
                        delay = due - clock() - SPIN_S
                        if delay > 0.0 and stop.wait(delay):
                            stopped = True
                            break
                        while clock() < due:  # the last fraction of a millisecond awake: a sleep overshoots it
                            pass
                    elif not put & 1023 and stop.is_set():
                        stopped = True
                        break
                    if not isinstance(record, Sample):
                        self._token(record)
                        continue
                    timestamp = new_timestamp()
                    if paced:
                        errors.append((clock() - due) * 1000.0)
                    put += 1
                    if record.kind == "delete":
                        publisher.delete(timestamp=timestamp)
                        continue
                    hlc = str(timestamp)
                    payload = rewrite(
                        record.payload.encode() if not record.base64 else record.payload_bytes(),
                        record.encoding,
                        record.time,
                        hlc,
                        int(hlc.partition("/")[0]) * _NTP_FRACTION,
                        shift_seq,
                    )
                    if record.encoding:
                        publisher.put(payload, encoding=record.encoding, timestamp=timestamp)
                    else:
                        publisher.put(payload, timestamp=timestamp)
                if stopped:
                    break
        finally:
            self.samples += put
        return put

    def _seq_shift(self, session: zenoh.Session) -> int:
        """This pass's shift of sequence numbers: as if the agents started now, and above the last pass's."""
        now = session.new_timestamp().get_time_as_ntp64().as_secs_f64()
        shift = round((now - self.recording.header.start) * 1000.0)
        retimer = self.retimer
        if retimer.seq_low is not None and retimer.seq_high is not None:
            shift = max(shift, retimer.shift_seq + (retimer.seq_high - retimer.seq_low) + 1)
        return shift

    def _target(self, record: Sample) -> tuple[zenoh.Publisher, bool, str, str] | None:
        """A recorded key's publisher, whether its seq is shifted, its object and that one's token (``""``: none)."""
        key = record.key
        if key.startswith(self._context_head) and not self.context:
            self.skipped += 1
            return None
        object_id = token_key = ""
        shift_seq = key.startswith(self._context_head)
        if key.startswith(self._objects_head):
            object_id = key[len(self._objects_head) :].split("/", 1)[0]
            try:
                token_key = self.keys.agent("object", object_id)
            except KeyExprError as exc:
                raise RecordingFileError(f"{self.path}: a sample on {key!r} is of no object: {exc}") from None
            shift_seq = True
        publisher = self.bus.publisher(
            retarget(key, self.source.prefix, self.keys.prefix),
            congestion_control=zenoh.CongestionControl.BLOCK,
            express=math.isfinite(self.speed),
        )
        found = self._publishers[key] = (publisher, shift_seq, object_id, token_key)
        return found

    # ---------------------------------------------------------------- tokens

    def _token(self, record: Token) -> None:
        if not record.key.startswith(self._agents_head):
            return
        kind, _, agent_id = record.key[len(self._agents_head) :].partition("/")
        if kind not in TOKEN_KINDS or not agent_id or "/" in agent_id:
            return
        try:
            key = self.keys.agent(kind, agent_id)
        except KeyExprError as exc:
            raise RecordingFileError(f"{self.path}: the token {record.key!r} is of no agent: {exc}") from None
        self._mentioned.add(agent_id)
        if record.kind == "put":
            self._declare_token(key)
        else:
            token = self._tokens.pop(key, None)
            if token is not None:
                token.undeclare()

    def _declare_token(self, key: str) -> None:
        if key not in self._tokens:
            self._tokens[key] = self.session.liveliness().declare_token(key)
