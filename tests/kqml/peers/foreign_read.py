"""Read KQML messages with pykqml's KQMLReader and with companionsKQML's ``performative``; print their trees.

Usage: foreign_read.py FILE, FILE a JSON list of message texts (pykqml reads each as a list,
companionsKQML as a performative). Prints one JSON line: a list
with, per message, {"pykqml": tree, "companions": tree}; a tree is a list for a KQML list,
{"t": text} for a token, {"s": text} for a string, {"q": mark, "v": tree} for a quotation, or
{"error": repr} when the reader failed.
"""

import io
import json
import sys

from companionsKQML.companionsKQMLModule import performative
from kqml.kqml_quotation import KQMLQuotation

from kqml import KQMLList, KQMLReader, KQMLString, KQMLToken


def tree(value):
    if isinstance(value, KQMLList):
        return [tree(item) for item in value.data]
    if isinstance(value, KQMLString):
        return {"s": value.string_value()}
    if isinstance(value, KQMLToken):
        return {"t": value.data}
    if isinstance(value, KQMLQuotation):
        return {"q": value.quote_type, "v": tree(value.kqml_object)}
    return {"t": str(value)}


def read_pykqml(text):
    reader = KQMLReader(io.BufferedReader(io.BytesIO(text.encode())))
    reader.skip_whitespace()
    return tree(reader.read_list())


def read_companions(text):
    return tree(performative(text).data)


def guarded(read, text):
    try:
        return read(text)
    except Exception as exc:  # the tree records why a reader failed
        return {"error": repr(exc)}


def main():
    with open(sys.argv[1], encoding="utf-8") as handle:
        texts = json.load(handle)
    out = [{"pykqml": guarded(read_pykqml, t), "companions": guarded(read_companions, t)} for t in texts]
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
