"""A running room (``roomsense up`` on free loopback ports) with ``roomsense web`` beside it, and a real Chromium.

The browser is Debian's ``chromium`` driven by Playwright (``executable_path`` of the system binary); the
tests that need it are skipped, saying so, where there is none.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import threading
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from roomsense.protocol.building import single_room_building
from roomsense.protocol.deployment import Deployment, parse_deployment

from ...support.network import free_port, loopback_config
from ...support.processes import roomsense_command, terminate_all
from ...support.rooms import zoned_room
from ...support.waiting import eventually

try:
    from roomsense.agents.web.agent import WebAgent
except ImportError:  # aiohttp is the web extra (the test extra has it): without it there is nothing to test here
    collect_ignore_glob = ["test_*.py"]

ROOT = Path(__file__).resolve().parents[3]
SMART_ROOM = ROOT / "deployments" / "smart-room"
PLAYGROUND = ROOT / "deployments" / "e-playground"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


class Room:
    """``roomsense up DEPLOYMENT`` and ``roomsense web`` connected to its router, each a child process."""

    def __init__(self, deployment: Path, tmp: Path) -> None:
        self.deployment = deployment
        self.objects = (deployment / "deployment.toml").read_text().count("[[objects]]")
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}/"
        tmp.mkdir(parents=True, exist_ok=True)
        self.up_log = tmp / "up.log"
        self.web_log = tmp / "web.log"
        self.up = subprocess.Popen(
            roomsense_command(
                "up", str(deployment), "--listen", self.endpoint, "--kqml-port", str(free_port()),
                "--db", f"sqlite:///{tmp}/history.sqlite3", "--log-dir", str(tmp / "log"), "--quiet", "--no-web",
            ),
            cwd=tmp, stdout=self.up_log.open("wb"), stderr=subprocess.STDOUT,
        )  # fmt: skip
        self.web = subprocess.Popen(
            roomsense_command("web", "-d", str(deployment), "--connect", self.endpoint, "--port", str(self.port)),
            cwd=tmp, stdout=self.web_log.open("wb"), stderr=subprocess.STDOUT,
        )  # fmt: skip
        self._session: zenoh.Session | None = None

    @property
    def session(self) -> zenoh.Session:
        """A plain Zenoh client of the room's router, for the test's own subscriptions and puts."""
        if self._session is None:
            self._session = zenoh.open(loopback_config("client", connect=[self.endpoint]))
        return self._session

    def api(self, path: str) -> Any:
        with urllib.request.urlopen(self.url.rstrip("/") + path, timeout=10) as response:
            return json.loads(response.read())

    def serving(self) -> bool:
        try:
            now = self.api("/api/now")
        except OSError:
            return False
        # the context agent answers, and has every object of the deployment that has a pose already
        return all(isinstance(objects, list) for objects in now["rooms"].values()) and all(
            len(objects) >= self.objects for objects in now["rooms"].values()
        )

    def logs(self) -> str:
        return f"--- up\n{self.up_log.read_text()[-3000:]}\n--- web\n{self.web_log.read_text()[-3000:]}"

    def close(self) -> None:
        if self._session is not None:
            self._session.close()
        terminate_all([self.web, self.up], timeout=20)


def start_room(deployment: Path, tmp: Path) -> Room:
    room = Room(deployment, tmp)
    if not eventually(room.serving, timeout=60, interval=0.2):
        room.close()
        pytest.fail(f"the room and its web agent did not come up:\n{room.logs()}")
    return room


@pytest.fixture(scope="module")
def smart_room(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Room]:
    room = start_room(SMART_ROOM, tmp_path_factory.mktemp("smart-room"))
    yield room
    room.close()


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    if CHROMIUM is None:
        pytest.skip("no Chromium on this machine (Debian: apt-get install chromium; .ci/run installs it)")
    playwright_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (test extra)")
    with playwright_api.sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        yield browser
        browser.close()


def room(endpoint: str) -> Deployment:
    objects = '\n[[objects]]\nid = "cart"\na = 40.0\nb = 40.0\nreaders = [{ id = "R1", offset = [0.0, 0.0] }]\n'
    return parse_deployment(zoned_room("web").format(endpoint=endpoint) + objects)


class Running:
    def __init__(self, agent: WebAgent, session: zenoh.Session) -> None:
        self.agent = agent
        self.session = session
        self.base = agent.url.rstrip("/")

    def get(self, path: str) -> tuple[int, Any]:
        try:
            with urllib.request.urlopen(self.base + path, timeout=20) as response:
                return response.status, json.loads(response.read())
        except urllib.error.HTTPError as error:
            return error.code, json.loads(error.read())


@pytest.fixture
def web(zenoh_endpoint: str) -> Iterator[Running]:
    deployment = room(zenoh_endpoint)
    stop = threading.Event()
    with zenoh.open(loopback_config("client", connect=[zenoh_endpoint])) as session:
        agent = WebAgent(deployment, single_room_building(deployment), single=True, port=0)
        agent.start(session)
        thread = threading.Thread(target=agent.run, args=(stop,), daemon=True)
        thread.start()
        try:
            yield Running(agent, session)
        finally:
            stop.set()
            thread.join(10)
            agent.close()


@pytest.fixture
def page_errors() -> list[str]:
    return []


def open_page(browser: Any, url: str, errors: list[str]) -> Any:
    page = browser.new_page(viewport={"width": 1400, "height": 900})
    page.on("pageerror", lambda error: errors.append(str(error)))
    page.goto(url)
    return page
