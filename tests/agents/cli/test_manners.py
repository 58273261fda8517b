"""The CLI as a newcomer meets it: from any folder, with typos, without a router, with a pipe closed early."""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest
import zenoh

from roomsense.agents.runtime import open_router, open_session
from roomsense.protocol.deployment import parse_deployment

from ...support.network import free_port
from ...support.processes import roomsense_command
from ...support.rooms import write_deployment
from ...support.waiting import eventually

ROOT = Path(__file__).resolve().parents[3]


def _env() -> dict[str, str]:
    """This process's environment without a deployment named in it."""
    return {key: value for key, value in os.environ.items() if key != "ROOMSENSE_DEPLOYMENT"}


def run(
    *args: str, cwd: Path, env: dict[str, str] | None = None, timeout: float = 60
) -> subprocess.CompletedProcess[str]:
    command = roomsense_command(*args)
    return subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env or _env())


def room(endpoint: str) -> str:
    return f'site = "lab"\nroom = "manners"\n[zenoh]\nconnect = ["{endpoint}"]\nrouter_listen = ["{endpoint}"]\n'


def test_version_and_help_with_examples(tmp_path: Path) -> None:
    version = run("--version", cwd=tmp_path)
    assert version.returncode == 0 and version.stdout.startswith("roomsense ")
    for command in (["query"], ["watch"]):
        shown = run(*command, "--help", cwd=tmp_path)
        assert shown.returncode == 0 and "examples:\n  roomsense " + command[0] in shown.stdout


def test_from_another_folder_the_error_says_how_to_give_a_deployment(tmp_path: Path) -> None:
    done = run("query", "context", "objects", "--wait", "0", cwd=tmp_path)
    assert done.returncode == 2
    assert f"no deployment given and no deployment.toml in {tmp_path} or above" in done.stderr
    assert "-d FOLDER" in done.stderr and "ROOMSENSE_DEPLOYMENT" in done.stderr
    missing = run("query", "-d", "deployments/nope", "context", "objects", cwd=tmp_path)
    assert missing.returncode == 2 and "deployments/nope: no deployment.toml there; give one with -d" in missing.stderr


