"""``roomsense watch [KEY]``: a readable live stream of the room's samples.

The formatting here is shared with ``roomsense up``: one line per sample,
``time  object  event  details``. A payload that does not decode is counted
and logged with its key and the decoder's reason; it never stops the stream.
"""

from __future__ import annotations

import argparse
import datetime as dt
import logging
import os
import sys
import threading
import time
from collections.abc import Callable
from typing import Any, TextIO

import zenoh

from roomsense.agents.runtime import SampleWorker, decode_sample, open_session, run_until_signal
from roomsense.protocol import messages as m
from roomsense.protocol.errors import DecodeError
from roomsense.protocol.messages import AnyMessage

from .command import Command, add_deployment_flag, add_zenoh_flags, deployment_of, tell, zenoh_overrides

log = logging.getLogger(__name__)


def _clock(unix: float) -> str:
    return dt.datetime.fromtimestamp(unix).strftime("%H:%M:%S.%f")[:-3]


def _num(value: float | None, unit: str = "") -> str:
    return "?" if value is None else f"{value:.1f}{unit}"


def _pose_text(pose: m.Pose | None) -> str:
    if pose is None:
        return "no pose"
    return f"x={_num(pose.x)} y={_num(pose.y)} heading={_num(pose.heading, '°')} ±{pose.sigma_xy:.1f}cm"


def details(message: Any) -> str:
    """The detail column of a message's line."""
    if isinstance(message, m.Pose):
        return f"{_pose_text(message)} readers={','.join(message.readers)}"
    if isinstance(message, m.ObjectMoved):
        return f"{_pose_text(message.pose)} moved {message.distance:.1f}cm turned {message.turn:.1f}°"
    if isinstance(message, (m.ObjectAppeared, m.ObjectPlaced)):
        return _pose_text(message.pose)
    if isinstance(message, m.ObjectLifted):
        return f"last {_pose_text(message.last)}"
    if isinstance(message, m.ReaderDown):
        return f"reader {message.reader}: {message.reason}"
    if isinstance(message, m.ReaderUp):
        return f"reader {message.reader}"
    if isinstance(message, (m.ZoneEntered, m.ZoneLeft)):
        return f"zone {message.zone}"
    if isinstance(message, (m.ProximityBegan, m.ProximityEnded)):
        return f"{message.other} at {message.distance:.0f}cm"
    if isinstance(message, (m.FacingBegan, m.FacingEnded)):
        return f"{message.target_kind} {message.target}"
    if isinstance(message, (m.ObjectLeaving, m.ObjectLeftRoom)):
        return f"to {message.to_room}"
    if isinstance(message, m.ObjectEntering):
        return f"from {message.from_room}"
    if isinstance(message, m.ObjectEnteredRoom):
        return f"from {message.from_room}" + (f" {_pose_text(message.pose)}" if message.pose is not None else "")
    if isinstance(message, m.ObjectChangedRoom):
        return f"{message.from_room} -> {message.room}"
    if isinstance(message, (m.PlayerEntered, m.PlayerLeft)):
        return f"floor {message.floor} tile {message.tile} tag {message.tag}"
    if isinstance(message, m.Occupancy):
        return f"floor {message.floor}: {len(message.tiles)} tiles occupied, cycle {message.cycle_ms:.1f}ms"
    if isinstance(message, m.TagList):
        return f"{len(message.tags)} tags"
    if isinstance(message, m.LocationEstimate):
        return f"x={message.x:.1f} y={message.y:.1f} ({message.algorithm})"
    return ""


def subject(message: Any) -> str:
    for name in ("object", "terminal", "floor"):
        value = getattr(message, name, None)
        if value:
            return str(value)
    return "-"


def short_seq(seq: int) -> str:
    """A sequence number for the eye: ``#42``, or its last six digits (``#…760916``) when it is long.

    Agents number from their start time in milliseconds, so the full numbers are 13 digits that differ
    only at the end; the JSON (``roomsense watch --raw``, ``roomsense query``) has them whole.
    """
    text = str(seq)
    return f"#{text}" if len(text) <= 7 else f"#…{text[-6:]}"


