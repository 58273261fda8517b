"""roomsense's bus against MQTT: the same JSON pose stream through Mosquitto, raw Zenoh and roomsense's own path.

    .venv/bin/python bench/bus.py                    # 1,000/s, 10,000/s and as fast as possible, 6 s each
    .venv/bin/python bench/bus.py --rates 1000 --seconds 10 --repeat 3
    .venv/bin/python bench/bus.py --quick            # short runs at 1,000/s and full speed

One publisher process and one subscriber process on loopback per run, 100 objects (one key each):

* ``mosquitto``: Mosquitto (started by this script on a free port when the ``mosquitto`` binary is found;
  ``apt-get install mosquitto`` otherwise, and the row is skipped) with paho-mqtt clients, QoS 0;
* ``zenoh``: a Zenoh router in this process, a declared publisher per key putting the pose's JSON, a
  callback subscriber: the raw path under roomsense;
* ``roomsense``: real object agents (bench/pipeline.py's: the estimator, the event detector, the
  ObjectAgent publishing the pose with its HLC stamp) to a subscriber on the same router.

Every sample carries its send time; latency is its arrival minus that. For the roomsense path it is the
pose's ``time``, the scan's stamp taken once the simulated readers have been read (bench/pipeline.py
stamps before, to include the reading): so the row is what roomsense adds to the bus, estimation, events
and encoding included. A rate is paced on a monotonic clock with the
100 objects' sends spread over each period; "max" sends as fast as the publisher can. The first
``--warmup`` seconds are discarded. Loss is 1 - received / sent. The machine is shared: read the ratios
of one run, and repeat.
"""

from __future__ import annotations

import argparse
import importlib.util
import multiprocessing as mp
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import msgspec
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from pipeline import DEPLOYMENT, bench_objects, free_port, subscriber

OBJECTS = 100
PREFIX = "lab/smart-room"
MAX_RATE = 0.0
"""The rate that means "as fast as the publisher can"."""


class _Stamped(msgspec.Struct):
    time: float


def pose_payloads(count: int) -> list[tuple[str, dict]]:
    """A pose of the smart room's shape (≈400 bytes of JSON) per object: its key and its fields."""
    return [
        (
            f"{PREFIX}/objects/w00-{i:04d}/pose",
            {
                "object": f"w00-{i:04d}",
                "seq": 0,
                "time": 0.0,
                "hlc": "7a1c2e3d4f5a6b7c8d9e0f1a2b3c4d5e/1797350000.000000000",
                "x": 120.0 + i,
                "y": 80.0,
                "heading": 90.0,
                "sigma_xy": 1.2,
                "sigma_heading": 1.8,
                "carpet": "main",
                "reads": 4,
                "readers": ["R1", "R2", "R3", "R4"],
                "estimator": "rigid",
                "fix": "full",
                "residual_cm": 0.42,
                "kind": "pose",
                "room": "",
            },
        )
        for i in range(count)
    ]


def paced(rate: float, seconds: float, send) -> int:  # type: ignore[no-untyped-def]
    """Call ``send(i)`` at ``rate`` per second (0: as fast as possible) for ``seconds``; the number sent."""
    start = time.monotonic()
    end = start + seconds
    sent = 0
    period = 0.0 if rate == MAX_RATE else 1.0 / rate
    while True:
        now = time.monotonic()
        if now >= end:
            return sent
        if period:
            due = start + sent * period
            if due - now > 0.0002:
                time.sleep(due - now)
        send(sent)
        sent += 1


def _latencies(arrivals: list[float], payloads: list[bytes], warmup_s: float) -> np.ndarray:
    decoder = msgspec.json.Decoder(_Stamped)
    first = arrivals[0] if arrivals else 0.0
    return np.array(
        [a - decoder.decode(p).time for a, p in zip(arrivals, payloads, strict=True) if a - first >= warmup_s],
        dtype=np.float64,
    )


# ---------------------------------------------------------------- raw zenoh


