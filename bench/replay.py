"""The replayer's figures: its timing error against the recording at 1x, and its throughput at full speed.

Run by hand: ``.venv/bin/python bench/replay.py``; ``--quick`` runs the same code at small sizes in a few
seconds (the test suite does, so the benchmark cannot break unnoticed; its figures mean little).

Everything is real: an in-process Zenoh router on loopback, ``roomsense replay`` as a child process
reading a recording from disk, and a subscriber in this process.

* **timing**: a recording replayed at 1x; each replayed sample's timestamp (when the replayer put it) and
  its arrival at the subscriber (its wall clock) are set against its recorded time, each relative to the
  median offset between the two, so the figure is the spread of the spacing, not the constant latency. Two recordings:
  the shipped ``test1.jsonl`` (the paper's route 1, one object) and a dense room of 20 objects at 10 Hz.
  The replayer's own figure (its put against the instant it was due) is printed beside it, and so is how
  late a plain process sleeping to instants 5 ms apart woke meanwhile: the machine's own floor.
* **throughput**: 200,000 recorded poses of 100 objects replayed with ``--speed max`` to a subscriber, five
  times: the replayer's rate (its own count over its own time: reading the file, retiming, puts), median
  and range. The subscriber's channel holds the samples while the replay runs and they are counted after
  it (every one must arrive), so no Python subscriber shares the two cores with the replayer meanwhile.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import zenoh

from roomsense.protocol import codec
from roomsense.protocol.messages import Pose
from roomsense.protocol.recording import FORMAT, VERSION, End, Header, encode_record, sample_record

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "deployments" / "smart-room" / "recordings" / "test1.jsonl"
ZID = "0123456789abcdef0123456789abcdef"


def free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def config(mode: str, endpoint: str) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/delay", "0")
    conf.insert_json5("listen/endpoints" if mode == "router" else "connect/endpoints", json.dumps([endpoint]))
    return conf


def deployment(folder: Path, endpoint: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "deployment.toml").write_text(
        f'site = "lab"\nroom = "smart-room"\n[zenoh]\nmode = "client"\nconnect = ["{endpoint}"]\n'
        "[kqml]\nenabled = false\n"
    )
    return folder


def synthetic(path: Path, *, objects: int, hz: float, seconds: float | None = None, samples: int | None = None) -> int:
    """A recording of ``objects`` objects publishing poses at ``hz`` each, for ``seconds`` or ``samples`` in all."""
    start = time.time() - 3600.0
    header = Header(
        format=FORMAT, version=VERSION, site="lab", room="smart-room", prefix="lab/smart-room",
        keys="lab/smart-room/**", start=start,
    )  # fmt: skip
    total = samples if samples is not None else int((seconds or 0.0) * hz * objects)
    lines = [encode_record(header)]
    step = 1.0 / (hz * objects)
    for i in range(total):
        t = start + 0.5 + i * step
        hlc = f"{int(t * 2**32)}/{ZID}"
        object_id = f"obj-{i % objects}"
        pose = Pose(
            object=object_id, seq=1_700_000_000_000 + i // objects, time=t, x=10.0 + (i % 300), y=50.0,
            heading=90.0, sigma_xy=2.0, sigma_heading=1.5, readers=("R1", "R2", "R3", "R4"), estimator="rigid",
            hlc=hlc, room="smart-room",
        )  # fmt: skip
        key = f"lab/smart-room/objects/{object_id}/pose"
        lines.append(
            encode_record(
                sample_record(t, key, codec.encode(pose), encoding="application/json;roomsense/pose", hlc=hlc)
            )
        )
    lines.append(encode_record(End(time=start + 1.0 + total * step, samples=total, tokens=0)))
    path.write_bytes(b"".join(lines))
    return total


def recorded_times(path: Path) -> list[float]:
    from roomsense.protocol.recording import RecordingReader, Sample

    with path.open("rb") as file:
        return [r.time for r in RecordingReader(str(path)).records(file) if isinstance(r, Sample)]


class Arrivals:
    """Every sample under a key expression: its wall-clock arrival and its timestamp's time (when it was put)."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.times: list[float] = []
        self.stamps: list[float] = []
        clock = time.time

        def on_sample(sample: zenoh.Sample) -> None:
            self.times.append(clock())
            stamp = sample.timestamp
            self.stamps.append(0.0 if stamp is None else stamp.get_time_as_ntp64().as_secs_f64())

        self.subscriber = session.declare_subscriber(key, on_sample)


