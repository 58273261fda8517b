"""``roomsense kqml``: one message or a piped session against a running facilitator."""

from __future__ import annotations

import argparse
import asyncio
import io
import subprocess
import sys

import pytest

from roomsense.agents.cli import kqml as kqml_cli
from roomsense.agents.runtime.errors import UsageError
from roomsense.kqml.client import KqmlClient

from ...kqml.conftest import facilitator as facilitator  # the KQML tests' facilitator fixture
from ...support.network import free_port


def cli(*argv: str) -> int:
    parser = argparse.ArgumentParser()
    kqml_cli.configure(parser)
    return kqml_cli.run(parser.parse_args(list(argv)))


def test_one_message_prints_its_replies(facilitator, capsys) -> None:
    port = str(facilitator.port)
    assert cli("--port", port, "(ask-one :content (pose stand ?x ?y ?h))") == 0
    assert ":content (pose stand 42.75 35.6 90.0))" in capsys.readouterr().out
    assert cli("--port", port, "(stream-all :content (pose ?o ?x ?y ?h))") == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == ["(tell", "(tell", "(eos"]
    assert cli("--port", port, "--name", "me", "(ask-one :content (ghost ?x))") == 1  # an error answer: exit 1
    out = capsys.readouterr().out
    assert out.startswith("(error") and ":receiver me" in out
    assert cli("--port", port, "(ask-if :content (pose nobody ?x ?y ?h))") == 1  # sorry: exit 1 too
    assert capsys.readouterr().out.startswith("(sorry")


def test_an_interactive_syntax_error_counts_bytes_from_its_own_message(facilitator, capsys, monkeypatch) -> None:
    session = "(ask-one :content (pose stand ?x ?y ?h))\n(tell :content ))\n"
    monkeypatch.setattr("sys.stdin", io.StringIO(session))
    assert cli("--port", str(facilitator.port), "--timeout", "1") == 0
    err = capsys.readouterr().err
    assert "syntax error: unbalanced ')' at byte 16 near" in err, err  # counted in its own message


def test_piped_session_and_bad_input(facilitator, capsys, monkeypatch) -> None:
    session = (
        "(tell :reply-with t1 :content (in-zone chair door))\n(ask-all :reply-with a1\n :content (in-zone ?o ?z))\n"
    )
    monkeypatch.setattr("sys.stdin", io.StringIO(session))
    assert cli("--port", str(facilitator.port), "--timeout", "2") == 0
    out = capsys.readouterr().out
    assert ":in-reply-to t1 :content done" in out
    assert ":content ((in-zone stand desk) (in-zone chair door))" in out
    with pytest.raises(UsageError, match="not a KQML message"):
        cli("--port", str(facilitator.port), "(unclosed")
    assert cli("--port", "1", "(ask-one :content (x))") == 1
    assert "cannot connect" in capsys.readouterr().err


SERVE = """
import argparse, sys
from roomsense.agents.cli import kqml
parser = argparse.ArgumentParser()
kqml.configure(parser)
sys.exit(kqml.run(parser.parse_args(sys.argv[1:])))
"""


def test_serve_runs_a_facilitator_over_the_given_facts(tmp_path) -> None:
    port = free_port()
    server = subprocess.Popen(
        [sys.executable, "-c", SERVE, "--serve", "--port", str(port), "--fact", "(pose stand 42.75 35.6 90.0)"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        assert server.stdout is not None
        assert server.stdout.readline().decode().startswith(f"KQML facilitator on 127.0.0.1:{port}")

        async def ask() -> object:
            async with KqmlClient("127.0.0.1", port) as client:
                return await client.ask_one("(pose stand ?x ?y ?h)")

        assert asyncio.run(ask()) == ("pose", "stand", 42.75, 35.6, 90.0)
    finally:
        server.terminate()
        server.wait(10)
        for stream in (server.stdout, server.stderr):
            if stream is not None:
                stream.close()