def _link(endpoint: str, peer: bool, *, listening: bool) -> dict[str, object]:
    """A client of the router on ``endpoint``; or (``peer``) a peer that listens there or connects to it straight."""
    if not peer:
        return {"connect": [endpoint]}
    return {"mode": "peer", "listen": [endpoint]} if listening else {"mode": "peer", "connect": [endpoint]}


def zenoh_publisher(endpoint: str, rate: float, seconds: float, start, ready, results, peer: bool = False) -> None:  # type: ignore[no-untyped-def]
    import zenoh

    from roomsense.agents.runtime import open_session

    encoder = msgspec.json.Encoder()
    poses = pose_payloads(OBJECTS)
    with open_session(**_link(endpoint, peer, listening=False)) as session:
        publishers = [
            session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK) for key, _ in poses
        ]
        ready.put("publisher")
        start.wait()

        def send(i: int) -> None:
            index = i % OBJECTS
            fields = poses[index][1]
            fields["seq"] = i
            fields["time"] = time.time()
            publishers[index].put(encoder.encode(fields))

        sent = paced(rate, seconds, send)
        for pub in publishers:
            pub.undeclare()
    results.put(("publisher", sent))


def zenoh_subscriber(endpoint: str, warmup_s: float, stop, ready, results, peer: bool = False) -> None:  # type: ignore[no-untyped-def]
    from roomsense.agents.runtime import open_session

    arrivals: list[float] = []
    payloads: list[bytes] = []
    now = time.time

    def on_sample(sample) -> None:  # type: ignore[no-untyped-def]
        arrivals.append(now())
        payloads.append(sample.payload.to_bytes())

    with open_session(**_link(endpoint, peer, listening=True)) as session:
        sub = session.declare_subscriber(f"{PREFIX}/objects/*/pose", on_sample)
        ready.put("subscriber")
        stop.wait()
        sub.undeclare()
    results.put(("subscriber", len(arrivals), _latencies(arrivals, payloads, warmup_s)))


# ---------------------------------------------------------------- roomsense's own path


def roomsense_publisher(endpoint: str, rate: float, seconds: float, start, ready, results, peer: bool = False) -> None:  # type: ignore[no-untyped-def]
    """Object agents as ``roomsense agent object`` runs them: scan, estimate, publish, in turn at ``rate``."""
    from roomsense.agents.object.agent import ObjectAgent
    from roomsense.agents.object.estimation import make_estimator
    from roomsense.agents.runtime import load_deployment, open_session, stamp
    from roomsense.agents.sim.motion import SimulatedObject
    from roomsense.protocol.messages import Scan

    deployment = load_deployment(DEPLOYMENT)
    objects = bench_objects(deployment, 0, OBJECTS)
    deployment = msgspec.structs.replace(deployment, objects=tuple(objects))
    with open_session(deployment, **_link(endpoint, peer, listening=False)) as session:
        agents = [
            (
                ObjectAgent(deployment, obj, make_estimator(deployment, obj, "rigid"), keepalive_s=0.0).start(session),
                SimulatedObject(deployment, obj),
            )
            for obj in objects
        ]
        ready.put("publisher")
        start.wait()

        def send(i: int) -> None:
            agent, simulated = agents[i % OBJECTS]
            reads = tuple(simulated.scan())  # the simulator's reading stands for the readers': not timed
            unix, _hlc, timestamp = stamp(session)
            agent.process(Scan(object=agent.object_id, seq=i, time=unix, reads=reads), timestamp)

        sent = paced(rate, seconds, send)
        for agent, _simulated in agents:
            agent.close()
    results.put(("publisher", sent))


# ---------------------------------------------------------------- mosquitto


def mqtt_client(port: int):  # type: ignore[no-untyped-def]
    import paho.mqtt.client as mqtt

    client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2)
    client.connect("127.0.0.1", port)
    return client


