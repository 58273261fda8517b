"""Recording files on disk: a writer that flushes every batch, a reader that yields checked records."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

from roomsense.protocol.recording import MAX_LINE_BYTES, Header, Record, RecordingReader, Sample, Token, encode_record

from .errors import RecordingFileError


class RecordingWriter:
    """Appends records to a new file, one line each, flushed per :meth:`write` (a crash keeps whole lines)."""

    def __init__(self, path: Path, header: Header, *, overwrite: bool = False) -> None:
        self.path = path
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._file: BinaryIO = path.open("wb" if overwrite else "xb")
        except FileExistsError:
            raise RecordingFileError(
                f"{path} exists already: give another --out, or --overwrite to replace it"
            ) from None
        except OSError as exc:
            raise RecordingFileError(f"cannot create the recording {path}: {exc.strerror}") from None
        self.write([header])

    def write(self, records: list[Record]) -> None:
        """Append ``records`` and flush them to the operating system (not to the disk: :meth:`close` syncs)."""
        self._file.write(b"".join(encode_record(record) for record in records))
        self._file.flush()

    def write_lines(self, lines: list[bytes]) -> None:
        self._file.write(b"".join(lines))
        self._file.flush()

    def close(self) -> None:
        if self._file.closed:
            return
        self._file.flush()
        os.fsync(self._file.fileno())
        self._file.close()


CHUNK_BYTES = 1 << 20
"""How much of a recording is read at a time (lines are cut out of these blocks and decoded in batches)."""
PACED_CHUNK_BYTES = 1 << 16
"""The same for a paced replay: a batch of about a hundred records decodes in a fraction of a millisecond,
between two records that are due."""


class RecordingFile:
    """A recording on disk, opened for reading: its header at once, its records on each :meth:`records` pass."""

    def __init__(self, path: Path) -> None:
        self.path = path
        reader = RecordingReader(str(path))
        with self._open() as file:
            self.header: Header = reader.read_header(file.readline(MAX_LINE_BYTES + 1))
        self.cut = False
        self.ended = False

    def _open(self) -> BinaryIO:
        try:
            return self.path.open("rb")
        except FileNotFoundError:
            raise RecordingFileError(
                f"no recording at {self.path}: give the file `roomsense record --out` wrote"
            ) from None
        except OSError as exc:
            raise RecordingFileError(f"cannot open the recording {self.path}: {exc.strerror}") from None

    def records(self) -> Iterator[Sample | Token]:
        """The samples and tokens in file order, checked; afterwards :attr:`cut` and :attr:`ended` are set."""
        reader = RecordingReader(str(self.path))
        with self._open() as file:
            yield from reader.records(iter(lambda: file.read(CHUNK_BYTES), b""))
        self.cut, self.ended = reader.cut, reader.ended

    def batches(self, chunk_bytes: int = CHUNK_BYTES) -> Iterator[list[Sample | Token]]:
        """:meth:`records` a list at a time: the lines of each ``chunk_bytes`` of the file."""
        reader = RecordingReader(str(self.path))
        with self._open() as file:
            yield from reader.batches(iter(lambda: file.read(chunk_bytes), b""))
        self.cut, self.ended = reader.cut, reader.ended
