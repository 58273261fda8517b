"""KQML's surface syntax: an incremental parser over byte chunks and a conservative serializer.

Data model (what the parser yields and the serializer accepts):

* a list ``( ... )`` is a Python ``tuple`` (the serializer also takes ``list``);
* a token is a ``str`` (a *symbol*), or an ``int`` / ``float`` when it reads as a number;
  ``|...|`` is a symbol too, so ``|42|`` is the symbol ``"42"``, not the number;
* a string ``"..."`` or ``#N"..."`` is a :class:`KString` (a ``str`` subclass);
* ``'x``, `````x`` and ``,x`` are :class:`Quote` values.

Framing is by balanced parentheses, never by newline: strings may hold raw newlines.
Counted strings ``#N"...`` follow pykqml and count characters, not bytes. The parser bounds
the size of a message and its nesting depth; after any error it skips the rest of the broken
message (tracking strings and parentheses, keeping no data) and resumes with the next one.
"""

from __future__ import annotations

import itertools
import math
import numbers
import re
from dataclasses import dataclass
from typing import Any, TypeAlias

from .errors import KqmlSyntaxError, LimitError, MessageTooLarge, NestingTooDeep, SerializeError

__all__ = [
    "DEFAULT_MAX_DEPTH",
    "DEFAULT_MAX_MESSAGE_BYTES",
    "KString",
    "Parser",
    "Quote",
    "Raw",
    "SpelledFloat",
    "SpelledInt",
    "Value",
    "dumps",
    "encode_line",
    "loads",
    "loads_all",
]

DEFAULT_MAX_MESSAGE_BYTES = 1 << 20
DEFAULT_MAX_DEPTH = 64


class KString(str):
    """A KQML string literal, as opposed to a symbol (a plain ``str``)."""

    __slots__ = ()

    def __repr__(self) -> str:
        return f"KString({str.__repr__(self)})"


class SpelledInt(int):
    """An integer read as something other than its plain digits (``+3``, ``007``): written back as read."""

    text: str

    def __repr__(self) -> str:
        return f"SpelledInt({self.text})"


class SpelledFloat(float):
    """A float read in a spelling Python would not write (``1e3``, ``.5``, ``2.50``): written back as read."""

    text: str

    def __repr__(self) -> str:
        return f"SpelledFloat({self.text})"


def _spelled(value: int | float, text: str) -> Any:
    spelled: Any = SpelledInt(value) if type(value) is int else SpelledFloat(value)
    spelled.text = text
    return spelled


class Raw(str):
    """Text the serializer copies verbatim: an already serialized expression (built by this package only)."""

    __slots__ = ()


@dataclass(frozen=True, slots=True)
class Quote:
    """A quoted form: ``mark`` is ``'`` (quote), ````` (backquote) or ``,`` (unquote)."""

    mark: str
    value: Any


Value: TypeAlias = "str | KString | int | float | tuple[Value, ...] | Quote"

# ---------------------------------------------------------------- lexer

