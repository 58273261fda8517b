"""TRIPS's facilitator conventions over real connections: pattern subscriptions, groups, start-up requests, *-all."""

from __future__ import annotations

from roomsense.kqml.syntax import KString

from .material import CASES
from .wire import Wire, run
from .wire import get as _get


def test_pattern_subscribers_get_every_matching_message_with_or_without_receiver(facilitator) -> None:
    async def scenario() -> None:
        watcher = await Wire.open(facilitator.port, "watcher")
        other = await Wire.open(facilitator.port, "other")
        speaker = await Wire.open(facilitator.port, "speaker")
        for pattern in ("(tell &key :content (word . *))", "(request &key :content (start-module . *))"):
            assert (await watcher.ask(f"(subscribe :reply-with {{tag}} :content {pattern})"))[0] == "reply"

        await speaker.send("(tell :content (word hello 1))")  # no :receiver: a selective broadcast
        await speaker.send("(tell :content (phrase not matched))")
        await speaker.send("(tell :receiver other :content (word addressed))")
        await speaker.send("(request :content (start-module :name keyboard))")
        got = [await watcher.next() for _ in range(3)]
        assert got[0] == ("tell", ":content", ("word", "hello", 1), ":sender", "speaker")
        assert got[1] == ("tell", ":receiver", "other", ":content", ("word", "addressed"), ":sender", "speaker")
        assert got[2][0] == "request" and _get(got[2], ":content") == ("start-module", ":name", "keyboard")
        # the addressed one reached its receiver too; the unmatched one nobody
        assert _get(await other.next(), ":content") == ("word", "addressed")
        # a selective broadcast that reached a subscriber is answered with nothing, as in TRIPS
        await speaker.sync()
        # the subscriber's own messages are not copied back to it
        await watcher.send("(tell :content (word mine))")
        await speaker.send("(tell :content (word last))")
        assert _get(await watcher.next(), ":content") == ("word", "last")

        # unsubscribe with the same pattern ends the copies
        answer = await watcher.ask("(unsubscribe :reply-with {tag} :content (tell &key :content (word . *)))")
        assert answer[0] == "reply"
        await speaker.send("(tell :content (word gone))")
        await speaker.send("(request :content (start-module :name after))")
        assert _get(await watcher.next(), ":content") == ("start-module", ":name", "after")
        for wire in (watcher, other, speaker):
            await wire.close()

    run(scenario())


def test_the_manuals_patterns_match_as_trips_matches_them(facilitator) -> None:
    async def scenario() -> None:
        every_tell = await Wire.open(facilitator.port, "every-tell")
        from_input = await Wire.open(facilitator.port, "from-input")
        user_input = await Wire.open(facilitator.port, "user-input")
        bystander = await Wire.open(facilitator.port, "bystander")
        await every_tell.ask("(subscribe :reply-with {tag} :content (tell . *))")
        await from_input.ask("(subscribe :reply-with {tag} :content (tell &key :sender user-input))")

        await bystander.send("(tell :content (weather fine))")
        await user_input.send("(tell :content (utterance hello))")
        assert _get(await every_tell.next(), ":content") == ("weather", "fine")
        assert _get(await every_tell.next(), ":content") == ("utterance", "hello")
        assert _get(await from_input.next(), ":content") == ("utterance", "hello")  # not the bystander's
        for wire in (every_tell, from_input, user_input, bystander):
            await wire.close()

    run(scenario())


def test_groups_from_register_serve_sender_patterns_and_receivers(facilitator) -> None:
    async def scenario() -> None:
        parser_a = await Wire.open(facilitator.port, "parser-a", group="parsers")
        parser_b = await Wire.open(facilitator.port, "parser-b", group="(parsers nlu)")
        listener = await Wire.open(facilitator.port, "listener")
        boss = await Wire.open(facilitator.port, "boss")
        await listener.ask("(subscribe :reply-with {tag} :content (tell &key :sender nlu))")

        await parser_a.send("(tell :content (parse one))")
        await parser_b.send("(tell :content (parse two))")
        assert _get(await listener.next(), ":content") == ("parse", "two")  # only parser-b is in nlu

        await boss.send("(request :receiver parsers :content (reset))")
        assert _get(await parser_a.next(), ":content") == ("reset",)
        assert _get(await parser_b.next(), ":content") == ("reset",)

        # define-group with a parent: a member of the child is in the parent too
        answer = await boss.ask(
            "(request :receiver facilitator :reply-with {tag} :content (define-group tagger :parent nlu))"
        )
        assert answer[0] == "reply"
        tagger = await Wire.open(facilitator.port, "tagger-1", group="tagger")
        await tagger.send("(tell :content (tags ready))")
        assert _get(await listener.next(), ":content") == ("tags", "ready")

        refused = await boss.ask("(register :name parsers :reply-with {tag})")
        assert refused[0] == "error" and "is a group" in _get(refused, ":comment")
        for wire in (parser_a, parser_b, listener, boss, tagger):
            await wire.close()

    run(scenario())


