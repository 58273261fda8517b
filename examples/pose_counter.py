"""A new agent in 30 lines: counts each object's poses and answers ``<prefix>/counter/poses``."""

import sys

from roomsense.agents.runtime import Agent, Bus, Item, QueryRefused, Request, load_deployment, run_agents


class PoseCounter(Agent):
    kind = "counter"  # its liveliness token: <prefix>/agents/counter/<id>

    def declare(self, bus: Bus) -> None:
        self.counts: dict[str, int] = {}
        worker = bus.worker(self.count)  # samples are counted on the agent's thread, never on Zenoh's
        bus.subscribe(bus.keys.object_pose("*"), worker.on_sample)
        bus.serve(f"{bus.keys.prefix}/counter/**", self.answer)

    def count(self, item: Item) -> None:
        object_id, _stream = self.keys.object_stream(item.key) or ("?", "")
        self.counts[object_id] = self.counts.get(object_id, 0) + 1

    def answer(self, request: Request) -> dict[str, int]:
        if request.path != ["counter", "poses"]:
            raise QueryRefused(f"unknown key {request.key!r} (known: counter/poses)")
        return dict(self.counts)

    def describe(self) -> str:
        return f"pose counter on {self.keys.prefix}/counter/poses"


if __name__ == "__main__":
    run_agents(PoseCounter(load_deployment(sys.argv[1] if len(sys.argv) > 1 else "deployments/smart-room")))