_CTRL = rb"\x00-\x08\x0e-\x1f\x7f"
_WS = rb"(?:[ \t\n\r\f\v]+|;[^\n]*\n)*"  # whitespace and ``;`` comments (to the end of the line)
_TOKEN_START = rb"[^ \t\n\r\f\v()\"'`#|,;" + _CTRL + rb"]"
_TOKEN_CHAR = rb"[^ \t\n\r\f\v()\"'`#|" + _CTRL + rb"]"
_BAR_SEGMENT = rb"\|[^|]*\|"  # inside bars every byte but '|' is part of the token, spaces included
_TOKEN = (
    rb"(?:" + _TOKEN_START + _TOKEN_CHAR + rb"*|" + _BAR_SEGMENT + _TOKEN_CHAR + rb"*)"
    rb"(?:" + _BAR_SEGMENT + _TOKEN_CHAR + rb"*)*"
)
_LEX = re.compile(
    _WS + rb"(?:"
    rb"(\()"  # 1 open
    rb"|(\))"  # 2 close
    rb"|(" + _TOKEN + rb")"  # 3 token, |symbol| or a token with |barred| parts
    rb'|"([^"\\]*(?:\\.[^"\\]*)*)"'  # 4 string body
    rb'|#([0-9]{1,12})"'  # 5 counted string length (in bytes)
    rb"|(['`,])"  # 6 quote mark
    rb")",
    re.S,
)
_RICH = re.compile(
    _WS + rb"([()'`,]"
    rb"|" + _TOKEN + rb'|"[^"\\]*(?:\\.[^"\\]*)*"'
    rb"|[^ \t\n\r\f\v])",
    re.S,
)
_SKIP_WS = re.compile(_WS)
_CLOSE_PAREN = re.compile(rb"\)")
_QUOTE_BYTES = frozenset(b"'`,")
_SPECIAL = re.compile(rb"[\"|#'`,;\\" + _CTRL + rb"]")
_MISSING = object()
_ATOM_CACHE: dict[bytes, Any] = {}
_CACHE_ENTRIES = 65536
_EXACT_ONLY = frozenset(b"#;" + bytes(range(0x20)) + b"\x7f")
_CACHE_TOKEN_BYTES = 64
_HASH_PARTIAL = re.compile(rb"#[0-9]{0,12}")
_STRING_ESCAPE = re.compile(rb"\\(.)", re.S)
_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*(?:[eE][+-]?[0-9]+)?|\.[0-9]+(?:[eE][+-]?[0-9]+)?)")
_INTEGER = re.compile(r"[+-]?[0-9]+")
_NUMBER_START = frozenset(b"0123456789+-.")

_SKIP_NORMAL = re.compile(rb'[()"|#;]')
_SKIP_STRING = re.compile(rb'["\\]')
_SKIP_BAR = re.compile(rb"[|]")
_OPEN, _CLOSE, _DQUOTE, _BAR, _HASH, _SEMI = 0x28, 0x29, 0x22, 0x7C, 0x23, 0x3B
_SUB_NORMAL, _SUB_STRING, _SUB_BAR, _SUB_COUNTED, _SUB_HASH, _SUB_COMMENT = range(6)
_AFTER_TOKEN = frozenset(b' \t\n\r\f\v()"')  # a ';' after one of these starts a comment


def _token_value(raw: bytes) -> Any:
    """A token's value: a number, or a symbol spelled as written, |bars| included (``|42|`` is no number)."""
    text = raw.decode()
    if raw[0] in _NUMBER_START and _NUMBER.fullmatch(text):
        value = int(text) if _INTEGER.fullmatch(text) else float(text)
        return value if (str(value) if type(value) is int else repr(value)) == text else _spelled(value, text)
    return text


def _atom(token: bytes) -> Any:
    """The value of one complete token or string from the fast path; _MISSING if it needs the exact parser."""
    c = token[0]
    if c == 0x22:
        if len(token) < 2:
            return _MISSING
        body = token[1:-1]
        if b"\\" in body:
            body = _STRING_ESCAPE.sub(rb"\1", body)
        return KString(body.decode())
    if c == 0x7C and len(token) < 2:
        return _MISSING  # an unterminated |
    if c == 0x23 or c == 0x3B or c < 0x20 or c == 0x7F or c in _QUOTE_BYTES:
        return _MISSING  # counted strings, comments, bad bytes and quote marks go to the exact parser
    return _token_value(token)


