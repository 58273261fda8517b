"""How TRIPS's own KQML readers read a message, as trees, to check what roomsense writes against them.

TRIPS's readers are not packages, so these are their reading rules restated from their sources
(wdebeaum/drum, src/KQML: ``KQMLReader.java`` and ``kqml_reader.py``), not their code:

* a token runs while the characters are not whitespace nor one of ``'`"#()``; a ``|`` toggles a
  "in pipes" state in which every character, spaces and parentheses included, belongs to the token,
  and the bars stay part of its text;
* ``"..."`` is a string; a backslash takes the next character literally (the Python reader keeps
  an escaped backslash as two backslashes);
* ``#N"`` is a string of the next N characters: UTF-16 units in Java, code points in Python;
* inside a list, elements need whitespace between them unless the next one is a list;
* neither reader knows ``;`` comments.

A tree is a list for a KQML list, ``{"t": text}`` for a token, ``{"s": text}`` for a string and
``{"q": mark, "v": tree}`` for a quotation (the shape ``peers/foreign_read.py`` prints).
"""

from __future__ import annotations

from typing import Any

from roomsense.kqml.syntax import KString, Quote, dumps

_NON_TOKEN = set("'`\"#()")
_NOT_JAVA_SPACE = {"\u00a0", "\u2007", "\u202f"}


class TripsReadError(ValueError):
    pass


class TripsReader:
    def __init__(self, text: str, *, python: bool = False) -> None:
        self.text = text
        self.pos = 0
        self.python = python

    def _space(self, ch: str) -> bool:
        if self.python:
            return ch.isspace()
        return (ch.isspace() or "\x1c" <= ch <= "\x1f") and ch not in _NOT_JAVA_SPACE

    def _token_char(self, ch: str) -> bool:
        return not self._space(ch) and ch not in _NON_TOKEN

    def _peek(self) -> str:
        if self.pos >= len(self.text):
            raise TripsReadError("end of input")
        return self.text[self.pos]

    def _read(self) -> str:
        ch = self._peek()
        self.pos += 1
        return ch

    def _skip_space(self) -> None:
        while self.pos < len(self.text) and self._space(self.text[self.pos]):
            self.pos += 1

    def performative(self) -> list[Any]:
        self._skip_space()
        expr = self.expr(False)
        if not isinstance(expr, list):
            raise TripsReadError("expected a list")
        return expr

    def expr(self, backquoted: bool) -> Any:
        ch = self._peek()
        if ch == "," and not backquoted:
            raise TripsReadError(f"a comma outside a backquote at {self.pos}")
        if ch in "'`,":
            self._read()
            return {"q": ch, "v": self.expr(backquoted or ch == "`")}
        if ch == '"':
            self._read()
            return self._quoted()
        if ch == "#":
            self._read()
            return self._counted()
        if ch == "(":
            return self._list(backquoted)
        if self._token_char(ch):
            return self._token()
        raise TripsReadError(f"bad character {ch!r} at {self.pos}")

    def _token(self) -> dict[str, str]:
        start = self.pos
        in_pipes = False
        while self.pos < len(self.text):
            ch = self.text[self.pos]
            if ch == "|":
                in_pipes = not in_pipes
            if not (in_pipes or self._token_char(ch)):
                break
            self.pos += 1
        if in_pipes:
            raise TripsReadError("end of input inside |pipes|")
        return {"t": self.text[start : self.pos]}

    def _quoted(self) -> dict[str, str]:
        out: list[str] = []
        while (ch := self._read()) != '"':
            if ch == "\\":
                ch = self._read()
                if self.python and ch == "\\":
                    ch = "\\\\"
            out.append(ch)
        return {"s": "".join(out)}

    def _counted(self) -> dict[str, str]:
        digits = ""
        while (ch := self._read()) != '"':
            if not ch.isdigit():
                raise TripsReadError("bad #count")
            digits += ch
        count = int(digits or "0")
        out: list[str] = []
        while count > 0:
            ch = self._read()
            out.append(ch)
            count -= 1 if self.python or ord(ch) < 0x10000 else 2
        if count < 0:
            raise TripsReadError("a count that splits a UTF-16 surrogate pair")
        return {"s": "".join(out)}

    def _list(self, backquoted: bool) -> list[Any]:
        self._read()
        self._skip_space()
        items: list[Any] = []
        while self._peek() != ")":
            items.append(self.expr(backquoted))
            ch = self._peek()
            if ch not in ")(":
                if not self._space(ch):
                    raise TripsReadError(f"expected whitespace at {self.pos}")
                self._skip_space()
        self._read()
        return items


def trips_read(text: str, *, python: bool = False) -> Any:
    """The tree TRIPS's Java (or, with ``python``, Python) reader reads from one message; raises TripsReadError."""
    return TripsReader(text, python=python).performative()


def tree_of(value: Any) -> Any:
    """Our reading (:func:`roomsense.kqml.loads`) as a tree: symbols and numbers are tokens spelled as written."""
    if type(value) is tuple:
        return [tree_of(item) for item in value]
    if isinstance(value, KString):
        return {"s": str(value)}
    if isinstance(value, Quote):
        return {"q": value.mark, "v": tree_of(value.value)}
    return {"t": dumps(value)}
