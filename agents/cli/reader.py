"""``roomsense reader``: list the reader drivers, scan one reader, simulate a reader device.

For installers: ``reader simulate`` stands in for a real RDM6300 or FEIG reader on a pty (reachable at a
stable symlink) or a TCP port, and ``reader scan`` shows what a reader reads, tag by tag, with the
driver's counters of bad input at the end.
"""

from __future__ import annotations

import argparse
import re
import sys
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import msgspec

from roomsense.agents.readers.simdevice import FAULTS, FaultPlan, FeigDevice, Rdm6300Device, Script, SimDevice, SimTag
from roomsense.agents.runtime import UsageError, read_tag_map, stop_on_signals
from roomsense.agents.runtime.devices import (
    DeviceContext,
    ReaderDisconnected,
    ReaderDriver,
    ReaderTimeout,
    driver_class,
    known_drivers,
    open_reader,
)
from roomsense.agents.runtime.devices.registry import COMMON_OPTIONS
from roomsense.agents.runtime.devices.transport import PtyTransport, TcpTransport, Transport
from roomsense.protocol.messages import CarpetCell, TagRead

from .command import Command, deployment_of

_ABOUT: Mapping[str, tuple[str, str]] = {
    "rdm6300": ("RDM6300 / EM4100 125 kHz reader, 9600 baud 8N1, pushes frames", "rdm6300:///dev/ttyUSB0"),
    "feig": ("FEIG ISO 15693 reader, 38400 baud 8E1, polled; cells from tag memory", "feig:///dev/ttyUSB1?address=255"),
    "sim": ("a simulated object's reader on the carpet, read by its object agent (not scannable here)", "sim://"),
}
"""Each built-in driver's one-line description and an example spec."""

_STATS: tuple[tuple[str, str], ...] = (
    ("scans", "scans"),
    ("frames_ok", "frames ok"),
    ("bad_checksum", "bad checksums"),
    ("truncated", "truncated"),
    ("garbage_bytes", "garbage bytes"),
    ("malformed", "malformed"),
    ("echoes", "echoes"),
    ("timeouts", "timeouts"),
    ("no_tag", "no tag"),
    ("disconnects", "disconnects"),
    ("reconnects", "reconnects"),
)
_SENT: tuple[tuple[str, str], ...] = (
    ("frames_ok", "frames ok"),
    ("bad_checksum", "bad checksums"),
    ("truncated", "truncated"),
    ("garbage_bytes", "garbage bytes"),
    ("requests", "requests"),
    ("dropped", "dropped"),
)
_UID_DIGITS = {"rdm6300": 10, "feig": 16}
_TAG = re.compile(r"^\s*([0-9A-Fa-f]+)\s*(?:=\s*(-?\d+)\s*,\s*(-?\d+)\s*,\s*(-?\d+)\s*,\s*(-?\d+)\s*)?$")


def _emit(line: str) -> None:
    print(line, flush=True)


def _json_line(value: object) -> None:
    _emit(msgspec.json.encode(value).decode())


def _counts(values: Mapping[str, int], names: tuple[tuple[str, str], ...]) -> str:
    return ", ".join(f"{label} {values[key]}" for key, label in names)


def _non_negative(text: str) -> float:
    value = float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text} must be >= 0")
    return value


def _positive(text: str) -> float:
    value = float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text} must be > 0")
    return value


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text} must be >= 1")
    return value


def _probability(text: str) -> float:
    value = float(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"{text} is not a probability in [0, 1]")
    return value


# ---------------------------------------------------------------- reader list