class Parser:
    """Incremental KQML reader: :meth:`feed` takes bytes in any chunks and returns what completed.

    The result of :meth:`feed` is a list, in stream order, of complete top-level lists (tuples)
    and :class:`~roomsense.kqml.errors.KqmlSyntaxError` instances for broken ones; errors are
    returned, not raised, so one bad message never hides the good ones around it.
    """

    __slots__ = (
        "_buf",
        "_msg_start",
        "_offset",
        "_raw_head",
        "_skip_count",
        "_skip_depth",
        "_skip_digits",
        "_skip_escape",
        "_skip_sub",
        "_skipping",
        "_stack",
        "max_depth",
        "max_message_bytes",
    )

    def __init__(self, *, max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES, max_depth: int = DEFAULT_MAX_DEPTH):
        if max_message_bytes < 2 or max_depth < 1:
            raise LimitError(
                f"max_message_bytes must be >= 2 and max_depth >= 1, got {max_message_bytes} and {max_depth}"
            )
        self.max_message_bytes = max_message_bytes
        self.max_depth = max_depth
        self.reset()

    def reset(self) -> None:
        """Drop any partly received message (used after a peer left a message open for too long)."""
        self._offset = getattr(self, "_offset", 0) + len(getattr(self, "_buf", b""))
        self._buf = b""
        self._stack: list[Any] = []
        self._msg_start = 0
        self._raw_head = b""
        self._skipping = False
        self._skip_depth = 0
        self._skip_sub = _SUB_NORMAL
        self._skip_escape = False
        self._skip_count = 0
        self._skip_digits = 0

    @property
    def pending(self) -> bool:
        """True while part of a message (or of a message being skipped) is buffered."""
        return bool(self._stack) or self._skipping or bool(self._buf.strip())

    @property
    def buffered_bytes(self) -> int:
        return len(self._buf)

    # ------------------------------------------------------------ errors and skipping

    def _excerpt(self, buf: bytes, p: int) -> str:
        return buf[max(0, p - 16) : p + 16].decode("utf-8", "replace")

    def _list_depth(self) -> int:
        return sum(1 for frame in self._stack if type(frame) is list)

    def _start_skip(self, depth: int, sub: int = _SUB_NORMAL, count: int = 0) -> None:
        self._stack = []
        self._raw_head = b""
        self._skipping = True
        self._skip_depth = depth
        self._skip_sub = sub
        self._skip_escape = False
        self._skip_count = count
        self._skip_digits = 0

    def _skip(self, buf: bytes, pos: int) -> int:
        """Consume a rejected message's bytes without keeping them; returns where normal parsing resumes."""
        n = len(buf)
        while pos < n:
            if self._skip_escape:
                self._skip_escape = False
                pos += 1
                continue
            sub = self._skip_sub
            if sub == _SUB_NORMAL:
                m = _SKIP_NORMAL.search(buf, pos)
                if m is None:
                    return n
                c = buf[m.start()]
                pos = m.end()
                if c == _OPEN:
                    self._skip_depth += 1
                elif c == _CLOSE:
                    self._skip_depth -= 1
                    if self._skip_depth <= 0:
                        self._skipping = False
                        return pos
                elif c == _DQUOTE:
                    self._skip_sub = _SUB_STRING
                elif c == _BAR:
                    self._skip_sub = _SUB_BAR
                elif c == _SEMI:
                    if m.start() == 0 or buf[m.start() - 1] in _AFTER_TOKEN:
                        self._skip_sub = _SUB_COMMENT
                else:
                    self._skip_sub = _SUB_HASH
                    self._skip_digits = 0
            elif sub == _SUB_COMMENT:
                end = buf.find(b"\n", pos)
                if end < 0:
                    return n
                pos = end + 1
                self._skip_sub = _SUB_NORMAL
            elif sub in (_SUB_STRING, _SUB_BAR):
                m = (_SKIP_STRING if sub == _SUB_STRING else _SKIP_BAR).search(buf, pos)
                if m is None:
                    return n
                pos = m.end()
                if buf[m.start()] == 0x5C:  # only in strings: inside bars a backslash is an ordinary byte
                    self._skip_escape = True
                else:
                    self._skip_sub = _SUB_NORMAL
                    if self._skip_depth <= 0:
                        self._skipping = False
                        return pos
            elif sub == _SUB_HASH:
                c = buf[pos]
                if 0x30 <= c <= 0x39:
                    self._skip_digits = min(self._skip_digits * 10 + c - 0x30, 1 << 40)
                    pos += 1
                elif c == _DQUOTE:
                    self._skip_sub = _SUB_COUNTED
                    self._skip_count = self._skip_digits
                    pos += 1
                else:
                    self._skip_sub = _SUB_NORMAL
            else:
                take = min(self._skip_count, n - pos)
                pos += take
                self._skip_count -= take
                if self._skip_count == 0:
                    self._skip_sub = _SUB_NORMAL
                    if self._skip_depth <= 0:
                        self._skipping = False
                        return pos
        return pos

    # ------------------------------------------------------------ parsing

    def feed(self, data: bytes) -> list[Any]:
        return self._feed(data, None)

    def feed_raw(self, data: bytes) -> list[tuple[Any, bytes]]:
        """Like :meth:`feed`, each item paired with the bytes it was read from (``b""`` for an error).

        A message's bytes run from its ``(`` to its ``)``, exactly as the sender wrote them, so a
        router can pass a message on verbatim.
        """
        raws: dict[int, bytes] = {}
        items = self._feed(data, raws)
        return [(item, raws.get(i, b"")) for i, item in enumerate(items)]

    def _feed(self, data: bytes, raws: dict[int, bytes] | None) -> list[Any]:
        out: list[Any] = []
        buf = self._buf + data if self._buf else bytes(data)
        pos = 0
        n = len(buf)
        if self._skipping:
            pos = self._skip(buf, 0)
            if self._skipping:
                self._offset += n
                self._buf = b""
                return out
        stack = self._stack
        limit = self.max_message_bytes
        if not stack:
            pos = self._fast(buf, pos, out) if raws is None else self._fast_raw(buf, pos, out, raws)
        match = _LEX.match
        while True:
            m = match(buf, pos)
            if m is None:
                spaces = _SKIP_WS.match(buf, pos)  # always matches, possibly empty
                p = spaces.end() if spaces is not None else pos
                if p >= n:
                    pos = p
                    break
                c = buf[p]
                if c in (_DQUOTE, _BAR, _SEMI) or (c == _HASH and _HASH_PARTIAL.fullmatch(buf, p)):
                    pos = p  # an unterminated string, |symbol|, comment or count: wait for more bytes
                    break
                reason = 'bad counted string (want #<digits>")' if c == _HASH else f"unexpected byte 0x{c:02x}"
                err = KqmlSyntaxError(reason, offset=self._offset + p, excerpt=self._excerpt(buf, p))
                pos = p + 1
                if stack:
                    out.append(err)
                    self._start_skip(self._list_depth())
                    stack = self._stack
                    pos = self._skip(buf, pos)
                    if self._skipping:
                        break
                else:
                    out.append(err)
                continue
            kind = m.lastindex
            if kind == 3 and (m.end() == n or buf[m.end()] == _BAR):
                # a token touching the end of the data, or an unterminated |part|, may go on in the next chunk
                pos = m.start(3)
                break
            pos = m.end()
            if kind == 1:
                if not stack:
                    self._msg_start = self._offset + m.start(1)
                elif len(stack) >= self.max_depth:
                    out.append(
                        NestingTooDeep(
                            f"nesting deeper than {self.max_depth}",
                            offset=self._offset + m.start(1),
                            excerpt=self._excerpt(buf, m.start(1)),
                        )
                    )
                    self._start_skip(self._list_depth() + 1)
                    stack = self._stack
                    pos = self._skip(buf, pos)
                    if self._skipping:
                        break
                    continue
                stack.append([])
                continue
            if kind == 2:
                if not stack:
                    out.append(
                        KqmlSyntaxError(
                            "unbalanced ')'", offset=self._offset + m.start(2), excerpt=self._excerpt(buf, m.start(2))
                        )
                    )
                    continue
                top = stack.pop()
                if type(top) is not list:
                    out.append(
                        KqmlSyntaxError(
                            f"quote mark {top!r} before ')'",
                            offset=self._offset + m.start(2),
                            excerpt=self._excerpt(buf, m.start(2)),
                        )
                    )
                    depth = self._list_depth() - 1
                    if depth > 0:
                        self._start_skip(depth)
                        stack = self._stack
                        pos = self._skip(buf, pos)
                        if self._skipping:
                            break
                    else:
                        self._stack = stack = []
                    continue
                value: Any = tuple(top)
            elif kind == 3:
                try:
                    value = _token_value(m.group(3))
                except UnicodeDecodeError:
                    value = self._fail_value(out, "invalid UTF-8 in token", buf, m.start(3))
            elif kind == 4:
                body = m.group(4)
                if b"\\" in body:
                    body = _STRING_ESCAPE.sub(rb"\1", body)
                try:
                    value = KString(body.decode())
                except UnicodeDecodeError:
                    value = self._fail_value(out, "invalid UTF-8 in string", buf, m.start(4))
            elif kind == 5:
                count = int(m.group(5))
                hash_at = m.start(5) - 1
                if count > limit:
                    out.append(
                        MessageTooLarge(
                            f"counted string of {count} bytes exceeds the {limit}-byte message limit",
                            offset=self._offset + hash_at,
                        )
                    )
                    self._start_skip(self._list_depth(), _SUB_COUNTED, count)
                    stack = self._stack
                    pos = self._skip(buf, pos)
                    if self._skipping:
                        break
                    continue
                end = pos + count
                if end > n:
                    pos = hash_at
                    break
                try:
                    value = KString(buf[pos:end].decode())
                except UnicodeDecodeError:
                    value = self._fail_value(
                        out, f"counted string of {count} bytes is not valid UTF-8 (the count is in bytes)", buf, hash_at
                    )
                pos = end
            else:
                if len(stack) >= self.max_depth:
                    out.append(NestingTooDeep(f"nesting deeper than {self.max_depth}", offset=self._offset + pos - 1))
                    self._start_skip(self._list_depth())
                    stack = self._stack
                    pos = self._skip(buf, pos)
                    if self._skipping:
                        break
                    continue
                stack.append(m.group(6).decode())
                continue
            if value is _BROKEN:
                if stack:
                    self._start_skip(self._list_depth())
                    stack = self._stack
                    pos = self._skip(buf, pos)
                    if self._skipping:
                        break
                continue
            while stack and type(stack[-1]) is str:
                value = Quote(stack.pop(), value)
            if stack:
                stack[-1].append(value)
            elif type(value) is tuple:
                size = self._offset + pos - self._msg_start
                if size > limit:
                    out.append(
                        MessageTooLarge(
                            f"message of {size} bytes exceeds the {limit}-byte limit", offset=self._msg_start
                        )
                    )
                else:
                    if raws is not None:
                        raws[len(out)] = self._raw_head + buf[max(0, self._msg_start - self._offset) : pos]
                    out.append(value)
                self._raw_head = b""
                if pos < n:
                    pos = self._fast(buf, pos, out) if raws is None else self._fast_raw(buf, pos, out, raws)
            else:
                out.append(
                    KqmlSyntaxError(
                        "expected '(' to open a message", offset=self._offset + pos - 1, excerpt=self._excerpt(buf, pos)
                    )
                )
        # out of data: keep the unconsumed tail, refuse it if the message grew too large
        if self._skipping:
            self._offset += n
            self._buf = b""
            return out
        tail = buf[pos:] if pos < n else b""
        if stack or tail:
            start = self._msg_start if stack else self._offset + pos
            size = self._offset + n - start
            if size > limit:
                out.append(MessageTooLarge(f"message exceeds the {limit}-byte limit", offset=start))
                self._start_skip(self._list_depth())
                resume = self._skip(tail, 0)
                if self._skipping or resume >= len(tail):
                    self._offset += n
                    self._buf = b""
                    return out
                self._offset += pos + resume
                self._buf = b""
                later: dict[int, bytes] | None = None if raws is None else {}
                rest = self._feed(tail[resume:], later)
                if raws is not None and later:
                    raws.update((len(out) + i, raw) for i, raw in later.items())
                return out + rest
        if raws is not None and stack:
            self._raw_head += buf[max(0, self._msg_start - self._offset) : pos]
        self._offset += pos
        self._buf = tail
        return out

    def _fast(self, buf: bytes, pos: int, out: list[Any]) -> int:
        """Build whole messages from tokens split in C while that works; returns where the exact parser goes on.

        Up to the next string, |symbol|, quote, ``#`` or bad byte, :func:`_plain_tokens` splits the
        bytes at spaces and parentheses. A message holding a string or a |symbol| is tokenized by one
        regex call (``_RICH``) over a window that ends at the next line starting with ``(``; the
        window's reach grows while it succeeds, so a failing pass never costs much. Both feed
        :meth:`_build`; quotes, counted strings and bad bytes are left to the exact parser.
        """
        n = len(buf)
        limit = self.max_message_bytes
        budget = 256
        while pos < n:
            end = min(n, pos + limit)  # no window exceeds the size limit: no message built here is too large
            special = _SPECIAL.search(buf, pos, end)
            stop = end if special is None else special.start()
            if stop > pos:
                region = buf[pos:stop]
                closes = self._build(_plain_tokens(region), out)
                if closes:
                    pos += _after_close(region, closes)
                    continue
            if special is None or buf[stop] in _EXACT_ONLY:
                break
            reach = min(end, stop + budget)
            next_line = buf.find(b"\n(", stop, reach)
            window_end = next_line if next_line >= 0 else reach
            tokens = _RICH.findall(buf, pos, window_end)
            closes = self._build(tokens, out)
            if not closes:
                break
            pos = _after_tokens(buf, pos, window_end, tokens, closes)
            budget = min(budget * 2, 1 << 16)
        return pos

    def _fast_raw(self, buf: bytes, pos: int, out: list[Any], raws: dict[int, bytes]) -> int:
        """:meth:`_fast`, also noting each message's bytes in ``raws`` (by its index in ``out``)."""
        n = len(buf)
        limit = self.max_message_bytes
        budget = 256
        while pos < n:
            end = min(n, pos + limit)
            special = _SPECIAL.search(buf, pos, end)
            stop = end if special is None else special.start()
            if stop > pos:
                marks: list[int] = []
                first = len(out)
                if self._build(_plain_tokens(buf[pos:stop]), out, marks):
                    ends = [m.end() for m in _CLOSE_PAREN.finditer(buf, pos, stop)]
                    at = pos
                    for k, mark in enumerate(marks):
                        begin = _SKIP_WS.match(buf, at).end()  # type: ignore[union-attr]  # always matches
                        at = ends[mark - 1]
                        raws[first + k] = buf[begin:at]
                    pos = at
                    continue
            if special is None or buf[stop] in _EXACT_ONLY:
                break
            reach = min(end, stop + budget)
            next_line = buf.find(b"\n(", stop, reach)
            window_end = next_line if next_line >= 0 else reach
            found = list(_RICH.finditer(buf, pos, window_end))
            tokens = [m.group(1) for m in found]
            marks = []
            first = len(out)
            closes = self._build(tokens, out, marks)
            if not closes:
                break
            close_at = [i for i, token in enumerate(tokens) if token == b")"]
            begin_token = 0
            for k, mark in enumerate(marks):
                last = close_at[mark - 1]
                raws[first + k] = buf[found[begin_token].start(1) : found[last].end()]
                begin_token = last + 1
            pos = found[close_at[closes - 1]].end()
            budget = min(budget * 2, 1 << 16)
        return pos

    def _build(self, tokens: list[bytes], out: list[Any], marks: list[int] | None = None) -> int:
        """Append the whole messages ``tokens`` start with to ``out``; returns how many ``)`` tokens they took.

        It stops at the first thing that needs care (a token only the exact parser reads, the depth
        limit, anything outside a list, an unfinished message) and leaves it to the exact parser,
        which reports it.
        """
        top: list[Any] | None = None
        parents: list[list[Any]] = []
        depth_limit = self.max_depth - 1
        cache = _ATOM_CACHE
        closes = done = 0
        try:
            for token in tokens:
                if token == b"(":
                    if top is not None:
                        if len(parents) >= depth_limit:
                            break
                        parents.append(top)
                    top = []
                elif token == b")":
                    if top is None:
                        break
                    closes += 1
                    value = tuple(top)
                    if parents:
                        top = parents.pop()
                        top.append(value)
                    else:
                        out.append(value)
                        top = None
                        done = closes
                        if marks is not None:
                            marks.append(closes)
                else:
                    if top is None:
                        break
                    value = cache.get(token, _MISSING)
                    if value is _MISSING:
                        value = _atom(token)
                        if value is _MISSING:
                            break
                        if len(token) <= _CACHE_TOKEN_BYTES and len(cache) < _CACHE_ENTRIES:
                            cache[token] = value
                    top.append(value)
        except (UnicodeDecodeError, ValueError):
            pass  # the exact parser reports the bad token
        return done

    def _fail_value(self, out: list[Any], reason: str, buf: bytes, p: int) -> Any:
        out.append(KqmlSyntaxError(reason, offset=self._offset + p, excerpt=self._excerpt(buf, p)))
        return _BROKEN