def mqtt_publisher(port: int, rate: float, seconds: float, start, ready, results) -> None:  # type: ignore[no-untyped-def]
    encoder = msgspec.json.Encoder()
    poses = pose_payloads(OBJECTS)
    client = mqtt_client(port)
    client.loop_start()
    ready.put("publisher")
    start.wait()

    def send(i: int) -> None:
        topic, fields = poses[i % OBJECTS]
        fields["seq"] = i
        fields["time"] = time.time()
        client.publish(topic, encoder.encode(fields), qos=0)

    sent = paced(rate, seconds, send)
    time.sleep(0.2)  # the network loop sends what it holds
    client.loop_stop()
    client.disconnect()
    results.put(("publisher", sent))


def mqtt_subscriber(port: int, warmup_s: float, stop, ready, results) -> None:  # type: ignore[no-untyped-def]
    arrivals: list[float] = []
    payloads: list[bytes] = []
    now = time.time
    done: list[bool] = []

    def on_message(_client, _userdata, message) -> None:  # type: ignore[no-untyped-def]
        arrivals.append(now())
        payloads.append(message.payload)

    def on_subscribe(*_args) -> None:  # type: ignore[no-untyped-def]
        done.append(True)

    client = mqtt_client(port)
    client.on_message = on_message
    client.on_subscribe = on_subscribe
    client.subscribe(f"{PREFIX}/objects/+/pose", qos=0)
    client.loop_start()
    while not done:
        time.sleep(0.01)
    ready.put("subscriber")
    stop.wait()
    client.loop_stop()
    client.disconnect()
    results.put(("subscriber", len(arrivals), _latencies(arrivals, payloads, warmup_s)))