def _configure_list(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object per driver")


def _describe(name: str) -> tuple[str, str, list[str]]:
    cls = driver_class("reader", name)
    needs_port = getattr(cls, "needs_port", True)
    about, example = _ABOUT.get(name, ("", f"{name}:///dev/ttyUSB0" if needs_port else f"{name}://"))
    if not about:
        doc = (cls.__doc__ or sys.modules[cls.__module__].__doc__ or "").strip()
        about = doc.splitlines()[0] if doc else cls.__name__
    options = [*COMMON_OPTIONS, *getattr(cls, "option_types", {})] if needs_port else []
    return about, example, options


def _run_list(args: argparse.Namespace) -> int:
    for name in known_drivers("reader"):
        about, example, options = _describe(name)
        if args.json:
            _json_line({"driver": name, "description": about, "spec": example, "options": options})
            continue
        _emit(f"{name:10} {about}")
        _emit(f"{'':10}   spec: {example}" + (f"   options: {', '.join(options)}" if options else ""))
    return 0


# ---------------------------------------------------------------- reader scan


def _configure_scan(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("spec", metavar="SPEC", help="reader spec, e.g. rdm6300:///dev/ttyUSB0 (see `reader list`)")
    parser.add_argument("--deployment", "-d", help="deployment folder or file whose tag map gives UIDs their cells")
    parser.add_argument("--count", "-n", type=_positive_int, metavar="N", help="scans to make (default: until Ctrl-C)")
    parser.add_argument("--interval", type=_non_negative, default=0.2, metavar="S", help="pause between scans (0.2)")
    parser.add_argument("--timeout", type=_positive, default=0.5, metavar="S", help="one scan's timeout (0.5)")
    parser.add_argument("--reader-id", default="R1", metavar="ID", help="the reader's id in reads (default R1)")
    parser.add_argument("--json", action="store_true", help="one JSON object per scan, then one with the stats")


def _run_scan(args: argparse.Namespace) -> int:
    tag_map: dict[str, CarpetCell] = {}
    carpet = ""
    if args.deployment:
        deployment = deployment_of(args)
        tag_map = read_tag_map(deployment)
        carpet = deployment.carpets[0].id if deployment.carpets else ""
    stop = threading.Event()
    with open_reader(args.spec, DeviceContext(name=args.reader_id, tag_map=tag_map, carpet=carpet)) as reader:
        if not args.json:
            mapped = f"{len(tag_map)} UID{'' if len(tag_map) == 1 else 's'} mapped"
            _emit(f"scanning {args.spec} as {args.reader_id} ({mapped}); Ctrl-C stops")
        with stop_on_signals(stop):
            done = 0
            while not stop.is_set() and (args.count is None or done < args.count):
                if done and stop.wait(args.interval):
                    break
                _scan_once(reader, args)
                done += 1
        _print_stats(reader, args.json)
    return 0


def _scan_once(reader: ReaderDriver, args: argparse.Namespace) -> None:
    """One scan, printed; a port that goes away is reported and reopened on the next scan."""
    try:
        if not reader.is_open:
            reader.reopen()
        read = reader.scan(args.timeout)
    except ReaderTimeout as exc:
        _print_event(args.json, "timeout", str(exc))
        return
    except ReaderDisconnected as exc:
        _print_event(args.json, "disconnected", str(exc))
        return
    _print_read(read, args.json)


def _print_event(as_json: bool, event: str, detail: str) -> None:
    if as_json:
        _json_line({"time": time.time(), "event": event, "detail": detail})
    else:
        _emit(f"{_clock(time.time())}  {event}: {detail}")


def _print_read(read: TagRead | None, as_json: bool) -> None:
    if as_json:
        if read is None:
            _json_line({"time": time.time(), "uid": None, "cell": None})
        else:
            cell = None if read.cell is None else msgspec.to_builtins(read.cell)
            _json_line({"time": read.time, "uid": read.uid, "cell": cell})
        return
    if read is None:
        _emit(f"{_clock(time.time())}  no tag")
        return
    if read.cell is None:
        where = "no cell (not in the tag map)"
    else:
        c = read.cell
        where = f"cell {c.carpet + ':' if c.carpet else ''}{c.m},{c.n},{c.x},{c.y}"
    _emit(f"{_clock(read.time)}  {read.uid}  {where}")


def _clock(seconds: float) -> str:
    return time.strftime("%H:%M:%S", time.localtime(seconds)) + f".{int(seconds % 1 * 1000):03d}"


def _print_stats(reader: ReaderDriver, as_json: bool) -> None:
    stats = reader.stats.as_dict()
    if as_json:
        _json_line({"stats": stats})
    else:
        _emit(f"stats: {_counts(stats, _STATS)}")


# ---------------------------------------------------------------- reader simulate


def _configure_simulate(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("device", choices=sorted(_UID_DIGITS), help="the reader to simulate")
    where = parser.add_mutually_exclusive_group(required=True)
    where.add_argument("--link", metavar="PATH", help="serve a pty whose slave is reachable at this symlink")
    where.add_argument("--tcp", type=int, metavar="PORT", help="serve a TCP port instead (0 picks a free one)")
    parser.add_argument("--host", default="127.0.0.1", help="address the TCP port binds (default 127.0.0.1)")
    parser.add_argument(
        "--tag",
        action="append",
        default=[],
        metavar="UID[=m,n,x,y]",
        help="a tag in the field (repeat for several, shown in turn); feig tags may hold a cell in memory",
    )
    parser.add_argument("--dwell", type=_positive, default=1.0, metavar="S", help="seconds each tag stays (1.0)")
    parser.add_argument("--gap", type=_non_negative, default=0.0, metavar="S", help="empty field between tags (0)")
    parser.add_argument("--bad-rate", type=_probability, default=0.0, metavar="P", help="share of bad frames (0)")
    parser.add_argument(
        "--fault",
        action="append",
        choices=FAULTS,
        metavar="KIND",
        help=f"kind of bad frame, repeatable ({', '.join(FAULTS)}; default all)",
    )
    parser.add_argument("--seed", type=int, default=0, metavar="S", help="random seed of the faults (0)")
    parser.add_argument("--duration", type=_positive, metavar="S", help="stop after S seconds (default: Ctrl-C)")
    parser.add_argument("--frame-interval", type=_positive, default=0.05, metavar="S", help="rdm6300 frame period")
    parser.add_argument("--variant", choices=("ascii", "binary"), default="ascii", help="rdm6300 frame variant")
    parser.add_argument("--address", type=int, default=0, help="feig bus address (0..254, default 0)")
    parser.add_argument("--json", action="store_true", help="print the spec and the counters as JSON lines")


def parse_tag(item: str, device: str) -> SimTag:
    """``UID`` or ``UID=m,n,x,y``; the UID is 10 hex digits for rdm6300 and 16 for feig."""
    match = _TAG.match(item)
    if match is None:
        raise UsageError(f"--tag {item!r}: expected UID or UID=m,n,x,y (e.g. E007000012345678=2,1,2,11)")
    uid, *cell = match.groups()
    digits = _UID_DIGITS[device]
    if len(uid) != digits:
        raise UsageError(f"--tag {item!r}: {device} UIDs are {digits} hex digits, got {len(uid)}")
    if cell[0] is None:
        return SimTag(uid.upper())
    if device == "rdm6300":
        raise UsageError(
            f"--tag {item!r}: EM4100 tags hold no cell; give the UID alone and map it in the deployment's [[tags]]"
        )
    m, n, x, y = (int(v) for v in cell)
    return SimTag(uid.upper(), CarpetCell(m, n, x, y))


def _fault_plan(rate: float, kinds: list[str] | None, seed: int) -> FaultPlan:
    """Per-kind rates whose combined chance of a bad frame is ``rate`` (the plan draws the kinds one by one)."""
    chosen = tuple(dict.fromkeys(kinds or FAULTS))
    if not rate:
        return FaultPlan(seed=seed)
    each = 1.0 - (1.0 - rate) ** (1.0 / len(chosen))
    return FaultPlan({kind: each for kind in chosen}, seed=seed)  # type: ignore[misc]


def _transport(args: argparse.Namespace) -> Transport:
    if args.tcp is not None:
        if not 0 <= args.tcp <= 65535:
            raise UsageError(f"--tcp {args.tcp} is not a port number (0..65535)")
        return TcpTransport(args.host, args.tcp)
    link = Path(args.link).absolute()
    if link.exists() and not link.is_symlink():
        raise UsageError(f"--link {link} exists and is not a symlink; refusing to replace it")
    if not link.parent.is_dir():
        raise UsageError(f"--link {link}: folder {link.parent} does not exist")
    return PtyTransport(link)


def _device(args: argparse.Namespace, transport: Transport) -> SimDevice:
    tags = [parse_tag(item, args.device) for item in args.tag]
    steps: list[tuple[float, SimTag | None]] = []
    for tag in tags:
        steps.append((args.dwell, tag))
        if args.gap:
            steps.append((args.gap, None))
    script = Script(steps, loop=True) if steps else None
    faults = _fault_plan(args.bad_rate, args.fault, args.seed)
    common: dict[str, Any] = {"script": script, "faults": faults, "seed": args.seed}
    if args.device == "rdm6300":
        return Rdm6300Device(transport, interval=args.frame_interval, variant=args.variant, **common)
    if not 0 <= args.address <= 254:
        raise UsageError(f"--address {args.address} is not a feig bus address (0..254)")
    return FeigDevice(transport, address=args.address, **common)


def simulated_spec(device: str, url: str) -> str:
    """The spec ``reader scan`` opens the device with (a feig pty needs parity N, see the feig driver)."""
    if "://" in url:
        return f"{device}:{url}"
    return f"{device}://{url}" + ("?parity=N" if device == "feig" else "")


def _run_simulate(args: argparse.Namespace) -> int:
    transport = _transport(args)
    device = _device(args, transport)
    try:
        device.start()
    except OSError as exc:
        raise UsageError(f"cannot start the {args.device} simulator on {transport.url}: {exc}") from None
    stop = threading.Event()
    try:
        spec = simulated_spec(args.device, device.url)
        tags = [tag.uid for _, tag in device.script.steps if tag is not None] if device.script else []
        if args.json:
            _json_line({"device": args.device, "url": device.url, "spec": spec, "tags": tags})
        else:
            field = f"tags {', '.join(tags)} in turn" if len(tags) > 1 else f"tag {tags[0]}" if tags else "no tag"
            _emit(f"{args.device} simulator at {device.url} ({field}); Ctrl-C stops")
            _emit(f"scan it with: roomsense reader scan {spec}")
        deadline = None if args.duration is None else time.monotonic() + args.duration
        with stop_on_signals(stop):
            while not stop.is_set() and device.error is None:
                remaining = 0.2 if deadline is None else min(0.2, deadline - time.monotonic())
                if remaining <= 0 or stop.wait(remaining):
                    break
    finally:
        device.stop()
    if device.error is not None:
        raise UsageError(f"the {args.device} simulator failed: {device.error!r}")
    sent = device.sent.as_dict()
    if args.json:
        _json_line({"sent": sent})
    else:
        _emit(f"sent: {_counts(sent, _SENT)}")
    return 0


COMMANDS = [
    Command(
        path=("reader", "list"),
        help="list the reader drivers and their spec forms",
        configure=_configure_list,
        run=_run_list,
        group_help="RFID readers: list drivers, scan a reader, simulate one",
    ),
    Command(
        path=("reader", "scan"),
        help="open a reader and print what it reads, then its counters",
        configure=_configure_scan,
        run=_run_scan,
        group_help="RFID readers: list drivers, scan a reader, simulate one",
    ),
    Command(
        path=("reader", "simulate"),
        help="run a simulated rdm6300 or feig reader on a pty symlink or a TCP port",
        configure=_configure_simulate,
        run=_run_simulate,
        group_help="RFID readers: list drivers, scan a reader, simulate one",
    ),
]
