"""The web page's speed: pose → pixel latency in a real browser, the page's frame time, and the stream's own latency.

Run by hand: ``.venv/bin/python bench/web.py [--objects 100] [--hz 10] [--seconds 20]``; ``--quick`` runs
every measure once at a small size in a few seconds, to show that the paths still work.

* A Zenoh router and the web agent (``WebAgent``, aiohttp) run in this process; a publisher in another
  process (spawned) puts the poses of N objects walking circles in a 10 m x 10 m room at H Hz each, every
  sample stamped by its session's HLC as an object agent does.
* ``websocket``: a plain aiohttp WebSocket client of ``/ws`` (no browser): pose time → the pose's arrival
  in the client, p50/p99. What the server and the stream add.
* ``browser``: Debian's Chromium (through Playwright) opens the page; the page itself records, for every
  live pose, the time from the pose's timestamp to the moment its element was moved (set in the
  animation frame that draws it), and the time between animation frames and the time spent drawing in
  each. Pose → pixel p50/p99, frame interval p50/p99, draw p50/p99. Skipped, saying so, without Chromium.

Every clock is this machine's: the pose's time is the publisher's HLC time, the page's is
``performance.timeOrigin + performance.now()``.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import multiprocessing as mp
import shutil
import socket
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import zenoh

from roomsense.agents.runtime import load_deployment, put_message, stamp
from roomsense.agents.web.agent import WebAgent
from roomsense.protocol.building import single_room_building
from roomsense.protocol.messages import Pose

ROOM_CM = 1000.0


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def config(mode: str, *, listen: list[str] | None = None, connect: list[str] | None = None) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/delay", "0")
    conf.insert_json5("listen/endpoints", json.dumps(listen or []))
    conf.insert_json5("connect/endpoints", json.dumps(connect or []))
    return conf


def deployment_text(objects: int, endpoint: str) -> str:
    head = f"""
