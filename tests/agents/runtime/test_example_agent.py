"""The example agent of docs/architecture.md is the one in examples/, and it runs as the document says."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
from pathlib import Path

from roomsense.agents.runtime import open_session
from roomsense.protocol.deployment import parse_deployment

from ...support.rooms import write_deployment
from ...support.waiting import eventually

ROOT = Path(__file__).resolve().parents[3]
EXAMPLE = ROOT / "examples" / "pose_counter.py"
DOC = ROOT / "docs" / "architecture.md"


def test_the_document_shows_the_example_file_whole() -> None:
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), re.S)
    assert EXAMPLE.read_text() in blocks
    assert len(EXAMPLE.read_text().splitlines()) <= 32
    imports = [
        line for line in EXAMPLE.read_text().splitlines() if line.startswith(("from roomsense", "import roomsense"))
    ]
    assert imports == [line for line in imports if line.startswith("from roomsense.agents.runtime import")]


def test_the_example_agent_counts_poses_and_answers(tmp_path: Path, zenoh_endpoint: str) -> None:
    text = f'site = "lab"\nroom = "count"\n[zenoh]\nconnect = ["{zenoh_endpoint}"]\n'
    folder = write_deployment(tmp_path / "room", text)
    agent = subprocess.Popen(
        [sys.executable, str(EXAMPLE), str(folder)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    try:
        with open_session(parse_deployment(text)) as app:

            def token() -> list[str]:
                replies = app.liveliness().get("lab/count/agents/**", timeout=1)
                return [str(reply.ok.key_expr) for reply in replies if reply.ok is not None]

            assert eventually(lambda: token() == ["lab/count/agents/counter/main"], timeout=20)
            for n in range(7):
                app.put(f"lab/count/objects/{'tv' if n < 3 else 'stand'}/pose", b"{}")

            def counts() -> object:
                replies = list(app.get("lab/count/counter/poses", timeout=2))
                return json.loads(replies[0].ok.payload.to_bytes()) if replies and replies[0].ok else None

            assert eventually(lambda: counts() == {"tv": 3, "stand": 4}, timeout=10)
            (refused,) = list(app.get("lab/count/counter/other", timeout=2))
            assert refused.err is not None and "known: counter/poses" in refused.err.payload.to_bytes().decode()
            agent.send_signal(signal.SIGTERM)
            assert agent.wait(timeout=10) == 0
            assert eventually(lambda: token() == [], timeout=5)
    finally:
        if agent.poll() is None:
            agent.kill()
        output = agent.communicate()[0]
    assert "roomsense pose counter on lab/count/counter/poses" in output
