"""Where a simulated serial device speaks its bytes: a pty pair, a TCP socket, or a pyserial port.

The readers' simulated devices and the floor's simulated master circuits both use them.

A transport is used from the device's thread only: :meth:`Transport.poll` flushes queued output and
returns what came in. Output is buffered up to :data:`OUTPUT_LIMIT` bytes; a device that talks to
nobody (no driver reading) drops whole frames beyond that and counts them, like a UART into the void.
"""

from __future__ import annotations

import contextlib
import os
import select
import socket
import time
import tty
from abc import ABC, abstractmethod
from pathlib import Path

import serial

OUTPUT_LIMIT = 16 * 1024
LOOP_QUEUE_BYTES = 4096
"""pyserial's ``loop://`` queue size: writing more blocks until the reader side reads."""


class Transport(ABC):
    """One end of a serial line, served by a simulated device."""

    def __init__(self) -> None:
        self._out = bytearray()

    @property
    @abstractmethod
    def url(self) -> str:
        """What a driver opens to reach the device (a pyserial URL or device path)."""

    @abstractmethod
    def open(self) -> None: ...

    @abstractmethod
    def close(self) -> None: ...

    @abstractmethod
    def poll(self, timeout: float) -> bytes:
        """Write what is queued, wait up to ``timeout`` for input, return the bytes received."""

    @property
    def pending_output(self) -> int:
        """Bytes queued but not written yet."""
        return len(self._out)

    def send(self, data: bytes) -> bool:
        """Queue ``data``; ``False`` (nothing queued) when the output buffer is full or nobody listens."""
        if len(self._out) + len(data) > OUTPUT_LIMIT:
            return False
        self._out += data
        return True


class PtyTransport(Transport):
    """A pty pair: the device serves the master side, a driver opens ``link`` (a symlink to the slave).

    ``open()`` points ``link`` at a fresh ``/dev/pts/N`` (atomically), ``close()`` closes both ends and
    removes ``link``, so a driver reading it gets an I/O error and reopening fails until ``open()``
    runs again, after which the same path reaches the new pty.
    """

    def __init__(self, link: str | Path) -> None:
        super().__init__()
        self.link = Path(link)
        self._master: int | None = None
        self._slave: int | None = None

    @property
    def url(self) -> str:
        return str(self.link)

    def open(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self._out.clear()
        temporary = self.link.with_name(f".{self.link.name}.{os.getpid()}.tmp")
        with contextlib.suppress(FileNotFoundError):
            temporary.unlink()
        os.symlink(os.ttyname(slave), temporary)
        os.replace(temporary, self.link)

    def close(self) -> None:
        with contextlib.suppress(FileNotFoundError):
            self.link.unlink()
        for fd in (self._master, self._slave):
            if fd is not None:
                os.close(fd)
        self._master = self._slave = None

    def poll(self, timeout: float) -> bytes:
        master = self._master
        if master is None:
            time.sleep(timeout)
            return b""
        readable, writable, _ = select.select([master], [master] if self._out else [], [], timeout)
        if writable and self._out:
            with contextlib.suppress(BlockingIOError):
                written = os.write(master, self._out)
                del self._out[:written]
        if readable:
            try:
                return os.read(master, 4096)
            except (BlockingIOError, OSError):
                return b""
        return b""


class TcpTransport(Transport):
    """A TCP server on ``host:port`` (``port=0`` picks one, kept across restarts); drivers open ``socket://``.

    One client at a time: a new connection replaces the old one.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0) -> None:
        super().__init__()
        self.host = host
        self.port = port
        self._listener: socket.socket | None = None
        self._client: socket.socket | None = None
        self.connections = 0

    @property
    def url(self) -> str:
        return f"socket://{self.host}:{self.port}"

    @property
    def connected(self) -> bool:
        return self._client is not None

    def open(self) -> None:
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        listener.bind((self.host, self.port))
        listener.listen(1)
        listener.setblocking(False)
        self.port = listener.getsockname()[1]
        self._listener = listener
        self._out.clear()

    def close(self) -> None:
        self._drop_client()
        if self._listener is not None:
            self._listener.close()
            self._listener = None

    def send(self, data: bytes) -> bool:
        return self._client is not None and super().send(data)

    def poll(self, timeout: float) -> bytes:
        if self._listener is None:
            time.sleep(timeout)
            return b""
        watched = [self._listener] + ([self._client] if self._client else [])
        writers = [self._client] if self._client and self._out else []
        readable, writable, _ = select.select(watched, writers, [], timeout)
        if self._listener in readable:
            client, _ = self._listener.accept()
            client.setblocking(False)
            client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._drop_client()
            self._client = client
            self.connections += 1
            return b""
        connected = self._client
        if connected is None:
            return b""
        client = connected
        if client in writable and self._out:
            try:
                sent = client.send(self._out)
            except BlockingIOError:
                sent = 0
            except OSError:
                self._drop_client()
                return b""
            del self._out[:sent]
        if client in readable:
            try:
                data = client.recv(4096)
            except BlockingIOError:
                return b""
            except OSError:
                data = b""
            if not data:
                self._drop_client()
            return data
        return b""

    def _drop_client(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None
        self._out.clear()


class SerialPortTransport(Transport):
    """Writes into an already open pyserial port, e.g. the driver's own ``loop://`` port.

    One-way: ``loop://`` is a single queue, so a device behind it can talk but never hear the host.
    """

    def __init__(self, port: serial.SerialBase) -> None:
        super().__init__()
        self._port = port
        self._open = False

    @property
    def url(self) -> str:
        return self._port.portstr or "loop://"

    def open(self) -> None:
        self._open = True
        self._out.clear()

    def close(self) -> None:
        self._open = False

    def poll(self, timeout: float) -> bytes:
        if self._open and self._out and self._port.is_open:
            try:
                room = LOOP_QUEUE_BYTES - self._port.in_waiting
                if room > 0:
                    chunk = bytes(self._out[:room])
                    self._port.write(chunk)
                    del self._out[: len(chunk)]
            except (serial.SerialException, OSError):
                self._out.clear()
        time.sleep(timeout)
        return b""