def test_what_trips_modules_send_at_start_is_acknowledged_never_an_error(facilitator) -> None:
    starting = [case.text for case in CASES if case.origin == "trips test-input.txt"]
    manual = [
        case.text
        for case in CASES
        if case.origin == "trips facilitator.man"
        and case.text.startswith("(request")
        and "define-group" not in case.text
    ]

    async def scenario() -> None:
        init = await Wire.open(facilitator.port, "init")
        for text in starting + manual:
            await init.send(text)
        await init.send("(tell :content (module-status ready))")
        await init.send("(tell :receiver facilitator :content (component-status :who init :what started))")
        status = await init.ask("(request :receiver facilitator :reply-with {tag} :content (get-status))")
        assert status[0] == "tell", status  # the first answer: none of the above drew an error
        assert ("init", "ready") in _get(status, ":content")

        ok = await init.ask("(request :receiver facilitator :reply-with {tag} :content (start-module :name parser))")
        assert ok[0] == "reply" and _get(ok, ":content") == "ok"
        unknown = await init.ask("(request :receiver facilitator :reply-with {tag} :content (fly-to :moon))")
        assert unknown[0] == "error"
        assert "does not handle request fly-to" in _get(unknown, ":comment") and "start-module" in _get(
            unknown, ":comment"
        )
        await init.close()

    run(scenario())


def test_recruit_all_and_broker_all_reach_every_advertiser(facilitator) -> None:
    async def scenario() -> None:
        agents = [await Wire.open(facilitator.port, f"forecaster-{i}") for i in (1, 2)]
        for wire in agents:
            answer = await wire.ask("(advertise :reply-with {tag} :content (ask-one :content (forecast ?city ?sky)))")
            assert answer[0] == "reply"
        asker = await Wire.open(facilitator.port, "asker")

        await asker.send("(recruit-all :reply-with r1 :content (ask-one :content (forecast oslo ?sky)))")
        for i, wire in enumerate(agents, 1):
            inner = await wire.next()
            assert inner[0] == "ask-one"
            assert (_get(inner, ":sender"), _get(inner, ":receiver"), _get(inner, ":reply-with")) == (
                "asker",
                f"forecaster-{i}",
                "r1",
            )
            await wire.send(f"(tell :receiver asker :in-reply-to r1 :content (forecast oslo sky-{i}))")
        answers = sorted([_get(await asker.next(), ":content")[2] for _ in agents])
        assert answers == ["sky-1", "sky-2"]

        await asker.send("(broker-all :reply-with b1 :content (ask-one :content (forecast rome ?sky)))")
        for i, wire in enumerate(agents, 1):
            inner = await wire.next()
            assert _get(inner, ":sender") == "facilitator"
            tag = _get(inner, ":reply-with")
            await wire.send(f"(tell :receiver facilitator :in-reply-to {tag} :content (forecast rome sun-{i}))")
        relayed = [await asker.next() for _ in agents]
        assert all(_get(m, ":sender") == "facilitator" and _get(m, ":in-reply-to") == "b1" for m in relayed)
        assert sorted(_get(m, ":content")[2] for m in relayed) == ["sun-1", "sun-2"]

        nobody = await asker.ask("(broker-all :reply-with {tag} :content (ask-one :content (tide ?port ?height)))")
        assert nobody[0] == "sorry"
        for wire in (*agents, asker):
            await wire.close()

    run(scenario())


def test_pykqml_subscribe_tell_and_subscribe_request_get_what_they_ask_for(facilitator, start_peer) -> None:
    peer = start_peer("pykqml_watcher.py", str(facilitator.port), "py-watcher", "(watchers ears)")
    subscribed = peer.read()
    assert subscribed["verb"] == "subscribed" and "(py-watcher ready)" in subscribed["status"]

    async def speak() -> None:
        speaker = await Wire.open(facilitator.port, "speaker")
        await speaker.send('(tell :content (word "héllo" ONT::|New York|))')
        await speaker.send("(request :content (start-module :name keyboard))")
        await speaker.send("(tell :receiver ears :content (for the group))")
        await speaker.sync()
        await speaker.close()

    run(speak())
    word = peer.read()
    assert word["verb"] == "tell" and word["sender"] == "speaker"
    assert word["content"] == '(word "héllo" ONT::|New York|)'
    start = peer.read()
    assert start["verb"] == "request" and start["content"] == "(start-module :name keyboard)"
    assert peer.read()["content"] == "(for the group)"  # :group "(watchers ears)" from pykqml's register


def test_a_pattern_subscription_to_the_context_manager_is_still_an_ask(facilitator) -> None:
    async def scenario() -> None:
        app = await Wire.open(facilitator.port, "app")
        first = await app.ask("(subscribe :reply-with {tag} :content (ask-one :content (pose stand ?x ?y ?h)))")
        assert first[0] == "tell" and _get(first, ":content") == ("pose", "stand", 42.75, 35.6, 90.0)
        bad = await app.ask("(subscribe :reply-with {tag} :content 42)")
        assert bad[0] == "error" and isinstance(_get(bad, ":comment"), KString)
        await app.close()

    run(scenario())


def test_a_broadcast_tell_the_context_serves_reaches_it_as_well_as_the_subscribers(facilitator) -> None:
    async def scenario() -> None:
        watcher = await Wire.open(facilitator.port, "watcher")
        await watcher.ask("(subscribe :reply-with {tag} :content (tell . *))")
        mover = await Wire.open(facilitator.port, "mover")
        await mover.send("(tell :content (pose stand 1.0 2.0 3.0))")
        assert _get(await watcher.next(), ":content") == ("pose", "stand", 1.0, 2.0, 3.0)
        answer = await mover.ask("(ask-one :reply-with {tag} :content (pose stand ?x ?y ?h))")
        assert _get(answer, ":content") == ("pose", "stand", 1.0, 2.0, 3.0)  # the first answer: no error before it
        for wire in (watcher, mover):
            await wire.close()

    run(scenario())