_BROKEN = object()


def _plain_tokens(region: bytes) -> list[bytes]:
    """The tokens of a region without strings, |symbols|, quotes, ``#`` or bad bytes: parentheses and words."""
    return region.replace(b"(", b" ( ").replace(b")", b" ) ").split()


def _after_close(region: bytes, closes: int) -> int:
    """The offset just after the ``closes``-th ``)`` of a region without strings or |symbols|."""
    total = region.count(b")")
    if closes * 2 < total:
        at = -1
        for _ in range(closes):
            at = region.find(b")", at + 1)
        return at + 1
    at = len(region)
    for _ in range(total - closes + 1):  # back from the end over the closes not taken
        at = region.rfind(b")", 0, at)
    return at + 1


def _after_tokens(buf: bytes, pos: int, end: int, tokens: list[bytes], closes: int) -> int:
    """The offset just after the ``closes``-th ``)`` of the tokens ``_RICH`` found in ``buf[pos:end]``."""
    if closes == tokens.count(b")") and tokens[-1] == b")":
        # the tokens cover every byte of the window but its trailing whitespace
        return pos + len(buf[pos:end].rstrip(b" \t\n\r\f\v"))
    index = -1
    for _ in range(closes):
        index = tokens.index(b")", index + 1)
    return next(itertools.islice(_RICH.finditer(buf, pos, end), index, None)).end()


