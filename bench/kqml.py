"""KQML benchmarks: parse+serialize against pykqml, fan-out, TRIPS pattern matching, ask-one round trip.

Run by hand: ``.venv/bin/python bench/kqml.py``; ``--quick`` runs the same code at small sizes in a few
seconds (the test suite does, so the benchmark cannot break unnoticed; its figures mean little).
pykqml's import name is ``kqml`` (as is this file's), so pykqml runs in a subprocess started
with ``-I`` from a temporary directory, on the same corpus, in the same run. Figures are medians.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import random
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from dataclasses import dataclass
from pathlib import Path

from roomsense.kqml.client import KqmlClient
from roomsense.kqml.memory import MemoryProvider
from roomsense.kqml.message import Performative
from roomsense.kqml.patterns import PatternIndex, compile_pattern
from roomsense.kqml.server import KqmlServer
from roomsense.kqml.syntax import Parser, encode_line, loads

# ---------------------------------------------------------------- corpus


def corpus(count: int, seed: int = 1) -> bytes:
    """Messages like a smart room's: tells of poses and events, asks, subscriptions, answers with strings."""
    rng = random.Random(seed)
    objects = ["stand", "chair", "lamp", "table", "cart-7", "tray"]
    lines = []
    for i in range(count):
        obj = rng.choice(objects)
        x, y, h = round(rng.uniform(0, 500), 2), round(rng.uniform(0, 400), 2), round(rng.uniform(0, 360), 1)
        kind = i % 6
        if kind == 0:
            lines.append(f"(tell :sender {obj} :receiver context-manager :content (pose {obj} {x} {y} {h}))")
        elif kind == 1:
            lines.append(f"(tell :sender {obj} :receiver context-manager :content (object-placed {obj} {x} {y} {h}))")
        elif kind == 2:
            lines.append(f"(ask-one :sender app-{i % 9} :reply-with q{i} :content (pose {obj} ?x ?y ?heading))")
        elif kind == 3:
            lines.append(
                f"(subscribe :sender app-{i % 9} :reply-with s{i} "
                f":content (ask-all :content (in-zone ?o zone-{i % 4})))"
            )
        elif kind == 4:
            lines.append(
                f"(tell :sender context-manager :receiver app-{i % 9} :in-reply-to q{i} "
                f":content ((near {obj} chair {x}) (near {obj} lamp {y}) (facing {obj} door)))"
            )
        else:
            lines.append(
                f'(error :sender facilitator :receiver app-{i % 9} :in-reply-to q{i} :comment "unknown predicate '
                f"'teleport' in (teleport {obj} ?where); served: pose, in-zone, near\")"
            )
    return ("\n".join(lines) + "\n").encode()


def ours_parse_serialize(data: bytes) -> tuple[float, int]:
    started = time.perf_counter()
    messages = Parser().feed(data)
    out = b"".join([encode_line(m) for m in messages])
    elapsed = time.perf_counter() - started
    assert len(out) > 0
    return elapsed, len(messages)


PYKQML_RUNNER = textwrap.dedent(
    """
    import contextlib, io, json, sys, time
    from kqml import KQMLReader
    data = open(sys.argv[1], "rb").read()
    rounds = int(sys.argv[2])
    times = []
    for _ in range(rounds):
        started = time.perf_counter()
        reader = KQMLReader(io.BufferedReader(io.BytesIO(data)))
        out = []
        with contextlib.suppress(EOFError):
            while True:
                reader.skip_whitespace()
                out.append(reader.read_performative().to_string())
        times.append(time.perf_counter() - started)
    print(json.dumps({"times": times, "messages": len(out)}))
    """
)


def pykqml_parse_serialize(data: bytes, rounds: int) -> tuple[list[float], int]:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "corpus.kqml"
        path.write_bytes(data)
        runner = Path(tmp) / "run_pykqml.py"
        runner.write_text(PYKQML_RUNNER)
        done = subprocess.run(
            [sys.executable, "-I", str(runner), str(path), str(rounds)],
            cwd=tmp,
            capture_output=True,
            check=True,
            text=True,
        )
    result = json.loads(done.stdout.strip().splitlines()[-1])
    return result["times"], result["messages"]


