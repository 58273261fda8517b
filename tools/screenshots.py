"""Make the README's screenshots: the smart room's live map and the playground's floor board.

    .venv/bin/python tools/screenshots.py [--out docs/img] [--settle 8]

Each room runs as ``roomsense up DEPLOYMENT`` on free loopback ports (its database and logs in a temporary
folder), with ``roomsense web`` beside it; Debian's Chromium, driven by Playwright, opens the page once the
room has moved for ``--settle`` seconds and saves ``map.png`` and ``floor-board.png``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def roomsense(*args: str) -> list[str]:
    return [sys.executable, "-m", "roomsense.agents", *args]


class Room:
    """``roomsense up`` and ``roomsense web`` of one deployment, until :meth:`close`."""

    def __init__(self, deployment: Path, tmp: Path) -> None:
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.url = f"http://127.0.0.1:{free_port()}/"
        port = self.url.rsplit(":", 1)[1].strip("/")
        files = ["--db", f"sqlite:///{tmp}/history.sqlite3", "--log-dir", str(tmp / "log")]
        up = ["up", str(deployment), "--listen", endpoint, "--kqml-port", str(free_port()), "--quiet", *files]
        self.up = subprocess.Popen(roomsense(*up), cwd=tmp, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
        web = ["web", "-d", str(deployment), "--connect", endpoint, "--port", port]
        self.web = subprocess.Popen(roomsense(*web), cwd=tmp, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)

    def wait(self, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                with urllib.request.urlopen(self.url + "api/now", timeout=5) as response:
                    rooms = json.loads(response.read())["rooms"]
                if all(isinstance(objects, list) for objects in rooms.values()):
                    return
            except OSError:
                pass
            time.sleep(0.5)
        raise SystemExit(f"the room behind {self.url} did not come up within {timeout:g} s")

    def close(self) -> None:
        for process in (self.web, self.up):
            process.terminate()
        for process in (self.web, self.up):
            try:
                process.wait(30)
            except subprocess.TimeoutExpired:
                process.kill()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "docs" / "img"), help="where the PNGs go (default docs/img)")
    parser.add_argument("--settle", type=float, default=8.0, help="seconds the room moves before the picture")
    args = parser.parse_args()
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        raise SystemExit("screenshots need Chromium: apt-get install chromium (and pip install playwright)")
    from playwright.sync_api import sync_playwright

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    shots = [
        (ROOT / "deployments" / "smart-room", "#map", "map.png"),
        (ROOT / "deployments" / "e-playground", "#floor", "floor-board.png"),
    ]
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=chromium, args=["--no-sandbox"])
        for deployment, view, name in shots:
            with tempfile.TemporaryDirectory(prefix="roomsense-shot-") as tmp:
                room = Room(deployment, Path(tmp))
                try:
                    room.wait()
                    page = browser.new_page(viewport={"width": 1400, "height": 860})
                    page.goto(room.url + view)
                    time.sleep(args.settle)
                    page.screenshot(path=str(out / name))
                    page.close()
                    print(f"wrote {out / name}")
                finally:
                    room.close()
        browser.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