def loads_all(data: bytes | str, **limits: int) -> list[Any]:
    """Parse every complete message in ``data``; raises the first syntax error, or on a truncated message."""
    parser = Parser(**limits)
    raw = data.encode() if isinstance(data, str) else data
    items = parser.feed(raw) + parser.feed(b"\n")
    for item in items:
        if isinstance(item, KqmlSyntaxError):
            raise item
    if parser.pending:
        raise KqmlSyntaxError("truncated message", offset=len(raw))
    return items


def loads(data: bytes | str, **limits: int) -> Any:
    """Parse exactly one expression: a list, or a single atom (``loads("?x")`` is ``"?x"``)."""
    raw = data.encode() if isinstance(data, str) else data
    stripped = raw.strip()
    if stripped[:1] == b"(":
        items = loads_all(raw, **limits)
        if len(items) != 1:
            raise KqmlSyntaxError(f"expected one expression, found {len(items)}")
        return items[0]
    wrapped = loads_all(b"(" + raw + b"\n)", **limits)[0]
    if len(wrapped) != 1:
        raise KqmlSyntaxError(f"expected one expression, found {len(wrapped)}")
    return wrapped[0]


# ---------------------------------------------------------------- serializer

_PLAIN_SYMBOL = re.compile(_TOKEN_START.decode() + _TOKEN_CHAR.decode() + "*")
_BARRED_SYMBOL = re.compile(_TOKEN.decode(), re.S)
_BAR_PARTS = re.compile(r"\|[^|]*\|")
_SYMBOL_CACHE: dict[str, str] = {}
_QUOTE_MARKS = frozenset("'`,")