def test_the_deployment_comes_from_the_environment_or_the_nearest_folder(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"  # nobody listens there: the error names it
    folder = write_deployment(tmp_path / "room", room(endpoint))
    inside = folder / "var" / "log"
    inside.mkdir(parents=True)
    nearest = run("query", "context", "objects", "--wait", "0", cwd=inside)
    assert nearest.returncode == 2 and f"no router accepted it on {endpoint}" in nearest.stderr
    env = {**_env(), "ROOMSENSE_DEPLOYMENT": str(folder)}
    from_env = run("query", "context", "objects", "--wait", "0", cwd=tmp_path, env=env)
    assert from_env.returncode == 2 and f"no router accepted it on {endpoint}" in from_env.stderr


def test_a_typo_in_a_top_level_key_is_named_whole(tmp_path: Path) -> None:
    folder = write_deployment(tmp_path / "room", room("tcp/127.0.0.1:1") + "[kqm]\nport = 6201\n")
    done = run("query", "-d", str(folder), "context", "objects", cwd=tmp_path)
    assert done.returncode == 2
    assert "deployment.toml: $: Object contains unknown field `kqm` (known here: site, room," in done.stderr
    assert done.stderr.rstrip().endswith("did you mean `kqml`?")


def test_without_a_router_a_command_waits_says_so_and_then_names_the_remedy(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    folder = write_deployment(tmp_path / "room", room(endpoint))
    started = time.monotonic()
    done = run("query", "-d", str(folder), "context", "objects", "--wait", "1.5", cwd=tmp_path)
    assert time.monotonic() - started >= 1.5
    assert done.returncode == 2
    assert f"waiting for a zenoh router on {endpoint} for up to 1.5 s" in done.stderr
    assert "`roomsense up`, `roomsense router`" in done.stderr and "Traceback" not in done.stderr
    assert ".rs:" not in done.stderr  # no Rust source places


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["sigterm", "sigint"])
def test_an_agent_waiting_for_its_router_stops_on_a_signal(tmp_path: Path, signum: int) -> None:
    # `roomsense up` killed: its router goes, and every child still waiting for it gets SIGTERM; none may linger.
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    folder = write_deployment(tmp_path / "room", room(endpoint) + "[kqml]\nenabled = false\n")
    agent = subprocess.Popen(
        roomsense_command("agent", "context", "-d", str(folder)),
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert eventually(lambda: agent.poll() is None and _is_waiting(agent.pid), timeout=30.0)
    agent.send_signal(signum)
    out, err = agent.communicate(timeout=10)  # the wait is 60 s: ending within 10 s is the signal's doing
    assert agent.returncode == 0, err
    assert f"stopped while waiting for a zenoh router on {endpoint}" in out


def _is_waiting(pid: int) -> bool:
    """Whether the process has its signal handlers in place (SIGTERM caught, not the default)."""
    status = Path(f"/proc/{pid}/status").read_text()
    caught = int(next(line for line in status.splitlines() if line.startswith("SigCgt:")).split()[1], 16)
    return bool(caught & (1 << (signal.SIGTERM - 1)))


def test_an_agent_started_before_its_router_waits_for_it(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    folder = write_deployment(tmp_path / "room", room(endpoint) + "[kqml]\nenabled = false\n")
    agent = subprocess.Popen(
        roomsense_command("agent", "context", "-d", str(folder), "--duration", "3"),
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(2.0)
    assert agent.poll() is None  # still waiting, not dead
    with open_router(parse_deployment(room(endpoint))):
        out, err = agent.communicate(timeout=60)
    assert agent.returncode == 0, err
    assert f"waiting for a zenoh router on {endpoint}" in out + err
    assert "context agent main on lab/manners" in out


def test_a_taken_router_port_is_named_with_its_remedy(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    folder = write_deployment(tmp_path / "room", room(endpoint))
    with open_router(parse_deployment(room(endpoint))):
        done = run("router", "-d", str(folder), cwd=tmp_path, timeout=30)
    assert done.returncode == 2
    assert f"`{endpoint}` is taken (another room? use `--listen`" in done.stderr and "os error" not in done.stderr


def test_query_takes_options_anywhere_and_says_who_is_live_when_nothing_answers(
    tmp_path: Path, zenoh_endpoint: str
) -> None:
    folder = write_deployment(tmp_path / "room", room(zenoh_endpoint))
    with open_session(parse_deployment(room(zenoh_endpoint))) as session:
        token = session.liveliness().declare_token("lab/manners/agents/object/stand")
        done = run(
            "query", "history", "-d", str(folder), "objects/stand/trajectory", "_time=[now(-5m)..]", "--timeout", "1",
            cwd=tmp_path,
        )  # fmt: skip
        token.undeclare()
    assert done.returncode == 1
    assert "no reply to lab/manners/history/objects/stand/trajectory?_time=[now(-5m)..] within 1 s" in done.stderr
    assert "no history agent is live in lab/manners (live: object/stand)" in done.stderr


def test_watch_into_a_pipe_closed_early_ends_quietly(tmp_path: Path, zenoh_endpoint: str) -> None:
    folder = write_deployment(tmp_path / "room", room(zenoh_endpoint))
    stop = threading.Event()

    def publish() -> None:
        with open_session(parse_deployment(room(zenoh_endpoint))) as session:
            n = 0
            while not stop.wait(0.01):
                session.put(f"lab/manners/objects/o{n % 3}/events", b"{}", encoding=zenoh.Encoding.APPLICATION_JSON)
                n += 1

    publisher = threading.Thread(target=publish, daemon=True)
    publisher.start()
    try:
        command = " ".join(roomsense_command("watch", "-d", str(folder), "--raw"))
        shell = subprocess.run(
            f"{command} | head -3", shell=True, cwd=tmp_path, capture_output=True, text=True, timeout=60
        )
    finally:
        stop.set()
        publisher.join(5)
    assert shell.returncode == 0
    assert len(shell.stdout.splitlines()) == 3
    assert "Traceback" not in shell.stderr and "BrokenPipe" not in shell.stderr, shell.stderr


def test_watch_says_when_nothing_comes(tmp_path: Path, zenoh_endpoint: str) -> None:
    folder = write_deployment(tmp_path / "room", room(zenoh_endpoint))
    done = run("watch", "-d", str(folder), "--duration", "6.5", cwd=tmp_path)
    assert done.returncode == 0
    assert "nothing on lab/manners/** for 5 s: is the room running (`roomsense up`)?" in done.stderr


def test_kqml_talks_to_the_facilitator_of_the_deployment_it_finds(tmp_path: Path) -> None:
    # From a room's folder, `roomsense kqml` asks that room's facilitator, not the smart room's port 6200.
    port = free_port()
    folder = write_deployment(tmp_path / "room", room("tcp/127.0.0.1:1") + f"[kqml]\nport = {port}\n")
    facilitator = subprocess.Popen(
        roomsense_command("kqml", "--serve", "-d", str(folder), "--fact", "(pose stand 42.75 35.6 90.0)"),
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert facilitator.stdout is not None
        assert facilitator.stdout.readline().strip() == f"KQML facilitator on 127.0.0.1:{port}"
        done = run("kqml", "(ask-one :content (pose stand ?x ?y ?h))", cwd=folder)
        assert done.returncode == 0, done.stderr
        assert "(pose stand 42.75 35.6 90.0)" in done.stdout
        elsewhere = run("kqml", "-d", str(folder / "nope"), "(ask-one :content (pose stand ?x ?y ?h))", cwd=tmp_path)
        assert elsewhere.returncode == 2 and "no deployment.toml there" in elsewhere.stderr
    finally:
        facilitator.terminate()
        facilitator.wait(10)
