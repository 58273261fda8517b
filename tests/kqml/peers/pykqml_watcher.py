"""A pykqml module that subscribes as TRIPS modules do and prints every message the facilitator copies to it.

Usage: pykqml_watcher.py PORT NAME GROUP. It registers in GROUP, calls ``subscribe_tell("word")``
and ``subscribe_request("start-module")``, sends ``ready()``, asks the facilitator for its status
(so it knows the subscriptions are in place), prints {"verb": "subscribed", "status": ...} and then
one {"verb", "sender", "content", "text"} line per message it reads, with pykqml's KQMLReader.
"""

import json
import sys

from kqml import KQMLList, KQMLModule, KQMLPerformative


def main():
    port, name, group = int(sys.argv[1]), sys.argv[2], sys.argv[3]
    module = KQMLModule(host="127.0.0.1", port=port, name=name, group_name=group)
    module.subscribe_tell("word")
    module.subscribe_request("start-module")
    module.ready()
    status = KQMLPerformative("request")
    status.set("receiver", "facilitator")
    status.set("reply-with", "status1")
    status.set("content", KQMLList.from_string("(get-status)"))
    module.send(status)
    answer = module.inp.read_performative()
    print(json.dumps({"verb": "subscribed", "status": answer.get("content").to_string()}), flush=True)
    while True:
        message = module.inp.read_performative()
        content = message.get("content")
        sender = message.get("sender")
        print(
            json.dumps(
                {
                    "verb": message.head().lower(),
                    "sender": None if sender is None else sender.to_string(),
                    "content": None if content is None else content.to_string(),
                    "text": message.to_string(),
                }
            ),
            flush=True,
        )


if __name__ == "__main__":
    main()
