"""Reader drivers: parser throughput and scan latency against the simulated devices.

1. Parsers (pure): frames per second of the RDM6300 and FEIG incremental parsers on a clean stream
   and on one with 10 % corrupted frames, fed in 64-byte chunks.
2. Scans: ``scan()`` latency of each driver against its simulated device on a pty and on
   ``socket://`` (RDM6300: with frames already buffered, i.e. the driver's own cost). The devices
   run in a child process (started with ``spawn``) so they do not share the driver's interpreter.
   FEIG scans are measured with the UID → cell cache on (one Inventory) and off (Inventory + Read
   Multiple Blocks). ptys and loopback TCP have no baud pacing, so the table also prints each
   exchange's time on a real serial line for comparison.

Medians of repeated runs are printed with ratios measured side by side in the same run.

    .venv/bin/python bench/readers.py [--scans 300]
    .venv/bin/python bench/readers.py --quick     # 2000-frame streams, 20 scans per driver
"""

from __future__ import annotations

import argparse
import multiprocessing
import statistics
import tempfile
import time
from pathlib import Path

EM_UID = "1A62E3086C"
ISO_UID = "E007000012345678"


# ---------------------------------------------------------------- parsers


def rdm_stream(frames: int, fault_every: int = 0) -> bytes:
    from roomsense.protocol.frames import rdm6300 as rdm

    good = rdm.encode(EM_UID)
    bad = rdm.encode(EM_UID, checksum_value=0)
    return b"".join(bad if fault_every and i % fault_every == 0 else good for i in range(frames))


def feig_stream(frames: int, fault_every: int = 0) -> bytes:
    from roomsense.protocol.frames.feig_iso import InventoryRecord, inventory_response

    good = inventory_response(0, [InventoryRecord(bytes.fromhex(ISO_UID))])
    bad = good[:-1] + bytes([good[-1] ^ 0xFF])
    return b"".join(bad if fault_every and i % fault_every == 0 else good for i in range(frames))


def parse_rates(make_parser, streams: list[bytes], repeats: int = 9) -> list[float]:  # type: ignore[no-untyped-def]
    """Median good frames per second of each stream, runs interleaved so machine noise hits all alike."""
    rates: list[list[float]] = [[] for _ in streams]
    for _ in range(repeats):
        for index, stream in enumerate(streams):
            parser = make_parser()
            start = time.perf_counter()
            for i in range(0, len(stream), 64):
                parser.feed(stream[i : i + 64])
            elapsed = time.perf_counter() - start
            rates[index].append(parser.counts.frames / elapsed)
    return [statistics.median(r) for r in rates]


def bench_parsers(frames: int = 20_000, repeats: int = 9) -> None:
    from roomsense.protocol.frames.feig import FeigFrameParser
    from roomsense.protocol.frames.rdm6300 import Rdm6300Parser

    print("parser                     clean frames/s   10% bad frames/s   ratio bad/clean")
    for name, make, stream in (
        ("rdm6300", Rdm6300Parser, rdm_stream),
        ("feig (addr+cmd filter)", lambda: FeigFrameParser(command=0xB0, min_length=6), feig_stream),
    ):
        clean, faulty = parse_rates(make, [stream(frames), stream(frames, fault_every=10)], repeats)
        print(f"{name:<26} {clean:>14,.0f}   {faulty:>16,.0f}   {faulty / clean:>15.2f}")


# ---------------------------------------------------------------- scans


def serve_devices(link_dir: str, ready: multiprocessing.Queue, stop: multiprocessing.Event) -> None:  # type: ignore[type-arg]
    """Child process: an RDM6300 and a FEIG device on a pty and on TCP each, until ``stop``."""
    from roomsense.agents.readers.simdevice import FeigDevice, Rdm6300Device, SimTag
    from roomsense.agents.runtime.devices.transport import PtyTransport, TcpTransport
    from roomsense.protocol.messages import CarpetCell

    devices = {
        "rdm6300 pty": Rdm6300Device(PtyTransport(Path(link_dir) / "rdm"), interval=0.002),
        "rdm6300 tcp": Rdm6300Device(TcpTransport(), interval=0.002),
        "feig pty": FeigDevice(PtyTransport(Path(link_dir) / "feig")),
        "feig tcp": FeigDevice(TcpTransport()),
    }
    for name, device in devices.items():
        device.start()
        device.show(SimTag(EM_UID) if name.startswith("rdm") else SimTag(ISO_UID, CarpetCell(2, 1, 2, 11)))
    ready.put({name: device.url for name, device in devices.items()})
    stop.wait()
    for device in devices.values():
        device.stop()


