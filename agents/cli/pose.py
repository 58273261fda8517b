"""``roomsense pose``: a pose from reads given on the command line (R1=m,n,x,y …)."""

from __future__ import annotations

import argparse
import re

import msgspec

from roomsense.agents.runtime import UsageError, read_tag_map
from roomsense.protocol.estimators import ESTIMATORS, NoFix, solve
from roomsense.protocol.messages import CarpetCell, Pose, TagRead

from .command import Command, add_deployment_flag, deployment_of

_CELL = re.compile(r"^\s*(-?\d+)\s*,\s*(-?\d+)\s*,\s*(-?\d+)\s*,\s*(-?\d+)\s*$")


def parse_read(item: str) -> TagRead:
    """``READER=m,n,x,y`` (a carpet cell) or ``READER=uid:HEX`` (resolved through the tag map)."""
    reader, sep, value = item.partition("=")
    reader = reader.strip()
    if not sep or not reader or not value.strip():
        raise UsageError(f"read {item!r}: expected READER=m,n,x,y (e.g. R1=2,1,2,11) or READER=uid:HEX")
    if value.lower().startswith("uid:"):
        uid = value[4:].strip()
        if not uid:
            raise UsageError(f"read {item!r}: empty UID")
        return TagRead(reader=reader, time=0.0, uid=uid)
    match = _CELL.match(value)
    if match is None:
        raise UsageError(f"read {item!r}: {value!r} is not four integers m,n,x,y")
    m, n, x, y = (int(v) for v in match.groups())
    return TagRead(reader=reader, time=0.0, cell=CarpetCell(m, n, x, y))


def _configure(parser: argparse.ArgumentParser) -> None:
    add_deployment_flag(parser)
    parser.add_argument("--object", "-o", help="the object's id (default: the deployment's first object)")
    parser.add_argument("--estimator", choices=ESTIMATORS, default="rigid", help="pose estimator (default: rigid)")
    parser.add_argument("--tolerance", type=float, metavar="CM", help="rigid fit's residual tolerance in cm")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("reads", nargs="+", metavar="READER=m,n,x,y", help="one read per reader (or READER=uid:HEX)")


def _run(args: argparse.Namespace) -> int:
    reads = [parse_read(item) for item in args.reads]
    deployment = deployment_of(args)
    if args.object:
        obj = deployment.object(args.object)
    elif deployment.objects:
        obj = deployment.objects[0]
    else:
        raise UsageError(f"deployment {args.deployment} has no objects")
    carpet = deployment.carpet(obj.carpet)
    needs_map = any(read.cell is None for read in reads)
    result = solve(
        obj,
        carpet,
        reads,
        estimator=args.estimator,
        tag_map=read_tag_map(deployment) if needs_map else None,
        tolerance=args.tolerance,
    )
    if isinstance(result, NoFix):
        if args.json:
            print(msgspec.json.encode({"fix": False, "reason": result.reason, "quality": result.flags}).decode())
        else:
            print(f"no fix: {result.reason}" + (f" ({', '.join(result.flags)})" if result.flags else ""))
        return 1
    if args.json:
        print(msgspec.json.encode(_as_json(result)).decode())
    else:
        print(_as_text(result))
    return 0


def _as_json(pose: Pose) -> dict[str, object]:
    return {
        "fix": True,
        "object": pose.object,
        "estimator": pose.estimator,
        "x": pose.x,
        "y": pose.y,
        "heading": pose.heading,
        "sigma_xy": pose.sigma_xy,
        "sigma_heading": pose.sigma_heading,
        "readers": pose.readers,
        "quality": pose.quality,
    }


def _as_text(pose: Pose) -> str:
    heading = "unknown" if pose.heading is None else f"{pose.heading:.2f}°"
    sigma_h = "" if pose.sigma_heading is None else f" ±{pose.sigma_heading:.2f}°"
    lines = [
        f"{pose.object} ({pose.estimator}): x={pose.x:.3f} cm  y={pose.y:.3f} cm  heading={heading}",
        f"  sigma: ±{pose.sigma_xy:.2f} cm{sigma_h}   readers: {', '.join(pose.readers)}",
    ]
    if pose.quality:
        lines.append(f"  quality: {', '.join(pose.quality)}")
    return "\n".join(lines)


COMMANDS = [
    Command(
        path=("pose",),
        help="compute an object's pose from reads given as READER=m,n,x,y",
        configure=_configure,
        run=_run,
    )
]