def format_line(message: Any) -> str:
    """``time  subject  type  details`` for one message."""
    when = getattr(message, "time", 0.0) or time.time()
    kind = m.SCHEMAS.get(type(message), type(message).__name__)
    seq = getattr(message, "seq", None)
    seq_text = short_seq(seq) if seq is not None else ""
    return f"{_clock(when)}  {subject(message):<10} {kind:<16} {details(message)} {seq_text}".rstrip()


class LinePrinter:
    """A Zenoh sample handler (run it behind a :class:`SampleWorker`) that prints one line per sample."""

    def __init__(
        self,
        out: TextIO = sys.stdout,
        *,
        show: Callable[[Any], bool] | None = None,
        raw: bool = False,
        on_closed: Callable[[], None] | None = None,
    ) -> None:
        self.out = out
        self.show = show
        self.raw = raw
        self.on_closed = on_closed
        self.printed = 0
        self.bad = 0
        self.closed = False
        """The reader of the output went away (``roomsense watch | head``): nothing more is written."""
        self._lock = threading.Lock()

    def __call__(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE:
            self._write(f"{_clock(time.time())}  {sample.key_expr}  deleted")
            return
        if self.raw:
            self._write(f"{sample.key_expr}  {sample.payload.to_bytes().decode('utf-8', 'replace')}")
            return
        try:
            message = decode_sample(sample, AnyMessage)
        except DecodeError as exc:
            self.bad += 1
            log.warning("bad payload #%d: %s", self.bad, exc)
            return
        if self.show is not None and not self.show(message):
            return
        self._write(format_line(message))

    def liveliness(self, sample: zenoh.Sample) -> None:
        state = "up" if sample.kind == zenoh.SampleKind.PUT else "gone"
        self._write(f"{_clock(time.time())}  agent {str(sample.key_expr).split('/agents/', 1)[-1]} {state}")

    def _write(self, line: str) -> None:
        with self._lock:
            if self.closed:
                return
            try:
                self.out.write(line + "\n")
                self.out.flush()
            except BrokenPipeError:
                self.closed = True
                if self.on_closed is not None:
                    self.on_closed()
                return
            self.printed += 1


def _configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("key", nargs="?", help="key expression to watch (default: <prefix>/**)")
    add_deployment_flag(parser)
    parser.add_argument("--no-poses", action="store_true", help="leave pose samples out")
    parser.add_argument("--raw", action="store_true", help="print payloads as they are")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    add_zenoh_flags(parser, wait_s=5.0)


def _run(args: argparse.Namespace) -> int:
    deployment = deployment_of(args)
    key = args.key or f"{deployment.keys.prefix}/**"
    show = (lambda message: not isinstance(message, m.Pose)) if args.no_poses else None
    stop = threading.Event()
    printer = LinePrinter(show=show, raw=args.raw, on_closed=stop.set)
    if args.duration is not None:
        timer = threading.Timer(args.duration, stop.set)
        timer.daemon = True
        timer.start()
    with (
        open_session(deployment, announce=tell, **zenoh_overrides(args)) as session,
        SampleWorker(printer) as worker,
        SampleWorker(printer.liveliness) as token_worker,
    ):
        subscriber = session.declare_subscriber(key, worker)
        tokens = session.liveliness().declare_subscriber(deployment.keys.agent(), token_worker)
        silence = threading.Timer(SILENCE_S, _say_if_silent, args=(printer, key))
        silence.daemon = True
        silence.start()
        try:
            run_until_signal(stop)
        finally:
            silence.cancel()
            tokens.undeclare()
            subscriber.undeclare()
    if printer.closed:  # the reader went away: end quietly, and let nothing flush into the closed pipe
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    if printer.bad:
        tell(f"{printer.bad} payloads could not be decoded (see the log above)")
    return 0


SILENCE_S = 5.0


def _say_if_silent(printer: LinePrinter, key: str) -> None:
    if printer.printed == 0 and not printer.closed:
        tell(f"nothing on {key} for {SILENCE_S:g} s: is the room running (`roomsense up`)? Still watching")


COMMANDS = [
    Command(
        path=("watch",),
        help="print the room's samples as they arrive",
        configure=_configure,
        run=_run,
        examples=(
            "roomsense watch",
            "roomsense watch --no-poses",
            "roomsense watch 'lab/smart-room/context/events' --duration 10",
            "roomsense watch --raw | head",
        ),
    )
]