def start_mosquitto(folder: Path) -> tuple[subprocess.Popen[bytes], int] | None:
    binary = shutil.which("mosquitto") or ("/usr/sbin/mosquitto" if Path("/usr/sbin/mosquitto").exists() else None)
    if binary is None or importlib.util.find_spec("paho") is None:
        return None
    port = free_port()
    conf = folder / "mosquitto.conf"
    conf.write_text(f"listener {port} 127.0.0.1\nallow_anonymous true\npersistence false\nmax_queued_messages 100000\n")
    process = subprocess.Popen([binary, "-c", str(conf)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 10
    import socket

    while time.monotonic() < deadline:
        with socket.socket() as sock:
            if sock.connect_ex(("127.0.0.1", port)) == 0:
                return process, port
        time.sleep(0.05)
    process.kill()
    return None


# ---------------------------------------------------------------- one run


def measure(bus: str, rate: float, seconds: float, warmup_s: float, where) -> dict[str, float]:  # type: ignore[no-untyped-def]
    ctx = mp.get_context("spawn")
    start, stop = ctx.Event(), ctx.Event()
    ready, published, heard = ctx.Queue(), ctx.Queue(), ctx.Queue()
    if bus == "mosquitto":
        sub = ctx.Process(target=mqtt_subscriber, args=(where, warmup_s, stop, ready, heard))
        pub = ctx.Process(target=mqtt_publisher, args=(where, rate, seconds, start, ready, published))
    elif bus in ("zenoh", "zenoh-p2p"):
        peer = bus == "zenoh-p2p"
        sub = ctx.Process(target=zenoh_subscriber, args=(where, warmup_s, stop, ready, heard, peer))
        pub = ctx.Process(target=zenoh_publisher, args=(where, rate, seconds, start, ready, published, peer))
    elif bus == "roomsense-p2p":
        sub = ctx.Process(target=zenoh_subscriber, args=(where, warmup_s, stop, ready, heard, True))
        pub = ctx.Process(target=roomsense_publisher, args=(where, rate, seconds, start, ready, published, True))
    else:
        sub = ctx.Process(target=subscriber, args=(["w00"], where, PREFIX, warmup_s, stop, ready, heard))
        pub = ctx.Process(target=roomsense_publisher, args=(where, rate, seconds, start, ready, published))
    sub.start()
    pub.start()
    for _ in range(2):
        ready.get(timeout=120)
    time.sleep(0.5)
    start.set()
    _kind, sent = published.get(timeout=seconds + 120)
    time.sleep(0.5)  # the last samples arrive
    stop.set()
    subscriber_result = heard.get(timeout=120)
    received, latencies = subscriber_result[-2], subscriber_result[-1]
    pub.join(30)
    sub.join(30)
    lat = latencies * 1000.0 if len(latencies) else np.array([float("nan")])
    return {
        "sent": sent,
        "rate": sent / seconds,
        "loss": 1.0 - min(received, sent) / max(sent, 1),
        "p50": float(np.percentile(lat, 50)),
        "p99": float(np.percentile(lat, 99)),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--rates", default="1000,10000,max", help="messages per second, comma-separated; max: full speed"
    )
    parser.add_argument("--seconds", type=float, default=6.0, help="length of each run (default 6)")
    parser.add_argument("--warmup", type=float, default=1.0, help="seconds discarded at the start of a run")
    parser.add_argument("--repeat", type=int, default=1, help="runs per bus and rate, alternating; medians shown")
    parser.add_argument("--p2p", action="store_true", help="also peer to peer, no router (the lever of a direct link)")
    parser.add_argument("--quick", action="store_true", help="1,000/s and full speed, 1.5 s runs")
    args = parser.parse_args()
    if args.quick:
        args.rates, args.seconds, args.warmup, args.repeat = "1000,max", 1.5, 0.3, 1
    rates = [MAX_RATE if r == "max" else float(r) for r in args.rates.split(",")]
    print(
        f"# bus: {OBJECTS} objects' JSON poses, publisher and subscriber processes on loopback, {args.seconds:g} s runs"
    )
    print(f"# {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}, python {sys.version.split()[0]}")
    from roomsense.agents.runtime import open_router

    with tempfile.TemporaryDirectory() as folder:
        broker = start_mosquitto(Path(folder))
        if broker is None:
            print("# mosquitto not found: its rows are skipped (apt-get install mosquitto; pip install paho-mqtt)")
        buses = (["mosquitto"] if broker is not None else []) + ["zenoh", "roomsense"]
        if args.p2p:
            buses += ["zenoh-p2p", "roomsense-p2p"]
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        try:
            with open_router(listen=[endpoint]):
                header = f"{'rate':>7} {'bus':>13} {'sent/s':>8} {'loss %':>7} {'p50 ms':>7} {'p99 ms':>7}"
                print(f"{header} {'p50/zenoh':>9} {'p50/mqtt':>8}")
                for rate in rates:
                    runs: dict[str, list[dict[str, float]]] = {bus: [] for bus in buses}
                    for _ in range(args.repeat):
                        for bus in buses:
                            where = broker[1] if bus == "mosquitto" and broker else endpoint
                            if bus.endswith("-p2p"):  # no router: the subscriber listens, the publisher connects
                                where = f"tcp/127.0.0.1:{free_port()}"
                            runs[bus].append(measure(bus, rate, args.seconds, args.warmup, where))
                    rows = {bus: {k: statistics.median(r[k] for r in rs) for k in rs[0]} for bus, rs in runs.items()}
                    label = "max" if rate == MAX_RATE else f"{rate:g}"
                    for bus, row in rows.items():
                        vs_zenoh = row["p50"] / rows["zenoh"]["p50"]
                        vs_mqtt = row["p50"] / rows["mosquitto"]["p50"] if "mosquitto" in rows else float("nan")
                        print(
                            f"{label:>7} {bus:>13} {row['rate']:>8.0f} {100 * row['loss']:>7.2f} {row['p50']:>7.3f}"
                            f" {row['p99']:>7.3f} {vs_zenoh:>9.2f} {vs_mqtt:>8.2f}",
                            flush=True,
                        )
        finally:
            if broker is not None:
                broker[0].terminate()
                broker[0].wait(10)
    return 0


if __name__ == "__main__":
    sys.exit(main())
