"""A raw TCP connection to a test's facilitator: bytes out, messages and the bytes they came in as back."""

from __future__ import annotations

import asyncio
import itertools
from typing import Any

from roomsense.kqml.syntax import Parser

_tags = itertools.count(1)


class Wire:
    """One raw TCP connection to the facilitator: bytes out, (message, its bytes) in."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.reader = reader
        self.writer = writer
        self.parser = Parser()
        self.inbox: list[tuple[Any, bytes]] = []

    @classmethod
    async def open(cls, port: int, name: str | None = None, group: str | None = None) -> Wire:
        reader, writer = await asyncio.open_connection("127.0.0.1", port)
        wire = cls(reader, writer)
        if name is not None:
            groups = f" :group {group}" if group else ""
            reply = await wire.ask(f"(register :name {name}{groups} :reply-with {{tag}})")
            assert reply[0] == "reply", reply
        return wire

    async def send(self, text: str | bytes) -> None:
        self.writer.write((text.encode() if isinstance(text, str) else text) + b"\n")
        await self.writer.drain()

    async def next(self, timeout: float = 10.0) -> Any:
        return (await self.next_raw(timeout))[0]

    async def next_raw(self, timeout: float = 10.0) -> tuple[Any, bytes]:
        while not self.inbox:
            data = await asyncio.wait_for(self.reader.read(65536), timeout)
            assert data, "the facilitator closed the connection"
            self.inbox.extend(self.parser.feed_raw(data))
        return self.inbox.pop(0)

    async def ask(self, text: str) -> Any:
        """Send a message with a fresh :reply-with ({tag} in ``text``); the next message answers it."""
        tag = f"t{next(_tags)}"
        await self.send(text.replace("{tag}", tag))
        answer = await self.next()
        assert get(answer, ":in-reply-to") == tag, answer
        return answer

    async def sync(self) -> None:
        """Wait until the facilitator handled everything this connection sent before."""
        answer = await self.ask("(request :receiver facilitator :reply-with {tag} :content (get-status))")
        assert answer[0] == "tell"

    async def close(self) -> None:
        self.writer.close()
        await self.writer.wait_closed()


def get(message: Any, keyword: str) -> Any:
    """The value after ``keyword`` in a message read as a list, or None."""
    for i in range(1, len(message) - 1):
        if isinstance(message[i], str) and message[i].lower() == keyword:
            return message[i + 1]
    return None


def run(coro: Any) -> Any:
    return asyncio.run(asyncio.wait_for(coro, 60))