def spread(observed: list[float], expected: list[float]) -> list[float]:
    """|observed - expected| in ms, both relative to their first, less the median offset (the constant delay)."""
    origin = expected[0]
    offsets = sorted(o - (e - origin) for o, e in zip(observed, expected, strict=True))
    median = offsets[len(offsets) // 2]
    return [abs(o - (e - origin) - median) * 1000.0 for o, e in zip(observed, expected, strict=True)]


class Queued:
    """Samples under a key expression queued by Zenoh in a channel, taken out only when asked.

    While the replay runs, nothing in this process touches a sample: the replayer's rate is not held back
    by a Python subscriber sharing the machine's two cores. :meth:`count` takes them out afterwards.
    """

    def __init__(self, session: zenoh.Session, key: str, capacity: int) -> None:
        self.subscriber = session.declare_subscriber(key, zenoh.handlers.FifoChannel(capacity))
        self.taken = 0

    def count(self, expected: int, timeout: float) -> int:
        deadline = time.monotonic() + timeout
        try_recv = self.subscriber.try_recv
        while self.taken < expected and time.monotonic() < deadline:
            if try_recv() is None:
                time.sleep(0.01)
            else:
                self.taken += 1
        self.subscriber.undeclare()
        return self.taken


def replay(folder: Path, recording: Path, prefix: str, *extra: str) -> str:
    command = [
        sys.executable,
        "-m",
        "roomsense.agents",
        "replay",
        str(recording),
        "-d",
        str(folder),
        "--prefix",
        prefix,
    ]
    done = subprocess.run([*command, *extra], capture_output=True, text=True, timeout=900)
    if done.returncode != 0:
        raise SystemExit(f"roomsense replay failed ({done.returncode}):\n{done.stdout}\n{done.stderr}")
    return next(line for line in done.stdout.splitlines() if "samples of" in line)


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, int(q * len(ordered) + 0.5) - 1))] if ordered else 0.0