def _no_unicode_space(text: str) -> bool:
    """pykqml and TRIPS split tokens at every Unicode space (``isspace``), not only ASCII ones."""
    return text.isascii() or not any(ch.isspace() for ch in text)


def _symbol_text(name: str) -> str:
    """A symbol as every KQML reader reads it back: bare, as written with its |bars|, or in bars."""
    text = _SYMBOL_CACHE.get(name)
    if text is not None:
        return text
    try:
        name.encode()
    except UnicodeEncodeError as exc:
        raise SerializeError(f"symbol {name!r} holds an unencodable character at index {exc.start}") from None
    if _PLAIN_SYMBOL.fullmatch(name) and not _NUMBER.fullmatch(name) and _no_unicode_space(name):
        text = name
    elif "|" in name and _BARRED_SYMBOL.fullmatch(name) and _no_unicode_space(_BAR_PARTS.sub("", name)):
        text = name  # |foo|, ONT::|TOKEN|, Penn::|:|, ONT::|New York|: kept as written
    elif "|" not in name:
        text = "|" + name + "|"  # not a token (a space, a number's spelling, empty): barred, as Lisp writes it
    else:
        raise SerializeError(
            f"symbol {name!r} has an unpaired '|': KQML readers toggle on every bar, so no reader "
            "would read it back as one symbol; write it with paired bars (e.g. ONT::|a b|) or as a string"
        )
    if len(name) <= _CACHE_TOKEN_BYTES and len(_SYMBOL_CACHE) < _CACHE_ENTRIES:
        _SYMBOL_CACHE[name] = text
    return text


