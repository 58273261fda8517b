"""The web agent's HTTP side in-process on a real router: its answers, its errors, its stream, its port."""

from __future__ import annotations

import json
import subprocess
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

import pytest
import zenoh

from roomsense.agents.runtime import UsageError, put_message
from roomsense.agents.web.agent import WebAgent
from roomsense.protocol import messages as m
from roomsense.protocol.building import single_room_building

from ...support.network import free_port, loopback_config
from ...support.processes import roomsense_command
from ...support.rooms import zoned_room
from ...support.waiting import eventually
from .conftest import Running, room


def test_the_page_and_its_files_are_served(web: Running) -> None:
    with urllib.request.urlopen(web.base + "/", timeout=10) as response:
        page = response.read().decode()
    assert response.headers["Content-Type"].startswith("text/html") and '<script src="/static/app.js">' in page
    with urllib.request.urlopen(web.base + "/static/app.js", timeout=10) as response:
        script = response.read().decode()
    assert "innerHTML" not in script  # untrusted text is only ever set as text
    status, found = web.get("/api/scene")
    assert status == 200 and [r["id"] for r in found["rooms"]] == ["web"]
    assert found["rooms"][0]["context"]["proximity_cm"] == 100.0


def test_bad_requests_say_what_was_wrong(web: Running) -> None:
    status, found = web.get("/api/at")
    assert status == 400 and found["error"] == "/api/at: parameter t= is missing (Unix seconds)"
    status, found = web.get("/api/at?t=soon")
    assert status == 400 and "t='soon' is not a number" in found["error"]
    status, found = web.get("/api/trajectory?object=lamp")
    assert status == 400 and "object='lamp' is no object of the deployment (known: cart)" in found["error"]
    status, found = web.get("/api/replay?from=10&to=5")
    assert status == 400 and "to=5.0 is not after from=10.0" in found["error"]


def test_questions_nobody_answers_name_the_agent_to_start(web: Running) -> None:
    status, found = web.get("/api/now")
    assert status == 200
    assert "is the context agent running" in found["rooms"]["web"]["error"]
    assert found["status"]["router"] is True and found["status"]["agents"] == {"web": ["web/main"]}
    status, found = web.get("/api/trajectory?object=cart&seconds=60")
    assert status == 504 and "is the history store running" in found["error"]


def test_the_stream_carries_decoded_samples_and_drops_garbage(web: Running) -> None:
    import asyncio

    from aiohttp import ClientSession  # the web extra

    async def listen() -> list[dict[str, Any]]:
        got: list[dict[str, Any]] = []
        async with ClientSession() as client, client.ws_connect(web.base.replace("http", "ws") + "/ws") as ws:
            hello = json.loads((await ws.receive()).data)
            assert hello["type"] == "hello" and hello["router"] is True
            deadline = time.monotonic() + 15
            while time.monotonic() < deadline and not any(i.get("msg", {}).get("zone") == "stage" for i in got):
                web.session.put("lab/web/context/events", b"not json")
                put_message(
                    web.session,
                    "lab/web/context/events",
                    m.ZoneEntered(object="cart", seq=1, time=time.time(), zone="stage"),
                )
                try:
                    message = json.loads((await asyncio.wait_for(ws.receive(), 0.5)).data)
                except TimeoutError:
                    continue
                if message["type"] == "live":
                    got += message["items"]
        return got

    items = asyncio.run(listen())
    entered = [i for i in items if i.get("msg", {}).get("type") == "zone-entered"]
    assert entered and entered[0]["room"] == "web" and entered[0]["msg"]["object"] == "cart"
    assert web.agent.garbage.by_reason["undecodable payload"] >= 1


def test_a_port_in_use_is_refused_with_the_remedy(zenoh_endpoint: str) -> None:
    deployment = room(zenoh_endpoint)
    with (
        zenoh.open(loopback_config("client", connect=[zenoh_endpoint])) as session,
        __import__("socket").create_server(("127.0.0.1", 0)) as taken,
    ):
        port = taken.getsockname()[1]
        agent = WebAgent(deployment, single_room_building(deployment), single=True, port=port)
        with pytest.raises(UsageError, match=rf"127.0.0.1:{port} is in use .* give another port with --port"):
            agent.start(session)


def test_roomsense_web_says_who_it_is_and_where(zenoh_endpoint: str, tmp_path: Path) -> None:
    folder = tmp_path / "room"
    folder.mkdir()
    (folder / "deployment.toml").write_text(zoned_room("web").format(endpoint=zenoh_endpoint))
    port = free_port()
    process = subprocess.Popen(
        roomsense_command("web", "-d", str(folder), "--port", str(port), "--duration", "30"),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(process.stdout or ()), daemon=True)
    reader.start()
    try:
        assert eventually(lambda: any("web agent main:" in line for line in lines), timeout=30), lines
        line = next(line for line in lines if "web agent main:" in line)
        assert f"http://127.0.0.1:{port}/" in line and "live from lab/web/**" in line
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/scene", timeout=10) as response:
            assert json.loads(response.read())["rooms"][0]["id"] == "web"
    finally:
        process.terminate()
        assert process.wait(20) == 0
