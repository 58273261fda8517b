"""A pykqml agent registered at the facilitator that answers ask-one about (weather ?city ?celsius).

Usage: pykqml_agent.py PORT NAME. It advertises what it answers, prints {"verb": "ready"} and
then serves with pykqml's dispatcher until the connection ends.
"""

import json
import sys

from kqml import KQMLList, KQMLModule, KQMLPerformative

WEATHER = {"paris": 21, "oslo": 4}


class WeatherAgent(KQMLModule):
    def receive_ask_one(self, msg, content):
        city = content[1].to_string().lower()
        if city in WEATHER:
            reply = KQMLPerformative("tell")
            reply.set("content", KQMLList.from_string(f"(weather {city} {WEATHER[city]})"))
        else:
            reply = KQMLPerformative("sorry")
        self.reply(msg, reply)

    def receive_tell(self, msg, content):
        print(json.dumps({"verb": "told", "content": content.to_string()}), flush=True)


def main():
    port, name = int(sys.argv[1]), sys.argv[2]
    agent = WeatherAgent(host="127.0.0.1", port=port, name=name)
    advert = KQMLPerformative("advertise")
    advert.set("content", KQMLList.from_string("(ask-one :content (weather ?city ?celsius))"))
    agent.send(advert)
    print(json.dumps({"verb": "ready"}), flush=True)
    agent.start()


if __name__ == "__main__":
    main()