def _string_text(value: str) -> str:
    """A quoted string: ``\\`` and ``\"`` escaped, everything else (UTF-8, newlines) as is."""
    if not value.isascii():
        try:
            value.encode()
        except UnicodeEncodeError as exc:
            raise SerializeError(f"string holds an unencodable character at index {exc.start}") from None
    if "\\" in value:
        value = value.replace("\\", "\\\\")
    if '"' in value:
        value = value.replace('"', '\\"')
    return '"' + value + '"'


def _float_text(value: float) -> str:
    if not math.isfinite(value):
        raise SerializeError(f"{value!r} has no KQML form")
    return repr(value)


def _dump_list(value: tuple[Any, ...] | list[Any]) -> str:
    parts = []
    for item in value:
        kind = type(item)
        if kind is str:
            text = _SYMBOL_CACHE.get(item)
            parts.append(text if text is not None else _symbol_text(item))
        elif kind is tuple:
            parts.append(_dump_list(item))
        elif kind is float:
            parts.append(_float_text(item))
        else:
            parts.append(_dump(item))
    return "(" + " ".join(parts) + ")"


def _dump(value: Any) -> str:
    kind = type(value)
    if kind is str:
        return _symbol_text(value)
    if kind is tuple or kind is list:
        return _dump_list(value)
    if kind is float:
        return _float_text(value)
    if kind is int:
        return str(value)
    if kind is KString:
        return _string_text(value)
    if kind is Raw:
        return value
    if kind is SpelledFloat or kind is SpelledInt:
        return value.text
    if kind is bool:
        return "true" if value else "false"
    if kind is Quote:
        if value.mark not in _QUOTE_MARKS:
            raise SerializeError(f"unknown quote mark {value.mark!r}")
        return value.mark + _dump(value.value)
    if value is None:
        return "nil"
    to_expr = getattr(value, "to_expr", None)
    if to_expr is not None:
        return _dump(to_expr())
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        return _float_text(float(value))
    if isinstance(value, KString):
        return _string_text(value)
    if isinstance(value, str):
        return _symbol_text(str(value))
    if isinstance(value, tuple | list):
        return "(" + " ".join([_dump(item) for item in value]) + ")"
    raise SerializeError(f"cannot write a {kind.__name__} as KQML: {value!r}")