def wait_until(predicate: object, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not predicate():  # type: ignore[operator]
        time.sleep(0.01)


CONTROL = """
import sys, time
period, until = float(sys.argv[1]), time.monotonic() + float(sys.argv[2])
late, due = [], time.monotonic()
while due < until:
    due += period
    delay = due - time.monotonic()
    if delay > 0:
        time.sleep(delay)
    late.append((time.monotonic() - due) * 1000.0)
late.sort()
print(f"{late[len(late) // 2]:.3f} {late[min(len(late) - 1, int(len(late) * 0.99))]:.3f}")
"""
"""A plain process sleeping to instants ``period`` apart: how late the machine wakes anyone, at the same time."""


def timing(session: zenoh.Session, folder: Path, recording: Path, label: str, prefix: str) -> None:
    expected = recorded_times(recording)
    arrivals = Arrivals(session, f"{prefix}/**")
    span = expected[-1] - expected[0]
    control = subprocess.Popen(
        [sys.executable, "-c", CONTROL, "0.005", f"{span + 5.0:.1f}"], stdout=subprocess.PIPE, text=True
    )
    summary = replay(folder, recording, prefix)
    control_p50, control_p99 = (control.communicate(timeout=span + 60.0)[0] or "0 0").split()
    wait_until(lambda: len(arrivals.times) >= len(expected), 10.0)
    arrivals.subscriber.undeclare()
    got = arrivals.times
    if len(got) != len(expected):
        raise SystemExit(f"{label}: {len(got)} of {len(expected)} samples arrived")
    origin = expected[0]
    errors = spread(got, expected)
    stamped = spread(arrivals.stamps, expected)
    own = re.search(r"p50 ([\d.]+) ms, p99 ([\d.]+) ms, max ([\d.]+) ms", summary)
    own_text = f"; replayer's own put vs due p50/p99 {own.group(1)}/{own.group(2)} ms" if own else ""
    print(
        f"timing at 1x, {label}: {len(got)} samples over {expected[-1] - origin:.1f} s; replayed timestamps vs"
        f" recording |error| p50 {percentile(stamped, 0.5):.3f} ms, p99 {percentile(stamped, 0.99):.3f} ms, max"
        f" {max(stamped):.3f} ms; arrival vs recording p50 {percentile(errors, 0.5):.3f} ms, p99"
        f" {percentile(errors, 0.99):.3f} ms, max {max(errors):.3f} ms{own_text}; a plain process sleeping to"
        f" instants 5 ms apart meanwhile woke late by p50/p99 {control_p50}/{control_p99} ms",
        flush=True,
    )


def throughput(session: zenoh.Session, folder: Path, recording: Path, total: int, prefix: str, runs: int) -> None:
    """``runs`` replays at full speed to a subscriber; the median of the replayer's rates and their range."""
    rates: list[float] = []
    for run in range(runs):
        queued = Queued(session, f"{prefix}-{run}/**", total + 1000)
        summary = replay(folder, recording, f"{prefix}-{run}", "--speed", "max")
        arrived = queued.count(total, 30.0)
        if arrived != total:
            raise SystemExit(f"throughput: {arrived} of {total} samples arrived")
        rate = re.search(r"\(1 pass, (\d+) samples/s\)", summary)
        if rate is None:
            raise SystemExit(f"no rate in the replayer's summary: {summary}")
        rates.append(float(rate.group(1)))
    rates.sort()
    print(
        f"throughput at full speed, {total:,} poses of 100 objects from a {recording.stat().st_size / 1e6:.0f} MB"
        f" file to a subscriber, median of {runs}: {rates[len(rates) // 2]:,.0f} samples/s"
        f" ({rates[0]:,.0f}-{rates[-1]:,.0f}), every sample arrived",
        flush=True,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, a few seconds")
    parser.add_argument("--only", choices=("timing", "throughput"), help="measure only this")
    args = parser.parse_args()
    load = ", ".join(f"{value:.1f}" for value in os.getloadavg())
    print(f"{os.cpu_count()} cores, load average {load} (the figures are only as quiet as the machine)", flush=True)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with tempfile.TemporaryDirectory() as temp, zenoh.open(config("router", endpoint)):
        folder = deployment(Path(temp) / "room", endpoint)
        with zenoh.open(config("client", endpoint)) as session:
            dense = Path(temp) / "dense.jsonl"
            if args.quick:
                synthetic(dense, objects=20, hz=10.0, seconds=2.0)
                timing(session, folder, dense, "20 objects at 10 Hz", "lab/timing-dense")
                big = Path(temp) / "big.jsonl"
                total = synthetic(big, objects=100, hz=10.0, samples=20_000)
                throughput(session, folder, big, total, "lab/throughput", 1)
                return
            if args.only != "throughput":
                timing(session, folder, SHIPPED, "the shipped test1.jsonl", "lab/timing-route")
                synthetic(dense, objects=20, hz=10.0, seconds=30.0)
                timing(session, folder, dense, "20 objects at 10 Hz", "lab/timing-dense")
            if args.only != "timing":
                big = Path(temp) / "big.jsonl"
                total = synthetic(big, objects=100, hz=10.0, samples=200_000)
                throughput(session, folder, big, total, "lab/throughput", 5)


if __name__ == "__main__":
    main()
