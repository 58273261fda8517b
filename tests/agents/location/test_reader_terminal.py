"""A terminal with a real RDM6300 driver on a pty, fed by a simulated device, located through Zenoh."""

from __future__ import annotations

import threading
import time
from pathlib import Path

from roomsense.agents.location.repository import find_terminal
from roomsense.agents.location.server import LocationServer
from roomsense.agents.location.terminal import TerminalAgent
from roomsense.agents.readers.rdm6300 import Rdm6300Reader
from roomsense.agents.readers.simdevice import Rdm6300Device, SimTag
from roomsense.agents.runtime import Item, SampleWorker, open_session
from roomsense.agents.runtime.devices.transport import PtyTransport
from roomsense.protocol import codec
from roomsense.protocol.deployment import parse_deployment
from roomsense.protocol.messages import LocationEstimate

UID = "1A62E3086C"


def test_reader_terminal_reports_the_uids_it_reads(zenoh_endpoint: str, tmp_path: Path) -> None:
    (tmp_path / "tags.csv").write_text(f"tag,x,y\n{UID},250,130\n0F00AA1234,900,900\n")
    device = Rdm6300Device(PtyTransport(tmp_path / "T1"), interval=0.002, seed=1)
    with device:
        text = f"""
site = "lab"
room = "hw"
zenoh = {{ connect = ["{zenoh_endpoint}"] }}
tag_grids = [{{ id = "floor", length = 1000.0, width = 1000.0, spacing = 100.0, file = "tags.csv" }}]
terminals = [{{ id = "handheld", algorithm = "wa", spec = "rdm6300://{device.url}", sim = {{ scan_hz = 5.0 }} }}]
"""
        deployment = parse_deployment(text, source="hw.toml", root=str(tmp_path))
        handheld = TerminalAgent(deployment, find_terminal(deployment, "handheld"))
        got: list[LocationEstimate] = []
        arrived = threading.Event()

        def keep(item: Item) -> None:
            got.append(codec.decode(item.payload, LocationEstimate, codec.format_of(item.encoding)))
            arrived.set()

        with (
            open_session(deployment) as server_session,
            open_session(deployment) as terminal_session,
            SampleWorker(keep) as worker,
        ):
            subscriber = server_session.declare_subscriber(
                deployment.keys.location("handheld", "estimate"), worker.on_sample
            )
            try:
                with (
                    LocationServer(deployment).start(server_session) as server,
                    handheld.start(terminal_session) as terminal,
                ):
                    assert isinstance(terminal.device, Rdm6300Reader)
                    assert terminal.describe().endswith(f"reading rdm6300://{device.url}")
                    time.sleep(0.3)
                    device.show(SimTag(UID), frames=200)
                    taglist = terminal.scan_once()
                    assert arrived.wait(5.0)
                    device.hide()
                    scans = [terminal.scan_once() for _ in range(10)]  # frames already on the wire drain first
                    empty = scans[-1]
                    deadline = time.monotonic() + 5.0
                    while server.counters.taglists < 11 and time.monotonic() < deadline:
                        time.sleep(0.01)
                    assert server.drain()
                    assert server.counters.empty == sum(not scan.tags for scan in scans) >= 1
                    assert server.counters.rejected == 0
            finally:
                subscriber.undeclare()
    assert [t.tag for t in taglist.tags] == [UID]
    assert taglist.time > 0 and taglist.hlc
    assert empty.tags == ()
    estimate = got[0]
    assert (estimate.x, estimate.y) == (250.0, 130.0)
    assert estimate.tags_used == (UID,)
    assert "fallback:sa" in estimate.quality  # the RDM6300 reports no RSS