def dumps(value: Any) -> str:
    """The KQML text of ``value``: single spaces, strings always quoted (never counted), UTF-8 as is."""
    return _dump(value)


def encode_line(value: Any) -> bytes:
    """One message on the wire: its text, UTF-8, followed by a newline."""
    return (_dump(value) + "\n").encode()


def element_spans(raw: bytes) -> tuple[list[tuple[int, int]], int]:
    """Where the elements of the one list ``raw`` holds lie, and where its closing ``)`` is.

    ``raw`` is a message as :meth:`Parser.feed_raw` returned it (so it is well-formed); each span
    covers an element from its first byte (a quote mark included) to just after its last.
    """
    spans: list[tuple[int, int]] = []
    depth = 0
    start = -1
    pos = 0
    match = _LEX.match
    while True:
        m = match(raw, pos)
        if m is None:
            raise KqmlSyntaxError("not one complete message", offset=pos)
        kind = m.lastindex or 0
        at = m.start(kind)
        pos = m.end()
        if kind == 5:
            at -= 1  # the group is the count's digits; the element starts at its '#'
            pos += int(m.group(5))
        if kind == 1:
            depth += 1
            if depth == 2 and start < 0:
                start = at
        elif kind == 2:
            depth -= 1
            if depth == 0:
                return spans, at
            if depth == 1:
                spans.append((start, pos))
                start = -1
        elif depth == 1:
            if start < 0:
                start = at
            if kind != 6:
                spans.append((start, pos))
                start = -1
