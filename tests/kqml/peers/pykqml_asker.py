"""A pykqml KQMLModule that registers with a bare (register :name X), asks, subscribes and reports.

Usage: pykqml_asker.py PORT NAME. Reads commands from stdin, one per line:
``send <kqml>`` sends the message with pykqml's own writer; ``read`` reads one message with
pykqml's KQMLReader and prints {"verb", "text", "in_reply_to", "content"} as one JSON line.
"""

import json
import sys

from kqml import KQMLModule, KQMLPerformative


def describe(message):
    content = message.get("content")
    in_reply_to = message.get("in-reply-to")
    return {
        "verb": message.head().lower(),
        "text": message.to_string(),
        "in_reply_to": None if in_reply_to is None else in_reply_to.to_string(),
        "content": None if content is None else content.to_string(),
        "comment": message.gets("comment"),
    }


def main():
    port, name = int(sys.argv[1]), sys.argv[2]
    module = KQMLModule(host="127.0.0.1", port=port, name=name)
    print(json.dumps({"verb": "connected"}), flush=True)
    for line in sys.stdin:
        command, _, rest = line.strip().partition(" ")
        if command == "send":
            module.send(KQMLPerformative.from_string(rest))
            print(json.dumps({"verb": "sent"}), flush=True)
        elif command == "raw":
            module.out.write(rest.encode().decode("unicode_escape").encode("latin-1") + b"\n")
            module.out.flush()
            print(json.dumps({"verb": "sent"}), flush=True)
        elif command == "read":
            print(json.dumps(describe(module.inp.read_performative())), flush=True)
        elif command == "quit":
            break
    module.socket.close()


if __name__ == "__main__":
    main()