site = "bench"
room = "web"
[zenoh]
connect = ["{endpoint}"]
[validation]
ad_hoc_objects = true
[[zones]]
id = "left"
polygon = [[0.0, 0.0], [500.0, 0.0], [500.0, 1000.0], [0.0, 1000.0]]
[[zones]]
id = "right"
polygon = [[500.0, 0.0], [1000.0, 0.0], [1000.0, 1000.0], [500.0, 1000.0]]
"""
    entries = "".join(
        f'\n[[objects]]\nid = "o{i:03d}"\na = 30.0\nb = 30.0\nreaders = [{{ id = "R1", offset = [0.0, 0.0] }}]\n'
        for i in range(objects)
    )
    return head + entries


def publish(endpoint: str, objects: int, hz: float, seconds: float, ready: Any) -> None:
    """The publisher process: N objects on circles, each pose stamped and put at ``hz``."""
    with zenoh.open(config("client", connect=[endpoint])) as session:
        ready.set()
        period = 1.0 / hz
        start = time.monotonic()
        tick = 0
        seq = int(time.time() * 1000)
        while time.monotonic() - start < seconds:
            for i in range(objects):
                angle = (tick * 0.05 + i) % (2 * math.pi)
                cx, cy = 100.0 + (i % 10) * 85.0, 100.0 + (i // 10 % 10) * 85.0
                now, hlc, timestamp = stamp(session)
                seq += 1
                pose = Pose(
                    object=f"o{i:03d}",
                    seq=seq,
                    time=now,
                    x=cx + 30.0 * math.cos(angle),
                    y=cy + 30.0 * math.sin(angle),
                    heading=math.degrees(angle + math.pi / 2) % 360.0,
                    sigma_xy=2.0,
                    sigma_heading=2.0,
                    readers=("R1",),
                    estimator="rigid",
                    hlc=hlc,
                )
                put_message(session, f"bench/web/objects/o{i:03d}/pose", pose, timestamp=timestamp)
            tick += 1
            time.sleep(max(0.0, start + tick * period - time.monotonic()))


def pct(values: list[float], p: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(p / 100 * len(ordered)))] if ordered else float("nan")


async def websocket_latencies(url: str, seconds: float) -> list[float]:
    from aiohttp import ClientSession, WSMsgType

    found: list[float] = []
    async with ClientSession() as client, client.ws_connect(url) as ws:
        ends = time.monotonic() + seconds
        while time.monotonic() < ends:
            try:
                message = await asyncio.wait_for(ws.receive(), timeout=max(0.05, ends - time.monotonic()))
            except TimeoutError:
                break
            if message.type != WSMsgType.TEXT:
                continue
            arrival = time.time()
            data = json.loads(message.data)
            if data.get("type") == "live":
                found += [
                    (arrival - i["msg"]["time"]) * 1000 for i in data["items"] if i.get("msg", {}).get("type") == "pose"
                ]
    return found


def browser_figures(url: str, objects: int, seconds: float) -> dict[str, Any] | str:
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        return "no Chromium here (Debian: apt-get install chromium)"
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        return "playwright is not installed (pip install playwright)"
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=chromium, args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        page.goto(url)
        page.wait_for_function(
            f"() => document.querySelectorAll('g.object[data-x]').length >= {objects}",
            timeout=int(seconds * 1000) + 20000,
        )
        page.evaluate("() => window.roomsense.reset()")
        time.sleep(seconds)
        stats = page.evaluate("() => window.roomsense.stats()")
        browser.close()
    return stats


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", type=int, default=100)
    parser.add_argument("--hz", type=float, default=10.0)
    parser.add_argument("--seconds", type=float, default=20.0, help="how long each measure runs")
    parser.add_argument(
        "--quick", action="store_true", help="small and short: the paths work, the figures do not count"
    )
    args = parser.parse_args()
    if args.quick:
        args.objects, args.seconds = 20, 2.0

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    folder = Path(tempfile.mkdtemp(prefix="roomsense-bench-web-"))
    (folder / "deployment.toml").write_text(deployment_text(args.objects, endpoint))
    deployment = load_deployment(folder)
    stop = threading.Event()
    ctx = mp.get_context("spawn")
    with zenoh.open(config("router", listen=[endpoint])), zenoh.open(config("client", connect=[endpoint])) as session:
        agent = WebAgent(deployment, single_room_building(deployment), single=True, port=0)
        agent.start(session)
        server = threading.Thread(target=agent.run, args=(stop,), daemon=True)
        server.start()
        url = agent.url
        print(f"web agent on {url}; {args.objects} objects at {args.hz:g} Hz ({args.objects * args.hz:g} poses/s)")
        # the browser needs its time to load; the publisher runs for both measures and the page's start
        total = args.seconds * 2 + 30.0
        ready = ctx.Event()
        publisher = ctx.Process(target=publish, args=(endpoint, args.objects, args.hz, total, ready), daemon=True)
        publisher.start()
        ready.wait(30)
        try:
            ws = asyncio.run(websocket_latencies(url.replace("http", "ws") + "ws", args.seconds))
            print(
                f"websocket  pose → client   p50 {pct(ws, 50):6.1f} ms  p99 {pct(ws, 99):6.1f} ms"
                f"  ({len(ws)} poses, mean {statistics.fmean(ws) if ws else float('nan'):.1f} ms)"
            )
            figures = browser_figures(url, args.objects, args.seconds)
            if isinstance(figures, str):
                print(f"browser    skipped: {figures}")
            else:
                f = figures
                print(
                    f"browser    pose → pixel    p50 {f['latency_p50_ms']:6.1f} ms  p99 {f['latency_p99_ms']:6.1f} ms"
                    f"  ({f['poses']} poses)"
                )
                print(
                    f"browser    frame interval  p50 {f['frame_p50_ms']:6.1f} ms  p99 {f['frame_p99_ms']:6.1f} ms"
                    f"  ({f['frames']} frames); drawing p50 {f['draw_p50_ms']:.1f} ms p99 {f['draw_p99_ms']:.1f} ms"
                )
        finally:
            publisher.terminate()
            publisher.join(10)
            stop.set()
            server.join(10)
            agent.close()
            shutil.rmtree(folder, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
