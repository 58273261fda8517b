"""A plain zenoh-python program (nothing from roomsense) uses the running room as docs/protocol.md documents it."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from ...support.network import free_port

ROOT = Path(__file__).resolve().parents[3]
PEER = Path(__file__).with_name("test_plain_zenoh_peer.py")
APP = ROOT / "examples" / "smart_room_app.py"
OBJECTS = {"stand", "tv", "board-1", "board-2"}


def test_plain_zenoh_app_reads_every_documented_key(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    room = ["up", str(ROOT / "deployments" / "smart-room"), "--quiet", "--no-web", "--listen", endpoint]
    files = ["--db", f"sqlite:///{tmp_path}/h.sqlite3", "--log-dir", str(tmp_path / "log")]
    up = subprocess.Popen(
        [sys.executable, "-m", "roomsense.agents", *room, "--kqml-port", str(free_port()), *files],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(up.stdout), daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + 30
        while sum(line.startswith("[up] started") for line in lines) < 6 and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(1.0)  # the agents' sessions are open once their processes have imported and connected
        room_file = ["--deployment", str(ROOT / "deployments" / "smart-room")]
        app = subprocess.Popen(
            [sys.executable, str(APP), "--connect", endpoint, *room_file, "--duration", "7"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        peer = subprocess.run(
            [sys.executable, str(PEER), "--connect", endpoint, "--prefix", "lab/smart-room", "--seconds", "3"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        app_out, app_err = app.communicate(timeout=60)
    finally:
        up.send_signal(signal.SIGTERM)
        up.wait(30)
    assert peer.returncode == 0, peer.stderr
    for program in (PEER, APP):
        imports = [line for line in program.read_text().splitlines() if line.startswith(("import ", "from "))]
        assert not [line for line in imports if "roomsense" in line], f"{program.name} imports nothing from roomsense"
    assert app.returncode == 0, app_err
    # The scripted boards: board-1 turns to the audience on the stage; board-2 faces it from the sun at first.
    choices = [line.split(" ", 1)[1] for line in app_out.splitlines()]
    assert "present on board-1" in choices, app_out
    summary = json.loads(peer.stdout)
    assert summary["problems"] == []
    types = summary["types"]
    assert types.get("pose", 0) > 20
    assert types.get("object-moved", 0) + types.get("object-placed", 0) > 0
    context_types = {"zone-entered", "zone-left", "proximity-began", "proximity-ended", "facing-began", "facing-ended"}
    assert context_types & set(types), types
    expected_tokens = {f"lab/smart-room/agents/object/{o}" for o in OBJECTS} | {
        "lab/smart-room/agents/context/main",
        "lab/smart-room/agents/history/main",
    }
    assert expected_tokens <= set(summary["alive"])
    assert expected_tokens <= set(summary["tokens"])

    queries = summary["queries"]
    for name, replies in queries.items():
        assert replies and all("error" not in r for r in replies), (name, replies)
        assert all(r["encoding"].startswith("application/json") for r in replies), name
    states = {r["value"]["object"]: r["value"] for r in queries["state"]}
    assert set(states) == OBJECTS and all(s["pose"]["type"] == "pose" for s in states.values())
    [since] = queries["state_since"]
    assert since["value"]["complete"] is False and since["value"]["messages"]
    assert {o["id"] for o in queries["context_objects"][0]["value"]} >= OBJECTS
    assert set(queries["context_zones"][0]["value"]) == {"sunlit", "audience", "stage"}
    assert {o["object"] for o in queries["history_objects"][0]["value"]} >= OBJECTS
    trajectory = queries["history_trajectory"][0]["value"]
    assert trajectory["count"] > 0 and trajectory["fields"][:3] == ["t", "x", "y"]
    assert any(e["type"] == "object-appeared" for e in queries["history_events"][0]["value"])
