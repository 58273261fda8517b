"""The cost of the secure profile: a pose's latency from publisher to subscriber through a router, TLS with
user/password and access control against plain TCP, side by side in one run.

Two routers run in this process: an open one on ``tcp/127.0.5.1`` and a secure one made by
:func:`roomsense.agents.runtime.credentials.secure_building` on ``tls/127.0.6.1`` (TLS only, every session
authenticated, the building's access-control rules). On each, an object's session publishes its poses with a
declared publisher and an app's session subscribes; the samples alternate between the two routers (each
first every other round), so both see the same load. Each payload is a real pose's JSON, its send time
(``perf_counter_ns``) in the sample's attachment.

    python bench/secure.py            # 4000 samples per path at 200 Hz
    python bench/secure.py --quick    # 300 samples per path
"""

from __future__ import annotations

import argparse
import json
import socket
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import msgspec
import zenoh

from roomsense.agents.runtime import open_router
from roomsense.agents.runtime.credentials import secure_building
from roomsense.protocol.messages import Pose

CART = """readers = [
  { id = "R1", offset = [20.5, -23.5] }, { id = "R2", offset = [-20.5, -23.5] },
  { id = "R3", offset = [-20.5, 23.5] }, { id = "R4", offset = [20.5, 23.5] },
]"""


def free_port(host: str) -> int:
    with socket.socket() as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


def building(port: int, objects: int) -> str:
    entries = "".join(f'\n[[rooms.objects]]\nid = "obj-{i}"\na = 49.0\nb = 55.0\n{CART}\n' for i in range(objects))
    return f"""
site = "bench"
[zenoh]
connect = ["tls/127.0.6.1:{port}"]
router_listen = []
[kqml]
enabled = false
[[rooms]]
id = "hall"
router_listen = ["tls/127.0.6.1:{port}"]
[rooms.kqml]
enabled = false
[[rooms.carpets]]
id = "main"
pad_width = 60.0
pad_height = 60.0
tag_width = 8.5
tag_height = 5.5
pads_m = 5
pads_n = 3
columns = 7
rows = 11
{entries}"""


def plain(mode: str, endpoint: str) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints" if mode == "router" else "connect/endpoints", json.dumps([endpoint]))
    return conf


class Route:
    """One publisher → router → subscriber path and the latencies it measured (µs)."""

    def __init__(self, name: str, publisher: zenoh.Session, subscriber: zenoh.Session, key: str) -> None:
        self.name = name
        self.latencies: list[float] = []
        self.received = threading.Event()
        self._subscriber = subscriber.declare_subscriber(key, self._on_sample)
        self._publisher = publisher.declare_publisher(key, express=True)
        self._session = publisher

    def _on_sample(self, sample: zenoh.Sample) -> None:
        sent = int(bytes(sample.attachment.to_bytes()).decode()) if sample.attachment is not None else 0
        self.latencies.append((time.perf_counter_ns() - sent) / 1000.0)
        self.received.set()

    def send(self, payload: bytes) -> None:
        self._publisher.put(
            payload, attachment=str(time.perf_counter_ns()).encode(), timestamp=self._session.new_timestamp()
        )

    def ready(self, payload: bytes, timeout: float = 10.0) -> bool:
        """Put until the first sample arrives (the route takes a moment), then forget the warm-up."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.send(payload)
            if self.received.wait(0.05):
                time.sleep(0.2)
                self.latencies.clear()
                return True
        return False


def summary(values: list[float]) -> dict[str, float]:
    ordered = sorted(values)
    return {
        "n": len(ordered),
        "p50_us": round(statistics.median(ordered), 1),
        "p99_us": round(ordered[min(len(ordered) - 1, int(len(ordered) * 0.99))], 1),
        "mean_us": round(statistics.fmean(ordered), 1),
    }


def measure(samples: int, hz: float, objects: int) -> dict[str, object]:
    with tempfile.TemporaryDirectory(prefix="roomsense-secure-bench-") as folder:
        return measure_in(Path(folder), samples, hz, objects)


def measure_in(folder: Path, samples: int, hz: float, objects: int) -> dict[str, object]:
    """:func:`measure` with the secure building (its credentials) written to ``folder``."""
    port = free_port("127.0.6.1")
    setup = secure_building(folder, building(port, objects))
    hall = setup.deployment("hall")
    plain_endpoint = f"tcp/127.0.5.1:{free_port('127.0.5.1')}"
    pose = msgspec.json.encode(
        Pose(object="obj-0", seq=1, time=time.time(), x=42.75, y=35.6, heading=90.0, sigma_xy=2.0,
             sigma_heading=1.0, readers=("R1", "R2", "R3", "R4"), estimator="rigid")
    )  # fmt: skip
    with (
        zenoh.open(plain("router", plain_endpoint)) as _open_router,
        open_router(hall) as _secure_router,
        zenoh.open(plain("client", plain_endpoint)) as open_pub,
        zenoh.open(plain("client", plain_endpoint)) as open_sub,
        zenoh.open(setup.session_config("hall", "object", "obj-0")) as secure_pub,
        zenoh.open(setup.session_config("hall")) as secure_sub,
    ):
        key = "bench/hall/objects/obj-0/pose"
        paths = [Route("tcp", open_pub, open_sub, key), Route("tls+acl", secure_pub, secure_sub, key)]
        for path in paths:
            if not path.ready(pose):
                raise SystemExit(f"no sample came through the {path.name} path")
        period = 1.0 / hz
        next_at = time.perf_counter()
        for n in range(samples):
            for path in paths if n % 2 else paths[::-1]:  # each path goes first every other round
                path.send(pose)
            next_at += period
            time.sleep(max(0.0, next_at - time.perf_counter()))
        time.sleep(0.5)
        results = {path.name: summary(path.latencies) for path in paths}
    tcp, tls = results["tcp"], results["tls+acl"]
    return {
        "samples_per_path": samples,
        "hz": hz,
        "payload_bytes": len(pose),
        "acl_identities": objects + 8,
        **results,
        "ratio_p50": round(tls["p50_us"] / tcp["p50_us"], 2),
        "ratio_p99": round(tls["p99_us"] / tcp["p99_us"], 2),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--samples", type=int, default=4000)
    parser.add_argument("--hz", type=float, default=200.0)
    parser.add_argument("--objects", type=int, default=50, help="objects in the secure building (ACL size)")
    parser.add_argument("--quick", action="store_true", help="300 samples per path")
    args = parser.parse_args(argv)
    result = measure(300 if args.quick else args.samples, args.hz, args.objects)
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