def bench_language(count: int, rounds: int) -> None:
    """Rounds alternate ours and pykqml's, so both see the same machine load; the ratio is per round."""
    data = corpus(count)
    ours_parse_serialize(data)  # warm the symbol caches once, as a running server has them
    ours, theirs, ratios = [], [], []
    for _ in range(rounds):
        elapsed, n_ours = ours_parse_serialize(data)
        (their_elapsed,), n_theirs = pykqml_parse_serialize(data, 1)
        assert n_ours == n_theirs == count, (n_ours, n_theirs)
        ours.append(elapsed)
        theirs.append(their_elapsed)
        ratios.append(their_elapsed / elapsed)
    ours_rate = count / statistics.median(ours)
    theirs_rate = count / statistics.median(theirs)
    mb = len(data) / 1e6
    print(f"parse+serialize, {count} messages ({mb:.2f} MB), median of {rounds} alternating rounds:")
    print(f"  roomsense.kqml  {ours_rate:12,.0f} msg/s  {mb / statistics.median(ours):7.1f} MB/s")
    print(f"  pykqml 1.3      {theirs_rate:12,.0f} msg/s  {mb / statistics.median(theirs):7.1f} MB/s")
    print(f"  ratio           {statistics.median(ratios):12.1f} x   (median of per-round ratios; target >= 10 x)")


# ---------------------------------------------------------------- fan-out

SUBSCRIBER = "(subscribe :reply-with s :content (ask-one :content (pose stand ?x ?y ?h)))\n"


async def _subscribers(port: int, count: int, expected_updates: int) -> None:
    """Child process: ``count`` connections subscribe, then count update lines until all arrived."""
    loop = asyncio.get_running_loop()
    received = 0
    ready = loop.create_future()
    finished = loop.create_future()
    first_answers = 0
    total = count * (expected_updates + 1)

    class Counter(asyncio.Protocol):
        def data_received(self, data: bytes) -> None:
            nonlocal received, first_answers
            lines = data.count(b"\n")
            received += lines
            if not ready.done():
                first_answers += lines
                if first_answers >= count:
                    ready.set_result(None)
            if received >= total and not finished.done():
                finished.set_result(None)

    transports = []
    for _ in range(count):
        transport, _ = await loop.create_connection(Counter, "127.0.0.1", port)
        transport.write(SUBSCRIBER.encode())
        transports.append(transport)
    await ready
    print("ready", flush=True)
    await finished
    print(f"done {received}", flush=True)
    for transport in transports:
        transport.close()


async def bench_fanout(subscribers: int, changes: int, rounds: int) -> None:
    provider = MemoryProvider([("pose", "stand", 0.0, 0.0, 0.0)], functional={"pose": 1})
    rates = []
    async with KqmlServer(provider, port=0, idle_timeout=None) as server:
        for _ in range(rounds):
            child = await asyncio.create_subprocess_exec(
                sys.executable,
                __file__,
                "--subscribers",
                str(server.port),
                str(subscribers),
                str(changes),
                stdout=asyncio.subprocess.PIPE,
            )
            assert child.stdout is not None
            assert (await child.stdout.readline()).strip() == b"ready"
            bridge = server.bridge
            assert bridge is not None
            started = time.perf_counter()
            for n in range(1, changes + 1):
                before = bridge.updates_sent
                provider.assert_fact(("pose", "stand", float(n), 35.6, 90.0))
                while bridge.updates_sent - before < subscribers:
                    await asyncio.sleep(0)
            line = await child.stdout.readline()
            elapsed = time.perf_counter() - started
            assert line.startswith(b"done"), line
            await child.wait()
            rates.append(subscribers * changes / elapsed)
            await asyncio.sleep(0.2)
    print(f"subscription fan-out, {subscribers} subscribers x {changes} changes, median of {rounds}:")
    print(f"  {statistics.median(rates):12,.0f} tells/s delivered   (target >= 20,000)")


# ---------------------------------------------------------------- pattern subscriptions


def trips_patterns(count: int) -> list[str]:
    """Subscriptions in the shapes TRIPS modules use: mostly ``&key :content (head . *)``, some by sender or verb."""
    patterns = []
    for i in range(count):
        kind = i % 20
        if kind < 12:
            patterns.append(f"(tell &key :content (word-{i} . *))")
        elif kind < 16:
            patterns.append(f"(request &key :content (action-{i} . *))")
        elif kind < 18:
            patterns.append(f"(tell &key :sender agent-{i % 97})")
        elif kind == 18:
            patterns.append(f"(* &key :content (status-{i} *))")
        else:
            patterns.append("(tell . *)" if i % 40 == 19 else f"(reply &key :content (done q{i}) :sender *)")
    return patterns