def spec_for(name: str, url: str, cache: bool = True) -> str:
    driver = name.split()[0]
    target = url if "://" in url else f"//{url}"
    options = [] if driver == "rdm6300" else ["parity=N" if "://" not in url else "", f"cache={int(cache)}"]
    query = "&".join(option for option in options if option)
    return f"{driver}:{target}" + (f"?{query}" if query else "")


def scan_latencies(spec: str, scans: int, *, buffered: bool) -> tuple[float, float, int]:
    """Median and p90 of ``scan()`` in ms, and how many scans read nothing.

    ``buffered``: wait 15 ms before each timed scan so a push reader's frames are already in the port
    (the scan then costs draining and parsing, not waiting for the device's next frame).
    """
    from roomsense.agents.runtime.devices import DeviceContext, open_reader

    with open_reader(spec, DeviceContext(name="B1")) as reader:
        for _ in range(10):
            reader.scan(0.5)
        times = []
        misses = 0
        for _ in range(scans):
            if buffered:
                time.sleep(0.015)
            start = time.perf_counter()
            read = reader.scan(0.5)
            times.append(time.perf_counter() - start)
            misses += read is None
    times.sort()
    return statistics.median(times) * 1000, times[int(len(times) * 0.9)] * 1000, misses


def wire_ms(*frame_lengths: int, baud: int = 38400, bits_per_byte: int = 11) -> float:
    return sum(frame_lengths) * bits_per_byte / baud * 1000


def bench_scans(scans: int) -> None:
    context = multiprocessing.get_context("spawn")
    ready = context.Queue()
    stop = context.Event()
    with tempfile.TemporaryDirectory() as link_dir:
        child = context.Process(target=serve_devices, args=(link_dir, ready, stop), daemon=True)
        child.start()
        try:
            urls = ready.get(timeout=30)
            print()
            print("scan                              median ms    p90 ms   misses   time on a real line, ms")
            medians: dict[str, float] = {}
            for name, url in urls.items():
                variants = [("", True)] if name.startswith("rdm") else [(" cached", True), (" uncached", False)]
                for suffix, cache in variants:
                    median, p90, misses = scan_latencies(
                        spec_for(name, url, cache), scans, buffered=name.startswith("rdm")
                    )
                    label = name + suffix
                    medians[label] = median
                    if name.startswith("rdm"):
                        line = f"{wire_ms(14, baud=9600, bits_per_byte=10):.1f} per frame (9600 8N1)"
                    elif cache:
                        line = f"{wire_ms(7, 17):.1f} (inventory, 38400 8E1)"
                    else:
                        line = f"{wire_ms(7, 17, 17, 13):.1f} (inventory + read blocks, 38400 8E1)"
                    print(f"{label:<32} {median:>9.3f} {p90:>9.3f} {misses:>8}   {line}")
            print()
            for transport in ("pty", "tcp"):
                ratio = medians[f"feig {transport} uncached"] / medians[f"feig {transport} cached"]
                print(f"feig {transport}: uncached / cached scan = {ratio:.2f}")
        finally:
            stop.set()
            child.join(10)


def bench_deadline(scans: int) -> None:
    """How close an empty scan ends to its timeout (the object agent's cycle waits exactly that long)."""
    from roomsense.agents.runtime.devices import DeviceContext, open_reader

    print()
    print("empty scan (no tag)             timeout ms   median ms   max ms   median / timeout")
    for timeout in (0.005, 0.02, 0.05):
        with open_reader("rdm6300:loop://", DeviceContext(name="B1")) as reader:
            times = []
            for _ in range(scans // 5):
                start = time.perf_counter()
                reader.scan(timeout)
                times.append(time.perf_counter() - start)
        median = statistics.median(times)
        print(
            f"rdm6300 loop://                 {timeout * 1000:>10.0f} {median * 1000:>11.2f} {max(times) * 1000:>8.2f}"
            f"   {median / timeout:>16.3f}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=300, help="scans per driver and transport")
    parser.add_argument("--quick", action="store_true", help="2000-frame streams parsed 3 times, 20 scans")
    args = parser.parse_args()
    if args.quick:
        args.scans = 20
    bench_parsers(*((2000, 3) if args.quick else ()))
    bench_scans(args.scans)
    bench_deadline(args.scans)


if __name__ == "__main__":
    main()
