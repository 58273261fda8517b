"""Parse a file of KQML messages with pykqml's own KQMLReader; print each message as pykqml writes it.

Usage: pykqml_read_file.py FILE. Prints {"messages": [...], "count": N} on one line; any
exception other than the end of the file is printed as {"error": ...} and exits 1.
"""

import io
import json
import sys

from kqml import KQMLReader


def main():
    with open(sys.argv[1], "rb") as handle:
        data = handle.read()
    reader = KQMLReader(io.BufferedReader(io.BytesIO(data)))
    messages = []
    try:
        while True:
            reader.skip_whitespace()
            messages.append(reader.read_performative().to_string())
    except EOFError:
        print(json.dumps({"messages": messages, "count": len(messages)}), flush=True)
        return
    except Exception as exc:
        print(json.dumps({"error": repr(exc), "count": len(messages)}), flush=True)
        sys.exit(1)


if __name__ == "__main__":
    main()