def trips_messages(count: int, patterns: int, seed: int = 2) -> list[Performative]:
    rng = random.Random(seed)
    messages = []
    for n in range(count):
        i = rng.randrange(2 * patterns)
        kind = n % 4
        if kind == 0:
            text = f'(tell :sender parser :content (word-{i} "w{n}" :lex W::|W {n}|))'
        elif kind == 1:
            text = f"(request :sender init :receiver facilitator :content (action-{i} :name m{n}))"
        elif kind == 2:
            text = f"(tell :sender agent-{i % 200} :content (utterance {n}))"
        else:
            text = f"(reply :sender agent-{i % 50} :receiver asker :content (done q{i}))"
        messages.append(Performative.from_expr(loads(text)))
    return messages


def bench_patterns(messages: int, patterns: int, rounds: int) -> None:
    """What the facilitator does per message an agent sends: find the pattern subscribers it matches."""
    index: PatternIndex[int] = PatternIndex()
    for i, text in enumerate(trips_patterns(patterns)):
        index.add(compile_pattern(loads(text)), i)
    batch = trips_messages(messages, patterns)
    rates, matched = [], 0
    for _ in range(rounds):
        matched = 0
        started = time.perf_counter()
        for message in batch:
            matched += len(
                index.matching(
                    message.to_expr, verb=message.name, content=message.get("content"), sender=message.get("sender")
                )
            )
        rates.append(messages / (time.perf_counter() - started))
    print(f"pattern subscriptions, {messages} messages against {patterns} TRIPS patterns, median of {rounds}:")
    print(f"  {statistics.median(rates):12,.0f} msg/s matched, {matched / messages:.2f} subscribers per message")
    print("  (target >= 50,000)")


# ---------------------------------------------------------------- round trip


async def bench_round_trip(count: int, warmup: int) -> None:
    provider = MemoryProvider([("pose", "stand", 42.75, 35.6, 90.0)], functional={"pose": 1})
    async with (
        KqmlServer(provider, port=0) as server,
        KqmlClient("127.0.0.1", server.port, name="bench") as client,
    ):
        for _ in range(warmup):
            await client.ask_one(("pose", "stand", "?x", "?y", "?h"))
        samples = []
        for _ in range(count):
            started = time.perf_counter()
            answer = await client.ask_one(("pose", "stand", "?x", "?y", "?h"))
            samples.append(time.perf_counter() - started)
            assert answer is not None
    samples.sort()
    p50, p99 = samples[len(samples) // 2], samples[int(len(samples) * 0.99)]
    print(f"ask-one round trip (client and server in one process, loopback), {count} asks:")
    print(f"  p50 {p50 * 1e3:.3f} ms   p99 {p99 * 1e3:.3f} ms   (target p50 <= 1 ms)")


@dataclass(frozen=True)
class Sizes:
    messages: int
    rounds: int
    subscribers: int
    changes: int
    asks: int
    warmup_asks: int
    patterns: int


FULL = Sizes(messages=10_000, rounds=5, subscribers=500, changes=100, asks=5000, warmup_asks=200, patterns=500)
QUICK = Sizes(messages=1000, rounds=2, subscribers=50, changes=10, asks=200, warmup_asks=20, patterns=50)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the same measurements at small sizes, in seconds")
    parser.add_argument(
        "--subscribers", nargs=3, type=int, metavar=("PORT", "COUNT", "UPDATES"), help=argparse.SUPPRESS
    )
    args = parser.parse_args()
    if args.subscribers:
        asyncio.run(_subscribers(*args.subscribers))
        return
    sizes = QUICK if args.quick else FULL
    bench_language(sizes.messages, sizes.rounds)
    asyncio.run(bench_fanout(sizes.subscribers, sizes.changes, sizes.rounds))
    bench_patterns(sizes.messages * 5, sizes.patterns, sizes.rounds)
    asyncio.run(bench_round_trip(sizes.asks, sizes.warmup_asks))


if __name__ == "__main__":
    main()
